"""What every shape source shares: the :class:`ShapeSource` protocol, the seeding of
generated variants (:func:`variant_rng`), the checks of their arguments and the lookup of
their folder in the shared data directory.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from normalstitch.data.shapes import CATEGORIES, Shape


class ShapeSource(Protocol):
    """Anything that yields a list of shapes."""

    def shapes(self) -> list[Shape]:
        """All shapes of the source."""
        ...


def variant_rng(seed: int, *parts: str) -> np.random.Generator:
    """Generator seeded by ``seed`` and stable (CRC-32) hashes of ``parts``.

    Python's ``hash`` is salted per process, so it cannot seed reproducible data.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    return np.random.default_rng([int(seed), *(zlib.crc32(p.encode()) for p in parts)])


def _str_list(value: str | Iterable[str] | None, what: str) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [value]
    out = [str(v) for v in value]  # also turns OmegaConf ListConfig into a list
    if not out:
        raise ValueError(f"{what} must not be empty")
    return out


def _categories(categories: Iterable[str] | None) -> list[str]:
    cats = _str_list(categories, "categories") or list(CATEGORIES)
    bad = [c for c in cats if c not in CATEGORIES]
    if bad:
        raise ValueError(f"unknown categories {bad}; expected some of {list(CATEGORIES)}")
    if len(set(cats)) != len(cats):
        raise ValueError(f"categories contain duplicates: {cats}")
    return cats


def _positive(value: int, what: str) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{what} must be an int >= 1, got {value!r}")
    return int(value)


def _resolve_shared(sub: Sequence[str], root: str | os.PathLike | None, who: str) -> Path:
    from normalstitch.io import shared_data_dir

    if root is not None:
        folder = Path(root).expanduser()
        if not folder.is_dir():
            raise ValueError(f"{who}: root {str(folder)!r} is not a folder")
        return folder
    shared = shared_data_dir()
    folder = None if shared is None else shared.joinpath(*sub)
    if folder is None or not folder.is_dir():
        raise ValueError(
            f"{who}: no data folder given and {'/'.join(['<shared data>', *sub])} is not there "
            f"(shared data dir: {shared}). Pass root=<folder>, or set NORMALSTITCH_SHARED_DATA "
            "to the folder that holds meshes/ and pcpnet/."
        )
    return folder
