"""Residual DGCNN backbone: dynamic-graph EdgeConv layers on a patch.

Features are kept channel-first, ``(B, C, K)``, as the 1x1 convolutions and BatchNorm want
them. Neighbour search runs in float32 whatever the autocast dtype: ``topk`` over bf16
distances turns near-ties into wrong neighbours.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = [
    "EdgeConv",
    "ResidualDGCNN",
    "feature_knn",
    "feature_knn_naive",
    "gather_neighbors",
]


def feature_knn(x: Tensor, k: int, dilation: int = 1) -> Tensor:
    """Dilated k nearest neighbours of every point of every patch, in feature space.

    Takes the ``k * dilation`` nearest points (the point itself included, at distance 0)
    and keeps every ``dilation``-th, as dilated DGCNN does. When the patch is too small the
    candidate count is clamped to ``K``, so fewer than ``k`` neighbours come back.

    Args:
        x: (B, C, K) per-point features (channel-first).
        k: neighbours per point, ``>= 1``.
        dilation: keep every ``dilation``-th of the ``k * dilation`` nearest, ``>= 1``.

    Returns:
        (B, K, k') int64 neighbour indices into the K points, nearest first, with
        ``k' = ceil(min(k * dilation, K) / dilation)``.
    """
    if x.ndim != 3:
        raise ValueError(f"feature_knn: expected (B, C, K) features, got shape {tuple(x.shape)}")
    if k < 1 or dilation < 1:
        raise ValueError(f"feature_knn: k and dilation must be >= 1, got k={k}, {dilation=}")
    num_points = x.shape[-1]
    candidates = min(k * dilation, num_points)
    with torch.autocast(device_type=x.device.type, enabled=False):
        xf = x.float()
        sq = (xf * xf).sum(dim=1)  # (B, K)
        # -|xi - xj|^2 = 2 xi.xj - |xi|^2 - |xj|^2 via one batched matmul
        neg_dist = 2.0 * torch.bmm(xf.transpose(1, 2), xf) - sq.unsqueeze(2) - sq.unsqueeze(1)
        idx = neg_dist.topk(candidates, dim=-1, sorted=True).indices  # (B, K, candidates)
    return idx[..., ::dilation]


def feature_knn_naive(x: Tensor, k: int, dilation: int = 1) -> Tensor:
    """Reference for :func:`feature_knn`: explicit distances, one patch at a time.

    Args:
        x: (B, C, K) features.
        k: neighbours per point.
        dilation: dilation factor.

    Returns:
        (B, K, k') neighbour indices, as :func:`feature_knn`.
    """
    out = []
    candidates = min(k * dilation, x.shape[-1])
    for patch in x.double():
        pts = patch.T  # (K, C)
        dist = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
        out.append(dist.argsort(dim=-1, stable=True)[:, :candidates:dilation])
    return torch.stack(out)


def gather_neighbors(x: Tensor, idx: Tensor) -> Tensor:
    """Neighbour features ``x_j`` for every (point, neighbour) pair.

    Args:
        x: (B, C, K) features.
        idx: (B, K, k) int64 indices into the K points.

    Returns:
        (B, C, K, k) gathered features.
    """
    batch, channels, num_points = x.shape
    k = idx.shape[-1]
    # one flat index_select over all patches instead of a loop over the batch
    offset = torch.arange(batch, device=x.device).view(batch, 1, 1) * num_points
    flat = (idx + offset).reshape(-1)
    rows = x.transpose(1, 2).reshape(batch * num_points, channels)
    return rows.index_select(0, flat).view(batch, num_points, k, channels).permute(0, 3, 1, 2)


class EdgeConv(nn.Module):
    """One EdgeConv layer: ``max_j LeakyReLU(BN(Theta [x_j - x_i, x_i]))``.

    The linear map is a single 1x1 ``Conv2d`` on the ``2C`` edge feature with the
    ``x_j - x_i`` channels first, so its weight splits as ``[A | B]`` and the layer can be
    rewritten as ``A x_j + (B - A) x_i`` (per point, then gathered) without retraining.

    Args:
        in_channels: feature width ``C`` of the input.
        out_channels: feature width of the output.
        k: neighbours per point.
        dilation: graph dilation (``k * dilation`` candidates, every ``dilation``-th kept).
    """

    def __init__(self, in_channels: int, out_channels: int, k: int = 20, dilation: int = 1):
        super().__init__()
        if in_channels < 1 or out_channels < 1:
            raise ValueError(f"EdgeConv: widths must be >= 1, got {in_channels=}, {out_channels=}")
        self.k = k
        self.dilation = dilation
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
        if idx is None:
            idx = feature_knn(x, self.k, self.dilation)
        neighbors = gather_neighbors(x, idx)  # (B, C, K, k)
        center = x.unsqueeze(-1).expand_as(neighbors)
        edge = torch.cat([neighbors - center, center], dim=1)  # (B, 2C, K, k)
        return self.act(self.bn(self.conv(edge))).amax(dim=-1)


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
        feats = []
        for i, layer in enumerate(self.layers):
            x = layer(x) if i == 0 else layer(x) + x
            feats.append(x)
        return torch.cat(feats[-self.num_concat :], dim=1)
