"""Shared fixtures: Hydra composition with tiny sizes, and a tiny trained checkpoint."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("MPLBACKEND", "Agg")

import normalstitch  # noqa: E402,F401  (registers the ${ns_root:} resolver)

#: The repository root and its config tree (one definition for every test module).
ROOT = Path(__file__).resolve().parents[1]
CONF_DIR = ROOT / "conf"

#: Overrides that make any training config finish in seconds on CPU.
TINY = [
    "scale=tiny",
    "trainer.accelerator=cpu",
    "callbacks.progress_bar=null",
    # no bar at all: with none configured Lightning adds its own, and a run that a test
    # makes fail mid-epoch left it to be flushed after pytest's summary line
    "trainer.enable_progress_bar=false",
    "render_errors=0",  # one test renders (test_train.py)
    "trainer.enable_model_summary=false",
    "logger=[]",
]


@pytest.fixture
def compose_cfg(tmp_path, monkeypatch):
    """Composes ``conf/train.yaml`` with :data:`TINY` plus the given overrides.

    Output and cache folders point into ``tmp_path`` so tests never touch the repository.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    monkeypatch.setenv("NORMALSTITCH_CACHE", str(tmp_path / "cache"))

    def _compose(*overrides: str, config_name: str = "train"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=[*TINY, *overrides] if config_name == "train"
                          else list(overrides), return_hydra_config=True)
        HydraConfig().set_config(cfg)
        with open_dict(cfg):
            cfg.paths.output_dir = str(tmp_path / "out")
            cfg.paths.log_dir = str(tmp_path / "logs")
        return cfg

    yield _compose
    GlobalHydra.instance().clear()


def train_tiny(out_dir: Path, *overrides: str) -> dict[str, float]:
    """Trains the tiny-scale model into ``out_dir`` (a few seconds); returns its metrics.

    Writes ``out_dir/checkpoints/last.ckpt``. Module-level (not a fixture) so that the
    session fixture and the determinism test share it.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from normalstitch.train import train

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(
                "train",
                overrides=[*TINY, f"paths.cache_dir={out_dir / 'cache'}", *overrides],
                return_hydra_config=True,
            )
        HydraConfig().set_config(cfg)
        with open_dict(cfg):
            cfg.paths.output_dir = str(out_dir)
            cfg.paths.log_dir = str(out_dir / "logs")
            del cfg["hydra"]  # as in the app: HydraConfig is set, the job config has no node
        return train(cfg)
    finally:
        GlobalHydra.instance().clear()


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """A tiny trained checkpoint (K=16), built once per test session."""
    out = tmp_path_factory.mktemp("tiny_model")
    train_tiny(out)
    path = out / "checkpoints" / "last.ckpt"
    assert path.is_file()
    return path


def unit_sphere_points(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) float32 points uniform on the unit sphere (their normals are the points)."""
    p = np.random.default_rng(seed).standard_normal((n, 3))
    return (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)


def need_meshes_train() -> Path:
    """The shared data folder, or skip the test when it has no ``meshes/train``."""
    from normalstitch.io import shared_data_dir

    root = shared_data_dir()
    if root is None or not (root / "meshes" / "train").is_dir():
        pytest.skip("shared data meshes/train not available (set NORMALSTITCH_SHARED_DATA)")
    return root


def need_shared(relative: str) -> Path:
    """A file of the shared data folder (e.g. ``"scans/autzen_trim.laz"``), or skip the test
    when it is absent."""
    from normalstitch.io import shared_data_dir

    root = shared_data_dir()
    if root is None or not (root / relative).is_file():
        pytest.skip(f"shared data {relative} not available (set NORMALSTITCH_SHARED_DATA)")
    return root / relative


def load_script(relative: str):
    """A script of the repository (``benchmarks/``, ``experiments/``: folders that are not
    packages) imported as a module, e.g. ``load_script("experiments/choose_refine.py")``."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def predict_config(**overrides):
    """``conf/predict.yaml`` composed as the CLI composes it (Hydra's compose API: its
    shared inference node included), with ``progress=false`` and ``overrides`` merged in
    (paths may be ``Path``s)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("predict")
    finally:
        GlobalHydra.instance().clear()
    values = {k: str(v) if isinstance(v, Path) else v for k, v in overrides.items()}
    return OmegaConf.merge(cfg, {"progress": False}, values)
