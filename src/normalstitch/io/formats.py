"""The one table of file formats (``FORMATS``) and the functions that pick a format from it by
suffix: ``read_point_cloud``, ``write_point_cloud`` and their up-front checks.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from normalstitch.io.arrays import NPY, NPZ
from normalstitch.io.cloud import FileFormat, PointCloud, float32_exact
from normalstitch.io.errors import io_error
from normalstitch.io.las import LAS
from normalstitch.io.mesh import MESH
from normalstitch.io.pcd import PCD
from normalstitch.io.ply import PLY
from normalstitch.io.text import TEXT
from normalstitch.utils.atomic import replaceable_target
from normalstitch.utils.checks import rows_of_three_problem

log = logging.getLogger(__name__)

#: Every file format (each module declares its own :class:`FileFormat`), in the order
#: messages list what can be read. Reading and writing both find the format here.
FORMATS: tuple[FileFormat, ...] = (TEXT, PLY, MESH, LAS, PCD, NPY, NPZ)
_READERS: dict[str, FileFormat] = {s: fmt for fmt in FORMATS for s in fmt.read_suffixes}
_WRITERS: dict[str, FileFormat] = {s: fmt for fmt in FORMATS for s in fmt.write_suffixes}

SUPPORTED_READ_SUFFIXES: tuple[str, ...] = tuple(_READERS)
#: The suffixes of ``_WRITERS`` in the order messages list them, PLY (the usual output)
#: first; tests/test_io_formats.py checks that it misses none.
SUPPORTED_WRITE_SUFFIXES: tuple[str, ...] = tuple(
    s for fmt in (PLY, TEXT, NPY, NPZ, PCD, LAS) for s in fmt.write_suffixes)


def read_point_cloud(path: str | os.PathLike) -> PointCloud:
    """Reads a point cloud, choosing the reader from :data:`FORMATS` by suffix (any case).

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
    file_format = _READERS.get(path.suffix.lower())
    if file_format is None:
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
    return file_format.read(path)


def header_point_count(path: str | os.PathLike) -> int | None:
    """The number of points of a file from its header alone, where its format has one
    (:attr:`FileFormat.count`: LAS/LAZ, .npy), else None; None too for a file that cannot be
    opened (reading it will say why). For progress totals and the choice of the tiled path,
    not for checks.
    """
    path = Path(path)
    file_format = _READERS.get(path.suffix.lower())
    if file_format is None or file_format.count is None:
        return None
    try:
        return file_format.count(path)
    except Exception:  # a missing or corrupt file: the reader reports it properly later
        return None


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
    file_format = _WRITERS.get(path.suffix.lower())
    if file_format is None:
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
    if points is not None and file_format.check_points is not None:
        file_format.check_points(path, np.asarray(points))
    return path


#: ``write_point_cloud(normal_names=...)``: None = the format's own names.
NORMAL_NAMINGS: dict[str, tuple[str, str, str] | None] = {
    "default": None, "pdal": ("NormalX", "NormalY", "NormalZ")}


def check_field_names(path: str | os.PathLike, names: list[str]) -> None:
    """Refuses per-point field names the output format cannot store (LAS: 32 bytes), so
    ``predict`` can say so right after reading the input instead of after the work.

    Raises:
        PointCloudError: naming the fields.
    """
    path = Path(path)
    file_format = _WRITERS.get(path.suffix.lower())
    if file_format is not None and file_format.check_names is not None:
        file_format.check_names(path, names)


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
    """Writes a point cloud atomically (a crash never leaves a partial file), by suffix
    (the :data:`FORMATS` entry that writes it).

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
    file_format = _WRITERS[suffix]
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
    if normal_names == "pdal" and normals is not None and file_format.named_fields:
        # named fields instead of the format's normal fields
        fields = {**dict(zip(NORMAL_NAMINGS["pdal"], normals.T)), **(fields or {})}
        normals = None
    fields = _checked_fields(path, fields, points.shape[0])
    record = like.record if like is not None else None
    # the same format family writes the record back whole; another carries its attributes
    whole = record is not None and record.file_format.keeps_record(suffix)
    carried = record.attributes() if record is not None and not whole else {}
    check_field_names(path, [*fields, *carried])
    if record is not None:
        if record.rows() != points.shape[0]:
            raise io_error(
                path,
                f"like= holds {record.rows()} points but {points.shape[0]} are written",
                "Pass the cloud as read (no rows dropped), or like=None.",
            )
        if whole:
            record.file_format.write_like(path, record.data, normals, fields)
            return
        if record.file_format.warn_left_out is not None:
            record.file_format.warn_left_out(path, record.data, suffix)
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
    if file_format.check_points is not None:
        # e.g. LAS stores coordinates as scaled integers: NaN/inf have no representation
        file_format.check_points(path, absolute)
    if fields and not file_format.named_fields:
        log.warning("%s: %s holds only coordinates and normals; left out: %s",
                    path, suffix, ", ".join(fields))
        fields = {}
    # float32 unless that would move points (geo-referenced coordinates: float64)
    file_format.write(path, absolute, normals, double=not float32_exact(absolute),
                      fields=fields)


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
