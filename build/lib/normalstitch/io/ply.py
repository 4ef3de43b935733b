"""PLY point clouds through ``plyfile`` (ascii and binary; mesh PLYs give their vertices)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from normalstitch.io.cloud import PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.utils.atomic import atomic_write


def load_ply(path: str | os.PathLike) -> PlyData:
    """Parses a PLY file fully into memory, wrapping every parser failure.

    ``mmap=False`` so that a truncated binary body fails here, with the file name, rather
    than later when a lazily mapped array is touched.

    Raises:
        PointCloudError: missing, truncated or malformed file.
    """
    path = Path(path)
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    try:
        return PlyData.read(str(path), mmap=False)
    except Exception as err:  # plyfile raises PlyParseError, ValueError, EOFError, ...
        raise library_error(path, "PLY file", err) from err


def read_ply_cloud(path: str | os.PathLike) -> PointCloud:
    """Reads the ``vertex`` element of a PLY: x, y, z and optional nx, ny, nz.

    Args:
        path: ``.ply`` file (point cloud or mesh; faces are ignored here, see ``read_mesh``).

    Returns:
        The cloud; see :class:`PointCloud` for ``offset``.

    Raises:
        PointCloudError: unreadable file, no ``vertex`` element, missing x/y/z, no vertices.
    """
    ply = load_ply(path)
    vertex = _vertex_element(ply, path)
    names = {p.name for p in vertex.properties}
    points64 = np.stack([np.asarray(vertex[c], dtype=np.float64) for c in "xyz"], axis=1)
    normals = None
    if {"nx", "ny", "nz"} <= names:
        normals = np.stack(
            [np.asarray(vertex[c], dtype=np.float32) for c in ("nx", "ny", "nz")], 1
        )
    points, offset = to_float32_points(points64)
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset)


def ply_vertices(path: str | os.PathLike) -> tuple[PlyData, np.ndarray]:
    """The parsed file and its (V, 3) float64 vertex coordinates (for ``read_mesh``)."""
    ply = load_ply(path)
    vertex = _vertex_element(ply, path)
    return ply, np.stack([np.asarray(vertex[c], dtype=np.float64) for c in "xyz"], axis=1)


def write_ply(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None,
              double: bool = False) -> None:
    """Writes binary little-endian PLY with x, y, z[, nx, ny, nz], atomically.

    Args:
        path: destination ``.ply``.
        points: (N, 3) coordinates.
        normals: (N, 3) or None (always float32).
        double: coordinates as PLY ``double`` (float64) instead of ``float``.
    """
    coord = "<f8" if double else "<f4"
    fields = [("x", coord), ("y", coord), ("z", coord)]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    data = np.empty(points.shape[0], dtype=fields)
    for i, c in enumerate("xyz"):
        data[c] = points[:, i]
    if normals is not None:
        for i, c in enumerate(("nx", "ny", "nz")):
            data[c] = normals[:, i]
    ply = PlyData([PlyElement.describe(data, "vertex")], text=False, byte_order="<")
    with atomic_write(path, "wb") as handle:
        ply.write(handle)


def _vertex_element(ply: PlyData, path: str | os.PathLike) -> PlyElement:
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise io_error(
            path,
            f"PLY has no 'vertex' element (elements: {names})",
            "Give a PLY point cloud or mesh.",
        )
    vertex = ply["vertex"]
    props = {p.name for p in vertex.properties}
    if not {"x", "y", "z"} <= props:
        raise io_error(
            path,
            f"PLY vertices lack x/y/z (properties: {sorted(props)})",
            "Give vertices with x, y, z properties.",
        )
    if vertex.count == 0:
        raise io_error(path, "the file contains no points", "Give a non-empty file.")
    return vertex
