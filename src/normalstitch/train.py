"""Training entry point: ``python -m normalstitch.train [+experiment=NAME] [-m ...]``."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf

from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.config import instantiate_dict, register_resolvers

register_resolvers()
log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> dict[str, float]:
    """Fits (and optionally tests) the model described by ``cfg``; returns the final metrics.

    Never reads ``sys.argv``, so tests call it with a composed config.
    """
    L.seed_everything(cfg.seed, workers=True)
    datamodule = _instantiate(cfg.data)
    model = _instantiate(cfg.model)
    loggers = instantiate_dict(cfg.get("logger"))
    trainer: L.Trainer = hydra.utils.instantiate(
        cfg.trainer, callbacks=instantiate_dict(cfg.get("callbacks")), logger=loggers or False
    )
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))
    resume = _resume_path(cfg, trainer)
    if resume is not None:
        import torch

        # read once here: the settings check and the CSV history both need it
        saved = torch.load(resume, map_location="cpu", weights_only=True)
        check_resume_settings(model, saved, resume)
        _continue_csv_history(trainer, int(saved["global_step"]))
    if cfg.get("init_from") and resume is None:
        # A resumed run already holds its own (later) weights; init_from only seeds a new run.
        init_weights(model, cfg.init_from)
    trainer.fit(model, datamodule=datamodule, ckpt_path=resume)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    if int(cfg.get("render_errors") or 0) > 0 and trainer.is_global_zero:
        for png in render_worst_shapes(trainer, Path(cfg.paths.output_dir) / "renders",
                                       int(cfg.render_errors)):
            print(f"Angle-error render: {png}")
    # the model's size, for the report's lean-variant table (metrics.json)
    metrics["model/params"] = float(sum(p.numel() for p in model.parameters()))
    if cfg.get("test"):
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        trainer.test(model, datamodule=datamodule, ckpt_path=best or None)
        metrics.update({k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1})
    return metrics


def render_worst_shapes(trainer: L.Trainer, folder: Path, count: int) -> list[Path]:
    """Renders the ``count`` validation shapes with the highest RMSE of the last stitched
    validation (points coloured by angle error, 0-90 degrees) into ``folder``.

    Returns:
        The PNG paths (empty without a finished validation).
    """
    import numpy as np

    from normalstitch.callbacks.wandb_media import find_results
    from normalstitch.viz import render_angle_error

    results = find_results(trainer)
    if not results:
        return []
    shapes = {s.name: s for s in getattr(trainer.datamodule, "val_shapes", None) or []}
    worst = sorted(results, key=lambda n: -float(results[n]["rmse"]))
    out = []
    for name in worst:
        if len(out) == count:
            break
        shape, r = shapes.get(name), results[name]
        if shape is None:
            continue
        points = np.asarray(shape.points)[np.asarray(r["eval_idx"])]
        path = folder / f"{name}.png"
        render_angle_error(points, np.asarray(r["angles"]), path, title=f"{name} ({r['category']})")
        out.append(path)
    return out


def _instantiate(node: DictConfig):
    """``hydra.utils.instantiate`` that lets a bad-value ``ValueError`` (which names the key,
    e.g. ``data.patch_size must be an integer``) through instead of Hydra's wrapper."""
    from hydra.errors import InstantiationException

    try:
        return hydra.utils.instantiate(node)
    except InstantiationException as exc:
        if isinstance(exc.__cause__, ValueError):
            raise exc.__cause__ from None
        raise


#: State-dict prefixes of the heads ``normalstitch.export`` attaches for inference only.
INFERENCE_ONLY_PREFIXES = ("cloud_fit.", "wide_head.")


def init_weights(model, path: str | Path) -> None:
    """Loads the network weights of a full or slim checkpoint into ``model`` (weights only:
    optimiser, scheduler, epoch and step start afresh).

    Raises:
        CheckpointError: missing/corrupt file, or weights of another architecture (the
            message names the mismatching keys).
    """
    from normalstitch.inference import CheckpointError, read_checkpoint

    path = Path(path)
    raw = read_checkpoint(path)
    # the inference-only heads an export attaches (cloud fit, wide fit) are not the network
    # a run trains: a shipped file with them initialises the same network as without
    own = model.state_dict().keys()
    state = {k: v for k, v in raw["state_dict"].items()
             if not k.startswith(INFERENCE_ONLY_PREFIXES) or k in own}
    try:
        # a fit head is new on top of a trained network: only its own weights may be
        # missing (they start from the head's initialisation, which is the hand-set fit)
        result = model.load_state_dict(state, strict=False)
        missing = [key for key in result.missing_keys if not key.startswith("net.fit_head.")]
        if missing or result.unexpected_keys:
            raise RuntimeError(f"missing keys {missing}, unexpected keys {result.unexpected_keys}")
    except RuntimeError as exc:
        net_cfg = (raw.get("hyper_parameters") or {}).get("net")
        raise CheckpointError(
            f"init_from={path}: its weights do not fit this run's model (model.net must "
            f"match the checkpoint's net config {net_cfg}): {str(exc).splitlines()[0]}"
        ) from exc
    log.info("Initialised the network from %s%s", path,
             " (the fit head from its initialisation)" if result.missing_keys else "")


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: tree}


def check_resume_settings(model, saved: dict, resume: str | Path) -> None:
    """Refuses a resume whose network, loss or optimiser settings differ from the checkpoint's.

    A resumed run restores the checkpoint's weights and optimiser state, so a changed
    architecture cannot load and a changed optimiser setting (``lr=...``) would be silently
    overwritten by the saved state. The message names each changed key and what to do.

    Args:
        model: the new run's module.
        saved: the checkpoint dict it resumes from; resume: its path (for the message).

    Raises:
        ValueError: the changed keys, old -> new.
    """
    saved = saved.get("hyper_parameters") or {}
    for node, what in (("net", "architecture"), ("loss", "loss"), ("optimizer", "optimiser")):
        if node not in saved:
            continue
        old, new = _flat(saved[node]), _flat(dict(model.hparams[node] or {}))
        changed = [f"model.{node}.{key}: {old.get(key)!r} -> {new.get(key)!r}"
                   # keys both know: an option newer than the checkpoint is not a change
                   for key in sorted(set(old) & set(new)) if old[key] != new[key]]
        if changed:
            raise ValueError(
                f"Resuming {resume} with a changed {what} ({'; '.join(changed)}): a resumed run "
                "continues with the checkpoint's settings and state, so this change would be "
                "lost (or cannot load). Drop the override to resume, or start a new run from "
                f"its weights: init_from={resume} hydra.run.dir=<a new folder>.")


def _continue_csv_history(trainer: L.Trainer, step: int) -> None:
    """Drops the CSV rows the interrupted run logged after the checkpoint it resumes from
    (saved at global step ``step``)."""
    from normalstitch.utils.loggers import ResumableCSVLogger

    csv_loggers = [lg for lg in trainer.loggers if isinstance(lg, ResumableCSVLogger)]
    if not csv_loggers:
        return
    for lg in csv_loggers:
        dropped = lg.truncate_from(step)
        if dropped:
            log.info("metrics.csv: dropped %d rows logged from step %d on (logged again now)",
                     dropped, step)


def _resume_path(cfg: DictConfig, trainer: L.Trainer) -> str | None:
    """``ckpt_path: last`` resumes only where a last checkpoint exists (else starts fresh).

    A damaged ``last.ckpt`` (a kill during a save on an older version, a full disk) does not
    block the rerun: the newest readable checkpoint of the folder is used instead, with a
    warning naming the damaged file; when none is readable the error says which file to
    delete. An explicit ``ckpt_path`` is used as given.
    """
    ckpt = cfg.get("ckpt_path")
    if ckpt != "last":
        return ckpt
    cb = trainer.checkpoint_callback
    if cb is None or cb.dirpath is None:
        return None
    last = Path(cb.dirpath) / f"{cb.CHECKPOINT_NAME_LAST}{cb.FILE_EXTENSION}"
    # a last.ckpt moved aside as damaged by an earlier resume still means "resume"
    set_aside = any(last.parent.glob(f"{last.name}.damaged*"))
    if not last.is_file() and not set_aside:
        return None
    from normalstitch.inference import CheckpointError, read_checkpoint

    others = sorted((p for p in last.parent.glob(f"*{cb.FILE_EXTENSION}") if p != last),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    damage = None
    damaged: list[Path] = []
    for candidate in [last, *others] if last.is_file() else others:
        try:
            read_checkpoint(candidate)
        except CheckpointError as exc:
            damage = damage or exc
            damaged.append(candidate)
            log.warning("Cannot resume from %s: %s", candidate, exc)
            continue
        if damage is not None:
            log.warning("Resuming from %s instead of the damaged %s (%s)", candidate, last, damage)
        elif candidate != last:  # last.ckpt was set aside as damaged by an earlier resume
            log.info("Resuming from %s (no last.ckpt since it was set aside as damaged)", candidate)
        # out of the way (kept for inspection, no longer a checkpoint by its suffix), so the
        # warning is not repeated at every later resume
        for bad in damaged:
            aside = _free_name(bad.with_name(bad.name + ".damaged"))
            bad.rename(aside)
            log.warning("Renamed the damaged %s to %s", bad, aside.name)
        log.info("Resuming from %s", candidate)
        return str(candidate)
    raise CheckpointError(
        f"{last} is damaged ({damage}) and no other checkpoint in {last.parent} is readable: "
        f"delete {last} to start this run afresh, or pass ckpt_path=null / another run directory."
    )


def _free_name(path: Path) -> Path:
    """``path``, or ``path.1``, ``path.2``, ... : the first that does not exist."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.name}.{n}")
    return candidate


def print_summary(metrics: dict[str, float], monitor: str) -> None:
    """Prints the stitched validation metrics, one category a line."""
    # per-category and average rows; per-shape and per-patch-count (@M) rows stay in the logs
    rows = sorted(
        k for k in metrics
        if k.startswith(("val/rmse", "test/rmse")) and "/shape/" not in k and "@M" not in k
    )
    if not rows:
        return
    lines = ["", "Stitched validation (unoriented angle RMSE, degrees):"]
    lines += [f"  {key:<28s} {metrics[key]:8.3f}" for key in rows]
    if monitor in metrics:
        lines.append(f"{monitor} = {metrics[monitor]:.3f}")
    if logging.getLogger().handlers:
        # under Hydra the root logger writes the console and the run's log file
        log.info("%s", "\n".join(lines[1:]))
    else:
        print("\n".join(lines))


def write_run_summary(cfg: DictConfig, status: str, metrics: dict[str, float]) -> Path:
    """Writes ``<output_dir>/metrics.json`` atomically (read by ``normalstitch.report``).

    The config is stored resolved: the saved ``.hydra/config.yaml`` still holds
    ``${hydra:...}`` interpolations that only resolve inside the original run.
    """
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    payload = {
        "format": 1,
        "status": status,
        "task_name": cfg.get("task_name"),
        "overrides": list(hydra_cfg.overrides.task),
        "choices": OmegaConf.to_container(hydra_cfg.runtime.choices),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "metrics": metrics,
    }
    path = Path(cfg.paths.output_dir) / "metrics.json"
    with atomic_write(path, "w") as fh:
        json.dump(payload, fh, indent=2, default=str)
    return path


def run(cfg: DictConfig) -> float | None:
    """One job of the Hydra app: trains, then writes ``metrics.json`` whatever happened
    (``status: failed`` and the exception re-raised when training fails, so a multirun's
    report lists the failed job) and prints the summary.

    Needs a set ``HydraConfig`` (the app's, or a composed one in tests).

    Returns:
        The monitored metric (None when missing or NaN), for sweepers to optimise.
    """
    try:
        metrics = train(cfg)
    except BaseException:
        write_run_summary(cfg, "failed", {})
        raise
    write_run_summary(cfg, "completed", metrics)
    print_summary(metrics, cfg.monitor)
    value = metrics.get(cfg.monitor)
    return None if value is None or math.isnan(value) else value


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Hydra app; returns the monitored metric so sweepers can optimise it."""
    route_lightning_logs()
    return run(cfg)


def route_lightning_logs() -> None:
    """Sends Lightning's log records through the root logger, whose handlers Hydra set up:
    the console and the run's ``<task_name>.log``. Lightning gives its loggers their own
    console handler and ``propagate=False``, so the run's log file stayed empty."""
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logger = logging.getLogger(name)
        if logging.getLogger().handlers:  # under Hydra: the root has console + file
            logger.handlers.clear()
            logger.propagate = True


if __name__ == "__main__":
    main()
