"""The grid of a tiled run (:mod:`normalstitch.inference.tiled`) over its work files:
the plan and the bucketing pass by histogram cell, the exact duplicates, the two patch
centre layouts (whole cloud, tile by tile) and a tile's points gathered from the runs of
cells it covers.

Kept apart from the stages in ``tiled`` because it is the cell-order bookkeeping every
stage reads (prepare plans with it, a tile gathers with it) and knows nothing of patches,
stitching or orientation.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from normalstitch.geometry.duplicates import unique_rows
from normalstitch.geometry.patch_sets import inference_patch_count
from normalstitch.geometry.sampling import farthest_point_sample
from normalstitch.inference.tiled_files import WorkFiles
from normalstitch.inference.tiles import (
    Tile,
    cell_index,
    grid_shape,
    halo_width,
    patch_radius,
    plan_tiles,
)
from normalstitch.models.cloud_fit import support_hops

__all__ = ["first_copies", "fps_centres", "gather", "mark_duplicates", "plan_grid",
           "tile_fps_centres"]

#: Points of the even sample the patch radius is measured on.
_SAMPLE = 100_000


def plan_grid(files: WorkFiles, n: int, estimator: Any, budget: int, chunk: int) -> dict[str, Any]:
    """The histogram, halo and tiles, and the bucketing pass (a counting sort by cell):
    ``cells`` (points in cell order), ``order`` (their finite-row numbers), ``pos``
    (finite row -> position in cell order)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for start in range(0, n, chunk):
        pts = np.array(files.map("points")[start:start + chunk])
        lo, hi = np.minimum(lo, pts.min(0)), np.maximum(hi, pts.max(0))
    shape = grid_shape(lo, hi, n, budget)
    counts = np.zeros(shape[0] * shape[1], np.int64)
    for start in range(0, n, chunk):
        pts = np.array(files.map("points")[start:start + chunk])
        counts += np.bincount(cell_index(pts, lo, hi, shape), minlength=counts.size)
    step = max(1, n // _SAMPLE)
    sample = np.array(files.map("points")[::step])
    radius = patch_radius(sample, n, estimator.patch_size)
    refine = estimator.refine
    head = estimator.cloud_fit
    halo = halo_width(radius, refine.support_ring_sizes, estimator.patch_size,
                      cloud_fit_neighbours=head.k if head is not None else 0,
                      cloud_fit_rings=support_hops(head) if head is not None else 0)
    tiles = plan_tiles(counts.reshape(shape), lo, hi, budget, halo)
    starts = np.concatenate([[0], np.cumsum(counts)])
    fill = starts[:-1].copy()
    files.create("cells", np.float32, (n, 3))
    files.create("order", np.int64, (n,))
    files.create("pos", np.int64, (n,))
    for start in range(0, n, chunk):
        pts = np.array(files.map("points")[start:start + chunk])
        cell = cell_index(pts, lo, hi, shape)
        by_cell = np.argsort(cell, kind="stable")
        sorted_cells = cell[by_cell]
        first = np.searchsorted(sorted_cells, sorted_cells, side="left")
        slot = fill[sorted_cells] + (np.arange(cell.size) - first)
        fill += np.bincount(cell, minlength=fill.size)
        cells, order, pos = files.map("cells", "r+"), files.map("order", "r+"), files.map("pos", "r+")
        cells[slot] = pts[by_cell]
        order[slot] = start + by_cell
        pos[start + by_cell] = slot
        del cells, order, pos
    return {"tiles": tiles, "shape": shape, "starts": starts, "lo": lo, "hi": hi,
            "halo": float(halo), "radius": float(radius)}


def mark_duplicates(files: WorkFiles, grid: dict[str, Any], chunk: int) -> int:
    """Finds the exact duplicates of the cloud as the whole-cloud run does
    (:func:`~normalstitch.geometry.duplicates.unique_rows` on the float32 frame) and, if
    there are any, writes ``rep``: (N,) the cell-order position of each point's first copy
    (its own position for a distinct point). Copies are bit-identical, so they share a
    histogram cell, and within a cell the points keep their input order: runs of whole
    cells are deduplicated one at a time. Returns the number of copies beyond the first."""
    starts = grid["starts"]
    duplicates, first_cell = 0, 0
    while first_cell < starts.size - 1:
        # the whole cells that fit in one chunk (at least one cell)
        last = int(np.searchsorted(starts, starts[first_cell] + chunk, side="right")) - 1
        last = min(max(last, first_cell + 1), starts.size - 1)
        lo, hi = int(starts[first_cell]), int(starts[last])
        first_cell = last
        if hi == lo:
            continue
        keep, inverse = unique_rows(np.asarray(files.map("cells")[lo:hi]))
        if keep is None:
            continue
        if not duplicates:
            files.create("rep", np.int64, (int(starts[-1]),))
            for start in range(0, int(starts[-1]), chunk):
                rep = files.map("rep", "r+")
                rep[start:start + chunk] = np.arange(start, min(start + chunk, rep.shape[0]))
                del rep
        rep = files.map("rep", "r+")
        rep[lo:hi] = lo + keep[inverse]
        del rep
        duplicates += (hi - lo) - keep.size
    grid["duplicates"] = duplicates
    return duplicates


def first_copies(files: WorkFiles, pos: np.ndarray, grid: dict[str, Any]) -> np.ndarray:
    """(P,) the cell-order position of each point's first copy (``pos`` itself without
    duplicates): ``first_copies(...) == pos`` marks the distinct points."""
    if not grid.get("duplicates"):
        return pos
    return np.asarray(files.map("rep")[pos])


def fps_centres(files: WorkFiles, n: int, num_distinct: int, grid: dict[str, Any],
                estimator: Any) -> np.ndarray:
    """(M,) sorted cell-order positions of the whole cloud's FPS centres: the points the
    whole-cloud run centres its patches on (same frame, same seed, the same distinct
    points in the same order)."""
    m = inference_patch_count(num_distinct, estimator.patch_size, estimator.num_patches,
                              None if estimator.num_patches else estimator.overlap,
                              "estimate_tiled")
    pts = files.read("points")  # a plain read: no file pages resident beside the copy
    rows = None
    if grid.get("duplicates"):
        # the first copies in input order, as unique_rows keeps them
        first = np.zeros(n, bool)
        for start in range(0, n, 1 << 22):
            rep = np.asarray(files.map("rep")[start:start + (1 << 22)])
            slots = np.arange(start, start + rep.size)
            first[np.asarray(files.map("order")[start:start + rep.size])[rep == slots]] = True
        rows = np.flatnonzero(first)
        del first
        pts = pts[rows]
    picked = np.sort(farthest_point_sample(pts, m, seed=estimator.seed))
    del pts
    if rows is not None:
        picked = rows[picked]
    return np.sort(np.asarray(files.map("pos")[picked]))


def tile_fps_centres(files: WorkFiles, num_distinct: int, grid: dict[str, Any],
                     estimator: Any) -> np.ndarray:
    """(M,) sorted cell-order positions of the tile-by-tile centre layout: a farthest point
    sample of each tile's distinct core points, ``ceil(r n_core / K)`` of them (or the
    tile's share of ``num_patches``), so the overlap is the whole cloud's and memory is
    bounded by the tile. Each tile's sample starts from a point fixed by the seed."""
    k = estimator.patch_size
    picked = []
    cells = files.map("cells")
    for tile in grid["tiles"]:
        runs = _core_runs(tile, grid)
        pos = np.concatenate([np.arange(s, e) for s, e in runs])
        distinct = first_copies(files, pos, grid) == pos
        pos = pos[distinct]
        if not pos.size:
            continue
        if estimator.num_patches:
            m = round(estimator.num_patches * pos.size / num_distinct)
        else:
            m = math.ceil(estimator.overlap * pos.size / k)
        m = min(max(m, 1), pos.size)
        pts = np.concatenate([cells[s:e] for s, e in runs])[distinct]
        picked.append(pos[farthest_point_sample(pts, m, seed=estimator.seed)])
    del cells
    return np.sort(np.concatenate(picked))


def _core_runs(tile: Tile, grid: dict[str, Any]) -> list[tuple[int, int]]:
    """A tile's core as runs ``[start, end)`` of cell-order positions, one per X cell row."""
    return _cell_runs(grid, *tile.cells)


def _cell_runs(grid: dict[str, Any], i0: int, i1: int, j0: int, j1: int
               ) -> list[tuple[int, int]]:
    """The points of cells ``[i0, i1) x [j0, j1)`` as runs ``[start, end)`` of cell-order
    positions, one per X cell row (cells are numbered ``i * gy + j``)."""
    gy, starts = grid["shape"][1], grid["starts"]
    return [(int(starts[i * gy + j0]), int(starts[i * gy + j1])) for i in range(i0, i1)]


def gather(tile: Tile, grid: dict[str, Any], files: WorkFiles, halo: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A tile's points: (P, 3) float32 coordinates, (P,) their cell-order positions and
    (P,) bool core mask (by cell, so every point is in exactly one core)."""
    gx, gy = grid["shape"]
    width = (grid["hi"][:2] - grid["lo"][:2]) / np.array([gx, gy])
    reach = np.ceil(halo / np.maximum(width, 1e-12)).astype(int)
    i0, i1, j0, j1 = tile.cells
    a0, a1 = max(i0 - reach[0], 0), min(i1 + reach[0], gx)
    b0, b1 = max(j0 - reach[1], 0), min(j1 + reach[1], gy)
    starts = grid["starts"]
    runs = _cell_runs(grid, a0, a1, b0, b1)
    cells = files.map("cells")
    pts = np.concatenate([cells[s:e] for s, e in runs]).astype(np.float32)
    del cells
    pos = np.concatenate([np.arange(s, e) for s, e in runs])
    # the cell of each gathered point, from the runs' layout (points are sorted by cell)
    cell = np.searchsorted(starts, pos, side="right") - 1
    ci, cj = cell // gy, cell % gy
    core = (ci >= i0) & (ci < i1) & (cj >= j0) & (cj < j1)
    box = dataclasses.replace(tile, halo=(tile.core[0] - halo, tile.core[1] + halo,
                                          tile.core[2] - halo, tile.core[3] + halo))
    keep = core | box.in_halo(pts)
    return pts[keep], pos[keep], core[keep]
