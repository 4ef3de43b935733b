"""Atomic file output: write to a temporary file in the target folder, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _default_mode() -> int:
    """Permissions a plain ``open(path, "w")`` would give: 0o666 minus the umask.

    ``mkstemp`` creates its file as 0o600, which would make every output private to its
    writer (and a shipped model unreadable to other users of a shared install).
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


#: Characters of the final name kept in the temporary name: a name near the 255-byte
#: limit plus the temporary prefix and suffix would otherwise fail only after the work.
_TMP_NAME_CHARS = 64


def replaceable_target(path: str | os.PathLike) -> tuple[Path, int]:
    """The file an atomic write of ``path`` replaces, and the mode the new file gets.

    A symlink is written through: its target is replaced and the link stays. An existing
    file keeps its permissions (a private 0600 output stays private); a new one gets what
    ``open()`` would give.

    Raises:
        PermissionError: the existing file is write-protected (no write permission bit, or
            not writable by this user): replacing it would override that protection.
    """
    final = Path(path)
    if final.is_symlink():
        final = Path(os.path.realpath(final))
    if final.exists() and not final.is_dir():
        mode = final.stat().st_mode & 0o7777
        if not mode & 0o222 or not os.access(final, os.W_OK):
            raise PermissionError(
                f"{final} is write-protected (mode {mode:04o}); not replacing it")
        return final, mode
    return final, _default_mode()


def _temporary(final: Path, suffix: str, stem: bool = False) -> tuple[int, str]:
    name = final.stem if stem else final.name
    return tempfile.mkstemp(prefix=f".{name[:_TMP_NAME_CHARS]}.", suffix=suffix, dir=final.parent)


def leftover_temporaries(path: str | os.PathLike) -> list[Path]:
    """The temporary files that writes of ``path`` left behind when killed by SIGKILL (the
    one signal no cleanup can follow): ``.<name>.<8 random>.tmp`` (:func:`atomic_write`)
    and ``.<stem>.<8 random><suffix>`` (:func:`atomic_path`) beside it. They never replace
    ``path``; a run that resumes removes them. Names truncated to the same 64 characters
    match too, so only a caller that writes every such output may remove them.
    """
    import re

    final = Path(path)
    if not final.parent.is_dir():
        return []
    random = r"\.[a-z0-9_]{8}"  # mkstemp's random part
    patterns = [re.escape(f".{final.name[:_TMP_NAME_CHARS]}") + random + r"\.tmp",
                re.escape(f".{final.stem[:_TMP_NAME_CHARS]}") + random + re.escape(final.suffix)]
    matches = re.compile("|".join(f"(?:{p})" for p in patterns)).fullmatch
    return sorted(p for p in final.parent.iterdir() if p.name.startswith(".") and matches(p.name))


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator:
    """Opens a temporary file beside ``path`` and renames it over ``path`` on success.

    A crash or exception leaves no half-written ``path`` behind (the temporary file is
    removed), so an output that exists is always complete. An existing file keeps its
    mode, a symlink its link (:func:`replaceable_target`).

    Args:
        path: final destination.
        mode: ``"wb"`` or ``"w"``.

    Yields:
        The open temporary file object.
    """
    path, file_mode = replaceable_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path, ".tmp")
    os.chmod(tmp, file_mode)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_path(path: str | os.PathLike) -> contextlib.AbstractContextManager[Path]:
    """Like :func:`atomic_write` but yields a temporary *path* for libraries that open files.

    The temporary name keeps ``path``'s suffix, since some writers choose the format by it.
    """

    @contextlib.contextmanager
    def _ctx() -> Iterator[Path]:
        final, file_mode = replaceable_target(path)
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _temporary(final, final.suffix, stem=True)
        os.close(fd)
        os.chmod(tmp, file_mode)
        try:
            yield Path(tmp)
            os.replace(tmp, final)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise

    return _ctx()
