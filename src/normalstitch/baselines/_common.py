"""The base class, input validation and chunked kNN shared by the geometric baselines."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from normalstitch.predictor import Column
from normalstitch.utils.checks import rows_of_three

# Scales of the PCPNet benchmark's classical baselines (neighbour counts).
SCALES: dict[str, int] = {"small": 18, "medium": 112, "large": 450}
# Float64 numbers per working chunk (neighbour coordinates or design matrices): ~64 MB.
_CHUNK_BUDGET = 1 << 23


class Baseline:
    """What every geometric baseline shares: ``name`` and the predictor signature.

    Subclasses set ``self.name`` and implement ``predict(points, query_idx) -> (Q, 3)``.
    """

    name: str

    def predict(self, points: Any, query_idx: Any = None) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def columns(self, points: np.ndarray, query_idx: np.ndarray) -> list[Column]:
        """One :class:`~normalstitch.predictor.Column`: ``predict`` timed on the queries."""
        t0 = time.perf_counter()
        normals = self.predict(points, query_idx)
        return [Column(self.name, normals, time.perf_counter() - t0, int(len(query_idx)))]


def resolve_k(k: int | str, method: str) -> tuple[int, str]:
    """Returns ``(k, name)`` for a neighbour count or a scale name of :data:`SCALES`."""
    if isinstance(k, str):
        if k not in SCALES:
            raise ValueError(f"{method}: unknown scale {k!r}; use one of {list(SCALES)} or an int")
        k = SCALES[k]
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"{method}: k must be a positive int or a scale name, got {k!r}")
    scale = {v: s for s, v in SCALES.items()}.get(int(k), f"k{int(k)}")
    return int(k), f"{method}_{scale}"


def check_inputs(points: Any, query_idx: Any, k: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validates a cloud and a query subset.

    Args:
        points: (N, 3) coordinates.
        query_idx: (Q,) integer indices into ``points`` or ``None`` for all points.
        k: neighbours per query.
        name: predictor name for messages.

    Returns:
        ``points (N, 3) float64`` and ``query_idx (Q,) int64``.
    """
    pts = rows_of_three(f"{name}: points", points, np.float64)
    if not np.isfinite(pts).all():
        raise ValueError(
            f"{name}: points contain {int((~np.isfinite(pts)).any(1).sum())} non-finite rows"
        )
    n = pts.shape[0]
    if k > n:
        raise ValueError(f"{name}: needs k={k} neighbours but the cloud has only N={n} points")
    if query_idx is None:
        return pts, np.arange(n, dtype=np.int64)
    q = np.asarray(query_idx)
    if q.ndim != 1 or not np.issubdtype(q.dtype, np.integer):
        raise ValueError(
            f"{name}: query_idx must be a (Q,) integer array, got {q.dtype} {q.shape}"
        )
    if q.size and (q.min() < 0 or q.max() >= n):
        raise ValueError(f"{name}: query_idx must lie in [0, {n}), got [{q.min()}, {q.max()}]")
    return pts, q.astype(np.int64)


def neighbourhood_chunks(
    points: np.ndarray, query_idx: np.ndarray, k: int, per_query: int
) -> Iterator[tuple[slice, np.ndarray]]:
    """Yields ``(slice into query_idx, neighbours (C, k, 3) float64)`` chunk by chunk.

    Args:
        points: (N, 3) float64 cloud.
        query_idx: (Q,) int64 queries.
        k: neighbours per query (the query point itself is the first).
        per_query: float64 numbers the caller allocates per query and neighbour, used to
            size chunks so memory stays bounded for any Q.
    """
    tree = cKDTree(points)
    chunk = max(1, _CHUNK_BUDGET // (k * per_query))
    for start in range(0, len(query_idx), chunk):
        sl = slice(start, start + chunk)
        _, nbr = tree.query(points[query_idx[sl]], k=k, workers=-1)
        yield sl, points[np.asarray(nbr).reshape(-1, k)]


def covariance_eigen(nbrs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each neighbourhood's covariance eigen-decomposition (the unweighted plane fit of
    :func:`normalstitch.geometry.fitting.weighted_plane_fit`).

    Args:
        nbrs: (C, k, 3) neighbour coordinates.

    Returns:
        ``(eigenvalues (C, 3) ascending, >= 0; eigenvectors (C, 3, 3))``, column ``j`` the
        eigenvector of the ``j``-th smallest eigenvalue.
    """
    import torch

    from normalstitch.geometry.fitting import weighted_plane_fit

    rel = torch.from_numpy(np.ascontiguousarray(nbrs))
    _, evals, frames = weighted_plane_fit(rel, torch.ones(rel.shape[:-1], dtype=rel.dtype))
    return evals.numpy(), frames.numpy()


def covariance_frames(nbrs: np.ndarray) -> np.ndarray:
    """(C, 3, 3) eigenvectors of :func:`covariance_eigen`, ascending eigenvalue."""
    return covariance_eigen(nbrs)[1]
