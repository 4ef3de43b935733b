"""Average the weights of several checkpoints of one network (a "model soup").

    .venv/bin/python experiments/weight_average.py OUT.ckpt A.ckpt B.ckpt [C.ckpt ...]

Every floating-point tensor of the state dicts (weights, BatchNorm running statistics) is
the plain mean over the inputs; integer tensors (BatchNorm's batch counter) are the first
input's. The hyper-parameters and inference block are the first input's. Meaningful only for
checkpoints of one lineage (one trained on from the other): v2 -> v3 -> v4 of the default
model. Measured on 6 meshes/val clouds (experiments/results/README.md, "Weight averaging"):
no gain beyond the clouds' noise, so nothing ships from it.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import torch


def average_checkpoints(raws: list[dict]) -> dict:
    """A checkpoint dict whose ``state_dict`` is the mean of ``raws``' state dicts.

    Raises:
        ValueError: fewer than two inputs, or state dicts with different keys or shapes.
    """
    if len(raws) < 2:
        raise ValueError(f"average_checkpoints: needs at least two checkpoints, got {len(raws)}")
    first = raws[0]["state_dict"]
    for i, raw in enumerate(raws[1:], start=1):
        sd = raw["state_dict"]
        if sd.keys() != first.keys():
            diff = sorted(set(sd) ^ set(first))[:5]
            raise ValueError(f"average_checkpoints: checkpoint {i} has other tensors ({diff} ...)")
        bad = [k for k in first if sd[k].shape != first[k].shape]
        if bad:
            raise ValueError(f"average_checkpoints: checkpoint {i} differs in the shape of {bad[:5]}")
    out = copy.deepcopy(raws[0])
    for key, tensor in first.items():
        if tensor.is_floating_point():
            total = sum(raw["state_dict"][key].double() for raw in raws)
            out["state_dict"][key] = (total / len(raws)).to(tensor.dtype)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("inputs", type=Path, nargs="+")
    args = ap.parse_args()

    from normalstitch.inference import load_model, read_checkpoint
    from normalstitch.utils.atomic import atomic_write

    raws = [read_checkpoint(p) for p in args.inputs]
    soup = average_checkpoints(raws)
    soup.setdefault("normalstitch_export", {})["averaged"] = [str(p) for p in args.inputs]
    with atomic_write(args.out) as fh:
        torch.save(soup, fh)
    load_model(args.out)  # it loads as a model
    print(f"wrote {args.out}: the mean of {len(raws)} checkpoints")


if __name__ == "__main__":
    main()
