"""The one Markdown table writer of the reports (``evaluate``, ``report``)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]],
                   first_align: str = ":---") -> str:
    """A GitHub-flavoured Markdown table: the first column aligned by ``first_align``
    (``":---"`` left, ``"---"`` default), every other column right-aligned (numbers).

    Args:
        header: the column titles.
        rows: the cells of each row, as strings, one per column.
        first_align: the separator cell of the first column.

    Returns:
        The table's lines joined by newlines (no trailing newline).
    """
    def line(cells: Sequence[str]) -> str:
        # an empty cell is one space wide: "| | ours |", the usual corner of a table
        return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"

    lines = [line(header)]
    lines.append("|" + "|".join([first_align] + ["---:"] * (len(header) - 1)) + "|")
    lines += [line(row) for row in rows]
    return "\n".join(lines)
