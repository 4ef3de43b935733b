"""End-to-end: configs compose, `train(cfg)` fits and stitches, the CLI runs."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import torch

from normalstitch.train import train
from tests.conftest import ROOT, train_tiny

GROUPS = {
    "data": ["synthetic", "meshes", "pcpnet", "mixed"],
    "trainer": ["default", "cpu", "gpu", "ddp", "ddp_cpu", "multinode"],
    "logger": ["csv", "tensorboard", "wandb"],
    "scale": ["cpu", "paper", "tiny"],
    "model/optimizer": ["adam", "sgd"],
    "model/scheduler": ["step", "cosine", "none"],
    "callbacks": ["default", "wandb"],
    "stitch": ["default", "paper"],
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
    categories = list(cfg.data.val_categories)
    per_category = [metrics[f"val/rmse/{c}"] for c in categories]
    # the benchmark's "Average" is the mean of the category values (not of the points)
    assert metrics["val/rmse_avg"] == pytest.approx(sum(per_category) / len(per_category))
    assert len(set(per_category)) > 1  # categories were really scored apart
    ckpt_dir = Path(cfg.paths.output_dir) / "checkpoints"
    assert (ckpt_dir / "last.ckpt").is_file()


def test_training_ends_with_a_render_of_its_worst_validation_shape(compose_cfg, capsys):
    cfg = compose_cfg("render_errors=2")
    train(cfg)
    renders = sorted((Path(cfg.paths.output_dir) / "renders").glob("*.png"))
    assert len(renders) == 2 and all(p.read_bytes()[:4] == b"\x89PNG" for p in renders)
    assert f"Angle-error render: {renders[0].parent}" in capsys.readouterr().out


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
    # the run's log holds Lightning's records and the summary (it used to stay empty)
    text = (tmp_path / "run" / "train.log").read_text()
    assert "GPU available" in text and "val/rmse_avg" in text
    assert proc.stdout.count("GPU available") + proc.stderr.count("GPU available") == 1


def test_init_from_loads_weights_and_rejects_other_architectures(compose_cfg, tiny_ckpt,
                                                                  tmp_path):
    import hydra
    import torch

    from normalstitch.inference import CheckpointError
    from normalstitch.train import init_weights

    cfg = compose_cfg()
    fresh = hydra.utils.instantiate(cfg.model)
    saved = torch.load(tiny_ckpt, map_location="cpu", weights_only=False)["state_dict"]
    assert any(not torch.equal(v, saved[k]) for k, v in fresh.state_dict().items())
    init_weights(fresh, tiny_ckpt)
    for key, value in fresh.state_dict().items():
        assert torch.equal(value, saved[key]), key
    wider = hydra.utils.instantiate(compose_cfg("model.net.edge_channels=24").model)
    with pytest.raises(CheckpointError, match="do not fit this run's model"):
        init_weights(wider, tiny_ckpt)
    with pytest.raises(CheckpointError, match="does not exist"):
        init_weights(fresh, tmp_path / "missing.ckpt")


def test_init_from_starts_a_run_from_given_weights_but_never_overrides_a_resume(
    compose_cfg, tiny_ckpt, monkeypatch
):
    """A new run starts from init_from's weights; a run that resumes keeps its own."""
    import normalstitch.train as train_mod

    calls = []
    monkeypatch.setattr(train_mod, "init_weights", lambda model, path: calls.append(path))
    cfg = compose_cfg(f"init_from={tiny_ckpt}", "trainer.max_epochs=1")
    train(cfg)
    assert calls == [str(tiny_ckpt)]
    # the same run directory again: ckpt_path=last resumes and init_from is ignored
    cfg.trainer.max_epochs = 2
    train(cfg)
    assert calls == [str(tiny_ckpt)]


def test_a_frozen_backbone_keeps_its_weights_and_batchnorm_statistics_through_training(
        compose_cfg, tiny_ckpt):
    """Only the fit head trains: Lightning restores every submodule's captured mode after
    validation (the sanity check included), so the frozen backbone must already be in eval
    mode when the module is built, or its BatchNorm statistics drift with the head's data."""
    import torch

    cfg = compose_cfg(f"init_from={tiny_ckpt}", "trainer.max_epochs=1", "model.net.fit_head=jet",
                      "model.net.fit_k=12", "model.net.freeze_backbone=true")
    train(cfg)
    saved = torch.load(tiny_ckpt, map_location="cpu", weights_only=False)["state_dict"]
    after = torch.load(Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt",
                       map_location="cpu", weights_only=False)["state_dict"]
    moved = [k for k, v in saved.items() if not torch.equal(v, after[k])]
    assert not moved, moved[:5]
    assert any(not torch.equal(v, torch.zeros_like(v)) for k, v in after.items()
               if k.startswith("net.fit_head.correction"))  # the head did train


def test_resume_path_logic(tmp_path):
    """ckpt_path=last resumes only where last.ckpt exists; a path is used as given; null
    never resumes."""
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from normalstitch.train import _resume_path

    ckpt_dir = tmp_path / "checkpoints"
    callback = SimpleNamespace(dirpath=str(ckpt_dir), CHECKPOINT_NAME_LAST="last",
                               FILE_EXTENSION=".ckpt")
    trainer = SimpleNamespace(checkpoint_callback=callback)
    last = OmegaConf.create({"ckpt_path": "last"})
    assert _resume_path(last, trainer) is None               # nothing to resume yet
    ckpt_dir.mkdir()
    torch.save({"state_dict": {}, "global_step": 7}, ckpt_dir / "last.ckpt")
    assert _resume_path(last, trainer) == str(ckpt_dir / "last.ckpt")
    given = OmegaConf.create({"ckpt_path": "/some/where.ckpt"})
    assert _resume_path(given, trainer) == "/some/where.ckpt"
    assert _resume_path(OmegaConf.create({"ckpt_path": None}), trainer) is None
    # no checkpoint callback (callbacks.model_checkpoint=null): nothing to resume from
    assert _resume_path(last, SimpleNamespace(checkpoint_callback=None)) is None


def test_a_damaged_last_checkpoint_falls_back_or_names_the_file(tmp_path, caplog):
    """A truncated last.ckpt: resume from the newest readable checkpoint with a warning
    naming the damaged file; with none readable, an error that says which file to delete."""
    import os
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from normalstitch.inference import CheckpointError
    from normalstitch.train import _resume_path

    ckpt_dir = tmp_path / "checkpoints"
    ckpt_dir.mkdir()
    trainer = SimpleNamespace(checkpoint_callback=SimpleNamespace(
        dirpath=str(ckpt_dir), CHECKPOINT_NAME_LAST="last", FILE_EXTENSION=".ckpt"))
    cfg = OmegaConf.create({"ckpt_path": "last"})
    for i, name in enumerate(["epoch000.ckpt", "epoch001.ckpt"]):
        torch.save({"state_dict": {}, "global_step": i}, ckpt_dir / name)
        os.utime(ckpt_dir / name, (1000 + i, 1000 + i))
    full = ckpt_dir / "full.bin"
    torch.save({"state_dict": {"w": torch.zeros(1000)}, "global_step": 9}, full)
    (ckpt_dir / "last.ckpt").write_bytes(full.read_bytes()[:500])  # truncated mid-save
    full.unlink()
    with caplog.at_level("WARNING"):
        assert _resume_path(cfg, trainer) == str(ckpt_dir / "epoch001.ckpt")
    assert "instead of the damaged" in caplog.text and "last.ckpt" in caplog.text
    # the damaged file is moved aside, so the next resume does not warn again
    assert not (ckpt_dir / "last.ckpt").exists() and (ckpt_dir / "last.ckpt.damaged").is_file()
    caplog.clear()
    with caplog.at_level("WARNING"):  # a crash before the next save: the same fallback
        assert _resume_path(cfg, trainer) == str(ckpt_dir / "epoch001.ckpt")
    assert "damaged" not in caplog.text
    (ckpt_dir / "last.ckpt").write_bytes(b"garbage")
    for name in ["epoch000.ckpt", "epoch001.ckpt"]:
        (ckpt_dir / name).write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"last\.ckpt is damaged .* delete .*last\.ckpt"):
        _resume_path(cfg, trainer)
    assert (ckpt_dir / "last.ckpt").is_file()  # with nothing to resume from, nothing moves


def test_checkpoints_are_written_beside_their_target_and_renamed(tmp_path, monkeypatch):
    """AtomicCheckpointIO never stages in $TMPDIR, and a failed save keeps the old file."""
    from normalstitch.utils.checkpoint_io import AtomicCheckpointIO

    elsewhere = tmp_path / "tmpdir"
    elsewhere.mkdir()
    monkeypatch.setenv("TMPDIR", str(elsewhere))
    io = AtomicCheckpointIO()
    target = tmp_path / "run" / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "global_step": 1}, target)
    assert torch.equal(io.load_checkpoint(target)["state_dict"]["w"], torch.ones(3))
    before = target.read_bytes()

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle")

    with pytest.raises(RuntimeError, match="cannot pickle"):
        io.save_checkpoint({"state_dict": {}, "bad": Unpicklable()}, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in target.parent.iterdir()) == ["last.ckpt"]
    assert not any(elsewhere.iterdir())


def test_the_trainer_config_saves_checkpoints_atomically(compose_cfg):
    import hydra

    from normalstitch.utils.checkpoint_io import AtomicCheckpointIO

    trainer = hydra.utils.instantiate(compose_cfg().trainer)
    assert isinstance(trainer.strategy.checkpoint_io, AtomicCheckpointIO)


class CrashAtStep(L.Callback):
    """Test helper: raises at the start of training batch ``step`` (a simulated kill after
    the epoch-end checkpoint of the epoch before)."""

    def __init__(self, step: int):
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            raise RuntimeError(f"simulated crash at step {self.step}")


def _weights(path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def test_crashed_and_resumed_run_ends_with_the_uninterrupted_run_weights(tmp_path):
    """Kill after epoch 1 of 3, rerun the same command: the resumed run's final weights are
    bit-identical to a run that was never interrupted (dropout 0: the resumed run's global
    RNG state differs, everything else is restored from last.ckpt)."""
    common = ["trainer.max_epochs=3", "model.net.dropout=0", "seed=3",
              "callbacks.model_checkpoint.every_n_epochs=1", "logger=csv"]
    train_tiny(tmp_path / "straight", *common)
    crash = [f"+callbacks.crash._target_={__name__}.CrashAtStep", "+callbacks.crash.step=3"]
    with pytest.raises(RuntimeError, match="simulated crash at step 3"):
        train_tiny(tmp_path / "resumed", *common, *crash)
    saved = torch.load(tmp_path / "resumed" / "checkpoints" / "last.ckpt", map_location="cpu",
                       weights_only=False)
    assert saved["global_step"] == 2  # the epoch-1 checkpoint (2 batches an epoch)
    train_tiny(tmp_path / "resumed", *common)  # ckpt_path=last (the default) resumes
    straight = _weights(tmp_path / "straight" / "checkpoints" / "last.ckpt")
    resumed = _weights(tmp_path / "resumed" / "checkpoints" / "last.ckpt")
    assert straight.keys() == resumed.keys()
    for key in straight:
        assert torch.equal(straight[key], resumed[key]), key
    # the rerun trained on from the epoch-1 checkpoint (the comparison above is not vacuous)
    assert not all(torch.equal(resumed[k], saved["state_dict"][k]) for k in resumed)
    # the training history survives the resume: the same rows as the uninterrupted run (the
    # crashed run's rows after its checkpoint are dropped, not duplicated)
    def history(run: str) -> list[tuple]:
        with open(tmp_path / run / "csv" / "metrics.csv") as fh:
            rows = list(csv.DictReader(fh))
        return [(r["step"], r["epoch"], r.get("train/loss"), r.get("val/rmse_avg")) for r in rows]

    straight_rows, resumed_rows = history("straight"), history("resumed")
    assert sum(1 for r in straight_rows if r[3]) == 3  # one validation row per epoch
    assert resumed_rows == straight_rows


def test_jobs_write_their_summary_and_report_lists_completed_and_failed(compose_cfg, tmp_path):
    """Two jobs through train.run in-process (what each multirun job does): a completed
    basic model and a full one that crashes in training; report makes the ablation table
    from the completed job's metrics and lists the failed job as failed."""
    from omegaconf import open_dict

    from normalstitch.report import build_report
    from normalstitch.report_runs import load_jobs
    from normalstitch.train import run

    sweep = tmp_path / "sweep"
    done = compose_cfg("model.net.variant=basic", "logger=csv")
    with open_dict(done):
        done.paths.output_dir = str(sweep / "0")
        del done["hydra"]  # as in the app: the job's config has no hydra node
    assert run(done) is not None
    crash = compose_cfg("model.net.variant=full", "logger=csv",
                        f"+callbacks.crash._target_={__name__}.CrashAtStep",
                        "+callbacks.crash.step=1")
    with open_dict(crash):
        crash.paths.output_dir = str(sweep / "1")
        del crash["hydra"]
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(crash)
    jobs = load_jobs(sweep)
    assert [(j.path.name, j.status) for j in jobs] == [("0", "completed"), ("1", "failed")]
    completed = jobs[0].metrics
    assert completed["val/rmse_avg"] == pytest.approx(
        sum(completed[f"val/rmse/{c}"] for c in ("none", "high")) / 2)
    text = build_report(jobs)
    runs = text.split("## Runs")[1] if "## Runs" in text else text
    failed_line = next(ln for ln in runs.splitlines() if ln.startswith("| 1 "))
    assert "failed" in failed_line
    average = next(ln for ln in text.splitlines() if ln.startswith("| Average"))
    assert f"{completed['val/rmse_avg']:.2f}" in average


@pytest.mark.parametrize("override, match", [
    ("data.patch_size=abc", "data.patch_size must be an integer >= 2, got 'abc'"),
    ("data.batch_size=0", "data.batch_size must be an integer >= 1, got 0"),
    ("data.overlap=-2", "data.overlap must be a finite number > 0"),
    ("model.optimizer.lr=fast", r"model.optimizer .*'lr': 'fast'"),
])
def test_bad_hyper_parameters_name_their_key(compose_cfg, override, match):
    with pytest.raises(ValueError, match=match):
        train(compose_cfg(override, "trainer.max_epochs=1"))
