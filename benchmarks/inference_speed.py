"""Inference speed and memory, stage by stage, against the PCA baseline on the same cloud.

    .venv/bin/python benchmarks/inference_speed.py                 # N = 10k, 100k, 1M
    .venv/bin/python benchmarks/inference_speed.py --sizes 100000 --ckpt PATH
    .venv/bin/python benchmarks/inference_speed.py --sizes 100000 \
        --ckpt LEAN.ckpt PLAIN.ckpt --options saved plain+r12     # checkpoints x options

Each size runs in its own subprocess so that its peak resident memory (ru_maxrss) is its own.
Stages: I/O (write + read the cloud as binary PLY), patch set construction (FPS + kNN +
coverage), network, stitching, the cloud fit head (a checkpoint with one), refinement. Figures are printed and written as JSON
(benchmarks/results/inference_speed.json). Weights do not change the cost, so without
``--ckpt`` an untrained default model (conf/model/patch_net.yaml) is timed. Several
checkpoints (``--ckpt A B``) run every option each, in one run, so a lean model and the
plain network are timed side by side on the same machine; option ``saved`` is a
checkpoint's own inference settings (precision, QST subsample, overlap), ``rN`` an overlap
(``inference_options.parse_option``). The first (checkpoint, option) pair is the baseline
of the speed-up lines.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _model(ckpt: str | None):
    if ckpt:
        from normalstitch.inference import load_model

        return load_model(ckpt)
    import hydra
    from hydra import compose, initialize_config_dir

    import normalstitch  # noqa: F401  (registers resolvers)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["logger=[]"])
    return hydra.utils.instantiate(cfg.model)


def _label(ckpt: str | None, option: str) -> str:
    """``"default:saved"``: the checkpoint's file stem (``untrained``) and the option."""
    return f"{Path(ckpt).stem if ckpt else 'untrained'}:{option}"


def run_one(n: int, args: argparse.Namespace) -> dict:
    """Times every stage for one cloud of ``n`` points (run in a fresh process)."""
    import torch

    from normalstitch.baselines import PCANormals
    from normalstitch.data.sources import SyntheticSource
    from normalstitch.inference import NormalEstimator
    from normalstitch.io import read_point_cloud, write_point_cloud

    torch.set_num_threads(os.cpu_count() or 1)
    shape = SyntheticSource(shapes=[args.shape], num_points=n, categories=[args.category],
                            eval_points=min(n, 5000), seed=0).shapes()[0]
    points = shape.points
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cloud.ply"
        t0 = time.perf_counter()
        write_point_cloud(path, points)
        points = read_point_cloud(path).points
        io_s = time.perf_counter() - t0

    from inference_options import parse_option  # benchmarks/ is this script's sys.path[0]

    options = parse_option(args.option)
    # an option's rN wins; else --overlap; else (None) the checkpoint's own
    options.setdefault("overlap", args.overlap)
    estimator = NormalEstimator(_model(args.ckpt), patch_size=args.patch_size,
                                batch_size=args.batch_size, device="cpu", **options)
    normals, report = estimator.predict(points)
    stages = dict(report.seconds)
    stages["io"] = io_s
    total = sum(stages.values())

    t0 = time.perf_counter()
    PCANormals(64).predict(points)
    pca_s = time.perf_counter() - t0
    from normalstitch.metrics import angle_errors_deg, rmse_deg

    rmse = float(rmse_deg(angle_errors_deg(normals[shape.eval_idx], shape.normals[shape.eval_idx])))
    return {
        "num_points": n, "ckpt": args.ckpt, "option": args.option,
        "qst_points": estimator.qst_points, "precision": estimator.precision,
        "patch_size": report.patch_size, "num_patches": report.num_patches,
        "overlap": round(report.overlap, 2), "seconds": {k: round(v, 4) for k, v in stages.items()},
        "total_s": round(total, 4), "ms_per_point": round(1000 * total / n, 5),
        "stitching_share": round(stages["stitching"] / total, 4),
        "refine_share": round(stages.get("refine", 0.0) / total, 4),
        "cloud_fit_share": round(stages.get("cloud_fit", 0.0) / total, 4),
        "pca64_s": round(pca_s, 4), "pca64_ms_per_point": round(1000 * pca_s / n, 5),
        "ratio_to_pca": round(total / pca_s, 3),
        "peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 3),
        "rmse_untrained_or_ckpt": round(rmse, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--patch-size", type=int, default=256)
    parser.add_argument("--overlap", type=float, default=None,
                        help="overlap r (default: each checkpoint's own; 12 untrained)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--shape", default="torus")
    parser.add_argument("--category", default="low",
                        help="the cloud's noise/density category (none, low, med, high, ...)")
    parser.add_argument("--ckpt", nargs="+", default=[None],
                        help="checkpoint(s); default: an untrained default model")
    parser.add_argument("--options", nargs="+", default=["plain"],
                        help="inference options timed one after the other per size (plain, "
                             "bf16, qstN, bf16+qstN, mean+norefine, mean+auto, ...; see "
                             "inference_options.parse_option)")
    parser.add_argument("--option", default="plain", help=argparse.SUPPRESS)
    parser.add_argument("--single", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "inference_speed.json"))
    args = parser.parse_args()

    if args.single is not None:
        args.ckpt = args.ckpt[0]  # one checkpoint per subprocess
        print(json.dumps(run_one(args.single, args)))
        return

    runs = [(n, ckpt, option) for n in args.sizes for ckpt in args.ckpt for option in args.options]
    rows = []
    for n, ckpt, option in runs:
        cmd = [sys.executable, __file__, "--single", str(n), "--patch-size", str(args.patch_size),
               "--batch-size", str(args.batch_size), "--shape", args.shape,
               "--category", args.category, "--option", option]
        cmd += ["--overlap", str(args.overlap)] if args.overlap is not None else []
        cmd += ["--ckpt", ckpt] if ckpt else []
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            print(proc.stderr, file=sys.stderr)
            raise SystemExit(f"size {n} ({_label(ckpt, option)}) failed")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["label"] = _label(ckpt, option)
        rows.append(row)
        s = row["seconds"]
        print(f"N={n:>9,d} {row['label']:>18}  K={row['patch_size']} M={row['num_patches']} "
              f"r={row['overlap']:>5} qst={row['qst_points'] or 'all'} {row['precision']}  "
              f"total {row['total_s']:8.2f}s = {row['ms_per_point']:.4f} ms/pt  "
              f"[patches {s['patches']:.2f}s, network {s['network']:.2f}s, "
              f"stitching {s['stitching']:.2f}s ({100 * row['stitching_share']:.1f}%), "
              f"refine {s.get('refine', 0.0):.2f}s ({100 * row['refine_share']:.1f}%), "
              f"cloud fit {s.get('cloud_fit', 0.0):.2f}s ({100 * row['cloud_fit_share']:.1f}%), "
              f"io {s['io']:.2f}s]  peak {row['peak_rss_gb']:.2f} GB  "
              f"PCA(k=64) {row['pca64_s']:.2f}s -> ours/PCA = {row['ratio_to_pca']:.2f}",
              flush=True)
    for label in dict.fromkeys(r["label"] for r in rows):
        by_n = {r["num_points"]: r for r in rows if r["label"] == label}
        if 100_000 in by_n and 1_000_000 in by_n:
            print(f"{label}: 1M / 100k time ratio "
                  f"{by_n[1_000_000]['total_s'] / by_n[100_000]['total_s']:.2f} (linear = 10)")
    first = rows[0]["label"]
    base = {r["num_points"]: r["total_s"] for r in rows if r["label"] == first}
    for r in rows:
        if r["label"] != first and r["num_points"] in base:
            print(f"N={r['num_points']:,d} {r['label']}: {base[r['num_points']] / r['total_s']:.2f}x"
                  f" faster than {first}")
    payload = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                           "python": platform.python_version()},
               "settings": vars(args) | {"single": None, "option": None}, "results": rows}
    from normalstitch.utils.atomic import atomic_write

    with atomic_write(args.out, "w") as fh:
        json.dump(payload, fh, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
