"""Test-time rotations against overlap at equal cost, on training-split clouds.

    .venv/bin/python experiments/rotation_probe.py --rotations 2 --overlap 6 \\
        --meshes angle-block fertility --categories none med

The network is not exactly rotation invariant (the QST predicts the canonical pose), so
each patch run through it in T poses gives T somewhat different predictions. Here every
patch is predicted in T fixed poses (the identity and T-1 rotations drawn with seed 0), the
normals are rotated back, sign-aligned to the first and averaged with their expert weights,
and the stitching is the checkpoint's. T poses at overlap r cost about what one pose at
T x r does, so the question is whether pose diversity buys more than patch overlap. Clouds
of ``meshes/train`` sampled with ``--seed`` 7 (the clouds of ``choose_overlap.py``, whose
rows at r = 12 and 6 are the comparison); one JSON line per cloud on stdout.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def _load_sibling(name: str):
    """Another script of ``experiments/`` as a module (the folder is not a package)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def rotated_predictor(estimator_cls, rotations: torch.Tensor):
    """A subclass of ``estimator_cls`` whose patch prediction averages ``rotations``.

    Args:
        rotations: (T, 3, 3) rotation matrices; the first should be the identity.
    """

    class RotatedEstimator(estimator_cls):
        def _predict_patches(self, local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            """(B, K, 3) patches -> the weight-averaged (B, K, 3) normals and (B, K) weights
            over the poses."""
            total, weight_sum, first = None, 0.0, None
            for rot in rotations:
                normals, weights = super()._predict_patches(local @ rot.T)  # x' = R x
                normals = normals @ rot                                      # n = R^T n'
                if first is None:
                    first = normals
                normals = torch.where((normals * first).sum(-1, keepdim=True) < 0,
                                      -normals, normals)
                term = normals * weights[..., None]
                total = term if total is None else total + term
                weight_sum = weight_sum + weights
            return (torch.nn.functional.normalize(total, dim=-1),
                    weight_sum / len(rotations))

    return RotatedEstimator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--rotations", type=int, default=2, help="poses per patch, T")
    ap.add_argument("--overlap", type=float, default=6.0)
    ap.add_argument("--meshes", nargs="+", default=["angle-block", "fertility"])
    ap.add_argument("--categories", nargs="+", default=["none", "low", "med", "high"])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cache-dir", default=".cache")
    args = ap.parse_args()

    from scipy.spatial.transform import Rotation

    from normalstitch.data.sources import MeshSource
    from normalstitch.inference import NormalEstimator, load_model

    choose_overlap = _load_sibling("choose_overlap")
    extra = Rotation.random(args.rotations - 1, random_state=0).as_matrix().reshape(-1, 3, 3)
    rotations = torch.tensor(np.concatenate([np.eye(3)[None], extra]), dtype=torch.float32)
    estimator_cls = rotated_predictor(NormalEstimator, rotations)
    source = MeshSource(split="train", num_points=args.points, categories=args.categories,
                        seed=args.seed, cache_dir=args.cache_dir, names=args.meshes)
    model = load_model(args.ckpt)
    for shape in source.shapes():
        estimator = estimator_cls(model, overlap=args.overlap, strategy="mean")
        start = time.perf_counter()
        # the variants and scoring of choose_overlap.py, whose rows this is compared with
        scores, _ = choose_overlap.score_variants(estimator, shape)
        row = {"name": shape.name, "category": shape.category, "r": args.overlap,
               "rotations": args.rotations, "seconds": time.perf_counter() - start, **scores}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
