"""Guided refinement: a weighted plane or jet fit whose weights come from stitched normals.

After stitching, every point ``i`` has a normal ``n_i``. Its ``k`` nearest neighbours ``j``
(itself included) are weighted by how well their stitched normals agree with its own,

    w_ij = exp(-(1 - |n_i . n_j|) / tau),

and a weighted least-squares surface through them gives the refined normal: a plane (the
smallest eigenvector of the weighted covariance) or a second-order jet (the height function
``z = c0 + a x + b y + c x^2 + d xy + e y^2`` in the plane's frame, normal ``(-a, -b, 1)``
at the point). Neighbours across a sharp edge carry other normals, so they drop out and the
edge stays sharp; on a clean surface the fit is more precise than the network. On noisy
points it is worse (the fit follows the noise), so ``mode="auto"`` refines only where the
weighted fit says the surface is clean, by one of two statistics (``gate``):

- ``plane``: the plane fit's RMS off-plane residual over its RMS in-plane spread,
  ``sqrt(l0 / (l1 + l2))`` with ``l0 <= l1 <= l2`` the weighted covariance's eigenvalues.
  Curvature raises it as noise does, so clean but curved points can fail it.
- ``jet``: a local noise level: the ``gate_quantile`` quantile, over the point's
  ``neighbours``, of the jet fits' weighted RMS residuals (each over its neighbourhood's
  weighted RMS in-plane radius). A jet follows curvature, so on a clean surface only
  third-order terms are left (about 0.01 at 16 neighbours of a 100k-point cloud) while
  0.5 % noise already gives about 0.1. The quantile over the neighbours matters: at a
  clean sharp edge a point's own residual is high (neighbours across the edge), yet most
  of its neighbours sit on clean faces, and edge points are where refinement gains most.

A point is refined where its statistic is below ``threshold``.

Everything is vectorised over chunks of points (one cKDTree query per chunk, the batched
fits of :mod:`normalstitch.geometry.fitting`), so memory is O(N + chunk * k) and a
10-million-point cloud streams through. :func:`guided_fit_naive` is the per-point reference used by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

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
from normalstitch.utils.checks import rows_of_three

__all__ = [
    "REFINE_GATES",
    "REFINE_MODES",
    "IncompleteSupportError",
    "RefineOptions",
    "guided_fit",
    "guided_fit_naive",
    "refine_normals",
    "refine_support",
]

#: ``none``: stitched normals as they are; ``plane`` / ``jet``: the guided fit of that order at
#: every point; ``auto``: the guided fit of order ``order`` where the clean-surface test passes.
REFINE_MODES = ("none", "plane", "jet", "auto")

#: statistics of ``auto``'s clean-surface test (module docstring).
REFINE_GATES = ("plane", "jet")



@dataclass(frozen=True)
class RefineOptions:
    """Settings of the guided refinement (the ``refine`` node of the inference config).

    The field defaults equal ``conf/stitch/default.yaml`` (where they were chosen) except
    ``mode``, which is ``"none"`` here so that a checkpoint without a ``refine`` block (one
    written before refinement existed) keeps its behaviour.

    Attributes:
        mode: one of :data:`REFINE_MODES`.
        neighbours: k nearest neighbours of each point (itself included).
        tau: temperature of the normal-agreement weights (smaller: stricter).
        threshold: ``auto`` refines points whose gate statistic is below this.
        order: fit order used by ``auto``: 1 (plane) or 2 (jet).
        gate: ``auto``'s clean-surface statistic, one of :data:`REFINE_GATES`. ``"plane"``
            (the plane fit's residual ratio) is the default so that checkpoints saved before
            the jet gate existed keep their behaviour.
        gate_quantile: the ``jet`` gate's quantile of the neighbours' residuals.
        iterations: fits in a row, each guided by the previous one's normals.
        chunk_size: points per batched fit (bounds memory).
    """

    mode: str = "none"
    neighbours: int = 16
    tau: float = 0.05
    threshold: float = 0.15
    order: int = 2
    gate: str = "plane"
    gate_quantile: float = 0.25
    iterations: int = 1
    chunk_size: int = 65536

    def __post_init__(self) -> None:
        if self.mode not in REFINE_MODES:
            raise ValueError(f"refine.mode must be one of {REFINE_MODES}, got {self.mode!r}")
        if isinstance(self.neighbours, bool) or int(self.neighbours) < 3:
            raise ValueError(f"refine.neighbours must be >= 3, got {self.neighbours!r}")
        if not float(self.tau) > 0.0:
            raise ValueError(f"refine.tau must be > 0, got {self.tau!r}")
        if not float(self.threshold) >= 0.0:
            raise ValueError(f"refine.threshold must be >= 0, got {self.threshold!r}")
        if self.order not in (1, 2):
            raise ValueError(f"refine.order must be 1 (plane) or 2 (jet), got {self.order!r}")
        if self.gate not in REFINE_GATES:
            raise ValueError(f"refine.gate must be one of {REFINE_GATES}, got {self.gate!r}")
        if not 0.0 <= float(self.gate_quantile) <= 1.0:
            raise ValueError(
                f"refine.gate_quantile must be in [0, 1], got {self.gate_quantile!r}")
        if isinstance(self.iterations, bool) or int(self.iterations) < 1:
            raise ValueError(f"refine.iterations must be >= 1, got {self.iterations!r}")
        if isinstance(self.chunk_size, bool) or int(self.chunk_size) < 1:
            raise ValueError(f"refine.chunk_size must be >= 1, got {self.chunk_size!r}")

    @classmethod
    def from_config(cls, cfg: Any) -> RefineOptions:
        """From a mapping (config node or checkpoint block), a mode name, or None ("none").

        Unknown keys are an error, so a misspelt setting is not silently ignored.
        """
        if cfg is None:
            return cls()
        if isinstance(cfg, RefineOptions):
            return cfg
        if isinstance(cfg, str):
            return cls(mode=cfg)
        values = dict(cfg)
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(
                f"refine: unknown keys {unknown}; known: {sorted(cls.__dataclass_fields__)}"
            )
        return cls(**values)

    def with_mode(self, mode: str | None) -> RefineOptions:
        """These settings with another mode (``None`` keeps this one)."""
        return self if mode is None else replace(self, mode=mode)

    @property
    def active(self) -> bool:
        """Whether refinement changes anything."""
        return self.mode != "none"

    @property
    def support_rings(self) -> int:
        """Rings of ``neighbours`` nearest points a refined normal depends on: 0 when
        inactive; per iteration 2 for ``auto`` with the jet gate (a quantile of the
        neighbours' residuals, each fitted over its own neighbours), else 1."""
        if not self.active:
            return 0
        per_iteration = 2 if self.mode == "auto" and self.gate == "jet" else 1
        return per_iteration * int(self.iterations)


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
        gate: which clean-surface statistic to return (:data:`REFINE_GATES`).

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
) -> np.ndarray:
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

    Returns:
        (S,) sorted unique int64 indices, ``at`` included (``at`` itself when inactive).
    """
    points = rows_of_three("refine_support: points", points)
    support = np.unique(np.asarray(at, dtype=np.int64).ravel())
    if support.size and (support[0] < 0 or support[-1] >= len(points)):
        raise ValueError(f"refine_support: indices must be in [0, {len(points)}), got "
                         f"[{support[0]}, {support[-1]}]")
    rings = options.support_rings
    if rings:
        if tree is None:
            from normalstitch.geometry.knn import build_tree

            tree = build_tree(points)
        k = min(int(options.neighbours), len(points))
        for _ in range(rings):
            _, nbr = tree.query(points[support], k=k, workers=-1)
            support = np.union1d(support, np.asarray(nbr, dtype=np.int64).ravel())
    return support


def refine_normals(
    points: np.ndarray,
    normals: np.ndarray,
    options: RefineOptions,
    tree: cKDTree | None = None,
    at: np.ndarray | None = None,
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
        support = refine_support(points, at, options, tree)
        if not np.isfinite(normals[support]).all():
            raise IncompleteSupportError(
                "refine_normals: normals contain NaN/inf on the refinement support of `at` "
                f"(the {options.support_rings}-ring of {options.neighbours} neighbours); "
                "stitch those points first")
        query_idx = np.unique(np.asarray(at, dtype=np.int64).ravel())
        # the jet gate takes its quantile over each query point's neighbours' residuals
        fit_idx = query_idx if not two_pass else np.unique(
            tree.query(points[query_idx], k=k, workers=-1)[1])
    current = normals.astype(np.float32)
    refined_any = np.zeros(n, dtype=bool)
    for _ in range(int(options.iterations)):
        guide = current
        fits = guide.copy()
        statistic = np.full(n, np.inf, dtype=np.float32)
        for chunk in _index_chunks(fit_idx, options.chunk_size):
            _, nbr = tree.query(points[chunk], k=k, workers=-1)
            fits[chunk], statistic[chunk] = guided_fit(
                points[chunk], points[nbr], guide[chunk], guide[nbr], options.tau,
                # without auto no statistic is used: skip the jet the jet gate would need
                order, options.gate if auto else "plane")
        if two_pass:
            statistic = _neighbour_quantile(points, tree, statistic, k,
                                            float(options.gate_quantile), query_idx,
                                            options.chunk_size)
        take = np.zeros(n, dtype=bool)
        take[query_idx] = statistic[query_idx] < options.threshold if auto else True
        current = np.where(take[:, None], fits, guide)
        refined_any |= take
    return current.astype(np.float32), {
        "refined_fraction": float(refined_any[query_idx].mean()) if query_idx.size else 0.0}


def _index_chunks(idx: np.ndarray, chunk_size: int) -> list[np.ndarray]:
    """``idx`` in consecutive pieces of at most ``chunk_size`` (bounds per-chunk memory)."""
    return [idx[start:start + chunk_size] for start in range(0, len(idx), int(chunk_size))]


def _neighbour_quantile(
    points: np.ndarray, tree: cKDTree, values: np.ndarray, k: int, q: float,
    query_idx: np.ndarray, chunk_size: int,
) -> np.ndarray:
    """(N,) the ``q`` quantile (lower order statistic) of ``values`` over the k nearest
    neighbours (itself included) of each point of ``query_idx``, +inf at the other points;
    neighbours re-queried per chunk (O(N) memory)."""
    rank = int(np.floor(q * (k - 1)))
    out = np.full_like(values, np.inf)
    for chunk in _index_chunks(query_idx, chunk_size):
        _, nbr = tree.query(points[chunk], k=k, workers=-1)
        out[chunk] = np.partition(values[nbr], rank, axis=1)[:, rank]
    return out
