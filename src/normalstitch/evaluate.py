"""``python -m normalstitch.evaluate ckpt=... data=...``: the benchmark table, with baselines.

Every method (the network and PCA/Jet at three scales) is scored on the same clouds with the
benchmark's definitions (``normalstitch.metrics``): per shape RMSE / PGP5 / PGP10 over the
shape's evaluation subset, a category's value the mean over its shapes, "Average" the mean of
the six categories. Outputs (all written atomically) in the run directory:

- ``results.md``: RMSE, PGP5 and PGP10 tables in the paper's layout (rows None, Low, Med,
  High, Gradient, Stripes, Average; a column per method) and a timing table;
- ``results.csv`` (per method and category) and ``per_shape.csv`` (per method and shape);
- ``renders/``: angle-error renders, expert-weight renders, an error histogram.

The scoring itself is :mod:`normalstitch.stitching.evaluation`, the path the training
callback validates with: every predictor's ``columns`` (the network's variants, the
baselines named in ``baselines``) scored at each shape's ``eval_idx``.
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import hydra
import numpy as np
from omegaconf import DictConfig

from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.cli import user_errors
from normalstitch.utils.config import register_resolvers, to_plain
from normalstitch.utils.markdown import markdown_table

if TYPE_CHECKING:  # imported where used: the CLI starts (and fails on a typo) faster
    from normalstitch.stitching.evaluation import MethodResult

register_resolvers()
log = logging.getLogger(__name__)


def network_variants(estimator, spec: dict | None) -> dict:
    """The network's columns: ``{method name: (strategy, RefineOptions)}``.

    Args:
        estimator: the :class:`~normalstitch.inference.NormalEstimator` (its strategy and
            refinement are the defaults of every variant).
        spec: ``{name: {"strategy": ..., "refine": mode name or settings, "cloud_fit":
            false}}`` (the ``variants`` key of ``conf/evaluate.yaml``; ``cloud_fit: false``
            skips a checkpoint's cloud fit head in that column: the ablation from the same
            pass); None: one column ``ours`` with the estimator's own settings.
    """
    from normalstitch.inference import resolve_refine
    from normalstitch.stitching import STRATEGIES

    if not spec:
        return {"ours": (estimator.strategy, estimator.refine)}
    out = {}
    for name, item in spec.items():
        item = dict(item or {})
        unknown = sorted(set(item) - {"strategy", "refine", "cloud_fit"})
        if unknown:
            raise ValueError(f"evaluate: variant {name!r} has unknown keys {unknown} "
                             "(known: strategy, refine, cloud_fit)")
        cloud_fit = item.get("cloud_fit", True)
        if not isinstance(cloud_fit, bool):
            raise ValueError(f"evaluate: variant {name!r}: cloud_fit must be true or false, "
                             f"got {cloud_fit!r}")
        strategy = item.get("strategy") or estimator.strategy
        if strategy not in STRATEGIES:
            raise ValueError(f"evaluate: variant {name!r}: strategy must be one of "
                             f"{STRATEGIES}, got {strategy!r}")
        refine = item.get("refine")
        options = estimator.refine if refine is None else resolve_refine(
            refine, asdict(estimator.refine))
        out[str(name)] = (strategy, options) if cloud_fit else (strategy, options, False)
    return out


def markdown_tables(results: list[MethodResult]) -> str:
    """The paper's layout: one table per metric, rows = categories + Average, columns = methods."""
    from normalstitch.data import CATEGORIES, CATEGORY_LABELS
    from normalstitch.stitching.evaluation import summarise

    summary = summarise(results)
    methods = list(summary)
    present = [c for c in CATEGORIES if any(c in summary[m] for m in methods)]
    extra = sorted({c for m in methods for c in summary[m]} - set(CATEGORIES) - {"average"})
    cats = present + extra
    out = io.StringIO()
    for metric, title, fmt in (
        ("rmse", "RMSE (degrees, lower is better)", "{:.2f}"),
        ("pgp5", "PGP5 (share of points under 5 degrees, higher is better)", "{:.4f}"),
        ("pgp10", "PGP10 (share of points under 10 degrees, higher is better)", "{:.4f}"),
    ):
        rows = []
        for cat in [*cats, "average"]:
            label = CATEGORY_LABELS.get(cat, "Average" if cat == "average" else cat)
            cells = []
            for m in methods:
                value = summary[m].get(cat, {}).get(metric)
                cells.append("" if value is None else fmt.format(value))
            bold = "**" if cat == "average" else ""
            rows.append([f"{bold}{label}{bold}", *cells])
        out.write(f"### {title}\n\n"
                  + markdown_table(["", *methods], rows, first_align="---") + "\n\n")
    timing = []
    for m in methods:
        rs = [r for r in results if r.method == m]
        secs, pts = sum(r.seconds for r in rs), sum(r.timed_points for r in rs)
        timing.append([m, f"{1000.0 * secs / max(pts, 1):.4f}", str(pts)])
    out.write("### Time per point (ms)\n\n" + markdown_table(
        ["method", "ms per point", "points timed"], timing, first_align="---") + "\n")
    out.write(
        "\nThe network's time covers the whole cloud (patch set, network, stitching); "
        "the baselines' covers their k-NN fits at the evaluated points only.\n"
    )
    return out.getvalue()


def write_csvs(results: list[MethodResult], out_dir: Path) -> None:
    """``results.csv`` (method x category) and ``per_shape.csv``, atomically."""
    from normalstitch.stitching.evaluation import summarise

    summary = summarise(results)
    with atomic_write(out_dir / "results.csv", "w") as fh:
        writer = csv.writer(fh)
        writer.writerow(["method", "category", "rmse", "pgp5", "pgp10"])
        for method, cats in summary.items():
            for cat, values in cats.items():
                writer.writerow([method, cat, values.get("rmse"), values.get("pgp5"),
                                 values.get("pgp10")])
    with atomic_write(out_dir / "per_shape.csv", "w") as fh:
        writer = csv.writer(fh)
        writer.writerow(["method", "shape", "category", "rmse", "pgp5", "pgp10", "seconds",
                         "timed_points", "ms_per_point"])
        for r in results:
            writer.writerow([r.method, r.shape, r.category, r.rmse, r.pgp5, r.pgp10,
                             r.seconds, r.timed_points, r.ms_per_point])


def evaluate(cfg: DictConfig) -> list[MethodResult]:
    """Runs the evaluation described by ``cfg`` (see ``conf/evaluate.yaml``)."""
    from normalstitch.baselines import baselines_from_names
    from normalstitch.stitching.evaluation import score_cloud

    out_dir = Path(cfg.output_dir)
    if cfg.split not in ("val", "test"):
        raise ValueError(f"evaluate: split must be 'val' or 'test', got {cfg.split!r}")
    baselines = baselines_from_names(to_plain(cfg.get("baselines")))  # a bad name fails now
    source_cfg = cfg.data.get(f"{cfg.split}_source")
    if source_cfg is None:
        # as in training: a data config without a test source tests on its validation one
        log.info("data config has no %s_source: evaluating its val_source", cfg.split)
        source_cfg = cfg.data.get("val_source")
    if source_cfg is None:
        raise ValueError(f"data config has no {cfg.split}_source / val_source to evaluate on.")
    shapes = hydra.utils.instantiate(source_cfg).shapes()
    shard = cfg.get("shard")
    if shard:
        index, count = parse_shard(shard)
        shapes = shapes[index::count]
    log.info("evaluating on %d shapes", len(shapes))

    estimator = None
    predictors: list = []  # every one has columns(points, query_idx) (normalstitch.predictor)
    if cfg.network:
        from normalstitch.inference import NetworkColumns, NormalEstimator, load_model

        estimator = NormalEstimator.from_config(
            load_model(cfg.ckpt, device=cfg.device or "cpu"), cfg)
        # one network pass per cloud, every variant stitched and refined from the same
        # predictions
        predictors.append(NetworkColumns(
            estimator, network_variants(estimator, to_plain(cfg.get("variants")))))
    predictors += baselines

    results: list[MethodResult] = []
    for i, shape in enumerate(shapes):
        keep = bool(cfg.renders) and i < cfg.max_render_shapes
        # the callback's scoring path (stitching/evaluation.py), column by column
        results += score_cloud(shape, predictors, keep=keep)
        # per_shape.csv / results.csv after every shape: a run stopped midway (time limit,
        # crash, Ctrl-C) keeps what it measured, and `merge=` can combine it with the rest
        write_csvs(results, out_dir)
        log.info("%s done (%d/%d)", shape.name, i + 1, len(shapes))

    title = f"{cfg.split}, shard {shard}" if shard else cfg.split
    write_tables(results, out_dir, f"Evaluation on {title} ({len(shapes)} shapes)")
    if cfg.renders:
        _render(results, shapes, out_dir / "renders")
        if estimator is not None:
            _render_expert_weights(estimator, shapes[: cfg.max_render_shapes], out_dir / "renders")
    print((out_dir / "results.md").read_text())
    print(f"results written to {out_dir}")
    return results


def write_tables(results: list[MethodResult], out_dir: Path, title: str) -> None:
    """``results.md`` (titled), ``results.csv`` and ``per_shape.csv`` of ``results``."""
    with atomic_write(out_dir / "results.md", "w") as fh:
        fh.write(f"# {title}\n\n" + markdown_tables(results))
    write_csvs(results, out_dir)


def parse_shard(shard: str) -> tuple[int, int]:
    """``"i/n"`` -> ``(i, n)``: the shard takes shapes ``i, i+n, i+2n, ...``."""
    index, sep, count = str(shard).partition("/")
    try:
        i, n = int(index), int(count)
    except ValueError:
        i = n = -1
    if not sep or n < 1 or not 0 <= i < n:
        raise ValueError(f"evaluate: shard must be 'i/n' with 0 <= i < n, got {shard!r}")
    return i, n


def read_per_shape(path: Path) -> list[MethodResult]:
    """The :class:`~normalstitch.stitching.evaluation.MethodResult` rows of a
    ``per_shape.csv`` written by :func:`write_csvs`."""
    from normalstitch.stitching.evaluation import MethodResult

    with open(path, newline="") as fh:
        return [
            MethodResult(method=row["method"], shape=row["shape"], category=row["category"],
                         rmse=float(row["rmse"]), pgp5=float(row["pgp5"]),
                         pgp10=float(row["pgp10"]), seconds=float(row["seconds"]),
                         timed_points=int(row["timed_points"]))
            for row in csv.DictReader(fh)
        ]


def check_unique(results: list[MethodResult]) -> None:
    """Raises ValueError when a (method, shape) pair occurs twice (e.g. a shard merged twice)."""
    seen: set[tuple[str, str]] = set()
    for r in results:
        if (r.method, r.shape) in seen:
            raise ValueError(f"evaluate merge: {r.method} on {r.shape} appears in two runs")
        seen.add((r.method, r.shape))


def merge_runs(run_dirs: list[str | Path], out_dir: Path) -> list[MethodResult]:
    """Merges the ``per_shape.csv`` of several (sharded) runs into one set of tables.

    Raises:
        ValueError: a run lacks its per_shape.csv, or two runs scored the same
            (method, shape) — e.g. the same shard twice.
    """
    results: list[MethodResult] = []
    for run in map(Path, run_dirs):
        path = run / "per_shape.csv"
        if not path.is_file():
            raise ValueError(f"evaluate merge: {path} does not exist (did that run finish?)")
        results += read_per_shape(path)
    check_unique(results)
    shapes = {r.shape for r in results}
    write_tables(results, Path(out_dir),
                 f"Evaluation merged from {len(run_dirs)} runs ({len(shapes)} shapes)")
    return results


def _render(results: list[MethodResult], shapes, render_dir: Path) -> None:
    from normalstitch.viz import render_angle_error, render_error_histogram

    by_name = {s.name: s for s in shapes}
    hist: dict[str, list[np.ndarray]] = {}
    for r in results:
        if r.angles is None:
            continue
        shape = by_name[r.shape]
        render_angle_error(shape.points[shape.eval_idx], r.angles,
                           render_dir / f"{r.shape}_{r.method}_error.png",
                           title=f"{r.shape} — {r.method}:")
        hist.setdefault(r.method, []).append(r.angles)
    if hist:
        render_error_histogram({m: np.concatenate(a) for m, a in hist.items()},
                               render_dir / "error_histogram.png")


def _render_expert_weights(estimator, shapes, render_dir: Path) -> None:
    """Per-point expert weights of one patch per shape, as in the paper's Fig. 3.

    The patch is the first farthest-point-sampled one of the cloud, so the figure is the same
    from run to run.
    """
    import torch

    from normalstitch.geometry import build_inference_patches, normalize_patches
    from normalstitch.viz import render_expert_weights

    net = estimator.model.net
    for shape in shapes:
        patches = build_inference_patches(shape.points, estimator.patch_size, num_patches=1,
                                          seed=estimator.seed)
        local, _ = normalize_patches(shape.points, patches.patch_idx[:1], patches.center_idx[:1])
        with torch.inference_mode():
            out = net.eval()(torch.as_tensor(local, device=estimator.device))
        weights = out["expert_weights"][0].float().cpu().numpy()  # (K, E)
        if weights.shape[1] < 2:  # the basic variant has a single regressor: nothing to show
            return
        render_expert_weights(shape.points[patches.patch_idx[0]], weights,
                              render_dir / f"{shape.name}_expert_weights.png",
                              title=f"{shape.name}: expert weights of one patch")


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
@user_errors("normalstitch-evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra app: evaluates, or with ``merge=[DIR, ...]`` merges finished (sharded) runs."""
    if cfg.get("merge"):
        merge_runs(list(cfg.merge), Path(cfg.output_dir))
        print((Path(cfg.output_dir) / "results.md").read_text())
        return
    evaluate(cfg)


if __name__ == "__main__":
    main()
