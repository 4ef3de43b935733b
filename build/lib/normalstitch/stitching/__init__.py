"""Patch predictions -> per-point normals: pure functions and a streaming stitcher."""

from normalstitch.stitching.dispatch import stitch
from normalstitch.stitching.mean import stitch_mean, stitch_mean_naive
from normalstitch.stitching.patch_stitcher import PatchStitcher
from normalstitch.stitching.result import StitchResult
from normalstitch.stitching.select import stitch_select, stitch_select_naive
from normalstitch.stitching.stitcher import STRATEGIES, Stitcher
from normalstitch.stitching.weights import distance_weights, distance_weights_naive

__all__ = [
    "STRATEGIES",
    "PatchStitcher",
    "StitchResult",
    "Stitcher",
    "distance_weights",
    "distance_weights_naive",
    "stitch",
    "stitch_mean",
    "stitch_mean_naive",
    "stitch_select",
    "stitch_select_naive",
]
