"""Input conversion and validation shared by the stitching functions."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor


def as_tensor(x: Any, name: str, device: torch.device | str | None = None) -> Tensor:
    """Converts ``x`` (tensor, numpy array or nested sequence) to a tensor on ``device``.

    Args:
        x: the input array.
        name: argument name, used in error messages.
        device: target device; ``None`` keeps a tensor's own device (numpy goes to CPU).

    Returns:
        The tensor (no copy where none is needed).
    """
    if isinstance(x, Tensor):
        return x if device is None else x.to(device)
    try:
        arr = np.asarray(x)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name}: cannot convert {type(x).__name__} to an array") from exc
    if arr.dtype == object:
        raise ValueError(f"{name}: ragged or non-numeric input cannot become a tensor")
    return torch.as_tensor(arr, device=device)


def check_candidates(
    patch_idx: Any,
    normals: Any,
    scores: Any,
    num_points: int,
    device: torch.device | str | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Validates one set of stitching candidates and flattens it.

    Args:
        patch_idx: (M, K) integer indices into a cloud of ``num_points`` points.
        normals: (M, K, 3) candidate normals.
        scores: (M, K) candidate scores (NaN is rejected).
        num_points: size ``N`` of the cloud.
        device: device of the returned tensors; ``None`` uses ``patch_idx``'s device.

    Returns:
        ``idx (M*K,) int64``, ``normals (M*K, 3) float32``, ``scores (M*K,) float32``.

    Raises:
        ValueError: on mismatching shapes, non-integer or out-of-range indices, NaN scores.
    """
    if isinstance(num_points, bool) or not isinstance(num_points, (int, np.integer)):
        raise ValueError(f"num_points must be an int, got {type(num_points).__name__}")
    if num_points < 0:
        raise ValueError(f"num_points must be >= 0, got {num_points}")
    idx = as_tensor(patch_idx, "patch_idx", device)
    device = idx.device
    nrm = as_tensor(normals, "normals", device)
    sc = as_tensor(scores, "scores", device)
    if idx.dim() != 2:
        raise ValueError(f"patch_idx must be (M, K), got shape {tuple(idx.shape)}")
    if idx.dtype.is_floating_point or idx.dtype.is_complex or idx.dtype == torch.bool:
        raise ValueError(f"patch_idx must hold integers, got dtype {idx.dtype}")
    m, k = idx.shape
    if tuple(nrm.shape) != (m, k, 3):
        raise ValueError(
            f"normals must be (M, K, 3) = ({m}, {k}, 3) to match patch_idx "
            f"{tuple(idx.shape)}, got {tuple(nrm.shape)}"
        )
    if tuple(sc.shape) != (m, k):
        raise ValueError(
            f"scores must be (M, K) = ({m}, {k}) to match patch_idx {tuple(idx.shape)}, "
            f"got {tuple(sc.shape)}"
        )
    idx = idx.reshape(-1).long()
    if idx.numel():
        lo, hi = int(idx.min()), int(idx.max())
        if lo < 0 or hi >= num_points:
            raise ValueError(
                f"patch_idx values must lie in [0, {num_points}) (num_points={num_points}), "
                f"got min {lo} and max {hi}"
            )
    sc = sc.reshape(-1).float()
    if bool(torch.isnan(sc).any()):
        raise ValueError(
            f"scores contain {int(torch.isnan(sc).sum())} NaN values of {sc.numel()}; "
            "a NaN score cannot be ranked"
        )
    return idx, nrm.reshape(-1, 3).float(), sc
