"""The one exception type of the I/O layer."""

from __future__ import annotations

import os


class PointCloudError(ValueError):
    """A point-cloud or mesh file (or an array bound for one) is missing, malformed or unsupported.

    Messages name the file, the problem and what to do, so that a user can fix the input
    without reading the code. It subclasses ``ValueError`` as every bad-input error of the
    project does (see ``docs/ARCHITECTURE.md``).
    """


def io_error(path: str | os.PathLike | None, problem: str, fix: str) -> PointCloudError:
    """Builds a :class:`PointCloudError` with the standard "file: problem; fix" message.

    Args:
        path: the file concerned (``None`` for in-memory arrays).
        problem: what is wrong, e.g. ``"line 7 has 4 columns"``.
        fix: what the user should do about it.

    Returns:
        The error, ready to ``raise``.
    """
    where = f"{os.fspath(path)!r}" if path is not None else "<array>"
    return PointCloudError(f"{where}: {problem}. {fix}")


def library_error(path: str | os.PathLike, kind: str, err: Exception) -> PointCloudError:
    """Wraps a parsing library's exception (raise it ``from err``).

    Only the first line of the library's message is kept (pydantic-style errors span many
    lines), capped so that a message stays readable.

    Args:
        path: the file being read.
        kind: what the file should have been, e.g. ``"PLY file"``.
        err: the library's exception.

    Returns:
        The error, ready to ``raise ... from err``.
    """
    first = (str(err).strip().splitlines() or [""])[0][:200]
    return io_error(
        path,
        f"not a readable {kind} ({type(err).__name__}: {first})",
        "The file may be truncated or corrupt; re-export it.",
    )
