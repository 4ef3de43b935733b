"""Does a low confidence mark a large error? Error by confidence decile on meshes/val.

    .venv/bin/python benchmarks/confidence.py                          # 2 meshes x 6 categories
    .venv/bin/python benchmarks/confidence.py --meshes cow --categories none high --points 20000

Runs the shipped model (or ``--ckpt``) with its own inference settings and
``return_confidence=True`` on held-out meshes/val clouds, scores the PCPNet evaluation points
(unoriented angle to the mesh's face normal) and pools them over all clouds into ten
confidence deciles. Printed: each decile's confidence range, its RMSE and its share of
points over 10 and 30 degrees, then the Spearman correlation of confidence with error and
the RMSE left after dropping the least confident 10 % / 20 % (what a user filtering on the
field gets). The confidence is the candidates' agreement (``PatchStitcher.confidence``): a
property of the network's patches, so it says nothing about what the guided refinement did.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def decile_table(confidence: np.ndarray, error_deg: np.ndarray, bins: int = 10) -> list[dict]:
    """Pools points into ``bins`` confidence quantile bins.

    Args:
        confidence: (P,) confidence of each scored point.
        error_deg: (P,) its unoriented angle error, degrees.

    Returns:
        One dict per bin, lowest confidence first: ``lo``, ``hi`` (confidence range),
        ``points``, ``rmse``, ``over10``, ``over30`` (shares).
    """
    order = np.argsort(confidence, kind="stable")
    rows = []
    for part in np.array_split(order, bins):
        err = error_deg[part]
        rows.append({"lo": float(confidence[part].min()), "hi": float(confidence[part].max()),
                     "points": int(part.size), "rmse": float(np.sqrt(np.mean(err ** 2))),
                     "over10": float((err > 10).mean()), "over30": float((err > 30).mean())})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=["cow", "spot"])
    ap.add_argument("--categories", nargs="+",
                    default=["none", "low", "med", "high", "gradient", "stripes"])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--ckpt", default=None)
    args = ap.parse_args()

    from scipy.stats import spearmanr

    from normalstitch.data.sources import MeshSource
    from normalstitch.inference import NormalEstimator, load_model
    from normalstitch.metrics.angles import angle_errors_deg
    from normalstitch.utils.config import repo_root

    # the clouds `evaluate data=meshes` scores (same seed, cached in .cache)
    source = MeshSource(split="val", names=args.meshes, num_points=args.points,
                        categories=args.categories, seed=1042, cache_dir=repo_root() / ".cache")
    estimator = NormalEstimator(load_model(args.ckpt), device="cpu")
    confidences, errors = [], []
    print("| cloud | points | RMSE | mean confidence | Spearman(conf, error) | s |")
    print("|---|---:|---:|---:|---:|---:|")
    for shape in source.shapes():
        t0 = time.perf_counter()
        normals, confidence, _ = estimator.predict(shape.points, return_confidence=True)
        idx = shape.eval_idx
        err = np.asarray(angle_errors_deg(normals[idx], shape.normals[idx]))
        conf = confidence[idx]
        confidences.append(conf)
        errors.append(err)
        rho = spearmanr(conf, err).statistic
        print(f"| {shape.name} | {idx.size} | {np.sqrt(np.mean(err ** 2)):.2f} | "
              f"{conf.mean():.3f} | {rho:+.3f} | {time.perf_counter() - t0:.0f} |", flush=True)
    conf, err = np.concatenate(confidences), np.concatenate(errors)
    print(f"\nAll {len(errors)} clouds pooled ({conf.size} points):\n")
    print("| confidence decile | range | RMSE | > 10 deg | > 30 deg |")
    print("|---|---|---:|---:|---:|")
    for i, row in enumerate(decile_table(conf, err)):
        print(f"| {i + 1} | {row['lo']:.3f}-{row['hi']:.3f} | {row['rmse']:.2f} | "
              f"{100 * row['over10']:.1f} % | {100 * row['over30']:.1f} % |")
    print(f"\nSpearman(confidence, error) = {spearmanr(conf, err).statistic:+.3f}")
    for drop in (0.1, 0.2):
        keep = conf >= np.quantile(conf, drop)
        print(f"RMSE of all points {np.sqrt(np.mean(err ** 2)):.2f}; without the least "
              f"confident {int(100 * drop)} %: {np.sqrt(np.mean(err[keep] ** 2)):.2f}")


if __name__ == "__main__":
    main()
