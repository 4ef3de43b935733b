"""Patch extraction and the single patch normalisation used everywhere.

A patch is a centre point plus its K nearest neighbours (Euclidean, cKDTree), translated so
the centre sits at the origin and divided by the distance to the farthest patch point, so
the patch lies in the unit ball. Training, validation and prediction all go through
:func:`normalize_patches`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from normalstitch.geometry.knn import build_tree, knn
from normalstitch.geometry.rotation import random_rotations
from normalstitch.geometry.sampling import farthest_point_sample
from normalstitch.utils.checks import rows_of_three

__all__ = [
    "PATCH_MODES",
    "InferencePatches",
    "build_inference_patches",
    "check_patch_mode",
    "geodesic_patches_at",
    "geodesic_patches_at_naive",
    "iter_inference_patches",
    "iter_patch_chunks",
    "normalize_patches",
    "normalize_patches_naive",
    "patches_reaching",
    "sample_training_patches",
]

# Coverage-fix rounds before falling back to one patch per remaining uncovered point (which
# always completes, because every patch contains its own centre).
_MAX_COVER_ROUNDS = 32

#: How inference patch members are gathered around a centre: its K Euclidean nearest
#: neighbours, or the K closest along a kNN graph (:func:`geodesic_patches_at`).
PATCH_MODES = ("euclidean", "geodesic")

#: Geodesic patches: Euclidean candidates per patch (times K), graph neighbours per point,
#: centres per internal chunk (bounds the (C, CANDIDATES K, GRAPH_K) work arrays).
GEODESIC_CANDIDATES = 2
GEODESIC_GRAPH_K = 8
_GEODESIC_CHUNK = 64


def _check_cloud(name: str, points: np.ndarray) -> np.ndarray:
    return rows_of_three(f"{name}: points", points)


def normalize_patches(
    points: np.ndarray, patch_idx: np.ndarray, center_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centre every patch on its centre point and scale it into the unit ball.

    Args:
        points: (N, 3) cloud.
        patch_idx: (M, K) int indices into ``points``.
        center_idx: (M,) int index of each patch's centre point.

    Returns:
        ``(local, scale)``: (M, K, 3) float32 coordinates ``(p - c) / scale`` and (M,)
        float32 ``scale`` = distance from the centre to the farthest patch point. A patch
        whose points all coincide with its centre (all duplicates) has scale 1, so its
        local coordinates are all zero instead of NaN.
    """
    points = _check_cloud("normalize_patches points", points)
    patch_idx = np.asarray(patch_idx)
    center_idx = np.asarray(center_idx)
    if patch_idx.ndim != 2 or center_idx.shape != (patch_idx.shape[0],):
        raise ValueError(
            f"normalize_patches: expected patch_idx (M, K) and center_idx (M,), got "
            f"{patch_idx.shape} and {center_idx.shape}"
        )
    n = points.shape[0]
    if patch_idx.size and (patch_idx.min() < 0 or patch_idx.max() >= n):
        raise ValueError(f"normalize_patches: patch_idx out of range for N={n} points")
    if center_idx.size and (center_idx.min() < 0 or center_idx.max() >= n):
        raise ValueError(f"normalize_patches: center_idx out of range for N={n} points")
    local = (points[patch_idx] - points[center_idx][:, None, :]).astype(np.float32, copy=False)
    scale = np.sqrt(np.einsum("mkd,mkd->mk", local, local).max(axis=1, initial=0.0))
    scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
    local /= scale[:, None, None]
    return local, scale


def normalize_patches_naive(
    points: np.ndarray, patch_idx: np.ndarray, center_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One-patch-at-a-time reference for :func:`normalize_patches` (tests only)."""
    m, k = np.asarray(patch_idx).shape
    local = np.zeros((m, k, 3), np.float32)
    scale = np.ones(m, np.float32)
    for i in range(m):
        centre = np.asarray(points[center_idx[i]], np.float64)
        rel = np.asarray(points[patch_idx[i]], np.float64) - centre
        r = max(float(np.linalg.norm(p)) for p in rel)
        if r > 0:
            scale[i] = r
        local[i] = rel / scale[i]
    return local, scale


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


def _members_at(
    points: np.ndarray, centers: np.ndarray, k: int, tree: cKDTree, mode: str
) -> np.ndarray:
    """(M, K) patch members around ``centers`` in ``mode`` (:data:`PATCH_MODES`)."""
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


def sample_training_patches(
    points: np.ndarray,
    normals: np.ndarray,
    num_patches: int,
    patch_size: int,
    rng: np.random.Generator,
    tree: cKDTree | None = None,
    rotate: bool = False,
) -> dict[str, np.ndarray]:
    """Random training patches of one shape, with their ground-truth normals.

    Args:
        points: (N, 3) cloud.
        normals: (N, 3) unit ground-truth normals.
        num_patches: ``B`` patches to draw (centres uniform, with replacement).
        patch_size: ``K`` points per patch, ``K <= N``.
        rng: numpy generator (centres and rotations).
        tree: optional prebuilt :func:`~normalstitch.geometry.knn.build_tree` of ``points``.
        rotate: apply one uniform random rotation per patch to points and normals together.

    Returns:
        ``{"points": (B, K, 3) float32, "normals": (B, K, 3) float32}`` in the normalised
        patch frame (unit ball, centre at the origin).
    """
    points = _check_cloud("sample_training_patches points", points)
    normals = np.asarray(normals)
    if normals.shape != points.shape:
        raise ValueError(
            f"sample_training_patches: normals shape {normals.shape} != points shape "
            f"{points.shape}"
        )
    n = points.shape[0]
    if patch_size > n:
        raise ValueError(
            f"sample_training_patches: patch_size K={patch_size} exceeds the cloud's N={n} "
            "points; lower the patch size"
        )
    if num_patches < 0:
        raise ValueError(f"sample_training_patches: num_patches must be >= 0, got {num_patches}")
    if tree is None:
        tree = build_tree(points)
    centers = rng.integers(0, n, size=num_patches).astype(np.int64)
    patch_idx = _patches_at(points, centers, patch_size, tree)
    local, _ = normalize_patches(points, patch_idx, centers)
    patch_normals = normals[patch_idx].astype(np.float32, copy=False)
    if rotate:
        rot = random_rotations(num_patches, rng)
        # row vectors: x' = x R^T; normals are rotated the same way (R is orthogonal)
        local = np.einsum("bkj,bij->bki", local, rot)
        patch_normals = np.einsum("bkj,bij->bki", patch_normals, rot)
    return {
        "points": np.ascontiguousarray(local, dtype=np.float32),
        "normals": np.ascontiguousarray(patch_normals, dtype=np.float32),
    }


@dataclass
class InferencePatches:
    """A patch set covering a whole cloud.

    Attributes:
        patch_idx: (M, K) int64 indices into the cloud; column 0 is the centre.
        center_idx: (M,) int64 centre point of every patch.
        overlap: ``r = M * K / N``, the mean number of patches covering a point.
        build_seconds: wall time :func:`build_inference_patches` took (kNN tree, FPS,
            neighbour queries, coverage rounds): part of a method's running time, as the
            paper's timing row counts it.
    """

    patch_idx: np.ndarray
    center_idx: np.ndarray
    overlap: float
    build_seconds: float = field(default=0.0, compare=False)

    @property
    def num_patches(self) -> int:
        """``M``, number of patches."""
        return int(self.patch_idx.shape[0])

    @property
    def patch_size(self) -> int:
        """``K``, points per patch."""
        return int(self.patch_idx.shape[1])


def patches_reaching(patches: InferencePatches, needed: np.ndarray) -> InferencePatches:
    """The patches of a set that contain at least one needed point.

    Every needed point keeps all the patches that cover it, so its stitched normal (any
    strategy) is the one the complete set gives; the other points lose some or all of
    theirs. A validation monitor that scores a few points of a large cloud runs only these.

    Args:
        patches: a complete patch set of an N-point cloud.
        needed: (N,) bool mask of the points whose normals matter.

    Returns:
        The kept patches, in their order; ``overlap`` is theirs (``M' K / N``), the build
        time that of the complete set (it had to be built to be cut).
    """
    needed = np.asarray(needed, dtype=bool)
    if needed.ndim != 1 or needed.size <= int(patches.patch_idx.max(initial=-1)):
        raise ValueError(f"patches_reaching: needed must be an (N,) bool mask over the cloud, "
                         f"got shape {needed.shape} for indices up to "
                         f"{int(patches.patch_idx.max(initial=-1))}")
    keep = needed[patches.patch_idx].any(axis=1)
    return InferencePatches(
        patch_idx=patches.patch_idx[keep], center_idx=patches.center_idx[keep],
        overlap=float(keep.sum() * patches.patch_size / needed.size),
        build_seconds=patches.build_seconds)


def _cover_round(
    points: np.ndarray, uncovered: np.ndarray, k: int, tree: cKDTree, seed: int,
    mode: str = "euclidean",
) -> tuple[np.ndarray, np.ndarray]:
    """One coverage-fix round: patches centred at well-spread uncovered points.

    Candidates are picked by FPS among the uncovered points (several per uncovered gap of
    roughly one patch), then a candidate is dropped when it already lies in the patch of an
    earlier candidate, which keeps redundant patches (one gap, several centres) rare. A
    dropped candidate whose coverer was itself dropped stays uncovered for the next round;
    the first candidate is always kept, so each round makes progress.

    Returns:
        ``(centers (C,), patch_idx (C, K))`` of the kept patches.
    """
    u = uncovered.size
    m_c = min(u, max(4 * math.ceil(u / k), 64))
    cand = uncovered[farthest_point_sample(points[uncovered], m_c, seed=seed)]
    idx, dist = _patches_at(points, cand, k, tree, return_dist=True)
    if (dist[:, -1] == 0).any():
        # a candidate inside a group of >= K coincident points: tile those groups directly
        c, dup_idx = _duplicate_patches(points, uncovered, k)
        if c.size:
            return c, dup_idx
    if mode != "euclidean":
        idx = _members_at(points, cand, k, tree, mode)
    pos = np.full(points.shape[0], -1, np.int64)
    pos[cand] = np.arange(m_c)
    member = pos[idx]  # candidate rank of every patch member, -1 for non-candidates
    rows = np.arange(m_c)[:, None]
    redundant = np.zeros(m_c, bool)
    redundant[member[member > rows]] = True
    keep = ~redundant
    return cand[keep], idx[keep]


def inference_patch_count(
    n: int, k: int, num_patches: int | None = None, overlap: float | None = None,
    who: str = "inference_patch_count",
) -> int:
    """Checks the sizes of an inference patch set and returns ``M``, its FPS centre count.

    ``M = ceil(r N / K)`` for an overlap ``r``, else ``num_patches``; the coverage rounds
    of :func:`build_inference_patches` add a few patches after these (known only then).
    """
    if k < 1:
        raise ValueError(f"{who}: patch_size must be >= 1, got {k}")
    if n < k:
        raise ValueError(
            f"{who}: the cloud has N={n} points, fewer than the patch size "
            f"K={k}; lower the patch size (e.g. data.patch_size) or use a denser cloud"
        )
    if (num_patches is None) == (overlap is None):
        raise ValueError(
            f"{who}: give exactly one of num_patches or overlap, got "
            f"num_patches={num_patches}, overlap={overlap}"
        )
    if overlap is not None:
        if not overlap > 0:
            raise ValueError(f"{who}: overlap must be > 0, got {overlap}")
        m = math.ceil(overlap * n / k)
    else:
        m = int(num_patches)
    if m < 1:
        raise ValueError(f"{who}: num_patches must be >= 1, got {m}")
    if m > n:
        raise ValueError(
            f"{who}: {m} patches requested but the cloud has only N={n} "
            "points to centre them on; lower num_patches/overlap"
        )
    return m


def iter_inference_patches(
    points: np.ndarray,
    patch_size: int,
    num_patches: int | None = None,
    overlap: float | None = None,
    seed: int = 0,
    tree: cKDTree | None = None,
    chunk_size: int = 4096,
    patch_mode: str = "euclidean",
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The patch set of :func:`build_inference_patches`, streamed in chunks of centres.

    Only the ``M`` FPS centres, an (N,) coverage mask and one chunk's (C, K) indices are in
    memory at a time, so the index cost is O(N + C K) instead of O(M K) (about 1 GB of
    int64 for 10 million points at K=256, r=12). The kNN queries run per chunk; after the
    FPS chunks, the coverage rounds of :func:`build_inference_patches` follow, also
    chunked. The concatenated chunks equal :func:`build_inference_patches` exactly (same
    patches, same order), which is how that function is built.

    Args:
        points: (N, 3) cloud.
        patch_size: ``K`` points per patch (``K <= N``).
        num_patches: ``M`` FPS centres, ``1 <= M <= N``.
        overlap: target mean number of patches per point, ``> 0``.
        seed: FPS start point and coverage-round seeds.
        tree: optional prebuilt kd-tree of ``points``.
        chunk_size: ``C``, patches per yielded chunk (coverage rounds may yield smaller ones).
        patch_mode: ``"euclidean"`` (K nearest neighbours, the paper) or ``"geodesic"``
            (K closest along a kNN graph, :func:`geodesic_patches_at`); the coverage rounds
            use the same mode, so coverage is complete either way.

    Yields:
        ``(center_idx (C,), patch_idx (C, K))`` int64; column 0 of ``patch_idx`` is the centre.
    """
    points = _check_cloud("build_inference_patches points", points)
    n, k = points.shape[0], int(patch_size)
    m = inference_patch_count(n, k, num_patches, overlap, "build_inference_patches")
    if chunk_size < 1:
        raise ValueError(f"iter_inference_patches: chunk_size must be >= 1, got {chunk_size}")
    check_patch_mode(patch_mode, "iter_inference_patches: patch_mode")
    if tree is None:
        tree = build_tree(points)
    fps_centers = farthest_point_sample(points, m, seed=seed).astype(np.int64, copy=False)
    covered = np.zeros(n, bool)
    for start in range(0, m, chunk_size):
        centers = fps_centers[start : start + chunk_size]
        idx = _members_at(points, centers, k, tree, patch_mode)
        covered[idx.ravel()] = True
        yield centers, idx
    for c, idx in _coverage_patches(points, covered, k, tree, seed, patch_mode):
        for start in range(0, c.shape[0], chunk_size):
            yield c[start : start + chunk_size], idx[start : start + chunk_size]


def _coverage_patches(
    points: np.ndarray, covered: np.ndarray, k: int, tree: cKDTree, seed: int,
    mode: str = "euclidean",
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Rounds of patches at uncovered points until every point is in some patch.

    Args:
        points: (N, 3) cloud.
        covered: (N,) bool mask of the points already in a patch; updated in place.
        k: patch size.
        tree: kd-tree of ``points``.
        seed: base seed of the per-round FPS.

    Yields:
        ``(center_idx (C,), patch_idx (C, K))`` int64, one round at a time.
    """
    rounds = 0
    while not covered.all():
        uncovered = np.flatnonzero(~covered)
        if rounds < _MAX_COVER_ROUNDS:
            c, idx = _cover_round(points, uncovered, k, tree, seed + rounds + 1, mode)
        else:
            # always completes: every patch contains its own centre
            c, idx = uncovered, _members_at(points, uncovered, k, tree, mode)
        covered[idx.ravel()] = True
        rounds += 1
        yield c.astype(np.int64, copy=False), idx.astype(np.int64, copy=False)


def build_inference_patches(
    points: np.ndarray,
    patch_size: int,
    num_patches: int | None = None,
    overlap: float | None = None,
    seed: int = 0,
    tree: cKDTree | None = None,
    patch_mode: str = "euclidean",
) -> InferencePatches:
    """Patch set for inference: FPS centres, then extra patches until every point is covered.

    Give exactly one of ``num_patches`` (``M`` FPS centres) or ``overlap`` (a target ``r``,
    giving ``M = ceil(r N / K)``). After the FPS patches, points in no patch get patches of
    their own, in rounds (FPS among the uncovered points), until none is left. The returned
    ``overlap`` is the final ``M * K / N`` including those extra patches. For clouds too
    large to hold all (M, K) indices, stream the same set with
    :func:`iter_inference_patches`.

    Args: as :func:`iter_inference_patches` (``seed`` gives a deterministic set).

    Returns:
        :class:`InferencePatches` with complete coverage.
    """
    t0 = time.perf_counter()
    chunks = list(iter_inference_patches(points, patch_size, num_patches, overlap, seed, tree,
                                         chunk_size=1 << 62, patch_mode=patch_mode))
    center_idx = np.concatenate([c for c, _ in chunks])
    patch_idx = np.concatenate([i for _, i in chunks])
    return InferencePatches(patch_idx, center_idx, float(patch_idx.size / points.shape[0]),
                            build_seconds=time.perf_counter() - t0)


def iter_patch_chunks(
    points: np.ndarray, patches: InferencePatches, chunk_size: int
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Normalised patches in chunks, so huge clouds never materialise all (M, K, 3) patches.

    Args:
        points: (N, 3) cloud the patch set was built on.
        patches: the patch set.
        chunk_size: ``C``, patches per chunk (the last chunk may be smaller).

    Yields:
        ``(start, patch_idx, local)``: the chunk's first patch row, (C, K) int64 indices and
        (C, K, 3) float32 normalised coordinates (see :func:`normalize_patches`).
    """
    if chunk_size < 1:
        raise ValueError(f"iter_patch_chunks: chunk_size must be >= 1, got {chunk_size}")
    for start in range(0, patches.num_patches, chunk_size):
        idx = patches.patch_idx[start : start + chunk_size]
        local, _ = normalize_patches(points, idx, patches.center_idx[start : start + chunk_size])
        yield start, idx, local
