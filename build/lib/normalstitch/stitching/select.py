"""Best-candidate stitching: every point takes its highest-scoring prediction."""

from __future__ import annotations

from typing import Any

import torch

from normalstitch.stitching._checks import check_candidates
from normalstitch.stitching.result import StitchResult


def stitch_select(patch_idx: Any, normals: Any, scores: Any, num_points: int) -> StitchResult:
    """Selects, per point, the candidate normal with the highest score (paper Eq. 5).

    Ties are broken by the lowest flat slot index ``m * K + k``, so the result does not
    depend on scatter order or device. Works for any ``N`` (int64 indices throughout) and
    never invents a normal: points no patch covers come back NaN with ``covered=False``.

    Args:
        patch_idx: (M, K) int64 indices of the patch points in the cloud (duplicates allowed).
        normals: (M, K, 3) predicted normals per patch point.
        scores: (M, K) candidate scores, ``w_pred * w_dist``; NaN is rejected.
        num_points: size ``N`` of the cloud.

    Returns:
        :class:`StitchResult` with ``normals (N, 3)``, ``covered (N,)`` and ``best_slot (N,)``
        on ``patch_idx``'s device (numpy inputs give CPU tensors).

    Raises:
        ValueError: on mismatching shapes, out-of-range indices or NaN scores.
    """
    idx, nrm, sc = check_candidates(patch_idx, normals, scores, num_points)
    device = idx.device
    num_slots = idx.numel()
    best = torch.full((num_points,), -torch.inf, device=device)
    best.scatter_reduce_(0, idx, sc, reduce="amax", include_self=True)
    # Second pass: the lowest slot among the candidates that reach their point's maximum.
    # ``num_slots`` is larger than every slot, so it marks "not a maximum" and "uncovered".
    slots = torch.arange(num_slots, device=device)
    cand = torch.where(sc == best[idx], slots, num_slots)
    best_slot = torch.full((num_points,), num_slots, dtype=torch.int64, device=device)
    best_slot.scatter_reduce_(0, idx, cand, reduce="amin", include_self=True)
    covered = best_slot < num_slots
    out = torch.full((num_points, 3), torch.nan, device=device)
    out[covered] = nrm[best_slot[covered]]
    best_slot[~covered] = -1
    return StitchResult(normals=out, covered=covered, best_slot=best_slot)


def stitch_select_naive(
    patch_idx: Any, normals: Any, scores: Any, num_points: int
) -> StitchResult:
    """Slot-by-slot Python reference of :func:`stitch_select` (slow; for tests)."""
    idx, nrm, sc = check_candidates(patch_idx, normals, scores, num_points)
    best_score: dict[int, float] = {}
    best_slot: dict[int, int] = {}
    for slot in range(idx.numel()):
        p, s = int(idx[slot]), float(sc[slot])
        # Visiting slots in increasing order, a strict '>' keeps the lowest slot on ties.
        if p not in best_score or s > best_score[p]:
            best_score[p], best_slot[p] = s, slot
    out = torch.full((num_points, 3), torch.nan)
    covered = torch.zeros(num_points, dtype=torch.bool)
    slot_out = torch.full((num_points,), -1, dtype=torch.int64)
    for p, slot in best_slot.items():
        out[p] = nrm[slot].cpu()
        covered[p] = True
        slot_out[p] = slot
    return StitchResult(normals=out, covered=covered, best_slot=slot_out)
