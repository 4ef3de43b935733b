"""The shared predictor signature (network and baselines) and the stage timer."""

from __future__ import annotations

import time

import numpy as np
import pytest

from normalstitch.baselines import make_baselines
from normalstitch.data.synthetic import sphere
from normalstitch.predictor import Column
from normalstitch.utils.timing import StageTimer


@pytest.fixture
def cloud():
    points, normals = sphere(600, np.random.default_rng(3))
    return points.astype(np.float32), normals, np.arange(0, 600, 7, dtype=np.int64)


def test_a_baseline_column_is_its_predict_at_the_queries(cloud):
    points, _, query = cloud
    for baseline in make_baselines(methods=("pca", "jet"), scales=("small",)):
        (col,) = baseline.columns(points, query)
        assert isinstance(col, Column) and col.name == baseline.name
        np.testing.assert_array_equal(col.normals, baseline.predict(points, query))
        assert col.timed_points == len(query) and col.full is None and col.seconds >= 0


def test_network_columns_are_its_variants_from_one_pass(cloud, tiny_ckpt, monkeypatch):
    from normalstitch.inference import NetworkColumns, NormalEstimator, load_model
    from normalstitch.stitching.refine_options import RefineOptions

    points, _, query = cloud
    estimator = NormalEstimator(load_model(tiny_ckpt), device="cpu")
    variants = {"select": ("select", RefineOptions()), "mean": ("mean", RefineOptions())}
    calls = []
    real = estimator._predict_patches
    monkeypatch.setattr(estimator, "_predict_patches",
                        lambda local: calls.append(len(local)) or real(local))
    cols = NetworkColumns(estimator, variants).columns(points, query)
    passes = len(calls)
    assert [c.name for c in cols] == ["select", "mean"]
    expected = estimator.predict_variants(points, variants)
    assert len(calls) == 2 * passes  # one network pass served both columns
    for col in cols:
        full, report = expected[col.name]
        np.testing.assert_array_equal(col.full, full)
        np.testing.assert_array_equal(col.normals, full[query])
        assert col.timed_points == len(points)  # the patch set needs the whole cloud
        assert col.seconds > 0


def test_stage_timer_sums_each_stage_and_survives_break_and_errors():
    timer = StageTimer()
    for i in range(3):
        with timer("a"):
            time.sleep(0.01)
            if i == 2:
                break
    with pytest.raises(RuntimeError), timer("b"):
        time.sleep(0.01)
        raise RuntimeError("boom")
    assert list(timer.seconds) == ["a", "b"]
    assert 0.03 <= timer.seconds["a"] < 0.5 and 0.01 <= timer.seconds["b"] < 0.5
