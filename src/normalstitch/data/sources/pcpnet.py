"""The PCPNet benchmark as a shape source: its files read exactly as published."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from normalstitch.data.protocol import choose_eval_idx, split_name
from normalstitch.data.shapes import Shape
from normalstitch.data.sources.common import _positive, _resolve_shared, variant_rng

logger = logging.getLogger(__name__)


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
