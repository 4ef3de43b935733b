"""``normalstitch.evaluate``: the paper's table for the network and the baselines."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from normalstitch.evaluate import evaluate, markdown_tables
from normalstitch.io import shared_data_dir
from normalstitch.stitching.evaluation import MethodResult

TINY_EVAL = [
    "data.points_per_shape=600", "data.eval_points=100", "data.val_shapes=[sphere,box]",
    "baselines=[pca_small,jet_small]", "max_render_shapes=1",
]


def test_markdown_table_layout_matches_the_paper():
    results = [
        MethodResult("ours", "a", "none", 2.0, 0.9, 0.95, 1.0, 100),
        MethodResult("ours", "a_noise_white_1.00e-01", "high", 4.0, 0.5, 0.7, 1.0, 100),
        MethodResult("pca_small", "a", "none", 3.0, 0.8, 0.9, 0.5, 10),
        MethodResult("pca_small", "a_noise_white_1.00e-01", "high", 9.0, 0.1, 0.2, 0.5, 10),
    ]
    text = markdown_tables(results)
    rmse = text.split("### PGP5")[0]
    lines = [ln for ln in rmse.splitlines() if ln.startswith("| ")]
    assert lines[0] == "| | ours | pca_small |"
    assert lines[1].startswith("| None | 2.00 | 3.00")
    assert lines[2].startswith("| High | 4.00 | 9.00")
    assert lines[3].startswith("| **Average** | 3.00 | 6.00")   # mean of the categories
    assert "| pca_small | 50.0000 | 20 |" in text                  # ms per point


def test_evaluate_network_and_baselines_on_generated_clouds(compose_cfg, tiny_ckpt, tmp_path):
    cfg = compose_cfg(f"ckpt={tiny_ckpt}", *TINY_EVAL, "data.val_categories=[none,med]",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    results = evaluate(cfg)
    methods = {r.method for r in results}
    assert methods == {"ours", "pca_small", "jet_small"}
    assert len(results) == 3 * 4                     # 3 methods x (2 shapes x 2 categories)
    # every baseline figure is the RMSE of the same baseline run directly on the same cloud,
    # scored on its eval_idx rows (recomputed here, not read back from the tables)
    import hydra

    from normalstitch.baselines import baselines_from_names
    from normalstitch.metrics.angles import angle_errors_deg, rmse_deg

    shapes = {(s.name, s.category): s for s in hydra.utils.instantiate(cfg.data.val_source).shapes()}
    by_name = {b.name: b for b in baselines_from_names(cfg.baselines)}
    for r in results:
        assert r.pgp5 <= r.pgp10
        if r.method in by_name:
            shape = shapes[(r.shape, r.category)]
            pred = by_name[r.method].predict(shape.points, shape.eval_idx)
            expect = rmse_deg(angle_errors_deg(pred, shape.normals[shape.eval_idx]))
            assert r.rmse == pytest.approx(expect, abs=1e-4), r
    out = tmp_path / "eval"
    md = (out / "results.md").read_text()
    assert "| **Average** |" in md and "Time per point" in md
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {row["category"] for row in rows} == {"none", "med", "average"}
    assert (out / "per_shape.csv").is_file()
    assert (out / "renders" / "error_histogram.png").stat().st_size > 1000
    assert (out / "renders" / "sphere_ours_error.png").stat().st_size > 1000
    assert (out / "renders" / "sphere_expert_weights.png").stat().st_size > 1000
    # the clean sphere: small-scale PCA is accurate there, so scoring is wired correctly
    (pca_sphere,) = [r for r in results if r.method == "pca_small" and r.shape == "sphere"]
    assert pca_sphere.rmse < 5.0


def test_evaluate_baselines_only_needs_no_checkpoint(compose_cfg, tmp_path):
    cfg = compose_cfg("network=false", *TINY_EVAL, "data.val_categories=[high]", "renders=false",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    results = evaluate(cfg)
    assert {r.method for r in results} == {"pca_small", "jet_small"}


@pytest.mark.skipif(shared_data_dir() is None, reason="../shared/data is absent")
def test_evaluate_on_the_genuine_pcpnet_shape_with_its_pidx(compose_cfg, tmp_path):
    cfg = compose_cfg("data=pcpnet", "network=false", "data.test_list=trainingset_no_noise.txt",
                      "data.skip_missing=true", "baselines=[pca_small]", "renders=false",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    results = evaluate(cfg)
    (armadillo,) = results
    assert armadillo.shape == "armadillo100k" and armadillo.category == "none"
    assert armadillo.timed_points == 5000             # the .pidx subset
    # PCA at 18 neighbours on the clean benchmark shape: a few degrees, far from random (~60)
    assert 2.0 < armadillo.rmse < 20.0


def test_evaluate_cli_writes_tables(tmp_path):
    cmd = [sys.executable, "-m", "normalstitch.evaluate", "network=false", *TINY_EVAL,
           "data.val_categories=[none]", "renders=false", f"hydra.run.dir={tmp_path / 'run'}",
           f"paths.cache_dir={tmp_path / 'cache'}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "RMSE" in proc.stdout
    assert (tmp_path / "run" / "results.md").is_file()
    rows = list(csv.DictReader((tmp_path / "run" / "results.csv").open()))
    # clean 600-point sphere + box at 18 neighbours: ~14 degrees (the box's edges); random
    # or misaligned normals score ~65
    values = {(row["method"], row["category"]): float(row["rmse"]) for row in rows}
    assert 0.0 < values[("pca_small", "none")] < 25.0


def test_score_uses_the_evaluation_subset_only():
    """score() compares pred_eval with the ground truth at eval_idx: exact rows there give
    RMSE 0 whatever the other rows hold."""
    from normalstitch.data import Shape
    from normalstitch.stitching.evaluation import score

    rng = np.random.default_rng(0)
    normals = rng.standard_normal((50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    eval_idx = np.array([3, 7, 11, 40])
    shape = Shape(name="s", category="none", points=rng.standard_normal((50, 3)),
                  normals=normals, eval_idx=eval_idx, base_name="s")
    exact = score("m", shape, normals[eval_idx], 1.0, 50)
    assert exact.rmse == pytest.approx(0.0, abs=1e-5) and exact.pgp5 == 1.0
    # rows 0..3 are not the evaluation rows: scoring them must be wrong
    shifted = score("m", shape, normals[:4], 1.0, 50)
    assert shifted.rmse > 20.0
    assert exact.ms_per_point == pytest.approx(20.0)


def test_network_is_scored_on_eval_idx_rows(compose_cfg, tiny_ckpt, tmp_path, monkeypatch):
    """The network's full-cloud prediction is right only at eval_idx rows (and wrong on
    every other row): the 'ours' RMSE must be 0."""
    from normalstitch.inference import NormalEstimator

    def fake_variants(self, points, variants, progress=None):
        shape = shapes_by_size[len(points)]
        out = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (len(points), 1))
        out = np.where(np.abs(shape.normals[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], out)
        out = out.astype(np.float32)
        out[shape.eval_idx] = shape.normals[shape.eval_idx]
        report = SimpleReport()
        return {name: (out, report) for name in variants}

    class SimpleReport:
        seconds = {"network": 1.0}

    cfg = compose_cfg(f"ckpt={tiny_ckpt}", *TINY_EVAL, "data.val_shapes=[sphere]",
                      "data.val_categories=[none]", "renders=false", "baselines=null",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    import hydra

    shapes = hydra.utils.instantiate(cfg.data.val_source).shapes()
    shapes_by_size = {len(s.points): s for s in shapes}
    monkeypatch.setattr(NormalEstimator, "predict_variants", fake_variants)
    results = evaluate(cfg)
    assert [r.method for r in results] == ["ours"]
    assert results[0].rmse == pytest.approx(0.0, abs=1e-4)


def test_evaluate_variants_are_columns_from_one_pass(compose_cfg, tiny_ckpt, tmp_path):
    cfg = compose_cfg(f"ckpt={tiny_ckpt}", *TINY_EVAL, "data.val_categories=[none]",
                      "renders=false", "baselines=null",
                      "+variants={select: {strategy: select, refine: none}, "
                      "mean_jet: {strategy: mean, refine: jet}}",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    results = evaluate(cfg)
    assert {r.method for r in results} == {"select", "mean_jet"}
    md = (tmp_path / "eval" / "results.md").read_text()
    assert "| | select | mean_jet |" in md
    cfg.variants = {"bad": {"strategy": "vote"}}
    with pytest.raises(ValueError, match="strategy must be one of"):
        evaluate(cfg)
    cfg.variants = {"bad": {"refine": "none", "sigma": 1.0}}
    with pytest.raises(ValueError, match="unknown keys"):
        evaluate(cfg)


def test_a_run_stopped_midway_keeps_its_per_shape_rows(compose_cfg, tmp_path, monkeypatch):
    """per_shape.csv is rewritten after every shape, so a crash keeps the finished ones;
    merge= combines runs and refuses the same (method, shape) twice."""
    from normalstitch import baselines
    from normalstitch.evaluate import merge_runs, read_per_shape

    cfg = compose_cfg("network=false", *TINY_EVAL, "data.val_categories=[none]",
                      "renders=false", config_name="evaluate")
    cfg.output_dir = str(tmp_path / "a")
    calls = {"n": 0}
    real = baselines.baselines_from_names

    def failing_baselines(names):
        out = real(names)
        first = out[0]
        original = first.predict

        def predict(points, idx):
            calls["n"] += 1
            if calls["n"] > 1:  # the second shape
                raise RuntimeError("killed")
            return original(points, idx)

        first.predict = predict
        return out

    monkeypatch.setattr(baselines, "baselines_from_names", failing_baselines)
    with pytest.raises(RuntimeError, match="killed"):
        evaluate(cfg)
    kept = read_per_shape(tmp_path / "a" / "per_shape.csv")
    assert {r.shape for r in kept} == {"sphere"} and len(kept) == 2  # pca + jet, shape 1
    monkeypatch.setattr(baselines, "baselines_from_names", real)
    cfg.output_dir = str(tmp_path / "b")
    cfg.shard = "1/2"  # the shape the first run did not finish
    evaluate(cfg)
    merged = merge_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    assert {r.shape for r in merged} == {"sphere", "box"}
    assert "| **Average** |" in (tmp_path / "m" / "results.md").read_text()
    with pytest.raises(ValueError, match="appears in two runs"):
        merge_runs([tmp_path / "b", tmp_path / "b"], tmp_path / "m2")
    with pytest.raises(ValueError, match="shard must be"):
        cfg.shard = "2/2"
        evaluate(cfg)


def test_a_misspelt_split_is_an_error_not_the_val_split(compose_cfg, tmp_path):
    cfg = compose_cfg("network=false", *TINY_EVAL, "split=tset", "renders=false",
                      config_name="evaluate")
    cfg.output_dir = str(tmp_path / "eval")
    with pytest.raises(ValueError, match="split must be 'val' or 'test', got 'tset'"):
        evaluate(cfg)
    assert not (tmp_path / "eval").exists()
