"""The refinement stage alone, timed with its variants interleaved (wide fit head chunks).

    .venv/bin/python benchmarks/refine_speed.py --sizes 100000 --category high \
        --ckpt default --chunks 512 128 --repeats 3

End-to-end figures (``inference_speed.py``) move with the network's time, which on a shared
machine drifts by a quarter between two runs; the refinement's own changes are smaller than
that. This script builds one cloud (``SyntheticSource``: ``--shape`` at ``--category``), takes
PCA normals (k=32) as the stitch a network would hand over, and runs the checkpoint's
refinement (``refine_normals`` with its own block and, if it has one, its wide fit head) in
turns: the hand-set wide fit (``nowidehead``), then the head at each of ``--chunks`` (points a
chunk of ``WideFitHead.fit``), round after round, so that every variant sees the same
machine. It prints each variant's fastest and median seconds and the largest angle between
its normals and the first head variant's (chunks are independent neighbourhoods: 0 up to
float rounding), and writes them to ``benchmarks/results/refine_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000])
    ap.add_argument("--shape", default="torus")
    ap.add_argument("--category", default="high",
                    help="noise/density category (high: the wide stage fires everywhere)")
    ap.add_argument("--ckpt", default="default", help="a checkpoint with a wide fit head")
    ap.add_argument("--chunks", type=int, nargs="+", default=[512, 128],
                    help="points per chunk of the head's pass, one variant each")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.repeats < 1 or any(c < 1 for c in args.chunks):
        raise SystemExit("refine_speed: --repeats and --chunks must be >= 1")

    import numpy as np
    import torch

    import normalstitch.models.wide_head as wide_head_module
    from normalstitch.baselines import PCANormals
    from normalstitch.data.sources import SyntheticSource
    from normalstitch.geometry.knn import build_tree
    from normalstitch.inference import NormalEstimator, load_model
    from normalstitch.metrics import angle_errors_deg
    from normalstitch.stitching.refine import refine_normals

    torch.set_num_threads(os.cpu_count() or 1)
    estimator = NormalEstimator(load_model(args.ckpt), device="cpu")
    options, head = estimator.refine, estimator.wide_head
    if head is None or not options.wide:
        raise SystemExit(f"refine_speed: {args.ckpt} has no wide fit head (or its wide fit is off)")
    rows = []
    for n in args.sizes:
        shape = SyntheticSource(shapes=[args.shape], num_points=n, categories=[args.category],
                                eval_points=min(n, 5000), seed=0).shapes()[0]
        points = shape.points
        stitched = PCANormals(32).predict(points)
        tree = build_tree(points)
        variants = [("hand-set", None, None)] + [(f"head, chunk {c}", head, c) for c in args.chunks]
        times: dict[str, list[float]] = {name: [] for name, _, _ in variants}
        outputs: dict[str, np.ndarray] = {}
        default_chunk = wide_head_module._POINTS_PER_CHUNK
        try:
            for _ in range(args.repeats):
                for name, model, chunk in variants:
                    if chunk is not None:
                        wide_head_module._POINTS_PER_CHUNK = chunk
                    t0 = time.perf_counter()
                    out, info = refine_normals(points, stitched, options, tree=tree, wide_head=model)
                    times[name].append(time.perf_counter() - t0)
                    outputs[name] = out
        finally:
            wide_head_module._POINTS_PER_CHUNK = default_chunk
        first_head = variants[1][0]
        for name, _, chunk in variants:
            diff = float(np.max(angle_errors_deg(outputs[name], outputs[first_head])))
            row = {"num_points": n, "variant": name, "chunk": chunk,
                   "fastest_s": round(min(times[name]), 3),
                   "median_s": round(statistics.median(times[name]), 3),
                   "max_angle_to_first_head_deg": round(diff, 4),
                   "wide_fraction": round(info.get("wide_fraction", 0.0), 3)}
            rows.append(row)
            print(f"N={n:>9,}  {name:<16} fastest {row['fastest_s']:7.2f} s  median "
                  f"{row['median_s']:7.2f} s  max angle to '{first_head}' {diff:.4f} deg",
                  flush=True)
    out_dir = ROOT / "results"
    out_dir.mkdir(exist_ok=True)
    (out_dir / "refine_speed.json").write_text(json.dumps(
        {"machine": platform.processor() or platform.machine(), "threads": torch.get_num_threads(),
         "ckpt": args.ckpt, "shape": args.shape, "category": args.category, "rows": rows},
        indent=2))
    print(f"wrote {out_dir / 'refine_speed.json'}")


if __name__ == "__main__":
    main()
