"""Floating-point work of each network against the time it takes, and the machine's limit.

    .venv/bin/python benchmarks/network_flops.py --ckpt default fast_net RUN/last.ckpt
    .venv/bin/python benchmarks/network_flops.py --ckpt HEAD.ckpt --threads 2 --json out.json
    .venv/bin/python benchmarks/network_flops.py --ckpt HEAD.ckpt --threads 1 --cpu-time  # shared cores

For every checkpoint: FLOPs per patch point of one forward pass (``torch.utils.flop_counter``:
matrix products and convolutions, the bulk of the work; kNN top-k, gathers, maxima and the
3x3 eigen-decompositions are not counted), the same per cloud point at the checkpoint's
overlap r (each point is in r patches), the measured network time per patch point
(float32, batch of ``--batch`` patches of the checkpoint's K, after a warm-up), and the
achieved GFLOP/s. A checkpoint with a fit head is measured twice, head on and off, so the
head's FLOPs and time are their differences. The machine's reference is a large float32
matrix product on the same threads: the gap says how far from the machine's limit the
network runs (gathers and small matrices keep it far below). Figures are printed and, with
``--json``, written there.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path


def matmul_gflops(size: int = 2048, repeats: int = 3) -> float:
    """GFLOP/s of a float32 (size x size) @ (size x size) product: the machine's reference."""
    import torch

    from normalstitch.utils.timing import best_of

    a, b = torch.randn(size, size), torch.randn(size, size)
    return 2 * size**3 / best_of(lambda: a @ b, repeats) / 1e9


def measure(ckpt: str, batch: int, repeats: int, cpu_time: bool = False) -> list[dict]:
    """One row per (checkpoint, head on/off): FLOPs and time per patch point."""
    import time

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from normalstitch.inference import load_model
    from normalstitch.utils.timing import best_of

    clock = time.process_time if cpu_time else time.perf_counter
    model = load_model(ckpt)
    inference = dict(model.hparams.get("inference") or {})
    k = int(inference.get("patch_size") or 256)
    overlap = float(inference.get("overlap") or 12)
    qst = inference.get("qst_points") or None
    points = torch.randn(batch, k, 3, generator=torch.Generator().manual_seed(0))
    heads = [True, False] if getattr(model.net, "fit_head", None) is not None else [True]
    rows = []
    for head in heads:
        def run(head=head):
            return model.predict_patches(points, qst_points=qst, fit_head=head)

        with FlopCounterMode(display=False) as counter:
            run()
        flops = counter.get_total_flops() / (batch * k)
        seconds = best_of(run, repeats, clock) / (batch * k)
        rows.append({
            "checkpoint": Path(ckpt).stem if Path(ckpt).suffix else ckpt,
            "fit_head": head if len(heads) == 2 else None,
            "patch_size": k, "overlap": overlap, "qst_points": qst,
            "mflops_per_patch_point": flops / 1e6,
            "mflops_per_cloud_point": flops * overlap / 1e6,
            "us_per_patch_point": seconds * 1e6,
            "ms_per_cloud_point": seconds * overlap * 1e3,
            "gflops_achieved": flops / seconds / 1e9,
        })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", nargs="+", default=["default", "fast_net"],
                    help="checkpoints or shipped names")
    ap.add_argument("--batch", type=int, default=64, help="patches per forward pass")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="torch threads")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--cpu-time", action="store_true",
                    help="time by this process's CPU time (one thread on a shared machine)")
    args = ap.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    reference = matmul_gflops()
    rows = [row for ckpt in args.ckpt
            for row in measure(ckpt, args.batch, args.repeats, args.cpu_time)]
    print(f"machine: {platform.processor() or platform.machine()}, {torch.get_num_threads()} "
          f"threads, float32 matmul reference {reference:.1f} GFLOP/s")
    print(f"{'checkpoint':<16} {'head':>5} {'MFLOP/patch pt':>15} {'MFLOP/cloud pt':>15} "
          f"{'us/patch pt':>12} {'ms/cloud pt':>12} {'GFLOP/s':>8} {'of ref':>7}")
    for r in rows:
        head = "-" if r["fit_head"] is None else ("on" if r["fit_head"] else "off")
        print(f"{r['checkpoint']:<16} {head:>5} {r['mflops_per_patch_point']:>15.3f} "
              f"{r['mflops_per_cloud_point']:>15.2f} {r['us_per_patch_point']:>12.2f} "
              f"{r['ms_per_cloud_point']:>12.4f} {r['gflops_achieved']:>8.2f} "
              f"{r['gflops_achieved'] / reference:>7.1%}")
    if args.json:
        from normalstitch.utils.atomic import atomic_write

        with atomic_write(args.json, "w") as handle:
            json.dump({"matmul_gflops": reference, "threads": torch.get_num_threads(),
                       "rows": rows}, handle, indent=2)


if __name__ == "__main__":
    main()
