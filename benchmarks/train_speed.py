"""Training throughput of the full network: patches per second, split by stage.

    .venv/bin/python benchmarks/train_speed.py                          # K=256, B=32, 2 threads
    .venv/bin/python benchmarks/train_speed.py --baseline 41462d6       # against an older commit
    .venv/bin/python benchmarks/train_speed.py --precisions 32 bf16 --steps 10
    .venv/bin/python benchmarks/train_speed.py --baseline 41462d6 --precisions 32 --nets full lean

One training step = data (random kNN patches from 100k-point clouds: extraction,
normalisation, the optional rotation; ``TrainPatchDataset``), forward, loss, backward and
the Adam step, each timed on its own (``time.perf_counter``; CPU ops are synchronous).
``bf16`` wraps forward and loss in ``torch.autocast`` as Lightning's ``bf16-mixed`` does;
on CPUs without AVX-512 BF16/AMX it is emulated and slower than float32.

Every path (precision x code version) runs in its own worker process, so ``--baseline REV``
can time the code of an older commit (``git archive REV src``, imported from a temporary
folder) beside the working tree's. The workers take turns step by step, so machine load
hits every path alike; the median step is reported, and the speed-up of each path over the
baseline of the same precision.

``--nets`` names the networks of the working tree's code to time (:data:`NETS`): ``full``
is the paper's network as configured by default; ``lean`` is the shipped ``fast`` model's
(``+experiment=fast_model``: the QST on a random 64 of the 256 points in training,
k=16), a different model, trained with exactly what its inference runs. A baseline commit
always times ``full``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STAGES = ("data", "forward", "backward", "optimizer")
#: networks of the working tree that ``--nets`` can time: PatchNet keyword arguments
NETS = {"full": {}, "lean": {"qst_points": 64, "k": 16}}


def training_setup(net_name: str, patch_size: int, batch_size: int, points: int):
    """``(data, net, optimiser, loss)`` of the timed step: random kNN patches of four
    analytic clouds, ``PatchNet("full", **NETS[net_name])`` in training mode, Adam."""
    import torch

    from normalstitch.data.datasets import TrainPatchDataset
    from normalstitch.data.sources import SyntheticSource
    from normalstitch.models import PatchNet, PatchNormalLoss

    shapes = SyntheticSource(shapes=["sphere", "box", "torus", "star_sharp"],
                             num_points=points, categories=["low"], eval_points=100,
                             seed=0).shapes()
    data = TrainPatchDataset(shapes, patch_size, patches_per_shape=10_000,
                             batch_size=batch_size, seed=0)
    torch.manual_seed(0)
    net = PatchNet("full", **NETS[net_name]).train()
    return data, net, torch.optim.Adam(net.parameters(), lr=1e-4), PatchNormalLoss()


def worker(args: argparse.Namespace) -> None:
    """Builds one path, then times one step per line read from stdin (JSON per step)."""
    import torch

    torch.set_num_threads(args.threads)
    data, net, opt, loss_fn = training_setup(args.net, args.patch_size, args.batch_size,
                                             args.points)
    bf16 = args.worker == "bf16"
    step = 0
    print("ready", flush=True)
    for _ in sys.stdin:
        t0 = time.perf_counter()
        batch = data[(0, step)]
        t1 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = net(batch["points"])
            loss = loss_fn(out, batch["normals"], batch["points"])
        t2 = time.perf_counter()
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        opt.zero_grad(set_to_none=True)
        t4 = time.perf_counter()
        step += 1
        print(json.dumps({"times": [t1 - t0, t2 - t1, t3 - t2, t4 - t3],
                          "loss": float(loss.detach())}), flush=True)


def baseline_src(rev: str, into: Path) -> Path:
    """Extracts ``src/`` of git revision ``rev`` into ``into``; returns the import root."""
    archive = into / "src.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--patch-size", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=6, help="timed steps per path (after 1 warm-up)")
    ap.add_argument("--precisions", nargs="+", default=["32", "bf16"], choices=["32", "bf16"])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also time the code of this git revision (e.g. a commit before a change)")
    ap.add_argument("--nets", nargs="+", default=["full"], choices=sorted(NETS),
                    help="networks of the working tree to time (the baseline times full)")
    ap.add_argument("--net", default="full", help=argparse.SUPPRESS)
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        worker(args)
        return

    with tempfile.TemporaryDirectory() as tmp:
        # (code label, import root, network)
        paths = [("current" if net == "full" else f"current {net}", REPO / "src", net)
                 for net in args.nets]
        if args.baseline:
            paths.insert(0, (f"baseline {args.baseline}", baseline_src(args.baseline, Path(tmp)),
                             "full"))
        common = [f"--{k.replace('_', '-')}={getattr(args, k)}"
                  for k in ("patch_size", "batch_size", "threads", "points")]
        workers = {}
        for code, root, net in paths:
            for precision in args.precisions:
                env = {**os.environ, "PYTHONPATH": str(root)}
                # this script runs every worker; PYTHONPATH picks the code it imports
                proc = subprocess.Popen(
                    [sys.executable, __file__, f"--worker={precision}", *common, f"--net={net}"],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
                if proc.stdout.readline().strip() != "ready":
                    raise RuntimeError(f"train_speed: the {code} {precision} worker failed to start")
                workers[(code, precision)] = proc
        times = {key: {s: [] for s in STAGES} for key in workers}
        losses = {key: [] for key in workers}
        for step in range(args.steps + 1):
            for key, proc in workers.items():
                proc.stdin.write("step\n")
                proc.stdin.flush()
                reply = json.loads(proc.stdout.readline())
                losses[key].append(reply["loss"])
                if step == 0:
                    continue  # warm-up: kd-trees, allocator, oneDNN primitive caches
                for stage, value in zip(STAGES, reply["times"]):
                    times[key][stage].append(value)
        for proc in workers.values():
            proc.stdin.close()
            proc.wait()

    print(f"K={args.patch_size} B={args.batch_size} threads={args.threads} "
          f"({args.steps} timed steps, median, paths interleaved)")
    totals = {}
    for (code, precision), stages in times.items():
        med = {k: statistics.median(v) for k, v in stages.items()}
        total = totals[(code, precision)] = sum(med.values())
        split = ", ".join(f"{k} {1e3 * v:.0f} ms ({100 * v / total:.0f}%)" for k, v in med.items())
        speedup = ""
        base = next((t for (c, p), t in totals.items()
                     if p == precision and c.startswith("baseline")), None)
        if base is not None and code.startswith("current"):
            speedup = f"  {base / total:.2f}x the baseline"
        print(f"  {code:>16} {precision:>4}: {total:.2f} s/step = "
              f"{args.batch_size / total:.1f} patches/s  [{split}]{speedup}")
    if args.baseline and "full" in args.nets:  # the same network: the losses must agree
        for precision in args.precisions:
            a = losses[(f"baseline {args.baseline}", precision)]
            b = losses[("current", precision)]
            gap = max(abs(x - y) for x, y in zip(a, b))
            print(f"  {precision:>4}: largest loss difference baseline vs current over "
                  f"{len(a)} steps: {gap:.2e} (same seeds and batches)")


if __name__ == "__main__":
    main()
