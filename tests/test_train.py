"""End-to-end: configs compose, `train(cfg)` fits and stitches, the CLI runs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from normalstitch.train import train

ROOT = Path(__file__).resolve().parents[1]
GROUPS = {
    "data": ["synthetic", "meshes", "pcpnet", "mixed"],
    "trainer": ["default", "cpu", "gpu", "ddp", "ddp_cpu", "multinode"],
    "logger": ["csv", "tensorboard", "wandb"],
    "scale": ["cpu", "paper", "tiny"],
    "model/optimizer": ["adam", "sgd"],
    "model/scheduler": ["step", "cosine", "none"],
    "callbacks": ["default", "wandb"],
}


@pytest.mark.parametrize(
    "override", [f"{group}={option}" for group, options in GROUPS.items() for option in options]
)
def test_every_config_group_option_composes(compose_cfg, override):
    cfg = compose_cfg(override)
    # resolving catches broken interpolations, not only missing files
    from omegaconf import OmegaConf

    OmegaConf.to_container(cfg.data, resolve=True)
    OmegaConf.to_container(cfg.model, resolve=True)
    OmegaConf.to_container(cfg.trainer, resolve=True)


def test_every_group_option_file_is_listed():
    for group, options in GROUPS.items():
        # data/base.yaml is a building block of the data configs, not an option
        files = {p.stem for p in (ROOT / "conf" / group).glob("*.yaml")} - {"base"}
        assert files == set(options), f"conf/{group} has {sorted(files)}; test lists {options}"


def test_train_fits_and_reports_stitched_rmse(compose_cfg):
    cfg = compose_cfg()
    metrics = train(cfg)
    assert "val/rmse_avg" in metrics
    assert 0.0 <= metrics["val/rmse_avg"] <= 90.0
    assert {"val/rmse/none", "val/rmse/high"} <= set(metrics)
    ckpt_dir = Path(cfg.paths.output_dir) / "checkpoints"
    assert (ckpt_dir / "last.ckpt").is_file()


def test_fast_dev_run_debug_preset(compose_cfg):
    metrics = train(compose_cfg("debug=fast"))
    assert all(not math.isnan(v) for v in metrics.values())


def test_cli_entry_point_runs_in_subprocess(tmp_path):
    cmd = [
        sys.executable, "-m", "normalstitch.train", "scale=tiny", "trainer.accelerator=cpu",
        "logger=csv", f"hydra.run.dir={tmp_path / 'run'}",
        f"paths.cache_dir={tmp_path / 'cache'}", "callbacks.progress_bar=null",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "val/rmse_avg" in proc.stdout
    assert (tmp_path / "run" / "csv" / "metrics.csv").is_file()
    assert (tmp_path / "run" / ".hydra" / "config.yaml").is_file()
