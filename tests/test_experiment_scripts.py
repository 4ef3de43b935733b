"""The experiment scripts of ``experiments/`` compose configs that ``evaluate`` accepts and
score the clouds they say they score (``meshes/train``, never meshes/val)."""

from __future__ import annotations

import csv
from pathlib import Path

import hydra
import numpy as np
import pytest

from tests.conftest import load_script, need_meshes_train

choose_refine = load_script("experiments/choose_refine.py")


def test_choose_refine_scores_training_meshes_with_the_training_split_sampling(tmp_path):
    root = need_meshes_train()
    cfg = choose_refine.compose_config(None, ["box"], 3000, tmp_path, ["none", "high"])
    source = hydra.utils.instantiate(cfg.data.val_source)
    assert Path(source.root).resolve() == (root / "meshes" / "train").resolve()
    # sampled as the training split was when the committed table was made: evaluate's seed
    # and points_per_shape (not the held-out val_seed)
    assert source.seed == cfg.seed == 0 and source.seed != cfg.data.val_seed
    assert source.num_points == 3000
    shapes = source.shapes()
    assert len(shapes) == 2  # one mesh in two categories
    # the very clouds the training split's source draws with these settings (how the
    # committed results/choose_refine table was made, before evaluate took only val/test)
    train_cfg = cfg.data.train_source.copy()
    train_cfg.names = ["box"]
    train_cfg.categories = ["none", "high"]
    for mine, train in zip(shapes, hydra.utils.instantiate(train_cfg).shapes(), strict=True):
        assert mine.name == train.name
        np.testing.assert_array_equal(mine.points, train.points)
        np.testing.assert_array_equal(mine.eval_idx, train.eval_idx)

    from normalstitch.evaluate import evaluate

    evaluate(cfg)
    with open(tmp_path / "per_shape.csv") as fh:
        rows = list(csv.DictReader(fh))
    methods = {r["method"] for r in rows}
    assert set(choose_refine.variant_grid()) <= methods
    assert {r["category"] for r in rows} == {"none", "high"}
    assert all(r["shape"].startswith("box") for r in rows)
    rmse = {(r["method"], r["category"]): float(r["rmse"]) for r in rows}
    # a box: flat faces, so the clean cloud is far more accurate than the noisy one
    assert rmse[("mean", "none")] < rmse[("mean", "high")]


weight_average = load_script("experiments/archive/weight_average.py")


def test_weight_average_is_the_elementwise_mean_and_refuses_other_networks():
    import torch

    def raw(**tensors):
        return {"state_dict": tensors, "hyper_parameters": {"tag": len(tensors)}}

    a = raw(w=torch.tensor([1.0, 2.0]), n=torch.tensor(3))
    b = raw(w=torch.tensor([3.0, 6.0]), n=torch.tensor(5))
    c = raw(w=torch.tensor([2.0, 1.0]), n=torch.tensor(7))
    soup = weight_average.average_checkpoints([a, b, c])
    torch.testing.assert_close(soup["state_dict"]["w"], torch.tensor([2.0, 3.0]))
    assert soup["state_dict"]["n"].item() == 3  # integer counters: the first input's
    assert a["state_dict"]["w"].tolist() == [1.0, 2.0]  # inputs untouched
    with pytest.raises(ValueError, match="at least two"):
        weight_average.average_checkpoints([a])
    with pytest.raises(ValueError, match="other tensors"):
        weight_average.average_checkpoints([a, raw(v=torch.zeros(2), n=torch.tensor(1))])
    with pytest.raises(ValueError, match="shape of"):
        weight_average.average_checkpoints([a, raw(w=torch.zeros(3), n=torch.tensor(1))])


rotation_probe = load_script("experiments/archive/rotation_probe.py")


def test_rotation_probe_identity_pose_is_the_plain_estimator_and_poses_stay_accurate():
    import torch
    from scipy.spatial.transform import Rotation

    from normalstitch.inference import NormalEstimator, load_model

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3000, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    model = load_model(None)
    plain, _ = NormalEstimator(model, refine="none").predict(pts)
    one = rotation_probe.rotated_predictor(NormalEstimator, torch.eye(3)[None])
    same, _ = one(model, refine="none").predict(pts)
    np.testing.assert_allclose(same, plain, atol=1e-6)
    poses = torch.tensor(np.concatenate([np.eye(3)[None],
                                         Rotation.random(2, random_state=0).as_matrix()]),
                         dtype=torch.float32)
    rotated, _ = rotation_probe.rotated_predictor(NormalEstimator, poses)(
        model, refine="none").predict(pts)
    np.testing.assert_allclose(np.linalg.norm(rotated, axis=1), 1.0, atol=1e-5)
    cos = np.abs((rotated * pts).sum(axis=1))  # a unit sphere's normal is its position
    assert np.degrees(np.arccos(np.clip(cos, 0, 1))).mean() < 3.0
    assert not np.allclose(rotated, plain, atol=1e-4)  # the poses did change the prediction


monitor_score = load_script("experiments/monitor_score.py")


def test_monitor_score_with_a_scored_sample_matches_the_complete_monitor(tiny_ckpt, tmp_path,
                                                                         monkeypatch):
    """The script's printed monitor; with data.val_scored_points the per-shape scores are
    those of the complete patch sets on a sample of points (same clouds, fewer patches)."""
    import json
    import sys

    monkeypatch.setenv("NORMALSTITCH_CACHE", str(tmp_path / "cache"))
    common = ["--experiment", "", "--threads", "1", "scale=tiny", "trainer.accelerator=cpu",
              "data.val_points_per_shape=1500", "data.eval_points=300"]
    out = {}
    for name, extra in (("full", []), ("cut", ["data.val_scored_points=300"]),
                        ("sample", ["data.val_scored_points=25"])):
        monkeypatch.setattr(sys, "argv", ["monitor_score.py", str(tiny_ckpt), *common,
                                          "--json", str(tmp_path / f"{name}.json"), *extra])
        monitor_score.main()
        out[name] = json.loads((tmp_path / f"{name}.json").read_text())
    full, cut, sample = (out[k]["metrics"] for k in ("full", "cut", "sample"))
    # asking for every evaluation point cuts nothing: the same monitor
    assert cut["val/rmse_avg"] == pytest.approx(full["val/rmse_avg"], abs=1e-6)
    assert out["cut"]["patches"] == out["full"]["patches"]
    assert out["sample"]["patches"] < out["full"]["patches"]
    assert np.isfinite(sample["val/rmse_avg"]) and sample["val/rmse_avg"] > 0
    assert {k for k in full if k.startswith("val/rmse/shape/")} == {
        k for k in sample if k.startswith("val/rmse/shape/")}
    # the per-point errors behind each shape's score, for paired comparisons
    for name, pts in out["sample"]["points"].items():
        angles = np.asarray(pts["angles"])
        assert len(angles) == len(pts["eval_idx"]) == 25
        assert np.sqrt(np.mean(angles**2)) == pytest.approx(sample[f"val/rmse/shape/{name}"],
                                                            rel=1e-4)


compare_monitor = load_script("experiments/compare_monitor.py")


def _monitor_json(path: Path, angles: dict[str, np.ndarray]) -> Path:
    import json

    path.write_text(json.dumps({"metrics": {}, "points": {
        name: {"eval_idx": list(range(len(a))), "angles": a.tolist()}
        for name, a in angles.items()}}))
    return path


def test_compare_monitor_pairs_the_points_and_scores_like_the_benchmark(tmp_path):
    rng = np.random.default_rng(0)
    names = ["cow", "cow_noise_white_1.00e-01", "homer", "homer_noise_white_1.00e-01"]
    a = {n: rng.gamma(2.0, 5.0, size=64) for n in names}
    b = {n: v + rng.normal(0.5, 0.1, size=64).clip(0) for n, v in a.items()}  # B a bit worse
    pa, pb = _monitor_json(tmp_path / "a.json", a), _monitor_json(tmp_path / "b.json", b)
    got = compare_monitor.paired_difference(compare_monitor.load(pa), compare_monitor.load(pb),
                                            boot=500)
    rmse = {n: float(np.sqrt(np.mean(v**2))) for n, v in a.items()}
    # the benchmark's score by hand: per-category mean of per-cloud RMSE, then the mean
    want_none = (rmse["cow"] + rmse["homer"]) / 2
    want_high = (rmse["cow_noise_white_1.00e-01"] + rmse["homer_noise_white_1.00e-01"]) / 2
    assert got["none"][0] == pytest.approx(want_none)
    assert got["average"][0] == pytest.approx((want_none + want_high) / 2)
    score_a, score_b, diff, se = got["average"]
    assert diff == pytest.approx(score_b - score_a) and diff > 0
    # pairing: the shared part cancels, so the error bar is far below the unpaired spread
    assert 0 < se < 0.1 < np.std([rmse[n] for n in names])
    # different points are refused, not silently compared
    c = dict(a)
    c["cow"] = c["cow"][:-1]
    with pytest.raises(ValueError, match="different points"):
        compare_monitor.paired_difference(compare_monitor.load(pa), compare_monitor.load(
            _monitor_json(tmp_path / "c.json", c)))
