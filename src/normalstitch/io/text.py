"""Whitespace-separated numeric text files (.xyz/.txt/.pwn/.xyzn and the PCPNet side files)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from normalstitch.io.errors import io_error
from normalstitch.utils.atomic import atomic_write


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


__all__ = ["read_text_matrix", "read_text_matrix_naive", "write_text_matrix"]
