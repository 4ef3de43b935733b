"""Unoriented angle error, RMSE and PGP exactly as the PCPNet benchmark defines them."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor

# Angle given to a prediction that has no direction (zero length or NaN): the worst
# unoriented error. Counting it keeps a method from improving its score by abstaining.
INVALID_PREDICTION_DEG = 90.0
METRIC_KEYS = ("rmse", "pgp5", "pgp10")


def _as_float64(x: Any, name: str) -> Tensor:
    t = x if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x))
    if t.dim() != 2 or t.shape[-1] != 3:
        raise ValueError(f"{name} must be (N, 3), got shape {tuple(t.shape)}")
    return t.double()


def angle_errors_deg(pred: Any, gt: Any) -> Tensor | np.ndarray:
    """Unoriented angle between predicted and ground-truth normals, in degrees.

    ``degrees(arccos(clip(|n_pred . n_gt|, 0, 1)))`` after unit-normalising both, computed
    in float64 (``arccos`` is ill-conditioned near 0 degrees, where float32 dots of equal
    vectors would read as ~0.02 degrees). A zero-length or non-finite prediction counts as
    :data:`INVALID_PREDICTION_DEG` (90 degrees); it is never dropped.

    Args:
        pred: (N, 3) predicted normals (any length, any sign).
        gt: (N, 3) ground-truth normals.

    Returns:
        (N,) float64 angles in [0, 90]; a numpy array if ``pred`` is numpy, else a tensor on
        ``pred``'s device.

    Raises:
        ValueError: on shape mismatch, or ground-truth normals of zero length or NaN.
    """
    p, g = _as_float64(pred, "pred"), _as_float64(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(
            f"pred and gt must have the same shape, got {tuple(p.shape)} and {tuple(g.shape)}"
        )
    g = g.to(p.device)
    g_len = g.norm(dim=-1)
    bad_gt = ~torch.isfinite(g_len) | (g_len == 0)
    if bool(bad_gt.any()):
        raise ValueError(
            f"gt has {int(bad_gt.sum())} of {g.shape[0]} normals with zero length or NaN; "
            "ground truth must be valid (filter those points out first)"
        )
    p_len = p.norm(dim=-1)
    valid = torch.isfinite(p_len) & (p_len > 0)
    cos = (p * g).sum(-1).abs() / (torch.where(valid, p_len, 1.0) * g_len)
    angles = torch.rad2deg(torch.arccos(cos.clamp(0.0, 1.0)))
    angles = torch.where(valid, angles, INVALID_PREDICTION_DEG)
    return angles.cpu().numpy() if isinstance(pred, np.ndarray) else angles


def angle_errors_deg_naive(pred: Any, gt: Any) -> np.ndarray:
    """Point-by-point reference of :func:`angle_errors_deg` (slow; for tests)."""
    p, g = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    out = np.empty(len(p))
    for i in range(len(p)):
        lp = float(np.sqrt(sum(v * v for v in p[i])))
        if not np.isfinite(lp) or lp == 0:
            out[i] = INVALID_PREDICTION_DEG
            continue
        lg = float(np.sqrt(sum(v * v for v in g[i])))
        c = abs(sum(a * b for a, b in zip(p[i], g[i]))) / (lp * lg)
        out[i] = np.degrees(np.arccos(min(max(c, 0.0), 1.0)))
    return out


def _angles_1d(angles: Any) -> Tensor:
    t = angles if isinstance(angles, Tensor) else torch.as_tensor(np.asarray(angles))
    if t.dim() != 1:
        raise ValueError(f"angles must be (N,), got shape {tuple(t.shape)}")
    if t.numel() == 0:
        raise ValueError("angles is empty: no evaluated points, the metric is undefined")
    return t.double()


def rmse_deg(angles: Any) -> float:
    """Root mean square angle, ``sqrt(mean(angle^2))`` (the benchmark's per-shape RMSE).

    Args:
        angles: (N,) angle errors in degrees, N > 0.

    Returns:
        The RMSE in degrees.
    """
    return float(_angles_1d(angles).square().mean().sqrt())


def pgp(angles: Any, alpha: float) -> float:
    """Percentage of good points: the share (in [0, 1]) with an angle below ``alpha``.

    Args:
        angles: (N,) angle errors in degrees, N > 0.
        alpha: threshold in degrees (strict ``<``, as in the benchmark).

    Returns:
        The share of points with ``angle < alpha``.
    """
    return float((_angles_1d(angles) < alpha).double().mean())


def shape_metrics(angles: Any) -> dict[str, float]:
    """``{"rmse", "pgp5", "pgp10"}`` of one shape's angles."""
    return {"rmse": rmse_deg(angles), "pgp5": pgp(angles, 5.0), "pgp10": pgp(angles, 10.0)}


def category_table(rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """Benchmark table from per-shape results.

    A category's value is the mean over its shapes; ``"average"`` is the mean over the
    categories present (each category counts once, whatever its number of shapes).

    Args:
        rows: per-shape dicts ``{"name", "category", "rmse", "pgp5", "pgp10"}``.

    Returns:
        ``{category: {"rmse", "pgp5", "pgp10", "num_shapes"}, ..., "average": {...}}`` with
        categories in order of first appearance and ``"average"`` last; ``num_shapes`` of
        the average is the total number of shapes.

    Raises:
        ValueError: if there are no rows, a row lacks a key, or a category is named
            ``"average"``.
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        missing = [k for k in ("name", "category", *METRIC_KEYS) if k not in row]
        if missing:
            raise ValueError(f"row {dict(row)!r} lacks the keys {missing}")
        if row["category"] == "average":
            raise ValueError(f"shape {row['name']!r}: 'average' is reserved, not a category")
        groups.setdefault(str(row["category"]), []).append(row)
    if not groups:
        raise ValueError("category_table needs at least one per-shape row")
    table: dict[str, dict[str, float]] = {}
    for cat, members in groups.items():
        table[cat] = {k: float(np.mean([float(r[k]) for r in members])) for k in METRIC_KEYS}
        table[cat]["num_shapes"] = len(members)
    table["average"] = {k: float(np.mean([table[c][k] for c in groups])) for k in METRIC_KEYS}
    table["average"]["num_shapes"] = sum(len(m) for m in groups.values())
    return table
