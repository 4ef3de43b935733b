"""The one predictor signature that the network and the classical baselines share.

A predictor has ``columns(points, query_idx) -> list[Column]``: one :class:`Column` per
method it computes from one look at the cloud. A baseline gives one (its ``.name``); the
network gives one per stitching/refinement variant from a single network pass
(:class:`NetworkColumns`, below). :mod:`normalstitch.stitching.evaluation` scores every
column the same way, whichever kind made it, for ``evaluate`` and the training callback.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:  # annotations only: normalstitch.inference imports this module
    from normalstitch.inference.estimator import NormalEstimator
    from normalstitch.stitching.refine_options import RefineOptions


@dataclass
class Column:
    """One method's normals on one cloud.

    Attributes:
        name: the method (a table column).
        normals: (Q, 3) float32 unit normals at the query points.
        seconds: wall time the method took for this cloud.
        timed_points: how many points that time estimated (the whole cloud for the
            network, which cannot estimate a subset alone; the queries for the per-point
            baselines), so that ms per point compares like with like.
        full: (N, 3) normals of every point when the method computed them anyway (the
            network), else None.
    """

    name: str
    normals: np.ndarray
    seconds: float
    timed_points: int
    full: np.ndarray | None = None


class Predictor(Protocol):
    """Anything that turns a cloud into table columns."""

    def columns(self, points: np.ndarray, query_idx: np.ndarray) -> list[Column]:
        """Columns for ``points`` (N, 3) at ``query_idx`` (Q,) int64."""
        ...


class NetworkColumns:
    """The network as a :class:`~normalstitch.predictor.Predictor`: one column per
    stitching/refinement variant, all from one network pass per cloud.

    Args:
        estimator: the loaded network and its settings.
        variants: ``{column name: (strategy, RefineOptions)}``.
    """

    def __init__(self, estimator: NormalEstimator,
                 variants: dict[str, tuple[str, RefineOptions]]) -> None:
        self.estimator = estimator
        self.variants = dict(variants)

    def columns(self, points: np.ndarray, query_idx: np.ndarray) -> list[Column]:
        """Every variant's normals at ``query_idx``; each column's time is the shared
        stages (patches, network) plus its own stitching and refinement, over all N points
        (the patch set needs the whole cloud)."""
        out = []
        for name, (normals, report) in self.estimator.predict_variants(
            points, self.variants
        ).items():
            out.append(Column(name, normals[query_idx], sum(report.seconds.values()),
                              int(len(points)), full=normals))
        return out
