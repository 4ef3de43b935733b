"""Inference patch sets: patches that together cover every point of a cloud.

FPS centres first, then coverage rounds (FPS among the uncovered points) until no point is
left outside every patch (:func:`build_inference_patches`); the same set streamed chunk by
chunk for clouds too large to hold all (M, K) indices (:func:`iter_inference_patches`);
the part of a set that reaches some needed points (:func:`patches_reaching`); and the
normalised patches of a set in chunks (:func:`iter_patch_chunks`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.patch_members import (
    _duplicate_patches,
    _patches_at,
    check_patch_mode,
    members_at,
)
from normalstitch.geometry.patch_sampling import _check_cloud, normalize_patches
from normalstitch.geometry.sampling import farthest_point_sample

__all__ = [
    "InferencePatches",
    "build_inference_patches",
    "coverage_patches",
    "iter_inference_patches",
    "iter_patch_chunks",
    "patches_reaching",
]

# Coverage-fix rounds before falling back to one patch per remaining uncovered point (which
# always completes, because every patch contains its own centre).
_MAX_COVER_ROUNDS = 32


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
        idx = members_at(points, cand, k, tree, mode)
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
        idx = members_at(points, centers, k, tree, patch_mode)
        covered[idx.ravel()] = True
        yield centers, idx
    for c, idx in coverage_patches(points, covered, k, tree, seed, patch_mode):
        for start in range(0, c.shape[0], chunk_size):
            yield c[start : start + chunk_size], idx[start : start + chunk_size]


def coverage_patches(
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
            c, idx = uncovered, members_at(points, uncovered, k, tree, mode)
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
