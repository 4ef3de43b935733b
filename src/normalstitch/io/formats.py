"""Suffix dispatch: ``read_point_cloud`` and ``write_point_cloud``."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from normalstitch.io.arrays import read_npy, read_npz, write_npy, write_npz
from normalstitch.io.cloud import (
    FileRecord,
    PointCloud,
    finite_mask,
    float32_exact,
    to_float32_points,
)
from normalstitch.io.errors import io_error
from normalstitch.io.las import las_attributes, read_las, write_las, write_las_like
from normalstitch.io.mesh import read_mesh_vertices
from normalstitch.io.pcd import pcd_attributes, read_pcd, write_pcd, write_pcd_like
from normalstitch.io.ply import (
    ply_attributes,
    ply_list_properties,
    read_ply_cloud,
    write_ply,
    write_ply_like,
)
from normalstitch.io.text import read_text_matrix, write_text_matrix
from normalstitch.utils.atomic import replaceable_target
from normalstitch.utils.checks import rows_of_three_problem

log = logging.getLogger(__name__)

TEXT_SUFFIXES = (".xyz", ".txt", ".pwn", ".xyzn")
SUPPORTED_READ_SUFFIXES: tuple[str, ...] = (
    *TEXT_SUFFIXES,
    ".ply",
    ".off",
    ".obj",
    ".las",
    ".laz",
    ".pcd",
    ".npy",
    ".npz",
)
SUPPORTED_WRITE_SUFFIXES: tuple[str, ...] = (
    ".ply",
    ".xyz",
    ".txt",
    ".npy",
    ".npz",
    ".pcd",
    ".las",
    ".laz",
)


def read_point_cloud(path: str | os.PathLike) -> PointCloud:
    """Reads a point cloud, choosing the reader by suffix (case-insensitive).

    - ``.xyz .txt .pwn .xyzn``: whitespace columns, 3 (points) or 6 (points + normals).
    - ``.ply``: vertex x, y, z and optional nx, ny, nz (a mesh PLY gives its vertices).
    - ``.off .obj``: mesh vertices in file order.
    - ``.las .laz``: scaled x, y, z, always recentred (see :class:`PointCloud`).
    - ``.pcd``: ascii/binary/binary_compressed; organised clouds flattened, NaNs kept.
    - ``.npy``: (N, 3) or (N, 6); ``.npz``: ``points`` and optional ``normals``.

    PCPNet side files (``.normals .pidx .curv``) are *not* picked up here; use
    ``read_pcpnet_shape``. No row is dropped: NaN/inf rows stay (see ``drop_non_finite``).
    Clouds with absolute coordinates above 1e5 are recentred in float64 and the centre is
    stored in ``offset``, so ``points + offset`` is the file's content.

    Args:
        path: the file.

    Returns:
        The cloud, ``points`` (N, 3) float32, N >= 1.

    Raises:
        PointCloudError: unknown suffix (the message lists the supported ones), a missing,
            empty, truncated or malformed file.
    """
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise io_error(
            path,
            f"unsupported point-cloud suffix {path.suffix!r}",
            f"Supported: {' '.join(SUPPORTED_READ_SUFFIXES)}.",
        )
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    if path.stat().st_size == 0:
        # say so plainly instead of surfacing each library's own idea of an empty file
        raise io_error(path, "the file is empty (0 bytes)", "Give a file with points.")
    return reader(path)


#: Longest file name (bytes) of the usual file systems (ext4, xfs, APFS, NTFS).
_NAME_MAX = 255


def check_output_path(path: str | os.PathLike, points: np.ndarray | None = None) -> Path:
    """Checks, before any work, that :func:`write_point_cloud` can write ``path``.

    ``predict`` calls it before reading the input, so a typo in the output costs nothing
    instead of a whole inference (45 minutes on 10M points).

    Args:
        path: the intended output file.
        points: optionally the (N, 3) absolute coordinates to be written: ``.las``/``.laz``
            cannot store NaN/inf rows, which is then reported now, not after the work.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        PointCloudError: unknown suffix, ``path`` is a directory, an existing parent is a
            file, the folder cannot be created or written, or NaN rows bound for LAS.
    """
    path = Path(path)
    if len(os.fsencode(path.name)) > _NAME_MAX:  # before any stat() of it, which would fail
        raise io_error(path, f"the file name is {len(os.fsencode(path.name))} bytes long, over "
                             f"the {_NAME_MAX}-byte limit of file names", "Choose a shorter name.")
    if path.is_dir():
        raise io_error(path, "is a directory, not an output file", "Name a file in it, e.g. out.ply.")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_WRITE_SUFFIXES:
        raise io_error(
            path,
            f"unsupported output suffix {path.suffix!r}",
            f"Supported: {' '.join(SUPPORTED_WRITE_SUFFIXES)}.",
        )
    # the nearest existing ancestor decides: a file there, or a folder we may not write
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise io_error(path, f"its folder {str(ancestor)!r} is a file", "Choose another output folder.")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise io_error(path, f"the folder {str(ancestor)!r} is not writable",
                       "Choose a folder you can write, or fix its permissions.")
    try:
        replaceable_target(path)
    except PermissionError as exc:
        raise io_error(path, str(exc), "Make it writable (chmod u+w) or choose another output.") from None
    if points is not None and suffix in (".las", ".laz"):
        bad = ~finite_mask(np.asarray(points))
        if bad.any():
            raise io_error(
                path,
                f"{int(bad.sum())} points have NaN/inf coordinates (first: row "
                f"{int(np.argmax(bad))}), which LAS cannot store",
                "Drop them first with drop_non_finite, or write .ply/.npy/.pcd.",
            )
    return path


#: ``write_point_cloud(normal_names=...)``: None = the format's own names.
NORMAL_NAMINGS: dict[str, tuple[str, str, str] | None] = {
    "default": None, "pdal": ("NormalX", "NormalY", "NormalZ")}
#: formats that hold columns, not named fields (normals stay their columns 4-6)
_COLUMN_SUFFIXES = (".xyz", ".txt", ".npy")

#: Longest name of a LAS extra dimension (its EXTRA_BYTES record holds 32 bytes).
LAS_NAME_BYTES = 32


def check_field_names(path: str | os.PathLike, names: list[str]) -> None:
    """Refuses per-point field names the output format cannot store (LAS: 32 bytes), so
    ``predict`` can say so right after reading the input instead of after the work.

    Raises:
        PointCloudError: naming the fields.
    """
    path = Path(path)
    if path.suffix.lower() not in (".las", ".laz"):
        return
    long = [name for name in names if len(name.encode()) > LAS_NAME_BYTES]
    if long:
        raise io_error(path, f"LAS extra-dimension names are at most {LAS_NAME_BYTES} bytes; "
                             f"too long: {', '.join(repr(n) for n in long)}",
                       "Write another format (.ply/.npz/.pcd), or keep_attributes=false.")


def write_point_cloud(
    path: str | os.PathLike,
    points: np.ndarray,
    normals: np.ndarray | None = None,
    *,
    offset: np.ndarray | None = None,
    like: PointCloud | None = None,
    fields: dict[str, np.ndarray] | None = None,
    source: np.ndarray | None = None,
    normal_names: str = "default",
) -> None:
    """Writes a point cloud atomically (a crash never leaves a partial file), by suffix.

    ``.ply`` (binary little-endian), ``.xyz``/``.txt`` (3 or 6 ``%.6f`` columns),
    ``.npy`` ((N, 3|6)), ``.npz`` (``points``, ``normals``, ``offset``), ``.pcd``
    (binary, PCL ``normal_x`` fields), ``.las``/``.laz`` (``nx ny nz`` extra dims).
    **Coordinates are written exactly as read**: ``source`` (or ``like.source``, the cloud's
    coordinates as its reader parsed them) goes out bit for bit: float32 where float32
    holds every value exactly (:func:`float32_exact`), float64 otherwise (PLY ``double``,
    PCD ``F 8``, ``<f8``, ``.npz`` ``points``); text with the fewest digits that read back
    to the same float64 (``%.6f``, else ``%.9g``, else ``%.17g``); LAS on an integer grid
    that holds them exactly where one fits (:func:`~normalstitch.io.las.write_las`).
    Without a source, ``points + offset`` (float64) is what is written. Normals are float32.

    **Keeping what the input had** (``like=cloud``, the cloud as read):

    - same format family (LAS/LAZ -> ``.las``/``.laz``, PCD -> ``.pcd``, PLY -> ``.ply``):
      the file that was read is written back with the normal fields (and ``fields``)
      added: every point record field, header, VLR, element, comment, coordinate type and
      encoding as read (:func:`~normalstitch.io.las.write_las_like`,
      :func:`~normalstitch.io.pcd.write_pcd_like`,
      :func:`~normalstitch.io.ply.write_ply_like`); ``points`` must be its rows;
    - another format: the input's per-point attributes (:meth:`FileRecord.attributes`)
      go with ``fields`` into the new file: PLY properties, PCD fields, LAS standard
      fields or extra dimensions, ``.npz`` keys. ``.xyz``/``.txt``/``.npy`` hold only
      coordinates and normals: the attributes are left out, with a logged warning.

    Args:
        path: destination; its folder is created.
        points: (N, 3) finite-or-not coordinates, N >= 1.
        normals: (N, 3) or None.
        offset: (3,) added back before writing (e.g. ``cloud.offset``) so that absolute
            coordinates are restored; ``.npz`` stores it separately instead, keeping
            float32 points.
        like: the :class:`PointCloud` these points were read as (``points`` is then its
            ``points``), whose ``record`` is kept; None for a new file.
        fields: name -> (N,) or (N, C) per-point values to store beside the normals (e.g.
            ``{"confidence": c}``), or None.
        source: (N, 3) the exact absolute coordinates to write (e.g. ``cloud.source``);
            None: ``like.source`` when ``like`` has one, else ``points + offset``.
        normal_names: ``"default"`` (each format's own: ``nx ny nz``, PCL's ``normal_x``
            ...) or ``"pdal"`` (``NormalX NormalY NormalZ``, what PDAL's
            ``filters.normal`` writes, in LAS, PLY, PCD and ``.npz``; text and ``.npy``
            keep their columns).

    Raises:
        PointCloudError: unknown suffix, arrays of the wrong shape, or ``like`` with
            another number of rows.
    """
    path = check_output_path(path)
    suffix = path.suffix.lower()
    points = np.asarray(points)
    problem = rows_of_three_problem(points, "points", min_rows=1)
    if problem:
        raise io_error(
            path,
            problem,
            "Pass an (N, 3) array.",
        )
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float32)
        if normals.shape != points.shape:
            raise io_error(
                path,
                f"normals have shape {normals.shape} but points have {points.shape}",
                "Pass one (3,) normal per point.",
            )
    if normal_names not in NORMAL_NAMINGS:
        raise io_error(path, f"normal_names must be one of {sorted(NORMAL_NAMINGS)}, got "
                             f"{normal_names!r}", "Use 'default' or 'pdal'.")
    if normal_names == "pdal" and normals is not None and suffix not in _COLUMN_SUFFIXES:
        # named fields instead of the format's normal fields
        fields = {**dict(zip(NORMAL_NAMINGS["pdal"], normals.T)), **(fields or {})}
        normals = None
    fields = _checked_fields(path, fields, points.shape[0])
    record = like.record if like is not None else None
    # the input's attributes go along as fields when the output is another format family
    carried = (record.attributes() if record is not None
               and suffix not in _RECORD_SUFFIXES[record.format] else {})
    check_field_names(path, [*fields, *carried])
    if record is not None:
        if _record_rows(record) != points.shape[0]:
            raise io_error(
                path,
                f"like= holds {_record_rows(record)} points but {points.shape[0]} are written",
                "Pass the cloud as read (no rows dropped), or like=None.",
            )
        if suffix in _RECORD_SUFFIXES[record.format]:
            writer = {"las": write_las_like, "pcd": write_pcd_like, "ply": write_ply_like}
            writer[record.format](path, record.data, normals, fields)
            return
        if record.format == "ply" and ply_list_properties(record.data):
            log.warning("%s: PLY list properties %s hold several values per vertex, which %s "
                        "cannot store per point: left out", path,
                        ", ".join(ply_list_properties(record.data)), suffix)
        fields = {**carried, **fields}
    off = np.zeros(3) if offset is None else np.asarray(offset, dtype=np.float64).reshape(3)
    if source is None and like is not None and like.source is not None:
        source = like.source
    if source is not None:
        source = np.asarray(source)
        if source.shape != points.shape:
            raise io_error(path, f"source has shape {source.shape} but points have "
                                 f"{points.shape}", "Pass the cloud's own coordinates.")
        absolute = source.astype(np.float64, copy=False)
    else:
        absolute = points.astype(np.float64) + off
    double = not float32_exact(absolute)
    if suffix == ".npz":
        # absolute coordinates in the narrowest exact dtype, no offset: they read back as is
        write_npz(path, absolute.astype(np.float64 if double else np.float32), normals,
                  None, fields)
        return
    if suffix in (".las", ".laz"):
        # LAS stores coordinates as scaled integers: NaN/inf have no representation
        check_output_path(path, absolute)
        write_las(path, absolute, normals, fields)
        return
    if suffix in (".ply", ".pcd"):
        # float32 unless that would move points (geo-referenced coordinates: float64)
        writer = {".ply": write_ply, ".pcd": write_pcd}[suffix]
        writer(path, absolute, normals, double=double, fields=fields)
        return
    if fields:
        log.warning("%s: %s holds only coordinates and normals; left out: %s",
                    path, suffix, ", ".join(fields))
    if suffix == ".npy":
        write_npy(path, absolute, normals, double=double)
    else:
        table = absolute if normals is None else np.concatenate([absolute, normals], axis=1)
        fmt = [exact_text_format(absolute[:, c]) for c in range(3)]
        write_text_matrix(path, table, fmt=fmt + ["%.6f"] * (table.shape[1] - 3))


#: Text formats of a coordinate column, shortest first: the first that reads back exactly.
_TEXT_FORMATS = ("%.6f", "%.9g", "%.17g")


def exact_text_format(values: np.ndarray) -> str:
    """The shortest of ``%.6f``, ``%.9g``, ``%.17g`` whose text parses back to exactly these
    float64 values (``%.17g`` always does); NaN/inf are written as ``nan``/``inf``.

    Args:
        values: (N,) float64 coordinates of one column.
    """
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    for fmt in _TEXT_FORMATS[:-1]:
        if np.array_equal(np.char.mod(fmt, finite).astype(np.float64), finite):
            return fmt
    return _TEXT_FORMATS[-1]


def _checked_fields(path: Path, fields: dict[str, np.ndarray] | None,
                    num_points: int) -> dict[str, np.ndarray]:
    """``fields`` as arrays, each with ``num_points`` rows and a numeric dtype."""
    checked: dict[str, np.ndarray] = {}
    for name, values in (fields or {}).items():
        values = np.asarray(values)
        if values.ndim not in (1, 2) or values.shape[0] != num_points:
            raise io_error(path, f"field {name!r} has shape {values.shape}",
                           f"Pass ({num_points},) or ({num_points}, C) values.")
        if values.dtype != np.bool_ and values.dtype.kind not in "iuf":
            raise io_error(path, f"field {name!r} has dtype {values.dtype}",
                           "Pass numbers (int, uint, float) or booleans.")
        checked[str(name)] = values
    return checked


#: Output suffixes of each record format: writing to one of them keeps the whole record.
_RECORD_SUFFIXES = {"las": (".las", ".laz"), "pcd": (".pcd",), "ply": (".ply",), "columns": ()}


def record_attributes(record: FileRecord) -> dict[str, np.ndarray]:
    """The per-point fields of a parsed file other than coordinates and normals.

    Args:
        record: a :class:`FileRecord` of :func:`read_point_cloud` (``cloud.record``).

    Returns:
        name -> (N,) or (N, C) array in the file's dtypes (LAS: every point record field;
        PCD: every field, PCL's packed ``rgb`` as stored; PLY: scalar vertex properties).
    """
    if record.format == "columns":  # .npz extra arrays, text columns: kept as read
        return dict(record.data)
    extract = {"las": las_attributes, "pcd": pcd_attributes, "ply": ply_attributes}
    if record.format not in extract:
        raise ValueError(f"unknown record format {record.format!r}")
    return extract[record.format](record.data)


def _record_rows(record: FileRecord) -> int:
    """Number of points of a parsed file."""
    if record.format == "las":
        return len(record.data.points)
    if record.format == "pcd":
        return int(record.data.pc_data.shape[0])
    if record.format == "columns":
        return int(len(next(iter(record.data.values()))))
    return int(record.data["vertex"].count)


#: Tolerance of "these three columns are unit vectors" (text normals are often %.6f).
_UNIT_TOLERANCE = 1e-3


def _read_text(path: Path) -> PointCloud:
    table = read_text_matrix(path, (3, 6), what="points")
    points, offset = to_float32_points(table[:, :3])
    normals, record = None, None
    if table.shape[1] == 6:
        rest = table[:, 3:6]
        finite = np.isfinite(rest).all(axis=1)
        lengths = np.linalg.norm(rest[finite], axis=1)
        if finite.any() and np.all(np.abs(lengths - 1.0) <= _UNIT_TOLERANCE):
            normals = rest
        else:
            # x y z r g b (or any three values): attributes, not normals
            whole = finite.all() and np.array_equal(rest, np.round(rest))
            if whole and rest.min() >= 0 and rest.max() <= 255:
                columns = {name: rest[:, i].astype(np.uint8)
                           for i, name in enumerate(("red", "green", "blue"))}
            else:
                columns = {f"column_{i + 4}": rest[:, i] for i in range(3)}
            record = FileRecord("columns", columns)
            log.warning("%s: columns 4-6 are not unit vectors, so they are read as the "
                        "attributes %s, not as normals", path, ", ".join(columns))
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      source=table[:, :3], record=record)


def _read_mesh_as_cloud(path: Path) -> PointCloud:
    vertices = read_mesh_vertices(path)
    if vertices.shape[0] == 0:
        raise io_error(path, "the file contains no vertices", "Give a non-empty file.")
    points, offset = to_float32_points(vertices)
    return PointCloud(points=points, normals=None, path=str(path), offset=offset,
                      source=vertices)


_READERS: dict[str, Callable[[Path], PointCloud]] = {
    **{s: _read_text for s in TEXT_SUFFIXES},
    ".ply": read_ply_cloud,
    ".off": _read_mesh_as_cloud,
    ".obj": _read_mesh_as_cloud,
    ".las": read_las,
    ".laz": read_las,
    ".pcd": read_pcd,
    ".npy": read_npy,
    ".npz": read_npz,
}
