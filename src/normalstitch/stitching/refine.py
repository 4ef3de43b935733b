"""Guided refinement: a weighted plane or jet fit whose weights come from stitched normals.

Every point's ``k`` nearest neighbours are weighted by how well their stitched normals
agree with its own, ``w_ij = exp(-(1 - |n_i . n_j|) / tau)``, and a weighted plane or
second-order jet through them gives the refined normal; ``mode="auto"`` refines only where
a clean-surface statistic (``gate``: ``plane`` or ``jet``) is below ``threshold``. Why the
weights keep edges sharp, what the two gates measure, and the cost: docs/stitching.md,
"Guided refinement". Vectorised over chunks of points (one cKDTree query per chunk, the
batched fits of :mod:`normalstitch.geometry.fitting`), so memory is O(N + chunk * k);
:func:`guided_fit_naive` is the per-point reference of the tests.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from scipy.spatial import cKDTree

from normalstitch.geometry.fitting import (
    JET_RIDGE,
    MIN_JET_NEIGHBOURS,
    agreement_log_weights,
    jet_or_plane,
    weighted_plane_fit,
)
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.checks import rows_of_three

__all__ = [
    "IncompleteSupportError",
    "guided_fit",
    "refine_normals",
    "refine_support",
]

class IncompleteSupportError(ValueError):
    """``refine_normals(..., at=)``: a point of the refinement support of ``at`` has no
    stitched normal (a partial stitch), so the refined normals there cannot be exact."""


def guided_fit(
    points_i: np.ndarray,
    neighbours: np.ndarray,
    normals_i: np.ndarray,
    neighbour_normals: np.ndarray,
    tau: float,
    order: int,
    gate: str = "plane",
) -> tuple[np.ndarray, np.ndarray]:
    """The guided fit of a chunk of points (vectorised).

    Works in float32 on neighbourhoods moved to their point and scaled to unit RMS radius,
    so every quantity is of order one whatever the cloud's units (float32 halves the cost
    of the batched products and eigen-decompositions; the tests hold it to the float64
    per-point reference within 1e-4).

    Args:
        points_i: (C, 3) the points.
        neighbours: (C, k, 3) their neighbours' positions (the point itself included).
        normals_i: (C, 3) their current unit normals (the guide).
        neighbour_normals: (C, k, 3) the neighbours' current unit normals.
        tau: weight temperature.
        order: 1 (plane) or 2 (jet).
        gate: which clean-surface statistic to return (:data:`~normalstitch.stitching.refine_options.REFINE_GATES`).

    Returns:
        normals: (C, 3) float32 unit fitted normals, signed to agree with ``normals_i``.
        statistic: (C,) float32 per-point statistic of the ``gate``: the plane fit's residual
            ratio ``sqrt(l0 / (l1 + l2))``, or the jet's relative RMS residual (inf where
            the jet is underdetermined; ``refine_normals`` takes its quantile over the
            neighbours).
    """
    tiny = np.finfo(np.float32).tiny
    rel = np.asarray(neighbours, np.float32) - np.asarray(points_i, np.float32)[:, None, :]
    radius = np.sqrt((rel * rel).sum(axis=2).mean(axis=1))
    rel /= np.maximum(radius, tiny)[:, None, None]
    guide = np.asarray(normals_i, np.float32)
    w_t = torch.exp(agreement_log_weights(
        torch.from_numpy(guide), torch.from_numpy(np.asarray(neighbour_normals, np.float32)), tau))
    rel_t = torch.from_numpy(rel)
    plane, evals, frames = (t.numpy() for t in weighted_plane_fit(rel_t, w_t))
    statistic = np.sqrt(evals[:, 0] / np.maximum(evals[:, 1] + evals[:, 2], tiny))
    normal = plane
    if order == 2 or gate == "jet":
        jet, residual, determined = (t.numpy() for t in jet_or_plane(
            rel_t, w_t, torch.from_numpy(frames), ridge=JET_RIDGE))
        # underdetermined (or non-finite) jets keep the plane and never pass the jet gate
        good = determined & np.isfinite(jet).all(axis=1)
        if order == 2:
            normal = np.where(good[:, None], jet, plane)
        if gate == "jet":
            statistic = np.where(good, residual, np.inf).astype(np.float32)
    sign = np.sign((normal * guide).sum(axis=1))
    sign[sign == 0] = 1.0
    return normal * sign[:, None], statistic


def guided_fit_naive(
    points: np.ndarray, normals: np.ndarray, k: int, tau: float, order: int,
    gate: str = "plane",
) -> tuple[np.ndarray, np.ndarray]:
    """Per-point reference of one :func:`guided_fit` pass over a whole cloud (tests only).

    Brute-force neighbours, one float64 eigen-decomposition and 6x6 solve per point, no
    batching.

    Args:
        points: (N, 3); normals: (N, 3) unit guides; k, tau, order, gate: as in
        :func:`guided_fit`.

    Returns:
        ``(normals, statistic)`` as in :func:`guided_fit`, for every point.
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    out = np.zeros_like(points)
    ratios = np.zeros(len(points))
    for i, p in enumerate(points):
        d = np.linalg.norm(points - p, axis=1)
        nb = np.argsort(d, kind="stable")[:k]
        q = points[nb]
        w = np.array([np.exp(-(1.0 - min(abs(normals[i] @ normals[j]), 1.0)) / tau) for j in nb])
        c = (w[:, None] * q).sum(0) / w.sum()
        cov = sum(wj * np.outer(qj - c, qj - c) for wj, qj in zip(w, q)) / w.sum()
        lam, vec = np.linalg.eigh(cov)
        lam = np.maximum(lam, 0.0)
        ratios[i] = np.sqrt(lam[0] / max(lam[1] + lam[2], np.finfo(float).tiny))
        n = vec[:, 0]
        n_eff = w.sum() ** 2 / (w * w).sum()
        if gate == "jet":
            ratios[i] = np.inf
        if (order == 2 or gate == "jet") and n_eff >= MIN_JET_NEIGHBOURS:
            t1, t2 = vec[:, 2], vec[:, 1]
            rel = q - p
            x, y, z = rel @ t1, rel @ t2, rel @ n
            s = np.sqrt((w * (x * x + y * y)).sum() / w.sum())
            x, y, z = x / s, y / s, z / s
            a_mat = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
            gram = (a_mat * w[:, None]).T @ a_mat
            gram += JET_RIDGE * np.trace(gram) * np.eye(6)
            coef = np.linalg.solve(gram, (a_mat * w[:, None]).T @ z)
            if gate == "jet":
                ratios[i] = np.sqrt((w * (z - a_mat @ coef) ** 2).sum() / w.sum())
            if order == 2:
                n = n - coef[1] * t1 - coef[2] * t2
                n /= np.linalg.norm(n)
        out[i] = n if n @ normals[i] >= 0 else -n
    return out, ratios


def refine_support(
    points: np.ndarray, at: np.ndarray, options: RefineOptions, tree: cKDTree | None = None,
    *, return_neighbours: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray | None]:
    """Every point whose stitched normal the refined normals at ``at`` depend on.

    A guided fit at ``i`` reads the normals of its ``neighbours`` nearest points; the jet
    gate's statistic at ``i`` is a quantile of its neighbours' fit residuals, so it reaches
    their neighbours too (:attr:`RefineOptions.support_rings`). Where every point of the
    support carries the normal a complete stitch gives it, ``refine_normals(..., at=at)``
    returns at ``at`` exactly what refining the whole cloud would.

    Args:
        points: (N, 3) the cloud.
        at: (Q,) int indices into ``points``.
        options: the refinement settings.
        tree: a cKDTree of ``points`` when the caller already has one.
        return_neighbours: also return the first ring's query, for
            ``refine_normals(..., at=at, neighbours=...)`` to reuse.

    Returns:
        (S,) sorted unique int64 indices, ``at`` included (``at`` itself when inactive);
        with ``return_neighbours``, ``(support, neighbours)``: ``neighbours`` (Q, k) the
        ``options.neighbours`` nearest points of each of the sorted unique ``at``, the
        query's rows as int32 (below 2**31 points) to halve what the caller keeps; None
        when inactive.
    """
    points = rows_of_three("refine_support: points", points)
    support = np.unique(np.asarray(at, dtype=np.int64).ravel())
    if support.size and (support[0] < 0 or support[-1] >= len(points)):
        raise ValueError(f"refine_support: indices must be in [0, {len(points)}), got "
                         f"[{support[0]}, {support[-1]}]")
    rings = options.support_rings
    first = None
    if rings:
        if tree is None:
            from normalstitch.geometry.knn import build_tree

            tree = build_tree(points)
        k = min(int(options.neighbours), len(points))
        for ring in range(rings):
            _, nbr = tree.query(points[support], k=k, workers=-1)
            if ring == 0 and return_neighbours:
                first = nbr.astype(_index_dtype(len(points)))
            support = np.union1d(support, np.asarray(nbr, dtype=np.int64).ravel())
    return (support, first) if return_neighbours else support


def refine_normals(
    points: np.ndarray,
    normals: np.ndarray,
    options: RefineOptions,
    tree: cKDTree | None = None,
    at: np.ndarray | None = None,
    neighbours: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, float]]:
    """Refines stitched normals with the guided fit (see the module docstring).

    Args:
        points: (N, 3) finite coordinates (the cloud the normals belong to).
        normals: (N, 3) unit stitched normals.
        options: :class:`RefineOptions`; ``mode="none"`` returns the normals unchanged.
        tree: a cKDTree of ``points`` when the caller already has one.
        at: optional (Q,) indices: refine only these points. The normals then need to be
            finite only on :func:`refine_support` of ``at`` (NaN elsewhere is fine, e.g.
            a stitch of only the patches that reach those points), and the rows at ``at``
            equal those of refining the whole cloud; the other rows are returned as given.
            Needs ``options.iterations == 1``.
        neighbours: optional, with ``at``: (Q, k) the ``options.neighbours`` nearest points
            of each of the sorted unique ``at`` (``refine_support(..., return_neighbours=
            True)``'s), so they are not queried again: the jet gate's quantile and the
            fitted points' set read them, and without the jet gate they are the fits'
            neighbourhoods. The same rows as the query, so the same result.

    Returns:
        normals: (N, 3) float32 refined unit normals (the input where not refined).
        info: ``{"refined_fraction": share of the refined points (all N, or ``at``) whose
        normal was replaced}``.

    Raises:
        ValueError: mismatched shapes, non-finite normals (on the support of ``at``:
            :class:`IncompleteSupportError`), fewer points than ``neighbours``, indices out
            of range, or ``at`` with several iterations.
    """
    normals = np.asarray(normals)
    if not options.active:
        return normals.astype(np.float32, copy=False), {"refined_fraction": 0.0}
    points = rows_of_three("refine_normals: points", points)
    if normals.shape != points.shape:
        raise ValueError(
            f"refine_normals: points {points.shape} and normals {normals.shape} must both be "
            "(N, 3)"
        )
    n = points.shape[0]
    k = int(options.neighbours)
    if n < k:
        raise ValueError(f"refine_normals: {n} points, fewer than refine.neighbours={k}")
    if tree is None:
        from normalstitch.geometry.knn import build_tree

        tree = build_tree(points)
    order = {"plane": 1, "jet": 2}.get(options.mode, options.order)
    auto = options.mode == "auto"
    # the jet gate needs every point's residual before it can take neighbourhood quantiles
    two_pass = auto and options.gate == "jet"
    if at is None:
        if not np.isfinite(normals).all():
            raise ValueError("refine_normals: normals contain NaN/inf (stitch every point first)")
        query_idx = fit_idx = np.arange(n)
    else:
        if int(options.iterations) != 1:
            raise ValueError("refine_normals: `at` needs refine.iterations == 1, got "
                             f"{options.iterations}")
        query_idx = np.unique(np.asarray(at, dtype=np.int64).ravel())
        if query_idx.size and (query_idx[0] < 0 or query_idx[-1] >= n):
            raise ValueError(f"refine_normals: `at` indices must be in [0, {n}), got "
                             f"[{query_idx[0]}, {query_idx[-1]}]")
        if neighbours is not None and neighbours.shape != (query_idx.size, k):
            raise ValueError(f"refine_normals: neighbours must be ({query_idx.size}, {k}) "
                             f"(the sorted unique `at`'s), got {neighbours.shape}")
        # the jet gate takes its quantile over each query point's neighbours' residuals
        fit_idx = query_idx if not two_pass else np.unique(
            neighbours if neighbours is not None
            else tree.query(points[query_idx], k=k, workers=-1)[1])
    if neighbours is not None and at is None:
        raise ValueError("refine_normals: neighbours are those of `at`; pass `at` too")
    # without the jet gate the fitted points are `at`, whose neighbourhoods are given
    given = neighbours if neighbours is not None and not two_pass else None
    current = normals.astype(np.float32)
    refined_any = np.zeros(n, dtype=bool)
    for _ in range(int(options.iterations)):
        guide = current
        fits = guide.copy()
        statistic = np.full(n, np.inf, dtype=np.float32)
        for chunk, nbr in _neighbour_chunks(points, tree, fit_idx, k, options.chunk_size, given):
            # the fits' neighbourhoods (each point itself included) are the support of `at`
            # (refine_support), checked here rather than queried twice
            if at is not None and not np.isfinite(guide[nbr]).all():
                raise IncompleteSupportError(
                    "refine_normals: normals contain NaN/inf on the refinement support of "
                    f"`at` (the {options.support_rings}-ring of {options.neighbours} "
                    "neighbours); stitch those points first")
            fits[chunk], statistic[chunk] = guided_fit(
                points[chunk], points[nbr], guide[chunk], guide[nbr], options.tau,
                # without auto no statistic is used: skip the jet the jet gate would need
                order, options.gate if auto else "plane")
        if two_pass:
            statistic = _neighbour_quantile(points, tree, statistic, k,
                                            float(options.gate_quantile), query_idx,
                                            options.chunk_size, neighbours)
        take = np.zeros(n, dtype=bool)
        take[query_idx] = statistic[query_idx] < options.threshold if auto else True
        current = np.where(take[:, None], fits, guide)
        refined_any |= take
    return current.astype(np.float32), {
        "refined_fraction": float(refined_any[query_idx].mean()) if query_idx.size else 0.0}


def _index_dtype(n: int) -> type:
    """The smallest index dtype for ``n`` points (int32 below 2**31)."""
    return np.int32 if n < 2**31 else np.int64


def _neighbour_quantile(
    points: np.ndarray, tree: cKDTree, values: np.ndarray, k: int, q: float,
    query_idx: np.ndarray, chunk_size: int, neighbours: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) the ``q`` quantile (lower order statistic) of ``values`` over the k nearest
    neighbours (itself included) of each point of ``query_idx``, +inf at the other points;
    neighbours re-queried per chunk (O(N) memory) unless given ((Q, k), ``query_idx``'s)."""
    rank = int(np.floor(q * (k - 1)))
    out = np.full_like(values, np.inf)
    for chunk, nbr in _neighbour_chunks(points, tree, query_idx, k, chunk_size, neighbours):
        out[chunk] = np.partition(values[nbr], rank, axis=1)[:, rank]
    return out


def _neighbour_chunks(
    points: np.ndarray, tree: cKDTree, idx: np.ndarray, k: int, chunk_size: int,
    given: np.ndarray | None = None,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``idx`` in consecutive pieces of at most ``chunk_size`` (bounds per-chunk memory),
    each with its (c, k) nearest neighbours: the rows of ``given`` ((len(idx), k), ``idx``'s
    neighbours found earlier) or a query of ``tree``."""
    step = int(chunk_size)
    for start in range(0, len(idx), step):
        chunk = idx[start:start + step]
        nbr = (given[start:start + chunk.size] if given is not None
               else tree.query(points[chunk], k=k, workers=-1)[1])
        yield chunk, nbr
