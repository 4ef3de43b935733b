"""Input clouds of the inference path: validation, the distinct finite points the estimator
loop runs on (and the way back to the input's rows), and what kind of input came in."""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from normalstitch.geometry.duplicates import unique_rows
from normalstitch.utils.checks import rows_of_three

#: The package folder: frames inside it (and inside torch) are skipped when a warning
#: looks for the caller's line.
_PACKAGE_DIR = str(Path(__file__).resolve().parents[1])

#: Clouds whose extent lies outside this range are scaled to unit extent (in float64)
#: before the float32 cast of :func:`validate_cloud`; normals are scale-invariant.
UNIT_SCALE_RANGE = (1e-4, 1e4)

#: Relative off-line spread (90th percentile of distances to the main line, over the
#: extent) at or below which :func:`validate_cloud` calls a cloud collinear.
COLLINEAR_TOLERANCE = 1e-4

#: A patch covering more than this share of the (distinct, finite) cloud is far from what
#: the network was trained on (K=256 of 100k points: 0.26 %); :func:`prepare_cloud` (so
#: :meth:`~normalstitch.inference.NormalEstimator.predict`) then warns. Shrinking the patch does not fix it: on the 1,435-point cgal_oni scan the
#: shipped model gave 27.3 degrees at K=256, 26.3 at K=32, an 18-neighbour jet 21.6.
SMALL_CLOUD_PATCH_SHARE = 0.10


def caller_stacklevel() -> int:
    """``stacklevel`` of the first frame outside normalstitch and torch (whose ``no_grad``
    decorators add frames), so a warning names the user's line, not a library's."""
    skip = (_PACKAGE_DIR, str(Path(torch.__file__).resolve().parent))
    frame, level = sys._getframe(1), 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(skip):
        frame, level = frame.f_back, level + 1
    return level


def unit_frame(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float]:
    """The frame :func:`validate_cloud` puts a cloud in, from its float64 bounds: points go
    to ``(p - shift) / scale`` (a tiled run streams them there the same way).

    Args:
        lo, hi: (3,) the finite points' smallest and largest coordinates.

    Returns:
        ``(shift (3,), scale)``: the bounding-box centre, and 1.0 or the extent (for clouds
        whose extent is outside :data:`UNIT_SCALE_RANGE`).

    Raises:
        ValueError: all points coincide, or the extent overflows float64.
    """
    # halves first: (lo + hi) and (hi - lo) overflow float64 near 1e308
    shift = lo / 2.0 + hi / 2.0
    extent = float((hi / 2.0 - lo / 2.0).max()) * 2.0
    if extent == 0.0:
        raise ValueError("All points of the cloud coincide: normals are undefined.")
    if not math.isfinite(extent):
        raise ValueError("The cloud's extent overflows float64 (coordinates near 1e308): "
                         "rescale it first.")
    # Normals do not depend on scale, but float32 does: squared distances overflow above
    # ~1e19 and underflow below ~1e-19, and out there plausible-looking but wrong normals
    # came back. Such clouds are scaled to unit extent in float64 first; ordinary ones are
    # left bit-identical.
    inside = UNIT_SCALE_RANGE[0] <= extent <= UNIT_SCALE_RANGE[1]
    return shift, 1.0 if inside else extent


def validate_cloud(points: np.ndarray, patch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Checks a cloud and returns its finite points, centred, as float32.

    Centring happens in float64 so that clouds far from the origin (geo-referenced scans,
    kilometre coordinates) keep their local detail when cast to float32; patches are
    normalised per patch afterwards, so the overall scale does not matter.

    Args:
        points: (N, 3) array-like.
        patch_size: K, the number of points per patch.

    Returns:
        finite_points: (F, 3) float32, centred on their bounding-box centre; scaled to
            unit extent when the extent is outside :data:`UNIT_SCALE_RANGE`.
        finite_mask: (N,) bool, which input rows are kept.
    """
    if isinstance(points, torch.Tensor):
        if points.is_meta:
            raise ValueError("points is a tensor on the 'meta' device, which holds no values; "
                             "build it on 'cpu' or 'cuda' (or call .to_empty() and fill it).")
        if points.is_complex():
            raise ValueError(f"points must be real coordinates, got complex dtype {points.dtype}.")
        # numpy has no bfloat16/float16 view of a tensor: widen those (exact) first
        t = points.detach().cpu()
        points = (t.float() if t.is_floating_point() and t.dtype != torch.float64 else t).numpy()
    arr = rows_of_three("points", points)
    if np.iscomplexobj(arr):
        # a cast would silently drop the imaginary part
        raise ValueError(f"points must be real coordinates, got complex dtype {arr.dtype}.")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"points must be numeric, got dtype {arr.dtype}.")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr).all(axis=1)
    dropped = int((~finite).sum())
    if dropped:
        warnings.warn(
            f"{dropped} of {arr.shape[0]} points have NaN/inf coordinates; they are skipped "
            "and get NaN normals in the output.",
            stacklevel=caller_stacklevel(),
        )
    pts = arr[finite]
    if pts.shape[0] < patch_size:
        raise ValueError(
            f"The cloud has {pts.shape[0]} finite points, fewer than the patch size "
            f"{patch_size}; pass a smaller patch_size (at most {pts.shape[0]})."
        )
    shift, scale = unit_frame(pts.min(axis=0), pts.max(axis=0))
    pts = pts - shift
    if scale != 1.0:
        pts = pts / scale
    # Collinear clouds have no surface, so no normal: the spread orthogonal to the main axis
    # is then negligible against the extent.
    sample = pts[:: max(1, pts.shape[0] // 200_000)]
    sv = np.linalg.svd(sample - sample.mean(axis=0), compute_uv=False) / np.sqrt(len(sample))
    if sv[1] <= 1e-6 * sv[0]:
        raise ValueError(
            "The cloud is collinear (all points on one line): normals are undefined."
        )
    # The spectrum above is not robust: one outlier, or jitter of 1e-5, lifts sv[1] above
    # the threshold. Robustly: most points (90 %) within 1e-4 of the extent from one line
    # through the median, along the main axis, also means there is no surface.
    inliers = sample
    for _ in range(2):  # refit on the 90 % closest: outliers tilt a plain least-squares line
        centre = np.median(inliers, axis=0)
        axis = np.linalg.svd(inliers - centre, full_matrices=False)[2][0]
        rel = sample - centre
        off_line = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
        spread = float(np.quantile(off_line, 0.9))
        inliers = sample[off_line <= spread]
    size = float((sample.max(axis=0) - sample.min(axis=0)).max())
    if spread <= COLLINEAR_TOLERANCE * size:
        raise ValueError(
            f"The cloud is (nearly) collinear: 90% of its points lie within {spread:.3g} of "
            f"one line across an extent of {size:.3g} (below {COLLINEAR_TOLERANCE:g} of it); "
            "normals are undefined there. Remove the line-like part or the outliers."
        )
    return pts.astype(np.float32), finite


@dataclass
class PreparedCloud:
    """An input cloud as the estimator loop takes it, and the way back to the input's rows.

    Attributes:
        points: (U, 3) float32 distinct finite points, centred (and maybe scaled) by
            :func:`validate_cloud`.
        finite: (N,) bool, which input rows are finite.
        copies: (F,) int64 position in ``points`` of every finite row, or None when the
            finite rows are all distinct (``points`` is then exactly them, in order).
    """

    points: np.ndarray
    finite: np.ndarray
    copies: np.ndarray | None

    def to_input_rows(self, values: np.ndarray) -> np.ndarray:
        """Per distinct finite point -> per input row (copies share, NaN rows NaN)."""
        full = np.full((self.finite.shape[0], *values.shape[1:]), np.nan, dtype=np.float32)
        full[self.finite] = values if self.copies is None else values[self.copies]
        return full


def prepare_cloud(points: Any, patch_size: int) -> PreparedCloud:
    """The points the estimator loop runs on: :func:`validate_cloud`, then exact duplicates
    merged, with a warning when one patch covers more than :data:`SMALL_CLOUD_PATCH_SHARE`
    of what is left.

    Args:
        points: (N, 3) array-like, as :func:`validate_cloud` takes it.
        patch_size: K, the number of points per patch.

    Returns:
        The distinct finite points and the way back to the input's rows.
    """
    pts, finite = validate_cloud(points, patch_size)
    # exact duplicates: estimate on the distinct points, every copy gets its point's
    # normal (groups larger than K would otherwise fill patches with one position)
    keep, copies = unique_rows(pts)
    if keep is not None:
        pts = pts[keep]
        if pts.shape[0] < patch_size:
            raise ValueError(
                f"The cloud has {pts.shape[0]} distinct finite points, fewer than the "
                f"patch size {patch_size}; pass a smaller patch_size (at most "
                f"{pts.shape[0]}).")
    n = pts.shape[0]
    if patch_size > SMALL_CLOUD_PATCH_SHARE * n:
        warnings.warn(
            f"Each {patch_size}-point patch covers {100 * patch_size / n:.0f} % "
            f"of this {n}-point cloud; the model was trained on patches of about 0.3 % "
            "of a cloud, so expect lower accuracy (docs/reliability.md, 'Small clouds': "
            "a small-neighbourhood fit may do better here: predict method=jet_k18, or "
            "normalstitch.baselines.baseline_normals('jet_k18', points)).",
            stacklevel=caller_stacklevel(),
        )
    return PreparedCloud(pts, finite, copies)


def is_open3d_cloud(points: Any) -> bool:
    """Whether ``points`` is an ``open3d.geometry.PointCloud`` (without importing open3d)."""
    kind = type(points)
    return kind.__name__ == "PointCloud" and kind.__module__.startswith("open3d")


def input_device(points: Any) -> torch.device | None:
    """A GPU tensor's device (the network then runs there), else None."""
    if isinstance(points, torch.Tensor) and points.device.type != "cpu":
        return points.device
    return None
