"""Dump a network's stitched (unrefined) normals of benchmark clouds, for the cloud fit head.

    .venv/bin/python experiments/dump_stitched.py --split train --meshes fertility angle-block \
        --ckpt v3 --out outputs/stitched/v3
    .venv/bin/python experiments/dump_stitched.py --split val --shard 0/11 --ckpt v3 --out ...

One network pass per cloud (the checkpoint's own patch set and ``mean`` stitch, no
refinement), saved as ``<out>/<shape name>.npz`` with ``points (N, 3)``, ``normals (N, 3)``
(ground truth), ``stitched (N, 3)``, ``confidence (N,)`` (the candidates' agreement),
``eval_idx (E,)``, ``category``; with ``--features`` also ``features (N, C)`` float16, the
score-weighted mean of the network's per-point features (what its fit head reads) over the
candidates of each point, with the same scores as the ``mean`` stitch (``--no-fit-head``
stitches the network's own normals of a checkpoint with a fit head). The clouds are the ones ``evaluate`` and
``choose_refine.py`` score: ``--split train`` samples ``meshes/train`` as choose_refine
does (never meshes/val for training), ``--split val`` is evaluate's ``data=meshes``.
A cloud whose file exists is skipped, so a stopped run continues.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import hydra
import numpy as np
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import open_dict

from normalstitch.evaluate import parse_shard
from normalstitch.inference.inputs import prepare_cloud
from normalstitch.utils.atomic import atomic_write

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
CATEGORIES = ("none", "low", "med", "high", "gradient", "stripes")


def compose_config(ckpt: str, split: str, meshes: list[str] | None, points: int):
    overrides = ["data=meshes", "renders=false", "baselines=null", f"ckpt={ckpt}",
                 "strategy=mean", "refine=none"]
    if split == "train":
        # the sampling of choose_refine.py (the clouds of its committed tables)
        overrides += ["data.val_source.root=${data.meshes_root}/train",
                      "data.val_source.seed=${data.seed}",
                      "data.val_source.num_points=${data.points_per_shape}",
                      f"data.val_categories=[{','.join(CATEGORIES)}]",
                      f"data.points_per_shape={points}"]
    if meshes:
        overrides.append(f"+data.val_source.names=[{','.join(meshes)}]")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("evaluate", overrides=overrides)


class _FeatureCapture:
    """Keeps the per-point features of the network's last batch (a forward hook on the
    aggregation layer, whose output is what the fit head reads) and has the estimator's
    stitcher stitch them beside the normals (``PatchStitcher(feature_dim=C)``)."""

    def __init__(self, net) -> None:
        if net.attention is None:
            raise SystemExit("--features needs a network with the aggregation layer")
        self.width, self.last, self.stitcher = net.feature_dim, None, None
        net.attention.register_forward_hook(lambda _m, _i, out: setattr(self, "last", out))

    def stitcher_class(self, base):
        capture = self

        class FeatureStitcher(base):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **{**kwargs, "feature_dim": capture.width})
                capture.stitcher = self

            def add(self, patch_idx, normals, weights, local_points, slot_offset=None,
                    features=None):
                super().add(patch_idx, normals, weights, local_points, slot_offset,
                            capture.last.float())

        return FeatureStitcher

    def take(self) -> np.ndarray:
        """(N, C) float32: the last stitch's features (rows of the distinct points)."""
        out, self.stitcher = self.stitcher.features(), None
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default="v3")
    ap.add_argument("--split", choices=("train", "val"), required=True)
    ap.add_argument("--meshes", nargs="+", default=None)
    ap.add_argument("--shard", default=None, help="i/n: shapes i, i+n, ... (as evaluate's)")
    ap.add_argument("--categories", nargs="+", choices=CATEGORIES, default=None,
                    help="only the clouds of these categories (after --shard)")
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--features", action="store_true",
                    help="also save the stitched per-point network features")
    ap.add_argument("--no-fit-head", action="store_true",
                    help="stitch the network's own normals (fit_head=false)")
    ap.add_argument("--overlap", type=float, default=None,
                    help="patches per point r (default: the checkpoint's own)")
    args = ap.parse_args()

    from normalstitch.inference import NormalEstimator, load_model

    cfg = compose_config(args.ckpt, args.split, args.meshes, args.points)
    shapes = hydra.utils.instantiate(cfg.data.val_source).shapes()
    if args.shard:
        index, count = parse_shard(args.shard)
        shapes = shapes[index::count]
    if args.categories:
        shapes = [shape for shape in shapes if shape.category in args.categories]
    if args.no_fit_head:
        with open_dict(cfg):
            cfg.fit_head = False
    if args.overlap is not None:
        with open_dict(cfg):
            cfg.overlap = args.overlap
    model = load_model(cfg.ckpt, device="cpu")
    capture = None
    if args.features:
        import normalstitch.inference.estimator as estimator_module

        capture = _FeatureCapture(model.net)
        estimator_module.PatchStitcher = capture.stitcher_class(estimator_module.PatchStitcher)
    estimator = NormalEstimator.from_config(model, cfg)
    args.out.mkdir(parents=True, exist_ok=True)
    for shape in shapes:
        path = args.out / f"{shape.name}.npz"
        if path.exists():
            continue
        t0 = time.perf_counter()
        normals, confidence, report = estimator.predict(shape.points, return_confidence=True)
        extra = {}
        if capture is not None:  # the stitch's rows (distinct finite points) -> the input's
            cloud = prepare_cloud(shape.points, estimator.patch_size)
            extra["features"] = cloud.to_input_rows(capture.take()).astype(np.float16)
        with atomic_write(path) as fh:
            np.savez(fh, points=shape.points, normals=shape.normals, stitched=normals,
                     confidence=confidence, eval_idx=shape.eval_idx, category=shape.category,
                     **extra)
        print(f"{shape.name}: {time.perf_counter() - t0:.0f} s "
              f"({report.ms_per_point:.2f} ms/point)", flush=True)


if __name__ == "__main__":
    main()
