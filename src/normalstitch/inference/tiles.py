"""Planning the tiles of a cloud too large to estimate at once (no torch, no file access).

A cloud is cut along X and Y into tiles whose *core* boxes partition the plane (the outer
ones reach to infinity, so every point lies in exactly one core) and whose *halo* boxes are
the cores widened by a margin at least one patch reach wide, so that every core point sees
the neighbourhood it has in the whole cloud. The cut works on a coarse XY histogram of the
points (:func:`grid_shape`, :func:`cell_index`, counted in one streaming pass): the cells
are split k-d style at the weighted median of the longer side until every tile's halo box
holds at most ``max_points_in_memory`` points (:func:`plan_tiles`), so dense parts get
small tiles and sparse parts large ones. The halo width comes from the patch radius
measured on a sample (:func:`patch_radius`, :func:`halo_width`; docs/predict.md, "Giant
files in tiles").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "HALO_SAFETY",
    "Tile",
    "cell_index",
    "grid_shape",
    "halo_width",
    "patch_radius",
    "plan_tiles",
]

#: Factor on the measured patch reach: the radius is the 90th percentile of a sample, so
#: sparser parts of a cloud have wider patches; the estimator checks every tile's patches
#: against its halo and widens the halo where one is cut anyway.
HALO_SAFETY = 1.5

#: Target mean points per histogram cell, as a share of the budget: a tile is a union of
#: cells, so cells must be well below the budget for the split to approach it.
_CELL_SHARE = 1 / 64
#: Histogram side bounds (cells per axis): enough to split, small enough to count cheaply.
_MIN_CELLS, _MAX_CELLS = 8, 2048


@dataclass(frozen=True)
class Tile:
    """One tile: a rectangle of histogram cells and its boxes in cloud coordinates.

    Attributes:
        cells: ``(i0, i1, j0, j1)``, the half-open X and Y cell ranges of the core.
        core: ``(x0, x1, y0, y1)``, the core box; sides on the cloud's border are +-inf,
            so the cores of a plan partition the plane (a point is in ``[x0, x1)``).
        halo: the core box widened by the halo width on every side.
        points: estimated points in the halo box (from the histogram; an upper bound).
    """

    cells: tuple[int, int, int, int]
    core: tuple[float, float, float, float]
    halo: tuple[float, float, float, float]
    points: int

    def in_core(self, xy: np.ndarray) -> np.ndarray:
        """(P,) bool: which of (P, >=2) points lie in the core box (half-open)."""
        x0, x1, y0, y1 = self.core
        return (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)

    def in_halo(self, xy: np.ndarray) -> np.ndarray:
        """(P,) bool: which of (P, >=2) points lie in the halo box (closed)."""
        x0, x1, y0, y1 = self.halo
        return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)

    def margin(self, xy: np.ndarray) -> np.ndarray:
        """(P,) distance in XY from each point to the nearest side of the halo box
        (inf where the box is unbounded there; negative outside)."""
        x0, x1, y0, y1 = self.halo
        return np.minimum.reduce([xy[:, 0] - x0, x1 - xy[:, 0], xy[:, 1] - y0, y1 - xy[:, 1]])


def grid_shape(lo: np.ndarray, hi: np.ndarray, num_points: int,
               max_points_in_memory: int) -> tuple[int, int]:
    """Cells per axis of the XY histogram: about ``64 N / budget`` cells in all, square
    in space (so a thin strip of a survey gets few cells across), within [8, 2048].

    Args:
        lo, hi: (>=2,) the cloud's lower and upper XY bounds.
        num_points: N.
        max_points_in_memory: the per-tile budget.
    """
    span = np.maximum(np.asarray(hi[:2], float) - np.asarray(lo[:2], float), 1e-12)
    cells = max(num_points / (max_points_in_memory * _CELL_SHARE), 1.0)
    side = math.sqrt(span[0] * span[1] / cells)  # cell side for square cells
    return tuple(int(np.clip(math.ceil(s / side), _MIN_CELLS, _MAX_CELLS)) for s in span)


def cell_index(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               shape: tuple[int, int]) -> np.ndarray:
    """(P,) int64 flat histogram cell (row-major, X first: ``i * gy + j``) of each point.

    Points on or beyond the bounds go to the border cells, so every point has one.
    """
    out = np.zeros(xy.shape[0], np.int64)
    for axis in (0, 1):
        width = max(float(hi[axis] - lo[axis]), 1e-12) / shape[axis]
        k = np.floor((xy[:, axis] - lo[axis]) / width).astype(np.int64)
        out = out * shape[axis] + np.clip(k, 0, shape[axis] - 1)
    return out


def plan_tiles(counts: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               max_points_in_memory: int, halo: float) -> list[Tile]:
    """Tiles whose halo boxes hold at most ``max_points_in_memory`` points each.

    A rectangle of cells is split at the weighted median of its longer side (in cells)
    while its halo box (the rectangle widened by ``halo``, counted over the cells it
    touches) holds more than the budget; rectangles of one cell cannot be split further.

    Args:
        counts: (GX, GY) int points per histogram cell (:func:`cell_index`).
        lo, hi: the XY bounds the histogram spans.
        max_points_in_memory: the budget of one tile (core + halo points).
        halo: the halo width, in cloud units (:func:`halo_width`).

    Returns:
        The tiles, their cores partitioning the plane, in X-then-Y order of their first cell.

    Raises:
        ValueError: a tile of one cell still exceeds the budget (a budget too small for
            the cloud's density and halo), naming what would fit.
    """
    counts = np.asarray(counts, dtype=np.int64)
    gx, gy = counts.shape
    width = np.array([max(float(hi[a] - lo[a]), 1e-12) / counts.shape[a] for a in (0, 1)])
    # integral image, so any rectangle's count is four lookups
    summed = np.zeros((gx + 1, gy + 1), np.int64)
    summed[1:, 1:] = counts.cumsum(0).cumsum(1)
    reach = [int(math.ceil(halo / width[a])) for a in (0, 1)]

    def count(i0: int, i1: int, j0: int, j1: int) -> int:
        i0, i1 = max(i0, 0), min(i1, gx)
        j0, j1 = max(j0, 0), min(j1, gy)
        return int(summed[i1, j1] - summed[i0, j1] - summed[i1, j0] + summed[i0, j0])

    def halo_count(r: tuple[int, int, int, int]) -> int:
        return count(r[0] - reach[0], r[1] + reach[0], r[2] - reach[1], r[3] + reach[1])

    done, todo = [], [(0, gx, 0, gy)]
    while todo:  # a loop over tiles, not points
        rect = todo.pop()
        i0, i1, j0, j1 = rect
        if halo_count(rect) <= max_points_in_memory:
            done.append(rect)
            continue
        if i1 - i0 == 1 and j1 - j0 == 1:
            raise ValueError(
                f"max_points_in_memory={max_points_in_memory}: one {width[0]:.3g} x "
                f"{width[1]:.3g} cell with its halo of {halo:.3g} holds {halo_count(rect)} "
                "points; raise max_points_in_memory (each tile must hold a patch "
                "neighbourhood of the densest part)")
        axis = 0 if (i1 - i0 >= j1 - j0 and i1 - i0 > 1) or j1 - j0 == 1 else 1
        block = counts[i0:i1, j0:j1]
        profile = np.cumsum(block.sum(axis=1 - axis))
        start = i0 if axis == 0 else j0
        size = i1 - i0 if axis == 0 else j1 - j0
        cut = int(np.searchsorted(profile, profile[-1] / 2.0)) + 1
        cut = start + min(max(cut, 1), size - 1)
        if axis == 0:
            todo += [(i0, cut, j0, j1), (cut, i1, j0, j1)]
        else:
            todo += [(i0, i1, j0, cut), (i0, i1, cut, j1)]
    tiles = []
    for rect in sorted(done):
        i0, i1, j0, j1 = rect
        edges = []
        for a, (c0, c1, g) in enumerate(((i0, i1, gx), (j0, j1, gy))):
            edges += [-np.inf if c0 == 0 else float(lo[a] + c0 * width[a]),
                      np.inf if c1 == g else float(lo[a] + c1 * width[a])]
        core = tuple(edges)
        box = (core[0] - halo, core[1] + halo, core[2] - halo, core[3] + halo)
        tiles.append(Tile(cells=rect, core=core, halo=box, points=halo_count(rect)))
    return tiles


def patch_radius(sample: np.ndarray, num_points: int, patch_size: int,
                 quantile: float = 0.9) -> float:
    """The distance to the ``patch_size``-th neighbour in the whole cloud, from a sample.

    In a uniform subsample of ``S`` of ``N`` points, the K-th neighbour of the cloud is
    about the ``k = K S / N``-th of the sample. Where that is under 8 the 8th is measured
    and scaled by ``sqrt(K S / (8 N))``, the law of a surface (scans are surfaces; a
    volume would scale by the cube root, larger: the halo check catches that).

    Args:
        sample: (S, 3) points drawn evenly from the cloud.
        num_points: N, the cloud's size.
        patch_size: K.
        quantile: of the per-point radii (sparser parts have wider patches).

    Returns:
        The radius, in the cloud's units.
    """
    sample = np.asarray(sample, dtype=np.float64)
    s = sample.shape[0]
    wanted = patch_size * s / max(num_points, 1)
    k = int(min(s - 1, max(8, round(wanted))))
    # a few thousand evenly spread queries estimate the quantile well enough
    queries = sample[:: max(1, s // 2000)]
    dist, _ = cKDTree(sample).query(queries, k=k + 1, workers=1)
    radius = float(np.quantile(dist[:, -1], quantile))
    return radius * math.sqrt(wanted / k) if wanted < k else radius


def halo_width(radius: float, refine_rings: Sequence[int] = (),
               patch_size: int = 256, safety: float = HALO_SAFETY,
               cloud_fit_neighbours: int = 0, cloud_fit_rings: int = 0) -> float:
    """How far a tile's halo reaches beyond its core.

    A patch that holds a core point has its centre within one radius of it and its members
    within two; the guided refinement reads rings of nearest neighbours further out
    (``refine_rings``, the k of each ring:
    :attr:`~normalstitch.stitching.refine_options.RefineOptions.support_ring_sizes`), a
    ring of k about ``radius * sqrt(k / K)`` wide (a surface), and a cloud fit head
    ``cloud_fit_rings`` rings of ``cloud_fit_neighbours`` beyond those.

    Args:
        radius: the patch radius (:func:`patch_radius`).
        refine_rings: the refinement's rings (empty: none).
        patch_size: K, to scale the rings.
        safety: factor on the sum (:data:`HALO_SAFETY`).
        cloud_fit_neighbours, cloud_fit_rings: the cloud fit head's reach (0: none;
            :func:`~normalstitch.models.cloud_fit.support_hops`).
    """
    def ring(neighbours: int) -> float:
        return radius * math.sqrt(max(neighbours, 0) / max(patch_size, 1))

    return safety * (2.0 * radius + sum(ring(int(k)) for k in refine_rings)
                     + cloud_fit_rings * ring(cloud_fit_neighbours))
