"""Consistent signs for unoriented normals: towards a direction, a viewpoint, or over a
minimum spanning tree (Hoppe et al. 1992).

Every mode only flips rows (``n`` or ``-n``); NaN rows stay NaN. The MST mode is
vectorised end to end: a kNN graph weighted by ``1 - |n_i . n_j|`` plus how much the edge
runs along the normals (so the tree stays on the surface instead of jumping across thin
parts; scipy's ``minimum_spanning_tree``), built :data:`GRAPH_BLOCK` points at a time into
int32/float64 arrays so that it costs about 0.36 kB a point (3.5 GB at 10M points), one
breadth-first order from a virtual root joined to every connected component's seed, and
the sign of each point as the parity of "disagreeing" tree edges on its path to the root,
computed by pointer jumping (``O(N log depth)`` numpy steps, no Python loop over points);
finally each component is flipped if most of its normals face its centroid (a vote,
robust where the seed's own normal is poor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

from normalstitch.geometry.knn import build_tree
from normalstitch.utils.checks import option_fields, rows_of_three

__all__ = ["ORIENT_MODES", "OrientOptions", "orient_mst_parts", "orient_normals"]

#: ``none`` keeps the signs; ``direction`` makes every normal face ``direction``
#: (``up`` is +z); ``viewpoint`` makes them face a sensor position; ``mst`` propagates one
#: sign over the surface (each connected part outward: seeded by its highest point, then
#: flipped if most of its normals face its centroid; a part much wider than high, such as
#: terrain, faces up instead: :data:`TERRAIN_FLATNESS`).
ORIENT_MODES = ("none", "up", "direction", "viewpoint", "mst")

# scipy's sparse graphs drop explicit zeros, i.e. edges between parallel normals: keep them
_EPS = 1e-9


@dataclass(frozen=True)
class OrientOptions:
    """How :func:`orient_normals` chooses signs.

    Attributes:
        mode: one of :data:`ORIENT_MODES`.
        direction: (3,) for ``direction`` (``up`` means ``(0, 0, 1)``).
        viewpoint: (3,) sensor position for ``viewpoint`` (the origin when None: the sensor
            frame of LiDAR scans such as KITTI).
        neighbours: graph neighbours per point for ``mst``.
    """

    mode: str = "none"
    direction: tuple[float, float, float] | None = None
    viewpoint: tuple[float, float, float] | None = None
    neighbours: int = 10

    def __post_init__(self) -> None:
        if self.mode not in ORIENT_MODES:
            raise ValueError(f"orient: mode must be one of {ORIENT_MODES}, got {self.mode!r}")
        if self.mode == "direction" and self.direction is None:
            raise ValueError("orient: mode 'direction' needs direction=(x, y, z)")
        for name in ("direction", "viewpoint"):
            value = getattr(self, name)
            if value is not None:
                vec = np.asarray(value, dtype=np.float64)
                if vec.shape != (3,) or not np.isfinite(vec).all():
                    raise ValueError(f"orient: {name} must be 3 finite numbers, got {value!r}")
                if name == "direction" and not np.any(vec):
                    raise ValueError("orient: direction must not be the zero vector")
        if isinstance(self.neighbours, bool) or int(self.neighbours) < 1:
            raise ValueError(f"orient: neighbours must be >= 1, got {self.neighbours!r}")

    @classmethod
    def from_config(cls, cfg) -> OrientOptions:
        """From a mode name, a mapping of fields, an :class:`OrientOptions` or None."""
        values = option_fields(cls, cfg, "orient")
        if isinstance(values, cls):
            return values
        for key in ("direction", "viewpoint"):
            if values.get(key) is not None:
                values[key] = tuple(float(v) for v in values[key])
        return cls(**values)


def orient_normals(points: np.ndarray, normals: np.ndarray,
                   options: OrientOptions | str | dict | None = "mst") -> np.ndarray:
    """Flips rows of ``normals`` so that their signs are consistent.

    Args:
        points: (N, 3) coordinates (NaN rows allowed).
        normals: (N, 3) unit normals, unoriented (NaN rows allowed).
        options: :class:`OrientOptions`, a mode name or a mapping of its fields.

    Returns:
        (N, 3) float32 normals, each row ``+n`` or ``-n`` of the input.
    """
    opts = OrientOptions.from_config(options)
    pts = rows_of_three("orient: points", points, np.float64)
    nrm = rows_of_three("orient: normals", normals, np.float32)
    if nrm.shape != pts.shape:
        raise ValueError(f"orient: points {pts.shape} and normals {nrm.shape} differ in N")
    if opts.mode == "none":
        return nrm.copy()
    if opts.mode in ("up", "direction"):
        toward = np.broadcast_to(
            np.asarray(opts.direction if opts.mode == "direction" else (0.0, 0.0, 1.0)), pts.shape)
    elif opts.mode == "viewpoint":
        toward = np.asarray(opts.viewpoint or (0.0, 0.0, 0.0)) - pts
    else:
        return _orient_mst(pts, nrm, opts.neighbours)
    flip = np.einsum("nd,nd->n", nrm.astype(np.float64), toward) < 0
    return np.where(flip[:, None], -nrm, nrm)


#: ``mst``: points whose kNN queries and edge weights are computed at a time. Each row's
#: temporaries are about 2 kB at 10 neighbours, so a block stays near 130 MB whatever the
#: cloud's size; the graph itself is kept as int32 columns and float64 weights only.
GRAPH_BLOCK = 1 << 16


def _edge_weights(pts: np.ndarray, nrm: np.ndarray, rows: np.ndarray,
                  cols: np.ndarray) -> np.ndarray:
    """(E,) float64 weights ``1 - |n_i.n_j| + (|n_i.d_ij| + |n_j.d_ij|) / 2 + eps`` of the
    edges ``rows[e] -> cols[e]``, with ``d_ij`` the unit edge direction."""
    ni, nj = nrm[rows].astype(np.float64), nrm[cols].astype(np.float64)
    dots = np.abs(np.einsum("nd,nd->n", ni, nj))
    # Hoppe's 1 - |n_i.n_j| alone prefers the edges across a thin part (the two sides'
    # normals are parallel) and carries the sign through the part: wrong side out. An edge
    # along a normal leaves the surface, so its weight also grows with |n . direction|.
    step = pts[cols] - pts[rows]
    step /= np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-300)
    across = 0.5 * (np.abs(np.einsum("nd,nd->n", ni, step))
                    + np.abs(np.einsum("nd,nd->n", nj, step)))
    return 1.0 - np.minimum(dots, 1.0) + across + _EPS


def _knn_graph(pts: np.ndarray, nrm: np.ndarray, neighbours: int,
               block: int) -> tuple[np.ndarray, np.ndarray]:
    """Every point's ``neighbours`` nearest others and its edges' weights, ``block`` points
    at a time: (N, K) int32 columns (nearest first) and (N, K) float64 weights."""
    n = pts.shape[0]
    k = min(neighbours + 1, n)
    tree = build_tree(pts)
    cols = np.empty((n, k - 1), dtype=np.int32)
    weights = np.empty((n, k - 1), dtype=np.float64)
    for start in range(0, n, block):
        stop = min(start + block, n)
        _, idx = tree.query(pts[start:stop], k=k, workers=-1)
        idx = idx.reshape(stop - start, k)[:, 1:]  # the first: the point (or a copy of it)
        rows = np.repeat(np.arange(start, stop), k - 1)
        cols[start:stop] = idx
        weights[start:stop] = _edge_weights(pts, nrm, rows, idx.ravel()).reshape(idx.shape)
    return cols, weights


def _symmetric_graph(cols: np.ndarray, weights: np.ndarray, block: int) -> csr_matrix:
    """The undirected kNN graph as a canonical (sorted, duplicate-free) CSR matrix: the
    edge ``i - j`` where ``j`` is among ``i``'s neighbours or ``i`` among ``j``'s, weighted
    by the larger of the two directions' weights.

    The same matrix as ``G.maximum(G.T)`` of the directed graph ``G`` (entry for entry, in
    the same order, so the spanning tree breaks ties as before), built without ``G.T`` and
    the binary operation's output buffer (twice the edges): an edge whose reverse is also a
    kNN edge (mutual) keeps its slot with the larger weight, every other one adds its
    reverse to the neighbour's row. ``weights`` (N, K) is overwritten.
    """
    n, width = cols.shape
    mutual = np.empty((n, width), dtype=bool)
    for start in range(0, n, block):
        stop = min(start + block, n)
        nbr = cols[start:stop]
        # where row i appears among its neighbour j's columns (the reverse edge j -> i)
        hit = cols[nbr] == np.arange(start, stop, dtype=np.int32)[:, None, None]
        mutual[start:stop] = found = hit.any(axis=2)
        back = weights[nbr, hit.argmax(axis=2)]
        # in place: a slot already raised to max(w_ji, w_ij) reads back as the same max
        np.maximum(weights[start:stop], back, out=weights[start:stop], where=found)
    lonely = np.flatnonzero(~mutual.ravel())  # directed edges i -> j whose reverse is absent
    del mutual
    target = cols.ravel()[lonely]  # the row of the added reverse edge j -> i
    extra = np.bincount(target, minlength=n)
    total = n * width + lonely.size
    index = np.int32 if max(total, n) < np.iinfo(np.int32).max else np.int64
    indptr = np.zeros(n + 1, dtype=index)
    np.cumsum(width + extra, out=indptr[1:])
    indices = np.empty(total, dtype=index)
    data = np.empty(total, dtype=np.float64)
    for start in range(0, n, block):  # each row's own edges first ...
        stop = min(start + block, n)
        slot = (indptr[start:stop, None] + np.arange(width)).ravel()
        indices[slot] = cols[start:stop].ravel()
        data[slot] = weights[start:stop].ravel()
    order = np.argsort(target, kind="stable")  # ... then the reverse edges it receives
    target = target[order]
    lonely = lonely[order]
    del order
    first = np.searchsorted(target, target)  # each one's rank among its row's additions
    slot = indptr[target] + width + (np.arange(target.size) - first)
    del first
    indices[slot] = lonely // width
    data[slot] = weights.ravel()[lonely]
    graph = csr_matrix((data, indices, indptr), shape=(n, n))
    graph.sort_indices()  # in place, row by row: the canonical order G.maximum(G.T) has
    return graph


def _mst_graph(pts: np.ndarray, nrm: np.ndarray, neighbours: int, block: int = GRAPH_BLOCK):
    """The symmetric kNN graph's minimum spanning forest, weights
    ``1 - |n_i.n_j| + (|n_i.d_ij| + |n_j.d_ij|) / 2`` with ``d_ij`` the unit edge direction.

    Memory: the kNN queries and weights run ``block`` points at a time and the graph is
    held as int32 indices and float64 weights: about 0.36 kB a point at 10 neighbours with
    scipy's spanning tree (which may overwrite the graph it is given), against 1.8 kB for
    the whole cloud at once (:func:`mst_graph_naive`).
    """
    cols, weights = _knn_graph(pts, nrm, neighbours, block)
    graph = _symmetric_graph(cols, weights, block)
    del cols, weights
    return minimum_spanning_tree(graph, overwrite=True)


def mst_graph_naive(pts: np.ndarray, nrm: np.ndarray, neighbours: int):
    """Reference for :func:`_mst_graph`: the whole cloud's kNN graph at once (about 1.8 kB
    a point at 10 neighbours), symmetrised by scipy's ``G.maximum(G.T)``."""
    n = pts.shape[0]
    k = min(neighbours + 1, n)
    _, idx = build_tree(pts).query(pts, k=k, workers=-1)
    idx = idx.reshape(n, k)[:, 1:]
    rows = np.repeat(np.arange(n), k - 1)
    cols = idx.ravel()
    graph = coo_matrix((_edge_weights(pts, nrm, rows, cols), (rows, cols)), shape=(n, n)).tocsr()
    return minimum_spanning_tree(graph.maximum(graph.T))


def _seeds(pts: np.ndarray, nrm: np.ndarray, labels: np.ndarray, count: int) -> tuple:
    """Per component: its highest point and whether that point's normal must flip to face
    away from the component's centroid (outward for a closed surface)."""
    order = np.lexsort((pts[:, 2], labels))  # by component, then height
    last = np.r_[np.nonzero(np.diff(labels[order]))[0], len(order) - 1]
    seed = order[last]  # the top point of each component, components in label order
    sums = np.zeros((count, 3))
    np.add.at(sums, labels, pts)
    centroid = sums / np.bincount(labels, minlength=count)[:, None]
    outward = pts[seed] - centroid[labels[seed]]
    outward[np.linalg.norm(outward, axis=1) == 0] = (0.0, 0.0, 1.0)  # one-point parts
    flip = np.einsum("nd,nd->n", nrm[seed].astype(np.float64), outward) < 0
    return seed, flip


def orient_mst_parts(points: np.ndarray, normals: np.ndarray, neighbours: int = 10
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``orient_normals(points, normals, "mst")`` and the connected part of the kNN graph
    each point belongs to: the unit within which the signs are consistent (each part is
    turned outward by its own vote), so a caller joining separately oriented pieces of one
    cloud (the tiles of a file) can flip part by part.

    Args:
        points: (N, 3) coordinates (NaN rows allowed).
        normals: (N, 3) unit normals, unoriented (NaN rows allowed).
        neighbours: the graph's neighbours (``OrientOptions.neighbours``).

    Returns:
        ``(normals, parts)``: (N, 3) float32 oriented normals and (N,) int64 part labels
        ``0 .. P-1`` (-1 on the non-finite rows).
    """
    pts = rows_of_three("orient: points", points, np.float64)
    nrm = rows_of_three("orient: normals", normals, np.float32)
    if nrm.shape != pts.shape:
        raise ValueError(f"orient: points {pts.shape} and normals {nrm.shape} differ in N")
    return _orient_mst(pts, nrm, int(neighbours), with_parts=True)


def _orient_mst(pts: np.ndarray, nrm: np.ndarray, neighbours: int, with_parts: bool = False):
    out = nrm.copy()
    parts = np.full(pts.shape[0], -1, np.int64)
    good = np.flatnonzero(np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1))
    if good.size == 0:
        return (out, parts) if with_parts else out
    p, q = pts[good], nrm[good]
    n = p.shape[0]
    forest = _mst_graph(p, q, neighbours) if n > 1 else coo_matrix((1, 1)).tocsr()
    count, labels = connected_components(forest, directed=False)
    seed, seed_flip = _seeds(p, q, labels, count)
    # one tree: a virtual root n joined to every component's seed
    tree = forest.tocoo()
    rows = np.r_[tree.row, np.full(count, n)]
    cols = np.r_[tree.col, seed]
    joined = coo_matrix((np.ones(rows.shape[0]), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    _, parent = breadth_first_order(joined, n, directed=False, return_predecessors=True)
    parent[n] = n
    # disagree[v]: does v's normal point against its parent's? (seeds: against "outward")
    disagree = np.zeros(n + 1, dtype=bool)
    child = np.arange(n)
    inner = parent[:n] != n
    disagree[child[inner]] = np.einsum(
        "nd,nd->n", q[child[inner]].astype(np.float64), q[parent[:n][inner]]) < 0
    disagree[seed] = seed_flip
    # flip[v] = XOR of `disagree` on the path v -> root, by pointer jumping
    flip, up = disagree.copy(), parent.copy()
    while not np.array_equal(up, up[up]):
        flip ^= flip[up]
        up = up[up]
    out[good] = _outward_by_vote(p, np.where(flip[:n, None], -q, q), labels, count)
    if with_parts:
        parts[good] = labels
        return out, parts
    return out


#: ``mst``: a component whose height (z extent) is below this share of its horizontal
#: extent is terrain and faces up (+z) rather than away from its centroid.
TERRAIN_FLATNESS = 0.25


def _outward_by_vote(pts: np.ndarray, nrm: np.ndarray, labels: np.ndarray,
                     count: int) -> np.ndarray:
    """Flips every component whose normals mostly face its centroid (terrain: down).

    The seed alone decides badly where its normal is poor (a sharp tip: a screwdriver's
    18-neighbour PCA normals came out all inward); the propagated signs are consistent, so
    one vote per component over all its points, ``sum sign(n . (p - centroid))``, picks
    the outward side of a closed part robustly.
    """
    sums = np.zeros((count, 3))
    np.add.at(sums, labels, pts)
    centroid = sums / np.bincount(labels, minlength=count)[:, None]
    facing = np.sign(np.einsum("nd,nd->n", nrm.astype(np.float64), pts - centroid[labels]))
    votes = np.bincount(labels, weights=facing, minlength=count)
    # Open terrain (a component much wider than high: an airborne tile, a floor) has no
    # inside; its centroid vote is a coin toss (the autzen tile came out 94.7 % facing
    # down). There the component faces up: the sign that agrees with +z for most points.
    lo = np.full((count, 3), np.inf)
    hi = np.full((count, 3), -np.inf)
    np.minimum.at(lo, labels, pts)
    np.maximum.at(hi, labels, pts)
    extent = hi - lo
    terrain = extent[:, 2] < TERRAIN_FLATNESS * extent[:, :2].max(axis=1)
    up_votes = np.bincount(labels, weights=np.sign(nrm[:, 2].astype(np.float64)), minlength=count)
    votes = np.where(terrain, up_votes, votes)
    return np.where((votes < 0)[labels][:, None], -nrm, nrm)


def orient_mst_naive(points: np.ndarray, normals: np.ndarray, neighbours: int = 10) -> np.ndarray:
    """Reference for the ``mst`` mode: the same forest and seeds, signs propagated one node
    at a time along a breadth-first walk (Python loop; finite rows only)."""
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float32).copy()
    n = pts.shape[0]
    forest = _mst_graph(pts, nrm, neighbours) if n > 1 else coo_matrix((1, 1)).tocsr()
    count, labels = connected_components(forest, directed=False)
    seed, seed_flip = _seeds(pts, nrm, labels, count)
    sym = (forest + forest.T).tolil()
    visited = np.zeros(n, dtype=bool)
    for s, f in zip(seed, seed_flip):
        if f:
            nrm[s] = -nrm[s]
        visited[s] = True
        queue = [s]
        while queue:
            node = queue.pop(0)
            for nb in sym.rows[node]:
                if not visited[nb]:
                    visited[nb] = True
                    if float(np.dot(nrm[nb].astype(np.float64), nrm[node])) < 0:
                        nrm[nb] = -nrm[nb]
                    queue.append(nb)
    return _outward_by_vote(pts, nrm, labels, count)
