"""Reading the jobs of a multirun folder, for :mod:`normalstitch.report`'s tables.

A *job folder* is any folder under ``DIR`` holding ``metrics.json`` (written by
``train.py``) or ``.hydra/config.yaml``. From each job the report reads

* its configuration -- ``metrics.json["config"]`` (already resolved) or else
  ``.hydra/config.yaml`` resolved against ``.hydra/hydra.yaml`` (experiment presets use
  ``${hydra:runtime.choices.scale}``);
* its final metrics -- ``metrics.json["metrics"]`` or else the Lightning CSV logger's
  ``metrics.csv`` (the row of the last validation, or with ``--select best`` the row with
  the lowest ``<stage>/rmse_avg``).

Metric names read (``stage`` is ``test`` when a job has test metrics, else ``val``):
``<stage>/rmse/<category>``, ``<stage>/rmse_avg``, the same with a ``@M<count>`` suffix
when one model was stitched with several patch counts (``data.val_num_patches``), and
``<stage>/ms_per_point@M<count>`` / ``<stage>/overlap@M<count>`` for the timing rows.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from normalstitch.utils.config import register_resolvers

METRICS_JSON = "metrics.json"


@dataclass
class Job:
    """One finished (or failed) job of a multirun.

    Attributes:
        path: the job's output folder.
        config: its configuration (resolved where possible).
        overrides: the command-line overrides that made this job.
        metrics: final metric values by name.
        status: ``completed``, ``failed``, ``unknown`` (no ``metrics.json``) or
            ``unreadable`` (a malformed one: named on stderr, the CSV metrics still used).
    """

    path: Path
    config: DictConfig
    overrides: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    status: str = "unknown"

    def get(self, key: str, default: Any = None) -> Any:
        """The config value at dotted ``key``; ``default`` when absent or unresolvable."""
        try:
            value = OmegaConf.select(self.config, key, default=default, throw_on_missing=False)
        except Exception:  # an interpolation that cannot resolve outside its run
            return default
        return default if value is None else value

    @property
    def name(self) -> str:
        """A short label: the overrides, or the folder name."""
        kept = [o for o in self.overrides if not o.startswith(("hydra.", "+experiment="))]
        return " ".join(kept) or self.path.name

    def stage(self) -> str:
        """``test`` when the job has stitched test metrics, else ``val``."""
        return "test" if any(k.startswith("test/rmse") for k in self.metrics) else "val"


def _to_float(text: str) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(value) else value


def read_metrics_csv(
    path: Path, select: str = "last", anchor: str | None = None
) -> dict[str, float]:
    """Final metrics from a Lightning ``CSVLogger`` file.

    The logger writes one row per logging step with empty cells for metrics logged at other
    steps. Every column's last non-empty value is taken; with ``select="best"`` the values
    of the row minimising ``anchor`` replace those of the columns that row has.

    Args:
        path: the ``metrics.csv`` file.
        select: ``last`` or ``best``.
        anchor: metric minimised by ``best`` (default: ``test/rmse_avg`` or ``val/rmse_avg``).

    Returns:
        metric name -> value.
    """
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    last: dict[str, float] = {}
    for row in rows:
        for key, text in row.items():
            value = _to_float(text)
            if key and value is not None:
                last[key] = value
    if select == "last" or not rows:
        return last
    if select != "best":
        raise ValueError(f"select must be 'last' or 'best', got {select!r}")
    anchor = anchor or ("test/rmse_avg" if "test/rmse_avg" in last else "val/rmse_avg")
    scored = [(v, row) for row in rows if (v := _to_float(row.get(anchor, ""))) is not None]
    if not scored:
        return last
    best_row = min(scored, key=lambda item: item[0])[1]
    best = dict(last)
    for key, text in best_row.items():
        value = _to_float(text)
        if key and value is not None:
            best[key] = value
    return best


def _load_hydra_config(job_dir: Path) -> DictConfig:
    """``.hydra/config.yaml`` with the ``hydra`` node of ``hydra.yaml`` put back.

    Presets interpolate ``${hydra:runtime.choices.scale}``, a resolver that reads the global
    ``HydraConfig`` of a running app. Here the job's own hydra node sits at the root, so
    the same value is reached as the plain interpolation ``${hydra.runtime.choices.scale}``
    without touching any global state.
    """
    register_resolvers()
    text = (job_dir / ".hydra" / "config.yaml").read_text()
    hydra_file = job_dir / ".hydra" / "hydra.yaml"
    if not hydra_file.is_file():
        return OmegaConf.create(text)
    cfg = OmegaConf.create(text.replace("${hydra:", "${hydra."))
    OmegaConf.set_struct(cfg, False)
    cfg.hydra = OmegaConf.load(hydra_file).hydra
    return cfg


def load_job(job_dir: Path, select: str = "last") -> Job:
    """Reads one job folder (see the module docstring for what is read and in which order)."""
    job_dir = Path(job_dir)
    record: dict[str, Any] = {}
    if (job_dir / METRICS_JSON).is_file():
        try:
            record = json.loads((job_dir / METRICS_JSON).read_text())
            if not isinstance(record, dict):
                raise ValueError(f"a JSON {type(record).__name__}, not an object")
        except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
            # one damaged file must not hide the other jobs: name it, report the rest
            print(f"report: skipping the summary {job_dir / METRICS_JSON}: malformed "
                  f"({type(exc).__name__}: {str(exc)[:200]})", file=sys.stderr)
            record = {"status": "unreadable"}
    if isinstance(record.get("config"), dict):
        config = OmegaConf.create(record["config"])
    elif (job_dir / ".hydra" / "config.yaml").is_file():
        config = _load_hydra_config(job_dir)
    else:
        config = OmegaConf.create({})
    overrides = record.get("overrides")
    if overrides is None and (job_dir / ".hydra" / "overrides.yaml").is_file():
        overrides = list(
            OmegaConf.to_container(OmegaConf.load(job_dir / ".hydra" / "overrides.yaml"))
        )
    metrics: dict[str, float] = {}
    for csv_path in sorted(job_dir.glob("**/metrics.csv")):
        metrics.update(read_metrics_csv(csv_path, select=select))
    # metrics.json holds what train() returned at the end, so it wins over the CSV's last row
    # when select is "last"; "best" needs the per-epoch history only the CSV has.
    if select == "last" or not metrics:
        for key, value in (record.get("metrics") or {}).items():
            if isinstance(value, (int, float)) and not math.isnan(float(value)):
                metrics[key] = float(value)
    return Job(
        path=job_dir,
        config=config,
        overrides=[str(o) for o in overrides or []],
        metrics=metrics,
        status=str(record.get("status", "unknown")),
    )


def find_job_dirs(root: Path) -> list[Path]:
    """Every job folder under ``root`` (``root`` itself for a single run), in numeric order."""
    root = Path(root)
    found = {p.parent for p in root.glob(f"**/{METRICS_JSON}")}
    found |= {p.parent.parent for p in root.glob("**/.hydra/config.yaml")}
    # A multirun's top folder has a multirun.yaml but no job of its own.
    found = {p for p in found if (p / ".hydra").is_dir() or (p / METRICS_JSON).is_file()}

    def _key(p: Path) -> tuple:
        rel = p.relative_to(root).parts if p != root else ()
        return tuple((0, int(x), "") if x.isdigit() else (1, 0, x) for x in rel)

    return sorted(found, key=_key)


def load_jobs(root: Path, select: str = "last") -> list[Job]:
    """All jobs under ``root``."""
    return [load_job(d, select=select) for d in find_job_dirs(root)]
