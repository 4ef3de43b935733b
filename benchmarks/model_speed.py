"""PatchNet forward and training-step cost: naive edge tensor vs the factorised fast paths.

    .venv/bin/python benchmarks/model_speed.py                   # full table (~5 min on 2 cores)
    .venv/bin/python benchmarks/model_speed.py --repeats 2 --threads 1

Paths, all timed in the same process and interleaved (so machine load hits them alike):
``naive`` (the literal (B, 2C, K, k) edge tensor, ``use_naive_edges``: the code before the
speed work), ``fast`` (factorised EdgeConv; max/min trick with folded BatchNorm in eval,
exact edge batch statistics in training) and ``fast+qst64`` (``qst_points=64``, the QST
on a 64-point subsample; not exact, a different model). Forward: ``eval()`` +
``torch.inference_mode()``, ms per patch point. Training step: forward, loss, backward,
Adam step. Best of ``--repeats`` after one warm-up.
"""

from __future__ import annotations

import argparse
import copy

import torch

from normalstitch.models import PatchNet, PatchNormalLoss
from normalstitch.models.patch_net import use_naive_edges
from normalstitch.utils.timing import best_of


def _nets(variant: str) -> dict[str, PatchNet]:
    torch.manual_seed(0)
    fast = PatchNet(variant)
    return {
        "naive": use_naive_edges(copy.deepcopy(fast)),
        "fast": fast,
        "fast+qst64": PatchNet(variant, qst_points=64),
    }


def forward_ms_per_point(net: PatchNet, batch: int, k: int, repeats: int) -> float:
    """Eval forward time per patch point, in ms."""
    pts = torch.randn(batch, k, 3)
    net.eval()

    def run() -> None:
        with torch.inference_mode():
            net(pts)

    return best_of(run, repeats) * 1e3 / (batch * k)


def train_step_s(net: PatchNet, batch: int, k: int, repeats: int) -> float:
    """Seconds per training step (forward + loss + backward + Adam)."""
    net.train()
    loss_fn = PatchNormalLoss()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    pts = torch.randn(batch, k, 3)
    normals = torch.nn.functional.normalize(torch.randn(batch, k, 3), dim=-1)

    def run() -> None:
        opt.zero_grad(set_to_none=True)
        loss_fn(net(pts), normals, pts).backward()
        opt.step()

    return best_of(run, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="full")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-train", action="store_true")
    args = parser.parse_args()
    nets = _nets(args.variant)
    cases = [("forward ms/pt", 32, 256)]
    if not args.skip_train:
        cases += [("train s/step", 32, 256), ("train s/step", 16, 64)]
    print(f"variant={args.variant}, torch {torch.__version__}, best of {args.repeats}")
    print(f"{'measure':<14} {'B x K':>9} {'thr':>3} " + " ".join(f"{n:>11}" for n in nets)
          + "   speed-up fast, fast+qst64")
    for threads in args.threads:
        torch.set_num_threads(threads)
        for what, batch, k in cases:
            fn = forward_ms_per_point if what.startswith("forward") else train_step_s
            # interleaved: one round over all paths, repeated, keeping each path's best
            times = {name: float("inf") for name in nets}
            for _ in range(max(1, args.repeats // 2)):
                for name, net in nets.items():
                    times[name] = min(times[name], fn(net, batch, k, 2))
            base = times["naive"]
            print(f"{what:<14} {f'{batch}x{k}':>9} {threads:>3} "
                  + " ".join(f"{t:>11.4f}" for t in times.values())
                  + f"   {base / times['fast']:.1f}x, {base / times['fast+qst64']:.1f}x", flush=True)


if __name__ == "__main__":
    main()
