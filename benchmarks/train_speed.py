"""Training throughput of the full network: patches per second, split by stage.

    .venv/bin/python benchmarks/train_speed.py                          # K=256, B=32, 2 threads
    .venv/bin/python benchmarks/train_speed.py --precisions 32 bf16 --steps 10

One training step = data (random kNN patches from 100k-point clouds: extraction,
normalisation, the optional rotation; ``TrainPatchDataset``), forward, loss, backward and
the Adam step, each timed on its own (``time.perf_counter``; CPU ops are synchronous).
``bf16`` wraps forward and loss in ``torch.autocast`` as Lightning's ``bf16-mixed`` does;
on CPUs without AVX-512 BF16/AMX it is emulated and slower than float32. Paths are
interleaved step by step so machine load hits them alike; the median step is reported.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--patch-size", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=6, help="timed steps per path (after 1 warm-up)")
    ap.add_argument("--precisions", nargs="+", default=["32", "bf16"])
    ap.add_argument("--points", type=int, default=100_000)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from normalstitch.data.datasets import TrainPatchDataset
    from normalstitch.data.sources import SyntheticSource
    from normalstitch.models import PatchNet, PatchNormalLoss

    shapes = SyntheticSource(shapes=["sphere", "box", "torus", "star_sharp"],
                             num_points=args.points, categories=["low"], eval_points=100,
                             seed=0).shapes()
    data = TrainPatchDataset(shapes, args.patch_size, patches_per_shape=10_000,
                             batch_size=args.batch_size, seed=0)
    paths = {}
    for precision in args.precisions:
        torch.manual_seed(0)
        net = PatchNet("full").train()
        paths[precision] = (net, torch.optim.Adam(net.parameters(), lr=1e-4))
    loss_fn = PatchNormalLoss()
    times: dict[str, dict[str, list[float]]] = {
        p: {k: [] for k in ("data", "forward", "backward", "optimizer")} for p in paths
    }
    for step in range(args.steps + 1):
        for precision, (net, opt) in paths.items():
            t0 = time.perf_counter()
            batch = data[(0, step)]
            t1 = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                out = net(batch["points"])
                loss = loss_fn(out, batch["normals"], batch["points"])
            t2 = time.perf_counter()
            loss.backward()
            t3 = time.perf_counter()
            opt.step()
            opt.zero_grad(set_to_none=True)
            t4 = time.perf_counter()
            if step == 0:
                continue  # warm-up: kd-trees, allocator, oneDNN primitive caches
            for key, value in zip(times[precision], (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                times[precision][key].append(value)

    print(f"K={args.patch_size} B={args.batch_size} threads={args.threads} "
          f"({args.steps} timed steps, median)")
    for precision, stages in times.items():
        med = {k: statistics.median(v) for k, v in stages.items()}
        total = sum(med.values())
        split = ", ".join(f"{k} {1e3 * v:.0f} ms ({100 * v / total:.0f}%)" for k, v in med.items())
        print(f"  {precision:>4}: {total:.2f} s/step = {args.batch_size / total:.1f} patches/s  "
              f"[{split}]")


if __name__ == "__main__":
    main()
