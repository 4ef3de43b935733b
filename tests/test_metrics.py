"""Tests for normalstitch.metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from normalstitch.metrics import (
    PGP,
    UnorientedRMSE,
    angle_errors_deg,
    category_table,
    pgp,
    rmse_deg,
    shape_metrics,
)
from tests.reference import angle_errors_deg_naive


def at_angles(degrees: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
    """Predictions at the given angles from the ground truth (0, 0, 1), in the xz plane."""
    t = torch.deg2rad(torch.tensor(degrees, dtype=torch.float64))
    pred = torch.stack([torch.sin(t), torch.zeros_like(t), torch.cos(t)], dim=-1)
    gt = torch.tensor([[0.0, 0, 1]], dtype=torch.float64).expand(len(degrees), 3)
    return pred, gt


def test_angles_0_30_60_90():
    pred, gt = at_angles([0, 30, 60, 90])
    torch.testing.assert_close(
        angle_errors_deg(pred, gt), torch.tensor([0.0, 30, 60, 90], dtype=torch.float64)
    )


def test_flipped_and_scaled_normals_give_zero():
    gt = torch.nn.functional.normalize(
        torch.randn(50, 3, generator=torch.Generator().manual_seed(0)), dim=-1
    )
    pred = -3.5 * gt
    assert float(angle_errors_deg(pred, gt).max()) < 1e-5
    # 150 degrees oriented is 30 unoriented.
    p, g = at_angles([150])
    torch.testing.assert_close(float(angle_errors_deg(p, g)[0]), 30.0)


def test_invalid_predictions_count_as_90():
    gt = torch.tensor([[0.0, 0, 1]] * 3)
    pred = torch.tensor([[0.0, 0, 0], [math.nan, 0, 1], [0, 0, 1]])
    torch.testing.assert_close(
        angle_errors_deg(pred, gt), torch.tensor([90.0, 90, 0], dtype=torch.float64)
    )


def test_numpy_in_numpy_out_and_matches_naive():
    rng = np.random.default_rng(0)
    pred, gt = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    pred[3] = 0
    out = angle_errors_deg(pred.astype(np.float32), gt)
    assert isinstance(out, np.ndarray) and out.shape == (40,)
    np.testing.assert_allclose(out, angle_errors_deg_naive(pred.astype(np.float32), gt), atol=1e-9)


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"pred must be \(N, 3\)"):
        angle_errors_deg(torch.zeros(4, 2), torch.zeros(4, 2))
    with pytest.raises(ValueError, match=r"same shape.*\(4, 3\).*\(5, 3\)"):
        angle_errors_deg(torch.ones(4, 3), torch.ones(5, 3))
    with pytest.raises(ValueError, match="gt has 1 of 2"):
        angle_errors_deg(torch.ones(2, 3), torch.tensor([[0.0, 0, 1], [0, 0, 0]]))
    with pytest.raises(ValueError, match="empty"):
        rmse_deg(torch.zeros(0))
    with pytest.raises(ValueError, match=r"\(N,\)"):
        pgp(torch.zeros(2, 2), 5)


def test_rmse_and_pgp_hand_values():
    angles = torch.tensor([0.0, 30, 60, 90])
    # sqrt((0 + 900 + 3600 + 8100) / 4) = sqrt(3150)
    assert rmse_deg(angles) == pytest.approx(math.sqrt(3150))
    assert pgp(angles, 5) == 0.25
    assert pgp(angles, 60) == 0.5  # strict '<': 60 itself is not good
    assert pgp(np.array([1.0, 4.9, 5.0, 11.0]), 10) == 0.75
    m = shape_metrics([3.0, 4.0, 12.0])
    assert m["rmse"] == pytest.approx(math.sqrt((9 + 16 + 144) / 3))
    assert m["pgp5"] == pytest.approx(2 / 3) and m["pgp10"] == pytest.approx(2 / 3)


def test_category_table_averages_categories_not_shapes():
    rows = [
        {"name": "a", "category": "none", "rmse": 2.0, "pgp5": 1.0, "pgp10": 1.0},
        {"name": "b", "category": "none", "rmse": 4.0, "pgp5": 0.5, "pgp10": 1.0},
        {"name": "c", "category": "high", "rmse": 30.0, "pgp5": 0.0, "pgp10": 0.2},
    ]
    table = category_table(rows)
    assert list(table) == ["none", "high", "average"]
    assert table["none"] == {"rmse": 3.0, "pgp5": 0.75, "pgp10": 1.0, "num_shapes": 2}
    # Mean of the two categories (3 and 30), not of the three shapes (12).
    assert table["average"]["rmse"] == pytest.approx(16.5)
    assert table["average"]["pgp10"] == pytest.approx(0.6)
    assert table["average"]["num_shapes"] == 3


def test_category_table_errors():
    with pytest.raises(ValueError, match="at least one"):
        category_table([])
    with pytest.raises(ValueError, match="lacks the keys"):
        category_table([{"name": "a", "category": "none", "rmse": 1.0}])


def test_torchmetrics_pool_over_updates():
    rmse, pgp5 = UnorientedRMSE(), PGP(alpha=5.0)
    for degrees in ([0, 30], [60, 90, 3]):
        pred, gt = at_angles(degrees)
        rmse.update(pred.float(), gt.float())
        pgp5.update(pred, gt)
    assert float(rmse.compute()) == pytest.approx(math.sqrt((900 + 3600 + 8100 + 9) / 5), rel=1e-5)
    assert float(pgp5.compute()) == pytest.approx(2 / 5)
    rmse.reset()
    pred, gt = at_angles([10])
    rmse.update(pred, gt)
    assert float(rmse.compute()) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="alpha"):
        PGP(alpha=0)


def test_pgp_thresholds_are_5_and_10_degrees():
    """Angles on both sides of 5 and of 10 degrees, so that swapping the thresholds (or
    using any other) changes the values (issue 31, item 6)."""
    from normalstitch.metrics.angles import shape_metrics

    m = shape_metrics(np.array([1.0, 4.9, 7.0, 9.9, 12.0, 30.0]))
    assert m["pgp5"] == pytest.approx(2 / 6)
    assert m["pgp10"] == pytest.approx(4 / 6)
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(np.square([1.0, 4.9, 7.0, 9.9, 12.0, 30.0]))))
