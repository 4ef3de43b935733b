"""Time building an inference patch set (FPS, kNN, coverage fix, normalisation).

Usage: ``python benchmarks/patch_set_speed.py --points 100000 --patch-size 256 --patches 4608``.
Prints the best of ``--repeats`` runs per stage and the total; the target is < 2 s for the
defaults on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from normalstitch.geometry import build_inference_patches, build_tree, knn, normalize_patches
from normalstitch.geometry.patch_members import _center_first
from normalstitch.geometry.patch_sets import coverage_patches
from normalstitch.geometry.sampling import farthest_point_sample


def _best(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def noisy_sphere(n: int, noise: float, seed: int) -> np.ndarray:
    """(n, 3) float32 points on the unit sphere plus Gaussian noise of std ``noise``."""
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return (p + noise * rng.standard_normal((n, 3))).astype(np.float32)


def main() -> None:
    """Run the benchmark from the command line."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--patch-size", type=int, default=256)
    ap.add_argument("--patches", type=int, default=4608)
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    pts = noisy_sphere(a.points, a.noise, a.seed)
    k, m = a.patch_size, a.patches
    t_tree, tree = _best(lambda: build_tree(pts), a.repeats)
    t_fps, centers = _best(lambda: farthest_point_sample(pts, m, seed=a.seed), a.repeats)
    t_knn, (_, idx) = _best(lambda: knn(pts, pts[centers], k, tree=tree), a.repeats)
    idx = _center_first(idx, centers)

    def coverage_fix() -> np.ndarray:
        covered = np.zeros(len(pts), bool)
        covered[idx.ravel()] = True
        extra = [i for _, i in coverage_patches(pts, covered, k, tree, a.seed)]
        return np.concatenate([idx, *extra])

    t_fix, patch_idx = _best(coverage_fix, a.repeats)
    ps = build_inference_patches(pts, k, num_patches=m, seed=a.seed, tree=tree)
    np.testing.assert_array_equal(ps.patch_idx, patch_idx)  # the stages are the real builder
    t_norm, _ = _best(lambda: normalize_patches(pts, ps.patch_idx, ps.center_idx), a.repeats)
    total = t_tree + t_fps + t_knn + t_fix + t_norm
    print(f"N={a.points} K={k} M={m} -> {ps.num_patches} patches, overlap r={ps.overlap:.2f}")
    print(f"  kd-tree build   {t_tree * 1e3:8.1f} ms")
    print(f"  FPS             {t_fps * 1e3:8.1f} ms")
    print(f"  kNN             {t_knn * 1e3:8.1f} ms")
    print(f"  coverage fix    {t_fix * 1e3:8.1f} ms  ({ps.num_patches - m} extra patches)")
    print(f"  normalisation   {t_norm * 1e3:8.1f} ms")
    print(f"  total           {total * 1e3:8.1f} ms  (target < 2000 ms)")


if __name__ == "__main__":
    main()
