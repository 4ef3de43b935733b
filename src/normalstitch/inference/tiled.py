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

import copy
import dataclasses
import logging
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.orient import OrientOptions, orient_normals
from normalstitch.geometry.patch_members import _members_at, check_patch_mode
from normalstitch.geometry.patch_sampling import normalize_patches
from normalstitch.geometry.patch_sets import _coverage_patches, inference_patch_count
from normalstitch.geometry.sampling import farthest_point_sample
from normalstitch.inference.inputs import UNIT_SCALE_RANGE
from normalstitch.inference.tiles import (
    Tile,
    cell_index,
    grid_shape,
    halo_width,
    patch_radius,
    plan_tiles,
)
from normalstitch.io.cloud import LARGE_COORDINATE
from normalstitch.io.errors import io_error
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.refine import refine_support
from normalstitch.utils.atomic import atomic_path
from normalstitch.utils.timing import StageTimer

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_MAX_POINTS_IN_MEMORY", "TILED_SUFFIXES", "estimate_tiled"]

#: Default tile budget (core + halo points): about 0.3 KB a point while a tile is
#: estimated (tree, stitcher, refinement), so some 600 MB per tile.
DEFAULT_MAX_POINTS_IN_MEMORY = 2_000_000
#: Input suffix -> output suffixes a tiled run writes (the same family keeps every field).
TILED_SUFFIXES = {".las": (".las", ".laz"), ".laz": (".las", ".laz"), ".npy": (".npy", ".npz")}
#: Points of the even sample the patch radius is measured on.
_SAMPLE = 100_000
#: How many times a tile's halo is widened (x1.5) when one of its patches leaves it.
_WIDEN_TRIES = 3


class _Source:
    """An input file read in chunks: absolute float64 coordinates (and LAS records)."""

    def __init__(self, path: Path, chunk_size: int) -> None:
        self.path, self.chunk_size = path, int(chunk_size)
        self.suffix = path.suffix.lower()
        if not path.is_file():
            raise io_error(path, "file not found", "Check the path.")
        if self.suffix not in TILED_SUFFIXES:
            raise io_error(path, f"tiled estimation reads {', '.join(TILED_SUFFIXES)}, not "
                                 f"{self.suffix}", "Convert it, or estimate it whole "
                                 "(without max_points_in_memory).")
        if self.suffix == ".npy":
            self.array = np.load(path, mmap_mode="r", allow_pickle=False)
            if self.array.ndim != 2 or self.array.shape[1] not in (3, 6) \
                    or self.array.dtype.kind not in "iuf":
                raise io_error(path, f"array has shape {self.array.shape} and dtype "
                                     f"{self.array.dtype}", "Store (N, 3) or (N, 6) numbers.")
            self.num_points = int(self.array.shape[0])
        else:
            import laspy

            with laspy.open(str(path)) as reader:
                self.header = copy.deepcopy(reader.header)
                self.num_points = int(reader.header.point_count)
        if self.num_points == 0:
            raise io_error(path, "the file contains no points", "Give a non-empty file.")
        # LAS is always recentred (read_las); an array only when it is far from the origin
        self.recenter = self.suffix != ".npy"

    def records(self) -> Iterator[Any]:
        """LAS/LAZ point records, ``chunk_size`` at a time."""
        import laspy

        with laspy.open(str(self.path)) as reader:
            yield from reader.chunk_iterator(self.chunk_size)

    def xyz(self) -> Iterator[np.ndarray]:
        """(C, 3) float64 absolute coordinates, in file order."""
        if self.suffix == ".npy":
            for start in range(0, self.num_points, self.chunk_size):
                yield np.asarray(self.array[start:start + self.chunk_size, :3], np.float64)
            return
        for chunk in self.records():
            yield np.stack([np.asarray(chunk.x), np.asarray(chunk.y), np.asarray(chunk.z)], 1)


@dataclasses.dataclass
class _Frame:
    """The estimator's float32 frame: ``f32((f64(f32(abs - centre)) - shift) / scale)``,
    which is what ``read_point_cloud`` then ``validate_cloud`` make of the whole cloud."""

    centre: np.ndarray
    shift: np.ndarray
    scale: float

    @classmethod
    def of_bounds(cls, lo: np.ndarray, hi: np.ndarray, recenter: bool) -> _Frame:
        """From the finite rows' float64 bounds (rounding is monotone, so the bounds of the
        float32 points are the rounded bounds)."""
        if not recenter:
            recenter = bool(max(np.abs(lo).max(), np.abs(hi).max()) > LARGE_COORDINATE)
        centre = 0.5 * (lo + hi) if recenter else np.zeros(3)
        lo32 = (lo - centre).astype(np.float32).astype(np.float64)
        hi32 = (hi - centre).astype(np.float32).astype(np.float64)
        shift = lo32 / 2.0 + hi32 / 2.0
        extent = float((hi32 / 2.0 - lo32 / 2.0).max()) * 2.0
        if extent == 0.0:
            raise ValueError("All points of the cloud coincide: normals are undefined.")
        inside = UNIT_SCALE_RANGE[0] <= extent <= UNIT_SCALE_RANGE[1]
        return cls(centre, shift, 1.0 if inside else extent)

    def points(self, absolute: np.ndarray) -> np.ndarray:
        """(C, 3) float64 absolute -> float32 estimator coordinates."""
        pts = (absolute - self.centre).astype(np.float32).astype(np.float64) - self.shift
        return (pts if self.scale == 1.0 else pts / self.scale).astype(np.float32)

    def absolute(self, points: np.ndarray) -> np.ndarray:
        """(C, 3) estimator coordinates -> float64 absolute (to float32 detail)."""
        return points.astype(np.float64) * self.scale + self.shift + self.centre


class _Files:
    """The temporary arrays of one run, as raw files read back in slices: plain reads keep
    the pages out of this process's resident memory, where a long-lived memory map of a
    50M-point file would pile them up."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def create(self, name: str, dtype: Any, shape: tuple[int, ...], fill: float = 0) -> None:
        """A new array file (filled with ``fill``, in chunks)."""
        mm = np.lib.format.open_memmap(self.folder / f"{name}.npy", "w+", dtype, shape)
        if fill:
            for start in range(0, shape[0], 1 << 20):
                mm[start:start + (1 << 20)] = fill
        del mm

    def map(self, name: str, mode: str = "r") -> np.memmap:
        """A memory map of an array file, to be dropped after one chunk or tile."""
        return np.load(self.folder / f"{name}.npy", mmap_mode=mode)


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
    **settings: Any,
) -> dict[str, Any]:
    """Estimates the normals of a LAS/LAZ or ``.npy`` file tile by tile, streaming.

    Memory is bounded by the tile (``max_points_in_memory`` core + halo points) and one
    chunk, plus the whole-cloud farthest point sample (about 80 bytes a point while it
    runs: the coordinates and fpsample's tree) that makes the patch layout the whole-cloud
    run's. Temporary files (about 60 bytes a point) go to ``work_dir``.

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
        **settings: :class:`~normalstitch.inference.NormalEstimator` arguments
            (``patch_size overlap batch_size strategy refine device seed ...``).

    Returns:
        A summary: points, dropped (non-finite) rows, tiles, halo, patch radius, patches
        (the FPS layout's and those run, halos counted twice), patches cut by a halo
        (0 unless the halo had to be widened too often), seconds per stage, ms per point.

    Raises:
        PointCloudError: unreadable input, or an output suffix the input's family cannot
            keep its fields in.
        ValueError: a budget too small for the cloud's density, bad settings.
    """
    from normalstitch.inference import NormalEstimator, load_model

    src, dst = Path(input_path), Path(output_path)
    options = OrientOptions.from_config(orient)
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
    source = _Source(src, chunk_size)
    timer = StageTimer(estimator.device)
    t_start = time.perf_counter()
    folder = Path(work_dir) if work_dir is not None else (dst.parent if str(dst.parent) else Path("."))
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".normalstitch-tiles-", dir=folder) as tmp:
        files = _Files(Path(tmp))
        with timer("read"):
            frame, num_finite, _ = _read_pass(source, files)
        if num_finite < estimator.patch_size:
            raise ValueError(f"The cloud has {num_finite} finite points, fewer than the patch "
                             f"size {estimator.patch_size}.")
        with timer("plan"):
            plan = _plan(files, num_finite, estimator, max_points_in_memory, chunk_size)
        with timer("fps"):
            centres = _fps_centres(files, num_finite, estimator)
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
            _write(source, files, dst, confidence, chunk_size)
    total = time.perf_counter() - t_start
    return {
        "input": str(src), "output": str(dst), "points": source.num_points,
        "dropped_non_finite": source.num_points - num_finite, "tiles": len(plan["tiles"]),
        "halo": plan["halo"], "patch_radius": plan["radius"],
        "patch_size": estimator.patch_size, "fps_patches": int(centres.size),
        "patches_run": stats["patches_run"], "coverage_patches": stats["coverage_patches"],
        "patches_cut": stats["patches_cut"], "tiles_flipped": stats["flipped"],
        "max_tile_points": stats["max_tile_points"], "orient": options.mode,
        "seconds": {k: round(v, 3) for k, v in timer.seconds.items()},
        "ms_per_point": round(1e3 * total / source.num_points, 5),
    }


def _read_pass(source: _Source, files: _Files) -> tuple[_Frame, int, bool]:
    """Pass 1: absolute coordinates of the finite rows to ``abs`` (and which rows are
    finite to ``finite``), then pass 1b: their estimator frame to ``points``.

    Returns:
        The frame, the number of finite rows, whether all rows are.
    """
    n = source.num_points
    files.create("abs", np.float64, (n, 3))
    files.create("finite", np.bool_, (n,))
    lo, hi, count, row = np.full(3, np.inf), np.full(3, -np.inf), 0, 0
    for xyz in source.xyz():
        good = np.isfinite(xyz).all(axis=1)
        rows = xyz[good]
        out, fin = files.map("abs", "r+"), files.map("finite", "r+")
        out[count:count + rows.shape[0]] = rows
        fin[row:row + good.size] = good
        del out, fin  # unmapped after each chunk, so its pages leave this process
        row += good.size
        if rows.size:
            lo, hi = np.minimum(lo, rows.min(0)), np.maximum(hi, rows.max(0))
        count += rows.shape[0]
    if count == 0:
        raise io_error(source.path, "no point has finite coordinates", "Check the file.")
    frame = _Frame.of_bounds(lo, hi, source.recenter)
    files.create("points", np.float32, (count, 3))
    for start in range(0, count, source.chunk_size):
        absolute = np.array(files.map("abs")[start:min(start + source.chunk_size, count)])
        out = files.map("points", "r+")
        out[start:start + absolute.shape[0]] = frame.points(absolute)
        del out
    return frame, count, count == n


def _plan(files: _Files, n: int, estimator: Any, budget: int, chunk: int) -> dict[str, Any]:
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


def _fps_centres(files: _Files, n: int, estimator: Any) -> np.ndarray:
    """(M,) sorted cell-order positions of the whole cloud's FPS centres: the points the
    whole-cloud run centres its patches on (same frame, same seed)."""
    m = inference_patch_count(n, estimator.patch_size, estimator.num_patches,
                              None if estimator.num_patches else estimator.overlap,
                              "estimate_tiled")
    pts = np.array(files.map("points"))
    rows = farthest_point_sample(pts, m, seed=estimator.seed)
    del pts
    return np.sort(np.asarray(files.map("pos")[np.sort(rows)]))


def _gather(tile: Tile, plan: dict[str, Any], files: _Files, halo: float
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


def _run_tile(tile: Tile, plan: dict[str, Any], centres: np.ndarray, files: _Files,
              estimator: Any, frame: _Frame, options: OrientOptions, with_confidence: bool,
              timer: StageTimer, stats: dict[str, int]) -> None:
    """Estimates one tile and writes its core points' normals (and confidence)."""
    halo = plan["halo"]
    for attempt in range(_WIDEN_TRIES + 1):
        with timer("gather"):
            pts, pos, core = _gather(tile, plan, files, halo)
        box = dataclasses.replace(tile, halo=(tile.core[0] - halo, tile.core[1] + halo,
                                              tile.core[2] - halo, tile.core[3] + halo))
        normals, conf, needed, cut, run, cover = _estimate_tile(
            pts, pos, core, centres, box, estimator, with_confidence, timer)
        if not cut or attempt == _WIDEN_TRIES:
            break
        log.info("a patch left the halo of tile %s: widening it to %.3g", tile.cells, halo * 1.5)
        halo *= 1.5
    if cut:
        log.warning("tile %s: %d patches still reach beyond its halo; their core points may "
                    "differ slightly from a whole-cloud run", tile.cells, cut)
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
            idx = _members_at(pts, c, k, tree, estimator.patch_mode)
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
    for c, idx in _coverage_patches(pts, covered, k, tree, estimator.seed, estimator.patch_mode):
        for start in range(0, c.size, batch):
            run(c[start:start + batch], idx[start:start + batch])
    with timer("refine"):
        normals, _, _ = stitcher.normals(pts, refine, estimator.strategy, tree=tree, at=core_idx)
    conf = stitcher.confidence() if with_confidence else None
    return normals, conf, needed, cut, done, done - fps_done


def _orient_tile(pts: np.ndarray, pos: np.ndarray, core: np.ndarray, needed: np.ndarray,
                 normals: np.ndarray, frame: _Frame, options: OrientOptions, files: _Files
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


def _write(source: _Source, files: _Files, dst: Path, with_confidence: bool,
           chunk: int) -> None:
    """The output, in the input's order, chunk by chunk, renamed into place at the end."""
    def per_chunk() -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
        row = finite_row = 0
        while row < source.num_points:
            stop = min(row + chunk, source.num_points)
            good = np.asarray(files.map("finite")[row:stop])
            pos = np.asarray(files.map("pos")[finite_row:finite_row + int(good.sum())])
            normals = np.full((stop - row, 3), np.nan, np.float32)
            normals[good] = files.map("normals")[pos]
            conf = None
            if with_confidence:
                conf = np.full(stop - row, np.nan, np.float32)
                conf[good] = files.map("confidence")[pos]
            yield normals, conf
            finite_row += int(good.sum())
            row = stop

    if source.suffix == ".npy":
        _write_npy(source, dst, per_chunk(), with_confidence)
    else:
        _write_las(source, dst, per_chunk(), with_confidence)


def _write_las(source: _Source, dst: Path, chunks: Iterator, with_confidence: bool) -> None:
    """The input's records with ``nx ny nz`` (and ``confidence``) extra dimensions, as
    :func:`~normalstitch.io.las.write_las_like` names and types them."""
    import laspy

    from normalstitch.io.fields import field_columns, retyped_fields
    from normalstitch.io.las import _NORMAL_DIMS, _clear_creation_date, _las_extra_type

    header = copy.deepcopy(source.header)
    probe = field_columns(np.zeros((1, 3), np.float32),
                          {"confidence": np.zeros(1, np.float32)} if with_confidence else None,
                          _NORMAL_DIMS)
    extra = set(header.point_format.extra_dimension_names)
    retyped = retyped_fields({name: header.point_format.dtype()[name] for name in extra},
                             probe, str(dst))
    if retyped:
        header.remove_extra_dims(retyped)
    have = set(header.point_format.dimension_names)
    new = [laspy.ExtraBytesParams(name=name, type=_las_extra_type(values.dtype))
           for name, values in probe.items() if name not in have]
    if new:
        header.add_extra_dims(new)
    copied = [name for name in source.header.point_format.dimension_names
              if name in set(header.point_format.dimension_names) and name not in probe]
    with atomic_path(dst) as tmp:
        with laspy.open(str(tmp), mode="w", header=header,
                        do_compress=dst.suffix.lower() == ".laz") as writer:
            for records, (normals, conf) in zip(source.records(), chunks):
                out = laspy.ScaleAwarePointRecord.zeros(len(records), header=header)
                for name in copied:  # raw integer X Y Z and every other field as read
                    out[name] = records[name]
                columns = field_columns(normals, {"confidence": conf} if with_confidence
                                        else None, _NORMAL_DIMS)
                for name, values in columns.items():
                    out[name] = values
                writer.write_points(out)
            evlrs = getattr(source.header, "evlrs", None)
            if evlrs:
                writer.write_evlrs(evlrs)
        if source.header.creation_date is None:
            _clear_creation_date(tmp)


def _write_npy(source: _Source, dst: Path, chunks: Iterator, with_confidence: bool) -> None:
    """``.npy`` (N, 6) (the input's float dtype when float32, else float64, so coordinates
    come back as read) or ``.npz`` ``points`` and ``normals`` (and ``confidence``)."""
    n = source.num_points
    dtype = np.float32 if source.array.dtype == np.float32 else np.float64
    with atomic_path(dst) as tmp:
        if dst.suffix.lower() == ".npy":
            out = np.lib.format.open_memmap(tmp, "w+", dtype, (n, 6))
            for start, (normals, _) in zip(range(0, n, source.chunk_size), chunks):
                stop = start + normals.shape[0]
                out[start:stop, :3] = source.array[start:stop, :3]
                out[start:stop, 3:] = normals
            out.flush()
            del out
            return
        # .npz: the normals into a plain .npy beside, then np.savez streams both arrays
        side = tmp.with_name(tmp.name + ".normals.npy")
        try:
            nm = np.lib.format.open_memmap(side, "w+", np.float32, (n, 4 if with_confidence else 3))
            for start, (normals, conf) in zip(range(0, n, source.chunk_size), chunks):
                stop = start + normals.shape[0]
                nm[start:stop, :3] = normals
                if with_confidence:
                    nm[start:stop, 3] = conf
            nm.flush()
            points = source.array[:, :3]
            arrays = {"points": points if points.dtype == dtype else np.asarray(points, dtype),
                      "normals": nm[:, :3]}
            if with_confidence:
                arrays["confidence"] = nm[:, 3]
            with open(tmp, "wb") as handle:
                np.savez(handle, **arrays)
            del nm, arrays
        finally:
            side.unlink(missing_ok=True)
