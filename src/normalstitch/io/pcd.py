"""PCD (ascii, binary, binary_compressed) through pypcd4."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import FileFormat, FileRecord, PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.io.fields import COORDINATE_AND_NORMAL_FIELDS, field_columns, retyped_fields
from normalstitch.utils.atomic import atomic_path

log = logging.getLogger(__name__)

#: PCL's field names for normals
_NORMAL_FIELDS = ("normal_x", "normal_y", "normal_z")


def _check_counts(path: Path, meta) -> None:
    """Refuses a header whose POINTS disagrees with WIDTH x HEIGHT, or that declares fewer
    points than a binary body holds (pypcd4 reads the declared rows and ignores the rest, so
    the loss would be silent).

    Raises:
        PointCloudError: naming both counts.
    """
    declared = int(meta.points)
    if int(meta.width) * int(meta.height) != declared:
        raise io_error(path, f"WIDTH x HEIGHT = {meta.width} x {meta.height} = "
                             f"{int(meta.width) * int(meta.height)} but POINTS is {declared}",
                       "Fix the header so that WIDTH x HEIGHT equals POINTS.")
    with open(path, "rb") as handle:
        raw = handle.read()
    at = raw.find(b"\nDATA ")
    if at < 0:
        return
    line_end = raw.index(b"\n", at + 1) if raw.find(b"\n", at + 1) >= 0 else len(raw)
    encoding = raw[at + 6:line_end].strip().decode("ascii", "replace").lower()
    if encoding not in ("binary", "binary_compressed"):
        return  # ascii: rows are counted against the header by the reader below
    row = sum(int(size) * int(count) for size, count in zip(meta.size, meta.count))
    body = line_end + 1
    if encoding == "binary":
        extra = len(raw) - body - declared * row
    else:
        # binary_compressed: uint32 compressed size, uint32 uncompressed size, LZF data
        uncompressed = int(np.frombuffer(raw[body + 4:body + 8], dtype="<u4")[0]) \
            if len(raw) >= body + 8 else 0
        extra = uncompressed - declared * row
    if row and extra >= row and extra % row == 0:
        raise io_error(path, f"the header declares {declared} points but the {encoding} data "
                             f"holds {declared + extra // row}",
                       "Fix POINTS (and WIDTH/HEIGHT) in the header.")
    if extra > 0:
        # not whole rows: padding some writers leave (e.g. biwi_face.pcd: 3,918 bytes)
        log.warning("%s: %d bytes after the %d declared points are not whole rows; ignored",
                    path, extra, declared)


def read_pcd(path: str | os.PathLike) -> PointCloud:
    """Reads x, y, z and optional ``normal_x normal_y normal_z`` of a PCD file.

    Organised clouds (``HEIGHT > 1``) are returned flattened row-major, NaN pixels
    included, so that row ``i`` is pixel ``(i // WIDTH, i % WIDTH)``. The parsed
    ``pypcd4.PointCloud`` (every field, ``WIDTH``/``HEIGHT``, ``VIEWPOINT``, encoding) is
    kept in ``record`` for :func:`write_pcd_like`.

    Raises:
        PointCloudError: missing/corrupt file, no x/y/z fields, or no points.
    """
    import pypcd4

    path = Path(path)
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    try:
        pcd = pypcd4.PointCloud.from_path(path)
        fields = tuple(pcd.fields)
    except Exception as err:  # pypcd4 raises struct/lzf/index/value errors on damaged files
        raise library_error(path, "PCD file", err) from err
    if not {"x", "y", "z"} <= set(fields):
        raise io_error(
            path, f"PCD has no x/y/z fields (fields: {fields})", "Give a PCD with x, y, z fields."
        )
    _check_counts(path, pcd.metadata)
    points64 = pcd.numpy(("x", "y", "z")).astype(np.float64)
    normals = None
    if set(_NORMAL_FIELDS) <= set(fields):
        normals = pcd.numpy(_NORMAL_FIELDS).astype(np.float32)
    if points64.shape[0] == 0:
        raise io_error(path, "the file contains no points", "Give a non-empty file.")
    # pypcd4 reads whatever whole rows a binary file holds: a file cut at a row boundary
    # would otherwise load silently with fewer points than its header declares.
    declared = int(pcd.metadata.points)
    if points64.shape[0] != declared:
        raise io_error(
            path,
            f"the header declares {declared} points but the data holds {points64.shape[0]} "
            "(truncated file?)",
            "Re-export or re-copy the file.",
        )
    points, offset = to_float32_points(points64)
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      record=FileRecord(PCD, pcd), source=points64)


def pcd_attributes(pcd) -> dict[str, np.ndarray]:
    """Every field of a ``pypcd4.PointCloud`` except coordinates and normals.

    Returns:
        name -> (N,) array, or (N, COUNT) for fields with ``COUNT > 1``, in the file's
        dtypes (PCL's packed ``rgb`` stays the float32 it is stored as).
    """
    meta = pcd.metadata
    data = pcd.pc_data
    out: dict[str, np.ndarray] = {}
    for name, count in zip(meta.fields, meta.count):
        if name in COORDINATE_AND_NORMAL_FIELDS or name.startswith("#$%&~~"):
            continue  # "#$%&~~..." is pypcd4's name for PCL's "_" padding fields
        if count == 1:
            out[name] = np.asarray(data[name])
        else:
            out[name] = np.stack([np.asarray(data[f"{name}__{i:04d}"]) for i in range(count)], 1)
    return out


def write_pcd_like(path: str | os.PathLike, pcd, normals: np.ndarray | None,
                   fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes the PCD that was read, with ``normal_x normal_y normal_z`` (and fields) added.

    Every field keeps its bytes (packed ``rgb``, NaN pixels), ``WIDTH``/``HEIGHT`` of an
    organised cloud, ``VIEWPOINT``, ``VERSION`` and the data encoding (``binary_compressed``
    stays compressed). Fields the file already has are overwritten in their own type (integer ones
    given float values, e.g. ``normal_x`` as ``I 1``, become ``F 4``, with a warning);
    new ones are appended as ``F 4`` (float) or their integer type. ``pcd`` is not modified.

    Args:
        path: destination ``.pcd``.
        pcd: the ``pypcd4.PointCloud`` of :func:`read_pcd` (``cloud.record.data``).
        normals: (N, 3) for its N points, or None.
        fields: name -> (N,) per-point values to add (e.g. ``confidence``), or None.
    """
    import pypcd4

    meta = pcd.metadata
    columns = field_columns(normals, fields, _NORMAL_FIELDS)
    names, sizes = list(meta.fields), list(meta.size)
    types, counts = list(meta.type), list(meta.count)
    existing = {name: pcd.pc_data.dtype[name] for name in pcd.pc_data.dtype.names}
    for name in retyped_fields(existing, columns, str(path)):
        i = names.index(name)
        types[i], sizes[i] = _pcd_type(columns[name].dtype)
    for name, values in columns.items():
        if name not in names:
            code, size = _pcd_type(values.dtype)
            names.append(name)
            sizes.append(size)
            types.append(code)
            counts.append(1)
    out_meta = meta.derive(fields=tuple(names), size=tuple(sizes), type=tuple(types),
                           count=tuple(counts))
    data = np.empty(pcd.pc_data.shape[0], dtype=out_meta.build_dtype())
    for name in pcd.pc_data.dtype.names:
        data[name] = pcd.pc_data[name]
    for name, values in columns.items():
        data[name] = values
    with atomic_path(path) as tmp:
        pypcd4.PointCloud(out_meta, data).save(tmp, encoding=meta.data)


def _pcd_type(dtype: np.dtype) -> tuple[str, int]:
    """PCD ``TYPE``/``SIZE`` of a numpy dtype (bool as ``U 1``, float16 widened to ``F 4``)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "U", 1
    if dtype.kind == "f":
        return "F", max(4, dtype.itemsize)
    if dtype.kind in "iu":
        return ("I" if dtype.kind == "i" else "U"), dtype.itemsize
    raise ValueError(f"PCD cannot store a field of dtype {dtype}")


def write_pcd(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None,
              double: bool = False, fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes a binary PCD with x, y, z[, normal_x, normal_y, normal_z, fields], atomically.

    Args:
        path: destination ``.pcd``.
        points: (N, 3) coordinates.
        normals: (N, 3) or None (always ``F 4``).
        double: coordinates as ``F 8`` (float64) instead of ``F 4``.
        fields: name -> (N,) or (N, C) per-point values (e.g. another format's
            attributes, a confidence), each in its own type; None for none.
    """
    import pypcd4

    coord = np.dtype(np.float64 if double else np.float32)
    columns = {c: np.asarray(points[:, i], dtype=coord) for i, c in enumerate("xyz")}
    columns.update(field_columns(normals, fields, _NORMAL_FIELDS))
    typed = [(name, *_pcd_type(values.dtype)) for name, values in columns.items()]
    meta = pypcd4.MetaData(
        fields=tuple(t[0] for t in typed), type=tuple(t[1] for t in typed),
        size=tuple(t[2] for t in typed), count=(1,) * len(typed),
        points=int(points.shape[0]), width=int(points.shape[0]), height=1,
        data=pypcd4.Encoding.BINARY,
    )
    data = np.empty(points.shape[0], dtype=meta.build_dtype())
    for name, values in columns.items():
        data[name] = values
    with atomic_path(path) as tmp:
        pypcd4.PointCloud(meta, data).save(tmp, encoding=pypcd4.Encoding.BINARY)


def _point_count(pcd) -> int:
    return int(pcd.pc_data.shape[0])


#: PCD for the registry: ``like=`` keeps every field, the organised layout and encoding.
PCD = FileFormat(
    name="pcd", read_suffixes=(".pcd",), write_suffixes=(".pcd",), read=read_pcd,
    write=write_pcd, write_like=write_pcd_like, attributes=pcd_attributes, rows=_point_count,
)
