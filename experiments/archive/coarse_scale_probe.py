"""Does a coarser scale help on noisy clouds? The network on random sub-clouds, and wide
guided fits, against the shipped inference, on training-split clouds.

    .venv/bin/python experiments/coarse_scale_probe.py --meshes angle-block fertility \\
        --categories none low med high --out outputs/coarse_scale

A 256-point patch of a 100k-point cloud spans about 0.3 % of the surface, and on medium
and high noise the baselines gain from larger neighbourhoods (PCA/Jet at 450 beat 112 on
High). Two ways to give the network's normals a larger footprint are measured here on
clouds of ``meshes/train`` (sampled with ``--seed``, never meshes/val):

- ``subS``: the network (``mean`` stitching, checkpoint settings) on a random 1/S of the
  cloud, so each patch spans S times the area with the same noise; every cloud point then
  takes the sign-aligned mean of its 3 nearest sub-cloud normals. ``subS|hH``: that normal
  only where the jet noise statistic of ``normalstitch.stitching.refine`` (with the
  checkpoint's refine block: 16 neighbours, lower quartile) exceeds H, the shipped
  inference elsewhere.
- ``gPk tT`` / ``gJk tT``: one guided plane / jet fit over k neighbours with the network's
  ``mean`` normals as the guide (temperature T), everywhere.
- ``kP`` (``--patch-sizes P``): the network with P-point patches on the whole cloud (more
  points per patch, not sparser ones: P/256 times the area at the training density), ``mean``
  stitching; ``kP+ref``: with the checkpoint's refinement; ``kP|hH``: ``kP+ref`` only where
  the noise statistic exceeds H, the shipped inference elsewhere.

Network outputs are cached per cloud in ``OUT/<cloud>.npz`` (rerunning only re-scores), and
one row per cloud is appended to ``OUT/coarse_scale.jsonl``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def _rmse(pred: np.ndarray, gt: np.ndarray) -> float:
    from normalstitch.metrics import angle_errors_deg, rmse_deg

    return float(rmse_deg(angle_errors_deg(pred, gt)))


def transfer(sub_points: np.ndarray, sub_normals: np.ndarray, points: np.ndarray,
             k: int = 3) -> np.ndarray:
    """(N, 3): each point's sign-aligned mean of its ``k`` nearest sub-cloud normals."""
    _, nbr = cKDTree(sub_points).query(points, k=k, workers=-1)
    cand = sub_normals[nbr.reshape(len(points), -1)]                # (N, k, 3)
    sign = np.where((cand * cand[:, :1]).sum(axis=2, keepdims=True) < 0, -1.0, 1.0)
    mean = (cand * sign).sum(axis=1)
    return mean / np.linalg.norm(mean, axis=1, keepdims=True)


def noise_statistic(points: np.ndarray, normals: np.ndarray, tree: cKDTree,
                    options) -> np.ndarray:
    """(N,) the jet gate's local noise level with the shipped ``options`` (refine.py: each
    point's guided-jet residual, then its ``gate_quantile`` over the neighbours)."""
    from normalstitch.stitching.refine import _neighbour_quantile, guided_fit

    n, k = len(points), int(options.neighbours)
    chunks = [(s, min(s + options.chunk_size, n)) for s in range(0, n, options.chunk_size)]
    stat = np.empty(n, np.float32)
    for s, e in chunks:
        _, nbr = tree.query(points[s:e], k=k, workers=-1)
        _, stat[s:e] = guided_fit(points[s:e], points[nbr], normals[s:e], normals[nbr],
                                  options.tau, options.order, "jet")
    return _neighbour_quantile(points, tree, stat, k, float(options.gate_quantile),
                               np.arange(n), options.chunk_size)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--meshes", nargs="+", default=["angle-block", "fertility"])
    ap.add_argument("--categories", nargs="+", default=["none", "low", "med", "high"])
    ap.add_argument("--factors", type=int, nargs="*", default=[2, 4])
    ap.add_argument("--patch-sizes", type=int, nargs="*", default=[],
                    help="also run the network with these patch sizes (e.g. 512)")
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cache-dir", default=".cache")
    ap.add_argument("--out", type=Path, default=Path("outputs/coarse_scale"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    from normalstitch.data.sources import MeshSource
    from normalstitch.inference import NormalEstimator, load_model
    from normalstitch.stitching.refine import refine_normals
    from normalstitch.stitching.refine_options import RefineOptions

    source = MeshSource(split="train", num_points=args.points, categories=args.categories,
                        seed=args.seed, cache_dir=args.cache_dir, names=args.meshes)
    model = load_model(args.ckpt)
    # the checkpoint's own refinement (the shipped default: mean + jet-gated jet fit)
    shipped_refine = RefineOptions.from_config(model.hparams.inference["refine"])
    estimator = NormalEstimator(model, strategy="mean", refine="none")
    plain = {"mean": ("mean", RefineOptions()), "select": ("select", RefineOptions())}
    for shape in source.shapes():
        cached = args.out / f"{shape.name}.npz"
        arrays = dict(np.load(cached)) if cached.exists() else {}
        if "fine_mean" not in arrays:
            fine = estimator.predict_variants(shape.points, plain)
            arrays.update({"fine_mean": fine["mean"][0], "fine_select": fine["select"][0]})
        rng = np.random.default_rng(0)
        for s in args.factors:
            sub = np.sort(rng.choice(len(shape.points), len(shape.points) // s, replace=False))
            if f"sub{s}_mean" not in arrays:
                arrays[f"sub{s}_idx"] = sub
                arrays[f"sub{s}_mean"] = estimator.predict_variants(
                    shape.points[sub], {"mean": plain["mean"]})["mean"][0]
        for size in args.patch_sizes:
            if f"k{size}_mean" not in arrays:
                wide = NormalEstimator(model, strategy="mean", refine="none", patch_size=size)
                arrays[f"k{size}_mean"] = wide.predict_variants(
                    shape.points, {"mean": plain["mean"]})["mean"][0]
        np.savez(cached, **arrays)
        z = np.load(cached)
        pts, gt, ev = shape.points, shape.normals[shape.eval_idx], shape.eval_idx
        tree = cKDTree(pts)
        fine = z["fine_mean"]
        shipped, _ = refine_normals(pts, fine, shipped_refine, tree)
        row = {"name": shape.name, "category": shape.category,
               "select": _rmse(z["fine_select"][ev], gt), "mean": _rmse(fine[ev], gt),
               "shipped": _rmse(shipped[ev], gt)}
        stat = noise_statistic(pts, fine, tree, shipped_refine)
        for s in args.factors:
            sub = z[f"sub{s}_idx"]
            coarse = transfer(pts[sub], z[f"sub{s}_mean"], pts)
            row[f"sub{s}"] = _rmse(coarse[ev], gt)
            for h in (0.1, 0.15, 0.2):
                row[f"sub{s}|h{h}"] = _rmse(np.where((stat > h)[:, None], coarse, shipped)[ev], gt)
        for size in args.patch_sizes:
            wide = z[f"k{size}_mean"]
            wide_ref, _ = refine_normals(pts, wide, shipped_refine, tree)
            row[f"k{size}"] = _rmse(wide[ev], gt)
            row[f"k{size}+ref"] = _rmse(wide_ref[ev], gt)
            for h in (0.1, 0.15, 0.2):
                row[f"k{size}|h{h}"] = _rmse(
                    np.where((stat > h)[:, None], wide_ref, shipped)[ev], gt)
        for k, tau in ((64, 0.05), (64, 0.2), (128, 0.05), (128, 0.2)):
            for mode in ("plane", "jet"):
                fitted, _ = refine_normals(pts, fine, RefineOptions(mode=mode, neighbours=k,
                                                                    tau=tau), tree)
                row[f"g{mode[0].upper()}{k} t{tau}"] = _rmse(fitted[ev], gt)
        with (args.out / "coarse_scale.jsonl").open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(" ".join(f"{k}={v:.2f}" if isinstance(v, float) else str(v)
                       for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
