"""One scoring path (``normalstitch.stitching.evaluation``): the training callback and
``normalstitch.evaluate`` give the same figures for the same normals on the same cloud, and
both name baselines the same way."""

from __future__ import annotations

import hydra
import numpy as np
import pytest
import torch

from normalstitch.baselines import baselines_from_names
from normalstitch.callbacks import StitchEvalCallback
from normalstitch.evaluate import evaluate
from normalstitch.stitching.evaluation import summarise
from tests.test_callbacks import K, covering_patches
from tests.test_evaluate import TINY_EVAL


def _noisy_patch_outputs(shape, sid: int, seed: int) -> dict[str, torch.Tensor]:
    """Step outputs of patches covering the cloud: the true normals tilted by noise (a
    different tilt in every patch, so the stitch has candidates to choose between)."""
    rng = np.random.default_rng(seed)
    idx, centres = covering_patches(shape.points, 40, seed=seed)
    normals = shape.normals[idx] + 0.3 * rng.standard_normal((*idx.shape, 3))
    local = shape.points[idx] - shape.points[centres][:, None]
    local /= np.linalg.norm(local, axis=-1).max(1)[:, None, None]
    return {"patch_normals": torch.as_tensor(normals, dtype=torch.float32),
            "patch_weights": torch.as_tensor(rng.uniform(0.1, 1.0, idx.shape),
                                             dtype=torch.float32),
            "patch_idx": torch.as_tensor(idx), "shape_id": torch.full((len(idx),), sid),
            "points": torch.as_tensor(local, dtype=torch.float32)}


def test_callback_and_evaluate_score_the_same_cloud_identically(compose_cfg, tiny_ckpt,
                                                                 tmp_path, monkeypatch):
    from normalstitch.inference import NormalEstimator

    cfg = compose_cfg(f"ckpt={tiny_ckpt}", *TINY_EVAL, "data.val_categories=[none,med]",
                      "renders=false", "baselines=[pca_small,jet_k16]", config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    shapes = hydra.utils.instantiate(cfg.data.val_source).shapes()
    assert all(K <= len(s.points) for s in shapes)

    # the callback: per-patch predictions, stitched and scored at the end of the epoch
    cb = StitchEvalCallback(refine="none", baselines=list(cfg.baselines))
    for sid, shape in enumerate(shapes):
        cb.accumulate(_noisy_patch_outputs(shape, sid, seed=sid), shapes)
    rows, cov = cb.evaluate(shapes)
    assert cov["eval_covered"] == cov["eval_total"] and len(rows) == len(shapes)
    assert all(row["rmse"] > 1.0 for row in rows)  # a stitch to score, not the truth

    # evaluate: the network's column is what the callback stitched for that cloud
    stitched = {s.points.tobytes(): r["normals"] for s, r in zip(shapes, rows)}

    class Report:
        seconds = {"network": 1.0}

    def predict_variants(self, points, variants, progress=None):
        return {name: (stitched[points.tobytes()], Report()) for name in variants}

    monkeypatch.setattr(NormalEstimator, "predict_variants", predict_variants)
    results = evaluate(cfg)
    ours = {r.shape + r.category: r for r in results if r.method == "ours"}
    for shape, row in zip(shapes, rows):
        r = ours[shape.name + shape.category]
        # to the last digit: one scoring function, whichever caller
        assert (r.rmse, r.pgp5, r.pgp10) == (row["rmse"], row["pgp5"], row["pgp10"])
    # the baselines: the callback's logged figures are evaluate's category tables
    logged = cb._baseline_metrics("val", shapes)
    table = summarise(r for r in results if r.method != "ours")
    assert set(table) == {"pca_small", "jet_k16"}
    for method, cats in table.items():
        for cat, values in cats.items():
            key = "rmse_avg" if cat == "average" else f"rmse/{cat}"
            assert logged[f"val/baseline/{method}/{key}"] == values["rmse"]


def test_baselines_are_named_by_a_list_of_names_only():
    assert [b.name for b in baselines_from_names(["pca_small", "jet_k18", "jet_k30"])] == [
        "pca_small", "jet_small", "jet_k30"]
    assert baselines_from_names(None) == [] and baselines_from_names([]) == []
    with pytest.raises(ValueError, match=r"write baselines=\[pca_small,pca_large\]"):
        baselines_from_names({"methods": ["pca"], "scales": ["small", "large"]})
    with pytest.raises(ValueError, match=r"write baselines=\[pca_small\]"):
        baselines_from_names("pca_small")
    with pytest.raises(ValueError, match="'pca_small' and 'pca_k18' are the same baseline"):
        baselines_from_names(["pca_small", "pca_k18"])
    with pytest.raises(ValueError, match="unknown scale"):
        baselines_from_names(["jet_huge"])


def test_evaluate_refuses_the_former_baselines_mapping(compose_cfg, tmp_path):
    cfg = compose_cfg("network=false", *TINY_EVAL, "renders=false", config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    cfg.baselines = {"methods": ["pca"], "scales": ["small"]}
    with pytest.raises(ValueError, match=r"baselines=\[pca_small\]"):
        evaluate(cfg)
    assert not (tmp_path / "eval").exists()  # refused before any work
