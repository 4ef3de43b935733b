"""The types every format module shares: ``PointCloud``, ``FileRecord`` (a parsed file),
``FileFormat`` (one format's handler), and helpers for precision and non-finite rows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from normalstitch.io.errors import PointCloudError
from normalstitch.utils.checks import rows_of_three, rows_of_three_problem

#: Above this absolute coordinate float32 keeps less than ~1 cm detail (its spacing at
#: 1e5 is ~0.008), so readers recentre such clouds in float64 before the cast.
LARGE_COORDINATE = 1e5


@dataclass(frozen=True)
class FileFormat:
    """One file format's handler: its suffixes, its reader and writers, what its records hold.

    Each format module declares its own (``text.TEXT``, ``ply.PLY``, ``mesh.MESH``,
    ``las.LAS``, ``pcd.PCD``, ``arrays.NPY``, ``arrays.NPZ``); ``formats.FORMATS`` is the
    one table of them, from which ``read_point_cloud``, ``write_point_cloud`` and the
    ``SUPPORTED_*_SUFFIXES`` take every suffix. A :class:`FileRecord` carries the format
    that parsed it, so that writing it back needs no second lookup. Fields left None are
    what the format does not do.

    Attributes:
        name: what ``FileRecord.format`` says for its records, e.g. ``"las"``.
        read_suffixes: lower-case suffixes ``read`` takes, e.g. ``(".las", ".laz")``.
        write_suffixes: lower-case suffixes ``write`` (and ``write_like``) produce.
        read: path -> :class:`PointCloud` (N >= 1 rows; every failure a
            ``PointCloudError``).
        write: ``(path, points, normals, *, double, fields)``: (N, 3) float64 absolute
            coordinates, (N, 3) float32 normals or None, ``double`` when float32 would move
            a coordinate, name -> (N,) or (N, C) fields. Atomic.
        write_like: ``(path, data, normals, fields)``: a record's ``data`` written back
            whole with the normals and fields added (same family); None: its records go
            to every output as attributes only.
        attributes: a record's ``data`` -> name -> (N,) or (N, C) per-point fields other
            than coordinates and normals, in the file's dtypes.
        rows: a record's ``data`` -> its number of points.
        named_fields: False for bare columns (``.xyz .txt .npy``): fields are left out,
            with a warning, and normals keep their columns under every naming.
        check_points: ``(path, (N, 3) absolute coordinates)``, raising for coordinates the
            format cannot store (LAS: NaN/inf) before any work is done.
        check_names: ``(path, field names)``, raising for names the format cannot store
            (LAS: over 32 bytes), so that ``predict`` can refuse them before the work.
        warn_left_out: ``(path, data, output suffix)``, warning of a record's fields that
            another format cannot hold (PLY list properties) when it is carried there.
        count: path -> the file's number of points read from its header alone (LAS, .npy:
            milliseconds for any size), for a progress total; None where that needs the
            whole file.
    """

    name: str
    read_suffixes: tuple[str, ...] = ()
    write_suffixes: tuple[str, ...] = ()
    read: Callable[[Path], PointCloud] | None = None
    write: Callable[..., None] | None = None
    write_like: Callable[[Path, Any, np.ndarray | None, dict[str, np.ndarray]], None] | None = None
    attributes: Callable[[Any], dict[str, np.ndarray]] | None = None
    rows: Callable[[Any], int] | None = None
    named_fields: bool = True
    check_points: Callable[[Path, np.ndarray], None] | None = None
    check_names: Callable[[Path, list[str]], None] | None = None
    warn_left_out: Callable[[Path, Any, str], None] | None = None
    count: Callable[[Path], int] | None = None

    def keeps_record(self, suffix: str) -> bool:
        """Whether writing to ``suffix`` (lower case) writes this format's records back
        whole (``write_like``) rather than carrying their attributes over."""
        return self.write_like is not None and suffix in self.write_suffixes


@dataclass
class FileRecord:
    """What a reader parsed, kept whole so that a writer can add fields to it.

    ``write_point_cloud(..., like=cloud)`` to the same format family writes this record
    back with normal fields added (every other field, header, VLR, element and encoding
    as read); to another format it carries the per-point :meth:`attributes` over.

    Attributes:
        file_format: the :class:`FileFormat` whose ``data`` this is: ``las.LAS``,
            ``pcd.PCD``, ``ply.PLY``, or :data:`COLUMNS` (the extra arrays of an ``.npz``,
            the non-normal columns 4-6 of a text file).
        data: the library's object: ``laspy.LasData``, ``pypcd4.PointCloud`` or
            ``plyfile.PlyData``; for ``"columns"`` a dict name -> (N,) or (N, C) array.
            Its rows are the cloud's rows, in order.
    """

    file_format: FileFormat
    data: Any

    @property
    def format(self) -> str:
        """``"las"`` (``.las``/``.laz``), ``"pcd"``, ``"ply"`` or ``"columns"``."""
        return self.file_format.name

    def attributes(self) -> dict[str, np.ndarray]:
        """The per-point fields other than coordinates and normals (e.g. intensity, rgb).

        Returns:
            name -> (N,) or (N, C) numeric array, in the file's order and dtypes.
        """
        return self.file_format.attributes(self.data)

    def rows(self) -> int:
        """Number of points ``N`` of the parsed file."""
        return self.file_format.rows(self.data)


def _column_rows(columns: dict[str, np.ndarray]) -> int:
    return int(len(next(iter(columns.values()))))


#: The records of the formats that parse into plain arrays: a dict name -> (N,) or (N, C)
#: array (the extra arrays of an ``.npz``, the non-normal columns 4-6 of a text file). No
#: format writes them back whole; they go to every output as attributes.
COLUMNS = FileFormat(name="columns", attributes=dict, rows=_column_rows)


@dataclass
class PointCloud:
    """A point cloud as read from a file.

    ``source`` holds the coordinates exactly as read (the file's values, float64 or the
    file's own dtype), and writers put those back bit for bit; ``points`` are float32
    relative to ``offset``, for the network, and ``points + offset`` (float64) equals
    ``source`` only to float32 precision relative to the cloud's extent. ``offset`` is zero except for clouds whose absolute coordinates exceed
    :data:`LARGE_COORDINATE` and for LAS/LAZ files, which are always recentred on their
    bounding-box centre so that float32 keeps their centimetre detail.

    Rows are never dropped by readers: non-finite rows (e.g. the NaN pixels of an organised
    PCD frame) stay in place so that outputs line up with the input; see
    :func:`finite_mask` and :func:`drop_non_finite`.

    Attributes:
        points: (N, 3) float32 coordinates, relative to ``offset``.
        normals: (N, 3) float32 normals as stored in the file (not renormalised), or None.
        path: the file the cloud came from, if any.
        curvatures: (N, 2) float32 principal curvatures (PCPNet ``.curv``), or None.
        eval_idx: (E,) int64 evaluation indices (PCPNet ``.pidx``), or None.
        offset: (3,) float64 translation removed from the stored coordinates.
        record: the parsed file (:class:`FileRecord`) for LAS/LAZ, PCD and PLY inputs,
            so that writers keep what the input had; None for the other formats.
        source: (N, 3) the coordinates as read (float64, or the file's integer/float
            dtype), or None for a cloud built from float32 points alone.
    """

    points: np.ndarray
    normals: np.ndarray | None
    path: str | None = None
    curvatures: np.ndarray | None = None
    eval_idx: np.ndarray | None = None
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.float64))
    record: FileRecord | None = field(default=None, repr=False)
    source: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        """Checks shapes and coerces dtypes to the project's conventions."""
        name = self.path or "<PointCloud>"
        raw = np.asarray(self.points)
        if raw.dtype == np.float64 and raw.size:
            # a plain cast would silently drop the detail that `offset` exists to keep
            finite = raw[np.isfinite(raw)]
            if finite.size and np.abs(finite).max() > LARGE_COORDINATE:
                raise PointCloudError(
                    f"{name}: float64 points reach {np.abs(finite).max():.6g}, beyond "
                    f"{LARGE_COORDINATE:.0e}, where float32 loses centimetres. Build the cloud "
                    "from `points, offset = to_float32_points(points)`"
                )
        self.points = np.ascontiguousarray(raw, dtype=np.float32)
        problem = rows_of_three_problem(self.points, f"{name}: points")
        if problem:
            raise PointCloudError(problem)
        n = self.points.shape[0]
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float32)
            if self.normals.shape != (n, 3):
                raise PointCloudError(
                    f"{name}: normals must have shape ({n}, 3) like the points, "
                    f"got {self.normals.shape}"
                )
        if self.curvatures is not None:
            self.curvatures = np.ascontiguousarray(self.curvatures, dtype=np.float32)
            if self.curvatures.ndim != 2 or self.curvatures.shape[0] != n:
                raise PointCloudError(
                    f"{name}: curvatures must have {n} rows like the points, "
                    f"got shape {self.curvatures.shape}"
                )
        if self.eval_idx is not None:
            self.eval_idx = np.ascontiguousarray(self.eval_idx, dtype=np.int64)
            if self.eval_idx.ndim != 1:
                raise PointCloudError(
                    f"{name}: eval_idx must be 1-D, got shape {self.eval_idx.shape}"
                )
            if self.eval_idx.size and (self.eval_idx.min() < 0 or self.eval_idx.max() >= n):
                raise PointCloudError(
                    f"{name}: eval_idx must lie in [0, {n}), got range "
                    f"[{self.eval_idx.min()}, {self.eval_idx.max()}]"
                )
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if self.offset.shape != (3,):
            raise PointCloudError(f"{name}: offset must have shape (3,), got {self.offset.shape}")
        if self.source is not None:
            self.source = np.asarray(self.source)
            if self.source.shape != (n, 3) or not (
                    np.issubdtype(self.source.dtype, np.floating)
                    or np.issubdtype(self.source.dtype, np.integer)):
                raise PointCloudError(
                    f"{name}: source must be a real (N, 3) array like the points ({n} rows), "
                    f"got shape {self.source.shape}, dtype {self.source.dtype}")

    def __len__(self) -> int:
        """Number of points ``N``."""
        return int(self.points.shape[0])

    def absolute_points(self) -> np.ndarray:
        """(N, 3) float64 coordinates as stored in the file (``source``; ``points + offset``
        for a cloud without one)."""
        if self.source is not None:
            return self.source.astype(np.float64, copy=False)
        return self.points.astype(np.float64) + self.offset


def finite_mask(points: np.ndarray) -> np.ndarray:
    """Which rows have all three coordinates finite.

    Args:
        points: (N, 3) coordinates (any float dtype).

    Returns:
        (N,) bool, True where the row has no NaN or inf.
    """
    points = rows_of_three("finite_mask: points", points)
    return np.isfinite(points).all(axis=1)


def finite_mask_naive(points: np.ndarray) -> np.ndarray:
    """Row-by-row reference for :func:`finite_mask` (tests only)."""
    return np.array(
        [all(np.isfinite(float(c)) for c in row) for row in np.asarray(points)], dtype=bool
    )


def drop_non_finite(cloud: PointCloud) -> tuple[PointCloud, np.ndarray]:
    """Removes the points with a NaN/inf coordinate (or a NaN/inf normal).

    ``eval_idx`` is remapped to the kept rows; evaluation indices that pointed at a dropped
    row are removed too. The file ``record`` is not carried over (its rows are the file's);
    write results back through the original cloud, scattering them with ``kept``.

    Args:
        cloud: the cloud to clean.

    Returns:
        ``(cleaned, kept)`` with ``kept`` the (N,) bool mask of the rows kept, so results
        computed on ``cleaned`` can be scattered back to the original rows.
    """
    kept = finite_mask(cloud.points)
    if cloud.normals is not None:
        kept &= np.isfinite(cloud.normals).all(axis=1)
    eval_idx = None
    if cloud.eval_idx is not None:
        # new index of every kept old row; dropped rows map to -1
        remap = np.full(len(cloud), -1, dtype=np.int64)
        remap[kept] = np.arange(int(kept.sum()), dtype=np.int64)
        eval_idx = remap[cloud.eval_idx]
        eval_idx = eval_idx[eval_idx >= 0]
    cleaned = PointCloud(
        points=cloud.points[kept],
        normals=None if cloud.normals is None else cloud.normals[kept],
        path=cloud.path,
        curvatures=None if cloud.curvatures is None else cloud.curvatures[kept],
        eval_idx=eval_idx,
        offset=cloud.offset.copy(),
        source=None if cloud.source is None else cloud.source[kept],
    )
    return cleaned, kept


def float32_exact(points: np.ndarray) -> bool:
    """Whether float32 holds these coordinates bit for bit (NaN/inf rows aside).

    Writers store float32 only then, so that no coordinate moves on output.

    Args:
        points: (N, 3) absolute coordinates, any real dtype.
    """
    pts = np.asarray(points)
    if pts.dtype == np.float32:
        return True
    pts = pts.astype(np.float64, copy=False)
    finite = np.isfinite(pts)
    cast = pts[finite].astype(np.float32).astype(np.float64)
    return bool(np.array_equal(cast, pts[finite]))


def recentring_offset(lo: np.ndarray, hi: np.ndarray, recenter: bool | None) -> np.ndarray:
    """(3,) float64 offset a cloud with finite bounds ``lo``, ``hi`` (3,) is stored
    relative to (:func:`to_float32_points`): the bounding-box centre when ``recenter``
    (None: when an absolute coordinate exceeds :data:`LARGE_COORDINATE`), else zeros."""
    if recenter is None:
        recenter = bool(max(np.abs(lo).max(), np.abs(hi).max()) > LARGE_COORDINATE)
    return 0.5 * (lo + hi) if recenter else np.zeros(3, dtype=np.float64)


def to_float32_points(
    points: np.ndarray, recenter: bool | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Casts coordinates to float32, recentring first when float32 would lose detail.

    The centre is the bounding-box centre of the finite rows, computed in float64, so that
    ``result + offset`` reproduces the input to float32 precision *relative to the cloud's
    extent* rather than to its absolute position.

    Args:
        points: (N, 3) coordinates in any float dtype (float64 keeps the most detail).
        recenter: True to always recentre (LAS/LAZ), False never, None when any finite
            absolute coordinate exceeds :data:`LARGE_COORDINATE`.

    Returns:
        ``(points32, offset)``: (N, 3) float32 and (3,) float64.
    """
    pts = np.asarray(points, dtype=np.float64)
    offset = np.zeros(3, dtype=np.float64)
    finite = np.isfinite(pts).all(axis=1)
    if finite.any():
        good = pts[finite]
        offset = recentring_offset(good.min(axis=0), good.max(axis=0), recenter)
        reach = float(np.abs(good - offset).max())
        if reach > np.finfo(np.float32).max:
            # a plain cast turns these into inf, which every later step calls "NaN/inf"
            raise PointCloudError(
                f"coordinates reach {reach:.3g} from the cloud's centre, beyond float32's "
                f"range ({np.finfo(np.float32).max:.3g}); rescale the cloud (normals do not "
                "depend on scale), or pass the float64 array to estimate_normals directly"
            )
    return (pts - offset).astype(np.float32), offset
