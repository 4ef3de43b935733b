"""Rotations: uniform random rotations (numpy) and quaternion -> matrix (torch).

Quaternions use the (w, x, y, z) convention: ``(1, 0, 0, 0)`` is the identity.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "quaternion_to_matrix",
    "random_rotations",
]


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw rotations uniformly (Haar measure) from SO(3).

    A unit quaternion drawn from an isotropic 4D Gaussian is uniform on S^3, and S^3 covers
    SO(3) twice evenly, so the matrices are uniform on SO(3).

    Args:
        n: number of rotations (>= 0).
        rng: numpy random generator (the only source of randomness, for reproducibility).

    Returns:
        (n, 3, 3) float32 rotation matrices (orthonormal, determinant +1).
    """
    if n < 0:
        raise ValueError(f"random_rotations: n must be >= 0, got {n}")
    q = rng.standard_normal((n, 4))
    # a Gaussian draw of exactly zero has probability 0, but guard so we never divide by 0
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 1e-12, q / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0, 0.0]))
    # one conversion formula for the whole project: the torch one (float64 here, exact)
    return quaternion_to_matrix(torch.from_numpy(q)).numpy().astype(np.float32)


def quaternion_to_matrix(q: Tensor, eps: float = 1e-8) -> Tensor:
    """Convert quaternions (w, x, y, z) to rotation matrices; differentiable.

    The input is normalised first, so any non-zero 4-vector is accepted (the network's raw
    quaternion output). ``(1, 0, 0, 0)`` maps to the identity.

    Args:
        q: (..., 4) quaternions, any float dtype / device.
        eps: lower bound on the norm used for normalisation (avoids NaN gradients at 0).

    Returns:
        (..., 3, 3) rotation matrices, same dtype and device as ``q``.
    """
    if q.shape[-1] != 4:
        raise ValueError(
            f"quaternion_to_matrix: expected (..., 4) quaternions, got shape {tuple(q.shape)}"
        )
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(eps)
    w, x, y, z = q.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    )
    return m.reshape(*q.shape[:-1], 3, 3)


def quaternion_to_matrix_naive(q: Tensor) -> Tensor:
    """Reference for :func:`quaternion_to_matrix` via the Hamilton product ``q v q*``.

    Rotates each basis vector with explicit quaternion multiplication, one quaternion at a
    time. Slow; for tests only.

    Args:
        q: (..., 4) quaternions (w, x, y, z), non-zero.

    Returns:
        (..., 3, 3) rotation matrices (float64).
    """

    def hamilton(a: list[float], b: list[float]) -> list[float]:
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]

    flat = q.detach().reshape(-1, 4).double()
    out = torch.zeros(flat.shape[0], 3, 3, dtype=torch.float64)
    for i, qi in enumerate(flat):
        qi = (qi / qi.norm()).tolist()
        conj = [qi[0], -qi[1], -qi[2], -qi[3]]
        for col in range(3):
            e = [0.0, 0.0, 0.0, 0.0]
            e[col + 1] = 1.0
            rotated = hamilton(hamilton(qi, e), conj)
            out[i, :, col] = torch.tensor(rotated[1:], dtype=torch.float64)
    return out.reshape(*q.shape[:-1], 3, 3)
