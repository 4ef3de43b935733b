"""Several shape sources as one (what trains the shipped model: meshes and analytic shapes)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from normalstitch.data.shapes import Shape
from normalstitch.data.sources.common import ShapeSource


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
