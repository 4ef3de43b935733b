"""Shape sources: where the clouds of a dataset come from.

Every source has ``.shapes() -> list[Shape]``:

* :class:`SyntheticSource`: analytic shapes (:mod:`normalstitch.data.synthetic`) in every
  protocol category.
* :class:`MeshSource`: mesh files sampled area-weighted with face normals, then the protocol
  variants (how PCPNet built its benchmark).
* :class:`PCPNetSource`: the original benchmark files, read as published.

Generated clouds are reproducible: each (shape, category) draws from its own generator
seeded by ``(seed, source, shape name, category)``, so adding a shape or a category does not
change the others. With ``cache_dir`` set they are cached as ``.npz``
(:mod:`normalstitch.data.cache`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import zlib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from normalstitch.data.cache import cached_shape
from normalstitch.data.mesh_sampling import sample_mesh
from normalstitch.data.protocol import (
    DENSITY_CATEGORIES,
    DensityOptions,
    choose_eval_idx,
    make_variant,
    resolve_noise_fractions,
    split_name,
    variant_name,
)
from normalstitch.data.shapes import CATEGORIES, Shape
from normalstitch.data.synthetic import SYNTHETIC_SHAPES, SurfaceSampler

logger = logging.getLogger(__name__)

#: Mesh formats :class:`MeshSource` picks up from a folder.
MESH_SUFFIXES = (".off", ".obj", ".ply")


class ShapeSource(Protocol):
    """Anything that yields a list of shapes."""

    def shapes(self) -> list[Shape]:
        """All shapes of the source."""
        ...


def variant_rng(seed: int, *parts: str) -> np.random.Generator:
    """Generator seeded by ``seed`` and stable (CRC-32) hashes of ``parts``.

    Python's ``hash`` is salted per process, so it cannot seed reproducible data.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    return np.random.default_rng([int(seed), *(zlib.crc32(p.encode()) for p in parts)])


def _str_list(value: str | Iterable[str] | None, what: str) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [value]
    out = [str(v) for v in value]  # also turns OmegaConf ListConfig into a list
    if not out:
        raise ValueError(f"{what} must not be empty")
    return out


def _categories(categories: Iterable[str] | None) -> list[str]:
    cats = _str_list(categories, "categories") or list(CATEGORIES)
    bad = [c for c in cats if c not in CATEGORIES]
    if bad:
        raise ValueError(f"unknown categories {bad}; expected some of {list(CATEGORIES)}")
    if len(set(cats)) != len(cats):
        raise ValueError(f"categories contain duplicates: {cats}")
    return cats


def _positive(value: int, what: str) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{what} must be an int >= 1, got {value!r}")
    return int(value)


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


def _resolve_shared(sub: Sequence[str], root: str | os.PathLike | None, who: str) -> Path:
    from normalstitch.io import shared_data_dir

    if root is not None:
        folder = Path(root).expanduser()
        if not folder.is_dir():
            raise ValueError(f"{who}: root {str(folder)!r} is not a folder")
        return folder
    shared = shared_data_dir()
    folder = None if shared is None else shared.joinpath(*sub)
    if folder is None or not folder.is_dir():
        raise ValueError(
            f"{who}: no data folder given and {'/'.join(['<shared data>', *sub])} is not there "
            f"(shared data dir: {shared}). Pass root=<folder>, or set NORMALSTITCH_SHARED_DATA "
            "to the folder that holds meshes/ and pcpnet/."
        )
    return folder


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


class PCPNetSource:
    """The original PCPNet benchmark files, read exactly as published.

    Shape names come from a list file; each shape needs ``NAME.xyz`` and ``NAME.normals``
    in ``root``. The evaluation subset is ``NAME.pidx`` when present (the benchmark's 5,000
    points; ``eval_points`` is then ignored); a shape without one gets a seeded random
    subset of ``eval_points`` indices (seeded by ``seed`` and the shape name). Categories
    come from the names (:func:`~normalstitch.data.protocol.category_from_name`).

    Args:
        root: the benchmark folder; None uses ``<shared data>/pcpnet``.
        list_file: a path, or a name looked up in ``root/`` and then ``root/lists/``.
        eval_points: subset size for shapes without ``.pidx``.
        skip_missing: skip (with a logged warning) shapes whose ``.xyz`` or ``.normals``
            file is missing, instead of raising.
        seed: seed of the fallback evaluation subsets.
    """

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        list_file: str | os.PathLike = "testset_all.txt",
        eval_points: int = 5000,
        skip_missing: bool = False,
        seed: int = 0,
    ) -> None:
        from normalstitch.io import read_shape_list

        self.root = _resolve_shared(["pcpnet"], root, "PCPNetSource")
        self.eval_points = _positive(eval_points, "PCPNetSource: eval_points")
        variant_rng(seed)
        self.seed = int(seed)
        self.list_path = self._find_list(list_file)
        names = read_shape_list(self.list_path)
        missing = [
            n for n in names
            if not ((self.root / f"{n}.xyz").is_file() and (self.root / f"{n}.normals").is_file())
        ]
        if missing:
            listed = ", ".join(missing[:10]) + (f" and {len(missing) - 10} more" if len(missing) > 10 else "")
            message = (
                f"PCPNetSource: {len(missing)} of {len(names)} shapes of {str(self.list_path)!r} "
                f"lack NAME.xyz or NAME.normals in {str(self.root)!r}: {listed}"
            )
            if not skip_missing:
                raise ValueError(message + ". Fix the folder, or pass skip_missing=True.")
            logger.warning("%s; skipping them", message)
        skipped = set(missing)
        self.names = [n for n in names if n not in skipped]
        if not self.names:
            raise ValueError(f"PCPNetSource: no usable shape left from {str(self.list_path)!r}")
        for n in self.names:
            split_name(n)  # unknown noise levels fail here, before any file is parsed
        self._shapes: list[Shape] | None = None

    def _find_list(self, list_file: str | os.PathLike) -> Path:
        given = Path(list_file).expanduser()
        candidates = [given] if given.is_absolute() else [given, self.root / given,
                                                          self.root / "lists" / given]
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        raise ValueError(
            f"PCPNetSource: list file {str(list_file)!r} not found; tried "
            f"{[str(c) for c in candidates]}"
        )

    def shapes(self) -> list[Shape]:
        """The listed shapes in list order, read once."""
        if self._shapes is None:
            from normalstitch.io import read_pcpnet_shape

            out = []
            for name in self.names:
                cloud = read_pcpnet_shape(self.root, name)
                eval_idx = cloud.eval_idx
                if eval_idx is None:
                    rng = variant_rng(self.seed, "pcpnet", name)
                    eval_idx = choose_eval_idx(len(cloud), self.eval_points, rng)
                base, category = split_name(name)
                out.append(Shape(name=name, category=category, points=cloud.points,
                                 normals=cloud.normals, eval_idx=eval_idx, base_name=base))
            self._shapes = out
        return self._shapes


class CombinedSource:
    """Several sources as one: their shapes concatenated in the given order.

    What trains the shipped model: real meshes and analytic shapes together
    (``conf/data/mixed.yaml``). Shape names must stay unique across the parts, since
    caches, per-shape metrics and renders are keyed by name.

    Args:
        sources: objects with ``.shapes()``, as a sequence or as named parts (a mapping,
            what the configs use: ``conf/data/train_source/mixed.yaml`` has ``meshes`` and
            ``analytic``; Hydra instantiates the entries before this class sees them).
            ``None`` entries are left out, so a config can switch a part off with ``null``.
    """

    def __init__(
        self, sources: Sequence[ShapeSource | None] | Mapping[str, ShapeSource | None]
    ) -> None:
        named = (list(sources.items()) if isinstance(sources, Mapping)
                 else [(f"entry {i}", part) for i, part in enumerate(sources)])
        named = [(name, part) for name, part in named if part is not None]
        if not named:
            raise ValueError("CombinedSource: sources must name at least one source")
        for name, part in named:
            if not callable(getattr(part, "shapes", None)):
                raise ValueError(
                    f"CombinedSource: {name} ({type(part).__name__}) has no .shapes(); "
                    "give instantiated sources (each with a _target_ in the config)"
                )
        self.sources = [part for _, part in named]
        self._shapes: list[Shape] | None = None

    def shapes(self) -> list[Shape]:
        """Every part's shapes, part by part; raises on a name used by two parts."""
        if self._shapes is None:
            out = [s for part in self.sources for s in part.shapes()]
            names = [s.name for s in out]
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise ValueError(
                    f"CombinedSource: the shape names {dup[:10]} occur in more than one "
                    "source; rename or drop them (names key caches and per-shape metrics)"
                )
            self._shapes = out
        return self._shapes
