"""Scoring clouds: the one path of training's stitched validation and the benchmark table.

A method's normals on a cloud are a :class:`~normalstitch.predictor.Column`, whoever made
them: ``Predictor.columns`` of the baselines and of the network (``NetworkColumns``), or,
during training, :meth:`CloudAccumulator.column` of the network's per-patch predictions
gathered batch by batch (one :class:`~normalstitch.stitching.PatchStitcher` per patch set and
cloud; accumulators of several processes merge state by state, which is what the DDP
all-gather needs). :func:`score_column` scores a column the benchmark's way (per shape RMSE
/ PGP5 / PGP10 of the unoriented angle error at the evaluated points, ``normalstitch.metrics``),
:func:`score_cloud` every column of some predictors on one cloud, and :func:`summarise` makes
the category tables. Nothing here knows Lightning: ``callbacks/stitch_eval.py`` adds the
hooks, the collectives and the logging, ``normalstitch.evaluate`` the config and the files.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from normalstitch.metrics import angle_errors_deg, category_table, pgp, rmse_deg
from normalstitch.predictor import Column, Predictor
from normalstitch.stitching.patch_stitcher import PatchStitcher
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.stitching.stitcher import STRATEGIES
from normalstitch.utils.timing import synced_clock

__all__ = [
    "REQUIRED_KEYS",
    "CloudAccumulator",
    "MethodResult",
    "score",
    "score_cloud",
    "score_column",
    "summarise",
]

#: What every per-patch prediction batch holds (a module's ``validation_step`` output).
REQUIRED_KEYS = ("patch_normals", "patch_weights", "patch_idx", "shape_id", "points")


@dataclass
class MethodResult:
    """One method on one shape.

    Attributes:
        method: the method (a table column).
        shape, category: the shape's name and noise category.
        rmse, pgp5, pgp10: its scores over the scored points.
        seconds: wall time the method took on the shape.
        timed_points: how many points that time estimated.
        angles: (E,) float64 angle errors at the scored points, when kept.
        normals: (N, 3) normals of the whole cloud, when kept and computed.
        scored_idx: (E,) int64 indices of the scored points, when kept.
    """

    method: str
    shape: str
    category: str
    rmse: float
    pgp5: float
    pgp10: float
    seconds: float
    timed_points: int
    angles: np.ndarray | None = None
    normals: np.ndarray | None = None
    scored_idx: np.ndarray | None = None

    @property
    def ms_per_point(self) -> float:
        """Milliseconds per estimated point."""
        return 1000.0 * self.seconds / max(self.timed_points, 1)


def score(method: str, shape: Any, pred_eval: np.ndarray, seconds: float, timed_points: int,
          keep: bool = False, normals: np.ndarray | None = None,
          query_idx: np.ndarray | None = None) -> MethodResult:
    """Scores predicted normals against a shape's ground truth at the scored points.

    Args:
        method: method name.
        shape: a :class:`~normalstitch.data.Shape` (``name, category, normals (N, 3),
            eval_idx (E,)``).
        pred_eval: (E, 3) predictions at ``query_idx``.
        seconds: wall time the method took.
        timed_points: how many points that time estimated (the whole cloud for the network,
            the evaluation subset for the per-point baselines).
        keep: keep the per-point angles and indices (renders, the callback's last results).
        normals: (N, 3) full-cloud predictions to keep.
        query_idx: (E,) the rows ``pred_eval`` stands for; None: ``shape.eval_idx``.
    """
    idx = np.asarray(shape.eval_idx if query_idx is None else query_idx)
    angles = angle_errors_deg(pred_eval, np.asarray(shape.normals)[idx])
    angles = np.asarray(angles, dtype=np.float64)
    return MethodResult(
        method=method, shape=shape.name, category=shape.category,
        rmse=float(rmse_deg(angles)), pgp5=float(pgp(angles, 5.0)), pgp10=float(pgp(angles, 10.0)),
        seconds=seconds, timed_points=timed_points,
        angles=angles if keep else None, normals=normals if keep else None,
        scored_idx=idx if keep else None,
    )


def score_column(column: Column, shape: Any, query_idx: np.ndarray | None = None,
                 keep: bool = False) -> MethodResult:
    """:func:`score` of one :class:`~normalstitch.predictor.Column` (its name, normals at
    ``query_idx`` (default ``shape.eval_idx``), time and full-cloud normals)."""
    return score(column.name, shape, column.normals, column.seconds, column.timed_points,
                 keep=keep, normals=column.full, query_idx=query_idx)


def score_cloud(shape: Any, predictors: Iterable[Predictor],
                keep: bool = False) -> list[MethodResult]:
    """Every column of every predictor on one cloud, each scored at ``shape.eval_idx``.

    Args:
        shape: a :class:`~normalstitch.data.Shape`.
        predictors: networks (``NetworkColumns``) and baselines alike.
        keep: as in :func:`score`.

    Returns:
        One result per column, predictor by predictor.
    """
    return [score_column(column, shape, keep=keep)
            for predictor in predictors
            for column in predictor.columns(shape.points, shape.eval_idx)]


def summarise(results: Iterable[MethodResult]) -> dict[str, dict[str, dict[str, float]]]:
    """Per method (in order of first appearance), the benchmark's category table:
    ``{method: {category|"average": {metric: value}}}``
    (:func:`~normalstitch.metrics.category_table`)."""
    results = list(results)
    table: dict[str, dict[str, dict[str, float]]] = {}
    for method in dict.fromkeys(r.method for r in results):
        rows = [
            {"name": r.shape, "category": r.category, "rmse": r.rmse, "pgp5": r.pgp5,
             "pgp10": r.pgp10}
            for r in results if r.method == method
        ]
        table[method] = category_table(rows)
    return table


class CloudAccumulator:
    """The per-patch predictions of some clouds, stitched per (patch set, cloud).

    Batches may mix clouds and patch sets (several patch counts of the same clouds); each
    pair gets its own :class:`~normalstitch.stitching.PatchStitcher` (score
    ``patch_weights * w_dist``, stitching, refinement: the path of ``NormalEstimator``).

    Args:
        strategy: ``"select"`` (the paper) or ``"mean"``.
        sigma: distance-weight standard deviation, relative to the unit patch radius.

    Attributes:
        stitchers: ``{(set id, shape id): PatchStitcher}`` of the pairs seen so far.
        add_seconds: per set id, wall seconds spent in :meth:`add`.
    """

    def __init__(self, strategy: str = "select", sigma: float = 0.5) -> None:
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0, got {sigma}")
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        self.strategy, self.sigma = strategy, float(sigma)
        self.stitchers: dict[tuple[int, int], PatchStitcher] = {}
        self.add_seconds: dict[int, float] = {}

    def reset(self) -> None:
        """Forgets every prediction (a new epoch)."""
        self.stitchers, self.add_seconds = {}, {}

    def add(
        self,
        outputs: Any,
        shapes: Sequence[Any],
        device: torch.device | str = "cpu",
        set_id: torch.Tensor | None = None,
        num_sets: int | None = None,
    ) -> None:
        """Feeds one batch of per-patch predictions into the per-(set, shape) stitchers.

        Args:
            outputs: ``{"patch_normals" (B, K, 3), "patch_weights" (B, K), "patch_idx"
                (B, K), "shape_id" (B,), "points" (B, K, 3)}``; a batch may mix shapes.
            shapes: the clouds, indexed by ``shape_id`` (anything with ``points`` (N, 3)).
            device: where new stitchers keep their accumulators.
            set_id: (B,) patch-set id of every row (several patch counts); None: all set 0.
            num_sets: number of patch sets, to range-check ``set_id`` (None: unchecked).

        Raises:
            ValueError: if keys are missing, shapes disagree or a ``shape_id`` / ``set_id``
                is out of range.
        """
        if not isinstance(outputs, Mapping):
            raise ValueError(
                "the stitched evaluation needs validation_step/test_step to return a dict "
                f"with {list(REQUIRED_KEYS)}, got {type(outputs).__name__}"
            )
        missing = [k for k in REQUIRED_KEYS if k not in outputs]
        if missing:
            raise ValueError(
                f"validation_step/test_step output lacks {missing} (has {sorted(outputs)})"
            )
        normals = outputs["patch_normals"].detach()
        idx = outputs["patch_idx"].detach()
        shape_id = torch.as_tensor(outputs["shape_id"]).detach().to(idx.device).long()
        if shape_id.dim() != 1 or shape_id.shape[0] != idx.shape[0]:
            raise ValueError(
                f"shape_id must be (B,) = ({idx.shape[0]},) to match patch_idx "
                f"{tuple(idx.shape)}, got {tuple(shape_id.shape)}"
            )
        if set_id is None:
            set_id = torch.zeros_like(shape_id)
        set_id = torch.as_tensor(set_id).detach().to(idx.device).long()
        if set_id.shape != shape_id.shape:
            raise ValueError(
                f"set_id must be (B,) = ({idx.shape[0]},) like shape_id, got "
                f"{tuple(set_id.shape)}"
            )
        points, weights = outputs["points"].detach(), outputs["patch_weights"].detach()
        for s in torch.unique(set_id).tolist():
            if s < 0 or (num_sets is not None and s >= num_sets):
                raise ValueError(
                    f"set_id {s} out of range for {num_sets} patch sets; the datamodule's "
                    "eval_patch_sets(stage) must list one entry per set"
                )
            t0 = synced_clock(device)
            in_set = set_id == s
            sids = shape_id[in_set]
            # Batches are sorted by shape or mix a handful of them: one masked update per
            # shape present, each vectorised over that shape's patches.
            for sid in torch.unique(sids).tolist():
                if not 0 <= sid < len(shapes):
                    raise ValueError(f"shape_id {sid} out of range for {len(shapes)} shapes")
                rows = sids == sid
                self._stitcher((s, sid), len(shapes[sid].points), device).add(
                    idx[in_set][rows], normals[in_set][rows], weights[in_set][rows],
                    points[in_set][rows])
            self.add_seconds[s] = self.add_seconds.get(s, 0.0) + synced_clock(device) - t0

    # ------------------------------------------------------ merging (the DDP all-gather)

    def seen(self, num_sets: int, num_shapes: int,
             device: torch.device | str = "cpu") -> torch.Tensor:
        """(num_sets, num_shapes) bool: which pairs hold predictions here. OR-ed over the
        processes, it names the pairs whose :meth:`state` every process must exchange."""
        out = torch.zeros(num_sets, num_shapes, dtype=torch.bool, device=device)
        for s, sid in self.stitchers:
            out[s, sid] = True
        return out

    def state(self, key: tuple[int, int], num_points: int,
              device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
        """The accumulators of the pair ``key = (set id, shape id)`` of a cloud of
        ``num_points`` (empty ones for a pair this process never saw, so that every
        process contributes tensors of the same shapes to a collective)."""
        return self._stitcher(key, num_points, device).state()

    def merge_gathered(self, key: tuple[int, int], gathered: Mapping[str, torch.Tensor],
                       rank: int) -> None:
        """Folds the states of every process into the pair ``key``.

        Args:
            key: ``(set id, shape id)``, already present (see :meth:`state`).
            gathered: :meth:`state` of every process, stacked: ``{name: (R, ...)}``.
            rank: this process's row of ``gathered`` (its own state, merged first).
        """
        stitcher = self.stitchers[key]
        own = {k: v.clone() for k, v in stitcher.state().items()}
        stitcher.reset()
        stitcher.merge_state(own)
        for r in range(next(iter(gathered.values())).shape[0]):
            if r != rank:
                stitcher.merge_state({k: v[r] for k, v in gathered.items()})

    # ------------------------------------------------------------------------- scoring

    def column(self, key: tuple[int, int], points: np.ndarray, at: np.ndarray,
               refine: RefineOptions | None = None,
               name: str = "ours") -> tuple[Column, np.ndarray] | None:
        """The stitched (and, where complete, refined) normals of one pair as a column.

        Args:
            key: ``(set id, shape id)``.
            points: (N, 3) the cloud.
            at: (E,) int64 the points that will be scored; a patch set cut to a scored
                sample (``data.val_scored_points``) refines there only.
            refine: guided refinement settings (None: none).
            name: the column's name.

        Returns:
            None for a pair without predictions; else the column at the covered points of
            ``at`` (``timed_points`` N, ``seconds`` the stitch and refinement, ``full`` (N, 3)
            with NaN rows where uncovered) and the (N,) bool covered mask.
        """
        stitcher = self.stitchers.get(key)
        if stitcher is None:
            return None
        t0 = synced_clock(stitcher.device)
        normals, covered, _ = stitcher.normals(np.asarray(points), refine, at=at)
        seconds = synced_clock(stitcher.device) - t0
        return Column(name, normals[at[covered[at]]], seconds, len(points), full=normals), covered

    def score(self, shapes: Sequence[Any], set_id: int = 0,
              refine: RefineOptions | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Stitches what was accumulated for one patch set and scores each seen shape on
        its covered evaluation points (:func:`score_column`).

        Args:
            shapes: the clouds (``name, category, points, normals, eval_idx``).
            set_id: which patch set (0 without several patch counts).
            refine: guided refinement settings (None: none).

        Returns:
            ``rows`` (one dict per scored shape: name, category, rmse, pgp5, pgp10, plus
            ``normals`` (N, 3), ``covered`` (N,), ``eval_idx`` (E',) the scored points,
            ``angles`` (E',) numpy arrays) and coverage counts ``{"uncovered",
            "eval_total", "eval_covered", "unseen", "stitch_s"}`` (``stitch_s``: seconds
            spent stitching and refining here).
        """
        rows: list[dict[str, Any]] = []
        cov = {"uncovered": 0, "eval_total": 0, "eval_covered": 0, "unseen": [],
               "stitch_s": 0.0}  # fmt: skip
        for sid, shape in enumerate(shapes):
            eval_idx = np.asarray(shape.eval_idx).astype(np.int64)
            cov["eval_total"] += eval_idx.size
            stitched = self.column((set_id, sid), shape.points, eval_idx, refine)
            if stitched is None:
                cov["unseen"].append(shape.name)
                cov["uncovered"] += len(shape.points)
                continue
            column, covered = stitched
            cov["stitch_s"] += column.seconds
            cov["uncovered"] += int((~covered).sum())
            used = eval_idx[covered[eval_idx]]
            cov["eval_covered"] += used.size
            if used.size == 0:
                cov["unseen"].append(shape.name)
                continue
            r = score_column(column, shape, query_idx=used, keep=True)
            rows.append({"name": r.shape, "category": r.category, "rmse": r.rmse,
                         "pgp5": r.pgp5, "pgp10": r.pgp10, "normals": r.normals,
                         "covered": covered, "eval_idx": r.scored_idx, "angles": r.angles})
        return rows, cov

    def _stitcher(self, key: tuple[int, int], num_points: int,
                  device: torch.device | str) -> PatchStitcher:
        stitcher = self.stitchers.get(key)
        if stitcher is None:
            stitcher = PatchStitcher(num_points, [self.strategy], sigma=self.sigma,
                                     device=device)
            self.stitchers[key] = stitcher
        return stitcher
