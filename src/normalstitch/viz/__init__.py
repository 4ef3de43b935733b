"""Figures like the paper's: angle-error heat maps, expert weights, error histograms."""

from normalstitch.viz.renders import (
    render_angle_error,
    render_category_bars,
    render_error_histogram,
    render_expert_weights,
    subsample,
)

__all__ = [
    "render_angle_error",
    "render_category_bars",
    "render_error_histogram",
    "render_expert_weights",
    "subsample",
]
