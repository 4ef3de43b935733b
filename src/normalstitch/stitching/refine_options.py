"""The settings of the guided refinement (:mod:`normalstitch.stitching.refine`): its modes,
its clean-surface gates and :class:`RefineOptions`, the validated ``refine`` node of the
inference config (docs/stitching.md, "Guided refinement")."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from normalstitch.utils.checks import option_fields

__all__ = ["REFINE_GATES", "REFINE_MODES", "RefineOptions"]

#: ``none``: stitched normals as they are; ``plane`` / ``jet``: the guided fit of that order at
#: every point; ``auto``: the guided fit of order ``order`` where the clean-surface test passes.
REFINE_MODES = ("none", "plane", "jet", "auto")

#: statistics of ``auto``'s clean-surface test (docs/stitching.md).
REFINE_GATES = ("plane", "jet")



@dataclass(frozen=True)
class RefineOptions:
    """Settings of the guided refinement (the ``refine`` node of the inference config).

    The field defaults equal ``conf/stitch/default.yaml`` (where they were chosen) except
    ``mode``, which is ``"none"`` here so that a checkpoint without a ``refine`` block (one
    written before refinement existed) keeps its behaviour.

    Attributes:
        mode: one of :data:`REFINE_MODES`.
        neighbours: k nearest neighbours of each point (itself included).
        tau: temperature of the normal-agreement weights (smaller: stricter).
        threshold: ``auto`` refines points whose gate statistic is below this.
        order: fit order used by ``auto``: 1 (plane) or 2 (jet).
        gate: ``auto``'s clean-surface statistic, one of :data:`REFINE_GATES`. ``"plane"``
            (the plane fit's residual ratio) is the default so that checkpoints saved before
            the jet gate existed keep their behaviour.
        gate_quantile: the ``jet`` gate's quantile of the neighbours' residuals.
        iterations: fits in a row, each guided by the previous one's normals.
        chunk_size: points per batched fit (bounds memory).
    """

    mode: str = "none"
    neighbours: int = 16
    tau: float = 0.05
    threshold: float = 0.15
    order: int = 2
    gate: str = "plane"
    gate_quantile: float = 0.25
    iterations: int = 1
    chunk_size: int = 65536

    def __post_init__(self) -> None:
        if self.mode not in REFINE_MODES:
            raise ValueError(f"refine.mode must be one of {REFINE_MODES}, got {self.mode!r}")
        if isinstance(self.neighbours, bool) or int(self.neighbours) < 3:
            raise ValueError(f"refine.neighbours must be >= 3, got {self.neighbours!r}")
        if not float(self.tau) > 0.0:
            raise ValueError(f"refine.tau must be > 0, got {self.tau!r}")
        if not float(self.threshold) >= 0.0:
            raise ValueError(f"refine.threshold must be >= 0, got {self.threshold!r}")
        if self.order not in (1, 2):
            raise ValueError(f"refine.order must be 1 (plane) or 2 (jet), got {self.order!r}")
        if self.gate not in REFINE_GATES:
            raise ValueError(f"refine.gate must be one of {REFINE_GATES}, got {self.gate!r}")
        if not 0.0 <= float(self.gate_quantile) <= 1.0:
            raise ValueError(
                f"refine.gate_quantile must be in [0, 1], got {self.gate_quantile!r}")
        if isinstance(self.iterations, bool) or int(self.iterations) < 1:
            raise ValueError(f"refine.iterations must be >= 1, got {self.iterations!r}")
        if isinstance(self.chunk_size, bool) or int(self.chunk_size) < 1:
            raise ValueError(f"refine.chunk_size must be >= 1, got {self.chunk_size!r}")

    @classmethod
    def from_config(cls, cfg: Any) -> RefineOptions:
        """From a mapping (config node or checkpoint block), a mode name, or None ("none").

        Unknown keys are an error, so a misspelt setting is not silently ignored.
        """
        values = option_fields(cls, cfg, "refine")
        return values if isinstance(values, cls) else cls(**values)

    def with_mode(self, mode: str | None) -> RefineOptions:
        """These settings with another mode (``None`` keeps this one)."""
        return self if mode is None else replace(self, mode=mode)

    @property
    def active(self) -> bool:
        """Whether refinement changes anything."""
        return self.mode != "none"

    @property
    def support_rings(self) -> int:
        """Rings of ``neighbours`` nearest points a refined normal depends on: 0 when
        inactive; per iteration 2 for ``auto`` with the jet gate (a quantile of the
        neighbours' residuals, each fitted over its own neighbours), else 1."""
        if not self.active:
            return 0
        per_iteration = 2 if self.mode == "auto" and self.gate == "jet" else 1
        return per_iteration * int(self.iterations)
