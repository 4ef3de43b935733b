"""Patch predictions -> per-point normals: pure functions and a streaming stitcher."""

from normalstitch.stitching.dispatch import stitch
from normalstitch.stitching.mean import stitch_mean
from normalstitch.stitching.patch_stitcher import PatchStitcher
from normalstitch.stitching.result import StitchResult
from normalstitch.stitching.select import stitch_select
from normalstitch.stitching.stitcher import STRATEGIES, Stitcher
from normalstitch.stitching.weights import distance_weights

__all__ = [
    "STRATEGIES",
    "PatchStitcher",
    "StitchResult",
    "Stitcher",
    "distance_weights",
    "stitch",
    "stitch_mean",
    "stitch_select",
]
