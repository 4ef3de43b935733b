"""Does resident memory grow over a long training run? (1,000 steps, tiny model, CPU).

    .venv/bin/python benchmarks/memory_growth.py                  # 1000 steps, RSS every 100
    .venv/bin/python benchmarks/memory_growth.py --steps 300 --every 50

Trains through Lightning exactly as ``normalstitch.train`` does (tiny scale, no logger, no
validation so that only the training loop is measured) and records the current resident set
size (``/proc/self/statm``) every ``--every`` steps from a callback. Growth is judged on the
second half of the run, after allocator and caches have warmed up: it prints the figures and
``GREW`` when the last reading exceeds the mid-run reading by more than ``--tolerance-mib``.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
from pathlib import Path

import lightning as L
from typing_extensions import override

ROOT = Path(__file__).resolve().parents[1]
_PAGE = os.sysconf("SC_PAGE_SIZE")


def current_rss_mib() -> float:
    """Resident set size now (not the peak), MiB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _PAGE / 2**20


class RssRecorder(L.Callback):
    """Records ``(global_step, rss_mib)`` every ``every`` optimiser steps.

    Args:
        every: sampling interval in steps.
    """

    def __init__(self, every: int) -> None:
        self.every = every
        self.samples: list[tuple[int, float]] = []

    @override
    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if step == 1 or step % self.every == 0:
            self.samples.append((step, current_rss_mib()))


def main() -> None:
    """Runs the training and prints the RSS series and the verdict."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--tolerance-mib", type=float, default=20.0)
    args = parser.parse_args()

    import hydra
    from hydra import compose, initialize_config_dir

    import normalstitch  # noqa: F401  (registers the config resolvers)

    with tempfile.TemporaryDirectory() as tmp:
        overrides = [
            "scale=tiny", "trainer.accelerator=cpu", "logger=[]", "callbacks=[]",
            f"paths.cache_dir={tmp}/cache", f"trainer.max_steps={args.steps}",
            "trainer.max_epochs=-1", "trainer.limit_train_batches=50",
            "trainer.limit_val_batches=0", "trainer.enable_progress_bar=false",
            "trainer.enable_model_summary=false",
            "data.patches_per_shape=200",
        ]
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("train", overrides=overrides)
        L.seed_everything(0, workers=True)
        datamodule = hydra.utils.instantiate(cfg.data)
        model = hydra.utils.instantiate(cfg.model)
        recorder = RssRecorder(args.every)
        trainer = hydra.utils.instantiate(
            cfg.trainer, callbacks=[recorder], logger=False, default_root_dir=tmp,
            enable_checkpointing=False,
        )
        trainer.fit(model, datamodule=datamodule)

    print("step   rss_mib")
    for step, rss in recorder.samples:
        print(f"{step:5d}  {rss:8.1f}")
    mid = recorder.samples[len(recorder.samples) // 2][1]
    first, last = recorder.samples[0][1], recorder.samples[-1][1]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    grew = last - mid > args.tolerance_mib
    print(f"steps={trainer.global_step} first={first:.1f} mid={mid:.1f} last={last:.1f} MiB "
          f"(last-mid {last - mid:+.1f}, last-first {last - first:+.1f}); peak {peak:.1f} MiB")
    print("GREW" if grew else f"no growth beyond {args.tolerance_mib:.0f} MiB in the second half")


if __name__ == "__main__":
    main()
