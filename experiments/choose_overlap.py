"""Choose the inference overlap r (= M K / N) from measured accuracy, on training-split clouds.

    .venv/bin/python experiments/choose_overlap.py                      # shipped model
    .venv/bin/python experiments/choose_overlap.py --meshes angle-block fertility \\
        --categories none low med high --overlaps 12 8 6 4 --ckpt PATH

The cost of inference is proportional to r: every cloud point is seen by about r patches
(the network is 96 % of the time). For each cloud of ``meshes/train`` (never meshes/val,
which is only reported on; sampled with ``--seed``, not the training seeds, so these are new
samples of the surfaces) and each r, one network pass with the checkpoint's own settings
gives the three stitchings the project reports: ``select`` (the paper's), ``mean``, and the
shipped default (``mean`` + the jet-gated refinement of ``conf/stitch/default.yaml``). RMSE
per cloud on its 5,000 evaluation points, PCPNet protocol. One JSON line per (cloud, r) is
appended to ``OUT/overlap.jsonl`` as it is measured (a stopped run keeps what it measured and
a rerun skips it), and the table (mean over clouds per r, and the difference to the first r)
is written to ``OUT/overlap.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from normalstitch.data import CATEGORIES

VARIANTS = ("select", "mean", "shipped")


def score_variants(estimator, shape) -> tuple[dict[str, float], object]:
    """RMSE of :data:`VARIANTS` from one network pass of ``estimator`` over ``shape``.

    ``select`` and ``mean`` without refinement, ``shipped`` = ``mean`` with the
    estimator's (the checkpoint's) refinement; scored on the shape's evaluation points.

    Returns:
        ``({variant: rmse}, the mean variant's InferenceReport)``.
    """
    from normalstitch.metrics import angle_errors_deg, rmse_deg
    from normalstitch.stitching.refine_options import RefineOptions

    variants = {"select": ("select", RefineOptions()), "mean": ("mean", RefineOptions()),
                "shipped": ("mean", estimator.refine)}
    out = estimator.predict_variants(shape.points, variants)
    gt = shape.normals[shape.eval_idx]
    scores = {name: float(rmse_deg(angle_errors_deg(normals[shape.eval_idx], gt)))
              for name, (normals, _) in out.items()}
    return scores, out["mean"][1]


def measure(args: argparse.Namespace) -> list[dict]:
    """Runs every (cloud, r) not yet in ``OUT/overlap.jsonl``; returns all its rows."""
    from normalstitch.data.sources import MeshSource
    from normalstitch.inference import NormalEstimator, load_model

    log_path = args.out / "overlap.jsonl"
    rows = [json.loads(line) for line in log_path.read_text().splitlines()] if log_path.exists() else []
    done = {(r["name"], r["r"]) for r in rows}
    source = MeshSource(root=args.root, split="train", num_points=args.points,
                        categories=args.categories, seed=args.seed, cache_dir=args.cache_dir,
                        names=args.meshes)
    model = load_model(args.ckpt)
    for shape in source.shapes():
        for r in args.overlaps:
            if (shape.name, r) in done:
                continue
            estimator = NormalEstimator(model, overlap=r, strategy="mean")
            start = time.perf_counter()
            scores, report = score_variants(estimator, shape)
            row = {"name": shape.name, "category": shape.category, "r": r,
                   "achieved_r": report.overlap,
                   "seconds": time.perf_counter() - start,
                   "network_s": report.seconds["network"], **scores}
            rows.append(row)
            with log_path.open("a") as fh:  # one line per measurement: nothing is lost
                fh.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)
    return rows


def table(rows: list[dict], overlaps: list[float]) -> str:
    """Markdown: per r, the mean over the clouds measured at *every* r, per variant and
    category, and each variant's average difference to the first r."""
    by_r = {r: {row["name"]: row for row in rows if row["r"] == r} for r in overlaps}
    common = sorted(set.intersection(*(set(v) for v in by_r.values())))
    cats = [c for c in CATEGORIES if any(by_r[overlaps[0]][n]["category"] == c for n in common)]
    lines = [f"{len(common)} clouds measured at every r: {', '.join(common)}", "",
             "| r | variant | " + " | ".join(cats) + " | mean | vs r=" + f"{overlaps[0]:g} | network s/cloud |",
             "|---|---|" + "---:|" * (len(cats) + 3)]
    first = {v: np.mean([by_r[overlaps[0]][n][v] for n in common]) for v in VARIANTS}
    for r in overlaps:
        times = [by_r[r][n]["network_s"] for n in common if by_r[r][n].get("network_s")]
        net = f"{np.mean(times):.1f}" if times else "n/a"
        for v in VARIANTS:
            per_cat = [np.mean([by_r[r][n][v] for n in common if by_r[r][n]["category"] == c])
                       for c in cats]
            mean = np.mean([by_r[r][n][v] for n in common])
            lines.append(f"| {r:g} | {v} | " + " | ".join(f"{x:.2f}" for x in per_cat)
                         + f" | {mean:.2f} | {mean - first[v]:+.2f} | {net} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--meshes", nargs="+", default=["angle-block", "fertility"])
    ap.add_argument("--categories", nargs="+", default=["none", "low", "med", "high"])
    ap.add_argument("--overlaps", type=float, nargs="+", default=[12, 8, 6, 4])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=7, help="cloud sampling seed (not a training seed)")
    ap.add_argument("--root", type=Path, default=None, help="mesh folder (default: meshes/train)")
    ap.add_argument("--cache-dir", default=".cache")
    ap.add_argument("--out", type=Path, default=Path("outputs/choose_overlap"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = measure(args)
    text = table(rows, args.overlaps)
    from normalstitch.utils.atomic import atomic_write

    with atomic_write(args.out / "overlap.md", "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
