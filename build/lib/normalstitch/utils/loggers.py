"""A CSV logger whose history survives a resumed run.

Lightning's ``CSVLogger`` deletes an existing ``metrics.csv`` when it starts, so rerunning a
killed run (``ckpt_path: last``) used to erase every epoch logged before the kill, and
``normalstitch.report`` and the learning curve lost them. :class:`ResumableCSVLogger` keeps
the file and appends; ``train.py`` calls :meth:`ResumableCSVLogger.truncate_from` with the
resumed checkpoint's step first, so the rows the killed run logged after its last
checkpoint (which the resumed run logs again) are not duplicated.
"""

from __future__ import annotations

import csv
import os

from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

from normalstitch.utils.atomic import atomic_write

__all__ = ["ResumableCSVLogger"]


class _AppendingWriter(ExperimentWriter):
    """Keeps an existing ``metrics.csv`` and continues it (its header seeds the keys)."""

    def _check_log_dir_exists(self) -> None:
        # the parent deletes metrics.csv here; keeping it is the point of this class
        if self._fs.isfile(self.metrics_file_path):
            with self._fs.open(self.metrics_file_path, "r", newline="") as fh:
                header = next(csv.reader(fh), [])
            self.metrics_keys = sorted(header)


class ResumableCSVLogger(CSVLogger):
    """``CSVLogger`` that appends to the run's ``metrics.csv`` instead of replacing it.

    Same arguments as :class:`lightning.pytorch.loggers.CSVLogger`.
    """

    @property
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment

    def truncate_from(self, step: int) -> int:
        """Drops the rows logged at ``step`` or later (a resume from a checkpoint at it).

        Args:
            step: the ``global_step`` ``G`` of the checkpoint the run resumes from. Lightning
                logs the rows of the batch that takes the step counter from ``G`` to
                ``G + 1`` at ``step=G`` (and the epoch-end validation before the checkpoint
                at ``G - 1``), so rows from ``G`` on were logged by the interrupted run after
                its checkpoint and are logged again by the resumed one.

        Returns:
            The number of rows dropped.
        """
        path = os.path.join(self.log_dir, ExperimentWriter.NAME_METRICS_FILE)
        if not os.path.isfile(path):
            return 0
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            header = list(reader.fieldnames or [])
            rows = list(reader)
        keep = [r for r in rows if not r.get("step") or int(float(r["step"])) < step]
        if len(keep) < len(rows):
            with atomic_write(path, "w") as fh:
                writer = csv.DictWriter(fh, fieldnames=header)
                writer.writeheader()
                writer.writerows(keep)
        return len(rows) - len(keep)
