"""The work of one tile of a tiled run (:mod:`normalstitch.inference.tiled`, stage 2):
its points gathered, the whole-cloud estimator loop restricted to the patches that reach
its core, its own signs, and its results file; and the parity rule that the assemble
stage applies to an mst tile's parts from what that file holds.

Kept apart from the stages in ``tiled`` because this is the one part that runs the
network and the stitcher, per tile, in whatever process the tile is dealt to.
"""
from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.orient import OrientOptions, orient_mst_parts, orient_normals
from normalstitch.geometry.patch_members import members_at
from normalstitch.geometry.patch_sampling import normalize_patches
from normalstitch.geometry.patch_sets import coverage_patches
from normalstitch.inference.tile_grid import first_copies, gather
from normalstitch.inference.tiled_files import Frame, WorkFiles
from normalstitch.inference.tiles import Tile
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.cloud_fit import cloud_fit_rows, cloud_fit_support
from normalstitch.stitching.refine import refine_support
from normalstitch.utils.timing import StageTimer

if TYPE_CHECKING:  # annotations only: normalstitch.inference.tiled imports this module
    from normalstitch.inference.tiled import TiledPlan

log = logging.getLogger(__name__)

__all__ = ["parity_flips", "run_tile", "tile_path"]

#: How many times a tile's halo is widened (x1.5) when one of its patches leaves it.
_WIDEN_TRIES = 3


def run_tile(number: int, plan: TiledPlan, centres: np.ndarray, files: WorkFiles,
             estimator: Any, timer: StageTimer) -> dict[str, int]:
    """Estimates tile ``number`` and saves its core points' results (see
    :class:`~normalstitch.inference.tiled.TileRunner`); returns its patch counts and points
    in memory."""
    grid, tile = plan.grid, plan.tiles[number]
    halo = grid["halo"]
    for attempt in range(_WIDEN_TRIES + 1):
        with timer("gather"):
            pts, pos, core = gather(tile, grid, files, halo)
            first = first_copies(files, pos, grid)
            distinct = first == pos
        box = dataclasses.replace(tile, halo=(tile.core[0] - halo, tile.core[1] + halo,
                                              tile.core[2] - halo, tile.core[3] + halo))
        normals, conf, needed, cut, run, cover = _estimate_tile(
            pts[distinct], pos[distinct], core[distinct], centres, box, estimator,
            plan.confidence, timer)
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
            local = np.searchsorted(pos[distinct], first)
        normals, needed = normals[local], needed[local]
        conf = conf[local] if conf is not None else None
    with timer("orient"):
        normals, shared, parts = _orient_tile(pts, core, needed, normals, plan.frame,
                                              plan.options)
    with timer("write"):
        arrays = {"pos": pos[core], "normals": normals[core], "parts": parts[core],
                  "shared_pos": pos[shared], "shared_normals": normals[shared],
                  "shared_parts": parts[shared]}
        if plan.confidence:
            arrays["confidence"] = conf[core]
        _save_tile(plan.folder, number, **arrays)
    return {"patches_run": run, "patches_cut": cut, "coverage_patches": cover,
            "points": int(pts.shape[0])}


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
        ring = None  # the core's refinement neighbours, found once: the refinement reuses them
        if refine.active:
            support, ring = refine_support(pts, core_idx, refine, tree, return_neighbours=True)
            needed[support] = True
            del support
        else:
            needed[core_idx] = True
        # a cloud fit head runs where the refinement reads (the needed points) and reads
        # the stitch around them: those points need their patches too
        head, fit_rows, stitched = estimator.cloud_fit, None, needed
        if head is not None:
            fit_rows = np.flatnonzero(needed)
            stitched = needed.copy()
            stitched[cloud_fit_support(head, pts, fit_rows, tree)] = True
        # the whole cloud's FPS centres among this tile's points, as local indices
        local = np.flatnonzero(np.isin(pos, centres, assume_unique=True))
        covered = ~stitched  # only these points need a patch here
    stitcher = PatchStitcher(pts.shape[0], [estimator.strategy], sigma=estimator.sigma,
                             device="cpu", confidence=with_confidence or head is not None,
                             feature_dim=head.projected_dim if estimator.stitch_features else 0)
    done = cut = 0
    batch = estimator.batch_size

    def run(c: np.ndarray, idx: np.ndarray) -> None:
        nonlocal done
        with timer("patches"):
            local_pts, _ = normalize_patches(pts, idx, c)
        with timer("network"):
            t = torch.as_tensor(local_pts, device=estimator.device)
            normals, weights, *projected = (estimator._predict_patches(t, True)
                                            if estimator.stitch_features
                                            else estimator._predict_patches(t))
        with timer("stitching"):
            stitcher.add(torch.as_tensor(idx), normals.cpu(), weights.cpu(), t.cpu(),
                         slot_offset=done * k, features=projected[0] if projected else None)
        done += idx.shape[0]

    for start in range(0, local.size, batch):
        with timer("patches"):
            c = local[start:start + batch]
            idx = members_at(pts, c, k, tree, estimator.patch_mode)
            reach = stitched[idx].any(axis=1)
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
    cloud_fit = None
    if head is not None:
        inputs = stitcher.features() if estimator.stitch_features else stitcher.confidence()

        def cloud_fit(normals: np.ndarray) -> np.ndarray:
            out = normals.copy()
            out[fit_rows] = cloud_fit_rows(head, pts, normals, inputs, fit_rows, tree)
            return out

    with timer("refine"):
        normals, _, _ = stitcher.normals(pts, refine, estimator.strategy, tree=tree, at=core_idx,
                                         neighbours=ring, cloud_fit=cloud_fit,
                                         wide_head=estimator.wide_head)
    conf = stitcher.confidence() if with_confidence else None
    return normals, conf, needed, cut, done, done - fps_done


def _orient_tile(pts: np.ndarray, core: np.ndarray, needed: np.ndarray, normals: np.ndarray,
                 frame: Frame, options: OrientOptions
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signs of a tile on its own: per point (final) for up/direction/viewpoint; ``mst``
    over its needed points (core + refinement support).

    Returns:
        The (P, 3) normals; the local indices of the points whose mst signs decide the
        parity of their parts in :func:`~normalstitch.inference.tiled.assemble_tile`: the
        points it shares with other tiles (its needed points outside its core; empty for
        the other modes); (P,) the mst part of every point (-1 outside the needed points
        and for the other modes).
    """
    nothing = np.zeros(0, np.int64)
    parts = np.full(pts.shape[0], -1, np.int64)
    if options.mode == "none":
        return normals, nothing, parts
    out = normals.copy()
    rows = np.flatnonzero(needed if options.mode == "mst" else core)
    if options.mode != "mst":
        out[rows] = orient_normals(frame.absolute(pts[rows]), normals[rows], options)
        return out, nothing, parts
    out[rows], parts[rows] = orient_mst_parts(frame.absolute(pts[rows]), normals[rows],
                                              options.neighbours)
    return out, np.flatnonzero(needed & ~core), parts


def tile_path(folder: str | Path, number: int) -> Path:
    return Path(folder) / f"tile_{number:06d}.npz"


def _save_tile(folder: str | Path, number: int, **arrays: np.ndarray) -> None:
    """A tile's results, renamed into place when complete (a reader never sees half)."""
    path = tile_path(folder, number)
    part = path.with_name(path.stem + ".part")
    with open(part, "wb") as handle:
        np.savez(handle, **arrays)
    os.replace(part, path)


def parity_flips(files: WorkFiles, pos: np.ndarray, normals: np.ndarray, parts: np.ndarray
                 ) -> np.ndarray:
    """The labels of a tile's mst parts to flip: those whose (S, 3) ``normals`` at their
    shared cell-order positions ``pos`` ((S,) part labels ``parts``) disagree, by majority,
    with the normals already assembled there (NaN: not yet)."""
    if not pos.size:
        return np.zeros(0, np.int64)
    written = np.asarray(files.map("normals")[pos])
    known = np.isfinite(written).all(axis=1)
    if not known.any():
        return np.zeros(0, np.int64)
    agree = np.einsum("nd,nd->n", normals[known], written[known]) >= 0
    labels, inverse = np.unique(parts[known], return_inverse=True)
    disagree = np.bincount(inverse, weights=~agree, minlength=labels.size)
    total = np.bincount(inverse, minlength=labels.size)
    return labels[disagree > total - disagree]
