"""pyproject.toml: console scripts, metadata, and a wheel that carries its configs and runs."""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest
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


def test_the_configs_ship_inside_the_package_from_one_source():
    """src/normalstitch/conf is a link to conf/ (the one source), and the package data
    globs cover every config file, so a wheel carries them."""
    link = ROOT / "src" / "normalstitch" / "conf"
    assert link.is_symlink() and link.resolve() == (ROOT / "conf").resolve()
    globs = _project()["tool"]["setuptools"]["package-data"]["normalstitch"]
    assert {"conf/*.yaml", "conf/**/*.yaml"} <= set(globs)
    for module in ("train", "predict", "evaluate"):
        source = (ROOT / "src" / "normalstitch" / f"{module}.py").read_text()
        assert 'config_path="conf"' in source, module


def test_the_config_tree_is_an_importable_package():
    """Hydra finds an installed package's configs as the module ``normalstitch.conf``
    (``pkg://``): without an ``__init__.py`` the console scripts stopped with
    MissingConfigException outside a clone."""
    import importlib.util

    assert (ROOT / "conf" / "__init__.py").is_file()
    assert importlib.util.find_spec("normalstitch.conf") is not None


@pytest.mark.slow
def test_the_installed_wheel_runs_outside_a_clone(tmp_path):
    """Build the wheel, install it (no editable link) into a fresh venv that borrows only
    the dependencies, and run predict from an empty folder: it finds its configs and the
    shipped model, and leaves nothing but its output."""
    import subprocess
    import sys
    import sysconfig
    import zipfile

    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", str(ROOT), "-w", str(wheels)], check=True, timeout=600)
    wheel = next(wheels.glob("normalstitch-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {f"normalstitch/conf/{p.relative_to(ROOT / 'conf')}"
               for p in (ROOT / "conf").rglob("*.yaml")}
    assert configs <= names, sorted(configs - names)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, timeout=600)
    # the dependencies of this environment, appended after the venv's own site-packages (a
    # path line: the editable install's .pth files there are not processed)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "work"
    work.mkdir()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(400, 3))
    np.savetxt(work / "in.xyz", points / np.linalg.norm(points, axis=1, keepdims=True))
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "NORMALSTITCH_CACHE": str(tmp_path / "c")}
    where = subprocess.run([str(python), "-c", "import normalstitch; print(normalstitch.__file__)"],
                           cwd=work, env=env, check=True, capture_output=True, text=True)
    assert where.stdout.strip().startswith(str(site)), where.stdout
    proc = subprocess.run([str(python), "-m", "normalstitch.predict", "input=in.xyz",
                           "output=out.ply", "progress=false", "device=cpu"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in work.iterdir()) == ["in.xyz", "out.ply"]
    cfg = subprocess.run([str(python), "-m", "normalstitch.train", "--cfg", "job"], cwd=work,
                         env=env, capture_output=True, text=True, timeout=600)
    assert cfg.returncode == 0 and "patch_size" in cfg.stdout, cfg.stderr[-3000:]
    # every console script as installed (its entry point from the wheel's metadata), from
    # an empty folder: --help, and predict's documented example
    scripts = _project()["project"]["scripts"]
    empty = tmp_path / "empty"
    empty.mkdir()

    def console(name: str, *args: str) -> subprocess.CompletedProcess:
        launcher = ("import sys; from importlib.metadata import entry_points; "
                    f"sys.argv = {[name, *args]!r}; "
                    f"sys.exit(entry_points(group='console_scripts')[{name!r}].load()())")
        return subprocess.run([str(python), "-c", launcher], cwd=empty, env=env,
                              capture_output=True, text=True, timeout=600)

    for name in scripts:
        proc = console(name, "--help")
        assert proc.returncode == 0, (name, proc.stderr[-2000:])
        assert "usage" in proc.stdout.lower() or "powered by hydra" in proc.stdout.lower(), name
    proc = console("normalstitch-predict", f"input={work / 'in.xyz'}", "output=out.ply",
                   "progress=false")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (empty / "out.ply").is_file()


def test_public_api_lists_no_naive_reference():
    """The ``*_naive`` references are test helpers (tests/reference.py), not public API:
    no package or module lists one in ``__all__``."""
    import importlib
    import pkgutil

    import normalstitch

    listed = []
    for info in pkgutil.walk_packages(normalstitch.__path__, "normalstitch."):
        if info.name.endswith(("__main__", ".train", ".evaluate", ".predict", ".export", ".report")):
            continue
        module = importlib.import_module(info.name)
        listed += [f"{info.name}.{n}" for n in getattr(module, "__all__", []) if n.endswith("_naive")]
    assert listed == []


def test_no_import_cycle_between_modules():
    """Module-level imports inside the package form no cycle (a package ``__init__`` may
    import its own modules; imports under ``if TYPE_CHECKING:`` and inside functions are
    not module-level)."""
    import ast

    src = Path(__file__).resolve().parents[1] / "src"
    files = {".".join(p.with_suffix("").relative_to(src).parts).removesuffix(".__init__"): p
             for p in (src / "normalstitch").rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        edges = graph.setdefault(name, set())
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("normalstitch"):
                for alias in node.names:
                    full = f"{node.module}.{alias.name}"
                    edges.add(full if full in files else node.module)
            elif isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name.startswith("normalstitch")}
    state: dict[str, int] = {}

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for other in sorted(graph.get(name, ())):
            if other not in graph:
                continue
            assert state.get(other) != 1, " -> ".join([*path[path.index(other):], other])
            if other not in state:
                visit(other, [*path, other])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_no_tracked_file_holds_a_merge_conflict_marker():
    """A merge resolved by hand must not commit its markers (benchmarks/README.md once did)."""
    import subprocess

    try:
        listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                                check=True).stdout.decode().split("\0")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    markers = ("<<<<<<< ", ">>>>>>> ")
    found = []
    for name in filter(None, listed):
        path = ROOT / name
        if path.suffix not in {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".cfg", ".sh"}:
            continue
        if not path.is_file():
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if line.startswith(markers) or line == "=======":
                found.append(f"{name}:{number}")
    assert not found, found
