"""Jet normals (Cazals & Pouget): least-squares n-jet (polynomial height field) fit."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from normalstitch.baselines._common import (
    Baseline,
    check_inputs,
    covariance_frames,
    neighbourhood_chunks,
    resolve_k,
)
from normalstitch.geometry.fitting import monomial_exponents, weighted_jet_fit

#: Relative ridge of the baseline's normal equations (float64): it changes no normal of a
#: regular neighbourhood and keeps singular ones solvable.
_RIDGE = 1e-12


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
        for sl, nbrs in neighbourhood_chunks(pts, q, self.k, per_query=len(self.exponents) + 6):
            rel = torch.from_numpy(nbrs - pts[q[sl]][:, None, :])
            ones = torch.ones(rel.shape[:-1], dtype=rel.dtype)
            frames = torch.from_numpy(covariance_frames(nbrs))  # columns: normal, minor, major
            # float64 and a ridge far below rounding: a plain least-squares jet, solvable
            # also for degenerate (e.g. collinear) neighbourhoods
            normal, _ = weighted_jet_fit(rel, ones, frames, order=self.order, ridge=_RIDGE)
            out[sl] = normal.numpy()
        return out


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
