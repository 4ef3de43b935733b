"""Jet normals (Cazals & Pouget): least-squares n-jet (polynomial height field) fit."""

from __future__ import annotations

from typing import Any

import numpy as np

from normalstitch.baselines._common import (
    Baseline,
    check_inputs,
    covariance_frames,
    neighbourhood_chunks,
    resolve_k,
)


def monomial_exponents(order: int) -> list[tuple[int, int]]:
    """Exponents ``(i, j)`` of ``x^i y^j`` with ``i + j <= order``: 1, x, y, x^2, xy, y^2, ...

    The linear terms are always at positions 1 (x) and 2 (y).
    """
    return [(d - j, j) for d in range(order + 1) for j in range(d + 1)]


def local_heights(nbrs: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Neighbourhoods in their PCA frame, scaled to unit radius for conditioning.

    Args:
        nbrs: (C, k, 3) neighbour coordinates.
        origin: (C, 3) the query points (the jet is fitted at them).

    Returns:
        ``local (C, k, 3)`` coordinates ``(x, y, z)`` with ``z`` along the least-variance
        axis, divided by the largest ``|(x, y)|`` (one factor for all three, so slopes keep
        their value), and ``frames (C, 3, 3)`` whose columns are the x, y, z axes.
    """
    frames = covariance_frames(nbrs)[:, :, ::-1]  # largest variance first, normal last
    local = np.einsum("cki,cij->ckj", nbrs - origin[:, None, :], frames)
    radius = np.sqrt((local[:, :, :2] ** 2).sum(-1)).max(axis=1)
    radius = np.where(radius > 0, radius, 1.0)
    return local / radius[:, None, None], frames


class JetNormals(Baseline):
    """Normal of a least-squares n-jet fitted in the local PCA frame.

    ``z = sum a_ij x^i y^j`` (``i + j <= order``) is fitted to the neighbours, with the query
    point at the origin; the normal there is ``normalise(-a_10, -a_01, 1)`` mapped back to
    world coordinates.

    Args:
        k: neighbours per point, or a scale name of :data:`SCALES`.
        order: polynomial degree (2 = the benchmark's jet; 1 = plane fit).
    """

    def __init__(self, k: int | str, order: int = 2) -> None:
        self.k, self.name = resolve_k(k, "jet")
        if isinstance(order, bool) or not isinstance(order, int) or order < 1:
            raise ValueError(f"{self.name}: order must be an int >= 1, got {order!r}")
        self.order = order
        self.exponents = monomial_exponents(order)
        if self.k < len(self.exponents):
            raise ValueError(
                f"{self.name}: an order-{order} jet has {len(self.exponents)} coefficients "
                f"and needs k >= {len(self.exponents)}, got k={self.k}"
            )

    def __repr__(self) -> str:
        return f"JetNormals(k={self.k}, order={self.order})"

    def predict(self, points: Any, query_idx: Any = None) -> np.ndarray:
        """Estimates unoriented unit normals.

        Args:
            points: (N, 3) cloud.
            query_idx: (Q,) int64 indices of the points to estimate, ``None`` for all.

        Returns:
            (Q, 3) float32 unit normals (sign arbitrary).

        Raises:
            ValueError: on bad shapes, out-of-range queries or ``k > N``.
        """
        pts, q = check_inputs(points, query_idx, self.k, self.name)
        out = np.empty((len(q), 3), dtype=np.float32)
        ex = np.array(self.exponents)
        for sl, nbrs in neighbourhood_chunks(pts, q, self.k, per_query=len(ex) + 6):
            local, frames = local_heights(nbrs, pts[q[sl]])
            x, y, z = local[..., 0:1], local[..., 1:2], local[..., 2]
            design = x ** ex[:, 0] * y ** ex[:, 1]  # (C, k, M)
            coef = _batched_lstsq(design, z)
            n_local = np.stack([-coef[:, 1], -coef[:, 2], np.ones(len(coef))], axis=-1)
            n = np.einsum("cij,cj->ci", frames, n_local)
            out[sl] = n / np.linalg.norm(n, axis=-1, keepdims=True)
        return out


def _batched_lstsq(design: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Least-squares coefficients for a batch: (C, k, M), (C, k) -> (C, M).

    Normal equations are fast and well conditioned here (coordinates scaled to the unit
    disc); a degenerate neighbourhood (e.g. collinear points) makes them singular, and
    then the whole chunk falls back to the pseudo-inverse.
    """
    gram = np.einsum("ckm,ckn->cmn", design, design)
    rhs = np.einsum("ckm,ck->cm", design, z)
    try:
        return np.linalg.solve(gram, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("cmk,ck->cm", np.linalg.pinv(design), z)


def jet_normals_naive(points: Any, k: int, order: int = 2, query_idx: Any = None) -> np.ndarray:
    """Point-by-point reference of :meth:`JetNormals.predict` (brute-force kNN; slow)."""
    pts = np.asarray(points, dtype=np.float64)
    q = np.arange(len(pts)) if query_idx is None else np.asarray(query_idx)
    out = np.empty((len(q), 3), dtype=np.float32)
    exps = monomial_exponents(order)
    for row, i in enumerate(q):
        nbrs = pts[np.argsort(((pts - pts[i]) ** 2).sum(1), kind="stable")[:k]]
        vecs = np.linalg.eigh(np.cov(nbrs.T, bias=True))[1]
        axes = vecs[:, ::-1]
        local = (nbrs - pts[i]) @ axes
        local /= max(np.hypot(local[:, 0], local[:, 1]).max(), 1e-300)
        design = np.stack([local[:, 0] ** a * local[:, 1] ** b for a, b in exps], axis=1)
        coef = np.linalg.lstsq(design, local[:, 2], rcond=None)[0]
        n = axes @ np.array([-coef[1], -coef[2], 1.0])
        out[row] = n / np.linalg.norm(n)
    return out
