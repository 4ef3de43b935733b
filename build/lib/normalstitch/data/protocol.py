"""The PCPNet benchmark protocol: noise and density variants of a clean surface.

PCPNet derives six clouds from every clean shape, one per category: the clean sample
(``none``), white Gaussian noise at three levels (``low``, ``med``, ``high``) and two
non-uniform samplings (``gradient``: density falls off along an axis; ``stripes``:
alternating dense and sparse slabs). Each variant is sampled independently (its point order
does not match the clean cloud's), exactly as the benchmark's files are. Ground-truth normals
are always the clean surface's normals at the point that was perturbed.

Names follow the benchmark: ``NAME``, ``NAME_noise_white_1.00e-02`` (low),
``NAME_noise_white_5.00e-02`` (med), ``NAME_noise_white_1.00e-01`` (high),
``NAME_ddist_minmax`` (gradient) and ``NAME_ddist_minmax_layers`` (stripes).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from normalstitch.data.shapes import CATEGORIES, Shape
from normalstitch.data.synthetic import SurfaceSampler

#: Noise standard deviation as a fraction of the clean cloud's bounding-box diagonal, as
#: published (0.125%, 0.6%, 1.2%). Calibration note: the genuine high-noise armadillo file
#: (``shared/data/pcpnet``) measures a robust std of ~1.65% of the diagonal along the clean
#: normals, an estimate that the surface's curvature inflates somewhat; pass
#: ``noise_fractions={"high": 0.0165, ...}`` to reproduce that instead.
NOISE_FRACTIONS: dict[str, float] = {"none": 0.0, "low": 0.00125, "med": 0.006, "high": 0.012}

#: File-name suffix of each category.
CATEGORY_SUFFIXES: dict[str, str] = {
    "none": "",
    "low": "_noise_white_1.00e-02",
    "med": "_noise_white_5.00e-02",
    "high": "_noise_white_1.00e-01",
    "gradient": "_ddist_minmax",
    "stripes": "_ddist_minmax_layers",
}

NOISE_CATEGORIES = ("none", "low", "med", "high")
DENSITY_CATEGORIES = ("gradient", "stripes")


def _check_category(category: str) -> None:
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; expected one of {list(CATEGORIES)}")


def variant_name(base: str, category: str) -> str:
    """Benchmark name of a variant, e.g. ``variant_name("sphere", "high")``.

    Args:
        base: clean shape name.
        category: one of :data:`~normalstitch.data.shapes.CATEGORIES`.

    Returns:
        ``base`` plus the category's suffix (``"sphere_noise_white_1.00e-01"``).
    """
    _check_category(category)
    return base + CATEGORY_SUFFIXES[category]


def split_name(name: str) -> tuple[str, str]:
    """``(base_name, category)`` of a benchmark name (inverse of :func:`variant_name`).

    Raises:
        ValueError: the name has a ``_noise_white_`` suffix of a level the protocol lacks.
    """
    # longest suffix first: "_ddist_minmax_layers" also ends like no other, but
    # "_ddist_minmax" is a prefix of it, so order matters when matching substrings
    for category in sorted(CATEGORY_SUFFIXES, key=lambda c: -len(CATEGORY_SUFFIXES[c])):
        suffix = CATEGORY_SUFFIXES[category]
        if suffix and name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)], category
    if "_noise_white_" in name:
        level = name.rsplit("_noise_white_", 1)[1]
        raise ValueError(
            f"shape name {name!r}: noise level {level!r} is not one of the protocol's "
            f"(1.00e-02, 5.00e-02, 1.00e-01), so its category is unknown"
        )
    return name, "none"


def category_from_name(name: str) -> str:
    """Category of a benchmark shape name (``"none"`` when it has no variant suffix).

    Works for the real PCPNet files as well as for generated ones.
    """
    return split_name(name)[1]


@dataclass(frozen=True)
class DensityOptions:
    """How the ``gradient`` and ``stripes`` variants vary the sampling density.

    Density is relative: the keep-probability of an oversampled clean point is 1 where the
    variant is densest and ``*_ratio`` where it is sparsest.

    Attributes:
        axis: 0, 1 or 2, or None for the longest bounding-box axis.
        gradient_ratio: sparse/dense density ratio at the two ends of the gradient; density
            changes linearly in between.
        stripes_ratio: density of the sparse slabs relative to the dense ones.
        num_stripes: number of slabs across the bounding box (alternating, dense first).
    """

    axis: int | None = None
    gradient_ratio: float = 0.1
    stripes_ratio: float = 0.1
    num_stripes: int = 8

    def __post_init__(self) -> None:
        """Rejects out-of-range options."""
        if self.axis is not None and self.axis not in (0, 1, 2):
            raise ValueError(f"DensityOptions: axis must be 0, 1, 2 or None, got {self.axis!r}")
        for key in ("gradient_ratio", "stripes_ratio"):
            value = getattr(self, key)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"DensityOptions: {key} must lie in (0, 1], got {value!r}")
        if self.num_stripes < 2:
            raise ValueError(f"DensityOptions: num_stripes must be >= 2, got {self.num_stripes}")


def keep_probability(
    points: np.ndarray, category: str, options: DensityOptions | None = None
) -> np.ndarray:
    """Position-dependent keep-probability of a density variant.

    Args:
        points: (N, 3) clean, uniformly sampled points.
        category: ``"gradient"`` or ``"stripes"``.
        options: density settings (defaults when None).

    Returns:
        (N,) probabilities in ``[ratio, 1]``.
    """
    options = options or DensityOptions()
    if category not in DENSITY_CATEGORIES:
        raise ValueError(f"keep_probability: category must be one of {DENSITY_CATEGORIES}, got {category!r}")
    lo, hi = points.min(axis=0), points.max(axis=0)
    axis = int(np.argmax(hi - lo)) if options.axis is None else options.axis
    extent = float(hi[axis] - lo[axis])
    if extent <= 0.0:
        raise ValueError(f"keep_probability: the cloud is flat along axis {axis}; choose another axis")
    t = (points[:, axis] - lo[axis]) / extent  # 0 at the dense end, 1 at the sparse end
    if category == "gradient":
        return 1.0 - (1.0 - options.gradient_ratio) * t
    slab = np.minimum((t * options.num_stripes).astype(np.int64), options.num_stripes - 1)
    return np.where(slab % 2 == 0, 1.0, options.stripes_ratio)


def keep_probability_naive(
    points: np.ndarray, category: str, options: DensityOptions | None = None
) -> np.ndarray:
    """Point-by-point reference for :func:`keep_probability` (tests only)."""
    options = options or DensityOptions()
    lo, hi = points.min(axis=0), points.max(axis=0)
    axis = int(np.argmax(hi - lo)) if options.axis is None else options.axis
    out = np.empty(len(points))
    for i, p in enumerate(points):
        t = (p[axis] - lo[axis]) / (hi[axis] - lo[axis])
        if category == "gradient":
            out[i] = options.gradient_ratio + (1.0 - options.gradient_ratio) * (1.0 - t)
        else:
            slab = min(int(t * options.num_stripes), options.num_stripes - 1)
            out[i] = 1.0 if slab % 2 == 0 else options.stripes_ratio
    return out


def choose_eval_idx(num_points: int, eval_points: int, rng: np.random.Generator) -> np.ndarray:
    """A fixed evaluation subset: ``min(eval_points, num_points)`` distinct sorted indices.

    Returns:
        (E,) int64.
    """
    if eval_points < 1:
        raise ValueError(f"eval_points must be >= 1, got {eval_points}")
    count = min(int(eval_points), int(num_points))
    return np.sort(rng.choice(num_points, size=count, replace=False)).astype(np.int64)


def _density_sample(
    sample: SurfaceSampler,
    category: str,
    num_points: int,
    rng: np.random.Generator,
    options: DensityOptions,
) -> tuple[np.ndarray, np.ndarray]:
    """Oversample uniformly, thin with the keep-probability, keep exactly ``num_points``.

    Bernoulli thinning makes the kept density proportional to the keep-probability; a
    uniform random subset of the survivors keeps that profile. The bounding box that
    positions the gradient/slabs is that of the first (largest) oversample, so later top-up
    rounds use the same one.
    """
    kept_p, kept_n, have = [], [], 0
    frame: np.ndarray | None = None
    # mean keep-probability of an area-uniform sample is about (1 + ratio) / 2 for both
    # variants; a small margin makes a second (top-up) round rare and cheap
    ratio = options.gradient_ratio if category == "gradient" else options.stripes_ratio
    rate = (1.0 + ratio) / 2.0
    while have < num_points:
        m = int((num_points - have) / rate * 1.08) + 256
        pts, nrm = sample(m, rng)
        if frame is None:
            frame = np.stack([pts.min(axis=0), pts.max(axis=0)])
        # clip into the frame so later rounds' extreme points get the end probabilities
        prob = keep_probability(np.concatenate([frame, np.clip(pts, frame[0], frame[1])]),
                                category, options)[2:]
        rate = max(float(prob.mean()), 1e-3)
        keep = rng.random(m) < prob
        kept_p.append(pts[keep])
        kept_n.append(nrm[keep])
        have += int(keep.sum())
    pts, nrm = np.concatenate(kept_p), np.concatenate(kept_n)
    pick = rng.choice(len(pts), size=num_points, replace=False)
    return pts[pick], nrm[pick]


def make_variant(
    base_name: str,
    sample: SurfaceSampler,
    category: str,
    num_points: int,
    rng: np.random.Generator,
    *,
    eval_points: int = 5000,
    noise_fractions: Mapping[str, float] | None = None,
    density: DensityOptions | None = None,
) -> Shape:
    """One protocol variant of a clean surface.

    * ``none``/``low``/``med``/``high``: ``num_points`` area-uniform points, moved by
      isotropic Gaussian noise of std ``noise_fractions[category]`` times the bounding-box
      diagonal of the clean points; the normal stays the surface normal at the clean point.
    * ``gradient``/``stripes``: noise-free, density varied by :func:`keep_probability`
      (exactly ``num_points`` points remain).

    Args:
        base_name: name of the clean shape (the variant is named by :func:`variant_name`).
        sample: ``(n, rng) -> (points (n, 3), normals (n, 3))`` area-uniform on the surface.
        category: one of :data:`~normalstitch.data.shapes.CATEGORIES`.
        num_points: ``N``.
        rng: random generator (seed it per variant for reproducibility).
        eval_points: size of the evaluation subset (clamped to ``N``).
        noise_fractions: overrides of :data:`NOISE_FRACTIONS` (missing keys keep the default).
        density: options of the density variants.

    Returns:
        The variant as a :class:`~normalstitch.data.shapes.Shape` (float32 arrays).
    """
    _check_category(category)
    if not isinstance(num_points, (int, np.integer)) or num_points < 1:
        raise ValueError(f"make_variant: num_points must be an int >= 1, got {num_points!r}")
    fractions = resolve_noise_fractions(noise_fractions)
    if category in DENSITY_CATEGORIES:
        points, normals = _density_sample(sample, category, num_points, rng,
                                          density or DensityOptions())
    else:
        points, normals = sample(num_points, rng)
        sigma = fractions[category] * bbox_diagonal(points)
        if sigma > 0.0:
            points = points + rng.normal(0.0, sigma, size=points.shape)
    eval_idx = choose_eval_idx(num_points, eval_points, rng)
    return Shape(
        name=variant_name(base_name, category),
        category=category,
        points=points,
        normals=normals,
        eval_idx=eval_idx,
        base_name=base_name,
    )


def resolve_noise_fractions(noise_fractions: Mapping[str, float] | None) -> dict[str, float]:
    """:data:`NOISE_FRACTIONS` updated by ``noise_fractions``, validated."""
    fractions = dict(NOISE_FRACTIONS)
    for key, value in dict(noise_fractions or {}).items():
        if key not in NOISE_FRACTIONS:
            raise ValueError(
                f"noise_fractions: unknown key {key!r}; expected some of {list(NOISE_FRACTIONS)}"
            )
        value = float(value)
        if not (np.isfinite(value) and value >= 0.0):
            raise ValueError(f"noise_fractions[{key!r}] must be finite and >= 0, got {value!r}")
        fractions[key] = value
    return fractions


def bbox_diagonal(points: np.ndarray) -> float:
    """Length of the axis-aligned bounding-box diagonal of (N, 3) points."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
