"""Renders write complete, non-blank PNGs of the requested size."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from normalstitch.viz import (
    render_angle_error,
    render_error_histogram,
    render_expert_weights,
    subsample,
)


def _sphere(n: int = 2000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)).astype(np.float32)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def _check_png(path, width: int, height: int) -> np.ndarray:
    assert path.is_file()
    img = mpimg.imread(str(path))
    assert img.shape[:2] == (height, width)
    rgb = img[..., :3].reshape(-1, 3)
    # Not blank: many distinct colours, and not a single flat value.
    assert rgb.std() > 0.01
    assert len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 20
    # No temporary files left beside the output.
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []
    return img


def test_angle_error_png(tmp_path):
    pts = _sphere()
    angles = np.abs(pts[:, 2]) * 90.0
    angles[:10] = np.nan  # uncovered points must not break the render
    out = render_angle_error(pts, angles, tmp_path / "sub" / "err.png", title="sphere")
    assert out == tmp_path / "sub" / "err.png"
    _check_png(out, 1200, 600)


def test_angle_error_subsamples_large_clouds(tmp_path):
    pts = _sphere(60_000)
    out = render_angle_error(
        pts, np.zeros(len(pts)), tmp_path / "big.png", max_points=5000, size=(400, 300)
    )
    _check_png(out, 400, 300)


def test_angle_error_rejects_mismatch(tmp_path):
    with pytest.raises(ValueError, match="one value per point"):
        render_angle_error(_sphere(10), np.zeros(9), tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render_angle_error(np.zeros((10, 2)), np.zeros(10), tmp_path / "x.png")


def test_expert_weights_png(tmp_path):
    pts = _sphere()
    w = np.abs(pts)
    w /= w.sum(axis=1, keepdims=True)
    out = render_expert_weights(pts, w, tmp_path / "experts.png", panel_px=300)
    _check_png(out, 900, 300)
    with pytest.raises(ValueError, match="expert_weights"):
        render_expert_weights(pts, w[:5], tmp_path / "bad.png")


def test_error_histogram_png(tmp_path):
    rng = np.random.default_rng(0)
    out = render_error_histogram(
        {"ours": rng.gamma(2.0, 4.0, 1000), "pca": rng.gamma(2.0, 8.0, 1000)},
        tmp_path / "hist.png",
        title="errors",
    )
    _check_png(out, 800, 500)
    with pytest.raises(ValueError, match="empty"):
        render_error_histogram({}, tmp_path / "none.png")


def test_subsample_is_deterministic():
    a, b = subsample(1000, 100), subsample(1000, 100)
    assert np.array_equal(a, b) and len(a) == 100 and a.dtype == np.int64
    assert np.array_equal(subsample(5, 100), np.arange(5))


# ----------------------------------------------------------------------------- wandb media
from types import SimpleNamespace  # noqa: E402

from lightning.pytorch.loggers import WandbLogger  # noqa: E402

from normalstitch.callbacks.wandb_media import WandbMediaCallback, category_rows  # noqa: E402


class _Recorder:
    def __init__(self) -> None:
        self.logged: list[dict] = []

    def log(self, payload: dict) -> None:
        # wandb copies image files at log time; check they still exist then.
        for img in payload.get("val/angle_error", []):
            assert Path(img._path).is_file()
        self.logged.append(payload)


class _FakeWandbLogger(WandbLogger):
    """A WandbLogger that never starts a run: `experiment` is a recorder."""

    def __init__(self) -> None:
        super().__init__(offline=True, save_dir=None)
        self._recorder = _Recorder()

    @property
    def experiment(self):  # type: ignore[override]
        return self._recorder


def _trainer(loggers, results, shapes):
    stitch = SimpleNamespace(last_results=results)
    return SimpleNamespace(
        loggers=loggers, callbacks=[stitch], sanity_checking=False, is_global_zero=True,
        fast_dev_run=False, current_epoch=0, max_epochs=3, global_step=7,
        datamodule=SimpleNamespace(val_shapes=shapes),
    )


def _results():
    pts = _sphere(500)
    shapes, results = [], {}
    for i, cat in enumerate(["none", "high", "none"]):
        eval_idx = np.arange(0, 500, 2, dtype=np.int64)
        angles = np.full(len(eval_idx), 5.0 * (i + 1), dtype=np.float32)
        name = f"sphere_{i}"
        shapes.append(SimpleNamespace(name=name, points=pts, eval_idx=eval_idx))
        results[name] = {
            "normals": pts, "angles": angles, "category": cat,
            "rmse": 5.0 * (i + 1), "pgp5": 0.0, "pgp10": 1.0 if i == 0 else 0.0,
        }
    return results, shapes


def test_category_rows_paper_order():
    results, _ = _results()
    rows = category_rows(results)
    assert [r[0] for r in rows] == ["none", "high", "average"]
    assert rows[0][:3] == ["none", 2, 10.0]  # mean of shapes 0 and 2
    assert rows[-1][2] == pytest.approx((10.0 + 10.0) / 2)


def test_wandb_media_logs_table_and_images():
    results, shapes = _results()
    logger = _FakeWandbLogger()
    cb = WandbMediaCallback(every_n_epochs=1, max_points=100, max_shapes=2)
    cb.on_validation_end(_trainer([logger], results, shapes), None)
    (payload,) = logger.experiment.logged
    assert payload["val/category_table"].columns[0] == "category"
    assert len(payload["val/shape_table"].data) == 3
    # round robin over categories: one "none" and the "high" shape
    assert [img._caption for img in payload["val/angle_error"]] == [
        "sphere_0 (none)", "sphere_1 (high)"
    ]
    assert payload["trainer/global_step"] == 7


def test_wandb_media_noop_without_wandb_logger_or_results():
    results, shapes = _results()
    cb = WandbMediaCallback()
    cb.on_validation_end(_trainer([], results, shapes), None)  # no logger: nothing happens
    logger = _FakeWandbLogger()
    cb.on_validation_end(_trainer([logger], {}, shapes), None)  # nothing stitched yet
    assert logger.experiment.logged == []
    every2 = WandbMediaCallback(every_n_epochs=2)
    every2.on_validation_end(_trainer([logger], results, shapes), None)  # epoch 1 of 3
    assert logger.experiment.logged == []
    with pytest.raises(ValueError, match="every_n_epochs"):
        WandbMediaCallback(every_n_epochs=0)
