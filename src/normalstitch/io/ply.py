"""PLY point clouds through ``plyfile`` (ascii and binary; mesh PLYs give their vertices)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement, PlyListProperty

from normalstitch.io.cloud import FileFormat, FileRecord, PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.io.fields import COORDINATE_AND_NORMAL_FIELDS, field_columns, retyped_fields
from normalstitch.utils.atomic import atomic_write

log = logging.getLogger(__name__)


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
        ply = PlyData.read(str(path), mmap=False)
    except Exception as err:  # plyfile raises PlyParseError, ValueError, EOFError, ...
        raise library_error(path, "PLY file", err) from err
    _check_counts(path, ply)
    return ply


def _check_counts(path: Path, ply: PlyData) -> None:
    """Refuses data beyond what the header's element counts declare.

    plyfile reads exactly the declared rows and ignores the rest, so a header that
    understates its vertex count would drop points silently (and an in-place run would make
    the loss permanent). Binary: the body's size against the bytes the read rows take;
    ASCII: the data lines against the declared rows.

    Raises:
        PointCloudError: naming the declared count and what the file holds.
    """
    with open(path, "rb") as handle:
        head = handle.read(1 << 16)
    end = head.find(b"end_header")
    if end < 0:
        return  # plyfile parsed it; nothing to compare against
    body_start = head.index(b"\n", end) + 1
    size = path.stat().st_size
    declared = {el.name: el.count for el in ply.elements}
    vertices = declared.get("vertex", 0)
    if ply.text:
        with open(path, "rb") as handle:
            handle.seek(body_start)
            lines = sum(1 for line in handle if line.strip())
        rows = sum(declared.values())
        if lines > rows:
            raise io_error(path, f"the header declares {vertices} vertices ({rows} rows in all) "
                                 f"but the file holds {lines} data lines",
                           "Fix the element count in the header (or re-export the file).")
        return
    used = 0
    for el in ply.elements:
        data = el.data
        for prop in el.properties:
            column = data[prop.name]
            if isinstance(prop, PlyListProperty):
                lengths = np.fromiter((len(row) for row in column), dtype=np.int64, count=len(column))
                used += len(column) * np.dtype(prop.len_dtype).itemsize
                used += int(lengths.sum()) * np.dtype(prop.val_dtype).itemsize
            else:
                used += len(column) * np.dtype(prop.val_dtype).itemsize
    extra = size - body_start - used
    row_bytes = sum(np.dtype(p.val_dtype).itemsize for p in ply["vertex"].properties
                    if not isinstance(p, PlyListProperty)) if "vertex" in declared else 0
    if extra > 0 and row_bytes and extra % row_bytes == 0:
        raise io_error(path, f"the header declares {vertices} vertices but the file holds "
                             f"{extra} bytes beyond the declared data ({extra // row_bytes} "
                             "more vertex rows)",
                       "Fix the element count in the header (or re-export the file).")
    if extra > 0:  # not whole rows: trailing padding (a newline some writers add)
        log.warning("%s: %d bytes after the declared elements are not whole rows; ignored",
                    path, extra)


def read_ply_cloud(path: str | os.PathLike) -> PointCloud:
    """Reads the ``vertex`` element of a PLY: x, y, z and optional nx, ny, nz.

    The parsed ``PlyData`` (every vertex property, other elements such as faces, comments,
    text/binary and byte order) is kept in ``record`` for :func:`write_ply_like`.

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
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      record=FileRecord(PLY, ply), source=points64)


def ply_attributes(ply: PlyData) -> dict[str, np.ndarray]:
    """The scalar vertex properties of a PLY except coordinates and normals (e.g. red,
    green, blue, quality), in the file's dtypes; list properties are skipped."""
    vertex = ply["vertex"]
    return {
        p.name: np.asarray(vertex[p.name])
        for p in vertex.properties
        if p.name not in COORDINATE_AND_NORMAL_FIELDS and not isinstance(p, PlyListProperty)
    }


def ply_list_properties(ply: PlyData) -> list[str]:
    """Names of the vertex list properties (several values per vertex), which only a PLY
    output can hold."""
    return [p.name for p in ply["vertex"].properties if isinstance(p, PlyListProperty)]


def warn_list_properties_left_out(path: Path, ply: PlyData, suffix: str) -> None:
    """Warns that the vertex list properties of ``ply`` stay behind when its attributes go
    to a ``suffix`` file (any other format), so that their loss is not silent."""
    lists = ply_list_properties(ply)
    if lists:
        log.warning("%s: PLY list properties %s hold several values per vertex, which %s "
                    "cannot store per point: left out", path, ", ".join(lists), suffix)


def write_ply_like(path: str | os.PathLike, ply: PlyData, normals: np.ndarray | None,
                   fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes the PLY that was read, with ``nx ny nz`` (and fields) as vertex properties.

    Every vertex property keeps its values and type (float64 coordinates stay double),
    every other element (faces, edges, ...) is written as read, and so are the comments,
    ``obj_info``, text/binary format and byte order. Properties the file has already are
    overwritten in their own type, except integer ones given float values (``nx`` as
    ``char``), which become float (with a warning); new ones are appended. ``ply`` is not
    modified.

    Args:
        path: destination ``.ply``.
        ply: the ``PlyData`` of :func:`read_ply_cloud` (``cloud.record.data``).
        normals: (N, 3) for its N vertices, or None.
        fields: name -> (N,) per-vertex values to add (e.g. ``confidence``), or None.
    """
    vertex = ply["vertex"]
    columns = field_columns(normals, fields, ("nx", "ny", "nz"))
    existing = {name: vertex.data.dtype[name] for name in vertex.data.dtype.names}
    retyped = set(retyped_fields(existing, columns, str(path)))
    descr = [(name, _ply_dtype(columns[name].dtype)) if name in retyped else (name, *rest)
             for name, *rest in vertex.data.dtype.descr]
    dtype = descr + [
        (name, _ply_dtype(values.dtype)) for name, values in columns.items()
        if name not in vertex.data.dtype.names
    ]
    data = np.empty(vertex.count, dtype=dtype)
    for name in vertex.data.dtype.names:
        data[name] = vertex.data[name]
    for name, values in columns.items():
        data[name] = values
    lists = [p for p in vertex.properties if isinstance(p, PlyListProperty)]
    new_vertex = PlyElement.describe(
        data, "vertex", comments=list(vertex.comments),
        len_types={p.name: p.len_dtype for p in lists},
        val_types={p.name: p.val_dtype for p in lists},
    )
    elements = [new_vertex if e.name == "vertex" else e for e in ply.elements]
    out = PlyData(elements, text=ply.text, byte_order=ply.byte_order,
                  comments=list(ply.comments), obj_info=list(ply.obj_info))
    with atomic_write(path, "wb") as handle:
        out.write(handle)


def ply_vertices(path: str | os.PathLike) -> tuple[PlyData, np.ndarray]:
    """The parsed file and its (V, 3) float64 vertex coordinates (for ``read_mesh``)."""
    ply = load_ply(path)
    vertex = _vertex_element(ply, path)
    return ply, np.stack([np.asarray(vertex[c], dtype=np.float64) for c in "xyz"], axis=1)


def write_ply(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None,
              double: bool = False, fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes binary little-endian PLY with x, y, z[, nx, ny, nz, fields], atomically.

    Args:
        path: destination ``.ply``.
        points: (N, 3) coordinates.
        normals: (N, 3) or None (always float32).
        double: coordinates as PLY ``double`` (float64) instead of ``float``.
        fields: name -> (N,) or (N, C) per-vertex values (another format's attributes, a
            confidence), each in its own type (64-bit integers, which PLY lacks, as
            double); None for none.
    """
    coord = "<f8" if double else "<f4"
    columns = {c: points[:, i] for i, c in enumerate("xyz")}
    columns.update(field_columns(normals, fields, ("nx", "ny", "nz")))
    dtype = [(c, coord) for c in "xyz"] + [
        (name, _ply_dtype(values.dtype)) for name, values in columns.items() if name not in ("x", "y", "z")
    ]
    data = np.empty(points.shape[0], dtype=dtype)
    for name, values in columns.items():
        data[name] = values
    ply = PlyData([PlyElement.describe(data, "vertex")], text=False, byte_order="<")
    with atomic_write(path, "wb") as handle:
        ply.write(handle)


def _ply_dtype(dtype: np.dtype) -> str:
    """The little-endian PLY scalar type of a numpy dtype (PLY has no 64-bit integers and
    no float16: those become double and float; bool becomes uchar)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "u1"
    if dtype.kind in "iu" and dtype.itemsize == 8:
        return "<f8"
    if dtype.kind == "f" and dtype.itemsize < 4:
        return "<f4"
    if dtype.kind not in "iuf":
        raise ValueError(f"PLY cannot store a property of dtype {dtype}")
    return dtype.newbyteorder("<").str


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


def _vertex_count(ply: PlyData) -> int:
    return int(ply["vertex"].count)


#: PLY for the registry: the vertex element read and written; ``like=`` keeps every other
#: element, comment and encoding.
PLY = FileFormat(
    name="ply", read_suffixes=(".ply",), write_suffixes=(".ply",), read=read_ply_cloud,
    write=write_ply, write_like=write_ply_like, attributes=ply_attributes, rows=_vertex_count,
    warn_left_out=warn_list_properties_left_out,
)
