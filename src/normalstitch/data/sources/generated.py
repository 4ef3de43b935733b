"""Generated sources: analytic shapes and mesh files, sampled into every protocol category.

:class:`SyntheticSource` samples the analytic shapes of :mod:`normalstitch.data.synthetic`;
:class:`MeshSource` samples mesh files area-weighted with exact face normals, after
:func:`normalize_mesh`. Both turn each cloud into the protocol variants
(:func:`~normalstitch.data.protocol.make_variant`), each from its own seeded generator,
cached as ``.npz`` when ``cache_dir`` is set.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from normalstitch.data.cache import cached_shape
from normalstitch.data.mesh_sampling import sample_mesh
from normalstitch.data.protocol import (
    DENSITY_CATEGORIES,
    DensityOptions,
    make_variant,
    resolve_noise_fractions,
    variant_name,
)
from normalstitch.data.shapes import Shape
from normalstitch.data.sources.common import (
    _categories,
    _positive,
    _resolve_shared,
    _str_list,
    variant_rng,
)
from normalstitch.data.synthetic import SYNTHETIC_SHAPES, SurfaceSampler

#: Mesh formats :class:`MeshSource` picks up from a folder.
MESH_SUFFIXES = (".off", ".obj", ".ply")


class _GeneratedSource:
    """Shared settings and per-variant generation of the synthetic and mesh sources."""

    kind = "generated"

    def __init__(
        self,
        num_points: int,
        categories: Sequence[str] | None,
        eval_points: int,
        seed: int,
        cache_dir: str | os.PathLike | None,
        noise_fractions: Mapping[str, float] | None,
        density: Mapping[str, Any] | DensityOptions | None,
    ) -> None:
        self.num_points = _positive(num_points, f"{type(self).__name__}: num_points")
        self.eval_points = _positive(eval_points, f"{type(self).__name__}: eval_points")
        self.categories = _categories(categories)
        variant_rng(seed)  # validates
        self.seed = int(seed)
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        self.noise_fractions = resolve_noise_fractions(noise_fractions)
        if density is None or isinstance(density, DensityOptions):
            self.density = density or DensityOptions()
        else:
            self.density = DensityOptions(**dict(density))
        self._shapes: list[Shape] | None = None

    def _variant_params(self, category: str) -> dict[str, Any]:
        # only what affects this category, so e.g. a new "high" level keeps the "none" cache
        return {
            "source": self.kind,
            "num_points": self.num_points,
            "category": category,
            "noise_fraction": self.noise_fractions.get(category, 0.0),
            "density": dataclasses.asdict(self.density) if category in DENSITY_CATEGORIES else None,
            "eval_points": self.eval_points,
            "seed": self.seed,
        }

    def _variant(
        self, base: str, sample: SurfaceSampler, category: str, identity: Mapping[str, Any]
    ) -> Shape:
        params = {**self._variant_params(category), **identity}

        def make() -> Shape:
            return make_variant(
                base,
                sample,
                category,
                self.num_points,
                variant_rng(self.seed, self.kind, base, category),
                eval_points=self.eval_points,
                noise_fractions=self.noise_fractions,
                density=self.density,
            )

        return cached_shape(self.cache_dir, variant_name(base, category), params, make)


class SyntheticSource(_GeneratedSource):
    """Analytic shapes with exact normals, one :class:`Shape` per (shape, category).

    Args:
        shapes: names from :data:`~normalstitch.data.synthetic.SYNTHETIC_SHAPES`.
        num_points: points per cloud.
        categories: protocol categories to generate (default: all six).
        eval_points: size of each cloud's evaluation subset (clamped to ``num_points``).
        seed: base seed.
        cache_dir: folder for ``.npz`` caches, or None for no caching.
        noise_fractions: overrides of :data:`~normalstitch.data.protocol.NOISE_FRACTIONS`.
        density: :class:`~normalstitch.data.protocol.DensityOptions` or its fields as a dict.
    """

    kind = "synthetic"

    def __init__(
        self,
        shapes: Sequence[str],
        num_points: int = 100_000,
        categories: Sequence[str] | None = None,
        eval_points: int = 5000,
        seed: int = 0,
        cache_dir: str | os.PathLike | None = None,
        noise_fractions: Mapping[str, float] | None = None,
        density: Mapping[str, Any] | DensityOptions | None = None,
    ) -> None:
        super().__init__(num_points, categories, eval_points, seed, cache_dir, noise_fractions,
                         density)
        names = _str_list(shapes, "SyntheticSource: shapes")
        if not names:
            raise ValueError("SyntheticSource: shapes must name at least one shape")
        unknown = [n for n in names if n not in SYNTHETIC_SHAPES]
        if unknown:
            raise ValueError(
                f"SyntheticSource: unknown shapes {unknown}; known: {sorted(SYNTHETIC_SHAPES)}"
            )
        self.shape_names = names

    def shapes(self) -> list[Shape]:
        """Every (shape, category) cloud, shape-major, generated (or loaded) once."""
        if self._shapes is None:
            self._shapes = [
                self._variant(name, SYNTHETIC_SHAPES[name], cat, {"shape": name})
                for name in self.shape_names
                for cat in self.categories
            ]
        return self._shapes


def normalize_mesh(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Centres a mesh on its bounding-box centre and scales it to a unit bbox diagonal.

    Only vertices that some face uses count (files may carry stray vertices).

    Args:
        vertices: (V, 3) coordinates.
        faces: (F, 3) int64 triangles.

    Returns:
        (V, 3) float64 normalised vertices.
    """
    used = vertices[np.unique(faces)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    if not diagonal > 0.0:
        raise ValueError("normalize_mesh: all used vertices coincide; the mesh has no extent")
    return (np.asarray(vertices, dtype=np.float64) - (lo + hi) / 2) / diagonal


class MeshSource(_GeneratedSource):
    """Mesh files sampled like the PCPNet benchmark, in every protocol category.

    Each ``.off``/``.obj``/``.ply`` file of ``root`` (not recursive, sorted by name) is
    normalised by :func:`normalize_mesh` (centred, unit bounding-box diagonal: the source
    meshes span diagonals from 0.1 to 658), sampled area-weighted with exact face normals
    (open and non-manifold meshes are fine) and turned into protocol variants. The shape
    name is the file stem.

    Args:
        root: the mesh folder; None uses ``<shared data>/meshes/<split>``.
        num_points: points per cloud.
        categories: protocol categories (default: all six).
        eval_points: evaluation subset size.
        seed: base seed.
        cache_dir: ``.npz`` cache folder or None. Keys include the file's path, size and
            modification time, so an edited mesh is resampled.
        split: ``"train"`` or ``"val"`` (only used when ``root`` is None).
        names: file stems to keep (default: every mesh in the folder).
        noise_fractions: overrides of the noise levels.
        density: density-variant options.
    """

    kind = "mesh"

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        num_points: int = 100_000,
        categories: Sequence[str] | None = None,
        eval_points: int = 5000,
        seed: int = 0,
        cache_dir: str | os.PathLike | None = None,
        split: str = "train",
        names: Sequence[str] | None = None,
        noise_fractions: Mapping[str, float] | None = None,
        density: Mapping[str, Any] | DensityOptions | None = None,
    ) -> None:
        super().__init__(num_points, categories, eval_points, seed, cache_dir, noise_fractions,
                         density)
        self.root = _resolve_shared(["meshes", str(split)], root, "MeshSource")
        files = sorted(
            p for p in self.root.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES
        )
        if not files:
            raise ValueError(
                f"MeshSource: no mesh files ({', '.join(MESH_SUFFIXES)}) in {str(self.root)!r}"
            )
        stems = [p.stem for p in files]
        if len(set(stems)) != len(stems):
            dup = sorted({s for s in stems if stems.count(s) > 1})
            raise ValueError(f"MeshSource: several files share the names {dup} in {self.root}")
        wanted = _str_list(names, "MeshSource: names")
        if wanted is not None:
            unknown = [n for n in wanted if n not in stems]
            if unknown:
                raise ValueError(
                    f"MeshSource: no mesh named {unknown} in {str(self.root)!r}; available: {stems}"
                )
            files = [files[stems.index(n)] for n in wanted]
        self.files = files

    def _sampler(self, path: Path) -> SurfaceSampler:
        loaded: dict[str, np.ndarray] = {}

        def sample(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
            # loaded on the first cache miss only, so a warm cache never parses the mesh
            try:
                if not loaded:
                    from normalstitch.io import read_mesh

                    vertices, faces = read_mesh(path)
                    if not np.isfinite(vertices[np.unique(faces)]).all():
                        raise ValueError("a face uses a vertex with a NaN/inf coordinate")
                    loaded["v"], loaded["f"] = normalize_mesh(vertices, faces), faces
                points, normals, _ = sample_mesh(loaded["v"], loaded["f"], n, rng)
            except ValueError as exc:  # name the file: a folder holds dozens of meshes
                raise ValueError(f"MeshSource: mesh {str(path)!r} cannot be sampled: {exc}. "
                                 "Repair or remove it from the folder (or list the others "
                                 "in names=).") from exc
            return points, normals

        return sample

    def shapes(self) -> list[Shape]:
        """Every (mesh, category) cloud, mesh-major, generated (or loaded) once."""
        if self._shapes is None:
            out = []
            for path in self.files:
                stat = path.stat()
                identity = {
                    "mesh": str(path.resolve()),
                    "mesh_size": stat.st_size,
                    "mesh_mtime_ns": stat.st_mtime_ns,
                }
                sample = self._sampler(path)
                out += [self._variant(path.stem, sample, cat, identity) for cat in self.categories]
            self._shapes = out
        return self._shapes
