"""Many files in one run: ``predict input=FOLDER|GLOB|@LIST|[a,b] output_dir=DIR`` and
:func:`estimate_files`. The inputs are expanded and every output named before any work (two
inputs bound for one output, an unwritable format or an output that is its own input are
refused then); the model is loaded once; each file then goes through ``predict_file``, the
single-file path, and is written atomically. An output that exists is skipped, so a killed
run resumes where it stopped; a file that fails is recorded with its reason and the others
go on; one progress bar covers the job (in points where the headers give them, else bytes).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from normalstitch.io.file_sets import expand_inputs

log = logging.getLogger(__name__)

#: Skipped outputs the summary names (a resumed run of thousands would fill the screen).
_SKIPPED_SHOWN = 20


@dataclass(frozen=True)
class Job:
    """One input file and the output it is written to."""

    input: Path
    output: Path


@dataclass
class BatchSummary:
    """What a run over many files did.

    Attributes:
        written: ``predict_file``'s summary dict of each file written, in order.
        skipped: the jobs whose output existed (``overwrite=False``).
        failed: ``(job, reason)`` of each file that failed, its reason the error message.
        seconds: wall time of the whole run, model loading included.
        rank: this process's global rank in a run over several (``trainer=``); only rank 0
            reports, the others hold the same summary.
    """

    written: list[dict] = field(default_factory=list)
    skipped: list[Job] = field(default_factory=list)
    failed: list[tuple[Job, str]] = field(default_factory=list)
    seconds: float = 0.0
    rank: int = 0

    @property
    def ok(self) -> bool:
        """Whether no file failed (the CLI's exit status is 1 otherwise)."""
        return not self.failed

    @property
    def points(self) -> int:
        """Points of the files written."""
        return sum(int(s["points"]) for s in self.written)

    @property
    def files(self) -> int:
        return len(self.written) + len(self.skipped) + len(self.failed)

    def report(self) -> str:
        """The closing summary: counts, points, time, the skipped and failed files."""
        rate = (f", {1e3 * self.seconds / self.points:.3f} ms/point" if self.points else "")
        lines = [f"{self.files} files: {len(self.written)} written ({self.points:,} points), "
                 f"{len(self.skipped)} skipped, {len(self.failed)} failed in "
                 f"{self.seconds:.1f} s{rate}"]
        if self.skipped:
            shown = [str(job.output) for job in self.skipped[:_SKIPPED_SHOWN]]
            more = len(self.skipped) - len(shown)
            lines.append("skipped, the output exists (overwrite=true redoes them): "
                         + ", ".join(shown) + (f" and {more} more" if more else ""))
        for job, reason in self.failed:
            # the I/O layer's messages start with the file; others get it here
            lines.append(f"FAILED {reason}" if str(job.input) in reason
                         else f"FAILED {job.input}: {reason}")
        return "\n".join(lines)


def plan_jobs(pairs: Sequence[tuple[Path, Path]], output_dir: str | os.PathLike,
              output_format: str | None = None) -> list[Job]:
    """Every input's output file below ``output_dir``, checked before any work.

    Args:
        pairs: ``(input, output name)`` from :func:`expand_inputs`.
        output_dir: the folder of the outputs.
        output_format: the outputs' suffix (``"ply"`` or ``".ply"``); None keeps each
            input's own.

    Raises:
        ValueError: an unknown ``output_format``, inputs whose format cannot be written
            (without ``output_format``), two inputs bound for one output, an output that
            would replace its own input. Each message names every file concerned.
    """
    from normalstitch.io import SUPPORTED_WRITE_SUFFIXES

    suffix = None
    if output_format:
        suffix = "." + str(output_format).lower().lstrip(".")
        if suffix not in SUPPORTED_WRITE_SUFFIXES:
            raise ValueError(f"format={output_format} cannot be written; choose one of "
                             f"{' '.join(s.lstrip('.') for s in SUPPORTED_WRITE_SUFFIXES)}")
    folder = Path(output_dir)
    jobs = [Job(src, folder / (name.with_suffix(suffix) if suffix else name))
            for src, name in pairs]
    unwritable = [str(job.input) for job in jobs
                  if job.output.suffix.lower() not in SUPPORTED_WRITE_SUFFIXES]
    if unwritable:
        raise ValueError(f"{', '.join(unwritable)}: no writer keeps this format; give "
                         f"format= one of {' '.join(s.lstrip('.') for s in SUPPORTED_WRITE_SUFFIXES)}")
    by_output: dict[Path, list[Path]] = {}
    for job in jobs:
        by_output.setdefault(job.output.resolve(), []).append(job.input)
    clashes = [f"{', '.join(map(str, inputs))} -> {out}" for out, inputs in by_output.items()
               if len(inputs) > 1]
    if clashes:
        raise ValueError(f"several inputs would be written to one output: {'; '.join(clashes)}. "
                         "Rename them, give each folder its own run, or use recursive=true on "
                         "their common folder (outputs then keep the subfolders)")
    own = [str(job.input) for job in jobs if job.input.resolve() == job.output.resolve()]
    if own:
        raise ValueError(f"{', '.join(own)}: the output would replace its input; choose "
                         "another output_dir (or format=)")
    return jobs


def run_jobs(cfg, jobs: Sequence[Job], *, overwrite: bool = False,
             progress: bool = True) -> BatchSummary:
    """Runs ``predict_file`` on every job with one model and one progress bar.

    Args:
        cfg: a ``conf/predict.yaml`` config (its ``input``/``output`` are replaced per job).
        jobs: from :func:`plan_jobs`.
        overwrite: redo the jobs whose output exists; False skips them (a killed run resumes).
        progress: one bar over the files still to do, with an ETA.

    Returns:
        The :class:`BatchSummary`. A file's failure (any ``Exception``) is recorded there and
        logged, and the next file goes on; ``KeyboardInterrupt``/``SystemExit`` stop the run
        (the atomic writers leave no partial output).
    """
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    from normalstitch.io.formats import header_point_count

    t0 = time.perf_counter()
    summary, todo = split_existing(jobs, overwrite)
    base, estimator = prepare_run(cfg, todo)
    sizes, unit = _work_sizes(todo, header_point_count)
    bar = tqdm(total=sum(sizes), unit=unit, unit_scale=True, disable=not progress or not todo,
               unit_divisor=1024 if unit == "B" else 1000, dynamic_ncols=True)
    done = 0  # the bar's units of the files finished
    with logging_redirect_tqdm(), bar:
        for k, (job, size) in enumerate(zip(todo, sizes), start=1):
            bar.set_description(f"{k}/{len(todo)} {job.input.name}")

            def _advance(fraction: float, start: int = done, size: int = size) -> None:
                bar.update(max(start + round(fraction * size) - bar.n, 0))

            written, reason = run_job(base, job, estimator, _advance)
            if written is not None:
                summary.written.append(written)
            else:
                summary.failed.append((job, reason))
            done += size
            bar.update(done - bar.n)
    summary.seconds = time.perf_counter() - t0
    return summary


def split_existing(jobs: Sequence[Job], overwrite: bool) -> tuple[BatchSummary, list[Job]]:
    """A summary holding the jobs whose output exists (skipped unless ``overwrite``) and
    the jobs still to do, in order."""
    summary, todo = BatchSummary(), []
    for job in jobs:
        (todo if overwrite or not job.output.exists() else summary.skipped).append(job)
    if summary.skipped:
        log.info("%d of %d outputs exist and are skipped (overwrite=true redoes them)",
                 len(summary.skipped), len(jobs))
    return summary, todo


def prepare_run(cfg, todo: Sequence[Job], device: str | None = None):
    """The per-file base config and the estimator (None for a baseline or nothing to do),
    the output folders created: what would fail every file fails once, now.

    Args:
        device: where the network runs (a rank's own GPU); None: ``cfg.device``.
    """
    from omegaconf import open_dict

    from normalstitch.predict import check_method, network_estimator

    base = cfg.copy()
    with open_dict(base):
        base.input, base.output, base.progress = None, None, False
        base.pop("trainer", None)
        if device is not None:
            base.device = device
    method = check_method(base)
    estimator = network_estimator(base) if todo and method == "network" else None
    for folder in sorted({job.output.parent for job in todo}):
        folder.mkdir(parents=True, exist_ok=True)
    return base, estimator


def run_job(base, job: Job, estimator, progress=None) -> tuple[dict | None, str | None]:
    """``predict_file`` on one job: ``(its summary, None)``, or ``(None, the reason)`` when
    it raised an ``Exception`` (re-raised with ``HYDRA_FULL_ERROR=1`` or
    ``NORMALSTITCH_DEBUG=1``). A temporary file an earlier killed run left is removed."""
    from omegaconf import OmegaConf

    from normalstitch.predict import predict_file
    from normalstitch.utils.atomic import leftover_temporaries
    from normalstitch.utils.cli import USER_ERRORS

    for stale in leftover_temporaries(job.output):  # of a run killed by SIGKILL
        log.info("removing %s, left by an interrupted run", stale)
        stale.unlink(missing_ok=True)
    file_cfg = OmegaConf.merge(base, {"input": str(job.input), "output": str(job.output)})
    started = time.perf_counter()
    try:
        written = predict_file(file_cfg, estimator=estimator, progress=progress, quiet=True)
    except Exception as exc:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or os.environ.get("NORMALSTITCH_DEBUG") == "1":
            raise
        reason = str(exc) if isinstance(exc, USER_ERRORS) else f"{type(exc).__name__}: {exc}"
        log.error("%s failed: %s", job.input, reason)
        return None, reason
    log.info("%s -> %s: %d points, %.1f s", job.input, job.output, written["points"],
             time.perf_counter() - started)
    return written, None


def _work_sizes(jobs: Sequence[Job], count) -> tuple[list[int], str]:
    """Each job's share of the progress bar and its unit: points when every input's header
    gives its count (LAS/LAZ, .npy), else file sizes in bytes (a fair proxy across formats)."""
    counts = [count(job.input) for job in jobs]
    if all(c is not None for c in counts):
        return [int(c) for c in counts], "point"
    return [job.input.stat().st_size if job.input.is_file() else 0 for job in jobs], "B"


def estimate_files(
    inputs: str | os.PathLike | Iterable[str | os.PathLike],
    output_dir: str | os.PathLike,
    *,
    checkpoint: str | os.PathLike | None = None,
    format: str | None = None,  # noqa: A002  (the CLI's key)
    overwrite: bool = False,
    recursive: bool = False,
    progress: bool = True,
    trainer: str | Mapping[str, Any] | None = None,
    **settings: Any,
) -> BatchSummary:
    """Estimates the normals of many files, each written to ``output_dir`` with its name.

    The Python side of ``predict input=... output_dir=...``, through the same code: the
    model is loaded once, each output is written atomically with the input's fields, an
    existing output is skipped (a killed run resumes), a failing file is recorded and the
    others go on.

    Args:
        inputs: a file, a folder, a glob (``"tiles/*.laz"``), ``"@list.txt"``, or a list of
            these (see :func:`expand_inputs`).
        output_dir: the outputs' folder (created).
        checkpoint: predict's ``ckpt``: a ``.ckpt`` path or a shipped name; None: the
            default model.
        format: the outputs' format (``"ply"``, ``"laz"``, ...); None keeps each input's.
        overwrite: redo the files whose output exists.
        recursive: folders are walked into their subfolders (the outputs keep them).
        progress: one bar over the job with an ETA (with ``trainer``: Lightning's, over
            rank 0's files).
        trainer: None: in this process; a preset of ``conf/trainer/`` (``"ddp_cpu"``,
            ``"ddp"``, ``"multinode"``, ``"cpu"``) or a dict of ``lightning.pytorch.Trainer``
            keys: the files split over Lightning's ranks
            (:func:`~normalstitch.batch_lightning.run_jobs_lightning`; several processes
            need a script, whose command line Lightning starts again per rank).
        **settings: any other key of ``predict`` (``python -m normalstitch.predict --help``),
            e.g. ``method="jet_k18"``, ``orient="up"``, ``confidence=True``, ``device="cpu"``.

    Returns:
        The :class:`BatchSummary` (``.ok`` is False when a file failed; ``.report()`` is
        the CLI's closing summary).

    Raises:
        ValueError: an unknown setting, or what :func:`expand_inputs` and
            :func:`plan_jobs` refuse, before any file is read.
    """
    from omegaconf import OmegaConf

    cfg = predict_defaults()
    unknown = sorted(set(settings) - set(cfg) | set(settings) & {"input", "output", "ckpt"})
    if unknown:
        raise ValueError(f"estimate_files: unknown settings {', '.join(unknown)}; the others "
                         f"are predict's keys: {', '.join(sorted(set(cfg) - {'input', 'output'}))}"
                         " (checkpoint= gives the ckpt)")
    cfg = OmegaConf.merge(cfg, {**settings, "ckpt": None if checkpoint is None else str(checkpoint)})
    jobs = plan_jobs(expand_inputs(inputs, recursive=recursive, exclude=output_dir),
                     output_dir, format)
    return _run(cfg, jobs, trainer, overwrite=overwrite, progress=progress)


def predict_defaults():
    """``conf/predict.yaml`` with its inference node, as plain keys (no Hydra composition:
    the API needs neither Hydra's global state nor its ``paths`` node)."""
    from importlib.resources import files

    from omegaconf import OmegaConf

    conf = files("normalstitch.conf")
    nodes = [OmegaConf.create(conf.joinpath(name).read_text())
             for name in ("inference/default.yaml", "predict.yaml")]
    cfg = OmegaConf.merge(*nodes)
    for key in ("defaults", "hydra"):
        cfg.pop(key, None)
    return cfg


def run_config(cfg) -> BatchSummary:
    """``predict``'s many-file run from its config (``input output_dir format overwrite
    recursive progress``, the rest per file)."""
    from omegaconf import OmegaConf

    if not OmegaConf.is_missing(cfg, "output") and cfg.get("output") is not None:
        raise ValueError(f"input={_shown(cfg.input)} is a folder, glob or list: give "
                         "output_dir=DIR instead of output= (each output keeps its input's "
                         "name; format= changes the suffix)")
    if not cfg.get("output_dir"):
        raise ValueError(f"input={_shown(cfg.input)} is a folder, glob or list: give "
                         "output_dir=DIR (each output keeps its input's name; format= changes "
                         "the suffix)")
    jobs = plan_jobs(expand_inputs(OmegaConf.to_object(cfg.input) if OmegaConf.is_list(cfg.input)
                                   else cfg.input,
                                   recursive=bool(cfg.get("recursive")), exclude=cfg.output_dir),
                     cfg.output_dir, cfg.get("format"))
    return _run(cfg, jobs, cfg.get("trainer"), overwrite=bool(cfg.get("overwrite")),
                progress=bool(cfg.get("progress", True)))


def _run(cfg, jobs: Sequence[Job], trainer, **kwargs) -> BatchSummary:
    """The in-process loop, or with a ``trainer`` preset Lightning's ranks."""
    if trainer is None:
        return run_jobs(cfg, jobs, **kwargs)
    from normalstitch.batch_lightning import run_jobs_lightning

    return run_jobs_lightning(cfg, jobs, trainer=trainer, **kwargs)


def _shown(spec: Any) -> str:
    from omegaconf import OmegaConf

    return str(OmegaConf.to_object(spec) if OmegaConf.is_config(spec) else spec)
