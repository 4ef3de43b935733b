"""Quaternion spatial transformer (QST): learns a rotation to a canonical patch pose."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from normalstitch.geometry.rotation import quaternion_to_matrix
from normalstitch.models.dgcnn import feature_knn, gather_neighbors

__all__ = ["QuaternionSpatialTransformer"]


def _mlp_layers(widths: list[int], kind: str) -> nn.Sequential:
    """Linear/1x1-conv + BatchNorm + LeakyReLU(0.2) blocks between consecutive widths."""
    layers: list[nn.Module] = []
    for cin, cout in zip(widths[:-1], widths[1:]):
        if kind == "conv2d":
            layers += [nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout)]
        elif kind == "conv1d":
            layers += [nn.Conv1d(cin, cout, 1, bias=False), nn.BatchNorm1d(cout)]
        else:
            layers += [nn.Linear(cin, cout, bias=False), nn.BatchNorm1d(cout)]
        layers.append(nn.LeakyReLU(0.2))
    return nn.Sequential(*layers)


class QuaternionSpatialTransformer(nn.Module):
    """DGCNN-style transform net predicting one unit quaternion per patch.

    Edge features ``[p_j - p_i, p_i]`` (6) -> ``edge_widths`` (max over neighbours) ->
    ``point_width`` (max over points) -> ``fc_widths`` -> 4. The identity quaternion
    ``(1, 0, 0, 0)`` is added to the raw output before normalising, and the last layer
    starts at zero, so an untrained QST is the identity and does not scramble the patch.

    Convention: points are row vectors, the canonical patch is ``points @ R`` and a
    canonical-frame normal ``n_c`` maps back to the input frame as ``n_c @ R^T``.

    Args:
        k: neighbours of the edge graph (clamped to the patch size).
        edge_widths: widths of the edge MLP (default ``[64, 128]``).
        point_width: width of the per-point layer before the max over points.
        fc_widths: hidden widths of the fully connected head (default ``[512, 256]``).
    """

    def __init__(
        self,
        k: int = 20,
        edge_widths: list[int] | tuple[int, ...] = (64, 128),
        point_width: int = 1024,
        fc_widths: list[int] | tuple[int, ...] = (512, 256),
    ):
        super().__init__()
        edge_widths, fc_widths = list(edge_widths), list(fc_widths)
        if not edge_widths or min(edge_widths + fc_widths + [point_width, k]) < 1:
            raise ValueError(
                f"QuaternionSpatialTransformer: widths and k must be >= 1, got {edge_widths=}, "
                f"{point_width=}, {fc_widths=}, {k=}"
            )
        self.k = k
        self.edge_mlp = _mlp_layers([6, *edge_widths], "conv2d")
        self.point_mlp = _mlp_layers([edge_widths[-1], point_width], "conv1d")
        self.fc = _mlp_layers([point_width, *fc_widths], "linear")
        self.head = nn.Linear(fc_widths[-1] if fc_widths else point_width, 4)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("identity", torch.tensor([1.0, 0.0, 0.0, 0.0]), persistent=False)

    def forward(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Predicts the rotation and applies it.

        Args:
            points: (B, K, 3) patch coordinates.

        Returns:
            ``(canonical, rotation)``: (B, K, 3) rotated points ``points @ R`` and the
            (B, 3, 3) float32 rotation ``R`` (orthonormal, determinant +1).
        """
        if self.training and points.shape[0] < 2:
            raise ValueError(
                "QuaternionSpatialTransformer: training needs B >= 2 patches per batch (its "
                f"fully connected BatchNorm sees one value per patch), got {tuple(points.shape)}"
            )
        x = points.transpose(1, 2)  # (B, 3, K)
        idx = feature_knn(x, self.k)
        neighbors = gather_neighbors(x, idx)
        center = x.unsqueeze(-1).expand_as(neighbors)
        edge = torch.cat([neighbors - center, center], dim=1)  # (B, 6, K, k)
        feat = self.edge_mlp(edge).amax(dim=-1)  # (B, C, K)
        feat = self.point_mlp(feat).amax(dim=-1)  # (B, point_width)
        raw = self.head(self.fc(feat))  # (B, 4)
        with torch.autocast(device_type=points.device.type, enabled=False):
            # normalisation and the matrix in float32: a bf16 rotation is visibly non-orthogonal
            rotation = quaternion_to_matrix(raw.float() + self.identity)
            canonical = torch.bmm(points.float(), rotation)
        return canonical, rotation
