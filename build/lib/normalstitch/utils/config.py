"""Hydra/OmegaConf glue: resolvers and instantiation of dict-shaped config groups."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, ListConfig, OmegaConf


def repo_root() -> Path:
    """The repository root for an editable install, else the current directory.

    ``conf/`` sits two levels above ``src/normalstitch``; when that layout is not there
    (an installed wheel) the working directory is the only sensible root.
    """
    here = Path(__file__).resolve().parents[3]
    if (here / "conf").is_dir() and (here / "src" / "normalstitch").is_dir():
        return here
    return Path(os.getcwd())


def register_resolvers() -> None:
    """Registers ``${ns_root:}`` (repository root); idempotent."""
    if not OmegaConf.has_resolver("ns_root"):
        OmegaConf.register_new_resolver("ns_root", lambda: str(repo_root()))


def instantiate_dict(cfg: DictConfig | ListConfig | None) -> list[Any]:
    """Instantiates every entry of a dict (or list) of ``_target_`` configs.

    Entries set to ``null`` are skipped, so ``callbacks.model_checkpoint=null`` disables one.
    """
    if not cfg:
        return []
    items = cfg.values() if isinstance(cfg, DictConfig) else cfg
    return [
        hydra.utils.instantiate(item)
        for item in items
        if item is not None and isinstance(item, DictConfig) and "_target_" in item
    ]


def to_plain(value: Any) -> Any:
    """A config node as plain Python (dicts, lists, scalars), resolved; other values as they are.

    How CLI adapters hand nested options (``refine={mode: auto, ...}``) to library code that
    must not depend on OmegaConf.
    """
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value
