"""PNG renders in the style of the paper's figures (matplotlib, Agg, written atomically).

* :func:`render_angle_error` -- points coloured by their unoriented angle error, 0-90 degrees
  (the paper's Fig. 4 heat maps), from a few views;
* :func:`render_expert_weights` -- one panel per planar expert, points coloured by that
  expert's softmax weight (Fig. 3);
* :func:`render_error_histogram` -- distribution of the angle error per method.

Every function takes numpy arrays (or anything ``np.asarray`` accepts, torch tensors on CPU
included), subsamples large clouds so a render stays well under a second, and returns the
path it wrote.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

# Agg before pyplot: renders run in training processes and tests without a display.
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from normalstitch.utils.atomic import atomic_path  # noqa: E402
from normalstitch.utils.checks import rows_of_three

MAX_RENDER_POINTS = 50_000
# (elevation, azimuth) pairs: a front-ish and a back-ish view show both sides of a shape.
DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((20.0, -60.0), (20.0, 120.0))


def subsample(n: int, max_points: int, seed: int = 0) -> np.ndarray:
    """Indices of at most ``max_points`` of ``n`` points, sorted, deterministic.

    Args:
        n: number of points.
        max_points: upper bound on the returned count.
        seed: seed of the random choice, so repeated renders of a cloud agree.

    Returns:
        (min(n, max_points),) int64 indices into the cloud.
    """
    if n <= max_points:
        return np.arange(n, dtype=np.int64)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=max_points, replace=False)).astype(np.int64)


def _check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    return rows_of_three(name, points, np.float32)


def _set_equal_box(ax: plt.Axes, points: np.ndarray) -> None:
    """Equal scale on all axes so shapes are not squashed."""
    finite = points[np.isfinite(points).all(axis=1)]
    if len(finite) == 0:
        return
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-6)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def _save(fig: plt.Figure, path: str | os.PathLike, dpi: int) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return Path(path)


def _point_size(n: int) -> float:
    # Dense clouds need small markers or the render is a solid blob.
    return float(np.clip(2000.0 / max(n, 1), 0.05, 4.0))


def render_angle_error(
    points: np.ndarray,
    angles: np.ndarray,
    path: str | os.PathLike,
    title: str | None = None,
    max_angle: float = 90.0,
    views: Sequence[tuple[float, float]] = DEFAULT_VIEWS,
    max_points: int = MAX_RENDER_POINTS,
    size: tuple[int, int] = (1200, 600),
    dpi: int = 100,
) -> Path:
    """Scatter of the cloud coloured by angle error (0 to ``max_angle`` degrees).

    Args:
        points: (N, 3) coordinates.
        angles: (N,) unoriented angle errors in degrees; NaN (uncovered points) is drawn grey.
        path: PNG to write (parent folders are created).
        title: figure title.
        max_angle: error mapped to the top of the colour map (the paper uses 90).
        views: (elevation, azimuth) per panel.
        max_points: subsample larger clouds to this many points.
        size: image size in pixels (width, height).
        dpi: resolution used to turn ``size`` into inches.

    Returns:
        ``path``.
    """
    points = _check_points(points)
    angles = np.asarray(angles, dtype=np.float32).reshape(-1)
    if angles.shape[0] != points.shape[0]:
        raise ValueError(
            f"angles must have one value per point: points {points.shape}, angles {angles.shape}"
        )
    if not views:
        raise ValueError("views must name at least one (elevation, azimuth) pair")
    idx = subsample(len(points), max_points)
    pts, ang = points[idx], angles[idx]
    fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    cmap = plt.get_cmap("jet").with_extremes(bad="lightgrey")
    scatter = None
    for i, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), i + 1, projection="3d")
        scatter = ax.scatter(
            pts[:, 0], pts[:, 1], pts[:, 2], c=np.ma.masked_invalid(ang), cmap=cmap,
            vmin=0.0, vmax=max_angle, s=_point_size(len(pts)), linewidths=0,
        )
        ax.view_init(elev=elev, azim=azim)
        _set_equal_box(ax, pts)
        ax.set_axis_off()
    if scatter is not None:
        fig.colorbar(scatter, ax=fig.axes, shrink=0.7, label="angle error (deg)")
    finite = ang[np.isfinite(ang)]
    rmse = float(np.sqrt(np.mean(finite**2))) if len(finite) else float("nan")
    fig.suptitle(f"{title + '  ' if title else ''}RMSE {rmse:.2f} deg")
    return _save(fig, path, dpi)


def render_expert_weights(
    points: np.ndarray,
    expert_weights: np.ndarray,
    path: str | os.PathLike,
    title: str | None = None,
    view: tuple[float, float] = DEFAULT_VIEWS[0],
    max_points: int = MAX_RENDER_POINTS,
    panel_px: int = 400,
    dpi: int = 100,
) -> Path:
    """One panel per expert, points coloured by that expert's weight in [0, 1].

    Args:
        points: (N, 3) coordinates.
        expert_weights: (N, E) softmax weights of the E experts.
        path: PNG to write.
        title: figure title.
        view: (elevation, azimuth) of every panel.
        max_points: subsample larger clouds to this many points.
        panel_px: width and height of one panel in pixels.
        dpi: resolution.

    Returns:
        ``path``.
    """
    points = _check_points(points)
    weights = np.asarray(expert_weights, dtype=np.float32)
    if weights.ndim != 2 or weights.shape[0] != points.shape[0] or weights.shape[1] < 1:
        raise ValueError(
            f"expert_weights must have shape (N, E) with N = {points.shape[0]}, "
            f"got {weights.shape}"
        )
    idx = subsample(len(points), max_points)
    pts, w = points[idx], weights[idx]
    num_experts = w.shape[1]
    fig = plt.figure(figsize=(panel_px * num_experts / dpi, panel_px / dpi), dpi=dpi)
    scatter = None
    for e in range(num_experts):
        ax = fig.add_subplot(1, num_experts, e + 1, projection="3d")
        scatter = ax.scatter(
            pts[:, 0], pts[:, 1], pts[:, 2], c=w[:, e], cmap="viridis", vmin=0.0, vmax=1.0,
            s=_point_size(len(pts)), linewidths=0,
        )
        ax.view_init(elev=view[0], azim=view[1])
        _set_equal_box(ax, pts)
        ax.set_axis_off()
        ax.set_title(f"expert {e}")
    if scatter is not None:
        fig.colorbar(scatter, ax=fig.axes, shrink=0.7, label="weight")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def render_error_histogram(
    angles_by_method: Mapping[str, np.ndarray],
    path: str | os.PathLike,
    title: str | None = None,
    max_angle: float = 90.0,
    bins: int = 45,
    size: tuple[int, int] = (800, 500),
    dpi: int = 100,
) -> Path:
    """Histogram (fraction of points) of the angle error, one outline per method.

    Args:
        angles_by_method: method name -> (N,) angle errors in degrees (NaNs are ignored).
        path: PNG to write.
        title: figure title.
        max_angle: right end of the histogram.
        bins: number of bins.
        size: image size in pixels.
        dpi: resolution.

    Returns:
        ``path``.
    """
    if not angles_by_method:
        raise ValueError("angles_by_method is empty: pass at least one method's errors")
    fig, ax = plt.subplots(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    edges = np.linspace(0.0, max_angle, bins + 1)
    for name, angles in angles_by_method.items():
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        a = a[np.isfinite(a)]
        if len(a) == 0:
            continue
        rmse = float(np.sqrt(np.mean(a**2)))
        # Errors above max_angle go into the last bin instead of vanishing from the plot.
        ax.hist(
            np.clip(a, 0.0, max_angle), bins=edges, weights=np.full(len(a), 1.0 / len(a)),
            histtype="step", linewidth=1.5, label=f"{name} (RMSE {rmse:.2f})",
        )
    ax.set_xlabel("angle error (deg)")
    ax.set_ylabel("fraction of points")
    ax.set_xlim(0.0, max_angle)
    ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path, dpi)


def render_category_bars(
    rmse_by_column: Mapping[str, Mapping[str, float]],
    path: str | os.PathLike,
    title: str | None = None,
    size: tuple[int, int] = (900, 450),
    dpi: int = 100,
) -> Path:
    """Grouped bars: RMSE per category (x) for each column (job, method), one colour each.

    Args:
        rmse_by_column: column label -> {category label: RMSE in degrees}; missing or
            non-finite values leave a gap.
        path: PNG to write.
        title: figure title.
        size: image size in pixels.
        dpi: resolution.

    Returns:
        ``path``.
    """
    if not rmse_by_column:
        raise ValueError("rmse_by_column is empty: pass at least one column")
    categories = list(dict.fromkeys(c for v in rmse_by_column.values() for c in v))
    fig, ax = plt.subplots(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    width = 0.8 / len(rmse_by_column)
    x = np.arange(len(categories), dtype=np.float64)
    for i, (label, values) in enumerate(rmse_by_column.items()):
        heights = np.array([values.get(c, np.nan) for c in categories], dtype=np.float64)
        ax.bar(x + (i - (len(rmse_by_column) - 1) / 2) * width,
               np.where(np.isfinite(heights), heights, 0.0), width, label=label)
    ax.set_xticks(x, categories)
    ax.set_ylabel("RMSE (deg)")
    # beside the axes, not over the bars
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    if title:
        ax.set_title(title)
    fig.tight_layout(rect=(0.0, 0.0, 0.72, 1.0))  # the right 28 % holds the legend
    return _save(fig, path, dpi)
