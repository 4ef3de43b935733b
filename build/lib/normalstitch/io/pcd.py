"""PCD (ascii, binary, binary_compressed) through pypcd4."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.utils.atomic import atomic_path

# PCL's field names for normals
_NORMAL_FIELDS = ("normal_x", "normal_y", "normal_z")


def read_pcd(path: str | os.PathLike) -> PointCloud:
    """Reads x, y, z and optional ``normal_x normal_y normal_z`` of a PCD file.

    Organised clouds (``HEIGHT > 1``) are returned flattened row-major, NaN pixels
    included, so that row ``i`` is pixel ``(i // WIDTH, i % WIDTH)``.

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
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset)


def write_pcd(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None,
              double: bool = False) -> None:
    """Writes a binary PCD with x, y, z[, normal_x, normal_y, normal_z], atomically.

    Args:
        path: destination ``.pcd``.
        points: (N, 3) coordinates.
        normals: (N, 3) or None (always ``F 4``).
        double: coordinates as ``F 8`` (float64) instead of ``F 4``.
    """
    import pypcd4

    coord = np.float64 if double else np.float32
    fields: tuple[str, ...] = ("x", "y", "z")
    types = [coord] * 3
    # one table per dtype would be needed for mixed fields; float64 holds float32 exactly
    columns = [np.asarray(points, dtype=np.float64)]
    if normals is not None:
        fields += _NORMAL_FIELDS
        types += [np.float32] * 3
        columns.append(np.asarray(normals, dtype=np.float32).astype(np.float64))
    table = np.concatenate(columns, axis=1)
    pcd = pypcd4.PointCloud.from_points(table, fields, tuple(types))
    with atomic_path(path) as tmp:
        pcd.save(tmp, encoding=pypcd4.Encoding.BINARY)
