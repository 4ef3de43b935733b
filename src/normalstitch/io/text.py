"""Whitespace-separated numeric text: the table reader and writer (also of the PCPNet side
files) and the .xyz/.txt/.pwn/.xyzn point-cloud format built on them.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import COLUMNS, FileFormat, FileRecord, PointCloud, to_float32_points
from normalstitch.io.errors import io_error
from normalstitch.utils.atomic import atomic_write

log = logging.getLogger(__name__)


def read_text_matrix(
    path: str | os.PathLike,
    allowed_columns: Sequence[int],
    dtype: type = np.float64,
    what: str = "rows",
) -> np.ndarray:
    """Reads a whitespace-separated numeric table.

    Blank lines and ``#`` comments are skipped. The fast path is ``np.loadtxt`` (C
    parser); only when it fails is the file re-scanned line by line
    (:func:`read_text_matrix_naive`) to name the offending line in the error.

    Args:
        path: the text file.
        allowed_columns: accepted column counts, e.g. ``(3, 6)``.
        dtype: ``np.float64`` or ``np.int64``.
        what: what a row is, for messages ("points", "indices").

    Returns:
        (R, C) array with ``C`` in ``allowed_columns`` and ``R >= 1``.

    Raises:
        PointCloudError: missing/empty file, a bad number, or a wrong column count.
    """
    path = Path(path)
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    try:
        with warnings.catch_warnings():
            # an empty file only warns in numpy; we turn it into a proper error below
            warnings.simplefilter("ignore", UserWarning)
            table = np.loadtxt(path, dtype=dtype, comments="#", ndmin=2)
    except ValueError as err:
        # loadtxt's own message counts data rows, not file lines; find the exact line
        read_text_matrix_naive(path, allowed_columns, dtype, what)
        raise io_error(path, f"could not parse the file ({err})", "Fix the file.") from err
    if table.shape[0] == 0:
        raise io_error(path, f"the file contains no {what}", "Give a non-empty file.")
    if table.shape[1] not in allowed_columns:
        # consistent but wrong width: report the first data line
        line_no, line = _first_data_line(path)
        raise io_error(
            path,
            f"line {line_no} has {table.shape[1]} columns ({_quote(line)}); expected "
            f"{_cols(allowed_columns)} columns of {what}",
            "Give a file with the expected columns.",
        )
    return table


def read_text_matrix_naive(
    path: str | os.PathLike,
    allowed_columns: Sequence[int],
    dtype: type = np.float64,
    what: str = "rows",
) -> np.ndarray:
    """Line-by-line reference for :func:`read_text_matrix`; also its error diagnostics.

    Same contract, same result; slow (pure Python per line).
    """
    path = Path(path)
    rows: list[list[float | int]] = []
    width: int | None = None
    convert = int if np.issubdtype(dtype, np.integer) else float
    # errors="replace" so binary garbage becomes an unparsable token with a line number
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line_no, raw in enumerate(handle, start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            tokens = line.split()
            if len(tokens) not in allowed_columns or (width is not None and len(tokens) != width):
                expected = _cols(allowed_columns) if width is None else str(width)
                raise io_error(
                    path,
                    f"line {line_no} has {len(tokens)} columns ({_quote(raw)}); "
                    f"expected {expected} columns of {what}",
                    "Give every line the same, expected number of columns.",
                )
            width = len(tokens)
            try:
                rows.append([convert(t) for t in tokens])
            except ValueError as err:
                raise io_error(
                    path,
                    f"line {line_no} has a value that is not a number ({_quote(raw)})",
                    "Fix or remove that line.",
                ) from err
    if not rows:
        raise io_error(path, f"the file contains no {what}", "Give a non-empty file.")
    return np.asarray(rows, dtype=dtype)


def write_text_matrix(path: str | os.PathLike, table: np.ndarray,
                      fmt: str | list[str] = "%.6f") -> None:
    """Writes a 2-D table atomically, one row a line, columns separated by a space.

    Args:
        path: destination.
        table: (R, C) array.
        fmt: ``printf`` format of one value, or one per column.
    """
    with atomic_write(path, "w") as handle:
        np.savetxt(handle, table, fmt=fmt, delimiter=" ")


#: Tolerance of "these three columns are unit vectors" (text normals are often %.6f).
_UNIT_TOLERANCE = 1e-3


def read_text_cloud(path: Path) -> PointCloud:
    """Reads 3 columns (points) or 6 (points and normals) of a text point cloud.

    Columns 4-6 are normals only when they are unit vectors (to :data:`_UNIT_TOLERANCE`);
    otherwise they are kept, with a warning, as the :data:`~normalstitch.io.cloud.COLUMNS`
    attributes ``red green blue`` (whole numbers 0-255) or ``column_4 .. column_6``.
    """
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
            record = FileRecord(COLUMNS, columns)
            log.warning("%s: columns 4-6 are not unit vectors, so they are read as the "
                        "attributes %s, not as normals", path, ", ".join(columns))
    return PointCloud(points=points, normals=normals, path=str(path), offset=offset,
                      source=table[:, :3], record=record)


def write_text_cloud(path: Path, points: np.ndarray, normals: np.ndarray | None, *,
                     double: bool, fields: dict[str, np.ndarray]) -> None:
    """Writes 3 or 6 columns: each coordinate column in the shortest of
    :func:`exact_text_format` that reads back exactly (so ``double`` needs no say), normals
    ``%.6f``. ``fields`` come empty (bare columns; ``write_point_cloud`` says what it leaves
    out).

    Args:
        path: destination ``.xyz`` or ``.txt``.
        points: (N, 3) float64 absolute coordinates.
        normals: (N, 3) or None.
    """
    table = points if normals is None else np.concatenate([points, normals], axis=1)
    fmt = [exact_text_format(points[:, c]) for c in range(3)]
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


#: Longest excerpt of a bad line an error message quotes (a binary or minified file can
#: have "lines" of megabytes).
QUOTE_CHARS = 200


def _quote(line: str) -> str:
    """``repr`` of a line for an error message, cut to :data:`QUOTE_CHARS` characters."""
    text = line.rstrip()
    if len(text) <= QUOTE_CHARS:
        return repr(text)
    return f"{text[:QUOTE_CHARS]!r}... ({len(text):,} characters)"


def _first_data_line(path: Path) -> tuple[int, str]:
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line_no, raw in enumerate(handle, start=1):
            if raw.split("#", 1)[0].strip():
                return line_no, raw.rstrip()
    return 0, ""


def _cols(allowed: Sequence[int]) -> str:
    return " or ".join(str(c) for c in allowed)


#: Text point clouds for the registry: bare columns, no named fields.
TEXT = FileFormat(
    name="text", read_suffixes=(".xyz", ".txt", ".pwn", ".xyzn"), write_suffixes=(".xyz", ".txt"),
    read=read_text_cloud, write=write_text_cloud, named_fields=False,
)

__all__ = [
    "TEXT",
    "exact_text_format",
    "read_text_cloud",
    "read_text_matrix",
    "write_text_cloud",
    "write_text_matrix",
]
