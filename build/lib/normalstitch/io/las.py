"""LAS/LAZ through laspy (LAZ needs the lazrs backend); always recentred in float64."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.utils.atomic import atomic_path

_NORMAL_DIMS = ("nx", "ny", "nz")


def read_las(path: str | os.PathLike) -> PointCloud:
    """Reads x, y, z (scaled, float64) and optional ``nx ny nz`` extra dimensions.

    Airborne coordinates (e.g. 637000.00 m with cm resolution) do not fit float32, so the
    bounding-box centre is always subtracted in float64 and stored in ``offset``.

    Raises:
        PointCloudError: missing/corrupt file, missing LAZ backend, or no points.
    """
    import laspy

    path = Path(path)
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    try:
        las = laspy.read(str(path))
        points64 = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
        names = set(las.point_format.extra_dimension_names)
        normals = None
        if set(_NORMAL_DIMS) <= names:
            normals = np.stack([np.asarray(las[d], dtype=np.float32) for d in _NORMAL_DIMS], 1)
    except Exception as err:  # laspy raises LaspyException, ValueError, lazrs errors, ...
        # LAZ decoding needs the lazrs backend (`laspy[lazrs]`); laspy names it if missing
        raise library_error(path, "LAS/LAZ file", err) from err
    if points64.shape[0] == 0:
        raise io_error(path, "the file contains no points", "Give a non-empty file.")
    points, offset = to_float32_points(points64, recenter=True)
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset)


def write_las(path: str | os.PathLike, points64: np.ndarray, normals: np.ndarray | None) -> None:
    """Writes LAS/LAZ (point format 0) with float32 ``nx ny nz`` extra dims, atomically.

    The integer grid is anchored at the bounding-box minimum with the finest power-of-ten
    scale (at most 1e-6) that keeps the extent inside int32.

    Args:
        path: destination ``.las`` or ``.laz``.
        points64: (N, 3) absolute float64 coordinates.
        normals: (N, 3) or None.
    """
    import laspy

    lo, hi = points64.min(axis=0), points64.max(axis=0)
    extent = float(np.max(hi - lo))
    scale = max(1e-6, 10.0 ** np.ceil(np.log10(max(extent, 1e-12) / 2.0e9)))
    header = laspy.LasHeader(point_format=0, version="1.4")
    header.offsets = lo
    header.scales = np.full(3, scale)
    if normals is not None:
        header.add_extra_dims(
            [laspy.ExtraBytesParams(name=d, type=np.float32) for d in _NORMAL_DIMS]
        )
    las = laspy.LasData(header)
    las.x, las.y, las.z = points64[:, 0], points64[:, 1], points64[:, 2]
    if normals is not None:
        for i, d in enumerate(_NORMAL_DIMS):
            las[d] = normals[:, i].astype(np.float32)
    with atomic_path(path) as tmp:
        las.write(str(tmp))
