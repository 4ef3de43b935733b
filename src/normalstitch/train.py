"""Training entry point: ``python -m normalstitch.train [+experiment=NAME] [-m ...]``."""

from __future__ import annotations

import logging
import math

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf

from normalstitch.utils.config import instantiate_dict, register_resolvers

register_resolvers()
log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> dict[str, float]:
    """Fits (and optionally tests) the model described by ``cfg``; returns the final metrics.

    Never reads ``sys.argv``, so tests call it with a composed config.
    """
    L.seed_everything(cfg.seed, workers=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    model = hydra.utils.instantiate(cfg.model)
    loggers = instantiate_dict(cfg.get("logger"))
    trainer: L.Trainer = hydra.utils.instantiate(
        cfg.trainer, callbacks=instantiate_dict(cfg.get("callbacks")), logger=loggers or False
    )
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))
    trainer.fit(model, datamodule=datamodule, ckpt_path=_resume_path(cfg, trainer))
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    if cfg.get("test"):
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        trainer.test(model, datamodule=datamodule, ckpt_path=best or None)
        metrics.update({k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1})
    return metrics


def _resume_path(cfg: DictConfig, trainer: L.Trainer) -> str | None:
    """``ckpt_path: last`` resumes only where a last checkpoint exists (else starts fresh)."""
    ckpt = cfg.get("ckpt_path")
    if ckpt != "last":
        return ckpt
    cb = trainer.checkpoint_callback
    if cb is None or cb.dirpath is None:
        return None
    from pathlib import Path

    last = Path(cb.dirpath) / f"{cb.CHECKPOINT_NAME_LAST}{cb.FILE_EXTENSION}"
    if last.is_file():
        log.info("Resuming from %s", last)
        return str(last)
    return None


def print_summary(metrics: dict[str, float], monitor: str) -> None:
    """Prints the stitched validation metrics, one category a line."""
    rows = sorted(k for k in metrics if k.startswith(("val/rmse", "test/rmse")))
    if not rows:
        return
    print("\nStitched validation (unoriented angle RMSE, degrees):")
    for key in rows:
        print(f"  {key:<28s} {metrics[key]:8.3f}")
    if monitor in metrics:
        print(f"{monitor} = {metrics[monitor]:.3f}")


@hydra.main(version_base="1.3", config_path="../../conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Hydra app; returns the monitored metric so sweepers can optimise it."""
    metrics = train(cfg)
    print_summary(metrics, cfg.monitor)
    value = metrics.get(cfg.monitor)
    return None if value is None or math.isnan(value) else value


if __name__ == "__main__":
    main()
