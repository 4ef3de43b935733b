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
    written before refinement existed) keeps its behaviour, and ``gate`` (``"plane"``) for
    the same reason.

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
        wide_neighbours: the wide fit's k (0: off), for the noisy regions the clean-surface
            test leaves alone: ``auto`` with the ``jet`` gate only (ignored otherwise). A point whose own gate
            fails and whose ``wide_neighbours`` nearest points' gate statistics have a
            median of at least ``wide_threshold`` (a noisy region, not a clean edge) gets a
            jet over those neighbours, weighted as the fit is (at ``wide_tau``), in the
            frame of the sign-aligned mean of its ``wide_frame_neighbours`` nearest stitched
            normals (docs/stitching.md, "The wide fit on noisy regions").
        wide_frame_neighbours: neighbours whose mean normal gives the wide jet's frame.
        wide_tau: the wide fit's weight temperature.
        wide_threshold: the wide fit's noise test on the median gate statistic.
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
    # off unless set, so that checkpoints saved before the wide fit existed keep their behaviour
    wide_neighbours: int = 0
    wide_frame_neighbours: int = 32
    wide_tau: float = 0.3
    wide_threshold: float = 0.25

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
        if isinstance(self.wide_neighbours, bool) or int(self.wide_neighbours) < 0:
            raise ValueError(f"refine.wide_neighbours must be >= 0 (0: off), got "
                             f"{self.wide_neighbours!r}")
        if self.wide:
            if int(self.wide_neighbours) < int(self.neighbours):
                raise ValueError(f"refine.wide_neighbours ({self.wide_neighbours}) must be at "
                                 f"least refine.neighbours ({self.neighbours})")
            if (isinstance(self.wide_frame_neighbours, bool)
                    or not 1 <= int(self.wide_frame_neighbours) <= int(self.wide_neighbours)):
                raise ValueError("refine.wide_frame_neighbours must be in [1, wide_neighbours], "
                                 f"got {self.wide_frame_neighbours!r}")
            if not float(self.wide_tau) > 0.0:
                raise ValueError(f"refine.wide_tau must be > 0, got {self.wide_tau!r}")
            if not float(self.wide_threshold) >= 0.0:
                raise ValueError(
                    f"refine.wide_threshold must be >= 0, got {self.wide_threshold!r}")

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
    def wide(self) -> bool:
        """Whether the wide fit on noisy regions is on: ``wide_neighbours > 0`` in ``auto``
        mode with the ``jet`` gate (its noise test reads that gate's statistic; the other
        modes and the plane gate ignore the wide settings)."""
        return self.mode == "auto" and self.gate == "jet" and int(self.wide_neighbours) > 0

    @property
    def support_ring_sizes(self) -> tuple[int, ...]:
        """The rings of nearest points a refined normal depends on, as the k of each ring in
        order: none when inactive; per iteration, for ``auto`` with the jet gate, two rings
        of ``neighbours`` (a quantile of the neighbours' residuals, each fitted over its own
        neighbours), after one of ``wide_neighbours`` with the wide fit (whose noise test
        reads that statistic at each of its neighbours); else one of ``neighbours``."""
        if not self.active:
            return ()
        k = int(self.neighbours)
        if self.mode == "auto" and self.gate == "jet":
            per_iteration = ((int(self.wide_neighbours),) if self.wide else ()) + (k, k)
        else:
            per_iteration = (k,)
        return per_iteration * int(self.iterations)

    @property
    def support_rings(self) -> int:
        """How many rings :attr:`support_ring_sizes` has."""
        return len(self.support_ring_sizes)
