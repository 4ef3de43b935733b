"""On-disk cache of generated clouds (``.npz``), keyed by a hash of everything that made them.

A cache file is trusted only if it loads, its stored key equals the requested key and its
arrays pass :class:`~normalstitch.data.shapes.Shape` validation; anything else (truncated
file, foreign file, old format) is regenerated and overwritten. Writes are atomic, so a
crash never leaves a half-written file under the final name.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from normalstitch.data.shapes import Shape
from normalstitch.utils.atomic import atomic_path

logger = logging.getLogger(__name__)

#: Bump whenever generation code changes its output for the same parameters, so that old
#: cache files stop matching.
CACHE_VERSION = 1

_ARRAYS = ("points", "normals", "eval_idx")
_STRINGS = ("name", "category", "base_name", "key")


def cache_key(params: Mapping[str, Any]) -> str:
    """Hex SHA-256 of the parameters (canonical JSON, sorted keys) plus :data:`CACHE_VERSION`.

    Args:
        params: JSON-serialisable description of how a cloud was generated.

    Returns:
        64 hex characters.
    """
    payload = {"cache_version": CACHE_VERSION, **dict(params)}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (Path, os.PathLike)):
        return os.fspath(value)
    raise TypeError(f"cache_key: cannot hash parameter value {value!r} of type {type(value)}")


def cache_path(cache_dir: str | os.PathLike, name: str, key: str) -> Path:
    """File of a cached cloud: ``<cache_dir>/<name>-<key prefix>.npz`` (name made file-safe)."""
    safe = re.sub(r"[^A-Za-z0-9._+-]", "_", name)[:80]
    return Path(cache_dir) / f"{safe}-{key[:24]}.npz"


def save_shape(path: str | os.PathLike, shape: Shape, key: str) -> None:
    """Writes ``shape`` and its key to ``path`` atomically."""
    with atomic_path(path) as tmp:
        np.savez(
            tmp,
            points=shape.points,
            normals=shape.normals,
            eval_idx=shape.eval_idx,
            name=np.array(shape.name),
            category=np.array(shape.category),
            base_name=np.array(shape.base_name),
            key=np.array(key),
        )


def load_shape(path: str | os.PathLike, key: str) -> Shape | None:
    """Reads a cached shape, or ``None`` when it is missing, unreadable or not for ``key``."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                logger.warning("cache file %s holds another key; regenerating it", path)
                return None
            return Shape(
                name=str(data["name"]),
                category=str(data["category"]),
                points=data["points"],
                normals=data["normals"],
                eval_idx=data["eval_idx"],
                base_name=str(data["base_name"]),
            )
    except Exception as err:  # noqa: BLE001 - any failure means "do not trust this file"
        logger.warning("cache file %s is unreadable (%s); regenerating it", path, err)
        return None


def cached_shape(
    cache_dir: str | os.PathLike | None,
    name: str,
    params: Mapping[str, Any],
    make: Callable[[], Shape],
) -> Shape:
    """Returns the cached shape for ``params``, or makes, stores and returns it.

    Args:
        cache_dir: the cache folder, or None to disable caching (always ``make()``).
        name: shape name, used only to make the file name readable.
        params: everything that determines the cloud (hashed by :func:`cache_key`).
        make: builds the shape on a miss.

    Returns:
        The shape.
    """
    if cache_dir is None:
        return make()
    key = cache_key(params)
    path = cache_path(cache_dir, name, key)
    shape = load_shape(path, key)
    if shape is None:
        shape = make()
        save_shape(path, shape, key)
    return shape
