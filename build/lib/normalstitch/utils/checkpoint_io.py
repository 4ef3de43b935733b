"""Checkpoints saved atomically in the run directory itself.

Lightning's ``TorchCheckpointIO`` saves through an fsspec transaction, which for local
paths writes a temporary file under ``$TMPDIR`` and *moves* it into place: across
filesystems (``/tmp`` on tmpfs, the run on a disk or a network share) that move is a copy,
and a kill during it leaves a truncated ``last.ckpt`` that blocks every rerun.
:class:`AtomicCheckpointIO` writes the temporary file beside the target and renames it
(``os.replace``, atomic on POSIX and Windows), like every other output of the project.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from normalstitch.utils.atomic import atomic_write

__all__ = ["AtomicCheckpointIO"]


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose saves are a write beside the target plus a rename."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | os.PathLike,
                        storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError(
                "AtomicCheckpointIO.save_checkpoint does not take storage_options "
                f"(got {storage_options!r}); use Lightning's TorchCheckpointIO for remote storage"
            )
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "wb") as handle:
            torch.save(checkpoint, handle)
