"""Farthest point sampling (FPS): fast ``fpsample`` kd-line variant + naive reference."""

from __future__ import annotations

import math

import fpsample
import numpy as np

from normalstitch.utils.checks import rows_of_three

__all__ = ["farthest_point_sample", "fps_start_index"]


def _check(points: np.ndarray, m: int, name: str) -> np.ndarray:
    points = rows_of_three(f"{name}: points", points)
    n = points.shape[0]
    if not isinstance(m, (int, np.integer)) or m < 0:
        raise ValueError(f"{name}: m must be a non-negative integer, got {m!r}")
    if m > n:
        raise ValueError(f"{name}: cannot sample m={m} points from a cloud of N={n} points")
    if not np.isfinite(points).all():
        raise ValueError(f"{name}: points contain NaN or inf; drop those points first")
    return points


def fps_start_index(n: int, seed: int) -> int:
    """Deterministic FPS start index in ``[0, n)`` derived from ``seed``."""
    return int(np.random.default_rng(seed).integers(n))


def _bucket_height(n: int) -> int:
    # fpsample's guidance: h=3 for small, 5-7 medium, 9 large clouds; measured fastest at
    # h=7 for 1e5 points. The library also requires 2**h <= n.
    target = min(9, max(3, round(math.log2(max(n, 2))) - 10))
    return max(1, min(target, int(math.log2(n))))


def _fill_repeats(idx: np.ndarray, n: int, m: int, seed: int) -> np.ndarray:
    """Replace repeated indices (clouds with fewer distinct positions than m) by unused ones.

    Once every distinct position is picked, all remaining points lie at distance 0 from the
    selection, so any unused point is an equally valid farthest pick; fpsample instead
    repeats one index, which would produce duplicate patches downstream.
    """
    _, first = np.unique(idx, return_index=True)
    if first.size == m:
        return idx
    kept = idx[np.sort(first)]
    unused = np.setdiff1d(np.arange(n, dtype=np.int64), kept, assume_unique=True)
    unused = np.random.default_rng(seed).permutation(unused)[: m - kept.size]
    return np.concatenate([kept, unused])


def farthest_point_sample(points: np.ndarray, m: int, seed: int = 0) -> np.ndarray:
    """Pick ``m`` well-spread points by farthest point sampling.

    Uses ``fpsample.bucket_fps_kdline_sampling`` (QuickFPS: bucketed kd-tree, exact FPS
    picks up to ties). The start is fixed by ``seed`` via :func:`fps_start_index`, so the
    result is deterministic for a given cloud and seed. Note that fpsample's kd-line variant
    does not keep ``start_idx`` as its first output, so compare it with
    :func:`farthest_point_sample_naive` through the FPS property, not index by index.

    Args:
        points: (N, 3) finite coordinates.
        m: number of samples, ``0 <= m <= N``.
        seed: selects the start point.

    Returns:
        (m,) int64 distinct indices into ``points``, in FPS order.
    """
    points = _check(points, m, "farthest_point_sample")
    n = points.shape[0]
    if m == 0:
        return np.zeros(0, np.int64)
    if m == n:
        # every point is picked; FPS order matters little here and this skips the library
        return np.random.default_rng(seed).permutation(n).astype(np.int64)
    start = fps_start_index(n, seed)
    pc = np.ascontiguousarray(points, dtype=np.float32)
    if n < 8:
        idx = fpsample.fps_sampling(pc, m, start_idx=start)
    else:
        idx = fpsample.bucket_fps_kdline_sampling(pc, m, h=_bucket_height(n), start_idx=start)
    return _fill_repeats(np.asarray(idx, dtype=np.int64), n, m, seed)


def farthest_point_sample_naive(points: np.ndarray, m: int, start_idx: int = 0) -> np.ndarray:
    """O(N m) reference FPS: each pick maximises the distance to the picks so far.

    Args:
        points: (N, 3) coordinates.
        m: number of samples.
        start_idx: the first pick.

    Returns:
        (m,) int64 indices, ``[start_idx, ...]`` in FPS order (ties -> lowest index).
    """
    points = _check(points, m, "farthest_point_sample_naive").astype(np.float64)
    out = np.zeros(m, np.int64)
    if m == 0:
        return out
    out[0] = start_idx
    mind = np.linalg.norm(points - points[start_idx], axis=1)
    for j in range(1, m):
        out[j] = int(np.argmax(mind))
        mind = np.minimum(mind, np.linalg.norm(points - points[out[j]], axis=1))
    return out
