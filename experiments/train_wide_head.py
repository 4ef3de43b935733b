"""Train the wide fit head on dumped stitches of training clouds (experiment).

    .venv/bin/python experiments/dump_stitched.py --split train --meshes ... --categories med high \
        --ckpt v3 --out outputs/stitched/v3_train_noisy
    .venv/bin/python experiments/train_wide_head.py --dumps outputs/stitched/v3_train \
        outputs/stitched/v3_train_noisy --holdout angle-block fertility --out outputs/wide_head

The head (:mod:`normalstitch.models.wide_head`) is trained where the shipped refinement runs
the wide fit: at random points of every cloud (``--samples``), those whose normal the wide
stage of ``refine=auto`` (jet gate, ``wide_neighbours``) changes. Its inputs are the
dumped stitched normals, its target the ground truth; the loss is the mean squared sine of
the angle (unoriented); with ``--weighting cloud`` each cloud's points count in units of
that cloud's stitch error (the mean squared sine of its stitched normals at its points),
so that a high-noise cloud, with several times the squared error of a medium one, does
not decide alone. Every ``--eval-every`` steps the head is scored on the held-out
meshes' clouds at their evaluation points (the shipped refinement's rows there, with the
head's normal where the wide stage fits), and the best state is kept. Writes
``<out>/wide_head.pt`` (``{"state_dict", "config", "provenance"}``, what ``normalstitch.export
--wide-head`` attaches), ``<out>/log.csv`` and ``<out>/holdout.csv``. Never run it on
meshes/val: that split is for the measurement, not the training.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_cloud_fit import SHIPPED  # noqa: E402

from normalstitch.data.protocol import split_name  # noqa: E402
from normalstitch.metrics.angles import angle_errors_deg, rmse_deg  # noqa: E402
from normalstitch.models.wide_head import WideFitHead  # noqa: E402
from normalstitch.stitching.refine import refine_normals  # noqa: E402
from normalstitch.utils.atomic import atomic_write  # noqa: E402


def wide_rows(pts: np.ndarray, stitched: np.ndarray, tree: cKDTree, at: np.ndarray,
              options) -> tuple[np.ndarray, np.ndarray]:
    """The refinement with the wide fit at ``at`` (rows there), and which of ``at`` its wide
    stage fitted (the rows that differ from the refinement without it)."""
    at = np.unique(at)
    wide, _ = refine_normals(pts, stitched, options, tree=tree, at=at)
    plain, _ = refine_normals(pts, stitched, replace(options, wide_neighbours=0), tree=tree, at=at)
    return at, wide, np.abs(wide[at] - plain[at]).max(axis=1) > 0


def load(path: Path, samples: int, k: int, options, rng: np.random.Generator, holdout: bool,
         cache: Path | None = None):
    """One dumped cloud with its wide-stage points (``at``) and their (len(at), k)
    neighbours (``nb``); held out, also the refinement's rows at its evaluation points.
    ``cache``: a folder where the expensive part (two refinements) is kept per cloud."""
    d = np.load(path)
    pts, gt, st = d["points"].astype(np.float32), d["normals"].astype(np.float32), d["stitched"]
    tree = cKDTree(pts)
    cloud = {"name": path.stem, "category": str(d["category"]), "points": pts, "gt": gt,
             "stitched": st.astype(np.float32)}
    draw = rng.choice(len(pts), samples, replace=False)  # drawn either way: same stream
    key = (f"{path.parent.name}_{path.stem}_{'eval' if holdout else samples}_"
           f"k{options.wide_neighbours}.npz")
    if cache is not None and (cache / key).is_file():
        saved = np.load(cache / key)
        cloud.update({name: saved[name] for name in saved.files})
    elif holdout:
        at, refined, touched = wide_rows(pts, st, tree, d["eval_idx"], options)
        cloud.update(eval_idx=d["eval_idx"], refined=refined, at=at[touched])
    else:
        at, _, touched = wide_rows(pts, st, tree, draw, options)
        cloud["at"] = at[touched]
    if cache is not None and not (cache / key).is_file():
        cache.mkdir(parents=True, exist_ok=True)
        keep = ("eval_idx", "refined", "at") if holdout else ("at",)
        with atomic_write(cache / key, "wb") as f:
            np.savez(f, **{name: cloud[name] for name in keep})
    cloud["nb"] = tree.query(pts[cloud["at"]], k, workers=1)[1].astype(np.int32) if len(
        cloud["at"]) else np.zeros((0, k), np.int32)
    return cloud


def batch(cloud: dict, rows: np.ndarray):
    i, nb = cloud["at"][rows], cloud["nb"][rows]
    pts, st = cloud["points"], cloud["stitched"]
    return (torch.from_numpy(pts[nb] - pts[i][:, None]), torch.from_numpy(st[i]),
            torch.from_numpy(st[nb]), torch.from_numpy(cloud["gt"][i]))


def holdout_scores(head: WideFitHead, clouds: list[dict]) -> list[tuple[str, str, float, float]]:
    """(name, category, RMSE of the hand-set wide fit, RMSE with the head) per cloud."""
    out = []
    for c in clouds:
        idx = c["eval_idx"]
        base = c["refined"]
        normals = base.copy()
        if len(c["at"]):
            i, nb = c["at"], c["nb"]
            normals[i] = head.fit(c["points"][i], c["points"][nb], c["stitched"][i],
                                  c["stitched"][nb])
        score = [float(rmse_deg(np.asarray(angle_errors_deg(n[idx], c["gt"][idx]), np.float64)))
                 for n in (base, normals)]
        out.append((c["name"], c["category"], *score))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dumps", type=Path, nargs="+", required=True)
    ap.add_argument("--holdout", nargs="+", required=True, help="meshes scored, not trained on")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--samples", type=int, default=6000, help="random points per cloud")
    ap.add_argument("--wide-neighbours", type=int, default=256)
    ap.add_argument("--hidden", type=int, default=16)
    ap.add_argument("--iterations", type=int, default=1)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--weighting", choices=("none", "cloud"), default="none")
    ap.add_argument("--cache", type=Path, default=None,
                    help="folder keeping each cloud's wide-stage points between runs")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    options = replace(SHIPPED, wide_neighbours=args.wide_neighbours)
    paths = sorted(p for d in args.dumps for p in d.glob("*.npz"))
    train, held = [], []
    t0 = time.time()
    for path in paths:
        is_held = split_name(path.stem)[0] in args.holdout
        cloud = load(path, args.samples, args.wide_neighbours, options, rng, is_held, args.cache)
        (held if is_held else train).append(cloud)
        print(f"{path.stem}: {len(cloud['at'])} wide points{' (held out)' if is_held else ''}",
              flush=True)
    train = [c for c in train if len(c["at"])]
    for c in train:
        stitched_sin2 = 1.0 - np.square((c["stitched"][c["at"]] * c["gt"][c["at"]]).sum(1))
        c["scale"] = 1.0 if args.weighting == "none" else max(float(stitched_sin2.mean()), 1e-6)
    sizes = np.array([len(c["at"]) for c in train], np.float64)
    print(f"{len(train)} training clouds, {int(sizes.sum())} points; {len(held)} held out; "
          f"{time.time() - t0:.0f} s", flush=True)
    head = WideFitHead(options.wide_frame_neighbours, options.wide_tau, args.hidden,
                       args.iterations)
    opt = torch.optim.Adam(head.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps,
                                                pct_start=0.05)
    scores = holdout_scores(head, held)
    best = (float(np.mean([s[3] for s in scores])), 0, {k: v.clone() for k, v in head.state_dict().items()})
    log = [{"step": 0, "loss": float("nan"), "holdout": best[0]}]
    print(f"step 0: holdout {best[0]:.3f} (hand-set {np.mean([s[2] for s in scores]):.3f})", flush=True)
    running, t0 = [], time.time()
    for step in range(1, args.steps + 1):
        head.train()
        c = train[rng.choice(len(train), p=sizes / sizes.sum())]
        rel, guide, near, gt = batch(c, rng.choice(len(c["at"]), min(args.batch, len(c["at"])),
                                                   replace=False))
        normal = head(rel, guide, near)["normal"]
        loss = (1.0 - (normal * gt).sum(-1).square()).mean() / c["scale"]
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(head.parameters(), 1.0)
        opt.step()
        sched.step()
        running.append(loss.item())
        if step % args.eval_every == 0 or step == args.steps:
            scores = holdout_scores(head, held)
            mean = float(np.mean([s[3] for s in scores]))
            log.append({"step": step, "loss": float(np.mean(running)), "holdout": mean})
            print(f"step {step}: loss {np.mean(running):.4f} holdout {mean:.3f} "
                  f"[{time.time() - t0:.0f} s]", flush=True)
            running = []
            if mean < best[0]:
                best = (mean, step, {k: v.clone() for k, v in head.state_dict().items()})
    head.load_state_dict(best[2])
    scores = holdout_scores(head, held)
    provenance = {"dumps": [str(d) for d in args.dumps], "holdout": args.holdout,
                  "training_clouds": [c["name"] for c in train],
                  "points": int(sizes.sum()), "steps": args.steps, "best_step": best[1],
                  "batch": args.batch, "lr": args.lr, "seed": args.seed,
                  "samples": args.samples, "weighting": args.weighting,
                  "wide_neighbours": args.wide_neighbours,
                  "holdout_rmse": {"hand_set": float(np.mean([s[2] for s in scores])),
                                   "head": float(np.mean([s[3] for s in scores]))}}
    with atomic_write(args.out / "wide_head.pt", "wb") as f:
        torch.save({"state_dict": head.state_dict(), "config": head.config,
                    "provenance": provenance}, f)
    for name, rows, fields in (("log.csv", log, ["step", "loss", "holdout"]),
                               ("holdout.csv", [dict(zip(("shape", "category", "hand_set", "head"), s))
                                                for s in scores], ["shape", "category", "hand_set", "head"])):
        with atomic_write(args.out / name, "w") as f:
            writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
    for s in scores:
        print(f"{s[0]:40s} {s[1]:5s} hand-set {s[2]:.2f} head {s[3]:.2f}")
    print(f"best step {best[1]}: holdout {best[0]:.3f}")


if __name__ == "__main__":
    main()
