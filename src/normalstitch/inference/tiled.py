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
whole-cloud run. The output is written in the input's order, chunk by chunk, with every
field of the input kept, then renamed into place.

The run is three stages, one code path for one process and for Lightning's ranks
(:func:`~normalstitch.batch_lightning.run_tiles_lightning`):

1. *prepare* (:func:`prepare_tiles`, one process): the passes above into a work folder;
   the small :class:`TiledPlan` describes it (broadcast to the other ranks);
2. *tiles* (:class:`TileRunner`, any process, any order): each tile's core results (and,
   for ``mst``, its own signs on the points it shares) to a file of its own;
3. *assemble* (:func:`assemble_tile` in plan order, then :func:`finish_tiled`, one
   process): the tiles' results into the (N, 3) normals file, each connected part of an
   mst tile flipped by the sequential parity rule, then the output.

The stages are here; the cell-order grid (plan, duplicates, centre layouts, gather) is in
:mod:`.tile_grid` and one tile's work (estimate, orient, results file, parity) in
:mod:`.tile_work`. Design, memory and orientation across tiles: docs/predict.md, "Giant
files in tiles".
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from normalstitch.geometry.orient import OrientOptions
from normalstitch.geometry.patch_members import check_patch_mode
from normalstitch.inference.tile_grid import (
    fps_centres,
    mark_duplicates,
    plan_grid,
    tile_fps_centres,
)
from normalstitch.inference.tile_work import parity_flips, run_tile, tile_path
from normalstitch.inference.tiled_files import (
    TILED_SUFFIXES,
    Frame,
    StreamSource,
    WorkFiles,
    read_pass,
    write_output,
)
from normalstitch.inference.tiles import Tile
from normalstitch.io.errors import io_error
from normalstitch.utils.timing import StageTimer

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_MAX_POINTS_IN_MEMORY", "TILED_SUFFIXES", "TileRunner", "TiledPlan",
           "assemble_tile", "estimate_tiled", "finish_tiled", "prepare_tiles", "remove_work"]

#: Default tile budget (core + halo points): about 0.3 KB a point while a tile is
#: estimated (tree, stitcher, refinement), so some 600 MB per tile.
DEFAULT_MAX_POINTS_IN_MEMORY = 2_000_000
#: Largest cloud whose patch centres are the farthest point sample of the whole cloud
#: (``centres="auto"``): that sample holds the distinct points and fpsample's structures,
#: about 40 bytes a point (0.8 GB here); larger clouds are sampled tile by tile.
WHOLE_CLOUD_FPS_MAX_POINTS = 20_000_000
_CENTRE_LAYOUTS = ("auto", "whole", "tiles")


@dataclasses.dataclass
class TiledPlan:
    """A prepared tiled run (:func:`prepare_tiles`): what the tile and assemble stages of
    any process need, small and picklable (rank 0 makes it and broadcasts it); the big
    arrays stay in ``folder``.

    Attributes:
        src, dst: the input and output paths.
        folder: the work folder of this run (every rank reads it, so on a filesystem they
            all see).
        chunk_size: points per read/write chunk.
        options: the orientation.
        confidence: whether a ``confidence`` field is written.
        frame: the estimator's float32 frame (orientation works in absolute coordinates).
        grid: the tiles (``tiles``: list of :class:`~.tiles.Tile`), the histogram's
            ``shape``, ``lo``, ``hi`` and ``starts`` ((cells + 1,) cell-order position of
            each cell's first point), ``halo``, ``radius``, ``duplicates``.
        num_points, num_finite, duplicates: rows of the input, finite rows, copies merged.
        layout: the centre layout used (``whole`` or ``tiles``).
        fps_patches: patch centres of that layout.
        patch_size: the estimator's K.
    """

    src: str
    dst: str
    folder: str
    chunk_size: int
    options: OrientOptions
    confidence: bool
    frame: Frame
    grid: dict[str, Any]
    num_points: int
    num_finite: int
    duplicates: int
    layout: str
    fps_patches: int
    patch_size: int

    @property
    def tiles(self) -> list[Tile]:
        return self.grid["tiles"]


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
    trainer: str | Mapping[str, Any] | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """Estimates the normals of a LAS/LAZ or ``.npy`` file tile by tile, streaming.

    Memory is bounded by the tile (``max_points_in_memory`` core + halo points) and one
    chunk, plus, up to :data:`WHOLE_CLOUD_FPS_MAX_POINTS` points, the whole-cloud farthest
    point sample (about 40 bytes a point while it runs: the coordinates and fpsample's
    tree) that makes the patch layout the whole-cloud run's. Temporary files (about 70
    bytes a point) go to ``work_dir``. Exact duplicate points are merged as the
    whole-cloud run merges them (estimated once, every copy gets the normal).

    The run has three stages, the same in one process and over several: *prepare*
    (:func:`prepare_tiles`: read pass, plan, duplicates, centres; one process), *tiles*
    (:class:`TileRunner`: each tile's results to its own file; with ``trainer`` the tiles
    are dealt out over the ranks) and *assemble* (:func:`assemble_tile` in plan order, then
    :func:`finish_tiled` writes the output; one process), so the output does not depend
    on how many processes ran the tiles.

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
            per point, so tiles change nothing; ``mst`` runs per tile and each connected
            part of a tile is flipped where most of its overlap with the tiles before it
            in the plan disagrees (parity propagated through the halos).
        confidence: add a per-point ``confidence`` field (LAS extra dimension, ``.npz``
            key; ``.npy`` holds six columns only and leaves it out).
        keep_attributes: must be True: a tiled output always keeps the input's fields
            (False is refused, so a caller asking for a plain file hears it).
        chunk_size: points per read/write chunk.
        work_dir: folder of the temporary files (default: beside the output); with ranks
            on several machines it must be on a filesystem they all see.
        centres: the patch centres: ``whole`` the whole cloud's farthest point sample
            (the whole-cloud run's patches, exactly), ``tiles`` a farthest point sample of
            each tile's core with the same overlap (memory bounded by the tile at any
            size; a different layout, so normals differ from the whole-cloud run's by
            about as much as two seeds do), ``auto`` whole up to
            :data:`WHOLE_CLOUD_FPS_MAX_POINTS` points, else tiles.
        trainer: None: every stage in this process; a preset of ``conf/trainer/``
            (``"ddp_cpu"``, ``"ddp"``, ``"multinode"``, ``"cpu"``) or a dict of
            ``lightning.pytorch.Trainer`` keys: the tiles split over Lightning's ranks
            (:func:`~normalstitch.batch_lightning.run_tiles_lightning`; several processes
            need a script, whose command line Lightning starts again per rank). The
            output is byte for byte the one-process run's.
        **settings: :class:`~normalstitch.inference.NormalEstimator` arguments
            (``patch_size overlap batch_size strategy refine device seed ...``).

    Returns:
        A summary: points, dropped (non-finite) rows, merged duplicates, tiles, halo,
        patch radius, the centre layout, patches (the FPS layout's and those run, halos
        counted twice), patches cut by a halo (0 unless the halo had to be widened too
        often), tiles flipped, seconds per stage (the tile stages summed over the ranks),
        ms per point, ``ranks`` (processes that ran tiles) and ``rank`` (this process's
        global rank). With ``trainer`` every rank returns rank 0's summary (with its own
        ``rank``), once the output is written.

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
    source = StreamSource(src, chunk_size)  # every rank: a missing input fails here, at once
    prepare = functools.partial(
        prepare_tiles, source, dst, estimator, max_points_in_memory=max_points_in_memory,
        options=options, confidence=confidence, work_dir=work_dir, centres=centres)
    if trainer is not None:
        from normalstitch.batch_lightning import run_tiles_lightning

        return run_tiles_lightning(prepare, estimator, trainer=trainer)
    started = time.perf_counter()
    timer = StageTimer(estimator.device)
    plan = prepare(timer=timer)
    try:
        runner = TileRunner(plan, estimator)
        stats, flipped = [], 0
        for number in range(len(plan.tiles)):
            stats.append(runner.run(number))
            # at once, in plan order (what several ranks do after all their tiles): the
            # tile's file goes, so the work folder is no larger than before the stages
            flipped += assemble_tile(plan, number, timer)
            log.info("tile %d/%d done (%d points in memory)", number + 1, len(plan.tiles),
                     stats[-1]["points"])
        return finish_tiled(plan, stats, flipped, timer, started)
    finally:
        remove_work(plan)


def prepare_tiles(source: StreamSource, dst: Path, estimator: Any, *, max_points_in_memory: int,
                  options: OrientOptions, confidence: bool, work_dir: str | os.PathLike | None,
                  centres: str, timer: StageTimer) -> TiledPlan:
    """Stage 1, in one process (rank 0): a new work folder in ``work_dir`` (default: the
    output's folder) holding the frame's points, the cells' bucketing, the duplicates'
    ``rep``, ``centres`` ((M,) sorted cell-order positions of the patch centres) and the
    NaN-filled ``normals`` (N, 3) and ``confidence`` (N,) that :func:`assemble_tile`
    fills. The folder is removed if this raises; else by :func:`remove_work`."""
    base = Path(work_dir) if work_dir is not None else dst.parent
    base.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=".normalstitch-tiles-", dir=base))
    try:
        files = WorkFiles(folder)
        chunk_size = source.chunk_size
        with timer("read"):
            frame, num_finite, _ = read_pass(source, files)
        if num_finite < estimator.patch_size:
            raise ValueError(f"The cloud has {num_finite} finite points, fewer than the patch "
                             f"size {estimator.patch_size}.")
        with timer("plan"):
            grid = plan_grid(files, num_finite, estimator, max_points_in_memory, chunk_size)
        with timer("duplicates"):
            duplicates = mark_duplicates(files, grid, chunk_size)
        num_distinct = num_finite - duplicates
        if num_distinct < estimator.patch_size:
            raise ValueError(f"The cloud has {num_distinct} distinct finite points, fewer than "
                             f"the patch size {estimator.patch_size}; pass a smaller patch_size "
                             f"(at most {num_distinct}).")
        layout = centres if centres != "auto" else (
            "whole" if num_distinct <= WHOLE_CLOUD_FPS_MAX_POINTS else "tiles")
        with timer("fps"):
            if layout == "whole":
                picked = fps_centres(files, num_finite, num_distinct, grid, estimator)
            else:
                picked = tile_fps_centres(files, num_distinct, grid, estimator)
        np.save(folder / "centres.npy", picked)
        files.create("normals", np.float32, (num_finite, 3), fill=np.nan)
        if confidence:
            files.create("confidence", np.float32, (num_finite,), fill=np.nan)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return TiledPlan(src=str(source.path), dst=str(dst), folder=str(folder),
                     chunk_size=chunk_size, options=options, confidence=bool(confidence),
                     frame=frame, grid=grid, num_points=source.num_points,
                     num_finite=num_finite, duplicates=int(duplicates), layout=layout,
                     fps_patches=int(picked.size), patch_size=int(estimator.patch_size))


class TileRunner:
    """Stage 2 in one process: runs tiles of a plan, in any order, each into its own file
    of the work folder (``tile_NNNNNN.npz``: ``pos`` (C,) the core points' cell-order
    positions, ``normals`` (C, 3) and ``confidence`` (C,) there, and for ``orient=mst``
    ``shared_pos`` (S,) / ``shared_normals`` (S, 3), the tile's own mst normals on the
    points it shares with other tiles; no two processes write one file). The sign of an
    mst tile is left to :func:`assemble_tile`, which needs the tiles before it."""

    def __init__(self, plan: TiledPlan, estimator: Any) -> None:
        self.plan, self.estimator = plan, estimator
        self.files = WorkFiles(Path(plan.folder))
        self.centres = self.files.read("centres")

    def run(self, number: int) -> dict[str, Any]:
        """Runs tile ``number`` of the plan; returns its counts (``patches_run``,
        ``patches_cut``, ``coverage_patches``, ``points`` in memory) and ``seconds`` per
        stage."""
        timer = StageTimer(self.estimator.device)
        stats = run_tile(number, self.plan, self.centres, self.files, self.estimator, timer)
        stats["seconds"] = dict(timer.seconds)
        return stats


def assemble_tile(plan: TiledPlan, number: int, timer: StageTimer) -> bool:
    """Stage 3, in one process, called for the tiles in plan order: tile ``number``'s file
    into the ``normals`` (and ``confidence``) of the work folder, then removed. Each
    connected part of an mst tile (its signs are consistent within a part, not across) is
    flipped when most of its points shared with tiles already assembled (earlier in the
    plan: the others are still NaN) disagree with their normals: the rule of a sequential
    run, whatever order or process ran the tiles. Returns whether any part was flipped."""
    files, path = WorkFiles(Path(plan.folder)), tile_path(plan.folder, number)
    with timer("assemble"):
        with np.load(path) as part:
            pos, normals = part["pos"], part["normals"]
            flip = parity_flips(files, part["shared_pos"], part["shared_normals"],
                                 part["shared_parts"])
            if flip.size:
                normals = np.where(np.isin(part["parts"], flip)[:, None], -normals, normals)
            out = files.map("normals", "r+")
            out[pos] = normals
            del out
            if plan.confidence:
                out = files.map("confidence", "r+")
                out[pos] = part["confidence"]
                del out
        path.unlink()
    return bool(flip.size)


def finish_tiled(plan: TiledPlan, stats: list[dict[str, Any]], flipped: int,
                 timer: StageTimer, started: float, ranks: int = 1) -> dict[str, Any]:
    """The output, from the assembled normals (after every tile's :func:`assemble_tile`),
    and the run's summary (``stats``: every tile's :meth:`TileRunner.run` result; their
    seconds are added to ``timer``'s, ``started``: the run's ``time.perf_counter()``)."""
    with timer("write"):
        write_output(StreamSource(Path(plan.src), plan.chunk_size), WorkFiles(Path(plan.folder)),
                     Path(plan.dst), plan.confidence, plan.chunk_size)
    seconds = dict(timer.seconds)
    for tile in stats:
        for stage, value in tile["seconds"].items():
            seconds[stage] = seconds.get(stage, 0.0) + value
    total = time.perf_counter() - started
    grid = plan.grid
    return {
        "input": plan.src, "output": plan.dst, "points": plan.num_points,
        "dropped_non_finite": plan.num_points - plan.num_finite,
        "merged_duplicates": plan.duplicates, "tiles": len(plan.tiles),
        "halo": grid["halo"], "patch_radius": grid["radius"], "centres": plan.layout,
        "patch_size": plan.patch_size, "fps_patches": plan.fps_patches,
        "patches_run": sum(s["patches_run"] for s in stats),
        "coverage_patches": sum(s["coverage_patches"] for s in stats),
        "patches_cut": sum(s["patches_cut"] for s in stats), "tiles_flipped": int(flipped),
        "max_tile_points": max((s["points"] for s in stats), default=0),
        "orient": plan.options.mode,
        "seconds": {k: round(v, 3) for k, v in seconds.items()},
        "ms_per_point": round(1e3 * total / plan.num_points, 5),
        "ranks": int(ranks), "rank": 0,
    }


def remove_work(plan: TiledPlan) -> None:
    """Removes the run's work folder (rank 0, when the run ends, well or not)."""
    shutil.rmtree(plan.folder, ignore_errors=True)
