"""torchmetrics wrappers of the angle metrics, pooled over every updated point."""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics import Metric

from normalstitch.metrics.angles import angle_errors_deg


class UnorientedRMSE(Metric):
    """RMSE of the unoriented angle error in degrees, over all points of all updates.

    Pooled over points (not averaged per shape); use :func:`category_table` for the
    benchmark's per-shape, per-category averaging.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state(
            "sum_sq", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum"
        )
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, pred: Tensor, gt: Tensor) -> None:
        """Adds (N, 3) predictions and (N, 3) ground-truth normals."""
        angles = angle_errors_deg(pred, gt)
        self.sum_sq += angles.square().sum()
        self.count += angles.numel()

    def compute(self) -> Tensor:
        """The pooled RMSE in degrees (NaN before any update)."""
        return (self.sum_sq / self.count).sqrt()


class PGP(Metric):
    """Share of points with an unoriented angle error below ``alpha`` degrees.

    Args:
        alpha: threshold in degrees (strict ``<``).
        **kwargs: passed to :class:`torchmetrics.Metric`.
    """

    full_state_update = False
    higher_is_better = True
    is_differentiable = False

    def __init__(self, alpha: float, **kwargs) -> None:
        super().__init__(**kwargs)
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0 degrees, got {alpha}")
        self.alpha = float(alpha)
        self.add_state("good", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, pred: Tensor, gt: Tensor) -> None:
        """Adds (N, 3) predictions and (N, 3) ground-truth normals."""
        angles = angle_errors_deg(pred, gt)
        self.good += (angles < self.alpha).sum()
        self.count += angles.numel()

    def compute(self) -> Tensor:
        """The share in [0, 1] (NaN before any update)."""
        return self.good.double() / self.count
