"""Patch members: which K points form the patch around a centre.

Euclidean patches are the centre's K nearest neighbours (cKDTree), reordered so the centre
is always column 0 (:func:`_center_first`); geodesic patches are the K closest along a kNN
graph (:func:`geodesic_patches_at`); groups of K or more coincident points are tiled
directly (:func:`_duplicate_patches`). The patch sets of :mod:`.patch_sets` and the
training patches of :mod:`.patch_sampling` gather their members here.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from normalstitch.geometry.knn import knn

__all__ = [
    "PATCH_MODES",
    "check_patch_mode",
    "geodesic_patches_at",
    "members_at",
]

#: How inference patch members are gathered around a centre: its K Euclidean nearest
#: neighbours, or the K closest along a kNN graph (:func:`geodesic_patches_at`).
PATCH_MODES = ("euclidean", "geodesic")

#: Geodesic patches: Euclidean candidates per patch (times K), graph neighbours per point,
#: centres per internal chunk (bounds the (C, CANDIDATES K, GRAPH_K) work arrays).
GEODESIC_CANDIDATES = 2
GEODESIC_GRAPH_K = 8
_GEODESIC_CHUNK = 64


def _center_first(idx: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Make column 0 of each kNN row its centre.

    kNN of a point normally returns the point itself first, but with more than K exact
    duplicates the tie may exclude it; coverage relies on every patch holding its centre.
    Rows that lack the centre drop their farthest neighbour to make room.

    Args:
        idx: (M, K) kNN indices, nearest first.
        centers: (M,) query indices.

    Returns:
        (M, K) int64 indices with ``out[:, 0] == centers`` and no repeats within a row.
    """
    is_c = idx == centers[:, None]
    present = is_c.any(axis=1)
    if present.all() and is_c[:, 0].all():
        return idx
    # stable sort on "not the centre" moves the centre to the front, keeps the rest in order
    order = np.argsort(~is_c, axis=1, kind="stable")
    moved = np.take_along_axis(idx, order, axis=1)
    shifted = np.concatenate([centers[:, None], idx[:, :-1]], axis=1)
    return np.where(present[:, None], moved, shifted).astype(np.int64, copy=False)


def _patches_at(
    points: np.ndarray, centers: np.ndarray, k: int, tree: cKDTree, return_dist: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """(M, K) int64 kNN patch indices around ``centers`` (M,), centre in column 0.

    With ``return_dist`` also returns the (M, K) float32 kNN distances.
    """
    dist, idx = knn(points, points[centers], k, tree=tree)
    idx = _center_first(idx, centers)
    return (idx, dist) if return_dist else idx


def geodesic_patches_at(
    points: np.ndarray, centers: np.ndarray, k: int, tree: cKDTree,
    candidates: int = GEODESIC_CANDIDATES, graph_k: int = GEODESIC_GRAPH_K,
) -> np.ndarray:
    """(M, K) patch indices gathered along the surface: the K points closest to each centre
    in shortest-path distance over a kNN graph, centre in column 0.

    Euclidean kNN patches straddle thin parts and nearby sheets (both faces of a thin
    wall, two fingers that almost touch); walking over the kNN graph from the centre (the
    authors' code offers this as its geodesic patches) keeps to the sheet the centre lies
    on. Each patch looks at its ``candidates * K`` Euclidean nearest points, links each to
    its ``graph_k`` nearest neighbours (edges weighted by length; an edge leaving the
    candidates is ignored) and runs scipy's Dijkstra from the centre, for a chunk of
    patches at once (one block-diagonal graph). Candidates the walk cannot reach come last, in
    Euclidean order, so a patch always has K distinct points, its centre first.

    Args:
        points: (N, 3) cloud.
        centers: (M,) int64 centre indices.
        k: K points per patch (``K <= N``).
        tree: kd-tree of ``points``.
        candidates: Euclidean candidates per patch, as a multiple of K.
        graph_k: neighbours per point in the graph.

    Returns:
        (M, K) int64 indices.
    """
    n = points.shape[0]
    kc = min(n, max(k, int(candidates) * k))
    g = min(int(graph_k), n - 1)
    out = np.empty((len(centers), k), np.int64)
    for start in range(0, len(centers), _GEODESIC_CHUNK):
        chunk = centers[start : start + _GEODESIC_CHUNK]
        cand = _patches_at(points, chunk, kc, tree)  # (C, Kc), centre first
        c = len(chunk)
        w, nbr = knn(points, points[cand.ravel()], g + 1, tree=tree)  # column 0: itself
        w = w[:, 1:].reshape(c, kc, g).astype(np.float64)
        nbr = nbr[:, 1:].reshape(c, kc, g)
        # position of every graph neighbour among its patch's candidates (-1: outside)
        order = np.argsort(cand, axis=1)
        keyed = (cand[np.arange(c)[:, None], order] + np.arange(c)[:, None] * n).ravel()
        query = (nbr + np.arange(c)[:, None, None] * n).reshape(-1)
        at = np.searchsorted(keyed, query).clip(max=keyed.size - 1)
        found = keyed[at] == query
        rows = np.repeat(np.arange(c), kc * g)
        in_row = (at - rows * kc).clip(0, kc - 1)  # meaningful where found
        local = np.where(found, order[rows, in_row], -1).reshape(c, kc, g)
        # shortest paths from each centre in the chunk's block-diagonal graph (one block of
        # Kc nodes per patch; an edge runs from a neighbour to the point that lists it)
        node = np.arange(c)[:, None, None] * kc
        keep = local >= 0
        src = (node + local)[keep]
        dst = np.broadcast_to(node + np.arange(kc)[None, :, None], local.shape)[keep]
        # csgraph drops explicit zeros: coincident points get a tiny positive length
        graph = csr_matrix((w[keep] + 1e-30, (src, dst)), shape=(c * kc, c * kc))
        paths = dijkstra(graph, directed=True, indices=np.arange(c) * kc)  # (C, C Kc)
        dist = paths.reshape(c, c, kc)[np.arange(c), np.arange(c)]  # each patch's own block
        # stable: ties and unreachable candidates keep the Euclidean order (centre first)
        pick = np.argsort(dist, axis=1, kind="stable")[:, :k]
        out[start : start + c] = np.take_along_axis(cand, pick, axis=1)
    return out


def geodesic_patches_at_naive(
    points: np.ndarray, centers: np.ndarray, k: int,
    candidates: int = GEODESIC_CANDIDATES, graph_k: int = GEODESIC_GRAPH_K,
) -> np.ndarray:
    """Patch-by-patch reference of :func:`geodesic_patches_at`: brute-force neighbours and
    scipy's Dijkstra on each patch's candidate graph (slow)."""
    from scipy.sparse import coo_matrix

    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    kc = min(n, max(k, candidates * k))
    g = min(graph_k, n - 1)
    out = np.empty((len(centers), k), np.int64)
    for row, centre in enumerate(centers):
        d_centre = np.linalg.norm(pts - pts[centre], axis=1)
        cand = np.argsort(d_centre, kind="stable")[:kc]
        cand = np.concatenate([[centre], cand[cand != centre]])[:kc]
        pos = {int(p): i for i, p in enumerate(cand)}
        src, dst, wt = [], [], []
        for j, p in enumerate(cand):
            d = np.linalg.norm(pts - pts[p], axis=1)
            for q in np.argsort(d, kind="stable")[1 : g + 1]:
                if int(q) in pos:  # edge q -> p (p pulls from its own neighbours)
                    src.append(pos[int(q)])
                    dst.append(j)
                    wt.append(d[q])
        graph = coo_matrix((np.asarray(wt) + 1e-300, (src, dst)), shape=(kc, kc)).tocsr()
        dist = dijkstra(graph, directed=True, indices=0)
        out[row] = cand[np.argsort(dist, kind="stable")[:k]]
    return out


def members_at(
    points: np.ndarray, centers: np.ndarray, k: int, tree: cKDTree, mode: str
) -> np.ndarray:
    """(M, K) patch members around ``centers`` in ``mode`` (:data:`PATCH_MODES`): the one
    member rule of every inference patch set, whole-cloud or tiled.

    Args:
        points: (N, 3) cloud; centers: (M,) indices into it; k: K members; tree: the
        cloud's cKDTree; mode: ``euclidean`` or ``geodesic``.
    """
    if mode == "geodesic":
        return geodesic_patches_at(points, centers, k, tree)
    return _patches_at(points, centers, k, tree)


def check_patch_mode(mode: str, who: str = "patch_mode") -> str:
    """``mode`` if it is one of :data:`PATCH_MODES`, else a ValueError naming it."""
    if mode not in PATCH_MODES:
        raise ValueError(f"{who} must be one of {PATCH_MODES}, got {mode!r}")
    return mode


def _duplicate_patches(
    points: np.ndarray, uncovered: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Patches for uncovered points that sit in a group of at least K coincident points.

    kNN breaks the zero-distance ties of such a group the same way for every query, so
    patches centred at its uncovered copies would keep returning the same K copies and
    cover one new point each. Any K copies are valid nearest neighbours, so this tiles each
    group's uncovered copies into chunks of K directly (the last chunk is topped up with
    already covered copies of the same position).

    Returns:
        ``(centers (C,), patch_idx (C, K))``; empty when no such group exists.
    """
    _, inverse, counts = np.unique(points, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    is_unc = np.zeros(points.shape[0], bool)
    is_unc[uncovered] = True
    heavy = counts[inverse] >= k
    members = np.flatnonzero(heavy)
    if not is_unc[members].any():
        return np.zeros(0, np.int64), np.zeros((0, k), np.int64)
    # sort the copies by group, uncovered copies first within a group
    members = members[np.lexsort((~is_unc[members], inverse[members]))]
    groups, first, size = np.unique(inverse[members], return_index=True, return_counts=True)
    n_unc = np.add.reduceat(is_unc[members].astype(np.int64), first)
    n_patch = -(-n_unc // k)  # ceil; 0 for groups with no uncovered copy
    g = np.repeat(np.arange(groups.size), n_patch)
    j = np.arange(g.size) - np.repeat(np.cumsum(n_patch) - n_patch, n_patch)
    start = first[g] + np.minimum(j * k, size[g] - k)  # the last chunk stays inside the group
    patch_idx = members[start[:, None] + np.arange(k)].astype(np.int64)
    return patch_idx[:, 0].copy(), patch_idx
