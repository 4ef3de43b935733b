"""Wall-clock timing of pipeline stages that is right on asynchronous devices too."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import torch


def synced_clock(device: torch.device | str | None = None) -> float:
    """``time.perf_counter()`` after the device's queued work (CUDA runs asynchronously, so
    without the synchronisation a kernel's time lands in whichever stage waits for it)."""
    if device is not None and torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


class StageTimer:
    """Seconds per named stage, summed over every time the stage is entered.

    Example::

        timer = StageTimer(device)
        for chunk in chunks:
            with timer("network"):
                out = net(chunk)
        timer.seconds  # {"network": 1.23}

    Args:
        device: the device whose queued work a stage must include (None / CPU: no sync).
    """

    def __init__(self, device: torch.device | str | None = None) -> None:
        self.device = device
        #: stage name -> seconds, in the order the stages were first entered
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        """Times the ``with`` block and adds it to ``seconds[stage]`` (also on exceptions
        and on ``break``/``return`` out of the block)."""
        self.seconds.setdefault(stage, 0.0)
        start = synced_clock(self.device)
        try:
            yield
        finally:
            self.seconds[stage] += synced_clock(self.device) - start


def best_of(fn, repeats: int, clock=time.perf_counter) -> float:
    """The fastest of ``repeats`` timed calls of ``fn()`` (seconds), after one untimed
    warm-up call (allocations, oneDNN primitive caches, kernel selection). ``clock=
    time.process_time`` counts this process's CPU time instead of the wall clock: on a
    machine whose cores other jobs share, the only comparable figure (one thread)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best
