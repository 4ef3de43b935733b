"""Guided refinement: a weighted plane or jet fit whose weights come from stitched normals.

Every point's ``k`` nearest neighbours are weighted by how well their stitched normals
agree with its own, ``w_ij = exp(-(1 - |n_i . n_j|) / tau)``, and a weighted plane or
second-order jet through them gives the refined normal; ``mode="auto"`` refines only where
a clean-surface statistic (``gate``: ``plane`` or ``jet``) is below ``threshold``. Where the
jet gate finds a noisy region instead, the optional wide fit (``wide_neighbours``) fits a jet
over many more neighbours in the frame of the mean stitched normal (with learned weights when
given a wide fit head, :mod:`normalstitch.models.wide_head`). Why the weights keep
edges sharp, what the two gates measure, and the cost: docs/stitching.md, "Guided
refinement" and "The wide fit on noisy regions". Vectorised over chunks of points (one
cKDTree query per chunk, the batched fits of :mod:`normalstitch.geometry.fitting`), so
memory is O(N + chunk * k); :func:`guided_fit_naive` and :func:`wide_fit_naive` are the
per-point references of the tests.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol

import numpy as np
import torch
from scipy.spatial import cKDTree

from normalstitch.geometry.fitting import (
    JET_RIDGE,
    MIN_JET_NEIGHBOURS,
    agreement_log_weights,
    jet_or_plane,
    mean_normal_frames,
    oriented_jet,
    weighted_jet_fit_naive,
    weighted_plane_fit,
)
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.checks import rows_of_three

__all__ = [
    "IncompleteSupportError",
    "WideFit",
    "guided_fit",
    "refine_normals",
    "refine_support",
    "wide_fit",
]


class WideFit(Protocol):
    """What the wide stage calls instead of :func:`wide_fit` when given a head
    (:class:`~normalstitch.models.wide_head.WideFitHead`): the same arguments but the frame
    size and temperature, the same contract."""

    def fit(self, points_i: np.ndarray, neighbours: np.ndarray, normals_i: np.ndarray,
            neighbour_normals: np.ndarray) -> np.ndarray: ...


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


def wide_fit(
    points_i: np.ndarray,
    neighbours: np.ndarray,
    normals_i: np.ndarray,
    neighbour_normals: np.ndarray,
    frame_neighbours: int,
    tau: float,
) -> np.ndarray:
    """The wide fit of a chunk of points on a noisy region (vectorised).

    A jet over all ``neighbours``, weighted by normal agreement with the point's own
    stitched normal (as :func:`guided_fit`), in the frame of the sign-aligned mean normal
    of its ``frame_neighbours`` nearest neighbours: on noise that mean is a steadier height
    axis than the point's own normal or the covariance of a wide neighbourhood. Float32 on
    neighbourhoods moved to the point and scaled to unit RMS radius, as :func:`guided_fit`.

    Args:
        points_i: (C, 3) the points.
        neighbours: (C, k, 3) their neighbours' positions, nearest first (the point itself
            included).
        normals_i: (C, 3) their current unit normals (the guide).
        neighbour_normals: (C, k, 3) the neighbours' current unit normals.
        frame_neighbours: how many of the nearest neighbours' normals give the frame.
        tau: weight temperature.

    Returns:
        (C, 3) float32 unit normals, signed to agree with ``normals_i``; the frame's normal
        where the weights leave fewer than :data:`~normalstitch.geometry.fitting.
        MIN_JET_NEIGHBOURS` effective neighbours (the jet is then underdetermined).
    """
    tiny = np.finfo(np.float32).tiny
    rel = np.asarray(neighbours, np.float32) - np.asarray(points_i, np.float32)[:, None, :]
    radius = np.sqrt((rel * rel).sum(axis=2).mean(axis=1))
    rel /= np.maximum(radius, tiny)[:, None, None]
    guide = torch.from_numpy(np.asarray(normals_i, np.float32))
    near = torch.from_numpy(np.asarray(neighbour_normals, np.float32))
    # the same frame and orientation as the learned wide fit (models/wide_head.py)
    frames = mean_normal_frames(guide, near, frame_neighbours)
    weights = torch.exp(agreement_log_weights(guide, near, tau))
    normal, _ = oriented_jet(torch.from_numpy(rel), weights, frames, guide)
    return normal.numpy()


def wide_fit_naive(
    points: np.ndarray, normals: np.ndarray, at: np.ndarray, k: int, frame_neighbours: int,
    tau: float,
) -> np.ndarray:
    """Per-point reference of :func:`wide_fit` at the points ``at`` (tests only).

    Brute-force neighbours and the frame built by hand, per point; the jet is
    :func:`~normalstitch.geometry.fitting.weighted_jet_fit_naive` (float64 ``lstsq``).

    Returns:
        (len(at), 3) unit normals signed to agree with ``normals[at]``.
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    out = np.zeros((len(at), 3))
    for row, i in enumerate(at):
        nb = np.argsort(np.linalg.norm(points - points[i], axis=1), kind="stable")[:k]
        guide = normals[i]
        mean = sum(nj if nj @ guide >= 0 else -nj for nj in normals[nb[:frame_neighbours]])
        axis = mean / np.linalg.norm(mean)
        helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        first = np.cross(axis, helper)
        first /= np.linalg.norm(first)
        frame = np.stack([axis, np.cross(axis, first), first], axis=1)
        w = np.array([np.exp(-(1.0 - min(abs(guide @ normals[j]), 1.0)) / tau) for j in nb])
        n = weighted_jet_fit_naive((points[nb] - points[i])[None], w[None], frame[None])[0][0]
        out[row] = n if n @ guide >= 0 else -n
    return out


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
    their neighbours too, and the wide fit reads that statistic at each of its
    ``wide_neighbours`` (:attr:`RefineOptions.support_ring_sizes`). Where every point of the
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
    sizes = options.support_ring_sizes
    first = None
    if sizes:
        if tree is None:
            from normalstitch.geometry.knn import build_tree

            tree = build_tree(points)
        for ring, size in enumerate(sizes):
            size = min(int(size), len(points))
            _, nbr = tree.query(points[support], k=size, workers=-1)
            nbr = np.asarray(nbr, dtype=np.int64).reshape(len(support), size)
            if ring == 0 and return_neighbours:
                # the fit's own neighbours: the nearest `neighbours` of a wider first ring
                first = nbr[:, :min(int(options.neighbours), len(points))].astype(
                    _index_dtype(len(points)))
            support = np.union1d(support, nbr.ravel())
    return (support, first) if return_neighbours else support


def refine_normals(
    points: np.ndarray,
    normals: np.ndarray,
    options: RefineOptions,
    tree: cKDTree | None = None,
    at: np.ndarray | None = None,
    neighbours: np.ndarray | None = None,
    wide_head: WideFit | None = None,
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
        wide_head: with the wide fit on, the learned weights that replace its hand-set
            ones (a :class:`~normalstitch.models.wide_head.WideFitHead`, or anything with
            its ``fit`` method); the head brings its own frame size and temperature, so
            ``wide_frame_neighbours`` and ``wide_tau`` are then unused. None: the hand-set
            :func:`wide_fit`.

    Returns:
        normals: (N, 3) float32 refined unit normals (the input where not refined).
        info: ``{"refined_fraction": share of the refined points (all N, or ``at``) whose
        normal the guided fit replaced}``, with the wide fit also ``"wide_fraction"``, the
        share the wide fit replaced.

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
        query_idx = fit_idx = gate_idx = np.arange(n)
        wide_neighbours = None  # the wide stage queries them in chunks (O(N) memory)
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
        # the jet gate takes its quantile over each query point's neighbours' residuals,
        # and the wide fit's noise test reads that quantile at each of its neighbours
        # (queried once: the wide stage reuses the rows of the points it fits)
        wide_neighbours = None if not options.wide else tree.query(
            points[query_idx], k=min(int(options.wide_neighbours), n), workers=-1)[1].reshape(
                query_idx.size, -1)
        gate_idx = query_idx if not options.wide else np.union1d(query_idx, wide_neighbours)
        fit_idx = query_idx if not two_pass else np.unique(
            neighbours if neighbours is not None and not options.wide
            else tree.query(points[gate_idx], k=k, workers=-1)[1])
    if neighbours is not None and at is None:
        raise ValueError("refine_normals: neighbours are those of `at`; pass `at` too")
    # without the jet gate the fitted points are `at`, whose neighbourhoods are given
    given = neighbours if neighbours is not None and not two_pass else None
    current = normals.astype(np.float32)
    refined_any = np.zeros(n, dtype=bool)
    wide_any = np.zeros(n, dtype=bool)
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
                                            float(options.gate_quantile), gate_idx,
                                            options.chunk_size,
                                            None if options.wide else neighbours)
        take = np.zeros(n, dtype=bool)
        take[query_idx] = statistic[query_idx] < options.threshold if auto else True
        current = np.where(take[:, None], fits, guide)
        refined_any |= take
        if options.wide:
            left = ~take[query_idx]
            wide_any |= _wide_stage(points, tree, guide, statistic, query_idx[left], options,
                                    current, None if wide_neighbours is None
                                    else wide_neighbours[left], wide_head)
    info = {"refined_fraction": float(refined_any[query_idx].mean()) if query_idx.size else 0.0}
    if options.wide:
        info["wide_fraction"] = float(wide_any[query_idx].mean()) if query_idx.size else 0.0
    return current.astype(np.float32), info


def _wide_stage(
    points: np.ndarray, tree: cKDTree, guide: np.ndarray, statistic: np.ndarray,
    candidates: np.ndarray, options: RefineOptions, out: np.ndarray,
    given: np.ndarray | None = None, head: WideFit | None = None,
) -> np.ndarray:
    """The wide fit at the ``candidates`` (points the clean-surface test left alone) whose
    ``wide_neighbours`` nearest points' gate ``statistic`` has a median (the lower middle
    order statistic) of at least ``wide_threshold``: written into ``out``'s rows. Chunks
    hold about as many neighbours as the fit's (``chunk_size * neighbours``), so memory
    stays bounded whatever ``wide_neighbours`` is; ``given``: the candidates' (C, k) nearest
    points, found earlier, instead of a query; ``head``: learned weights instead of the
    hand-set ones (:func:`refine_normals`). Returns the (N,) mask of the rows fitted."""
    n = points.shape[0]
    kw = min(int(options.wide_neighbours), n)
    rank = (kw - 1) // 2
    chunk_size = max(1, int(options.chunk_size) * int(options.neighbours) // kw)
    fitted = np.zeros(n, dtype=bool)
    # the median (order statistic `rank` of kw) is >= the threshold exactly when at most
    # `rank` of the kw values are below it: a count, a tenth of np.partition's time (a NaN
    # is not below, as np.partition sorts it last; the jet gate's statistic has none: inf
    # where a jet is underdetermined)
    at_least = ~(statistic < options.wide_threshold)
    for chunk, nbr in _neighbour_chunks(points, tree, candidates, kw, chunk_size, given):
        nbr = np.asarray(nbr).reshape(len(chunk), kw)
        noisy = at_least[nbr].sum(axis=1, dtype=np.int32) >= kw - rank
        if noisy.any():
            rows, near = chunk[noisy], nbr[noisy]
            if head is not None:
                out[rows] = head.fit(points[rows], points[near], guide[rows], guide[near])
            else:
                out[rows] = wide_fit(points[rows], points[near], guide[rows], guide[near],
                                     min(int(options.wide_frame_neighbours), kw),
                                     float(options.wide_tau))
            fitted[rows] = True
    return fitted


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
