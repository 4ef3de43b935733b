"""Weighted, sign-invariant loss over the planar experts."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["PatchNormalLoss", "expert_normal_loss", "spatial_weights", "unoriented_normal_loss"]


def spatial_weights(points: Tensor, temperature: float = 0.8) -> Tensor:
    """The authors' per-point weight ``exp(-(d^2 / max d^2) / temperature)``.

    ``d`` is the distance of a point to its patch mean; points near the centre weigh 1,
    the farthest ``exp(-1 / temperature)``.

    Args:
        points: (B, K, 3) patch coordinates.
        temperature: the divisor (0.8 in the authors' code), ``> 0``.

    Returns:
        (B, K) float32 weights in ``(0, 1]``.
    """
    if temperature <= 0:
        raise ValueError(f"spatial_weights: temperature must be > 0, got {temperature}")
    pts = points.float()
    d2 = (pts - pts.mean(dim=1, keepdim=True)).square().sum(dim=-1)  # (B, K)
    # clamp: a degenerate patch (all points equal) has max d^2 = 0
    return torch.exp(-(d2 / d2.amax(dim=1, keepdim=True).clamp_min(1e-12)) / temperature)


def expert_normal_loss(
    experts: Tensor,
    expert_weights: Tensor,
    normals: Tensor,
    points: Tensor | None = None,
    squared: bool = True,
    normalize: bool = True,
    spatial_temperature: float | None = 0.8,
    eps: float = 1e-8,
) -> Tensor:
    """``mean_points [w_sp] sum_e w_e * min(|n_e - n|, |n_e + n|)`` (optionally squared).

    Args:
        experts: (B, E, K, 3) expert normals (input frame, raw).
        expert_weights: (B, K, E) softmax weights; gradients flow through them, so the
            weight branch learns to favour the expert with the lowest error.
        normals: (B, K, 3) ground-truth normals (unit, any sign).
        points: (B, K, 3) patch coordinates; needed when ``spatial_temperature`` is set.
        squared: squared distances (authors' code) instead of the L2 norm (paper).
        normalize: unit-normalise expert outputs first, so only the angle is penalised.
        spatial_temperature: temperature of :func:`spatial_weights`; None disables them.
        eps: keeps ``sqrt`` differentiable at a perfect prediction when not squared.

    Returns:
        Scalar float32 loss.
    """
    if experts.ndim != 4 or experts.shape[-1] != 3:
        raise ValueError(f"expert_normal_loss: experts must be (B, E, K, 3), got {tuple(experts.shape)}")
    batch, num_experts, num_points, _ = experts.shape
    if normals.shape != (batch, num_points, 3):
        raise ValueError(
            f"expert_normal_loss: normals must be {(batch, num_points, 3)} to match experts "
            f"{tuple(experts.shape)}, got {tuple(normals.shape)}"
        )
    if expert_weights.shape != (batch, num_points, num_experts):
        raise ValueError(
            f"expert_normal_loss: expert_weights must be {(batch, num_points, num_experts)}, "
            f"got {tuple(expert_weights.shape)}"
        )
    pred = experts.float()
    if normalize:
        pred = F.normalize(pred, dim=-1, eps=eps)
    gt = normals.float().unsqueeze(1)  # (B, 1, K, 3)
    minus = (pred - gt).square().sum(dim=-1)
    plus = (pred + gt).square().sum(dim=-1)
    err = torch.minimum(minus, plus)  # (B, E, K)
    if not squared:
        err = torch.sqrt(err + eps)
    per_point = (expert_weights.float().transpose(1, 2) * err).sum(dim=1)  # (B, K)
    if spatial_temperature is not None:
        if points is None or points.shape != (batch, num_points, 3):
            shape = None if points is None else tuple(points.shape)
            raise ValueError(
                f"expert_normal_loss: spatial weighting needs points of shape "
                f"{(batch, num_points, 3)}, got {shape}"
            )
        per_point = per_point * spatial_weights(points, spatial_temperature)
    return per_point.mean()


def unoriented_normal_loss(
    pred: Tensor,
    normals: Tensor,
    points: Tensor | None = None,
    squared: bool = True,
    spatial_temperature: float | None = 0.8,
    eps: float = 1e-8,
) -> Tensor:
    """``mean_points [w_sp] min(|n - g|, |n + g|)`` (optionally squared) of one candidate.

    The loss of a single per-point prediction, e.g. the fit head's normals: the expert loss
    with one expert of weight 1.

    Args:
        pred: (B, K, 3) predicted normals (normalised inside).
        normals: (B, K, 3) ground truth; points: (B, K, 3) for the spatial weight.
        squared, spatial_temperature, eps: as in :func:`expert_normal_loss`.

    Returns:
        Scalar float32 loss.
    """
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"unoriented_normal_loss: pred must be (B, K, 3), got {tuple(pred.shape)}")
    ones = pred.new_ones(pred.shape[0], pred.shape[1], 1, dtype=torch.float32)
    return expert_normal_loss(pred.unsqueeze(1), ones, normals, points, squared=squared,
                              normalize=True, spatial_temperature=spatial_temperature, eps=eps)


class PatchNormalLoss(nn.Module):
    """Hydra-configurable wrapper of :func:`expert_normal_loss` on a ``PatchNet`` output.

    Args:
        squared: squared distances (authors' code) rather than the L2 norm (paper).
        normalize: unit-normalise expert outputs inside the loss.
        spatial_weight: multiply by the authors' centre-favouring spatial weight.
        spatial_temperature: its temperature (0.8 in the authors' code).
        fit_weight: weight of the fit head's term (:func:`unoriented_normal_loss` on
            ``fit_normal``), added when the output has one.
        expert_weight: weight of the experts' term (0 drops it, e.g. for a frozen backbone,
            whose experts do not train).
    """

    def __init__(
        self,
        squared: bool = True,
        normalize: bool = True,
        spatial_weight: bool = True,
        spatial_temperature: float = 0.8,
        fit_weight: float = 1.0,
        expert_weight: float = 1.0,
    ):
        super().__init__()
        if spatial_temperature <= 0:
            raise ValueError(f"PatchNormalLoss: spatial_temperature must be > 0, got {spatial_temperature}")
        self.squared = squared
        self.normalize = normalize
        self.spatial_temperature = spatial_temperature if spatial_weight else None
        if not (float(fit_weight) >= 0 and float(expert_weight) >= 0):
            raise ValueError(f"PatchNormalLoss: fit_weight and expert_weight must be >= 0, got "
                             f"{fit_weight!r}, {expert_weight!r}")
        self.fit_weight, self.expert_weight = float(fit_weight), float(expert_weight)

    def forward(self, out: dict[str, Tensor], normals: Tensor, points: Tensor | None = None) -> Tensor:
        """Computes the loss.

        Args:
            out: ``PatchNet`` output (uses ``experts`` (B, E, K, 3), ``expert_weights``
                (B, K, E), and ``fit_normal`` (B, K, 3) when there is one).
            normals: (B, K, 3) ground truth.
            points: (B, K, 3) patch coordinates (for the spatial weight).

        Returns:
            Scalar float32 loss.
        """
        loss = normals.new_zeros((), dtype=torch.float32)
        if self.expert_weight > 0:
            loss = loss + self.expert_weight * expert_normal_loss(
                out["experts"],
                out["expert_weights"],
                normals,
                points,
                squared=self.squared,
                normalize=self.normalize,
                spatial_temperature=self.spatial_temperature,
            )
        if "fit_normal" in out and self.fit_weight > 0:
            loss = loss + self.fit_weight * unoriented_normal_loss(
                out["fit_normal"], normals, points, squared=self.squared,
                spatial_temperature=self.spatial_temperature)
        return loss
