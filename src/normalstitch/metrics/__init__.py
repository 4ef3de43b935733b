"""Angle error, RMSE and PGP: pure functions (angles.py) and torchmetrics classes."""

from normalstitch.metrics.angles import (
    INVALID_PREDICTION_DEG,
    METRIC_KEYS,
    angle_errors_deg,
    category_table,
    pgp,
    rmse_deg,
    shape_metrics,
)
from normalstitch.metrics.classes import PGP, UnorientedRMSE

__all__ = [
    "INVALID_PREDICTION_DEG",
    "METRIC_KEYS",
    "PGP",
    "UnorientedRMSE",
    "angle_errors_deg",
    "category_table",
    "pgp",
    "rmse_deg",
    "shape_metrics",
]
