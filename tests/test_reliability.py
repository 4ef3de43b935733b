"""Reliability: property-based readers/writers and stitching, and kill-and-resume training."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from normalstitch.io import PointCloudError, read_point_cloud, write_point_cloud
from normalstitch.stitching import Stitcher

# LAS/LAZ store scaled integers (lossy by design) and need an optional backend: not here.
ROUND_TRIP_SUFFIXES = [".ply", ".xyz", ".txt", ".npy", ".npz", ".pcd"]
FAST = settings(max_examples=15, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

coords = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=32)
clouds = st.integers(1, 40).flatmap(lambda n: arrays(np.float32, (n, 3), elements=coords))


def _unit_rows(a: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; all-zero rows become (0, 0, 1)."""
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    out = np.where(norm > 1e-6, a / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


@pytest.mark.parametrize("suffix", ROUND_TRIP_SUFFIXES)
@FAST
@given(points=clouds, with_normals=st.booleans(), data=st.data())
def test_random_clouds_round_trip(tmp_path, suffix, points, with_normals, data):
    normals = None
    if with_normals:
        raw = data.draw(arrays(np.float32, points.shape, elements=st.floats(-1, 1, width=32)))
        normals = _unit_rows(raw)
    path = tmp_path / f"cloud{suffix}"
    write_point_cloud(path, points, normals)
    back = read_point_cloud(path)
    # text formats write %.6f: absolute error 5e-7 plus float32 rounding of the parse
    atol = 1e-6 if suffix in (".xyz", ".txt") else 0.0
    np.testing.assert_allclose(back.points.astype(np.float64) + back.offset, points,
                               rtol=1e-6, atol=atol)
    if normals is None:
        assert back.normals is None
    else:
        np.testing.assert_allclose(back.normals, normals, rtol=1e-6, atol=atol)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
@FAST
@given(garbage=st.binary(min_size=1, max_size=2048))
def test_garbage_bytes_raise_point_cloud_error(tmp_path, suffix, garbage):
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(garbage)
    try:
        cloud = read_point_cloud(path)
    except PointCloudError as err:
        assert str(path) in str(err)  # the message names the file
    else:  # a few byte strings are valid files ("1 2 3\n"): they must then make sense
        assert cloud.points.ndim == 2 and cloud.points.shape[1] == 3


@pytest.mark.parametrize("suffix", [".ply", ".pcd"])
@FAST
@given(cut=st.floats(0.05, 0.95))
def test_truncated_binary_files_raise_point_cloud_error(tmp_path, suffix, cut):
    path = tmp_path / f"cloud{suffix}"
    points = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    write_point_cloud(path, points, _unit_rows(points))
    raw = path.read_bytes()
    path.write_bytes(raw[: int(len(raw) * cut)])
    with pytest.raises(PointCloudError):
        read_point_cloud(path)


@st.composite
def patch_sets(draw):
    """A cloud size and random patches (distinct indices per patch, some points uncovered)."""
    n = draw(st.integers(1, 60))
    k = draw(st.integers(1, min(n, 8)))
    m = draw(st.integers(0, 12))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    # drawing from a random subset leaves points uncovered on purpose
    pool = rng.permutation(n)[: max(k, draw(st.integers(k, n)))]
    idx = np.stack([rng.choice(pool, size=k, replace=False) for _ in range(m)]) if m else \
        np.zeros((0, k), np.int64)
    normals = _unit_rows(rng.normal(size=(m * k, 3))).reshape(m, k, 3)
    scores = rng.uniform(0.0, 1.0, size=(m, k)).astype(np.float32)
    chunk = draw(st.integers(1, 5))
    return n, idx.astype(np.int64), normals, scores, chunk


@pytest.mark.parametrize("strategy", ["select", "mean"])
@settings(max_examples=40, deadline=None)
@given(case=patch_sets())
def test_stitching_covers_exactly_the_patched_points(strategy, case):
    n, idx, normals, scores, chunk = case
    stitcher = Stitcher(n, strategy=strategy)
    for start in range(0, idx.shape[0], chunk):
        stitcher.update(torch.as_tensor(idx[start:start + chunk]),
                        torch.as_tensor(normals[start:start + chunk]),
                        torch.as_tensor(scores[start:start + chunk]))
    result = stitcher.result()
    expected = np.zeros(n, bool)
    expected[idx.ravel()] = True
    covered = result.covered.numpy()
    out = result.normals.numpy()
    if strategy == "mean":
        # a point whose candidates all have zero weight has no defined mean
        expected &= np.bincount(idx.ravel(), scores.ravel(), minlength=n) > 0
    np.testing.assert_array_equal(covered, expected)
    assert np.isnan(out[~covered]).all()
    assert np.isfinite(out[covered]).all()
    np.testing.assert_allclose(np.linalg.norm(out[covered], axis=1), 1.0, atol=1e-5)


# --- interrupted training ------------------------------------------------------------


def _train_cmd(run_dir: Path, cache: Path) -> list[str]:
    return [
        sys.executable, "-m", "normalstitch.train", "scale=tiny", "trainer.accelerator=cpu",
        "callbacks.progress_bar=null", "logger=csv", f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}", "trainer.max_epochs=4", "trainer.limit_train_batches=40",
        "data.patches_per_shape=160", "callbacks.model_checkpoint.every_n_epochs=1",
    ]


@pytest.mark.slow
def test_killed_training_resumes_from_last_checkpoint(tmp_path):
    run_dir, cache = tmp_path / "run", tmp_path / "cache"
    last = run_dir / "checkpoints" / "last.ckpt"
    cmd = _train_cmd(run_dir, cache)
    log1 = open(tmp_path / "first.log", "w")  # noqa: SIM115  (closed below, after the kill)
    proc = subprocess.Popen(cmd, stdout=log1, stderr=subprocess.STDOUT, cwd=tmp_path)
    deadline = time.monotonic() + 600
    while not last.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(0.5)  # the checkpoint is written atomically; let the next epoch start
    killed = proc.poll() is None
    if killed:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    log1.close()
    assert killed, (
        "training ended before it could be interrupted (too short, or it failed):\n"
        + (tmp_path / "first.log").read_text()[-3000:]
    )
    saved = torch.load(last, map_location="cpu", weights_only=False)
    step_at_kill, epoch_at_kill = saved["global_step"], saved["epoch"]
    assert 0 < step_at_kill < 4 * 40

    second = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=900)
    out = second.stdout + second.stderr
    assert second.returncode == 0, out[-3000:]
    assert "Resuming from" in out and "Restored all states" in out
    final = torch.load(last, map_location="cpu", weights_only=False)
    assert final["global_step"] == 4 * 40
    assert final["epoch"] == 3 or final["epoch"] == 4
    # one training history across the kill: every step logged exactly once, from 0 (the rows
    # before the kill kept, those after its checkpoint dropped and logged again)
    import csv

    with open(run_dir / "csv" / "metrics.csv") as fh:
        steps = [int(r["step"]) for r in csv.DictReader(fh) if r.get("train/loss")]
    assert steps == list(range(4 * 40)), (steps[:5], step_at_kill, epoch_at_kill)
