"""Turn a multirun folder into the paper's tables: ``python -m normalstitch.report DIR``.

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

Tables written (Markdown, atomically): the ablation table (one column per
``model.net.variant``) when the jobs differ in variant, the patch size x count table
(columns K/M) when they differ in patch size or count, and always a one-line-per-job list.
With ``--out FILE.md`` a bar chart of the RMSE per category for each job is written beside
it as ``FILE.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from normalstitch.data.shapes import CATEGORIES, CATEGORY_LABELS
from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.config import register_resolvers
from normalstitch.utils.markdown import markdown_table

VARIANT_LABELS: dict[str, str] = {
    "basic": "Basic",
    "multi_branch": "Multi-Branch",
    "full": "Multi-Branch + Aggregation",
}
METRICS_JSON = "metrics.json"
_SUFFIX = re.compile(r"^(?P<base>.+)@M(?P<m>\d+)$")
MISSING = "—"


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


# ----------------------------------------------------------------------------- reading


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


# ----------------------------------------------------------------------------- tables


def _fmt(value: float | None, digits: int = 2) -> str:
    return MISSING if value is None or math.isnan(value) else f"{value:.{digits}f}"


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


def _category_values(
    metrics: dict[str, float], prefix: str, suffix: str = ""
) -> dict[str, float | None]:
    """RMSE per category plus ``average`` (logged, else the mean of the categories)."""
    values: dict[str, float | None] = {
        c: metrics.get(f"{prefix}/rmse/{c}{suffix}") for c in CATEGORIES
    }
    logged = metrics.get(f"{prefix}/rmse_avg{suffix}")
    values["average"] = logged if logged is not None else _mean(values[c] for c in CATEGORIES)
    return values


def ablation_table(jobs: Sequence[Job]) -> str | None:
    """The paper's Table "Effects of the basic network, ...": a column per variant.

    Jobs with the same variant (e.g. several seeds) are averaged and the column says ``n=``.
    Returns ``None`` when fewer than two variants are present.
    """
    by_variant: dict[tuple[str, int], list[dict[str, float | None]]] = {}
    for job in jobs:
        variant = job.get("model.net.variant")
        if variant is None or not job.metrics:
            continue
        by_variant.setdefault(_ablation_column(job), []).append(
            _category_values(job.metrics, job.stage()))
    if len(by_variant) < 2:
        return None
    known = list(VARIANT_LABELS)
    order = sorted(by_variant, key=lambda c: (known.index(c[0]) if c[0] in known else len(known),
                                              c[0], c[1]))
    header = ["Category"]
    for v in order:
        n = len(by_variant[v])
        label = VARIANT_LABELS.get(v[0], v[0])
        if v[1]:  # the aggregation layer with a feed-forward block, as the authors' code
            label += f" (authors' layer, FF {v[1]})"
        header.append(label + (f" (n={n})" if n > 1 else ""))
    baselines = _baseline_columns(jobs)
    header += [label for label, _ in baselines]
    rows = []
    for key in [*CATEGORIES, "average"]:
        label = CATEGORY_LABELS.get(key, "Average")
        rows.append([label] + [_fmt(_mean(r[key] for r in by_variant[v])) for v in order]
                    + [_fmt(values[key]) for _, values in baselines])
    return markdown_table(header, rows)


def _baseline_columns(jobs: Sequence[Job]) -> list[tuple[str, dict[str, float | None]]]:
    """``[(label, values per category)]`` of the classical baselines a job logged on its
    validation (or test) clouds (``callbacks.stitch_eval.baselines``): the PCA/Jet columns.

    Jobs of one sweep score them on the same clouds, so the first job that has them is
    read; labels give the neighbour count (``PCA-112``, ``Jet-18``), PCA first."""
    from normalstitch.baselines import PCANormals, baseline_from_name

    for job in jobs:
        stage = job.stage()
        names = {k.split("/")[2] for k in job.metrics
                 if k.startswith(f"{stage}/baseline/") and k.endswith("/rmse_avg")}
        if names:
            found = sorted(((baseline_from_name(n), n) for n in names),
                           key=lambda bn: (not isinstance(bn[0], PCANormals), bn[0].k))
            return [(f"{'PCA' if isinstance(b, PCANormals) else 'Jet'}-{b.k}",
                     _category_values(job.metrics, f"{stage}/baseline/{name}"))
                    for b, name in found]
    return []


def _ablation_column(job: Job) -> tuple[str, int]:
    """``(variant, feed-forward width)`` of a job: the width only counts where the variant
    has the aggregation layer (``+experiment=ablation_authors``); 0 otherwise."""
    variant = str(job.get("model.net.variant"))
    use_attention = job.get("model.net.use_attention")
    has_attention = variant == "full" if use_attention is None else bool(use_attention)
    width = job.get("model.net.feedforward_dim")
    width = int(width) if has_attention and width is not None else 0
    return variant, width


def _patch_columns(
    job: Job,
) -> list[tuple[int, int, dict[str, float | None], float | None, float | None]]:
    """(K, M, RMSE values, ms per point, overlap) for every patch count a job evaluated."""
    stage = job.stage()
    k = job.get("data.patch_size")
    if k is None:
        return []
    counts = sorted({int(m.group("m")) for key in job.metrics if (m := _SUFFIX.match(key))})
    if counts:
        return [
            (
                int(k),
                count,
                _category_values(job.metrics, stage, f"@M{count}"),
                job.metrics.get(f"{stage}/ms_per_point@M{count}"),
                job.metrics.get(f"{stage}/overlap@M{count}"),
            )
            for count in counts
        ]
    count = job.get("data.num_patches")
    if count is None:
        count = job.metrics.get(f"{stage}/num_patches")
    if count is None or not job.metrics:
        return []
    return [
        (
            int(k),
            int(count),
            _category_values(job.metrics, stage),
            job.metrics.get(f"{stage}/ms_per_point"),
            job.metrics.get(f"{stage}/overlap"),
        )
    ]


def patch_table(jobs: Sequence[Job]) -> str | None:
    """The paper's Table "RMSE and running time with diff. sampling sizes and numbers of patches".

    Columns are (K, M) pairs sorted by K descending, then M ascending; rows are the
    categories, the average, time per point (ms) and overlap ``r = M K / N``. Returns
    ``None`` unless at least two (K, M) pairs are present.
    """
    columns: dict[tuple[int, int], list[tuple]] = {}
    for job in jobs:
        for k, m, values, ms, overlap in _patch_columns(job):
            columns.setdefault((k, m), []).append((values, ms, overlap))
    if len(columns) < 2:
        return None
    order = sorted(columns, key=lambda km: (-km[0], km[1]))
    header = ["Category"] + [f"K={k} M={m}" for k, m in order]
    rows = []
    for key in [*CATEGORIES, "average"]:
        label = CATEGORY_LABELS.get(key, "Average")
        rows.append([label] + [_fmt(_mean(c[0][key] for c in columns[km])) for km in order])
    rows.append(["Time (ms/p)"] + [_fmt(_mean(c[1] for c in columns[km]), 3) for km in order])
    rows.append(["Overlap"] + [_fmt(_mean(c[2] for c in columns[km]), 1) for km in order])
    return markdown_table(header, rows)


def runs_table(jobs: Sequence[Job]) -> str:
    """One line per job: folder, overrides, variant, K, M, status and average RMSE."""
    rows = []
    for job in jobs:
        stage = job.stage()
        rows.append(
            [
                job.path.name,
                f"`{job.name}`",
                str(job.get("model.net.variant", MISSING)),
                str(job.get("data.patch_size", MISSING)),
                str(job.get("data.num_patches", MISSING)),
                job.status,
                _fmt(job.metrics.get(f"{stage}/rmse_avg")),
            ]
        )
    header = ["Job", "Overrides", "Variant", "K", "M", "Status", "RMSE avg"]
    return markdown_table(header, rows)


def build_report(jobs: Sequence[Job], title: str = "Results") -> str:
    """The whole Markdown document for ``jobs``."""
    parts = [f"# {title}", ""]
    if not jobs:
        return "\n".join([*parts, "No job folders found (no runs yet).", ""])
    stages = sorted({job.stage() for job in jobs})
    parts += [
        f"{len(jobs)} job(s); stitched RMSE of the unoriented angle in degrees on the "
        f"{'/'.join(stages)} shapes.",
        "",
    ]
    table = ablation_table(jobs)
    if table:
        parts += ["## Ablation (basic network, multi-branch experts, aggregation)", "", table, ""]
    table = patch_table(jobs)
    if table:
        parts += ["## Patch size K x patch count M", "", table, ""]
    table = lean_table(jobs)
    if table:
        parts += ["## Lean variants (accuracy, time, size)", "", table, ""]
    parts += ["## Jobs", "", runs_table(jobs), ""]
    return "\n".join(parts)


def lean_table(jobs: Sequence[Job]) -> str | None:
    """``+experiment=lean_sweep``: a row per ``lean_variant`` (per-category RMSE, average,
    the end-to-end validation ms per point and the parameters); None when the jobs are not
    such a sweep."""
    rows = []
    for job in jobs:
        variant = job.get("lean_variant")
        if variant is None or not job.metrics:
            continue
        stage = job.stage()
        values = _category_values(job.metrics, stage)
        params = job.metrics.get("model/params")
        rows.append([str(variant)] + [_fmt(values[k]) for k in [*CATEGORIES, "average"]]
                    + [_fmt(job.metrics.get(f"{stage}/ms_per_point"), 3),
                       MISSING if params is None else f"{params / 1e6:.3f} M"])
    if not rows:
        return None
    header = ["Variant", *(CATEGORY_LABELS[c] for c in CATEGORIES), "Average", "ms/point",
              "Parameters"]
    return markdown_table(header, rows)


def category_chart_data(jobs: Sequence[Job]) -> dict[str, dict[str, float]]:
    """Per job with metrics: {category label: RMSE} (what :func:`write_chart` draws)."""
    data: dict[str, dict[str, float]] = {}
    with_metrics = [job for job in jobs if job.metrics]
    # overrides every job shares (scale=tiny, ...) tell the jobs apart from nothing
    shared = set.intersection(*(set(job.overrides) for job in with_metrics)) if with_metrics else set()
    for job in with_metrics:
        name = _chart_label(job, shared)
        values = _category_values(job.metrics, job.stage())
        label = name if name not in data else f"{name} ({job.path.name})"
        data[label] = {CATEGORY_LABELS.get(k, "Average"): v for k, v in values.items()
                       if v is not None}
    return data


def _chart_label(job: Job, shared: set[str]) -> str:
    """A job's legend entry: its variant's name (``Basic``) and the overrides it does not
    share with the other jobs, never raw ``model.net.variant=basic scale=tiny``."""
    parts = []
    variant = job.get("model.net.variant")
    if variant is not None:
        parts.append(VARIANT_LABELS.get(str(variant), str(variant)))
    parts += [o for o in job.overrides
              if o not in shared and not o.startswith(("hydra.", "+experiment=", "model.net.variant="))]
    return " ".join(parts) or job.path.name


def write_chart(jobs: Sequence[Job], path: Path, title: str) -> Path | None:
    """A PNG of RMSE per category for each job beside the Markdown; None with no metrics."""
    data = category_chart_data(jobs)
    if not data:
        return None
    from normalstitch.viz import render_category_bars

    return render_category_bars(data, path, title=title)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m normalstitch.report DIR [--out FILE.md] [--select last|best]``."""
    parser = argparse.ArgumentParser(
        prog="python -m normalstitch.report", description=__doc__.splitlines()[0]
    )
    parser.add_argument("dir", type=Path, help="a multirun folder (or a single run folder)")
    parser.add_argument(
        "--out", type=Path, default=None, help="write the Markdown here (else stdout)"
    )
    parser.add_argument(
        "--select",
        choices=("last", "best"),
        default="last",
        help="final metrics: the last validation, or the epoch with the lowest rmse_avg",
    )
    parser.add_argument("--title", default=None, help="heading of the document")
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        parser.error(
            f"{args.dir} is not a folder; pass a multirun folder such as outputs/ablation/multiruns/<date>"
        )
    register_resolvers()
    jobs = load_jobs(args.dir, select=args.select)
    text = build_report(jobs, title=args.title or f"Results: {args.dir.name}")
    if args.out is None:
        sys.stdout.write(text)
    else:
        with atomic_write(args.out, "w") as handle:
            handle.write(text)
        # the same figures as a picture: RMSE per category, one bar per job
        chart = write_chart(jobs, args.out.with_suffix(".png"),
                            title=args.title or f"Results: {args.dir.name}")
        print(f"wrote {args.out} ({len(jobs)} job(s))" + (f" and {chart}" if chart else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
