"""Thin Lightning adapters around stitching/ and metrics/."""

from normalstitch.callbacks.checkpoint import ModelCheckpoint
from normalstitch.callbacks.stitch_eval import StitchEvalCallback

__all__ = ["ModelCheckpoint", "StitchEvalCallback"]
