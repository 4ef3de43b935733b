"""The cloud fit head on a whole stitched cloud (see :mod:`normalstitch.models.cloud_fit`).

One pass of :meth:`~normalstitch.models.fit_head.FitHead.forward_graph` over the cloud's
kNN graph. The graph is kept (int64, N x k) when it fits :data:`GRAPH_BUDGET` entries and
is otherwise queried chunk by chunk from the cKDTree (twice per iteration), so a
10-million-point cloud needs O(N) memory besides one chunk's edges. A tile of a larger
file (``normalstitch.inference.tiled``) fits only the rows its core needs
(:func:`cloud_fit_rows`), from the stitch of :func:`cloud_fit_support` of them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from normalstitch.models.cloud_fit import cloud_fit_at, head_inputs, support_hops
from normalstitch.models.fit_head import FitHead
from normalstitch.utils.checks import rows_of_three

__all__ = ["GRAPH_BUDGET", "cloud_fit_normals", "cloud_fit_rows", "cloud_fit_support"]

#: Largest kNN graph (entries) kept in memory: 2**25 int64 = 256 MiB (a 500k-point cloud
#: at k = 64); larger clouds re-query their chunks.
GRAPH_BUDGET = 2**25

# Points per cKDTree query when the whole graph is built (bounds scipy's float64 distances).
_QUERY_CHUNK = 2**16


@torch.inference_mode()
def cloud_fit_normals(head: FitHead, points: np.ndarray, normals: np.ndarray,
                      inputs: np.ndarray, tree: cKDTree | None = None,
                      graph_budget: int = GRAPH_BUDGET) -> np.ndarray:
    """The head's normals for every point of a stitched cloud.

    Args:
        head: a :class:`FitHead` built by :func:`~normalstitch.models.cloud_fit.build_cloud_fit`
            (eval mode; on the CPU).
        points: (N, 3) finite coordinates, N >= ``head.k``.
        normals: (N, 3) unit stitched normals (the guides).
        inputs: what the head reads per point: (N,) the stitch's confidence
            (:meth:`PatchStitcher.confidence`), or for a head on network features the (N, P)
            stitched projections (:meth:`PatchStitcher.features`; see
            :func:`~normalstitch.models.cloud_fit.head_inputs`).
        tree: a cKDTree of ``points`` to reuse.
        graph_budget: see :data:`GRAPH_BUDGET`.

    Returns:
        (N, 3) float32 unit normals, signed like ``normals``.

    Raises:
        ValueError: bad shapes, non-finite inputs, or fewer points than ``head.k``.
    """
    points, normals = _checked(head, points, normals, inputs)
    if not np.isfinite(normals).all():
        raise ValueError("cloud_fit: normals must be finite (a partial stitch?)")
    feat, projected = head_inputs(head, torch.from_numpy(np.asarray(inputs)))
    if projected and not torch.isfinite(feat).all():
        raise ValueError("cloud_fit: the stitched features must be finite (a partial stitch?)")
    n, k = points.shape[0], head.k
    if tree is None:
        tree = cKDTree(points)
    work = _offsets(points)
    query = _neighbour_query(tree, points, k)
    if n * k <= graph_budget:
        graph = torch.cat([query(slice(i, i + _QUERY_CHUNK)) for i in range(0, n, _QUERY_CHUNK)])
    else:
        graph = query
    out = head.forward_graph(work, feat, torch.from_numpy(np.asarray(normals, np.float32)),
                             graph, projected=projected)
    return out["normal"].numpy()


def cloud_fit_support(head: FitHead, points: np.ndarray, rows: np.ndarray,
                      tree: cKDTree | None = None) -> np.ndarray:
    """(S,) sorted unique indices of every point whose stitched normal the head's output at
    ``rows`` reads (:func:`~normalstitch.models.cloud_fit.support_hops` rings of its
    ``k`` nearest points), ``rows`` included."""
    if tree is None:
        tree = cKDTree(points)
    support = np.unique(np.asarray(rows, np.int64))
    for _ in range(support_hops(head)):
        _, idx = tree.query(points[support], k=head.k, workers=-1)
        support = np.union1d(support, np.asarray(idx, np.int64).ravel())
    return support


@torch.inference_mode()
def cloud_fit_rows(head: FitHead, points: np.ndarray, normals: np.ndarray,
                   inputs: np.ndarray, rows: np.ndarray, tree: cKDTree | None = None
                   ) -> np.ndarray:
    """The head's normals at ``rows`` only, equal to :func:`cloud_fit_normals` there.

    ``normals`` and ``inputs`` (as in :func:`cloud_fit_normals`) must be finite on
    :func:`cloud_fit_support` of ``rows`` (a tile's partial stitch; NaN elsewhere is fine).

    Returns:
        (R, 3) float32 unit normals for the sorted unique ``rows``.

    Raises:
        ValueError: as :func:`cloud_fit_normals`, or a stitch incomplete on the support.
    """
    points, normals = _checked(head, points, normals, inputs)
    if tree is None:
        tree = cKDTree(points)
    rows = np.unique(np.asarray(rows, np.int64))
    # every row the head reads is a neighbour it queried (the last ring: the support), so
    # the queries check the stitch there instead of a second walk over the support
    feat, projected = head_inputs(head, torch.from_numpy(np.asarray(inputs)))
    finite = np.isfinite(normals).all(axis=1)
    if projected:
        finite &= torch.isfinite(feat).all(dim=1).numpy()
        feat = torch.nan_to_num(feat)
    query = _neighbour_query(tree, points, head.k, finite=finite)
    guide = torch.from_numpy(np.nan_to_num(np.asarray(normals, np.float32)))
    out = cloud_fit_at(head, _offsets(points), feat, guide, query, torch.from_numpy(rows),
                       projected)
    return out.numpy()


def _neighbour_query(tree: cKDTree, points: np.ndarray, k: int,
                     finite: np.ndarray | None = None) -> Callable[[slice | torch.Tensor], torch.Tensor]:
    """The (R, k) int64 nearest points of a slice or an index tensor of rows, itself first;
    with ``finite`` (N,) bool, a ValueError where one of them has no stitched normal."""
    def query(rows: slice | torch.Tensor) -> torch.Tensor:
        at = rows.numpy() if isinstance(rows, torch.Tensor) else rows
        _, idx = tree.query(points[at], k=k, workers=-1)
        idx = np.asarray(idx, np.int64).reshape(-1, k)
        if finite is not None and not finite[idx].all():
            raise ValueError("cloud_fit: the stitch is incomplete on the support of the rows")
        return torch.from_numpy(idx)
    return query


def _checked(head: FitHead, points: np.ndarray, normals: np.ndarray, inputs: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """float64 points and float32 normals, checked against each other and the head."""
    points = rows_of_three("cloud_fit points", points, dtype=np.float64)
    normals = rows_of_three("cloud_fit normals", normals, dtype=np.float32)
    n = points.shape[0]
    if normals.shape[0] != n or np.shape(inputs)[:1] != (n,):
        raise ValueError(f"cloud_fit: points {points.shape}, normals {normals.shape} and "
                         f"inputs {np.shape(inputs)} must describe the same N points")
    if n < head.k:
        raise ValueError(f"cloud_fit: the head fits {head.k} neighbours but the cloud has {n} points")
    if not np.isfinite(points).all():
        raise ValueError("cloud_fit: points must be finite")
    return points, normals


def _offsets(points: np.ndarray) -> torch.Tensor:
    """float32 offsets from the centroid: the fits' own differences then keep their digits
    for clouds in georeferenced units."""
    return torch.from_numpy((points - points.mean(axis=0)).astype(np.float32))
