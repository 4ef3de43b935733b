"""LAS/LAZ through laspy (LAZ needs the lazrs backend); always recentred in float64."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import (
    FileFormat,
    FileRecord,
    PointCloud,
    finite_mask,
    to_float32_points,
)
from normalstitch.io.errors import io_error, library_error
from normalstitch.io.fields import COORDINATE_AND_NORMAL_FIELDS, field_columns, retyped_fields
from normalstitch.utils.atomic import atomic_path

_NORMAL_DIMS = ("nx", "ny", "nz")


def read_las(path: str | os.PathLike) -> PointCloud:
    """Reads x, y, z (scaled, float64) and optional ``nx ny nz`` extra dimensions.

    Airborne coordinates (e.g. 637000.00 m with cm resolution) do not fit float32, so the
    bounding-box centre is always subtracted in float64 and stored in ``offset``. The whole
    ``laspy.LasData`` (header, VLRs, EVLRs, every point record field) is kept in
    ``record`` for :func:`write_las_like`.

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
    _check_counts(path, las)
    points, offset = to_float32_points(points64, recenter=True)
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      record=FileRecord(LAS, las), source=points64)


def _check_counts(path: Path, las) -> None:
    """Refuses a header whose point count disagrees with the points the file holds: laspy
    reads the declared count (printing a note for a truncated file), so a header that says
    too few would drop points silently, and one that says too many means a truncated file.

    Raises:
        PointCloudError: naming both counts.
    """
    declared, read = int(las.header.point_count), len(las.points)
    if read < declared:
        raise io_error(path, f"the header declares {declared} points but only {read} could be "
                             "read (truncated file?)", "Re-export or re-copy the file.")
    if path.suffix.lower() != ".las":
        return  # LAZ: the chunked body has no fixed row size to compare against
    row = int(las.header.point_format.size)
    end = int(las.header.offset_to_point_data) + declared * row
    evlr_start = int(getattr(las.header, "start_of_first_evlr", 0) or 0)
    stop = evlr_start if evlr_start >= end else path.stat().st_size
    extra = stop - end
    if row and extra >= row and extra % row == 0:
        raise io_error(path, f"the header declares {declared} points but the file holds "
                             f"{declared + extra // row}",
                       "Fix the point count in the header (e.g. re-save it with laspy or PDAL).")


def las_attributes(las) -> dict[str, np.ndarray]:
    """Every point record field of a ``laspy.LasData`` except coordinates and normals.

    Bit fields come out as their own (N,) arrays (``return_number``, ``classification``,
    ...), extra dimensions under their names, both in laspy's dtypes.
    """
    return {
        name: np.asarray(las[name])
        for name in las.point_format.dimension_names
        if name not in COORDINATE_AND_NORMAL_FIELDS
    }


def write_las_like(path: str | os.PathLike, las, normals: np.ndarray | None,
                   fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes the LAS/LAZ file that was read, with normals (and fields) as extra dims.

    The point records are copied as read (raw integer coordinates, every standard field,
    existing extra bytes), as are the header's point format, version, scales, offsets,
    creation date (an unset one stays unset), VLRs (CRS included) and EVLRs; the suffix of ``path`` alone decides LAZ compression.
    ``nx ny nz`` and each name of ``fields`` are added as extra dimensions, or overwritten
    where the file has them already. ``las`` itself is not modified.

    Args:
        path: destination ``.las`` or ``.laz``.
        las: the ``laspy.LasData`` of :func:`read_las` (``cloud.record.data``).
        normals: (N, 3) normals for its N points, or None.
        fields: name -> (N,) per-point values to add (e.g. ``confidence``), or None.
    """
    import copy

    import laspy

    columns = field_columns(normals, fields, _NORMAL_DIMS)
    out = laspy.LasData(header=copy.deepcopy(las.header), points=las.points.copy())
    out.evlrs = copy.deepcopy(getattr(las, "evlrs", None))
    extra = set(out.point_format.extra_dimension_names)
    retyped = retyped_fields({name: out[name].dtype for name in extra}, columns, str(path))
    if retyped:
        out.remove_extra_dims(retyped)  # re-added below with the values' float type
    have = set(out.point_format.dimension_names)
    new = [laspy.ExtraBytesParams(name=name, type=_las_extra_type(values.dtype))
           for name, values in columns.items() if name not in have]
    if new:
        out.add_extra_dims(new)
    for name, values in columns.items():
        out[name] = values
    with atomic_path(path) as tmp:
        out.write(str(tmp))
        if las.header.creation_date is None:
            _clear_creation_date(tmp)


def _clear_creation_date(path: Path) -> None:
    """Puts back a zero (unset) creation day and year, which laspy replaces by today's date
    when it writes a header whose date it read as unset (bytes 90-93 of every LAS header)."""
    with open(path, "r+b") as handle:
        handle.seek(90)
        handle.write(b"\x00\x00\x00\x00")


def write_las(path: str | os.PathLike, points64: np.ndarray, normals: np.ndarray | None,
              fields: dict[str, np.ndarray] | None = None) -> None:
    """Writes a new LAS/LAZ with float32 ``nx ny nz`` extra dims, atomically: point format 0,
    or 2 (standard RGB) when ``fields`` has ``red``, ``green`` and ``blue``.

    LAS stores coordinates as int32 ``X`` with ``x = X * scale + offset``; the grid comes
    from :func:`las_grid`: exact where the coordinates have a decimal resolution that fits,
    never coarser than the points' own detail (refused instead).

    Args:
        path: destination ``.las`` or ``.laz``.
        points64: (N, 3) absolute float64 coordinates.
        normals: (N, 3) or None.
        fields: name -> (N,) or (N, C) per-point values (attributes of another format,
            a confidence): standard fields of point format 0 where the name is one
            (``intensity``, ``classification``, ...) and the values fit its type without
            loss, extra dimensions otherwise (``<name>_value`` where the name is taken).
    """
    import laspy

    scales, offsets = las_grid(points64, path)
    fields = dict(fields or {})
    rgb = ("red", "green", "blue")
    colours = all(name in fields for name in rgb)
    if colours:
        # standard RGB (point format 2), as PDAL and CloudCompare read colours; 8-bit
        # values are spread over LAS's 16 bits (255 -> 65535)
        for name in rgb:
            values = np.asarray(fields[name])
            if values.dtype == np.uint8:
                fields[name] = values.astype(np.uint16) * 257
    header = laspy.LasHeader(point_format=2 if colours else 0, version="1.4")
    header.offsets = offsets
    header.scales = scales
    standard = {d.name: d for d in header.point_format.dimensions}
    columns = {}
    for name, values in field_columns(normals, fields, _NORMAL_DIMS).items():
        if name in standard and not _fits(values, standard[name]):
            # e.g. a float 'intensity' in [0, 1] would truncate to 0 in LAS's uint16
            name = f"{name}_value"
        columns[name] = values
    extra = [laspy.ExtraBytesParams(name=name, type=_las_extra_type(values.dtype))
             for name, values in columns.items() if name not in standard]
    if extra:
        header.add_extra_dims(extra)
    las = laspy.LasData(header)
    las.x, las.y, las.z = points64[:, 0], points64[:, 1], points64[:, 2]
    for name, values in columns.items():
        las[name] = values
    with atomic_path(path) as tmp:
        las.write(str(tmp))


def _write_las_cloud(path: Path, points64: np.ndarray, normals: np.ndarray | None, *,
                     double: bool, fields: dict[str, np.ndarray]) -> None:
    """:func:`write_las` as the registry calls writers; ``double`` has no say, the integer
    grid of :func:`las_grid` holds the coordinates instead."""
    write_las(path, points64, normals, fields)


def check_las_points(path: Path, points: np.ndarray) -> None:
    """Refuses NaN/inf coordinates, which LAS's scaled integers cannot represent.

    Args:
        path: the output, named in the error.
        points: (N, 3) absolute coordinates.

    Raises:
        PointCloudError: counting the rows and naming the first.
    """
    bad = ~finite_mask(np.asarray(points))
    if bad.any():
        raise io_error(
            path,
            f"{int(bad.sum())} points have NaN/inf coordinates (first: row "
            f"{int(np.argmax(bad))}), which LAS cannot store",
            "Drop them first with drop_non_finite, or write .ply/.npy/.pcd.",
        )


#: Longest name of a LAS extra dimension (its EXTRA_BYTES record holds 32 bytes).
LAS_NAME_BYTES = 32


def check_las_field_names(path: Path, names: list[str]) -> None:
    """Refuses per-point field names longer than an extra dimension's 32 bytes.

    Raises:
        PointCloudError: naming the fields.
    """
    long = [name for name in names if len(name.encode()) > LAS_NAME_BYTES]
    if long:
        raise io_error(path, f"LAS extra-dimension names are at most {LAS_NAME_BYTES} bytes; "
                             f"too long: {', '.join(repr(n) for n in long)}",
                       "Write another format (.ply/.npz/.pcd), or keep_attributes=false.")


#: LAS integer coordinates are int32; a margin keeps rounding at the edges inside.
_INT32_STEPS = 2**31 - 2
#: decimal resolutions tried for an exact grid: 1 m .. 1 nm
_DECIMALS = range(0, 10)
#: without an exact grid, the coarsest scale accepted, relative to the robust extent
#: (1st-99th percentile) of the points: float32's relative detail
_RELATIVE_DETAIL = 2.0**-24


def las_grid(points64: np.ndarray, path: str | os.PathLike = "<LAS>") -> tuple[np.ndarray, np.ndarray]:
    """Per-axis ``(scales, offsets)`` of a LAS integer grid for these coordinates.

    Per axis, the coarsest decimal scale ``10**-d`` (d = 0..9) on which every coordinate
    lies, with a round offset, so that ``X * scale + offset`` gives back every value to
    float64 rounding (checked; the stored integers are the coordinates' exact decimals). Where no decimal grid is exact or fits in
    int32, the finest scale that fits is used if it keeps float32's relative detail of the
    points' robust extent (1st-99th percentile, so a lone outlier cannot hide the bulk);
    otherwise the write is refused, naming the extent: one outlier at 1e10 in a 10 m cloud
    would otherwise put 3,000 points on 5 positions.

    Args:
        points64: (N, 3) finite float64 coordinates.
        path: named in errors.

    Returns:
        (3,) float64 scales and (3,) float64 offsets.

    Raises:
        PointCloudError: no int32 grid keeps the points' detail.
    """
    scales, offsets = np.empty(3), np.empty(3)
    for axis in range(3):
        values = np.asarray(points64[:, axis], dtype=np.float64)
        lo, hi = float(values.min()), float(values.max())
        exact = _exact_grid(values, lo, hi)
        if exact is not None:
            scales[axis], offsets[axis] = exact
            continue
        scale = max(hi - lo, 1e-300) / _INT32_STEPS
        bulk = np.percentile(values, [1, 99]) if values.size > 100 else np.array([lo, hi])
        wanted = max(float(bulk[1] - bulk[0]), abs(float(np.median(values))) * 2.0**-30,
                     1e-300) * _RELATIVE_DETAIL
        if scale > wanted:
            raise io_error(
                path,
                f"LAS stores int32 coordinates: axis {'xyz'[axis]} spans {hi - lo:.6g} "
                f"(from {lo:.6g} to {hi:.6g}) while most points lie within "
                f"{float(bulk[1] - bulk[0]):.6g}, so its finest grid ({scale:.3g}) would "
                "merge points",
                "Remove the outliers, or write .ply/.npy/.pcd (float64).",
            )
        scales[axis], offsets[axis] = scale, lo
    return scales, offsets


def _exact_grid(values: np.ndarray, lo: float, hi: float) -> tuple[float, float] | None:
    """(scale, offset) of the coarsest decimal grid that holds ``values``, or None.

    A grid holds them when ``X * scale + offset`` with integer ``X`` gives every value back
    to within float64 rounding (4 ulps: the product and sum of LAS's reconstruction round
    twice, so decimal data comes back as the same decimal, not always the same bits).
    """
    tolerance = 4 * np.spacing(max(abs(lo), abs(hi), 1e-300))
    for decimals in _DECIMALS:
        scale = 10.0**-decimals
        if (hi - lo) / scale > _INT32_STEPS - 2:
            return None  # finer grids fit even less
        # offset 0 where the values fit int32 around it, else the midpoint on a coarse grid
        coarse = 10.0 ** np.floor(np.log10(max(hi - lo, scale)))
        candidates = [0.0] if max(abs(lo), abs(hi)) / scale < _INT32_STEPS else []
        candidates.append(float(np.round(0.5 * (lo + hi) / coarse) * coarse))
        for offset in candidates:
            ints = np.round((values - offset) / scale)
            if np.abs(ints).max() >= _INT32_STEPS:
                continue
            if np.abs(ints * scale + offset - values).max() <= tolerance:
                return scale, offset
    return None


def _fits(values: np.ndarray, dimension) -> bool:
    """Whether ``values`` go into a standard LAS dimension without loss (bit fields: range)."""
    if dimension.dtype is not None:
        return bool(np.can_cast(values.dtype, dimension.dtype, "safe"))
    if not np.issubdtype(values.dtype, np.integer):
        return False
    return bool(values.size == 0 or (values.min() >= 0 and values.max() < 2**dimension.num_bits))


def _las_extra_type(dtype: np.dtype) -> np.dtype:
    """LAS extra bytes hold (u)int8-64 and float32/64; bools become uint8."""
    return np.dtype(np.uint8) if dtype == np.bool_ else np.dtype(dtype)


def _point_count(las) -> int:
    return len(las.points)


def las_header_count(path: Path) -> int:
    """The point count of a LAS/LAZ header (no point is read or decompressed)."""
    import laspy

    with laspy.open(str(path)) as reader:
        return int(reader.header.point_count)


#: LAS/LAZ for the registry (the suffix decides compression): ``like=`` keeps the header,
#: VLRs and every point record field.
LAS = FileFormat(
    name="las", read_suffixes=(".las", ".laz"), write_suffixes=(".las", ".laz"), read=read_las,
    write=_write_las_cloud, write_like=write_las_like, attributes=las_attributes,
    rows=_point_count, check_points=check_las_points, check_names=check_las_field_names,
    count=las_header_count,
)
