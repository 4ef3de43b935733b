"""Renders write complete, non-blank PNGs of the requested size."""

from __future__ import annotations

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
