"""PCA normals: the direction of least variance of the k nearest neighbours."""

from __future__ import annotations

from typing import Any

import numpy as np

from normalstitch.baselines._common import (
    Baseline,
    check_inputs,
    covariance_eigen,
    covariance_frames,
    neighbourhood_chunks,
    resolve_k,
)


class PCANormals(Baseline):
    """Classical PCA normal estimation at one scale.

    Args:
        k: neighbours per point (the point included), or a scale name of :data:`SCALES`
            (``"small"`` 18, ``"medium"`` 112, ``"large"`` 450).
    """

    def __init__(self, k: int | str) -> None:
        self.k, self.name = resolve_k(k, "pca")
        if self.k < 3:
            raise ValueError(f"{self.name}: a plane needs k >= 3 neighbours, got {self.k}")

    def __repr__(self) -> str:
        return f"PCANormals(k={self.k})"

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
        for sl, nbrs in neighbourhood_chunks(pts, q, self.k, per_query=6):
            out[sl] = covariance_frames(nbrs)[:, :, 0]
        return out


def pca_normals_naive(points: Any, k: int, query_idx: Any = None) -> np.ndarray:
    """Point-by-point reference of :meth:`PCANormals.predict` (brute-force kNN; slow)."""
    pts = np.asarray(points, dtype=np.float64)
    q = np.arange(len(pts)) if query_idx is None else np.asarray(query_idx)
    out = np.empty((len(q), 3), dtype=np.float32)
    for row, i in enumerate(q):
        nbrs = pts[np.argsort(((pts - pts[i]) ** 2).sum(1), kind="stable")[:k]]
        cov = np.cov(nbrs.T, bias=True)
        out[row] = np.linalg.eigh(cov)[1][:, 0]
    return out


def surface_variation(points: Any, k: int = 16) -> np.ndarray:
    """Per-point curvature as PDAL's ``filters.normal`` and CloudCompare define it: the
    surface variation ``l0 / (l0 + l1 + l2)`` of the k-neighbourhood covariance (0 on a
    plane, 1/3 for isotropic scatter).

    Args:
        points: (N, 3) finite coordinates.
        k: neighbours per point (the point included).

    Returns:
        (N,) float32 in [0, 1/3].
    """
    pts, q = check_inputs(points, None, k, "surface_variation")
    out = np.empty(len(q), dtype=np.float32)
    for sl, nbrs in neighbourhood_chunks(pts, q, k, per_query=6):
        evals, _ = covariance_eigen(nbrs)
        total = evals.sum(axis=1)
        out[sl] = np.where(total > 0, evals[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    return out
