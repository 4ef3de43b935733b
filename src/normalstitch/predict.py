"""``python -m normalstitch.predict input=FILE output=FILE [ckpt=...]``: normals for any cloud
(``input=FOLDER|GLOB|@LIST output_dir=DIR``: for many, through :mod:`normalstitch.batch`)."""

from __future__ import annotations

import logging
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from normalstitch.utils.cli import user_errors
from normalstitch.utils.config import register_resolvers, to_plain

register_resolvers()
log = logging.getLogger(__name__)


def predict_file(cfg: DictConfig, *, estimator=None,
                 progress: Callable[[float], None] | None = None, quiet: bool = False) -> dict:
    """Reads ``cfg.input``, estimates normals, writes ``cfg.output`` atomically.

    Non-finite input points keep their row and get NaN normals (the count is reported).
    With ``keep_attributes`` the output keeps what the input had (every field, header and
    encoding when the format family is the same; the per-point fields otherwise, see
    ``write_point_cloud``); with ``confidence`` a per-point ``confidence`` field is added.

    Args:
        cfg: a ``conf/predict.yaml`` config with one input and one output file.
        estimator: a :class:`~normalstitch.inference.NormalEstimator` to use (a run over
            many files loads the model once: :func:`network_estimator`); None builds one
            from ``cfg`` (network method only).
        progress: called with the fraction of the file's patches done, in [0, 1], instead
            of this file's own patch bar (a run over many files draws one bar for all).
        quiet: log the summary at DEBUG, not INFO (a run over many files logs one short
            line a file instead).

    Returns:
        A summary dict (points, dropped, patches, overlap, ms per point, output path).
    """

    from normalstitch.geometry.orient import OrientOptions, orient_normals
    from normalstitch.io import check_output_path, read_point_cloud, write_point_cloud
    from normalstitch.io.formats import check_field_names

    src, dst = Path(cfg.input), Path(cfg.output)
    check_output_path(dst)  # a bad output fails now, not after the inference
    orient = OrientOptions.from_config(to_plain(cfg.get("orient")))
    budget = cfg.get("max_points_in_memory")
    if budget is not None and _larger_than(src, int(budget)):
        return _predict_tiled(cfg, src, dst, estimator, int(budget), quiet)
    if cfg.get("trainer") is not None:
        # no Trainer is made, so Lightning starts no other process: one rank does it all
        log.warning("trainer= splits the files of an output_dir= run, or the tiles of a "
                    "LAS/LAZ or .npy file with more points than max_points_in_memory; %s is "
                    "estimated whole, in this one process", src)
    cloud = read_point_cloud(src)
    check_output_path(dst, cloud.points)  # NaN rows bound for LAS, before the work
    keep = bool(cfg.get("keep_attributes", True))
    attributes = list(cloud.record.attributes()) if cloud.record is not None else []
    # LAS to LAS keeps the file's own extra dimensions; other inputs' fields must fit LAS
    carried = attributes if keep and cloud.record is not None and cloud.record.format != "las" else []
    check_field_names(dst, carried + (["confidence"] if cfg.get("confidence") else []))
    method = check_method(cfg)  # a bad name fails before the work
    with_confidence = bool(cfg.get("confidence", False))
    if method != "network":
        from normalstitch.baselines import baseline_normals

        t0 = time.perf_counter()
        normals = baseline_normals(method, cloud.points)
        report = _BaselineReport(len(cloud), int((~np.isfinite(normals).all(axis=1)).sum()),
                                 time.perf_counter() - t0)
        refine_mode = "none"
    else:
        estimator = estimator if estimator is not None else network_estimator(cfg)
        normals, report = _network_normals(cfg, estimator, cloud, src, with_confidence,
                                           progress)
        refine_mode = estimator.refine.mode
    if orient.mode != "none":
        # absolute coordinates: a viewpoint is given in the file's frame
        normals = orient_normals(cloud.absolute_points(), normals, orient)
    naming = str(cfg.get("normal_names") or "default")
    fields = {"confidence": report.confidence} if with_confidence else {}
    if cfg.get("curvature"):
        from normalstitch.baselines.pca import surface_variation

        finite = np.isfinite(cloud.points).all(axis=1)
        curvature = np.full(len(cloud), np.nan, dtype=np.float32)
        curvature[finite] = surface_variation(cloud.points[finite], int(cfg.curvature_neighbours))
        fields["Curvature" if naming == "pdal" else "curvature"] = curvature
    _say_what_is_replaced(cloud, attributes, dst, naming, fields)
    # the writer puts back the coordinates as read (source), not the float32 points
    write_point_cloud(
        dst, cloud.points, normals, offset=cloud.offset, source=cloud.source,
        like=cloud if keep else None,
        fields=fields or None, normal_names=naming,
    )
    summary = {
        "input": str(src), "output": str(dst), "points": report.num_points,
        "dropped_non_finite": report.num_dropped, "patch_size": report.patch_size,
        "patches": report.num_patches, "overlap": round(report.overlap, 2),
        "ms_per_point": round(report.ms_per_point, 4),
        "ms_per_usable_point": round(report.ms_per_usable_point, 4),
        "method": method, "refine": refine_mode,
        "refined_fraction": round(report.refined_fraction, 4),
        "wide_fraction": round(report.wide_fraction, 4),
        "orient": orient.mode,
        "kept_attributes": keep and cloud.record is not None,
    }
    log.log(logging.DEBUG if quiet else logging.INFO, "wrote %s", summary)
    if report.num_dropped:
        log.warning(
            "%d points had NaN/inf coordinates; their rows carry NaN normals in %s",
            report.num_dropped, dst,
        )
    return summary


def _say_what_is_replaced(cloud, attributes: list[str], dst: Path, naming: str,
                          fields: dict) -> None:
    """Warns when the output replaces normal (or other) fields the input already had
    (``attributes``: the names of the input's fields)."""
    from normalstitch.io.formats import NORMAL_NAMINGS

    replaced = []
    if cloud.normals is not None:
        replaced.append("its normals")
    names = set(fields) | set(NORMAL_NAMINGS.get(naming) or ())
    replaced += sorted(set(attributes) & names)
    if replaced:
        log.warning("%s already has %s; %s gets the new values in their place",
                    cloud.path, ", ".join(replaced), dst)


def _larger_than(src: Path, budget: int) -> bool:
    """Whether ``src`` is a file the tiled path streams (LAS/LAZ, ``.npy``) with more
    points than ``budget``, from its header alone; other formats are read whole."""
    from normalstitch.inference.tiled_files import TILED_SUFFIXES
    from normalstitch.io.formats import header_point_count

    if src.suffix.lower() not in TILED_SUFFIXES:
        return False
    count = header_point_count(src)
    return count is not None and count > budget


def _predict_tiled(cfg: DictConfig, src: Path, dst: Path, estimator, budget: int,
                   quiet: bool) -> dict:
    """``src`` larger than ``max_points_in_memory``: streamed in tiles with halos
    (:func:`~normalstitch.inference.estimate_tiled`), the output in the input's order;
    with ``trainer=`` the tiles split over Lightning's ranks (every rank gets the summary,
    only rank 0 logs it)."""
    from normalstitch.inference import estimate_tiled

    unsupported = [name for name, on in (
        (f"method={cfg.get('method')}", check_method(cfg) != "network"),
        ("curvature=true", bool(cfg.get("curvature"))),
        (f"normal_names={cfg.get('normal_names')}",
         str(cfg.get("normal_names") or "default") != "default")) if on]
    if unsupported:
        raise ValueError(f"{src}: more points than max_points_in_memory={budget}, so it is "
                         f"estimated in tiles, which do not support {', '.join(unsupported)}; "
                         "drop those options or raise max_points_in_memory")
    estimator = estimator if estimator is not None else network_estimator(cfg)
    summary = estimate_tiled(src, dst, estimator=estimator, max_points_in_memory=budget,
                             orient=to_plain(cfg.get("orient")),
                             confidence=bool(cfg.get("confidence", False)),
                             keep_attributes=bool(cfg.get("keep_attributes", True)),
                             work_dir=cfg.get("work_dir"), trainer=cfg.get("trainer"))
    summary.update(method="network", patches=summary["patches_run"],
                   overlap=round(summary["patches_run"] * estimator.patch_size
                                 / max(summary["points"], 1), 2))
    if summary["rank"] == 0:
        log.log(logging.DEBUG if quiet else logging.INFO, "wrote %s", summary)
    return summary


def check_method(cfg: DictConfig) -> str:
    """``cfg.method`` (``network`` or a baseline's name), refused now if it cannot run.

    Raises:
        ValueError: an unknown baseline, or ``confidence=true`` with a baseline.
    """
    method = str(cfg.get("method") or "network")
    if method != "network":
        from normalstitch.baselines import baseline_from_name

        baseline_from_name(method)
        if cfg.get("confidence"):
            raise ValueError(f"confidence=true needs the network (method=network), not {method}")
    return method


def network_estimator(cfg: DictConfig):
    """The :class:`~normalstitch.inference.NormalEstimator` of ``cfg`` (its ``ckpt`` read
    once, its inference keys applied)."""
    from normalstitch.inference import NormalEstimator, load_model

    return NormalEstimator.from_config(load_model(cfg.ckpt, device=cfg.device or "cpu"), cfg)


def _network_normals(cfg: DictConfig, estimator, cloud, src: Path, with_confidence: bool,
                     progress: Callable[[float], None] | None):
    """The network's normals of ``cloud`` and the inference report (predict's default);
    ``progress`` (a fraction) replaces the file's own patch bar when given."""
    # the total is the planned patch count, so the bar shows an ETA from the first chunk
    bar = tqdm(desc=f"patches of {src.name}", unit="patch",
               disable=progress is not None or not cfg.progress)

    def _progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)
        if progress is not None:
            progress(done / max(total, 1))

    try:
        result = estimator.predict(cloud.points, progress=_progress,
                                   return_confidence=with_confidence)
        normals, report = result[0], result[-1]  # the confidence rides in the report
    finally:
        bar.close()
    return normals, report


@dataclass
class _BaselineReport:
    """What predict's summary reads from an inference report, for a baseline run."""

    num_points: int
    num_dropped: int
    seconds: float
    patch_size: int | None = None
    num_patches: int | None = None
    overlap: float = 0.0
    refined_fraction: float = 0.0
    wide_fraction: float = 0.0
    confidence: None = None

    @property
    def ms_per_point(self) -> float:
        return 1e3 * self.seconds / max(self.num_points, 1)

    @property
    def ms_per_usable_point(self) -> float:
        return 1e3 * self.seconds / max(self.num_points - self.num_dropped, 1)


def _terminate(signum: int, frame) -> None:
    """SIGTERM/SIGHUP as an exception, so the atomic writer removes its temporary file."""
    raise SystemExit(128 + signum)


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
@user_errors("normalstitch-predict")
def main(cfg: DictConfig) -> None:
    """Hydra app. ``kill`` (SIGTERM) and a closed terminal (SIGHUP) unwind like Ctrl-C: no
    temporary ``.<name>.*`` file stays beside the output. Only SIGKILL, which no process
    can catch, can leave one (it never replaces the output itself)."""
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, _terminate)
    from normalstitch.io.file_sets import is_many

    if is_many(cfg.input, cfg.get("output_dir")):
        _predict_many(cfg)
        return
    if cfg.get("format"):
        raise ValueError(f"format={cfg.format} names the outputs' format of an output_dir= run; "
                         f"with output= its suffix decides ({cfg.output})")
    summary = predict_file(cfg)
    if summary.get("rank", 0) != 0:  # the tiles over several processes: rank 0 reports
        return
    how = (f"{summary['patches']} patches, r={summary['overlap']}" if summary["method"] == "network"
           else summary["method"])
    print(f"{summary['points']} normals -> {summary['output']} ({how}, "
          f"{summary['ms_per_point']} ms/point)")


def _predict_many(cfg: DictConfig) -> None:
    """A folder, glob, list file or list of inputs into ``output_dir``: the closing
    summary on stdout, exit status 1 when any file failed."""
    from normalstitch.batch import run_config

    try:
        summary = run_config(cfg)
    except (KeyboardInterrupt, SystemExit):
        # every output written so far is complete: the same command goes on from there
        print("normalstitch-predict: interrupted; run the same command again to resume "
              "(finished outputs are skipped)", file=sys.stderr)
        raise
    if summary.rank != 0:  # a run over several processes: rank 0 reports for all
        return
    print(summary.report())
    if not summary.ok:
        raise SystemExit(1)


HELP_EXAMPLES = [
    "normalstitch-predict input=scan.laz output=scan_normals.laz",
    "normalstitch-predict input=scan.laz output=scan_normals.ply ckpt=fast orient=up",
    "normalstitch-predict input=frame.pcd output=frame.ply confidence=true refine=none",
    "normalstitch-predict input=tiles/ output_dir=tiles_normals/       # every file; re-run to resume",
    "normalstitch-predict input='scans/*.pcd' output_dir=out/ format=ply",
    "normalstitch-predict input=@todo.txt output_dir=out/ method=jet_k18",
    "normalstitch-predict input=survey.laz output=survey_normals.laz max_points_in_memory=2000000 trainer=ddp_cpu",
]


def cli() -> None:
    """Console entry point: ``--help`` / ``-h`` explains every option (from
    ``conf/predict.yaml``'s comments); anything else runs the Hydra app."""
    if any(arg in ("--help", "-h") for arg in sys.argv[1:]):
        from normalstitch.utils.cli import config_help

        print(config_help(
            "predict", "normalstitch-predict input=IN output=OUT [key=value ...]\n"
                       "       normalstitch-predict input=FOLDER|GLOB|@LIST output_dir=DIR [key=value ...]",
            "Estimates the normals of a point-cloud file with a trained patch-stitching model "
            "(the shipped default unless ckpt= names another) and writes them, with the "
            "input's coordinates and fields, to the output file (format by suffix). Many "
            "files go to output_dir= under their own names; outputs that exist are skipped, "
            "so a killed run resumes; the exit status is 1 when any file failed.",
            HELP_EXAMPLES))
        return
    main()


if __name__ == "__main__":
    cli()
