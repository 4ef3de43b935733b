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


def config_help(config_name: str, usage: str, summary: str, examples: list[str]) -> str:
    """A ``--help`` text made from a top-level config file and its comments.

    Every top-level ``key: value  # comment`` of ``conf/<config_name>.yaml`` becomes one
    option line (continuation comment lines are appended), so the explanations live in one
    place, the config file, and ``--help`` cannot drift from it.

    Args:
        config_name: e.g. ``"predict"``.
        usage: the usage line; summary: one paragraph; examples: command lines.
    """
    import re
    from importlib.resources import files

    conf = files("normalstitch.conf")
    text = conf.joinpath(f"{config_name}.yaml").read_text()
    # the global nodes the file includes (e.g. `- inference: default`) hold as much of the
    # command's options as its own keys: listed after them
    lines: list[str] = []
    for group, option in re.findall(r"^\s+- (\w+): (\w+)", text.split("\n_self_")[0], re.M):
        node = conf.joinpath(group, f"{option}.yaml")
        if node.is_file() and node.read_text().startswith("# @package _global_"):
            lines += node.read_text().splitlines()
    options: list[list[str]] = []
    in_block = False
    for line in [*text.splitlines(), *lines]:
        top = re.match(r"^([a-z_]+):\s*(.*?)\s*(?:#\s?(.*))?$", line)
        if top and top.group(1) not in ("defaults", "hydra"):
            in_block = True
            options.append([top.group(1), top.group(2) or "", top.group(3) or ""])
        elif top or (line and not line.startswith(" ")):
            in_block = False
        elif in_block and options and re.match(r"^\s+#", line):
            options[-1][2] += " " + line.strip().lstrip("#").strip()
    width = max(len(key) for key, _, _ in options)
    rows = [f"  {key:<{width}}  [{value or '-'}]  {comment}".rstrip()
            for key, value, comment in options]
    return "\n".join([f"usage: {usage}", "", summary, "",
                      "options (key=value; the default in brackets, ??? = required):", *rows,
                      "", "examples:", *[f"  {e}" for e in examples], "",
                      "Hydra's own options: --hydra-help; the composed config: --cfg job.",
                      "Quote values with spaces or non-ASCII characters: input='\"my scan.laz\"'."])
