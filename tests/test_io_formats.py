"""The format table of normalstitch.io: one handler per format, one suffix each, no import cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import normalstitch.io
from normalstitch.io import SUPPORTED_READ_SUFFIXES, SUPPORTED_WRITE_SUFFIXES, read_point_cloud
from normalstitch.io.cloud import COLUMNS, FileFormat
from normalstitch.io.formats import _READERS, _WRITERS, FORMATS

IO_DIR = Path(normalstitch.io.__file__).parent


def test_every_suffix_belongs_to_one_format() -> None:
    """Two formats claiming one suffix would leave the table's choice to its order."""
    for side in ("read_suffixes", "write_suffixes"):
        suffixes = [s for fmt in FORMATS for s in getattr(fmt, side)]
        assert len(suffixes) == len(set(suffixes)), side
        assert all(s == s.lower() and s.startswith(".") for s in suffixes)
    assert len({fmt.name for fmt in FORMATS} | {COLUMNS.name}) == len(FORMATS) + 1


def test_the_listed_suffixes_are_the_tables() -> None:
    """The messages list every suffix of the table, each once."""
    assert SUPPORTED_READ_SUFFIXES == tuple(_READERS)
    assert sorted(SUPPORTED_WRITE_SUFFIXES) == sorted(_WRITERS)


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda fmt: fmt.name)
def test_a_format_does_what_its_suffixes_promise(fmt: FileFormat) -> None:
    assert fmt.read is not None and fmt.read_suffixes
    assert (fmt.write is not None) == bool(fmt.write_suffixes)
    assert set(fmt.write_suffixes) <= set(fmt.read_suffixes)
    if fmt.write_like is not None:  # a record written back whole is read back as one
        assert fmt.attributes is not None and fmt.rows is not None


def test_a_record_names_the_format_that_parsed_it(tmp_path: Path) -> None:
    points = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
    for suffix, name in [(".ply", "ply"), (".pcd", "pcd"), (".las", "las")]:
        normalstitch.io.write_point_cloud(tmp_path / f"c{suffix}", points)
        record = read_point_cloud(tmp_path / f"c{suffix}").record
        assert record.format == name and record.file_format is _READERS[suffix]
        assert record.rows() == 10
    np.savez(tmp_path / "c.npz", points=points, intensity=np.arange(10))
    record = read_point_cloud(tmp_path / "c.npz").record
    assert record.file_format is COLUMNS and record.format == "columns"
    assert list(record.attributes()) == ["intensity"]


def _io_imports(path: Path) -> list[tuple[str, bool]]:
    """The normalstitch.io modules that ``path`` imports, each with whether it does so at
    the top of the module (not inside a function)."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            if name.startswith("normalstitch.io."):
                found.append((name.split(".")[2], id(node) in top))
    return found


def test_io_modules_import_each_other_without_a_cycle() -> None:
    """Shared types below, format modules above them, the table on top: every import at
    module level and none of them back down the chain (no deferred import closing a cycle)."""
    graph = {}
    for path in sorted(IO_DIR.glob("*.py")):
        if path.stem == "__init__":
            continue
        imports = _io_imports(path)
        deferred = [name for name, at_top in imports if not at_top]
        assert not deferred, f"{path.name} imports {deferred} inside a function"
        graph[path.stem] = {name for name, _ in imports}
    done: set[str] = set()

    def visit(module: str, chain: tuple[str, ...]) -> None:
        assert module not in chain, f"import cycle: {' -> '.join((*chain, module))}"
        if module not in done:
            for dependency in graph[module]:
                visit(dependency, (*chain, module))
            done.add(module)

    for module in graph:
        visit(module, ())
    assert "formats" not in set().union(*graph.values())  # nothing below imports the table
