"""Normals of point-cloud files larger than memory: streamed, cut into tiles with halos.

:func:`estimate_tiled` reads a LAS/LAZ file with laspy's chunk iterator or an ``.npy`` by
memory map, in passes that each hold one chunk: the coordinates go to temporary files in
the estimator's float32 frame (the one :func:`~normalstitch.inference.inputs.validate_cloud`
gives the whole cloud, bit for bit), an XY histogram and an even sample are taken, the
tiles are planned (:mod:`.tiles`) and the points are bucketed by histogram cell (a counting
sort, so each tile reads a few contiguous runs). The patch centres are the farthest point
sample of the whole cloud, exactly the whole-cloud run's (same seed); every tile then runs
the patches that reach its core (and the refinement's support of it), members found in its
core + halo points, so core points get the candidates, stitch and refinement of the
whole-cloud run. Normals go to a temporary (N, 3) file tile by tile and the output is
written in the input's order, chunk by chunk, with every field of the input kept, then
renamed into place. Design, memory and orientation across tiles: docs/predict.md, "Giant
files in tiles".
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from normalstitch.geometry.duplicates import unique_rows
from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.orient import OrientOptions, orient_normals
from normalstitch.geometry.patch_members import check_patch_mode, members_at
from normalstitch.geometry.patch_sampling import normalize_patches
from normalstitch.geometry.patch_sets import coverage_patches, inference_patch_count
from normalstitch.geometry.sampling import farthest_point_sample
from normalstitch.inference.tiled_files import (
    TILED_SUFFIXES,
    Frame,
    StreamSource,
    WorkFiles,
    read_pass,
    write_output,
)
from normalstitch.inference.tiles import (
    Tile,
    cell_index,
    grid_shape,
    halo_width,
    patch_radius,
    plan_tiles,
)
from normalstitch.io.errors import io_error
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.refine import refine_support
from normalstitch.utils.timing import StageTimer

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_MAX_POINTS_IN_MEMORY", "TILED_SUFFIXES", "estimate_tiled"]

#: Default tile budget (core + halo points): about 0.3 KB a point while a tile is
#: estimated (tree, stitcher, refinement), so some 600 MB per tile.
DEFAULT_MAX_POINTS_IN_MEMORY = 2_000_000
#: Points of the even sample the patch radius is measured on.
_SAMPLE = 100_000
#: How many times a tile's halo is widened (x1.5) when one of its patches leaves it.
_WIDEN_TRIES = 3
#: Largest cloud whose patch centres are the farthest point sample of the whole cloud
#: (``centres="auto"``): that sample holds the distinct points and fpsample's structures,
#: about 40 bytes a point (0.8 GB here); larger clouds are sampled tile by tile.
WHOLE_CLOUD_FPS_MAX_POINTS = 20_000_000
_CENTRE_LAYOUTS = ("auto", "whole", "tiles")


def estimate_tiled(
    input_path: str | os.PathLike,
    output_path: str | os.PathLike,
    *,
    checkpoint: str | Path | None = None,
    estimator: Any = None,
    max_points_in_memory: int = DEFAULT_MAX_POINTS_IN_MEMORY,
    orient: str | dict | None = "none",
    confidence: bool = False,
    keep_attributes: bool = True,
    chunk_size: int = 1_000_000,
    work_dir: str | os.PathLike | None = None,
    centres: str = "auto",
    **settings: Any,
) -> dict[str, Any]:
    """Estimates the normals of a LAS/LAZ or ``.npy`` file tile by tile, streaming.

    Memory is bounded by the tile (``max_points_in_memory`` core + halo points) and one
    chunk, plus, up to :data:`WHOLE_CLOUD_FPS_MAX_POINTS` points, the whole-cloud farthest
    point sample (about 40 bytes a point while it runs: the coordinates and fpsample's
    tree) that makes the patch layout the whole-cloud run's. Temporary files (about 70
    bytes a point) go to ``work_dir``. Exact duplicate points are merged as the
    whole-cloud run merges them (estimated once, every copy gets the normal).

    Args:
        input_path: ``.las``, ``.laz`` or ``.npy`` ((N, 3) or (N, 6)).
        output_path: ``.las``/``.laz`` for a LAS input (every point record field, the
            header, VLRs and EVLRs kept, ``nx ny nz`` added as extra dimensions, as
            ``write_point_cloud(..., like=cloud)`` writes them); ``.npy`` ((N, 6)) or
            ``.npz`` (``points``, ``normals``) for an ``.npy``. Written atomically.
        checkpoint: the model (as :func:`~normalstitch.inference.estimate_normals`);
            ignored when ``estimator`` is given.
        estimator: a ready :class:`~normalstitch.inference.NormalEstimator` (its settings
            are used; ``settings`` must then be empty).
        max_points_in_memory: the most points a tile holds, halo included.
        orient: as in ``estimate_normals``. ``up``, ``direction`` and ``viewpoint`` are
            per point, so tiles change nothing; ``mst`` runs per tile and each tile is
            flipped where most of its overlap with the tiles done before disagrees
            (parity propagated through the halos).
        confidence: add a per-point ``confidence`` field (LAS extra dimension, ``.npz``
            key; ``.npy`` holds six columns only and leaves it out).
        keep_attributes: must be True: a tiled output always keeps the input's fields
            (False is refused, so a caller asking for a plain file hears it).
        chunk_size: points per read/write chunk.
        work_dir: folder of the temporary files (default: beside the output).
        centres: the patch centres: ``whole`` the whole cloud's farthest point sample
            (the whole-cloud run's patches, exactly), ``tiles`` a farthest point sample of
            each tile's core with the same overlap (memory bounded by the tile at any
            size; a different layout, so normals differ from the whole-cloud run's by
            about as much as two seeds do), ``auto`` whole up to
            :data:`WHOLE_CLOUD_FPS_MAX_POINTS` points, else tiles.
        **settings: :class:`~normalstitch.inference.NormalEstimator` arguments
            (``patch_size overlap batch_size strategy refine device seed ...``).

    Returns:
        A summary: points, dropped (non-finite) rows, merged duplicates, tiles, halo,
        patch radius, the centre layout, patches (the FPS layout's and those run, halos
        counted twice), patches cut by a halo (0 unless the halo had to be widened too
        often), seconds per stage, ms per point.

    Raises:
        PointCloudError: unreadable input, or an output suffix the input's family cannot
            keep its fields in.
        ValueError: a budget too small for the cloud's density, bad settings.
    """
    from normalstitch.inference import NormalEstimator, load_model

    src, dst = Path(input_path), Path(output_path)
    options = OrientOptions.from_config(orient)
    if centres not in _CENTRE_LAYOUTS:
        raise ValueError(f"estimate_tiled: centres must be one of {', '.join(_CENTRE_LAYOUTS)}, "
                         f"got {centres!r}")
    if not keep_attributes:
        raise ValueError("estimate_tiled always keeps the input's fields "
                         "(keep_attributes=False is not supported in tiles)")
    if dst.suffix.lower() not in TILED_SUFFIXES.get(src.suffix.lower(), ()):
        wanted = TILED_SUFFIXES.get(src.suffix.lower(), ())
        raise io_error(dst, f"a tiled run of a {src.suffix} file writes "
                            f"{' or '.join(wanted) or 'nothing'}",
                       "Pick one of those, then convert the result if another format is needed.")
    if estimator is None:
        model = load_model(checkpoint, device=settings.get("device") or "cpu")
        estimator = NormalEstimator(model, **settings)
    elif settings:
        raise ValueError(f"estimate_tiled: pass settings to the estimator, not both "
                         f"(got {sorted(settings)})")
    check_patch_mode(estimator.patch_mode, "estimate_tiled: patch_mode")
    source = StreamSource(src, chunk_size)
    timer = StageTimer(estimator.device)
    t_start = time.perf_counter()
    folder = Path(work_dir) if work_dir is not None else (dst.parent if str(dst.parent) else Path("."))
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".normalstitch-tiles-", dir=folder) as tmp:
        files = WorkFiles(Path(tmp))
        with timer("read"):
            frame, num_finite, _ = read_pass(source, files)
        if num_finite < estimator.patch_size:
            raise ValueError(f"The cloud has {num_finite} finite points, fewer than the patch "
                             f"size {estimator.patch_size}.")
        with timer("plan"):
            plan = _plan(files, num_finite, estimator, max_points_in_memory, chunk_size)
        with timer("duplicates"):
            duplicates = _mark_duplicates(files, plan, chunk_size)
        num_distinct = num_finite - duplicates
        if num_distinct < estimator.patch_size:
            raise ValueError(f"The cloud has {num_distinct} distinct finite points, fewer than "
                             f"the patch size {estimator.patch_size}; pass a smaller patch_size "
                             f"(at most {num_distinct}).")
        layout = centres if centres != "auto" else (
            "whole" if num_distinct <= WHOLE_CLOUD_FPS_MAX_POINTS else "tiles")
        with timer("fps"):
            if layout == "whole":
                centres = _fps_centres(files, num_finite, num_distinct, plan, estimator)
            else:
                centres = _tile_fps_centres(files, num_distinct, plan, estimator)
        stats = {"patches_run": 0, "patches_cut": 0, "coverage_patches": 0, "flipped": 0,
                 "max_tile_points": 0}
        files.create("normals", np.float32, (num_finite, 3), fill=np.nan)
        if confidence:
            files.create("confidence", np.float32, (num_finite,), fill=np.nan)
        for number, tile in enumerate(plan["tiles"]):
            _run_tile(tile, plan, centres, files, estimator, frame, options, confidence,
                      timer, stats)
            log.info("tile %d/%d done (%d points in memory)", number + 1, len(plan["tiles"]),
                     stats["last_tile_points"])
        with timer("write"):
            write_output(source, files, dst, confidence, chunk_size)
    total = time.perf_counter() - t_start
    return {
        "input": str(src), "output": str(dst), "points": source.num_points,
        "dropped_non_finite": source.num_points - num_finite,
        "merged_duplicates": int(duplicates), "tiles": len(plan["tiles"]),
        "halo": plan["halo"], "patch_radius": plan["radius"], "centres": layout,
        "patch_size": estimator.patch_size, "fps_patches": int(centres.size),
        "patches_run": stats["patches_run"], "coverage_patches": stats["coverage_patches"],
        "patches_cut": stats["patches_cut"], "tiles_flipped": stats["flipped"],
        "max_tile_points": stats["max_tile_points"], "orient": options.mode,
        "seconds": {k: round(v, 3) for k, v in timer.seconds.items()},
        "ms_per_point": round(1e3 * total / source.num_points, 5),
    }


def _plan(files: WorkFiles, n: int, estimator: Any, budget: int, chunk: int) -> dict[str, Any]:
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
    halo = halo_width(radius, int(refine.neighbours) if refine.active else 0,
                      refine.support_rings, estimator.patch_size)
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


def _mark_duplicates(files: WorkFiles, plan: dict[str, Any], chunk: int) -> int:
    """Finds the exact duplicates of the cloud as the whole-cloud run does
    (:func:`~normalstitch.geometry.duplicates.unique_rows` on the float32 frame) and, if
    there are any, writes ``rep``: (N,) the cell-order position of each point's first copy
    (its own position for a distinct point). Copies are bit-identical, so they share a
    histogram cell, and within a cell the points keep their input order: runs of whole
    cells are deduplicated one at a time. Returns the number of copies beyond the first."""
    starts = plan["starts"]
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
    plan["duplicates"] = duplicates
    return duplicates


def _distinct(files: WorkFiles, pos: np.ndarray, plan: dict[str, Any]) -> np.ndarray:
    """(P,) bool: which of these cell-order positions hold a point's first copy."""
    if not plan.get("duplicates"):
        return np.ones(pos.shape[0], bool)
    return np.asarray(files.map("rep")[pos]) == pos


def _fps_centres(files: WorkFiles, n: int, num_distinct: int, plan: dict[str, Any],
                 estimator: Any) -> np.ndarray:
    """(M,) sorted cell-order positions of the whole cloud's FPS centres: the points the
    whole-cloud run centres its patches on (same frame, same seed, the same distinct
    points in the same order)."""
    m = inference_patch_count(num_distinct, estimator.patch_size, estimator.num_patches,
                              None if estimator.num_patches else estimator.overlap,
                              "estimate_tiled")
    pts = files.read("points")  # a plain read: no file pages resident beside the copy
    rows = None
    if plan.get("duplicates"):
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


def _tile_fps_centres(files: WorkFiles, num_distinct: int, plan: dict[str, Any],
                      estimator: Any) -> np.ndarray:
    """(M,) sorted cell-order positions of the tile-by-tile centre layout: a farthest point
    sample of each tile's distinct core points, ``ceil(r n_core / K)`` of them (or the
    tile's share of ``num_patches``), so the overlap is the whole cloud's and memory is
    bounded by the tile. Each tile's sample starts from a point fixed by the seed."""
    k = estimator.patch_size
    picked = []
    cells = files.map("cells")
    for tile in plan["tiles"]:
        runs = _core_runs(tile, plan)
        pos = np.concatenate([np.arange(s, e) for s, e in runs])
        distinct = _distinct(files, pos, plan)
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


def _core_runs(tile: Tile, plan: dict[str, Any]) -> list[tuple[int, int]]:
    """A tile's core as runs ``[start, end)`` of cell-order positions, one per X cell row."""
    i0, i1, j0, j1 = tile.cells
    gy, starts = plan["shape"][1], plan["starts"]
    return [(int(starts[i * gy + j0]), int(starts[i * gy + j1])) for i in range(i0, i1)]


def _gather(tile: Tile, plan: dict[str, Any], files: WorkFiles, halo: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A tile's points: (P, 3) float32 coordinates, (P,) their cell-order positions and
    (P,) bool core mask (by cell, so every point is in exactly one core)."""
    gx, gy = plan["shape"]
    width = (plan["hi"][:2] - plan["lo"][:2]) / np.array([gx, gy])
    reach = np.ceil(halo / np.maximum(width, 1e-12)).astype(int)
    i0, i1, j0, j1 = tile.cells
    a0, a1 = max(i0 - reach[0], 0), min(i1 + reach[0], gx)
    b0, b1 = max(j0 - reach[1], 0), min(j1 + reach[1], gy)
    starts = plan["starts"]
    runs = [(starts[i * gy + b0], starts[i * gy + b1]) for i in range(a0, a1)]  # per row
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


def _run_tile(tile: Tile, plan: dict[str, Any], centres: np.ndarray, files: WorkFiles,
              estimator: Any, frame: Frame, options: OrientOptions, with_confidence: bool,
              timer: StageTimer, stats: dict[str, int]) -> None:
    """Estimates one tile and writes its core points' normals (and confidence)."""
    halo = plan["halo"]
    for attempt in range(_WIDEN_TRIES + 1):
        with timer("gather"):
            pts, pos, core = _gather(tile, plan, files, halo)
            distinct = _distinct(files, pos, plan)
        box = dataclasses.replace(tile, halo=(tile.core[0] - halo, tile.core[1] + halo,
                                              tile.core[2] - halo, tile.core[3] + halo))
        normals, conf, needed, cut, run, cover = _estimate_tile(
            pts[distinct], pos[distinct], core[distinct], centres, box, estimator,
            with_confidence, timer)
        if not cut or attempt == _WIDEN_TRIES:
            break
        log.info("a patch left the halo of tile %s: widening it to %.3g", tile.cells, halo * 1.5)
        halo *= 1.5
    if cut:
        log.warning("tile %s: %d patches still reach beyond its halo; their core points may "
                    "differ slightly from a whole-cloud run", tile.cells, cut)
    if not distinct.all():
        # every copy gets its first copy's results (a copy shares its first copy's cell, so
        # the first copy was gathered too); orientation then sees every copy, as whole
        with timer("gather"):
            first = np.searchsorted(pos[distinct], np.asarray(files.map("rep")[pos]))
        normals, needed = normals[first], needed[first]
        conf = conf[first] if conf is not None else None
    stats["patches_cut"] += cut
    stats["patches_run"] += run
    stats["coverage_patches"] += cover
    stats["last_tile_points"] = int(pts.shape[0])
    stats["max_tile_points"] = max(stats["max_tile_points"], int(pts.shape[0]))
    with timer("orient"):
        if options.mode != "none":
            normals, flipped = _orient_tile(pts, pos, core, needed, normals, frame, options,
                                            files)
            stats["flipped"] += int(flipped)
    with timer("write"):
        out = files.map("normals", "r+")
        out[pos[core]] = normals[core]
        del out
        if with_confidence:
            out = files.map("confidence", "r+")
            out[pos[core]] = conf[core]
            del out


@torch.inference_mode()
def _estimate_tile(pts: np.ndarray, pos: np.ndarray, core: np.ndarray, centres: np.ndarray,
                   box: Tile, estimator: Any, with_confidence: bool, timer: StageTimer
                   ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, int, int, int]:
    """The whole-cloud estimator loop restricted to the patches that reach the core.

    Returns:
        normals (P, 3) (final on the core, NaN or partial elsewhere), confidence (P,) or
        None, the needed mask (core + refinement support), patches whose ball leaves the
        halo box, patches run, coverage patches.
    """
    k, refine = estimator.patch_size, estimator.refine
    with timer("patches"):
        tree = build_tree(pts)
        core_idx = np.flatnonzero(core)
        needed = np.zeros(pts.shape[0], bool)
        needed[refine_support(pts, core_idx, refine, tree) if refine.active else core_idx] = True
        # the whole cloud's FPS centres among this tile's points, as local indices
        local = np.flatnonzero(np.isin(pos, centres, assume_unique=True))
        covered = ~needed  # only the needed points need a patch here
    stitcher = PatchStitcher(pts.shape[0], [estimator.strategy], sigma=estimator.sigma,
                             device="cpu", confidence=with_confidence)
    done = cut = 0
    batch = estimator.batch_size

    def run(c: np.ndarray, idx: np.ndarray) -> None:
        nonlocal done
        with timer("patches"):
            local_pts, _ = normalize_patches(pts, idx, c)
        with timer("network"):
            t = torch.as_tensor(local_pts, device=estimator.device)
            normals, weights = estimator._predict_patches(t)
        with timer("stitching"):
            stitcher.add(torch.as_tensor(idx), normals.cpu(), weights.cpu(), t.cpu(),
                         slot_offset=done * k)
        done += idx.shape[0]

    for start in range(0, local.size, batch):
        with timer("patches"):
            c = local[start:start + batch]
            idx = members_at(pts, c, k, tree, estimator.patch_mode)
            reach = needed[idx].any(axis=1)
            c, idx = c[reach], idx[reach]
            covered[idx.ravel()] = True
            # exact only if the patch's ball lies inside the halo box (all its points here)
            radius = np.linalg.norm(pts[idx] - pts[c][:, None], axis=2).max(axis=1)
            cut += int((box.margin(pts[c]) < radius).sum())
        if c.size:
            run(c, idx)
    fps_done = done
    # points no FPS patch covers (rare): coverage rounds among this tile's needed points
    for c, idx in coverage_patches(pts, covered, k, tree, estimator.seed, estimator.patch_mode):
        for start in range(0, c.size, batch):
            run(c[start:start + batch], idx[start:start + batch])
    with timer("refine"):
        normals, _, _ = stitcher.normals(pts, refine, estimator.strategy, tree=tree, at=core_idx)
    conf = stitcher.confidence() if with_confidence else None
    return normals, conf, needed, cut, done, done - fps_done


def _orient_tile(pts: np.ndarray, pos: np.ndarray, core: np.ndarray, needed: np.ndarray,
                 normals: np.ndarray, frame: Frame, options: OrientOptions, files: WorkFiles
                 ) -> tuple[np.ndarray, bool]:
    """Signs of a tile: per point for up/direction/viewpoint; ``mst`` over its needed
    points, then flipped as a whole when most of the points it shares with tiles already
    written (its needed points outside its core) disagree with them."""
    out = normals.copy()
    rows = np.flatnonzero(needed if options.mode == "mst" else core)
    out[rows] = orient_normals(frame.absolute(pts[rows]), normals[rows], options)
    if options.mode != "mst":
        return out, False
    shared = np.flatnonzero(needed & ~core)
    if not shared.size:
        return out, False
    written = np.asarray(files.map("normals")[pos[shared]])
    known = np.isfinite(written).all(axis=1)
    if not known.any():
        return out, False
    agree = np.einsum("nd,nd->n", out[shared[known]], written[known])
    flip = bool((agree < 0).sum() > (agree >= 0).sum())
    return (-out if flip else out), flip


