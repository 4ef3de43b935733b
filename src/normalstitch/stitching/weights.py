"""Distance weights of the candidate normals (paper Sec. 5, Eq. for ``w_dist``)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from normalstitch.stitching._checks import as_tensor

#: Smallest distance weight (float32 keeps it and its products with expert weights normal).
WEIGHT_FLOOR = 1e-30


def distance_weights(local_points: Any, sigma: float) -> Tensor:
    """Gaussian weight of every patch point by its distance to the patch centroid.

    ``w = exp(-|p - c|^2 / (2 sigma^2))`` with ``c`` the mean of the patch's points. Points
    near the open boundary of a patch see neighbours on one side only, so their predictions
    are less reliable; this weight prefers the candidate nearest its patch's centre.

    Args:
        local_points: (M, K, 3) patch points in normalised patch coordinates (unit ball), so
            ``sigma`` is relative to the patch radius.
        sigma: standard deviation of the Gaussian, > 0.

    Returns:
        (M, K) float32 weights in [:data:`WEIGHT_FLOOR`, 1] on the input's device.

    Raises:
        ValueError: if ``local_points`` is not (M, K, 3) or ``sigma`` is not positive.
    """
    pts = as_tensor(local_points, "local_points")
    if pts.dim() != 3 or pts.shape[-1] != 3:
        raise ValueError(f"local_points must be (M, K, 3), got shape {tuple(pts.shape)}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    pts = pts.float()
    centroid = pts.mean(dim=1, keepdim=True)
    sq = (pts - centroid).square().sum(dim=-1)
    # Held at WEIGHT_FLOOR: with a small sigma (0.03: exp(-555) at the patch radius) the
    # Gaussian underflows float32 to 0, and a point whose every candidate weighs 0 has no
    # normal at all. At the floor its candidates count equally (and by expert weight).
    return torch.exp(-sq / (2.0 * float(sigma) ** 2)).clamp_min(WEIGHT_FLOOR)


def distance_weights_naive(local_points: Any, sigma: float) -> Tensor:
    """Point-by-point reference of :func:`distance_weights` (slow; for tests)."""
    pts = as_tensor(local_points, "local_points").double()
    m, k, _ = pts.shape
    out = torch.empty(m, k, dtype=torch.float64)
    for i in range(m):
        c = [sum(float(pts[i, j, d]) for j in range(k)) / k for d in range(3)]
        for j in range(k):
            sq = sum((float(pts[i, j, d]) - c[d]) ** 2 for d in range(3))
            out[i, j] = max(math.exp(-sq / (2.0 * sigma**2)), WEIGHT_FLOOR)
    return out.float()
