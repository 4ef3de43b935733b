"""k-nearest-neighbour queries on a scipy cKDTree (all cores via ``workers=-1``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from normalstitch.utils.checks import rows_of_three

__all__ = ["build_tree", "knn"]


def _check_points(name: str, points: np.ndarray) -> np.ndarray:
    points = rows_of_three(name, points)
    if not np.isfinite(points).all():
        raise ValueError(f"{name}: contains NaN or inf coordinates; drop those points first")
    return points


def build_tree(points: np.ndarray) -> cKDTree:
    """Build the kd-tree used by :func:`knn` (build once per cloud, query many times).

    Args:
        points: (N, 3) finite coordinates.

    Returns:
        A ``scipy.spatial.cKDTree`` over ``points``.
    """
    points = _check_points("build_tree points", points)
    # balanced_tree=False builds much faster (sliding midpoint) with near-equal query speed
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def knn(
    points: np.ndarray, queries: np.ndarray, k: int, tree: cKDTree | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest points of ``points`` to every query, nearest first.

    Args:
        points: (N, 3) cloud searched in.
        queries: (Q, 3) query positions.
        k: neighbours per query, ``1 <= k <= N``.
        tree: optional prebuilt :func:`build_tree` of ``points`` (must match ``points``).

    Returns:
        ``(dist, idx)``: (Q, k) float32 Euclidean distances and (Q, k) int64 indices into
        ``points``, sorted by increasing distance.
    """
    points = _check_points("knn points", points)
    queries = _check_points("knn queries", queries)
    n = points.shape[0]
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"knn: k must be a positive integer, got {k!r}")
    if k > n:
        raise ValueError(
            f"knn: k={k} neighbours requested but the cloud has only N={n} points; "
            "lower k (the patch size) or use a denser cloud"
        )
    if tree is None:
        tree = build_tree(points)
    elif tree.n != n:
        raise ValueError(f"knn: tree was built on {tree.n} points but points has N={n}")
    if queries.shape[0] == 0:
        return np.zeros((0, k), np.float32), np.zeros((0, k), np.int64)
    # a list for k keeps 2D outputs even when k == 1
    dist, idx = tree.query(queries, k=[*range(1, k + 1)], workers=-1)
    return dist.astype(np.float32, copy=False), idx.astype(np.int64, copy=False)


def knn_naive(
    points: np.ndarray, queries: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force reference for :func:`knn` (O(QN) memory per query; tests only).

    Args:
        points: (N, 3) cloud.
        queries: (Q, 3) query positions.
        k: neighbours per query.

    Returns:
        (Q, k) float32 distances and (Q, k) int64 indices, nearest first.
    """
    points = np.asarray(points, np.float64)
    dist = np.zeros((len(queries), k), np.float32)
    idx = np.zeros((len(queries), k), np.int64)
    for i, q in enumerate(np.asarray(queries, np.float64)):
        d = np.linalg.norm(points - q, axis=1)
        order = np.argsort(d, kind="stable")[:k]
        dist[i], idx[i] = d[order], order
    return dist, idx
