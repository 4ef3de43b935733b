"""Where the shared real data lives (never inside the repository)."""

from __future__ import annotations

import os
from pathlib import Path

from normalstitch.utils.config import repo_root

SHARED_DATA_ENV = "NORMALSTITCH_SHARED_DATA"


def shared_data_dir() -> Path | None:
    """The folder of shared real data, or ``None`` when it is not there.

    ``$NORMALSTITCH_SHARED_DATA`` wins when set (even if it names a missing folder, which
    then gives ``None`` rather than silently falling back); otherwise
    ``<repo root>/../shared/data``. A fresh clone has neither, and callers (tests, data
    sources) must skip or fail with a clear reason.

    Returns:
        The existing folder, or ``None``.
    """
    env = os.environ.get(SHARED_DATA_ENV)
    candidate = Path(env).expanduser() if env else repo_root().parent / "shared" / "data"
    return candidate if candidate.is_dir() else None
