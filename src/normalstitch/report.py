"""Turn a multirun folder into the paper's tables: ``python -m normalstitch.report DIR``.

The jobs are read by :mod:`normalstitch.report_runs` (which files, and which metric names,
are described there).

Tables written (Markdown, atomically): the ablation table (one column per
``model.net.variant``) when the jobs differ in variant, the patch size x count table
(columns K/M) when they differ in patch size or count, and always a one-line-per-job list.
With ``--out FILE.md`` a bar chart of the RMSE per category for each job is written beside
it as ``FILE.png``.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from normalstitch.data.shapes import CATEGORIES, CATEGORY_LABELS
from normalstitch.report_runs import Job, load_jobs
from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.config import register_resolvers
from normalstitch.utils.markdown import markdown_table

VARIANT_LABELS: dict[str, str] = {
    "basic": "Basic",
    "multi_branch": "Multi-Branch",
    "full": "Multi-Branch + Aggregation",
}
_SUFFIX = re.compile(r"^(?P<base>.+)@M(?P<m>\d+)$")
MISSING = "—"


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
    by_variant: dict[tuple[str, int, str], list[dict[str, float | None]]] = {}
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
                                              c[0], c[1], c[2] != "none", c[2]))
    header = ["Category"]
    for v in order:
        n = len(by_variant[v])
        label = VARIANT_LABELS.get(v[0], v[0])
        if v[1]:  # the aggregation layer with a feed-forward block, as the authors' code
            label += f" (authors' layer, FF {v[1]})"
        if v[2] != "none":  # the learned fit on the per-point features (issue 30)
            label += f" + {v[2]} fit head"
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


def _ablation_column(job: Job) -> tuple[str, int, str]:
    """``(variant, feed-forward width, fit head)`` of a job: the width only counts where the
    variant has the aggregation layer (``+experiment=ablation ablation_column=full_authors``);
    0 otherwise; the fit head is ``model.net.fit_head`` (``none`` when absent)."""
    variant = str(job.get("model.net.variant"))
    use_attention = job.get("model.net.use_attention")
    has_attention = variant == "full" if use_attention is None else bool(use_attention)
    width = job.get("model.net.feedforward_dim")
    width = int(width) if has_attention and width is not None else 0
    return variant, width, str(job.get("model.net.fit_head") or "none")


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
