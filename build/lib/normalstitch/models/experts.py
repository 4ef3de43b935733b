"""Multi-branch planar experts: E normal regressors plus a per-point weight branch."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from normalstitch.models.ops import at_least_float32

__all__ = ["PlanarExperts"]


def _head(in_channels: int, widths: list[int], out: int, groups: int, dropout: float) -> nn.Sequential:
    """Conv1d(k=1) + BatchNorm + LeakyReLU(0.2) [+ Dropout] blocks, then a linear output.

    With ``groups > 1`` the hidden layers hold ``groups`` independent branches side by side
    (grouped 1x1 convolutions, per-channel BatchNorm), which is exactly ``groups`` separate
    MLPs evaluated in one kernel call instead of a Python loop over branches.
    """
    layers: list[nn.Module] = []
    cin = in_channels
    for i, width in enumerate(widths):
        # the first layer reads the shared feature, so it is a dense conv with E*width outputs
        layers += [
            nn.Conv1d(cin, groups * width, 1, groups=1 if i == 0 else groups, bias=False),
            nn.BatchNorm1d(groups * width),
            nn.LeakyReLU(0.2),
        ]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        cin = groups * width
    layers.append(nn.Conv1d(cin, groups * out, 1, groups=groups if widths else 1))
    return nn.Sequential(*layers)


class PlanarExperts(nn.Module):
    """E planar expert branches (192->64->32->3) and a weight branch (192->64->32->E).

    Experts use BatchNorm, LeakyReLU(0.2) and Dropout; the weight branch has no dropout
    (the paper's Table of the weight estimator) and ends in a softmax over experts. With
    ``num_experts=1`` there is no weight branch and every weight is 1 (the ``basic``
    single regressor).

    Args:
        in_channels: per-point feature width.
        num_experts: number of expert branches E.
        widths: hidden widths of every branch (default ``[64, 32]``).
        dropout: dropout probability inside the expert branches.
    """

    def __init__(
        self,
        in_channels: int = 192,
        num_experts: int = 3,
        widths: list[int] | tuple[int, ...] = (64, 32),
        dropout: float = 0.3,
    ):
        super().__init__()
        widths = list(widths)
        if num_experts < 1 or in_channels < 1 or any(w < 1 for w in widths):
            raise ValueError(
                f"PlanarExperts: need num_experts >= 1 and positive widths, got {num_experts=}, "
                f"{in_channels=}, {widths=}"
            )
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"PlanarExperts: dropout must lie in [0, 1), got {dropout}")
        self.num_experts = num_experts
        self.experts = _head(in_channels, widths, 3, num_experts, dropout)
        self.weights = _head(in_channels, widths, num_experts, 1, 0.0) if num_experts > 1 else None

    def forward(self, feat: Tensor) -> tuple[Tensor, Tensor]:
        """Predicts every expert's normal and the per-point expert weights.

        Args:
            feat: (B, C, K) per-point features.

        Returns:
            ``(experts, weights)``: (B, E, K, 3) raw (not normalised) expert normals and
            (B, K, E) float32 softmax weights (ones when E = 1).
        """
        batch, _, num_points = feat.shape
        experts = self.experts(feat).view(batch, self.num_experts, 3, num_points)
        experts = experts.transpose(2, 3)  # (B, E, K, 3)
        if self.weights is None:
            weights = feat.new_ones(batch, num_points, 1, dtype=torch.float32)
        else:
            # softmax in float32: bf16 weights would tie between experts and blur the argmax
            weights = at_least_float32(self.weights(feat)).softmax(dim=1).transpose(1, 2)
        return experts, weights
