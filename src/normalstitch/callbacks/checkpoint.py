"""Lightning's ModelCheckpoint with a ``last.ckpt`` that is always the newest state.

Since Lightning 2.6 ``save_last=True`` writes ``last.ckpt`` only at the steps where a top-k
checkpoint is saved too: with ``save_top_k=1`` on a monitor, an epoch that does not improve
it leaves ``last.ckpt`` at the best epoch. A resumed run then repeats every epoch since the
best one, and a finished run's "last" is not its last epoch (both seen on 2026-12-24: the
final epochs of two head runs were never written). Earlier releases wrote ``last.ckpt`` at
every checkpointing point; this subclass restores that, and changes nothing else.
"""

from __future__ import annotations

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint as _LightningModelCheckpoint

__all__ = ["ModelCheckpoint"]


class ModelCheckpoint(_LightningModelCheckpoint):
    """:class:`lightning.pytorch.callbacks.ModelCheckpoint` (same arguments) whose
    ``last.ckpt`` (``save_last=True``) is written after every validation, or at every
    training epoch's end where checkpoints are saved there, whether or not the monitored
    value improved."""

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        if not self._should_save_on_train_epoch_end(trainer):
            self._save_last_if_behind(trainer)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        if self._should_save_on_train_epoch_end(trainer):
            self._save_last_if_behind(trainer)

    def _save_last_if_behind(self, trainer: L.Trainer) -> None:
        # _should_skip_saving_checkpoint is also true where this step was saved already
        # (a top-k save and its last.ckpt, as Lightning does it)
        if self.save_last and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
