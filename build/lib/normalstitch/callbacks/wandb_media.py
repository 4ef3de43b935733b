"""Dashboards for Weights & Biases: the stitched per-category table and angle-error renders.

Reads what ``StitchEvalCallback`` keeps after each validation (``last_results``: shape name ->
``{"normals", "angles", "category", "rmse", "pgp5", "pgp10"}``) and the validation shapes of
the datamodule (for the point coordinates of each shape's evaluation subset). Without a
``WandbLogger`` on the trainer it does nothing, so it can stay in any callback list.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.loggers import WandbLogger
from typing_extensions import override

from normalstitch.metrics import category_table
from normalstitch.viz import render_angle_error

CATEGORY_ORDER = ("none", "low", "med", "high", "gradient", "stripes")


def find_wandb_logger(trainer: L.Trainer) -> WandbLogger | None:
    """The trainer's first ``WandbLogger``, or ``None``."""
    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger):
            return logger
    return None


def find_results(trainer: L.Trainer) -> Mapping[str, Mapping[str, Any]] | None:
    """``last_results`` of the trainer's stitching callback (``None`` if there is none yet)."""
    for callback in trainer.callbacks:
        results = getattr(callback, "last_results", None)
        if isinstance(results, Mapping) and results:
            return results
    return None


def category_rows(results: Mapping[str, Mapping[str, Any]]) -> list[list[Any]]:
    """Rows ``[category, num_shapes, rmse, pgp5, pgp10]``, paper order, ``average`` last."""
    table = category_table(
        {"name": name, **{k: r[k] for k in ("category", "rmse", "pgp5", "pgp10")}}
        for name, r in results.items()
    )
    order = [c for c in CATEGORY_ORDER if c in table]
    order += [c for c in table if c not in order and c != "average"] + ["average"]
    return [
        [c, int(table[c]["num_shapes"]), table[c]["rmse"], table[c]["pgp5"], table[c]["pgp10"]]
        for c in order
    ]


class WandbMediaCallback(L.Callback):
    """Logs a per-category ``wandb.Table`` and angle-error images after validation.

    Args:
        every_n_epochs: log after every n-th validation epoch (renders cost about a
            second per shape).
        max_points: subsample each rendered shape to at most this many points.
        max_shapes: render at most this many shapes per epoch (the first of each category
            first, so every category is seen); the table always has all shapes.
        max_angle: top of the colour map in degrees (the paper's figures use 90).
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        max_points: int = 20_000,
        max_shapes: int = 6,
        max_angle: float = 90.0,
    ) -> None:
        super().__init__()
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        self.every_n_epochs = every_n_epochs
        self.max_points = max_points
        self.max_shapes = max_shapes
        self.max_angle = max_angle

    def _due(self, trainer: L.Trainer) -> bool:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return False
        # fast_dev_run and the last epoch always log, so short runs still show something.
        last = trainer.max_epochs is not None and trainer.current_epoch + 1 >= trainer.max_epochs
        return (
            bool(trainer.fast_dev_run)
            or last
            or ((trainer.current_epoch + 1) % self.every_n_epochs == 0)
        )

    def _shape_points(self, trainer: L.Trainer) -> dict[str, np.ndarray]:
        """Shape name -> (E, 3) points of its evaluation subset, from the datamodule."""
        shapes = getattr(trainer.datamodule, "val_shapes", None) or []
        out = {}
        for shape in shapes:
            idx = getattr(shape, "eval_idx", None)
            pts = np.asarray(shape.points)
            out[shape.name] = pts if idx is None else pts[np.asarray(idx)]
        return out

    def _pick_shapes(self, results: Mapping[str, Mapping[str, Any]]) -> list[str]:
        by_cat: dict[str, list[str]] = {}
        for name, r in results.items():
            by_cat.setdefault(str(r.get("category", "unknown")), []).append(name)
        # Round-robin over categories so a handful of images still covers all of them.
        picked: list[str] = []
        while len(picked) < self.max_shapes and any(by_cat.values()):
            for names in by_cat.values():
                if names and len(picked) < self.max_shapes:
                    picked.append(names.pop(0))
        return picked

    @override
    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # on_validation_end runs after every callback's on_validation_epoch_end, so the
        # stitching callback has filled last_results whatever the order of the callbacks.
        logger = find_wandb_logger(trainer)
        if logger is None or not self._due(trainer):
            return
        results = find_results(trainer)
        if results is None:
            return
        import wandb

        payload: dict[str, Any] = {
            "val/category_table": wandb.Table(
                columns=["category", "shapes", "rmse", "pgp5", "pgp10"],
                data=category_rows(results),
            ),
            "val/shape_table": wandb.Table(
                columns=["shape", "category", "rmse", "pgp5", "pgp10"],
                data=[
                    [n, r["category"], float(r["rmse"]), float(r["pgp5"]), float(r["pgp10"])]
                    for n, r in results.items()
                ],
            ),
        }
        points = self._shape_points(trainer)
        images = []
        with tempfile.TemporaryDirectory() as tmp:
            for name in self._pick_shapes(results):
                angles = np.asarray(results[name]["angles"], dtype=np.float32)
                pts = points.get(name)
                if pts is None or len(pts) != len(angles):
                    continue  # no coordinates for this shape: the table still has it
                png = render_angle_error(
                    pts,
                    angles,
                    Path(tmp) / f"{len(images)}.png",
                    title=name,
                    max_angle=self.max_angle,
                    max_points=self.max_points,
                )
                images.append(
                    wandb.Image(str(png), caption=f"{name} ({results[name]['category']})")
                )
            if images:
                payload["val/angle_error"] = images
            # Logged inside the temporary folder: wandb copies image files when they are logged.
            logger.experiment.log({**payload, "trainer/global_step": trainer.global_step})
