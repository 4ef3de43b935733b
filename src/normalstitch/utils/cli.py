"""Command-line error reporting: a user's mistake is one clear line, not a traceback."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any

#: What a user's mistake raises here: bad values and files (ValueError: PointCloudError,
#: CheckpointError, config checks) and the file system's refusals (missing, permissions).
USER_ERRORS = (ValueError, OSError)


def user_errors(tool: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Wraps an entry point so that :data:`USER_ERRORS` end the program with one line,
    ``"<tool>: error: <message>"`` on stderr, and exit status 1.

    ``HYDRA_FULL_ERROR=1`` (or ``NORMALSTITCH_DEBUG=1``) keeps the traceback, for bug
    reports. Apply it inside ``@hydra.main`` so that Hydra's own traceback printing never
    sees the exception.
    """

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def run(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except USER_ERRORS as exc:
                if os.environ.get("HYDRA_FULL_ERROR") == "1" or os.environ.get("NORMALSTITCH_DEBUG") == "1":
                    raise
                print(f"{tool}: error: {exc}", file=sys.stderr)
                print(f"{tool}: (HYDRA_FULL_ERROR=1 shows the traceback)", file=sys.stderr)
                raise SystemExit(1) from None

        return run

    return wrap
