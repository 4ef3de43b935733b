"""The ``Shape`` record every data source returns, and the benchmark's category names."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from normalstitch.utils.checks import rows_of_three

#: Metric keys of the PCPNet protocol, in the order of the paper's tables.
CATEGORIES: tuple[str, ...] = ("none", "low", "med", "high", "gradient", "stripes")

#: Display names for tables.
CATEGORY_LABELS: dict[str, str] = {
    "none": "None",
    "low": "Low",
    "med": "Med",
    "high": "High",
    "gradient": "Gradient",
    "stripes": "Stripes",
}

#: Category of clouds outside the protocol (real scans, user files).
UNKNOWN_CATEGORY = "unknown"

#: Largest accepted deviation of a ground-truth normal's length from 1. Text files store
#: about 6 digits, so their normals are off by ~1e-6; anything far beyond is a bug.
UNIT_TOLERANCE = 1e-3

#: Normals farther than this from unit length are rescaled; float32 rounding stays below it.
_RESCALE_ABOVE = 1e-6


@dataclass
class Shape:
    """One evaluation or training cloud with ground-truth normals.

    ``__post_init__`` coerces dtypes (float32 coordinates, int64 indices), rescales normals
    to unit length when they are within :data:`UNIT_TOLERANCE` of it, and raises
    ``ValueError`` naming the shape for anything else that is wrong.

    Attributes:
        name: e.g. ``"sphere_noise_white_1.00e-02"`` or ``"armadillo100k"``.
        category: one of :data:`CATEGORIES` or ``"unknown"``.
        points: (N, 3) float32 coordinates.
        normals: (N, 3) float32 unit ground-truth normals (unoriented).
        eval_idx: (E,) int64 evaluation subset (PCPNet: the ``.pidx`` points).
        base_name: the clean shape it was derived from (``"sphere"``).
    """

    name: str
    category: str
    points: np.ndarray
    normals: np.ndarray
    eval_idx: np.ndarray
    base_name: str

    def __post_init__(self) -> None:
        """Validates the arrays and coerces them to the project's dtypes."""
        where = f"Shape {self.name!r}"
        if self.category not in CATEGORIES and self.category != UNKNOWN_CATEGORY:
            raise ValueError(
                f"{where}: category {self.category!r} is not one of "
                f"{list(CATEGORIES) + [UNKNOWN_CATEGORY]}"
            )
        points = np.ascontiguousarray(
            rows_of_three(f"{where}: points", self.points, np.float32, min_rows=1))
        n = points.shape[0]
        normals = np.array(self.normals, dtype=np.float64)  # a copy: rescaled in place below
        if normals.shape != (n, 3):
            raise ValueError(
                f"{where}: normals must have shape ({n}, 3) like the points, got {normals.shape}"
            )
        if not np.isfinite(points).all():
            bad = int((~np.isfinite(points).all(axis=1)).sum())
            raise ValueError(f"{where}: {bad} of {n} points have a NaN/inf coordinate")
        if not np.isfinite(normals).all():
            bad = int((~np.isfinite(normals).all(axis=1)).sum())
            raise ValueError(f"{where}: {bad} of {n} normals have a NaN/inf component")
        length = np.linalg.norm(normals, axis=1)
        off = np.abs(length - 1.0)
        if off.max() > UNIT_TOLERANCE:
            worst = int(off.argmax())
            raise ValueError(
                f"{where}: ground-truth normals must be unit length; {int((off > UNIT_TOLERANCE).sum())}"
                f" of {n} are not (row {worst} has length {length[worst]:.6g})"
            )
        eval_idx = np.asarray(self.eval_idx)
        if eval_idx.ndim != 1 or eval_idx.size == 0:
            raise ValueError(f"{where}: eval_idx must be a non-empty 1-D array, got {eval_idx.shape}")
        if not np.issubdtype(eval_idx.dtype, np.integer):
            raise ValueError(f"{where}: eval_idx must hold integers, got dtype {eval_idx.dtype}")
        eval_idx = np.ascontiguousarray(eval_idx, dtype=np.int64)
        if eval_idx.min() < 0 or eval_idx.max() >= n:
            raise ValueError(
                f"{where}: eval_idx must lie in [0, {n}), got range [{eval_idx.min()}, {eval_idx.max()}]"
            )
        self.points = points
        # only rows visibly off unit length are rescaled, so that a float32 normal that is
        # already unit to float32 precision passes through bit for bit (cache round trips)
        rescale = off > _RESCALE_ABOVE
        if rescale.any():
            normals[rescale] /= length[rescale, None]
        self.normals = normals.astype(np.float32)
        self.eval_idx = eval_idx

    def __len__(self) -> int:
        """Number of points ``N``."""
        return int(self.points.shape[0])
