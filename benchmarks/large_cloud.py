"""Time and peak memory of inference on large clouds, stage by stage.

    .venv/bin/python benchmarks/large_cloud.py --sizes 1000000 2000000 10000000 --fake-net
    .venv/bin/python benchmarks/large_cloud.py --sizes 20000 100000          # real network

Each size runs in a fresh subprocess so that its peak resident set size (``ru_maxrss``) is
its own. The cloud is a noisy torus (``normalstitch.data.synthetic.torus`` plus Gaussian
noise of 0.1% of its diagonal). ``--fake-net`` replaces the network by a stand-in returning
constant normals, which costs nothing, so the figures show what patch-set construction,
normalisation and stitching cost in time and memory on their own. Without it an untrained
default model (``conf/model/patch_net.yaml``; weights do not change the cost) runs at
``--patch-size`` (default 256) and ``--overlap`` (default 12); with ``--ckpt`` every setting
not given on the command line (patch size, overlap, QST points, precision, stitching,
refinement) is the checkpoint's own, so

    .venv/bin/python benchmarks/large_cloud.py --sizes 10000000 --threads 1 \
        --ckpt src/normalstitch/pretrained/fast_net.ckpt

times a model exactly as it ships. ``--threads`` sets torch's intra-op threads (default: all
cores), so a long run can leave a core free.

``--tiled BUDGET`` writes the torus as a LAZ file (in ``--work-dir``, default a temporary
folder), generated and written one million points at a time (each chunk a torus of its
own seed, so the cloud is never held), and runs ``normalstitch.inference.estimate_tiled``
on it with ``max_points_in_memory=BUDGET``: streamed reading, the tile plan, duplicates,
the centre layout (whole-cloud FPS up to 20M points, per tile above), the tiles, the
streaming LAZ writer, with the per-stage seconds and the peak RSS of the run (the LAZ
writing before it is timed as ``generate_s``, its memory reported as
``rss_after_cloud_mib``)::

    .venv/bin/python benchmarks/large_cloud.py --sizes 1000000 10000000 --fake-net \
        --ckpt fast_net --tiled 2000000
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb() -> float:
    """Peak resident set size of this process so far, in MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _model():
    import hydra
    from hydra import compose, initialize_config_dir

    import normalstitch  # noqa: F401  (registers the config resolvers)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["logger=[]"])
    return hydra.utils.instantiate(cfg.model)


def _fake_predict(points, qst_points=None, fit_head=True):
    """Constant normals and unit weights for (B, K, 3) patches: a network that costs ~0."""
    import torch

    b, k, _ = points.shape
    normals = torch.zeros(b, k, 3, device=points.device)
    normals[..., 2] = 1.0
    return normals, torch.ones(b, k, device=points.device)


def run_one(n: int, args: argparse.Namespace) -> dict:
    """Runs one size in this process and returns its figures."""
    import numpy as np
    import torch

    from normalstitch.data.synthetic import torus
    from normalstitch.inference import NormalEstimator

    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    t0 = time.perf_counter()
    if args.tiled:  # the cloud is generated and written a chunk at a time, never held
        points = None
    else:
        rng = np.random.default_rng(0)
        points, _ = torus(n, rng)
        diag = float(np.linalg.norm(points.max(0) - points.min(0)))
        points = (points + rng.normal(scale=1e-3 * diag, size=points.shape)).astype(np.float32)
    gen_s = time.perf_counter() - t0
    rss_cloud = _rss_mb()

    if args.ckpt:
        from normalstitch.inference import load_model

        model = load_model(args.ckpt)
    else:
        model = _model()
    if args.fake_net:
        model.predict_patches = _fake_predict
    if args.tiled:
        return _run_tiled(n, points, model, args, gen_s, rss_cloud)
    if not args.ckpt:  # an untrained model saves no inference settings of its own
        args.patch_size = args.patch_size or 256
        args.overlap = args.overlap or 12.0
    estimator = NormalEstimator(
        model, patch_size=args.patch_size, overlap=args.overlap, batch_size=args.batch_size,
        device="cpu", qst_points=args.qst_points, precision=args.precision,
    )
    t1 = time.perf_counter()
    normals, report = estimator.predict(points)
    total_s = time.perf_counter() - t1
    finite = np.isfinite(normals).all(axis=1)
    return {
        "points": n, "fake_net": bool(args.fake_net), "ckpt": args.ckpt,
        "threads": torch.get_num_threads(), "qst_points": estimator.qst_points or 0,
        "precision": estimator.precision, "strategy": estimator.strategy,
        "refine": getattr(estimator.refine, "mode", None), "patch_size": report.patch_size,
        "patches": report.num_patches, "overlap": round(report.overlap, 2),
        "generate_s": round(gen_s, 2),
        "stage_s": {k: round(v, 2) for k, v in report.seconds.items()},
        "predict_s": round(total_s, 2),
        "rss_after_cloud_mib": round(rss_cloud), "peak_rss_mib": round(_rss_mb()),
        "all_finite": bool(finite.all()),
    }


_CHUNK = 1_000_000


def _torus_chunk(start: int, n: int):
    """Points ``start .. start + 1M`` of the benchmark's noisy torus, generated on their own
    (seeded by the chunk), so a 50M-point cloud is written without ever being held."""
    import numpy as np

    from normalstitch.data.synthetic import torus

    rng = np.random.default_rng([0, start // _CHUNK])
    points, _ = torus(min(_CHUNK, n - start), rng)
    diag = float(np.linalg.norm(points.max(0) - points.min(0)))
    return points + rng.normal(scale=1e-3 * diag, size=points.shape)


def _run_tiled(n: int, points, model, args: argparse.Namespace, gen_s: float,
               rss_cloud: float) -> dict:
    """Writes the cloud as LAZ, one generated chunk at a time (``points`` is None: the peak
    memory is the tiled run's own), and estimates it in tiles (``--tiled``)."""
    import tempfile

    import laspy
    import numpy as np

    from normalstitch.inference import NormalEstimator, estimate_tiled

    folder = Path(args.work_dir or tempfile.mkdtemp(prefix="large_cloud_"))
    folder.mkdir(parents=True, exist_ok=True)
    src, dst = folder / f"torus_{n}.laz", folder / f"torus_{n}_normals.laz"
    header = laspy.LasHeader(point_format=1, version="1.4")
    header.scales, header.offsets = [1e-4] * 3, [0.0] * 3
    t0 = time.perf_counter()
    with laspy.open(str(src), mode="w", header=header) as writer:
        for start in range(0, n, _CHUNK):
            rec = laspy.ScaleAwarePointRecord.zeros(min(_CHUNK, n - start), header=header)
            part = _torus_chunk(start, n) * 100.0
            rec.x, rec.y, rec.z = part[:, 0], part[:, 1], part[:, 2]
            rec.intensity = np.arange(start, start + len(rec), dtype=np.int64) % 65535
            writer.write_points(rec)
    gen_s = time.perf_counter() - t0
    rss_cloud = _rss_mb()
    settings = {} if args.ckpt else {"patch_size": args.patch_size or 256,
                                     "overlap": args.overlap or 12.0}
    for key, value in (("patch_size", args.patch_size), ("overlap", args.overlap)):
        if value is not None:
            settings[key] = value
    estimator = NormalEstimator(model, batch_size=args.batch_size, device="cpu",
                                qst_points=args.qst_points, precision=args.precision, **settings)
    t1 = time.perf_counter()
    summary = estimate_tiled(src, dst, estimator=estimator, max_points_in_memory=args.tiled,
                             work_dir=folder)
    total_s = time.perf_counter() - t1
    if not args.work_dir:
        src.unlink()
        dst.unlink()
        folder.rmdir()
    return {
        "points": n, "tiled": args.tiled, "fake_net": bool(args.fake_net), "ckpt": args.ckpt,
        "tiles": summary["tiles"], "max_tile_points": summary["max_tile_points"],
        "centres": summary["centres"], "merged_duplicates": summary["merged_duplicates"],
        "fps_patches": summary["fps_patches"], "patches_run": summary["patches_run"],
        "halo": round(summary["halo"], 3), "generate_s": round(gen_s, 2),
        "stage_s": summary["seconds"], "predict_s": round(total_s, 2),
        "us_per_point": {k: round(1e6 * v / n, 2) for k, v in summary["seconds"].items()},
        "rss_after_cloud_mib": round(rss_cloud), "peak_rss_mib": round(_rss_mb()),
    }


def main() -> None:
    """Parses arguments; the parent loops over sizes, each child runs one."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000_000, 2_000_000])
    parser.add_argument("--patch-size", type=int, default=None,
                        help="K (default: the checkpoint's, 256 untrained)")
    parser.add_argument("--overlap", type=float, default=None,
                        help="r (default: the checkpoint's, 12 untrained)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--fake-net", action="store_true")
    parser.add_argument("--ckpt", default=None, help="a trained checkpoint (default: untrained)")
    parser.add_argument("--qst-points", type=int, default=None,
                        help="QST subsample (0: all K; default: the checkpoint's)")
    parser.add_argument("--precision", default=None, choices=["32", "bf16", "auto"],
                        help="default: the checkpoint's (32 untrained)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads (default: all cores)")
    parser.add_argument("--tiled", type=int, default=None, metavar="BUDGET",
                        help="write a LAZ and run estimate_tiled(max_points_in_memory=BUDGET)")
    parser.add_argument("--work-dir", default=None,
                        help="--tiled: folder of the LAZ files and temporaries (kept)")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(run_one(args.child, args)))
        return
    rows = []
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--child", str(n), "--batch-size", str(args.batch_size)]
        for flag, value in (("--patch-size", args.patch_size), ("--overlap", args.overlap),
                            ("--qst-points", args.qst_points), ("--precision", args.precision),
                            ("--threads", args.threads), ("--tiled", args.tiled),
                            ("--work-dir", args.work_dir)):
            if value is not None:
                cmd += [flag, str(value)]
        if args.ckpt:
            cmd += ["--ckpt", args.ckpt]
        if args.fake_net:
            cmd.append("--fake-net")
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"N={n}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
            continue
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
