"""Which files an ``input=`` names: one file, a folder (its point-cloud files), a glob, a
list file (``@files.txt``) or a list of these, each with the name its output gets below an
output folder (``normalstitch.batch`` runs them)."""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Any

__all__ = ["expand_inputs", "is_many"]

#: Characters that make an ``input=`` a glob pattern (when no file has that very name).
_GLOB_CHARS = frozenset("*?[")


def is_many(spec: Any, output_dir: Any = None) -> bool:
    """Whether ``input=`` (and ``output_dir=``) ask for a run over many files: a folder, a
    glob, a list file (``@files.txt``), a list, or any input with ``output_dir``."""
    if output_dir not in (None, ""):
        return True
    if not isinstance(spec, (str, os.PathLike)):
        return True  # a list (Hydra's input=[a,b])
    text = os.fspath(spec)
    path = Path(text)
    return (text.startswith("@") or path.is_dir()
            or (not path.is_file() and bool(_GLOB_CHARS & set(text))))


def expand_inputs(spec: Any, *, recursive: bool = False,
                  exclude: str | os.PathLike | None = None) -> list[tuple[Path, Path]]:
    """The input files of ``spec`` with the name each output gets below the output folder.

    Args:
        spec: a file; a folder (its files with a readable suffix, sorted; hidden files
            left out); a glob (``"tiles/*.laz"``, ``**`` with ``recursive``); ``"@list.txt"``
            (one file, folder or glob a line, relative to the list's folder; blank lines and
            ``#`` comments skipped); or a list of any of these but lists.
        recursive: folders are walked into their subfolders, whose structure the output
            names keep (``sub/a.laz``).
        exclude: a folder whose files are never inputs: the output folder, so that a
            resumed run whose outputs lie in a subfolder of its input folder does not read
            them (the input folder itself is not excluded).

    Returns:
        ``(input, output name)`` pairs, in order: the output name relative to the output
        folder, the input's file name (its path below the folder for a folder input).

    Raises:
        ValueError: a folder without point-cloud files, a glob matching none, a list file
            that is missing or empty.
    """
    if isinstance(spec, (str, os.PathLike)):
        text = os.fspath(spec)
        if text.startswith("@"):
            return _list_file(Path(text[1:]), recursive, exclude)
        return _one(text, Path("."), recursive, exclude)
    pairs: list[tuple[Path, Path]] = []
    for item in spec:
        pairs += expand_inputs(item, recursive=recursive, exclude=exclude)
    return pairs


def _one(text: str, base: Path, recursive: bool,
         exclude: str | os.PathLike | None) -> list[tuple[Path, Path]]:
    """One entry of ``input=`` (or of a list file, relative to ``base``)."""
    from normalstitch.io import SUPPORTED_READ_SUFFIXES

    path = base / Path(text).expanduser()
    if path.is_dir():
        walk = path.rglob("*") if recursive else path.iterdir()
        skip = Path(exclude).resolve() if exclude is not None else None
        if skip == path.resolve():
            skip = None  # outputs beside their inputs: plan_jobs refuses those that clash
        found = sorted(p for p in walk if p.is_file()
                       and p.suffix.lower() in SUPPORTED_READ_SUFFIXES
                       and not any(part.startswith(".") for part in p.relative_to(path).parts)
                       and (skip is None or skip not in p.resolve().parents))
        if not found:
            deeper = "" if recursive else "; recursive=true looks into its subfolders"
            raise ValueError(f"{str(path)!r}: the folder holds no point-cloud file (suffixes "
                             f"{' '.join(SUPPORTED_READ_SUFFIXES)}){deeper}")
        return [(p, p.relative_to(path)) for p in found]
    if not path.is_file() and _GLOB_CHARS & set(text):
        found = sorted(Path(p) for p in glob.glob(str(path), recursive=recursive)
                       if Path(p).is_file())
        if not found:
            raise ValueError(f"{str(path)!r}: the pattern matches no file; check it, and "
                             "quote it so that the shell leaves it to predict ('tiles/*.laz')")
        return [(p, Path(p.name)) for p in found]
    # a file, or a missing one: that file alone fails, with the reader's message
    return [(path, Path(path.name))]


def _list_file(path: Path, recursive: bool,
               exclude: str | os.PathLike | None) -> list[tuple[Path, Path]]:
    """The entries of ``input=@path``."""
    if not path.is_file():
        raise ValueError(f"{str(path)!r}: list file not found (input=@FILE names a text file "
                         "with one input a line)")
    lines = [line.strip() for line in path.read_text().splitlines()]
    entries = [line for line in lines if line and not line.startswith("#")]
    if not entries:
        raise ValueError(f"{str(path)!r}: the list file names no input (one path a line; "
                         "'#' starts a comment)")
    pairs: list[tuple[Path, Path]] = []
    for entry in entries:
        pairs += _one(entry, path.parent, recursive, exclude)
    return pairs
