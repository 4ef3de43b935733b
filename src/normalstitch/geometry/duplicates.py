"""Exact duplicate points: collapse them before patching, scatter results back after."""

from __future__ import annotations

import numpy as np

__all__ = ["unique_rows"]


def unique_rows(points: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The first copy of every distinct row, in input order, and where each row went.

    A group of identical points larger than the patch size fills whole patches with one
    position, whose "normal" is then arbitrary, and copies in different patches disagree;
    estimating on the distinct points and giving every copy its point's normal makes
    duplicates cost nothing and mislead nothing. Rows are compared bit for bit (a void
    view, one ``np.unique`` sort: O(N log N), about a second per 10M points).

    Args:
        points: (N, 3) array.

    Returns:
        ``(keep, inverse)``: (U,) int64 indices of the first copies in increasing order and
        (N,) int64 positions into ``keep`` with ``points[keep][inverse] == points``; or
        ``(None, None)`` when every row is distinct (callers then use ``points`` as it is,
        so duplicate-free clouds keep their exact point order and results).
    """
    rows = np.ascontiguousarray(points)
    # -0.0 and 0.0 are the same coordinate but different bytes
    rows = rows + np.zeros((), dtype=rows.dtype)
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    if first.shape[0] == rows.shape[0]:
        return None, None
    # np.unique orders groups by key; re-rank them by their first occurrence
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return first[order].astype(np.int64), rank[inverse.ravel()].astype(np.int64)


def unique_rows_naive(points: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Reference for :func:`unique_rows`: a dict over row tuples, one row at a time."""
    seen: dict[tuple, int] = {}
    keep: list[int] = []
    inverse = []
    for i, row in enumerate(np.asarray(points)):
        key = tuple(float(v) for v in row)
        if key not in seen:
            seen[key] = len(keep)
            keep.append(i)
        inverse.append(seen[key])
    if len(keep) == len(inverse):
        return None, None
    return np.asarray(keep, dtype=np.int64), np.asarray(inverse, dtype=np.int64)
