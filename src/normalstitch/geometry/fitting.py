"""Weighted local surface fits over given neighbour sets: planes and n-jets, batched, in torch.

The one home of least-squares surface fitting in the package: the jet and PCA baselines,
the guided refinement (:mod:`normalstitch.stitching.refine`) and the network's fit head
(:mod:`normalstitch.models.fit_head`) all call these. Every function takes neighbourhoods
already gathered, ``(..., k, 3)`` coordinates relative to the point the fit is made at, and
``(..., k)`` non-negative weights; leading dimensions are batch dimensions of any shape.
They are differentiable (the head trains through them), work in float32 or float64 and on
any device.

- :func:`weighted_plane_fit`: the weighted covariance's eigen-decomposition; the normal is
  the eigenvector of the smallest eigenvalue.
- :func:`frames_about`: orthonormal frames whose height axis is a given normal (a jet's
  frame when the normal is known better than the neighbourhood's covariance says);
  :func:`mean_normal_frames`: those about the sign-aligned mean of nearby normals.
- :func:`weighted_jet_fit`: a height function ``z = sum c_ab x^a y^b`` (``a + b <= order``)
  in a given frame, fitted by weighted least squares; the normal at the origin is
  ``(-c_10, -c_01, 1)`` in that frame.

The ``*_naive`` functions are the per-point float64 references the tests compare against.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "agreement_log_weights",
    "effective_count",
    "frames_about",
    "jet_or_plane",
    "mean_normal_frames",
    "monomial_exponents",
    "oriented_jet",
    "weighted_jet_fit",
    "weighted_plane_fit",
]

#: Ridge of the jet's normal equations relative to their trace: keeps exactly degenerate
#: neighbourhoods solvable in float32 (callers fall back to the plane for those).
JET_RIDGE = 1e-6
#: A second-order jet has six coefficients; with fewer effective neighbours than this
#: (Kish's count of the weights, :func:`effective_count`) it is underdetermined and the
#: plane is kept instead (:func:`jet_or_plane`).
MIN_JET_NEIGHBOURS = 8.0


def monomial_exponents(order: int) -> list[tuple[int, int]]:
    """Exponents ``(a, b)`` of ``x^a y^b`` with ``a + b <= order``: 1, x, y, x^2, xy, y^2, ...

    The linear terms are always at positions 1 (x) and 2 (y).
    """
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ValueError(f"monomial_exponents: order must be an int >= 1, got {order!r}")
    return [(d - j, j) for d in range(order + 1) for j in range(d + 1)]


def agreement_log_weights(normals_i: Tensor, normals_j: Tensor, tau: float) -> Tensor:
    """Log of the normal-agreement weights ``w_ij = exp(-(1 - |n_i . n_j|) / tau)``.

    Args:
        normals_i: (..., 3) unit normals of the points.
        normals_j: (..., k, 3) unit normals of their neighbours.
        tau: temperature, ``> 0`` (smaller: stricter).

    Returns:
        (..., k) log-weights, ``<= 0``.
    """
    cos = (normals_j * normals_i.unsqueeze(-2)).sum(-1).abs().clamp(max=1.0)
    return -(1.0 - cos) / tau


def effective_count(weights: Tensor) -> Tensor:
    """Kish's effective number of neighbours ``(sum w)^2 / sum w^2``: (..., k) -> (...)."""
    tiny = torch.finfo(weights.dtype).tiny
    return weights.sum(-1).square() / (weights * weights).sum(-1).clamp_min(tiny)


def weighted_plane_fit(rel: Tensor, weights: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Weighted total-least-squares planes.

    Args:
        rel: (..., k, 3) neighbour coordinates (any origin).
        weights: (..., k) non-negative weights, not all zero.

    Returns:
        normals: (..., 3) unit plane normals (sign arbitrary).
        eigenvalues: (..., 3) the weighted covariance's eigenvalues, ascending, ``>= 0``.
        frames: (..., 3, 3) its eigenvectors as columns (normal, minor, major axis).
    """
    _check_neighbourhoods("weighted_plane_fit", rel, weights)
    tiny = torch.finfo(rel.dtype).tiny
    wsum = weights.sum(-1).clamp_min(tiny)
    centroid = (weights.unsqueeze(-1) * rel).sum(-2) / wsum.unsqueeze(-1)
    centred = rel - centroid.unsqueeze(-2)
    cov = torch.matmul((centred * weights.unsqueeze(-1)).transpose(-1, -2), centred)
    cov = cov / wsum[..., None, None]
    evals, evecs = torch.linalg.eigh(cov)
    return evecs[..., 0], evals.clamp_min(0.0), evecs


def frames_about(normals: Tensor) -> Tensor:
    """Orthonormal frames with the given unit normals as their height axis.

    Args:
        normals: (..., 3) unit normals.

    Returns:
        (..., 3, 3) frames, columns (normal, second, first in-plane axis), as
        :func:`weighted_jet_fit` takes them; the first in-plane axis is ``normal x e``
        normalised, ``e`` the z axis, or the x axis where the normal is within about 25
        degrees of z (so the cross product never degenerates).
    """
    z_axis = torch.zeros_like(normals)
    z_axis[..., 2] = 1.0
    x_axis = torch.zeros_like(normals)
    x_axis[..., 0] = 1.0
    helper = torch.where(normals[..., 2:3].abs() < 0.9, z_axis, x_axis)
    first = torch.linalg.cross(normals, helper)
    first = first / torch.linalg.vector_norm(first, dim=-1, keepdim=True)
    second = torch.linalg.cross(normals, first)
    return torch.stack([normals, second, first], dim=-1)


def mean_normal_frames(guide: Tensor, near: Tensor, count: int) -> Tensor:
    """:func:`frames_about` the sign-aligned mean of nearby normals (the wide fit's frame).

    Args:
        guide: (..., 3) each point's unit normal; the first ``count`` of its neighbours'
            normals ``near`` (..., k, 3) are each flipped to agree with it, then averaged.
        count: how many of the nearest neighbours' normals make the axis.

    Returns:
        (..., 3, 3) frames whose height axis is that mean, normalised, or ``guide`` where
        the normals cancel out (never on a surface).
    """
    head = near[..., :count, :]
    sign = torch.where((head * guide.unsqueeze(-2)).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    mean = (head * sign.to(head.dtype)).sum(-2)
    length = torch.linalg.vector_norm(mean, dim=-1, keepdim=True)
    tiny = torch.finfo(mean.dtype).tiny
    return frames_about(torch.where(length > 1e-6, mean / length.clamp_min(tiny), guide))


def oriented_jet(rel: Tensor, weights: Tensor, frames: Tensor, like: Tensor,
                 ridge: float = JET_RIDGE) -> tuple[Tensor, Tensor]:
    """:func:`jet_or_plane`'s normals, the frame's axis where they are not finite, each
    signed to agree with ``like`` (..., 3); returns ``(normals, determined)``."""
    normal, _, determined = jet_or_plane(rel, weights, frames, ridge=ridge)
    normal = torch.where(torch.isfinite(normal).all(-1, keepdim=True), normal, frames[..., 0])
    flip = torch.where((normal * like).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(normal.dtype)
    return normal * flip, determined


def weighted_jet_fit(
    rel: Tensor, weights: Tensor, frames: Tensor, order: int = 2,
    ridge: float = JET_RIDGE, return_misfit: bool = False,
) -> tuple[Tensor, Tensor] | tuple[Tensor, Tensor, Tensor]:
    """Weighted n-jet normals at the origin of each neighbourhood.

    The neighbourhood is expressed in ``frames`` (its third axis, column 0, is the height
    direction) and scaled to unit weighted RMS in-plane radius, so the normal equations
    are well conditioned whatever the units; the height function's slopes at the origin
    give the normal.

    Args:
        rel: (..., k, 3) neighbours relative to the point the jet is fitted at.
        weights: (..., k) non-negative weights.
        frames: (..., 3, 3) orthonormal frames, columns (height axis, second, first
            in-plane axis), e.g. :func:`weighted_plane_fit`'s eigenvectors.
        order: polynomial degree (1: a plane through the point, 2: the benchmark's jet).
        ridge: Tikhonov term relative to the normal equations' trace.
        return_misfit: also return every neighbour's height misfit.

    Returns:
        normals: (..., 3) unit jet normals in the input coordinates, signed along the
            frame's height axis.
        residual: (..., ) the weighted RMS height misfit in units of the weighted RMS
            in-plane radius (a local noise level; about 0.01 on a clean 100k-point cloud
            at 16 neighbours, 0.1 at 0.5 % noise).
        misfit: with ``return_misfit``, (..., k) each neighbour's signed height above the
            fitted surface, in the same units.
    """
    _check_neighbourhoods("weighted_jet_fit", rel, weights)
    if frames.shape != rel.shape[:-2] + (3, 3):
        raise ValueError(f"weighted_jet_fit: frames must be {tuple(rel.shape[:-2]) + (3, 3)}, "
                         f"got {tuple(frames.shape)}")
    exponents = monomial_exponents(order)
    tiny = torch.finfo(rel.dtype).tiny
    local = torch.matmul(rel, frames)  # (..., k, 3): (z, y, x) columns
    wsum = weights.sum(-1).clamp_min(tiny)
    radius = torch.sqrt((weights * (local[..., 1] ** 2 + local[..., 2] ** 2)).sum(-1) / wsum)
    local = local / radius.clamp_min(tiny)[..., None, None]
    z, y, x = local[..., 0], local[..., 1], local[..., 2]
    design = torch.stack([x**a * y**b for a, b in exponents], dim=-1)  # (..., k, M)
    weighted = (design * weights.unsqueeze(-1)).transpose(-1, -2)  # (..., M, k)
    gram = torch.matmul(weighted, design)
    rhs = torch.matmul(weighted, z.unsqueeze(-1))
    eye = torch.eye(len(exponents), dtype=rel.dtype, device=rel.device)
    trace = torch.diagonal(gram, dim1=-2, dim2=-1).sum(-1)
    gram = gram + (ridge * trace)[..., None, None] * eye
    coef = torch.linalg.solve(gram, rhs)[..., 0]
    misfit = z - torch.matmul(design, coef.unsqueeze(-1))[..., 0]
    residual = torch.sqrt((weights * misfit * misfit).sum(-1) / wsum)
    a, b = coef[..., 1], coef[..., 2]
    local_normal = torch.stack([torch.ones_like(a), -b, -a], dim=-1)
    normal = torch.matmul(frames, local_normal.unsqueeze(-1))[..., 0]
    normal = normal / torch.linalg.vector_norm(normal, dim=-1, keepdim=True)
    return (normal, residual, misfit) if return_misfit else (normal, residual)


def jet_or_plane(rel: Tensor, weights: Tensor, frames: Tensor, ridge: float = JET_RIDGE
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """The weighted second-order jet where it is determined, the plane elsewhere.

    Args:
        rel, weights, frames: as in :func:`weighted_jet_fit` (``frames``' first column, the
            plane normal, is the fallback).
        ridge: as in :func:`weighted_jet_fit`.

    Returns:
        normals: (..., 3) jet normals where ``determined``, else ``frames[..., 0]``.
        residual: (...,) the jet's relative RMS residual, inf where not ``determined``.
        determined: (...,) bool, at least :data:`MIN_JET_NEIGHBOURS` effective neighbours.
    """
    jet, residual = weighted_jet_fit(rel, weights, frames, ridge=ridge)
    determined = effective_count(weights) >= MIN_JET_NEIGHBOURS
    normal = torch.where(determined.unsqueeze(-1), jet, frames[..., 0])
    residual = torch.where(determined, residual, torch.full_like(residual, torch.inf))
    return normal, residual, determined


def _check_neighbourhoods(name: str, rel: Tensor, weights: Tensor) -> None:
    if not isinstance(rel, Tensor) or rel.ndim < 2 or rel.shape[-1] != 3:
        shape = tuple(rel.shape) if isinstance(rel, Tensor) else type(rel).__name__
        raise ValueError(f"{name}: neighbourhoods must be a (..., k, 3) tensor, got {shape}")
    if not rel.is_floating_point():
        raise ValueError(f"{name}: neighbourhoods must be floating point, got {rel.dtype}")
    if weights.shape != rel.shape[:-1]:
        raise ValueError(f"{name}: weights must be {tuple(rel.shape[:-1])} to match "
                         f"neighbourhoods {tuple(rel.shape)}, got {tuple(weights.shape)}")


def weighted_plane_fit_naive(rel: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One neighbourhood at a time, float64 (tests only): (C, k, 3), (C, k) ->
    ``(normals (C, 3), eigenvalues (C, 3))``."""
    rel, weights = np.asarray(rel, np.float64), np.asarray(weights, np.float64)
    normals, evals = np.zeros((len(rel), 3)), np.zeros((len(rel), 3))
    for c, (q, w) in enumerate(zip(rel, weights)):
        centroid = sum(wj * qj for wj, qj in zip(w, q)) / w.sum()
        cov = sum(wj * np.outer(qj - centroid, qj - centroid) for wj, qj in zip(w, q)) / w.sum()
        lam, vec = np.linalg.eigh(cov)
        normals[c], evals[c] = vec[:, 0], np.maximum(lam, 0.0)
    return normals, evals


def weighted_jet_fit_naive(rel: np.ndarray, weights: np.ndarray, frames: np.ndarray,
                           order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """One neighbourhood at a time, float64, by ``lstsq`` on sqrt-weighted rows (no ridge;
    tests only): arguments and results as :func:`weighted_jet_fit`."""
    rel, weights = np.asarray(rel, np.float64), np.asarray(weights, np.float64)
    frames = np.asarray(frames, np.float64)
    exponents = monomial_exponents(order)
    normals, residuals = np.zeros((len(rel), 3)), np.zeros(len(rel))
    for c, (q, w, frame) in enumerate(zip(rel, weights, frames)):
        height, second, first = frame[:, 0], frame[:, 1], frame[:, 2]
        x, y, z = q @ first, q @ second, q @ height
        s = np.sqrt((w * (x * x + y * y)).sum() / w.sum())
        x, y, z = x / s, y / s, z / s
        design = np.stack([x**a * y**b for a, b in exponents], axis=1)
        root = np.sqrt(w)
        coef = np.linalg.lstsq(design * root[:, None], z * root, rcond=None)[0]
        residuals[c] = np.sqrt((w * (z - design @ coef) ** 2).sum() / w.sum())
        n = height - coef[1] * first - coef[2] * second
        normals[c] = n / np.linalg.norm(n)
    return normals, residuals
