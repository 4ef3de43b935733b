"""Stitched per-shape evaluation during validation/test: a thin adapter over stitching/ + metrics/."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.utilities import rank_zero_warn
from typing_extensions import override

from normalstitch.metrics import METRIC_KEYS, angle_errors_deg, category_table, shape_metrics
from normalstitch.stitching import STRATEGIES, Stitcher, distance_weights

log = logging.getLogger(__name__)

REQUIRED_KEYS = ("patch_normals", "patch_weights", "patch_idx", "shape_id", "points")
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
    :class:`~normalstitch.stitching.Stitcher` (score = ``patch_weights * w_dist``). At epoch
    end, RMSE / PGP5 / PGP10 are computed on the shape's ``eval_idx`` points and logged per
    category (``val/rmse/<category>``, ...), as the mean over categories (``val/rmse_avg``,
    ``val/pgp5_avg``, ``val/pgp10_avg``; the benchmark's "Average"), per shape
    (``val/rmse/shape/<name>``) and as the number of uncovered points (``val/uncovered``);
    ``test/`` for the test loop. When only part of the patches was seen (``fast_dev_run``,
    ``limit_val_batches``, the sanity check), the covered evaluation points are scored and
    a warning says so. Under DDP the per-process accumulators are all-gathered and merged,
    so every process logs the metrics of the whole patch set.

    Attributes:
        last_results: per shape name, of the last finished (non-sanity) epoch:
            ``{"normals" (N, 3), "covered" (N,), "eval_idx" (E',) the evaluated points,
            "angles" (E',), "category", "rmse", "pgp5", "pgp10"}`` (numpy arrays).
        last_table: the :func:`~normalstitch.metrics.category_table` of that epoch.

    Args:
        sigma: distance-weight standard deviation, relative to the unit patch radius.
        strategy: ``"select"`` (the paper) or ``"mean"``.
        log_per_shape: also log ``<stage>/rmse/shape/<name>``.
    """

    def __init__(
        self, sigma: float = 0.5, strategy: str = "select", log_per_shape: bool = True
    ) -> None:
        super().__init__()
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0, got {sigma}")
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        self.sigma = float(sigma)
        self.strategy = strategy
        self.log_per_shape = log_per_shape
        self._stitchers: dict[int, Stitcher] = {}
        self.last_results: dict[str, dict[str, Any]] = {}
        self.last_table: dict[str, dict[str, float]] = {}

    # ----------------------------------------------------------------------------- hooks

    @override
    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._stitchers = {}

    @override
    def on_test_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._stitchers = {}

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
        self.accumulate(outputs, self._shapes(trainer, "val"), pl_module.device)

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
        self.accumulate(outputs, self._shapes(trainer, "test"), pl_module.device)

    @override
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._finish(trainer, pl_module, "val")

    @override
    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._finish(trainer, pl_module, "test")

    # ------------------------------------------------------------------------- the work

    def accumulate(
        self, outputs: Any, shapes: Sequence[Any], device: torch.device | str = "cpu"
    ) -> None:
        """Feeds one batch of step outputs into the per-shape stitchers.

        Args:
            outputs: ``{"patch_normals" (B, K, 3), "patch_weights" (B, K), "patch_idx"
                (B, K), "shape_id" (B,), "points" (B, K, 3)}``; a batch may mix shapes.
            shapes: the stage's shapes, indexed by ``shape_id``.
            device: where new stitchers keep their accumulators.

        Raises:
            ValueError: if keys are missing, shapes disagree or a ``shape_id`` is out of range.
        """
        if not isinstance(outputs, Mapping):
            raise ValueError(
                "StitchEvalCallback needs validation_step/test_step to return a dict with "
                f"{list(REQUIRED_KEYS)}, got {type(outputs).__name__}"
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
        scores = outputs["patch_weights"].detach().float() * distance_weights(
            outputs["points"].detach(), self.sigma
        )
        # Batches are sorted by shape or mix a handful of them: one masked update per shape
        # present, each vectorised over that shape's patches.
        for sid in torch.unique(shape_id).tolist():
            if not 0 <= sid < len(shapes):
                raise ValueError(f"shape_id {sid} out of range for {len(shapes)} shapes")
            rows = shape_id == sid
            stitcher = self._stitchers.get(sid)
            if stitcher is None:
                stitcher = Stitcher(len(shapes[sid].points), self.strategy, device=device)
                self._stitchers[sid] = stitcher
            stitcher.update(idx[rows], normals[rows], scores[rows])

    def evaluate(self, shapes: Sequence[Any]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Stitches what was accumulated and scores each seen shape on its covered eval points.

        Args:
            shapes: the stage's shapes (``name, category, points, normals, eval_idx``).

        Returns:
            ``rows`` (one dict per scored shape: name, category, rmse, pgp5, pgp10, plus
            ``normals``, ``covered``, ``eval_idx``, ``angles`` numpy arrays) and coverage
            counts ``{"uncovered", "eval_total", "eval_covered", "unseen"}``.
        """
        rows: list[dict[str, Any]] = []
        cov = {"uncovered": 0, "eval_total": 0, "eval_covered": 0, "unseen": []}
        for sid, shape in enumerate(shapes):
            eval_idx = torch.as_tensor(np.asarray(shape.eval_idx), dtype=torch.int64)
            cov["eval_total"] += eval_idx.numel()
            if sid not in self._stitchers:
                cov["unseen"].append(shape.name)
                cov["uncovered"] += len(shape.points)
                continue
            result = self._stitchers[sid].result()
            normals, covered = result.normals.cpu(), result.covered.cpu()
            cov["uncovered"] += result.num_uncovered
            used = eval_idx[covered[eval_idx]]
            cov["eval_covered"] += used.numel()
            if used.numel() == 0:
                cov["unseen"].append(shape.name)
                continue
            gt = torch.as_tensor(np.asarray(shape.normals))[used]
            angles = angle_errors_deg(normals[used], gt)
            rows.append(
                {
                    "name": shape.name,
                    "category": shape.category,
                    **shape_metrics(angles),
                    "normals": normals.numpy(),
                    "covered": covered.numpy(),
                    "eval_idx": used.numpy(),
                    "angles": angles.cpu().numpy(),
                }
            )
        return rows, cov

    def _shapes(self, trainer: L.Trainer, stage: str) -> Sequence[Any]:
        dm = getattr(trainer, "datamodule", None)
        shapes = getattr(dm, _SHAPE_ATTR[stage], None)
        if shapes is None:
            raise ValueError(
                f"StitchEvalCallback needs trainer.datamodule.{_SHAPE_ATTR[stage]} (a list of "
                "Shape); pass a datamodule that provides it"
            )
        return shapes

    def _gather(self, trainer: L.Trainer, pl_module: L.LightningModule, shapes: Sequence) -> None:
        """Merges every process's stitchers into each process's (DDP); a no-op on one."""
        if trainer.world_size <= 1:
            return
        seen = torch.zeros(len(shapes), dtype=torch.bool, device=pl_module.device)
        seen[list(self._stitchers)] = True
        seen = trainer.strategy.all_gather(seen).reshape(-1, len(shapes)).any(0)
        rank = trainer.global_rank
        for sid in torch.nonzero(seen).flatten().tolist():
            stitcher = self._stitchers.get(sid) or Stitcher(
                len(shapes[sid].points), self.strategy, device=pl_module.device
            )
            self._stitchers[sid] = stitcher
            gathered = {k: trainer.strategy.all_gather(v) for k, v in stitcher.state().items()}
            own = {k: v.clone() for k, v in stitcher.state().items()}
            stitcher.reset()
            stitcher.merge_state(own)
            for r in range(trainer.world_size):
                if r != rank:
                    stitcher.merge_state({k: v[r] for k, v in gathered.items()})

    def _finish(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        shapes = self._shapes(trainer, stage)
        self._gather(trainer, pl_module, shapes)
        rows, cov = self.evaluate(shapes)
        self._stitchers = {}
        sanity = trainer.sanity_checking
        if not rows:
            msg = f"{stage}: no evaluation point was covered by a patch; nothing to log"
            _notify(msg, quiet=sanity)
            return
        if cov["eval_covered"] < cov["eval_total"]:
            msg = (
                f"{stage}: partial coverage, only the covered {cov['eval_covered']} of "
                f"{cov['eval_total']} evaluation points were scored ({cov['uncovered']} points "
                f"uncovered; unseen shapes: {cov['unseen'] or 'none'}). Expected under "
                "fast_dev_run / limit_*_batches / the sanity check; otherwise the patch sets "
                "do not cover the clouds."
            )
            _notify(msg, quiet=sanity)
        elif cov["uncovered"]:
            rank_zero_warn(f"{stage}: {cov['uncovered']} points (none evaluated) were not covered")
        table = category_table(rows)
        metrics: dict[str, float] = {f"{stage}/uncovered": float(cov["uncovered"])}
        for cat, values in table.items():
            for key in METRIC_KEYS:
                name = f"{stage}/{key}_avg" if cat == "average" else f"{stage}/{key}/{cat}"
                metrics[name] = values[key]
        if self.log_per_shape:
            metrics.update({f"{stage}/rmse/shape/{r['name']}": r["rmse"] for r in rows})
        for name, value in metrics.items():
            # Every process holds the merged result, so the mean over processes is exact.
            pl_module.log(name, value, sync_dist=True)
        if not sanity:
            self.last_table = table
            self.last_results = {
                r["name"]: {k: v for k, v in r.items() if k != "name"} for r in rows
            }
