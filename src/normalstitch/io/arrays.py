"""NumPy containers: ``.npy`` ((N, 3) or (N, 6)) and ``.npz`` (``points``[, ``normals``, ``offset``])."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import COLUMNS, FileFormat, FileRecord, PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.checks import rows_of_three_problem

log = logging.getLogger(__name__)


def read_npy(path: str | os.PathLike) -> PointCloud:
    """Reads an (N, 3) points or (N, 6) points+normals array (``allow_pickle=False``).

    Raises:
        PointCloudError: unreadable file, wrong shape, non-numeric dtype, or no rows.
    """
    path = Path(path)
    array = _load(path)
    return _split(path, array, "array")


def read_npz(path: str | os.PathLike) -> PointCloud:
    """Reads ``points`` (N, 3), optional ``normals`` (N, 3) and optional ``offset`` (3,).

    Raises:
        PointCloudError: unreadable file, missing ``points`` key, wrong shapes, no rows.
    """
    path = Path(path)
    archive = _load(path)
    if isinstance(archive, np.ndarray):
        raise io_error(path, "is a single .npy array, not an .npz archive", "Rename it to .npy.")
    try:
        keys = list(archive.keys())
        if "points" not in keys:
            raise io_error(
                path,
                f"the archive has no 'points' array (keys: {keys})",
                "Save it with np.savez(path, points=..., normals=...).",
            )
        points = _numeric(path, archive["points"], "points")
        normals = _numeric(path, archive["normals"], "normals") if "normals" in keys else None
        stored_offset = archive["offset"] if "offset" in keys else None
        others = {key: archive[key] for key in keys if key not in NPZ_RESERVED_KEYS}
    finally:
        archive.close()
    problem = rows_of_three_problem(points, "'points'")
    if problem:
        raise io_error(
            path,
            problem,
            "Store points as an (N, 3) array.",
        )
    if points.shape[0] == 0:
        raise io_error(path, "the file contains no points", "Give a non-empty file.")
    if normals is not None and normals.shape != points.shape:
        raise io_error(
            path,
            f"'normals' has shape {normals.shape} but 'points' has {points.shape}",
            "Store one (N, 3) normal per point.",
        )
    if stored_offset is not None and np.asarray(stored_offset).size != 3:
        raise io_error(path, f"'offset' has shape {np.asarray(stored_offset).shape}, expected (3,)",
                       "Store one (x, y, z) translation, or none.")
    if stored_offset is not None and not np.issubdtype(np.asarray(stored_offset).dtype, np.number):
        raise io_error(path, f"'offset' has non-numeric dtype {np.asarray(stored_offset).dtype}",
                       "Store a float array.")
    pts, offset = to_float32_points(points)
    source = points
    if stored_offset is not None:
        offset = offset + np.asarray(stored_offset, dtype=np.float64).reshape(3)
        source = points + np.asarray(stored_offset, dtype=np.float64).reshape(3)
    # every other per-point array (colors, intensity, ...) rides along as attributes
    per_point = {key: value for key, value in others.items()
                 if value.ndim in (1, 2) and value.shape[0] == points.shape[0]
                 and (np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_)}
    left = sorted(set(others) - set(per_point))
    if left:
        log.warning("%s: arrays %s are not one numeric row per point; not carried to the output",
                    path, ", ".join(left))
    record = FileRecord(COLUMNS, {k.removesuffix("_field"): v for k, v in per_point.items()}) \
        if per_point else None
    return PointCloud(points=pts, normals=normals, path=str(path), offset=offset, source=source,
                      record=record)


def write_npy(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None,
              double: bool = False) -> None:
    """Writes (N, 3) or (N, 6) atomically: float32, or float64 with ``double`` (one array
    holds one dtype, so the normals are widened with the coordinates)."""
    dtype = np.float64 if double else np.float32
    table = np.asarray(points, dtype=np.float64)
    if normals is not None:
        table = np.concatenate([table, np.asarray(normals, dtype=np.float32)], axis=1)
    with atomic_write(path, "wb") as handle:
        np.save(handle, table.astype(dtype))


NPZ_RESERVED_KEYS = ("points", "normals", "offset")


def write_npz(
    path: str | os.PathLike,
    points: np.ndarray,
    normals: np.ndarray | None,
    offset: np.ndarray | None = None,
    fields: dict[str, np.ndarray] | None = None,
) -> None:
    """Writes ``points`` (float32, or float64 as given), ``normals`` and a non-zero ``offset``
    (float64), atomically.

    ``fields`` (name -> (N,) or (N, C), e.g. another format's attributes or a confidence)
    are stored under their own names, in their own dtypes; a name that is one of
    :data:`NPZ_RESERVED_KEYS` is stored as ``<name>_field``.
    """
    points = np.asarray(points)
    # float64 points are kept (the writer passes them only when float32 would move them)
    arrays: dict[str, np.ndarray] = {
        "points": points if points.dtype == np.float64 else points.astype(np.float32)}
    if normals is not None:
        arrays["normals"] = np.asarray(normals, dtype=np.float32)
    if offset is not None and np.any(offset != 0):
        arrays["offset"] = np.asarray(offset, dtype=np.float64)
    for name, values in (fields or {}).items():
        arrays[f"{name}_field" if name in NPZ_RESERVED_KEYS else name] = np.asarray(values)
    with atomic_write(path, "wb") as handle:
        np.savez(handle, **arrays)


def _write_npy_cloud(path: Path, points: np.ndarray, normals: np.ndarray | None, *,
                     double: bool, fields: dict[str, np.ndarray]) -> None:
    """:func:`write_npy` as the registry calls writers (``fields`` come empty: an ``.npy``
    has bare columns, and ``write_point_cloud`` says what it leaves out)."""
    write_npy(path, points, normals, double=double)


def _write_npz_cloud(path: Path, points: np.ndarray, normals: np.ndarray | None, *,
                     double: bool, fields: dict[str, np.ndarray]) -> None:
    """:func:`write_npz` as the registry calls writers."""
    # absolute coordinates in the narrowest exact dtype, no offset: they read back as is
    write_npz(path, points.astype(np.float64 if double else np.float32), normals, None, fields)


def _load(path: Path) -> np.ndarray | np.lib.npyio.NpzFile:
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as err:  # np.load raises ValueError, EOFError, zipfile.BadZipFile, ...
        raise library_error(path, "NumPy file", err) from err


def _numeric(path: Path, array: np.ndarray, name: str) -> np.ndarray:
    if not np.issubdtype(array.dtype, np.number):
        raise io_error(path, f"{name} has non-numeric dtype {array.dtype}", "Store a float array.")
    return np.asarray(array, dtype=np.float64)


def _split(path: Path, array: np.ndarray, name: str) -> PointCloud:
    if not isinstance(array, np.ndarray):
        raise io_error(path, "is an .npz archive, not a single array", "Rename it to .npz.")
    array = _numeric(path, array, name)
    if array.ndim != 2 or array.shape[1] not in (3, 6):
        raise io_error(
            path,
            f"{name} has shape {array.shape}, expected (N, 3) or (N, 6)",
            "Store points, or points and normals, as columns.",
        )
    if array.shape[0] == 0:
        raise io_error(path, "the file contains no points", "Give a non-empty file.")
    points, offset = to_float32_points(array[:, :3])
    normals = array[:, 3:6] if array.shape[1] == 6 else None
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      source=array[:, :3])


#: ``.npy`` for the registry: one (N, 3) or (N, 6) array, no named fields.
def npy_header_count(path: Path) -> int:
    """The row count of an ``.npy`` header (the array is memory-mapped, not read)."""
    return int(np.load(path, mmap_mode="r", allow_pickle=False).shape[0])


NPY = FileFormat(name="npy", read_suffixes=(".npy",), write_suffixes=(".npy",), read=read_npy,
                 write=_write_npy_cloud, named_fields=False, count=npy_header_count)
#: ``.npz`` for the registry: ``points``, ``normals``, ``offset`` and every field as a key;
#: its other per-point arrays are read as :data:`~normalstitch.io.cloud.COLUMNS` records.
NPZ = FileFormat(name="npz", read_suffixes=(".npz",), write_suffixes=(".npz",), read=read_npz,
                 write=_write_npz_cloud)
