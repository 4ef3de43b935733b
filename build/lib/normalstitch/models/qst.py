"""Quaternion spatial transformer (QST): learns a rotation to a canonical patch pose."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from normalstitch.geometry.rotation import quaternion_to_matrix
from normalstitch.models.ops import (
    _uses_batch_stats,
    at_least_float32,
    batch_norm_rows,
    bn_scale_shift,
    edge_max_eval,
    factorised_products,
    feature_knn,
    feature_knn_rows,
    gather_neighbours,
    gather_rows,
    max_values,
)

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
        num_points: look at only this many points of each patch (random in training,
            evenly strided in eval); None: all. The rotation is one per patch, so a
            subsample cuts the QST's cost about ``K / num_points`` times.
        naive: literal edge-tensor computation (reference for tests and benchmarks).
    """

    def __init__(
        self,
        k: int = 20,
        edge_widths: list[int] | tuple[int, ...] = (64, 128),
        point_width: int = 1024,
        fc_widths: list[int] | tuple[int, ...] = (512, 256),
        num_points: int | None = None,
        naive: bool = False,
    ):
        super().__init__()
        edge_widths, fc_widths = list(edge_widths), list(fc_widths)
        if not edge_widths or min(edge_widths + fc_widths + [point_width, k]) < 1:
            raise ValueError(
                f"QuaternionSpatialTransformer: widths and k must be >= 1, got {edge_widths=}, "
                f"{point_width=}, {fc_widths=}, {k=}"
            )
        if num_points is not None and num_points < 1:
            raise ValueError(f"QuaternionSpatialTransformer: num_points must be >= 1 or None, got {num_points}")
        self.k = k
        self.num_points = num_points
        self.naive = naive
        self.edge_mlp = _mlp_layers([6, *edge_widths], "conv2d")
        self.point_mlp = _mlp_layers([edge_widths[-1], point_width], "conv1d")
        self.fc = _mlp_layers([point_width, *fc_widths], "linear")
        self.head = nn.Linear(fc_widths[-1] if fc_widths else point_width, 4)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("identity", torch.tensor([1.0, 0.0, 0.0, 0.0]), persistent=False)

    def _subsample(self, points: Tensor, num_points: int | None) -> Tensor:
        """The ``num_points`` the QST looks at: random in training, strided in eval."""
        total = points.shape[1]
        if num_points is None or num_points >= total:
            return points
        if self.training:
            keep = torch.rand(points.shape[:2], device=points.device).argsort(dim=1)
            keep = keep[:, :num_points]
            return torch.gather(points, 1, keep.unsqueeze(-1).expand(-1, -1, 3))
        # deterministic and spread over the patch whatever its point order
        keep = torch.linspace(0, total - 1, num_points, device=points.device).long()
        return points[:, keep]

    def _edge_features_naive(self, x: Tensor) -> Tensor:
        """Reference: the literal (B, 6, K, k) edge tensor through the Conv2d stack."""
        idx = feature_knn(x, self.k)
        neighbours = gather_neighbours(x, idx)
        center = x.unsqueeze(-1).expand_as(neighbours)
        edge = torch.cat([neighbours - center, center], dim=1)  # (B, 6, K, k)
        return self.edge_mlp(edge).amax(dim=-1)  # (B, C, K)

    def _edge_features(self, rows: Tensor) -> Tensor:
        """Edge MLP + max over neighbours on point rows; the first layer factorised.

        The first layer is ``A p_j + (B - A) p_i`` (per point, then gathered); the later
        layers act on the activated edges, which only exist as a contiguous
        ``(B*K*k, C)`` row matrix (matmul + BatchNorm on rows, no permutes). In eval
        mode BatchNorm is folded into the weights, and with a single layer the edge
        tensor is skipped altogether (max/min trick of ``dgcnn.edge_max_eval``).

        Args:
            rows: (B, K, 3) points.

        Returns:
            (B, K, C) per-point features.
        """
        idx = feature_knn_rows(rows, self.k)
        layers = list(self.edge_mlp)
        convs, bns = layers[0::3], layers[1::3]
        slope = layers[2].negative_slope
        p, q = factorised_products(rows, convs[0].weight.flatten(1))
        batch, num_points, kk = idx.shape
        if not _uses_batch_stats(bns[0]):
            scale, shift = (t.to(p.dtype) for t in bn_scale_shift(bns[0]))
            if len(convs) == 1:
                return edge_max_eval(p, q, idx, scale, shift, slope)
            # the folded BatchNorm goes into the per-point halves, before the gather
            p, q = p * scale, torch.addcmul(shift, q, scale)
        edge = (gather_rows(p, idx) + q.unsqueeze(2)).view(-1, p.shape[-1])  # (B*K*k, C)
        for i, (conv, bn) in enumerate(zip(convs, bns)):
            last = i == len(convs) - 1
            if _uses_batch_stats(bn):
                if i > 0:
                    edge = edge @ conv.weight.flatten(1).t()
                edge = batch_norm_rows(bn, edge)
            else:
                scale, shift = (t.to(edge.dtype) for t in bn_scale_shift(bn))
                if i > 0:  # BatchNorm folded into the weight
                    weight = conv.weight.flatten(1).to(edge.dtype) * scale[:, None]
                    if last:
                        # the shift is constant over neighbours and LeakyReLU is monotone:
                        # max first, then shift and activate only the (B, K, C) result
                        top = (edge @ weight.t()).view(batch, num_points, kk, -1).amax(dim=2)
                        return F.leaky_relu(top + shift, slope)
                    edge = torch.addmm(shift, edge, weight.t())
            edge = F.leaky_relu(edge, slope)
        return max_values(edge.view(batch, num_points, kk, -1), dim=2)

    def forward(self, points: Tensor, num_points: int | None | str = "configured"
                ) -> tuple[Tensor, Tensor]:
        """Predicts the rotation and applies it.

        Args:
            points: (B, K, 3) patch coordinates.
            num_points: points of each patch to look at for this call (None: all);
                ``"configured"`` uses the module's ``num_points``. An argument rather than
                a mutated attribute, so concurrent callers with different subsamples do
                not interfere.

        Returns:
            ``(canonical, rotation)``: (B, K, 3) rotated points ``points @ R`` and the
            (B, 3, 3) float32 rotation ``R`` (orthonormal, determinant +1).
        """
        if self.training and points.shape[0] < 2:
            raise ValueError(
                "QuaternionSpatialTransformer: training needs B >= 2 patches per batch (its "
                f"fully connected BatchNorm sees one value per patch), got {tuple(points.shape)}"
            )
        if num_points == "configured":
            num_points = self.num_points
        elif num_points is not None and (isinstance(num_points, bool)
                                         or not isinstance(num_points, int) or num_points < 1):
            raise ValueError(f"QuaternionSpatialTransformer: num_points must be >= 1 or None, "
                             f"got {num_points!r}")
        seen = self._subsample(points, num_points)
        if self.naive:
            feat = self.point_mlp(self._edge_features_naive(seen.transpose(1, 2))).amax(dim=-1)
        else:
            feat = self._point_features(self._edge_features(seen))
        raw = self.head(self.fc(feat))  # (B, 4)
        with torch.autocast(device_type=points.device.type, enabled=False):
            # normalisation and the matrix in float32: a bf16 rotation is visibly non-orthogonal
            rotation = quaternion_to_matrix(at_least_float32(raw) + self.identity)
            canonical = torch.bmm(at_least_float32(points).to(rotation.dtype), rotation)
        return canonical, rotation

    def _point_features(self, rows: Tensor) -> Tensor:
        """The per-point layer and the max over points, on rows (BN folded in eval).

        Args:
            rows: (B, K, C) edge features.

        Returns:
            (B, point_width) patch feature.
        """
        conv, bn, act = self.point_mlp
        weight = conv.weight.flatten(1).to(rows.dtype)
        if _uses_batch_stats(bn):
            out = batch_norm_rows(bn, (rows @ weight.t()).view(-1, weight.shape[0]))
            return max_values(act(out.view(*rows.shape[:2], -1)), dim=1)
        scale, shift = (t.to(rows.dtype) for t in bn_scale_shift(bn))
        # BatchNorm folded, and the max over points taken before the monotone activation
        return act(torch.addmm(shift, rows.reshape(-1, rows.shape[-1]), (weight * scale[:, None]).t())
                   .view(*rows.shape[:2], -1).amax(dim=1))
