"""Train a cloud-level fit head on stitched normals (experiment).

    .venv/bin/python experiments/train_cloud_fit.py --train outputs/stitched/v3_train \
        --val outputs/stitched/v3_val --out outputs/cloud_fit/run --minutes 40

The fit head of :mod:`normalstitch.models.fit_head` runs once per *cloud* point, on the
stitched normals of a network (``experiments/dump_stitched.py``) and the cloud's own kNN
graph, instead of once per patch point inside every patch (``r`` = 12 times per point).
Its per-point feature is the stitch's confidence (how much the candidates of the patches
covering the point agreed). Training draws clusters of nearby cloud points and computes
exactly the rows their loss depends on (the loss: ``1 - (n . n_gt)^2`` over the cluster,
divided by its cloud's stitch's own mean, ``--weighting mse``, so that the clean clouds are
not drowned by the noisy ones) (two iterations with the neighbourhood gate reach
three graph hops); only the head's 1.2 k parameters train. Validation scores whole clouds
(``--val``) at their evaluation points with the benchmark's RMS angle.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from normalstitch.metrics.angles import angle_errors_deg, rmse_deg
from normalstitch.models.cloud_fit import (
    CLOUD_FIT_KEYS,
    build_cloud_fit,
    cloud_features,
    cloud_fit_at,
)
from normalstitch.models.fit_head import FitHead
from normalstitch.utils.atomic import atomic_write


def load_cloud(path: Path, k: int, features: str = "confidence") -> dict:
    """A dump with its (N, k) kNN graph (itself first) as torch tensors; ``features``: the
    head's per-point input, the stitch's confidence or the stitched network features
    (a dump written with ``dump_stitched.py --features``)."""
    data = np.load(path)
    raw = data["points"].astype(np.float64)
    tree = cKDTree(raw)
    # the coordinates cloud_fit_normals gives the head: float32 offsets from the centroid
    points = (raw - raw.mean(axis=0)).astype(np.float32)
    _, idx = tree.query(raw, k=k, workers=-1)
    normals, stitched = data["normals"], data["stitched"]
    # the stitch's own mean squared sine of the error, the scale of the cloud's loss
    # (--weighting): a plain mean of sin^2 lets the noisy clouds, 10x the clean ones', decide
    base = float(np.mean(1 - np.square((normals * stitched).sum(1))))
    return {"name": path.stem, "tree": tree, "category": str(data["category"]),
            "stitch_mse": max(base, 1e-6),
            "points": torch.from_numpy(points),
            "normals": torch.from_numpy(data["normals"].astype(np.float32)),
            "stitched": torch.from_numpy(data["stitched"].astype(np.float32)),
            "feat": (cloud_features(torch.from_numpy(np.asarray(data["confidence"])))
                     if features == "confidence"
                     else torch.from_numpy(data["features"].astype(np.float32))),
            "eval_idx": torch.from_numpy(data["eval_idx"].astype(np.int64)),
            "neighbours": torch.from_numpy(idx.astype(np.int64))}


def evaluate_clouds(head: FitHead, clouds: list[dict]) -> dict[str, float]:
    out = {}
    with torch.no_grad():
        for c in clouds:
            normals = head.forward_graph(c["points"], c["feat"], c["stitched"],
                                         c["neighbours"])["normal"]
            idx = c["eval_idx"]
            out[c["name"]] = rmse_deg(angle_errors_deg(normals[idx], c["normals"][idx]))
    return out


def save_head(head: FitHead, config: dict, path: Path) -> None:
    """The file ``normalstitch.export --cloud-fit`` attaches (atomically)."""
    with atomic_write(path) as fh:
        torch.save({"config": config, "state_dict": head.state_dict()}, fh)


def head_from_checkpoint(path: str) -> tuple[dict, dict]:
    """The cloud fit config and weights of a checkpoint's *patch* fit head (``--init``): the
    same module on stitched network features instead of one patch's."""
    from normalstitch.inference import load_model
    from normalstitch.models.cloud_fit import patch_head_as_cloud_fit

    net = load_model(path, device="cpu").net
    if net.fit_head is None:
        raise SystemExit(f"--init {path}: the checkpoint has no fit head")
    return patch_head_as_cloud_fit(net.fit_head)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--val", type=Path, default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--tau", type=float, default=0.05)
    ap.add_argument("--hidden", type=int, default=32)
    ap.add_argument("--cluster", type=int, default=128, help="query points per cluster")
    ap.add_argument("--clusters", type=int, default=4, help="clusters per step")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--minutes", type=float, default=30, help="wall-clock budget")
    ap.add_argument("--steps", type=int, default=0, help="stop after this many steps (0: none)")
    ap.add_argument("--val_every", type=int, default=0, help="steps between validations (0: end)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--weighting", choices=("none", "rms", "mse"), default="mse",
                    help="each cloud's loss divided by its stitch's own RMS or MSE (sin^2)")
    ap.add_argument("--features", choices=("confidence", "network"), default="confidence",
                    help="the head's per-point input (network: dumps with --features)")
    ap.add_argument("--init", default=None,
                    help="start from this checkpoint's patch fit head (implies --features network)")
    ap.add_argument("--freeze_gate", action="store_true",
                    help="train only the weights' correction (the gate stays hand-set)")
    args = ap.parse_args(argv)

    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    state = None
    if args.init:
        config, state = head_from_checkpoint(args.init)
    else:
        config = {**CLOUD_FIT_KEYS, "k": args.k, "iterations": args.iterations, "tau": args.tau,
                  "hidden": args.hidden, "features": args.features}
    features = config["features"]
    train = [load_cloud(p, config["k"], features) for p in sorted(args.train.glob("*.npz"))]
    val = ([load_cloud(p, config["k"], features) for p in sorted(args.val.glob("*.npz"))]
           if args.val else [])
    print(f"{len(train)} training clouds, {len(val)} validation clouds", flush=True)
    if features == "network" and not args.init:
        config["feature_dim"] = int(train[0]["feat"].shape[-1])
    head = build_cloud_fit(config)
    if state is not None:
        head.load_state_dict(state)
    args.out.mkdir(parents=True, exist_ok=True)
    log = {"args": {k: str(v) for k, v in vars(args).items()}, "config": config, "val": []}
    if val:
        scores = evaluate_clouds(head, val)
        log["val"].append({"step": 0, "mean": float(np.mean(list(scores.values()))), **scores})
        print(f"step 0 val {log['val'][-1]['mean']:.3f}", flush=True)
    trainable = [p for name, p in head.named_parameters()
                 if not (args.freeze_gate and name.startswith("gate"))]
    opt = torch.optim.Adam(trainable, lr=args.lr)
    t_end = time.time() + 60 * args.minutes
    step, losses = 0, []
    while time.time() < t_end and not (args.steps and step >= args.steps):
        loss = 0.0
        for _ in range(args.clusters):
            cloud = train[rng.integers(len(train))]
            seed = int(rng.integers(cloud["points"].shape[0]))
            _, query = cloud["tree"].query(cloud["tree"].data[seed], k=args.cluster)
            query = torch.from_numpy(np.asarray(query, np.int64))
            pred = cloud_fit_at(head, cloud["points"], cloud["feat"], cloud["stitched"],
                                cloud["neighbours"], query)
            cos = (pred * cloud["normals"][query]).sum(-1)
            scale = {"none": 1.0, "rms": cloud["stitch_mse"] ** -0.5,
                     "mse": 1.0 / cloud["stitch_mse"]}[args.weighting]
            loss = loss + scale * (1 - cos.square()).mean() / args.clusters
        # cosine decay of the rate over the wall-clock budget (or the step budget)
        done = (step / args.steps if args.steps
                else 1 - (t_end - time.time()) / (60 * args.minutes))
        for group in opt.param_groups:
            group["lr"] = args.lr * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * min(done, 1.0))))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        step += 1
        if step % 50 == 0:
            print(f"step {step} loss {np.mean(losses[-50:]):.5f}", flush=True)
        if step % 200 == 0:  # a stopped run keeps its head
            save_head(head, config, args.out / "head_last.pt")
        if val and args.val_every and step % args.val_every == 0:
            scores = evaluate_clouds(head, val)
            log["val"].append({"step": step, "mean": float(np.mean(list(scores.values()))), **scores})
            print(f"step {step} val {log['val'][-1]['mean']:.3f}", flush=True)
            save_head(head, config, args.out / f"head_step{step}.pt")
    save_head(head, config, args.out / "head_last.pt")
    if val:
        scores = evaluate_clouds(head, val)
        log["val"].append({"step": step, "mean": float(np.mean(list(scores.values()))), **scores})
        print(f"step {step} val {log['val'][-1]['mean']:.3f}", flush=True)
    log["steps"], log["losses"] = step, losses
    with atomic_write(args.out / "log.json", "w") as fh:
        json.dump(log, fh, indent=1)


if __name__ == "__main__":
    main()
