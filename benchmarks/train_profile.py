"""Where a training step's time goes, by operator (torch.profiler), full or lean network.

    .venv/bin/python benchmarks/train_profile.py                 # full network, 2 threads
    .venv/bin/python benchmarks/train_profile.py --net lean --steps 3

The same step as ``train_speed.py`` (random kNN patches of 100k-point clouds, forward,
loss, backward, Adam), one warm-up step, then ``--steps`` profiled steps; prints the
operators by self CPU time. ``train_speed.py`` gives the stage split and the comparison
with older code; this gives the operators inside the stages.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

_SPEED = Path(__file__).resolve().parent / "train_speed.py"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--net", default="full", help="full | lean (train_speed.NETS)")
    ap.add_argument("--patch-size", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--rows", type=int, default=25)
    args = ap.parse_args()

    import torch
    from torch.profiler import ProfilerActivity, profile

    spec = importlib.util.spec_from_file_location("train_speed", _SPEED)
    train_speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train_speed)

    torch.set_num_threads(args.threads)
    data, net, opt, loss_fn = train_speed.training_setup(args.net, args.patch_size,
                                                         args.batch_size, args.points)

    def step(i: int) -> None:
        batch = data[(0, i)]
        loss = loss_fn(net(batch["points"]), batch["normals"], batch["points"])
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    step(0)  # warm-up: kd-trees, allocator, oneDNN primitive caches
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(1, args.steps + 1):
            step(i)
    print(f"{args.net} network, K={args.patch_size} B={args.batch_size} "
          f"threads={args.threads}, {args.steps} steps")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))


if __name__ == "__main__":
    main()
