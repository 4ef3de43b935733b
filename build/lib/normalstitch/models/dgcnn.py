"""Residual DGCNN backbone: dynamic-graph EdgeConv layers on a patch.

The public API is channel-first, ``(B, C, K)``; internally the layers run on point rows
``(B, K, C)`` (``forward_rows``). The kernels (kNN, gathers, the factorised edge maximum
and its exact BatchNorm statistics, the naive references) live in
:mod:`normalstitch.models.ops`; this module holds only the two layers.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from normalstitch.models.ops import (
    _uses_batch_stats,
    bn_scale_shift,
    edge_conv_naive,
    edge_max_eval,
    edge_max_train,
    factorised_products,
    feature_knn_rows,
)

__all__ = ["EdgeConv", "ResidualDGCNN"]


class EdgeConv(nn.Module):
    """One EdgeConv layer: ``max_j LeakyReLU(BN(Theta [x_j - x_i, x_i]))``.

    The linear map is a single 1x1 ``Conv2d`` on the ``2C`` edge feature with the
    ``x_j - x_i`` channels first (kept for the state-dict layout); it is evaluated
    factorised as ``A x_j + (B - A) x_i`` (see the module docstring), in training as well
    as in eval mode. ``naive=True`` runs :func:`edge_conv_naive` instead (the reference).

    Args:
        in_channels: feature width ``C`` of the input.
        out_channels: feature width of the output.
        k: neighbours per point.
        dilation: graph dilation (``k * dilation`` candidates, every ``dilation``-th kept).
        naive: use the literal edge-tensor computation (slow; for tests and benchmarks).
    """

    def __init__(self, in_channels: int, out_channels: int, k: int = 20, dilation: int = 1,
                 naive: bool = False):
        super().__init__()
        if in_channels < 1 or out_channels < 1:
            raise ValueError(f"EdgeConv: widths must be >= 1, got {in_channels=}, {out_channels=}")
        self.k = k
        self.dilation = dilation
        self.naive = naive
        # no bias: BatchNorm right after removes it anyway
        self.conv = nn.Conv2d(2 * in_channels, out_channels, kernel_size=1, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: Tensor, idx: Tensor | None = None) -> Tensor:
        """Applies the layer on the dynamic kNN graph of ``x`` (or the given one).

        Args:
            x: (B, C, K) features.
            idx: optional (B, K, k) neighbour indices; computed from ``x`` when None.

        Returns:
            (B, out_channels, K) features.
        """
        return self.forward_rows(x.transpose(1, 2), idx).transpose(1, 2)

    def forward_rows(self, rows: Tensor, idx: Tensor | None = None) -> Tensor:
        """The layer on point rows.

        Args:
            rows: (B, K, C) features.
            idx: optional (B, K, k) neighbour indices; computed from ``rows`` when None.

        Returns:
            (B, K, out_channels) features.
        """
        if idx is None:
            idx = feature_knn_rows(rows, self.k, self.dilation)
        slope = self.act.negative_slope
        if self.naive:
            return edge_conv_naive(rows.transpose(1, 2), idx, self.conv, self.bn, slope).transpose(1, 2)
        p, q = factorised_products(rows, self.conv.weight.flatten(1))
        if _uses_batch_stats(self.bn):
            return edge_max_train(p, q, idx, self.bn, slope)
        scale, shift = bn_scale_shift(self.bn)
        return edge_max_eval(p, q, idx, scale.to(p.dtype), shift.to(p.dtype), slope)


class ResidualDGCNN(nn.Module):
    """Four (by default) EdgeConv layers with a residual from the second layer on.

    ``f^0 = EdgeConv_0(p)``, ``f^{l+1} = EdgeConv_{l+1}(f^l) + f^l``; the graph of every
    layer is rebuilt in that layer's input feature space. The per-point feature is the
    concatenation of the last ``num_concat`` layers (``3 * 64 = 192`` channels by default).

    Args:
        in_channels: input width (3 for coordinates).
        channels: width of every EdgeConv layer.
        k: neighbours per point.
        dilations: one dilation per layer; its length is the number of layers.
        num_concat: how many of the last layers are concatenated into the output.
    """

    def __init__(
        self,
        in_channels: int = 3,
        channels: int = 64,
        k: int = 20,
        dilations: list[int] | tuple[int, ...] = (1, 1, 4, 4),
        num_concat: int = 3,
    ):
        super().__init__()
        dilations = list(dilations)
        if len(dilations) < 1 or any(d < 1 for d in dilations):
            raise ValueError(f"ResidualDGCNN: dilations must be a non-empty list of >= 1, got {dilations}")
        if not 1 <= num_concat <= len(dilations):
            raise ValueError(
                f"ResidualDGCNN: num_concat={num_concat} must lie in [1, {len(dilations)}] "
                f"(the number of layers)"
            )
        widths = [in_channels] + [channels] * len(dilations)
        self.layers = nn.ModuleList(
            EdgeConv(widths[i], widths[i + 1], k=k, dilation=d) for i, d in enumerate(dilations)
        )
        self.num_concat = num_concat
        self.out_channels = channels * num_concat

    def forward(self, x: Tensor) -> Tensor:
        """Extracts per-point features.

        Args:
            x: (B, in_channels, K) input (canonical patch coordinates).

        Returns:
            (B, out_channels, K) per-point features.
        """
        return self.forward_rows(x.transpose(1, 2)).transpose(1, 2)

    def forward_rows(self, rows: Tensor, first_idx: Tensor | None = None) -> Tensor:
        """Per-point features on point rows.

        Args:
            rows: (B, K, in_channels) input.
            first_idx: optional (B, K, k) graph of the first layer (e.g. the QST's
                coordinate graph, which a rotation does not change).

        Returns:
            (B, K, out_channels) per-point features.
        """
        feats = []
        for i, layer in enumerate(self.layers):
            rows = layer.forward_rows(rows, first_idx) if i == 0 else layer.forward_rows(rows) + rows
            feats.append(rows)
        return torch.cat(feats[-self.num_concat :], dim=-1)
