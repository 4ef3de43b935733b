"""Sign-invariant weighted-mean stitching: principal axis of ``sum_j w_j n_j n_j^T``."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from normalstitch.stitching._checks import check_candidates
from normalstitch.stitching.result import StitchResult

# Upper-triangle components (xx, yy, zz, xy, xz, yz) of the symmetric 3x3 sums: storing 6
# instead of 9 numbers per point keeps the accumulator at O(N) with a small constant.
_ROWS = (0, 1, 2, 0, 0, 1)
_COLS = (0, 1, 2, 1, 2, 2)
# Points per batched eigh call; bounds the (chunk, 3, 3) float64 temporaries.
_EIGH_CHUNK = 1 << 20


def check_mean_scores(scores: Tensor) -> None:
    """Raises ValueError unless every weight is finite and non-negative."""
    bad = ~torch.isfinite(scores) | (scores < 0)
    if bool(bad.any()):
        raise ValueError(
            f"mean stitching needs finite, non-negative scores; {int(bad.sum())} of "
            f"{scores.numel()} are negative or infinite"
        )


def outer_terms(normals: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """Weighted outer-product terms of unit-normalised candidates.

    Args:
        normals: (S, 3) candidate normals (normalised here; zero vectors contribute nothing).
        weights: (S,) non-negative weights.

    Returns:
        ``(S, 6)`` weighted upper-triangle terms of ``n n^T`` and ``(S, 3)`` weighted
        normals (the orientation hint).
    """
    n = F.normalize(normals.float(), dim=-1)
    w = weights.float()[:, None]
    rows, cols = list(_ROWS), list(_COLS)
    return w * n[:, rows] * n[:, cols], w * n


def principal_axes(sums6: Tensor, oriented: Tensor) -> tuple[Tensor, Tensor]:
    """Unit principal eigenvectors of packed symmetric 3x3 matrices, and their eigenvalues.

    Args:
        sums6: (P, 6) packed ``sum w n n^T`` per point.
        oriented: (P, 3) ``sum w n``; the axis is flipped to agree with it, so candidates
            that share one orientation keep it (the axis itself is sign-free).

    Returns:
        (P, 3) float32 unit vectors and (P,) float32 largest eigenvalues.
    """
    out = torch.empty(sums6.shape[0], 3, dtype=torch.float32, device=sums6.device)
    top = torch.empty(sums6.shape[0], dtype=torch.float32, device=sums6.device)
    for start in range(0, sums6.shape[0], _EIGH_CHUNK):
        part = sums6[start : start + _EIGH_CHUNK].double()
        mat = torch.zeros(part.shape[0], 3, 3, dtype=torch.float64, device=part.device)
        mat[:, _ROWS, _COLS] = part
        mat[:, _COLS, _ROWS] = part
        vals, vecs = torch.linalg.eigh(mat)
        axis = vecs[:, :, -1]  # eigh sorts eigenvalues ascending
        hint = oriented[start : start + _EIGH_CHUNK].double()
        flip = (axis * hint).sum(-1) < 0
        axis[flip] = -axis[flip]
        out[start : start + _EIGH_CHUNK] = axis.float()
        top[start : start + _EIGH_CHUNK] = vals[:, -1].float()
    return out, top


def agreement_confidence(top_eigenvalue: Tensor, weight: Tensor) -> Tensor:
    """How much the candidate normals of each point agree, in [0, 1].

    ``a = lambda_max / sum w`` of the weighted scatter ``sum w n n^T`` of unit candidates is
    1 when every candidate lies on one axis (either sign) and 1/3 when they spread evenly
    over all directions; the confidence rescales it, ``(3 a - 1) / 2``.

    Args:
        top_eigenvalue: (P,) largest eigenvalue of each point's scatter.
        weight: (P,) positive ``sum w``.

    Returns:
        (P,) float32 in [0, 1].
    """
    share = top_eigenvalue.double() / weight.double()
    return ((3.0 * share - 1.0) / 2.0).clamp(0.0, 1.0).float()


def stitch_mean(patch_idx: Any, normals: Any, scores: Any, num_points: int) -> StitchResult:
    """Sign-invariant weighted mean of every candidate normal a point receives.

    The mean of unoriented normals is the principal eigenvector of ``sum_j w_j n_j n_j^T``
    (it is unchanged when any ``n_j`` is flipped). Candidates are unit-normalised first.

    Args:
        patch_idx: (M, K) int64 indices of the patch points in the cloud (duplicates allowed).
        normals: (M, K, 3) predicted normals per patch point.
        scores: (M, K) finite, non-negative weights ``w_pred * w_dist``.
        num_points: size ``N`` of the cloud.

    Returns:
        :class:`StitchResult` with unit ``normals (N, 3)`` (NaN where uncovered),
        ``covered (N,)`` (a positive total weight) and ``best_slot=None``.

    Raises:
        ValueError: on mismatching shapes, out-of-range indices, negative or non-finite scores.
    """
    idx, nrm, sc = check_candidates(patch_idx, normals, scores, num_points)
    check_mean_scores(sc)
    device = idx.device
    terms6, terms3 = outer_terms(nrm, sc)
    sums6 = torch.zeros(num_points, 6, device=device).index_add_(0, idx, terms6)
    oriented = torch.zeros(num_points, 3, device=device).index_add_(0, idx, terms3)
    weight = torch.zeros(num_points, device=device).index_add_(0, idx, sc)
    return mean_result(sums6, oriented, weight)


def mean_result(sums6: Tensor, oriented: Tensor, weight: Tensor) -> StitchResult:
    """Turns accumulated mean-stitching sums into a :class:`StitchResult`.

    Args:
        sums6: (N, 6) packed ``sum w n n^T``.
        oriented: (N, 3) ``sum w n``.
        weight: (N,) ``sum w``.

    Returns:
        The stitched result; points with zero total weight are uncovered.
    """
    covered = weight > 0
    out = torch.full((weight.shape[0], 3), torch.nan, device=weight.device)
    confidence = torch.full((weight.shape[0],), torch.nan, device=weight.device)
    out[covered], top = principal_axes(sums6[covered], oriented[covered])
    confidence[covered] = agreement_confidence(top, weight[covered])
    return StitchResult(normals=out, covered=covered, best_slot=None, confidence=confidence)


def stitch_mean_naive(patch_idx: Any, normals: Any, scores: Any, num_points: int) -> StitchResult:
    """Point-by-point numpy reference of :func:`stitch_mean` (slow; for tests)."""
    idx, nrm, sc = check_candidates(patch_idx, normals, scores, num_points)
    check_mean_scores(sc)
    idx_np, n_np, w_np = idx.cpu().numpy(), nrm.cpu().double().numpy(), sc.cpu().double().numpy()
    out = torch.full((num_points, 3), torch.nan)
    confidence = torch.full((num_points,), torch.nan)
    covered = torch.zeros(num_points, dtype=torch.bool)
    for p in range(num_points):
        mat = np.zeros((3, 3))
        hint = np.zeros(3)
        total = 0.0
        for slot in np.flatnonzero(idx_np == p):
            length = np.linalg.norm(n_np[slot])
            n = n_np[slot] / length if length > 0 else n_np[slot]
            mat += w_np[slot] * np.outer(n, n)
            hint += w_np[slot] * n
            total += w_np[slot]
        if total <= 0:
            continue
        vals, vecs = np.linalg.eigh(mat)
        axis = vecs[:, -1]
        if axis @ hint < 0:
            axis = -axis
        out[p] = torch.from_numpy(axis).float()
        confidence[p] = min(max((3.0 * vals[-1] / total - 1.0) / 2.0, 0.0), 1.0)
        covered[p] = True
    return StitchResult(normals=out, covered=covered, best_slot=None, confidence=confidence)
