"""pyproject.toml: every CLI module has a console script, and the metadata builds cleanly."""

from __future__ import annotations

import importlib
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
CLI_MODULES = ("train", "predict", "evaluate", "report", "export")


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_cli_module_has_a_console_script_that_resolves():
    scripts = _project()["project"]["scripts"]
    assert {f"normalstitch-{m}" for m in CLI_MODULES} <= set(scripts)
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name


def test_license_is_an_spdx_string():
    """A table `license = {text = ...}` is deprecated by setuptools and stops building after
    2027-02-18; PEP 639 strings need setuptools >= 77."""
    project = _project()
    assert project["project"]["license"] == "MIT"
    assert any(r.startswith("setuptools>=77") for r in project["build-system"]["requires"])
