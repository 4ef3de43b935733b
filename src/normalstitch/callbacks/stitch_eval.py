"""Stitched per-shape evaluation during validation/test, as a Lightning callback.

The work (accumulating the step outputs per patch set and cloud, stitching, refining,
scoring the network and the baselines) is :mod:`normalstitch.stitching.evaluation`, the path
``normalstitch.evaluate`` scores its tables with; this module adds what needs Lightning: the
hooks that feed it, the network's timing, the DDP all-gather of the accumulators, the
datamodule's patch sets and shapes, and the logged keys.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.utilities import rank_zero_warn
from typing_extensions import override

from normalstitch.baselines import baselines_from_names
from normalstitch.metrics import METRIC_KEYS, category_table
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.evaluation import CloudAccumulator, score_cloud, summarise
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.timing import synced_clock

log = logging.getLogger(__name__)

_SHAPE_ATTR = {"val": "val_shapes", "test": "test_shapes"}


def _notify(msg: str, quiet: bool) -> None:
    """Warns, or only logs during the sanity check (where partial coverage is the norm)."""
    if quiet:
        log.info(msg)
    else:
        rank_zero_warn(msg)


class StitchEvalCallback(L.Callback):
    """Stitches every evaluation patch into per-point normals and logs benchmark metrics.

    Per shape, the module's ``validation_step``/``test_step`` outputs feed one
    :class:`~normalstitch.stitching.PatchStitcher` of a
    :class:`~normalstitch.stitching.evaluation.CloudAccumulator` (score = ``patch_weights *
    w_dist``, stitching, refinement: the same path as ``NormalEstimator``). At epoch
    end, RMSE / PGP5 / PGP10 are computed on the shape's ``eval_idx`` points and logged per
    category (``val/rmse/<category>``, ...), as the mean over categories (``val/rmse_avg``,
    ``val/pgp5_avg``, ``val/pgp10_avg``; the benchmark's "Average"), per shape
    (``val/rmse/shape/<name>``) and as the number of uncovered points (``val/uncovered``);
    ``test/`` for the test loop. Also logged: ``val/ms_per_point``, the wall time of building
    the patch sets (FPS + kNN, ``InferencePatches.build_seconds``), the network (between
    ``on_validation_batch_start`` and ``on_validation_batch_end``) and stitching, in ms per
    point of the clouds (the paper's time row), ``val/patch_ms_per_point`` (the patch-set
    share of it), and, where the datamodule exposes its patch sets, ``val/overlap`` (mean
    ``r = M K / N`` over the shapes) and ``val/num_patches`` (mean ``M``).

    Several patch counts: when the datamodule's ``eval_patch_sets(stage)`` holds several
    counts (``data.val_num_patches``) and its batches carry ``set_id``
    (B,), each count is stitched separately and every key above is also logged with the
    suffix ``@M<count>`` (``val/rmse_avg@M1152``); the first count's values are logged
    without the suffix too, so ``val/rmse_avg`` stays the checkpoint monitor. A batch mixing
    sets charges each set its share of the batch's network time, by rows.

    When only part of the patches was seen (``fast_dev_run``, ``limit_val_batches``, the
    sanity check), the covered evaluation points are scored and a warning says so. Under
    DDP the per-process accumulators are all-gathered and merged, so every process logs the
    metrics of the whole patch set; times are those of the slowest process.

    Attributes:
        last_results: per shape name, of the last finished (non-sanity) epoch and the first
            patch count: ``{"normals" (N, 3), "covered" (N,), "eval_idx" (E',) the evaluated
            points, "angles" (E',), "category", "rmse", "pgp5", "pgp10"}`` (numpy arrays).
        last_table: the :func:`~normalstitch.metrics.category_table` of that epoch.
        last_results_by_count: ``{count: last_results of that count}`` with several patch
            counts; empty otherwise.
        last_table_by_count: likewise for ``last_table``.

    Args:
        sigma: distance-weight standard deviation, relative to the unit patch radius.
        strategy: ``"select"`` (the paper) or ``"mean"``.
        log_per_shape: also log ``<stage>/rmse/shape/<name>``.
        refine: guided refinement after stitching (a mode name, a mapping of
            :class:`~normalstitch.stitching.refine.RefineOptions` fields, or None for none),
            applied to shapes whose every point was stitched (partial runs score the raw
            stitch); ``conf/stitch/`` passes the same settings the checkpoint ships with.
        baselines: names of classical baselines (``pca_medium``, ``jet_small``, ``jet_k18``:
            :func:`~normalstitch.baselines.baselines_from_names`) scored through their
            ``columns`` on the same shapes and points, logged as ``<stage>/baseline/<name>/rmse/<cat>``
            and ``.../rmse_avg`` (computed once; the report's PCA/Jet columns). A baseline
            with more neighbours than the smallest cloud has points is left out, with a
            warning.
    """

    def __init__(
        self, sigma: float = 0.5, strategy: str = "select", log_per_shape: bool = True,
        refine: str | Mapping[str, Any] | RefineOptions | None = None,
        baselines: Sequence[str] = (),
    ) -> None:
        super().__init__()
        # keyed by (set id, shape id); set id 0 when batches carry no set_id
        self._accumulator = CloudAccumulator(strategy, sigma)  # checks both
        self.sigma, self.strategy = self._accumulator.sigma, strategy
        self.log_per_shape = log_per_shape
        self.refine = RefineOptions.from_config(refine)
        self.baselines = baselines_from_names(baselines)  # bad names fail now
        # the baselines' metrics per (stage, shape names): computed once, logged every epoch
        self._baseline_cache: dict[tuple[str, tuple[str, ...]], dict[str, float]] = {}
        self._net_s: dict[int, float] = {}
        self._batch_t0: float | None = None
        self.last_results: dict[str, dict[str, Any]] = {}
        self.last_table: dict[str, dict[str, float]] = {}
        self.last_results_by_count: dict[int, dict[str, dict[str, Any]]] = {}
        self.last_table_by_count: dict[int, dict[str, dict[str, float]]] = {}

    # ----------------------------------------------------------------------------- hooks

    def _reset(self) -> None:
        self._accumulator.reset()
        self._net_s, self._batch_t0 = {}, None

    @override
    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._reset()

    @override
    def on_test_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._reset()

    @override
    def on_validation_batch_start(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self._batch_t0 = synced_clock(pl_module.device)

    @override
    def on_test_batch_start(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self._batch_t0 = synced_clock(pl_module.device)

    @override
    def on_validation_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self._batch_end(trainer, pl_module, outputs, batch, "val")

    @override
    def on_test_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self._batch_end(trainer, pl_module, outputs, batch, "test")

    @override
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._finish(trainer, pl_module, "val")

    @override
    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._finish(trainer, pl_module, "test")

    # ------------------------------------------------------------------------- the work

    def _batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
        stage: str,
    ) -> None:
        set_id = batch.get("set_id") if isinstance(batch, Mapping) else None
        if self._batch_t0 is not None:
            elapsed = synced_clock(pl_module.device) - self._batch_t0
            self._batch_t0 = None
            if set_id is None:
                self._net_s[0] = self._net_s.get(0, 0.0) + elapsed
            else:
                # the network ran once over the mixed batch; its cost is linear in the rows
                ids, rows = torch.unique(torch.as_tensor(set_id).cpu(), return_counts=True)
                for s, r in zip(ids.tolist(), (rows / rows.sum()).tolist()):
                    self._net_s[s] = self._net_s.get(s, 0.0) + elapsed * r
        num_sets = len(self._labels(trainer, stage))
        self.accumulate(outputs, self._shapes(trainer, stage), pl_module.device, set_id,
                        num_sets)

    @property
    def accumulate(self):
        """Feeds one batch of step outputs into the per-(set, shape) stitchers: the
        accumulator's :meth:`CloudAccumulator.add
        <normalstitch.stitching.evaluation.CloudAccumulator.add>` (its arguments, the keys
        and shapes of ``outputs``, the errors)."""
        return self._accumulator.add

    def evaluate(
        self, shapes: Sequence[Any], set_id: int = 0
    ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Stitches what was accumulated for one patch set and scores each seen shape
        (:meth:`CloudAccumulator.score <normalstitch.stitching.evaluation.CloudAccumulator.score>`
        with this callback's refinement: the rows and coverage counts it returns)."""
        return self._accumulator.score(shapes, set_id, self.refine)

    @property
    def _stitchers(self) -> dict[tuple[int, int], PatchStitcher]:
        """The accumulator's stitchers, keyed (set id, shape id): what a new epoch empties."""
        return self._accumulator.stitchers

    def _shapes(self, trainer: L.Trainer, stage: str) -> Sequence[Any]:
        dm = getattr(trainer, "datamodule", None)
        shapes = getattr(dm, _SHAPE_ATTR[stage], None)
        if shapes is None:
            raise ValueError(
                f"StitchEvalCallback needs trainer.datamodule.{_SHAPE_ATTR[stage]} (a list of "
                "Shape); pass a datamodule that provides it"
            )
        return shapes

    @staticmethod
    def _sets_by_count(trainer: L.Trainer, stage: str) -> dict[int | None, Sequence[Any]]:
        """The datamodule's patch sets by count (``PatchDataModule.eval_patch_sets``); empty
        for a datamodule without that method (then no overlap / patch counts are logged)."""
        accessor = getattr(getattr(trainer, "datamodule", None), "eval_patch_sets", None)
        return accessor(stage) if accessor is not None else {}

    @classmethod
    def _labels(cls, trainer: L.Trainer, stage: str) -> list[int | None]:
        """Patch count of every set id, ``[None]`` for the single unlabelled set."""
        labels = [label for label in cls._sets_by_count(trainer, stage) if label is not None]
        return [int(m) for m in labels] or [None]

    @classmethod
    def _patch_sets(cls, trainer: L.Trainer, stage: str, label: int | None) -> Sequence[Any] | None:
        """The stage's patch sets of one count (``InferencePatches``), if the datamodule has them."""
        return cls._sets_by_count(trainer, stage).get(label) or None

    def _gather(
        self, trainer: L.Trainer, pl_module: L.LightningModule, shapes: Sequence, num_sets: int
    ) -> None:
        """Merges every process's stitchers into each process's (DDP); a no-op on one."""
        if trainer.world_size <= 1:
            return
        acc, device = self._accumulator, pl_module.device
        seen = acc.seen(num_sets, len(shapes), device)
        seen = trainer.strategy.all_gather(seen).reshape(-1, num_sets, len(shapes)).any(0)
        # row-major order, identical on every process, so the collectives pair up
        for s, sid in torch.nonzero(seen).tolist():
            state = acc.state((s, sid), len(shapes[sid].points), device)
            gathered = {k: trainer.strategy.all_gather(v) for k, v in state.items()}
            acc.merge_gathered((s, sid), gathered, trainer.global_rank)

    def _wall_times(
        self, trainer: L.Trainer, pl_module: L.LightningModule, seconds: list[float]
    ) -> list[float]:
        """Per-set wall times; under DDP those of the slowest process, the same on every one."""
        if trainer.world_size <= 1:
            return seconds
        t = torch.tensor(seconds, dtype=torch.float32, device=pl_module.device)
        return trainer.strategy.all_gather(t).reshape(-1, len(seconds)).amax(0).tolist()

    def _finish(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        shapes = self._shapes(trainer, stage)
        labels = self._labels(trainer, stage)
        self._gather(trainer, pl_module, shapes, len(labels))
        results = [self.evaluate(shapes, s) for s in range(len(labels))]
        seconds = [
            self._net_s.get(s, 0.0) + self._accumulator.add_seconds.get(s, 0.0)
            + cov["stitch_s"]
            for s, (_, cov) in enumerate(results)
        ]
        seconds = self._wall_times(trainer, pl_module, seconds)
        self._reset()
        num_points = sum(len(shape.points) for shape in shapes)
        sanity = trainer.sanity_checking
        metrics: dict[str, float] = {}
        tables: dict[int | None, dict] = {}
        per_shape: dict[int | None, dict] = {}
        for s, (label, (rows, cov)) in enumerate(zip(labels, results)):
            where = stage if label is None else f"{stage} (M={label})"
            set_metrics = self._set_metrics(rows, cov, where, stage, sanity,
                                            cut=self._cut_to_scored_points(trainer, stage))
            if set_metrics is None:
                continue
            sets = self._patch_sets(trainer, stage, label)
            if sets:
                set_metrics[f"{stage}/overlap"] = float(np.mean([ps.overlap for ps in sets]))
                set_metrics[f"{stage}/num_patches"] = float(
                    np.mean([ps.num_patches for ps in sets])
                )
            # end to end, as the paper's time row: building the patch sets (FPS + kNN, done
            # once in the datamodule's setup) + network + stitching
            build_s = float(sum(ps.build_seconds for ps in sets)) if sets else 0.0
            set_metrics[f"{stage}/ms_per_point"] = 1e3 * (seconds[s] + build_s) / max(num_points, 1)
            set_metrics[f"{stage}/patch_ms_per_point"] = 1e3 * build_s / max(num_points, 1)
            if s == 0:
                metrics.update(set_metrics)
            if label is not None:
                metrics.update({f"{k}@M{label}": v for k, v in set_metrics.items()})
            tables[label] = category_table(rows)
            per_shape[label] = {
                r["name"]: {k: v for k, v in r.items() if k != "name"} for r in rows
            }
        if self.baselines and not sanity:
            metrics.update(self._baseline_metrics(stage, shapes))
        for name, value in metrics.items():
            # Every process holds the merged result, so the mean over processes is exact.
            pl_module.log(name, value, sync_dist=True)
        if not sanity and tables:
            first = labels[0]
            self.last_table = tables.get(first, {})
            self.last_results = per_shape.get(first, {})
            self.last_table_by_count = {m: t for m, t in tables.items() if m is not None}
            self.last_results_by_count = {m: r for m, r in per_shape.items() if m is not None}

    def _baseline_metrics(self, stage: str, shapes: Sequence[Any]) -> dict[str, float]:
        """``<stage>/baseline/<name>/rmse/<category>`` and ``.../rmse_avg`` of every
        configured baseline on the same shapes and evaluation points as the network (the
        PCA/Jet columns of the paper's tables); computed on the first epoch, then reused."""
        key = (stage, tuple(s.name for s in shapes))
        if key not in self._baseline_cache:
            out: dict[str, float] = {}
            smallest = min(len(s.points) for s in shapes)
            too_big = [b.name for b in self.baselines if b.k > smallest]
            if too_big:  # e.g. jet_large (450 neighbours) on the tiny test clouds
                rank_zero_warn(f"{stage}: baselines {too_big} need more neighbours than the "
                               f"smallest cloud has ({smallest} points); left out")
            fitting = [b for b in self.baselines if b.k <= smallest]
            # through Predictor.columns, as normalstitch.evaluate scores them
            results = [r for shape in shapes for r in score_cloud(shape, fitting)]
            for method, table in summarise(results).items():
                for cat, values in table.items():
                    name = ("rmse_avg" if cat == "average" else f"rmse/{cat}")
                    out[f"{stage}/baseline/{method}/{name}"] = float(values["rmse"])
            self._baseline_cache[key] = out
        return dict(self._baseline_cache[key])

    @staticmethod
    def _cut_to_scored_points(trainer: L.Trainer, stage: str) -> bool:
        """Whether the stage's patch sets were cut to a scored sample of points
        (``data.val_scored_points``), where most points are uncovered by design."""
        dm = getattr(trainer, "datamodule", None)
        return stage == "val" and getattr(dm, "val_scored_points", None) is not None

    def _set_metrics(
        self, rows: list[dict[str, Any]], cov: dict[str, Any], where: str, stage: str,
        sanity: bool, cut: bool = False,
    ) -> dict[str, float] | None:
        """Unsuffixed metrics of one patch set; None (after a notice) when nothing was scored.
        ``cut``: the patch sets reach only the scored points (no warning for the rest)."""
        if not rows:
            _notify(f"{where}: no evaluation point was covered by a patch; nothing to log",
                    quiet=sanity)  # fmt: skip
            return None
        if cov["eval_covered"] < cov["eval_total"]:
            msg = (
                f"{where}: partial coverage, only the covered {cov['eval_covered']} of "
                f"{cov['eval_total']} evaluation points were scored ({cov['uncovered']} points "
                f"uncovered; unseen shapes: {cov['unseen'] or 'none'}). Expected under "
                "fast_dev_run / limit_*_batches / the sanity check; otherwise the patch sets "
                "do not cover the clouds."
            )
            _notify(msg, quiet=sanity)
        elif cov["uncovered"] and not cut:
            rank_zero_warn(f"{where}: {cov['uncovered']} points (none evaluated) were not covered")
        metrics: dict[str, float] = {f"{stage}/uncovered": float(cov["uncovered"])}
        for cat, values in category_table(rows).items():
            for key in METRIC_KEYS:
                name = f"{stage}/{key}_avg" if cat == "average" else f"{stage}/{key}/{cat}"
                metrics[name] = values[key]
        if self.log_per_shape:
            metrics.update({f"{stage}/rmse/shape/{r['name']}": r["rmse"] for r in rows})
        return metrics
