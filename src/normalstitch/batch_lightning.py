"""Predict over several processes or machines with Lightning (``trainer=ddp_cpu|ddp|
multinode``): the files of a many-file run, or the tiles of one giant file.

Many files (``predict input=... output_dir=DIR trainer=...``, ``estimate_files(...,
trainer=...)``): Lightning starts the processes and splits the work: the predict dataset is
the planned jobs still to do (one item a file), each rank takes every world-size-th one with
no padding (no file is written by two ranks), loads the model once on its own device and
runs the one-process path's ``run_job`` (so each output is byte for byte what a one-process
run writes); at the end every rank's results are gathered, in job order, into the
:class:`~normalstitch.batch.BatchSummary` that rank 0 reports. The plan (names, skips) is
made by rank 0 and broadcast, so the ranks cannot disagree about it.

Tiles of one file (``predict input=big.laz output=... max_points_in_memory=N trainer=...``,
``estimate_tiled(..., trainer=...)``): rank 0 prepares the run (read pass, plan,
duplicates, centres: :func:`~normalstitch.inference.tiled.prepare_tiles`) into a work
folder every rank sees and broadcasts the :class:`~normalstitch.inference.tiled.TiledPlan`;
the predict dataset is the tiles, dealt out as the files are; each rank writes each of its
tiles' results to a file of its own; after the gather rank 0 assembles them in plan order
(the mst parity rule of a one-process run) and writes the output, which is byte for byte
the one-process run's.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import logging
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import lightning as L
import torch
from torch.utils.data import DataLoader, Sampler

from normalstitch.batch import BatchSummary, Job, prepare_run, run_job, split_existing

log = logging.getLogger(__name__)

#: Trainer keys the predict path sets whatever the preset says: the presets are the training
#: ones, and a predict run writes nothing but its outputs (no logs, no checkpoints), runs
#: the estimator at its own ``precision`` (an autocast around it would change the normals)
#: and has no BatchNorm of its own to synchronise.
_PREDICT_TRAINER = {"logger": False, "enable_checkpointing": False,
                    "enable_model_summary": False, "precision": "32-true",
                    "sync_batchnorm": False, "use_distributed_sampler": False,
                    "callbacks": [], "plugins": None}


class _RankSampler(Sampler[int]):
    """Indices ``rank, rank + world, ...``: every item on exactly one rank, none repeated
    (Lightning's own predict sampler refuses a rank with nothing to do)."""

    def __init__(self, count: int, rank: int, world: int):
        self.indices = list(range(rank, count, world))

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


class JobsDataModule(L.LightningDataModule):
    """The jobs still to do as the predict dataset; one batch is one job's index."""

    def __init__(self, jobs: Sequence[Job], overwrite: bool):
        super().__init__()
        self.jobs, self.overwrite = list(jobs), overwrite
        self.skipped: list[Job] = []
        self.todo: list[Job] = []

    def setup(self, stage: str) -> None:
        # rank 0's view of which outputs exist is everyone's: a rank started later must
        # not see an output another rank has just written as "skipped"
        summary, todo = split_existing(self.jobs, self.overwrite)
        plan = [summary.skipped, todo] if self.trainer.is_global_zero else None
        self.skipped, self.todo = self.trainer.strategy.broadcast(plan, src=0)

    def predict_dataloader(self) -> DataLoader:
        sampler = _RankSampler(len(self.todo), self.trainer.global_rank, self.trainer.world_size)
        return DataLoader(range(len(self.todo)), batch_size=1, sampler=sampler,
                          collate_fn=_only)


def _only(items: list[int]) -> int:
    """A batch of one job is its index."""
    return items[0]


class JobsModule(L.LightningModule):
    """Runs the one-process path's ``run_job`` on each index the rank is given."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.base = self.estimator = None

    def on_predict_start(self) -> None:
        dm: JobsDataModule = self.trainer.datamodule
        self.base, estimator = prepare_run(self.cfg, dm.todo, device=_rank_device(self.cfg, self.device))
        # a plain attribute, not a submodule: Lightning must not move or wrap the network
        self.__dict__["estimator"] = estimator

    def predict_step(self, index, batch_idx: int = 0) -> tuple[int, dict | None, str | None]:
        job = self.trainer.datamodule.todo[int(index)]
        written, reason = run_job(self.base, job, self.estimator)
        return int(index), written, reason


def _rank_device(cfg, device: torch.device) -> str | None:
    """The rank's device for the network: its own GPU where Lightning gave it one (device=
    null or cuda would put every rank on the first), else ``cfg.device``."""
    if device.type == "cuda" and str(cfg.get("device") or "cuda") == "cuda":
        return str(device)
    return None


def trainer_settings(trainer: str | Mapping[str, Any]) -> dict:
    """A trainer preset's keys: ``trainer`` a name of ``conf/trainer/`` (``ddp_cpu``,
    ``ddp``, ``multinode``, ``cpu``, ...; its ``defaults`` chain followed) or the keys
    themselves (a mapping of ``lightning.pytorch.Trainer`` arguments).

    Raises:
        ValueError: a name with no preset (the message lists them).
    """
    from importlib.resources import files

    from omegaconf import OmegaConf

    if isinstance(trainer, Mapping) or OmegaConf.is_config(trainer):
        node = OmegaConf.create(OmegaConf.to_container(trainer) if OmegaConf.is_config(trainer)
                                else dict(trainer))
        return _resolved(node)
    folder = files("normalstitch.conf").joinpath("trainer")
    names = sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))
    if str(trainer) not in names:
        raise ValueError(f"trainer={trainer}: no such preset; choose one of {', '.join(names)} "
                         "(conf/trainer/), or give the Trainer's keys as a dict")

    def _load(name: str):
        node = OmegaConf.create(folder.joinpath(f"{name}.yaml").read_text())
        parents = [_load(str(d)) for d in node.pop("defaults", [])]
        return OmegaConf.merge(*parents, node) if parents else node

    return _resolved(_load(str(trainer)))


def _resolved(node) -> dict:
    from omegaconf import OmegaConf

    # the training presets' run folder (${paths.output_dir}) means nothing here: predict
    # writes no logs or checkpoints (removed unresolved: there is no `paths` node)
    keys = OmegaConf.to_container(node, resolve=False)
    keys.pop("default_root_dir", None)
    return OmegaConf.to_container(OmegaConf.create(keys), resolve=True)


def make_trainer(trainer: str | Mapping[str, Any], progress: bool) -> L.Trainer:
    """The ``lightning.pytorch.Trainer`` of a preset (see :func:`trainer_settings`), with
    the predict run's fixed keys (:data:`_PREDICT_TRAINER`); ``progress``: Lightning's bar
    over rank 0's files."""
    import hydra.utils

    settings = trainer_settings(trainer)
    settings.setdefault("_target_", "lightning.pytorch.Trainer")
    settings.update(_PREDICT_TRAINER, enable_progress_bar=progress)
    # the training presets' keys a predict run has no use for stay harmless (max_epochs...)
    return hydra.utils.instantiate(settings, _convert_="all")


def run_jobs_lightning(cfg, jobs: Sequence[Job], *, trainer: str | Mapping[str, Any],
                       overwrite: bool = False, progress: bool = True) -> BatchSummary:
    """:func:`~normalstitch.batch.run_jobs` through ``Trainer.predict`` on the ranks of
    ``trainer`` (see :func:`trainer_settings`).

    Lightning's multi-process strategies start the other ranks as copies of this command
    line (``start_method: popen`` in ``ddp_cpu``) or take them from the cluster (torchrun,
    SLURM), so from Python this belongs in a script, not in a notebook.

    Returns:
        On every rank, the whole run's :class:`BatchSummary` (``written`` and ``failed`` in
        job order); its ``rank`` says which process this is (only rank 0 reports).
    """
    t0 = time.perf_counter()
    # the jobs are strings and dicts, not tensors: Lightning's hints about workers and
    # batch sizes do not apply
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", ".*does not have many workers.*")
        warnings.filterwarnings("ignore", ".*batch_size.*")
        runner = make_trainer(trainer, progress)
        data = JobsDataModule(jobs, overwrite)
        results = runner.predict(JobsModule(cfg), datamodule=data, return_predictions=True) or []
    gathered = _gather(list(results), runner.world_size)
    summary = BatchSummary(skipped=list(data.skipped), rank=runner.global_rank)
    for index, written, reason in sorted(gathered, key=lambda r: r[0]):
        if written is not None:
            summary.written.append(written)
        else:
            summary.failed.append((data.todo[index], reason))
    summary.seconds = time.perf_counter() - t0
    return summary


def _gather(results: list, world: int, group=None) -> list:
    """Every rank's ``(index, ...)`` results on every rank (the process group outlives
    ``Trainer.predict``); ``group``: the process group (None: the default one)."""
    import torch.distributed as dist

    if world == 1 or not (dist.is_available() and dist.is_initialized()):
        return results
    everyone: list = [None] * world
    dist.all_gather_object(everyone, results, group=group)
    return [r for part in everyone for r in part]


#: How long the other ranks wait for rank 0 while it works alone: its read pass, plan and
#: farthest point sample before the tiles, its assembly and output after them (an hour or
#: more for a billion points, past the default group's 30 minutes).
_RANK0_WAIT = datetime.timedelta(days=7)


@dataclasses.dataclass
class _Failed:
    """What rank 0 broadcasts instead of the plan or the summary when it failed, so the
    other ranks raise at once instead of waiting for a collective that never comes;
    ``user``: a user's mistake (a bad file or value), which the CLI shows in one line."""

    reason: str
    user: bool


def _waiting_group(world: int):
    """A gloo process group with a long timeout (:data:`_RANK0_WAIT`) for the waits on
    rank 0, as Lightning's own ``_InfiniteBarrier`` makes one; None in one process. Every
    rank must call it (creating a group is collective)."""
    import torch.distributed as dist

    if world == 1 or not (dist.is_available() and dist.is_initialized()):
        return None
    return dist.new_group(backend="gloo", timeout=_RANK0_WAIT)


def _from_rank0(obj: Any, failure: BaseException | None, group, what: str) -> Any:
    """Rank 0's ``obj`` on every rank (``group`` None: this process alone). Where rank 0
    failed (``failure``), the other ranks raise too (``what`` names the step: a
    ``ValueError`` for a user's mistake, else a ``RuntimeError``) and rank 0 raises
    ``failure`` itself."""
    import torch.distributed as dist

    from normalstitch.utils.cli import USER_ERRORS

    sent = obj if failure is None else _Failed(f"{type(failure).__name__}: {failure}",
                                               isinstance(failure, USER_ERRORS))
    if group is not None:
        box = [sent]
        dist.broadcast_object_list(box, src=0, group=group)
        sent = box[0]
        if isinstance(sent, _Failed):
            # every rank has the news before any rank starts to exit (a rank's sockets
            # closing under a collective still in flight can abort the process)
            dist.barrier(group=group)
    if failure is not None:
        raise failure
    if isinstance(sent, _Failed):
        raise (ValueError if sent.user else RuntimeError)(f"rank 0 failed {what}: {sent.reason}")
    return sent


class TilesDataModule(L.LightningDataModule):
    """The tiles of one tiled run as the predict dataset; one batch is one tile's number.

    Args:
        prepare: called with ``timer=`` on rank 0 only, returns the
            :class:`~normalstitch.inference.tiled.TiledPlan` (a bound
            :func:`~normalstitch.inference.tiled.prepare_tiles`).
        timer: rank 0's stage timer (the prepare stages).
    """

    def __init__(self, prepare: Callable[..., Any], timer):
        super().__init__()
        self.prepare, self.timer = prepare, timer
        self.plan = self.group = None

    def setup(self, stage: str) -> None:
        self.group = _waiting_group(self.trainer.world_size)
        plan = failure = None
        if self.trainer.is_global_zero:
            try:
                plan = self.prepare(timer=self.timer)
            except Exception as exc:  # told to the other ranks, then raised here
                failure = exc
        self.plan = _from_rank0(plan, failure, self.group, "to prepare the tiles")

    def predict_dataloader(self) -> DataLoader:
        sampler = _RankSampler(len(self.plan.tiles), self.trainer.global_rank,
                               self.trainer.world_size)
        return DataLoader(range(len(self.plan.tiles)), batch_size=1, sampler=sampler,
                          collate_fn=_only)


class TilesModule(L.LightningModule):
    """Runs one tile per index (:class:`~normalstitch.inference.tiled.TileRunner`), its
    results to its own file in the work folder; returns ``(number, its counts)``."""

    def __init__(self, estimator):
        super().__init__()
        # plain attributes, not submodules: Lightning must not move or wrap the network
        self.__dict__["estimator"] = estimator
        self.__dict__["runner"] = None

    def on_predict_start(self) -> None:
        from normalstitch.inference.tiled import TileRunner

        plan = self.trainer.datamodule.plan
        self.__dict__["runner"] = TileRunner(plan, _estimator_on(self.estimator, self.device))

    def predict_step(self, index, batch_idx: int = 0) -> tuple[int, dict]:
        number = int(index)
        stats = self.runner.run(number)
        log.info("tile %d/%d done on rank %d (%d points in memory)", number + 1,
                 len(self.runner.plan.tiles), self.trainer.global_rank, stats["points"])
        return number, stats


def _estimator_on(estimator, device: torch.device):
    """The estimator on the rank's own GPU where Lightning gave it one and the estimator
    runs on CUDA (a model loaded before the ranks started sits on the first GPU, for
    every rank); else as it is. The copy shares the (moved) network."""
    if device.type != "cuda" or estimator.device.type != "cuda" or estimator.device == device:
        return estimator
    moved = copy.copy(estimator)
    moved.device, moved.model = device, estimator.model.to(device)
    return moved


def run_tiles_lightning(prepare: Callable[..., Any], estimator, *,
                        trainer: str | Mapping[str, Any], progress: bool = False) -> dict:
    """The stages of :func:`~normalstitch.inference.estimate_tiled` with the tiles split
    over the ranks of ``trainer`` (see :func:`trainer_settings`) by ``Trainer.predict``.

    Rank 0 prepares (``prepare(timer=...)``, in the datamodule's ``setup``) and broadcasts
    the plan; rank r runs tiles r, r + W, ...; the per-tile counts are gathered; rank 0
    assembles the tiles in plan order, writes the output and removes the work folder; the
    summary is broadcast. The work folder must be one every rank sees (the output's folder
    or ``work_dir``: on several machines a shared filesystem).

    Returns:
        On every rank, rank 0's summary (its counts summed over the tiles of every rank,
        ``seconds`` per stage summed over the ranks, ``ranks`` the world size), with this
        process's ``rank``; it returns once the output is written.
    """
    from normalstitch.inference.tiled import assemble_tile, finish_tiled, remove_work
    from normalstitch.utils.timing import StageTimer

    started = time.perf_counter()
    timer = StageTimer(estimator.device)
    runner = None
    data = TilesDataModule(prepare, timer)
    try:
        # the tiles are numbers, not tensors: Lightning's hints about workers and batch
        # sizes do not apply
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", ".*does not have many workers.*")
            warnings.filterwarnings("ignore", ".*batch_size.*")
            runner = make_trainer(trainer, progress)
            results = runner.predict(TilesModule(estimator), datamodule=data,
                                     return_predictions=True) or []
        # all_gather is also the barrier: every tile's file is written after it
        gathered = sorted(_gather(list(results), runner.world_size, data.group),
                          key=lambda r: r[0])
        summary = failure = None
        if runner.is_global_zero:
            try:
                flipped = sum(assemble_tile(data.plan, number, timer)
                              for number in range(len(data.plan.tiles)))
                summary = finish_tiled(data.plan, [stats for _, stats in gathered], flipped,
                                       timer, started, ranks=runner.world_size)
            except Exception as exc:  # told to the other ranks, then raised here
                failure = exc
        summary = _from_rank0(summary, failure, data.group, "to assemble the tiles")
    finally:
        # data.plan is set once rank 0 prepared it (then runner exists)
        if data.plan is not None and runner.is_global_zero:
            remove_work(data.plan)
        if data.group is not None:
            # ours to close: left to the interpreter's exit, its threads can abort it
            import torch.distributed as dist

            dist.destroy_process_group(data.group)
    return {**summary, "rank": runner.global_rank}
