"""The value every stitching function returns."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from torch import Tensor


@dataclass
class StitchResult:
    """Per-point normals stitched from patch predictions.

    Attributes:
        normals: (N, 3) float32 stitched normals; NaN rows where ``covered`` is False.
        covered: (N,) bool, True where at least one candidate was stitched in (for the
            ``mean`` strategy: at least one candidate with positive weight).
        best_slot: (N,) int64 flat slot index (``patch * K + position``, plus the chunk's
            slot offset when streaming) of the selected candidate, -1 where uncovered;
            ``None`` for the ``mean`` strategy, which selects no single candidate.
        confidence: (N,) float32 agreement of the candidates a point received, in [0, 1]
            (:func:`~normalstitch.stitching.mean.agreement_confidence`; NaN where
            uncovered), from the ``mean`` strategy's scatter; ``None`` for ``select``.
    """

    normals: Tensor
    covered: Tensor
    best_slot: Tensor | None = None
    confidence: Tensor | None = None

    @property
    def num_points(self) -> int:
        """Size ``N`` of the cloud."""
        return int(self.covered.shape[0])

    @property
    def num_uncovered(self) -> int:
        """How many points received no candidate."""
        return int((~self.covered).sum())

    def __iter__(self) -> Iterator[Tensor]:
        """Unpacks as ``normals, covered = result`` (the tuple form of ARCHITECTURE.md)."""
        return iter((self.normals, self.covered))
