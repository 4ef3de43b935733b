"""One-shot stitching by strategy name."""

from __future__ import annotations

from typing import Any

from normalstitch.stitching.mean import stitch_mean
from normalstitch.stitching.result import StitchResult
from normalstitch.stitching.select import stitch_select
from normalstitch.stitching.stitcher import STRATEGIES


def stitch(
    patch_idx: Any, normals: Any, scores: Any, num_points: int, strategy: str = "select"
) -> StitchResult:
    """One-shot stitching with the named strategy (``"select"`` or ``"mean"``).

    Args:
        patch_idx: (M, K) int64 indices into the cloud.
        normals: (M, K, 3) predicted normals.
        scores: (M, K) candidate scores.
        num_points: size ``N`` of the cloud.
        strategy: one of :data:`STRATEGIES`.

    Returns:
        The :class:`StitchResult`.
    """
    if strategy == "select":
        return stitch_select(patch_idx, normals, scores, num_points)
    if strategy == "mean":
        return stitch_mean(patch_idx, normals, scores, num_points)
    raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
