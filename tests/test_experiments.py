"""Experiment presets, trainer presets and the launcher compose; presets run; a multirun reports.

Every file of ``conf/experiment/`` is composed at both scales (``scale=cpu`` and
``scale=paper``) and then run with ``fast_dev_run`` at tiny sizes. Nothing here skips for
a missing part of the pipeline: a missing config or module is a failure.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf, open_dict

from normalstitch.utils.config import register_resolvers
from tests.conftest import CONF_DIR, TINY, need_meshes_train

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
#: presets of trained models (real meshes at full size, tests of their own)
MODEL_PRESETS = ("default_model", "v3_model", "fast_model")
#: presets built on the paper's tables (a row of the scale's `sizes.paper_grid`)
GRID_EXPERIMENTS = [e for e in EXPERIMENTS if not e.startswith(MODEL_PRESETS)
                    and "base/paper_tables" in (CONF_DIR / "experiment" / f"{e}.yaml").read_text()]
#: presets at the scale's own sizes (no row of the paper's grid): composed and run separately
OWN_SIZE_EXPERIMENTS = [e for e in EXPERIMENTS
                        if not e.startswith(MODEL_PRESETS) and e not in GRID_EXPERIMENTS]
SCALES = ("cpu", "paper", "tiny")
# Runs use conftest's TINY overrides (scale=tiny: conf/scale/tiny.yaml has the tables' rows).


@pytest.fixture
def compose_cfg(tmp_path):
    """Composes ``train.yaml`` with the hydra node set, as a Hydra app would see it."""
    register_resolvers()

    def _compose(*overrides: str):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("train", overrides=list(overrides), return_hydra_config=True)
        HydraConfig().set_config(cfg)  # resolves ${hydra:...}, as inside a job
        with open_dict(cfg):
            cfg.paths.output_dir = cfg.paths.log_dir = str(tmp_path)
        return cfg

    yield _compose
    GlobalHydra.instance().clear()


def _sweep_jobs(cfg) -> list[dict[str, str]]:
    """The jobs the basic sweeper would start for ``cfg`` (no command-line sweeps)."""
    params = OmegaConf.to_container(cfg.hydra.sweeper.params or {}, resolve=True)
    jobs: list[dict[str, str]] = [{}]
    for override in OverridesParser.create().parse_overrides(
        [f"{k}={v}" for k, v in params.items()]
    ):
        values = (
            [str(v) for v in override.sweep_iterator()]
            if override.is_sweep_override()
            else [str(override.value())]
        )
        jobs = [{**j, override.key_or_group: v} for j in jobs for v in values]
    return jobs


def test_presets_exist():
    assert {
        "ablation_basic",
        "ablation_experts",
        "ablation_aggregation",
        "ablation",
        "patch_sweep",
    } <= set(EXPERIMENTS)
    for name in EXPERIMENTS:
        text = (CONF_DIR / "experiment" / f"{name}.yaml").read_text()
        assert text.startswith("# @package _global_"), name


def _parent_presets(path: Path) -> list[str]:
    """The experiment presets a preset file builds on (its defaults entries that name one)."""
    defaults = OmegaConf.load(path).get("defaults") or []
    return [d for d in defaults if isinstance(d, str) and d != "_self_"]


def test_presets_are_few_and_flat():
    """At most nine presets; each builds on at most one other file (a base or a shipped
    recipe), and that one on none: no lineage deeper than one level."""
    assert len(EXPERIMENTS) <= 9, EXPERIMENTS
    experiment_dir = CONF_DIR / "experiment"
    for name in EXPERIMENTS:
        parents = _parent_presets(experiment_dir / f"{name}.yaml")
        assert len(parents) <= 1, (name, parents)
        for parent in parents:
            assert (experiment_dir / f"{parent}.yaml").is_file(), (name, parent)
            assert _parent_presets(experiment_dir / f"{parent}.yaml") == [], (name, parent)
    for base in experiment_dir.glob("base/*.yaml"):
        assert _parent_presets(base) == [], base


def test_sizes_per_scale_live_in_the_scale_files_only():
    """Every scale has the same table rows; no preset holds a table of its own."""
    tables = {s: OmegaConf.load(CONF_DIR / "scale" / f"{s}.yaml").sizes for s in SCALES}
    for scale, table in tables.items():
        assert set(table.paper_grid) == {"large", "medium", "small"}, scale
        assert set(table.lean) == set(tables["cpu"].lean), scale
    for path in (CONF_DIR / "experiment").rglob("*.yaml"):
        assert "table:" not in path.read_text() and "runtime.choices.scale" not in path.read_text(), path


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("name", GRID_EXPERIMENTS)
def test_experiment_composes(compose_cfg, name, scale):
    cfg = compose_cfg(f"+experiment={name}", f"scale={scale}")
    OmegaConf.to_container(cfg.data, resolve=True)  # every interpolation resolves
    OmegaConf.to_container(cfg.model, resolve=True)
    assert cfg.task_name == name
    k, m = cfg.data.patch_size, cfg.data.num_patches
    assert isinstance(k, int) and isinstance(m, int) and 0 < k and 0 < m
    if scale == "cpu":
        # the CPU scale keeps every patch set within a cloud and small
        assert k <= 128 and m <= cfg.data.points_per_shape
    variant = {
        "ablation_basic": "basic",
        "ablation_experts": "multi_branch",
        "ablation_aggregation": "full",
    }.get(name)
    if variant:
        assert cfg.model.net.variant == variant
    if name.startswith("ablation") and scale == "paper":
        assert (k, m) == (1024, 1152)  # the ablation table's setting


@pytest.mark.parametrize("name", ["ablation", "ablation_basic", "ablation_experts",
                                  "ablation_aggregation", "patch_sweep"])
def test_paper_presets_stitch_like_the_paper(compose_cfg, name):
    """The reproduction presets validate with the paper's select and no refinement, and
    their checkpoints ship the same; the default tree uses conf/stitch/default.yaml."""
    cfg = compose_cfg(f"+experiment={name}")
    for node in (cfg.callbacks.stitch_eval, cfg.model.inference):
        assert node.strategy == "select" and node.refine.mode == "none"
    default = compose_cfg()
    stitch = OmegaConf.load(CONF_DIR / "stitch" / "default.yaml")
    assert default.callbacks.stitch_eval.strategy == stitch.strategy == "mean"
    assert default.model.inference.refine.mode == stitch.refine.mode != "none"


def test_ablation_sweeps_the_three_variants(compose_cfg):
    jobs = _sweep_jobs(compose_cfg("+experiment=ablation"))
    assert [j["ablation_column"] for j in jobs] == ["basic", "multi_branch", "full"]
    single = {"basic": "ablation_basic", "multi_branch": "ablation_experts",
              "full": "ablation_aggregation"}
    for job in jobs:
        column = job["ablation_column"]
        cfg = compose_cfg("+experiment=ablation", f"ablation_column={column}")
        alone = compose_cfg(f"+experiment={single[column]}")
        # each job trains and validates what the single-column preset does
        assert cfg.model == alone.model and cfg.data == alone.data
        assert cfg.callbacks == alone.callbacks and cfg.stitch == alone.stitch


@pytest.mark.parametrize("scale", SCALES)
def test_patch_sweep_grid(compose_cfg, scale):
    """One job per patch size; each job stitches with the table's patch counts."""
    jobs = _sweep_jobs(compose_cfg("+experiment=patch_sweep", f"scale={scale}"))
    assert [j["grid.size"] for j in jobs] == ["large", "medium", "small"]
    grid = []
    for size in ("large", "medium", "small"):
        cfg = compose_cfg("+experiment=patch_sweep", f"scale={scale}", f"grid.size={size}")
        counts = list(cfg.data.val_num_patches)
        assert counts[0] == cfg.data.num_patches  # the monitored metric uses the first count
        grid.append((cfg.data.patch_size, counts))
    if scale == "paper":
        assert grid == [(1024, [1152, 2304]), (512, [2304, 6144]), (256, [4608, 9216])]
    else:
        n = compose_cfg(f"scale={scale}").data.points_per_shape
        assert [k for k, _ in grid] == sorted([k for k, _ in grid], reverse=True)
        assert all(m <= n for _, counts in grid for m in counts)


def test_sizes_follow_command_line(compose_cfg):
    cfg = compose_cfg("+experiment=ablation_experts", "scale=paper", "data.patch_size=96")
    assert cfg.data.patch_size == 96 and cfg.data.num_patches == 1152
    cfg = compose_cfg("+experiment=ablation_experts", "scale=paper", "grid.size=small")
    assert (cfg.data.patch_size, cfg.data.num_patches) == (256, 4608)


def test_own_size_presets_are_known():
    assert OWN_SIZE_EXPERIMENTS == ["lean_sweep"]
    assert GRID_EXPERIMENTS == ["ablation", "ablation_aggregation", "ablation_basic",
                                "ablation_experts", "patch_sweep"]


@pytest.mark.parametrize("name", GRID_EXPERIMENTS + OWN_SIZE_EXPERIMENTS)
def test_experiment_fast_dev_run(compose_cfg, name):
    from normalstitch.train import train

    extra = []
    cfg = compose_cfg(
        f"+experiment={name}", *TINY, *extra, "trainer.fast_dev_run=true", "logger=[]"
    )
    metrics = train(cfg)
    assert "val/rmse_avg" in metrics
    if name == "ablation":  # and its fit-head column (the learned fit's ablation row)
        cfg = compose_cfg(f"+experiment={name}", "ablation_column=full_fit", *TINY,
                          "trainer.fast_dev_run=true", "logger=[]")
        cfg.paths.output_dir = cfg.paths.log_dir = str(Path(cfg.paths.output_dir) / "full_fit")
        assert "val/rmse_avg" in train(cfg)
    if name == "patch_sweep":
        # the tiny row of conf/scale/tiny.yaml: K=32 stitched with M=24 and M=48
        assert "val/rmse_avg@M24" in metrics and "val/rmse_avg@M48" in metrics


# ------------------------------------------------------------------ the shipped model


def test_v3_model_preset_trains_on_meshes_and_shapes_never_on_val(compose_cfg):
    """v3's recipe: meshes/train + analytic shapes in all six categories, the monitor on
    four meshes/val meshes, no analytic part, and no name shared between the parts."""
    import hydra

    from normalstitch.data.sources import CombinedSource, MeshSource, SyntheticSource

    root = need_meshes_train()
    cfg = compose_cfg("+experiment=v3_model")
    data = OmegaConf.to_container(cfg.data, resolve=True)
    assert (data["patch_size"], data["overlap"], data["points_per_shape"]) == (256, 12, 100000)
    assert cfg.model.net.variant == "full"
    assert data["train_categories"] == ["none", "low", "med", "high", "gradient", "stripes"]
    train = hydra.utils.instantiate(cfg.data.train_source)
    assert isinstance(train, CombinedSource)
    meshes, shapes = train.sources
    assert isinstance(meshes, MeshSource) and isinstance(shapes, SyntheticSource)
    assert meshes.root.resolve() == (root / "meshes" / "train").resolve()
    assert len(meshes.files) == len(list((root / "meshes" / "train").glob("*.*")))
    # analytic names never collide with mesh names (both key caches and metrics)
    assert not {p.stem for p in meshes.files} & set(shapes.shape_names)
    monitor = hydra.utils.instantiate(cfg.data.val_source)
    assert isinstance(monitor, MeshSource)
    assert monitor.root.resolve() == (root / "meshes" / "val").resolve()
    assert [p.stem for p in monitor.files] == ["cow", "homer", "screwdriver", "truck"]
    assert len(monitor.categories) == 6


def _resolved_leaves(cfg) -> dict[str, object]:
    """``{dotted key: resolved value}`` of every leaf of a config."""
    out: dict[str, object] = {}

    def walk(node, prefix):
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            out[prefix[:-1]] = node

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return out


def _recipe_overrides(shipped: str) -> tuple[str, ...]:
    """The overrides of ``+experiment=default_model`` that make a shipped head model's recipe
    (``recipe_overrides`` in pretrained/<shipped>.yaml: fast_fit was the default, trained as
    its day's default_model_next)."""
    import yaml

    from normalstitch.inference import PRETRAINED_DIR

    return tuple(yaml.safe_load((PRETRAINED_DIR / f"{shipped}.yaml").read_text())["recipe_overrides"])


FAST_FIT_OVERRIDES = _recipe_overrides("fast_fit")


@pytest.mark.parametrize("shipped, preset, overrides, differ", [
    # the preset's own name (the run was named for its variant)
    ("default", "default_model", (), {"task_name"}),
    # the default's preset on the fast model; the run's own name
    ("fast_fit", "default_model", FAST_FIT_OVERRIDES, {"task_name"}),
    # the preset's own name; v3 continued from the v2 candidate, which left the tree; and
    # MeshSource's `split` argument, dropped since (its root names the split folder)
    ("v3", "v3_model", (), {"task_name", "init_from", "data.train_source.sources.meshes.split"}),
    # the preset's own name (it was default_model_lean); fast_net (fast.ckpt then) started
    # from v3 when v3 was default.ckpt (v3.ckpt since)
    ("fast_net", "fast_model", (), {"task_name", "init_from"}),
])
def test_shipped_recipes_reproduce_their_configs_key_for_key(compose_cfg, shipped, preset,
                                                             overrides, differ):
    """Every key of the config stored with a shipped model (pretrained/<name>.yaml, the
    run's resolved training config) has the same value in its preset's composition (with
    the overrides that name its variant); keys added to conf/ since then are new options
    whose defaults keep the old behaviour."""
    import yaml

    from normalstitch.inference import PRETRAINED_DIR

    cfg = compose_cfg(f"+experiment={preset}", *overrides)
    stored = yaml.safe_load((PRETRAINED_DIR / f"{shipped}.yaml").read_text())["config"]
    if "val_sources" in stored["data"]:
        # v3's monitor was a CombinedSource of one MeshSource (the conf/ of its day); the
        # preset names that MeshSource directly
        parts = [part for part in stored["data"].pop("val_sources").values() if part]
        (stored["data"]["val_source"],) = parts
    train_parts = stored["data"]["train_source"].get("sources")
    if isinstance(train_parts, list):
        # and its training parts a list; they are named now, in the same order
        names = list(cfg.data.train_source.sources)
        assert len(names) == len(train_parts)
        stored["data"]["train_source"]["sources"] = dict(zip(names, train_parts))
    checkpointing = stored.get("callbacks", {}).get("model_checkpoint") or {}
    if checkpointing.get("_target_") == "lightning.pytorch.callbacks.ModelCheckpoint":
        # the package's subclass since 2026-12-24, same arguments: Lightning 2.6 stopped
        # writing last.ckpt at epochs that were not the best (callbacks/checkpoint.py)
        checkpointing["_target_"] = "normalstitch.callbacks.ModelCheckpoint"
    stored = OmegaConf.create(stored)
    stored.paths = cfg.paths  # the same folders on this machine
    with open_dict(cfg):
        del cfg["hydra"]  # ${hydra:...} still resolves: compose_cfg set the HydraConfig
    expected, actual = _resolved_leaves(stored), _resolved_leaves(cfg)
    wrong = {key: (value, actual.get(key, "<absent>")) for key, value in expected.items()
             if key not in differ
             and str(actual.get(key, "<absent>")) != str(value)}
    assert not wrong, wrong
    for key in differ:
        assert str(actual.get(key)) != str(expected.get(key)), f"{key} is no exception any more"


def test_fast_model_preset_trains_what_inference_runs(compose_cfg):
    """The fast model's recipe: v3's weights (pretrained/v3.ckpt) fit the lean network (the
    options change no parameter shape), the QST subsample it trains with is its checkpoint's inference
    default, and the monitor scores meshes/val clouds at the benchmark's density."""
    import hydra

    from normalstitch.data.sources import MeshSource
    from normalstitch.inference import PRETRAINED_DIR
    from normalstitch.train import init_weights

    root = need_meshes_train()
    cfg = compose_cfg("+experiment=fast_model")
    assert Path(cfg.init_from).resolve() == (PRETRAINED_DIR / "v3.ckpt").resolve()
    assert cfg.model.net.qst_points == cfg.model.inference.qst_points == 64
    assert cfg.model.net.k == 16 and cfg.data.patch_size == 256
    monitor = hydra.utils.instantiate(cfg.data.val_source)
    assert isinstance(monitor, MeshSource) and monitor.num_points == 100_000
    assert monitor.root.resolve() == (root / "meshes" / "val").resolve()
    assert [p.stem for p in monitor.files] == ["cow", "homer"]
    model = hydra.utils.instantiate(cfg.model)
    init_weights(model, cfg.init_from)
    assert (model.net.qst.num_points, model.net.qst.k, model.net.backbone.layers[0].k) == (64, 16, 16)


@pytest.mark.parametrize("overrides, backbone, shipped_name", [
    ((), "v3", "default"), (FAST_FIT_OVERRIDES, "fast_net", "fast_fit")])
def test_default_model_trains_only_a_head_on_the_shipped_network(compose_cfg, overrides,
                                                                 backbone, shipped_name):
    """The learned fit (the shipped default's recipe, and fast_fit's with its overrides): a
    shipped network's weights frozen, a jet head over 64 neighbours, no expert term, that
    network's inference settings, and the sampled 100k monitor on two monitor meshes whose
    cut reaches as far as the refinement validation runs with (the jet gate's 2-ring)."""
    from dataclasses import replace

    import hydra
    import torch

    from normalstitch.inference import PRETRAINED_DIR
    from normalstitch.stitching.refine_options import RefineOptions

    need_meshes_train()
    cfg = compose_cfg("+experiment=default_model", *overrides)
    assert Path(cfg.init_from).resolve() == (PRETRAINED_DIR / f"{backbone}.ckpt").resolve()
    assert cfg.model.net.fit_head == "jet" and cfg.model.net.freeze_backbone
    assert cfg.model.net.fit_k == 64 and cfg.model.loss.expert_weight == 0.0
    frozen = torch.load(cfg.init_from, weights_only=True)["hyper_parameters"]
    for key in ("precision", "sigma", "strategy", "overlap", "patch_size", "qst_points"):
        assert cfg.model.inference[key] == frozen["inference"][key], key
    # The wide fit is an export-time option of the shipped files (export --set); training's
    # validation and the checkpoints it writes keep it off (conf/stitch/default.yaml), so the
    # recipe runs the network's refinement with the wide fit off and everything else the same.
    assert RefineOptions.from_config(cfg.model.inference.refine) == replace(
        RefineOptions.from_config(frozen["inference"]["refine"]), wide_neighbours=0)
    for key, value in frozen["net"].items():
        if not key.startswith("fit_") and key != "freeze_backbone":
            assert cfg.model.net[key] == value, key  # the architecture init_from loads
    shipped = torch.load(PRETRAINED_DIR / f"{shipped_name}.ckpt",
                         weights_only=True)["hyper_parameters"]
    assert {key: cfg.model.net[key] for key in shipped["net"]} == shipped["net"]
    monitor = hydra.utils.instantiate(cfg.data.val_source)
    assert [p.stem for p in monitor.files] == ["cow", "homer"] and cfg.data.val_scored_points == 32
    assert monitor.num_points == 100_000 and len(monitor.categories) == 6
    refine = RefineOptions.from_config(cfg.data.val_scored_refine)
    assert refine == RefineOptions.from_config(cfg.callbacks.stitch_eval.refine)
    assert refine.support_rings == 2


def test_v3_model_preset_fast_dev_run(compose_cfg):
    need_meshes_train()
    from normalstitch.train import train

    small = ["data.points_per_shape=400", "data.val_points_per_shape=400",
             "data.eval_points=50", "data.patch_size=32", "data.overlap=3",
             "data.patches_per_shape=2", "data.batch_size=8", "model.net.k=8",
             "data.train_shapes=[sphere,plane]", "trainer.precision=32-true"]
    cfg = compose_cfg("+experiment=v3_model", *TINY, *small, "trainer.fast_dev_run=true",
                      "logger=[]")
    metrics = train(cfg)
    # stitched validation ran on every category and the monitor is their mean
    cats = [metrics[f"val/rmse/{c}"] for c in cfg.data.val_categories]
    assert metrics["val/rmse_avg"] == pytest.approx(np.mean(cats), abs=1e-4)


# ----------------------------------------------------------------------------- trainers


def test_trainer_presets_compose(compose_cfg, monkeypatch):
    import hydra

    cfg = compose_cfg("trainer=ddp")
    assert (cfg.trainer.strategy, cfg.trainer.devices, cfg.trainer.sync_batchnorm) == (
        "ddp",
        "auto",
        True,
    )
    cfg = compose_cfg("trainer=ddp_cpu")
    strategy = hydra.utils.instantiate(cfg.trainer.strategy)
    assert type(strategy).__name__ == "DDPStrategy"
    assert strategy._process_group_backend == "gloo"
    assert (cfg.trainer.accelerator, cfg.trainer.devices) == ("cpu", 2)
    for var in ("NUM_NODES", "SLURM_NNODES", "GPUS_PER_NODE", "SLURM_NTASKS_PER_NODE"):
        monkeypatch.delenv(var, raising=False)
    cfg = compose_cfg("trainer=multinode")
    assert (cfg.trainer.num_nodes, cfg.trainer.devices) == (1, "auto")
    monkeypatch.setenv("SLURM_NNODES", "4")
    monkeypatch.setenv("SLURM_NTASKS_PER_NODE", "8")
    cfg = compose_cfg("trainer=multinode")
    assert (cfg.trainer.num_nodes, cfg.trainer.devices) == (4, 8)
    monkeypatch.setenv("NUM_NODES", "2")
    assert compose_cfg("trainer=multinode").trainer.num_nodes == 2


def test_slurm_launcher_composes_with_plugin(compose_cfg):
    try:
        found = importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is not None
    except ImportError:  # not even the hydra_plugins namespace exists
        found = False
    if not found:
        pytest.skip("hydra-submitit-launcher is not installed (optional extra `cluster`)")
    cfg = compose_cfg("hydra/launcher=slurm", "hydra.launcher.gpus_per_node=4")
    assert cfg.hydra.launcher.tasks_per_node == 4
    assert "SlurmLauncher" in cfg.hydra.launcher._target_


# ----------------------------------------------------------------------------- CLI (slow)


def _cli(args: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "WANDB_MODE": "offline",
        "HYDRA_FULL_ERROR": "1",
        "NORMALSTITCH_CACHE": str(cwd / "cache"),
    }
    proc = subprocess.run(
        [sys.executable, "-m", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    return proc


@pytest.mark.slow
def test_multirun_cli_and_report(tmp_path):
    """Two real jobs (two variants) through the CLI, then the report makes the ablation table."""
    sweep = tmp_path / "sweep"
    _cli(
        [
            "normalstitch.train",
            "-m",
            "+experiment=ablation",
            *TINY,
            "logger=csv",
            # the preset sweeps its columns itself (hydra.sweeper.params): two of them here
            "ablation_column=basic,full",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=tmp_path,
    )
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert jobs == ["0", "1"]
    for job in jobs:
        assert (sweep / job / ".hydra" / "config.yaml").is_file()
        assert (sweep / job / "csv" / "metrics.csv").is_file()
    out = tmp_path / "report.md"
    _cli(["normalstitch.report", str(sweep), "--out", str(out)], cwd=tmp_path)
    text = out.read_text()
    assert "| Category | Basic | Multi-Branch + Aggregation |" in text
    average = next(ln for ln in text.splitlines() if ln.startswith("| Average"))
    assert "—" not in average


@pytest.mark.slow
def test_ddp_cpu_fit_two_processes(tmp_path):
    """A real two-process gloo DDP fit through the CLI."""
    run_dir = tmp_path / "run"
    proc = _cli(
        [
            "normalstitch.train",
            "trainer=ddp_cpu",
            *TINY,
            "trainer.max_epochs=1",
            "logger=csv",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
    )
    assert (run_dir / "csv" / "metrics.csv").is_file()
    assert "val/rmse_avg" in (run_dir / "csv" / "metrics.csv").read_text().splitlines()[0] or (
        "val/rmse_avg" in proc.stdout
    )
