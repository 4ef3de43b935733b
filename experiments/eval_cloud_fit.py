"""Score a cloud fit head (``train_cloud_fit.py``) on dumped stitches (experiment).

    .venv/bin/python experiments/eval_cloud_fit.py --dumps outputs/stitched/v3_val \
        --head outputs/cloud_fit/run/head_last.pt --out outputs/cloud_fit/run/val

Writes ``per_shape.csv``/``results.csv`` in ``evaluate``'s format (``compare_models.py``
reads them) with the methods ``mean`` (the dump's raw stitch), ``mean+auto jet h0.08`` (the
shipped refinement recomputed from the dump: a check that the dump reproduces
``evaluate``), ``cloud fit`` (the head; ``--head`` absent: untrained, the hand-set rule)
and ``cloud fit+auto jet h0.08``; with ``--wide K [K ...]`` also both refinements with the
wide fit on noisy regions for each K (``refine.wide_neighbours=K``, the other wide settings
:class:`RefineOptions`' defaults), as ``... wideK``; with ``--wide-head FILE`` (a wide fit
head, ``train_wide_head.py``) also both with the head's learned weights in the wide fit, as
``... wideK head``; ``--no-cloud-fit`` scores only the methods on the raw stitch (a
network without a cloud fit head), ``--cloud-fit-only`` only the head and the methods after it
(a network with one: what it ships). Each method's seconds are its own stage's.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_cloud_fit import head_from_checkpoint, load_cloud  # noqa: E402

from normalstitch.evaluate import write_csvs  # noqa: E402
from normalstitch.export import read_cloud_fit, read_wide_head  # noqa: E402
from normalstitch.metrics.angles import angle_errors_deg, pgp, rmse_deg  # noqa: E402
from normalstitch.models.cloud_fit import build_cloud_fit  # noqa: E402
from normalstitch.models.wide_head import build_wide_head  # noqa: E402
from normalstitch.stitching.evaluation import MethodResult  # noqa: E402
from normalstitch.stitching.refine import refine_normals  # noqa: E402
from normalstitch.stitching.refine_options import RefineOptions  # noqa: E402

SHIPPED = RefineOptions(mode="auto", neighbours=16, tau=0.05, threshold=0.08, order=2,
                        gate="jet", gate_quantile=0.25)


def result(method: str, cloud: dict, normals: np.ndarray, seconds: float) -> MethodResult:
    idx = cloud["eval_idx"].numpy()
    angles = np.asarray(angle_errors_deg(normals[idx], cloud["normals"].numpy()[idx]), np.float64)
    return MethodResult(method=method, shape=cloud["name"], category=cloud["category"],
                        rmse=float(rmse_deg(angles)), pgp5=float(pgp(angles, 5.0)),
                        pgp10=float(pgp(angles, 10.0)), seconds=seconds,
                        timed_points=int(cloud["points"].shape[0]))


def refinements(before: str, cloud: dict, normals: np.ndarray,
                wide: dict[int, RefineOptions], wide_head) -> list[MethodResult]:
    """The shipped refinement of ``normals`` (N, 3), then with the wide fit at each of
    ``wide``'s neighbour counts (and with ``wide_head``'s weights when given), each scored
    and timed on its own."""
    runs = [("+auto jet h0.08", SHIPPED, None)]
    for k, options in wide.items():
        runs.append((f"+auto jet h0.08 wide{k}", options, None))
        if wide_head is not None:
            runs.append((f"+auto jet h0.08 wide{k} head", options, wide_head))
    rows = []
    # the refinement on the cloud's own coordinates (the head gets centred ones)
    for suffix, options, head in runs:
        t0 = time.perf_counter()
        refined, _ = refine_normals(cloud["tree"].data, normals, options, tree=cloud["tree"],
                                    wide_head=head)
        rows.append(result(before + suffix, cloud, refined, time.perf_counter() - t0))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dumps", type=Path, nargs="+", required=True)
    ap.add_argument("--head", type=Path, default=None)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--tau", type=float, default=0.05)
    ap.add_argument("--hidden", type=int, default=32)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--wide", type=int, nargs="+", default=[],
                    help="also the refinements with the wide fit over this many neighbours "
                         "(several: one row each)")
    ap.add_argument("--wide-head", type=Path, default=None, dest="wide_head",
                    help="with --wide: also the refinements with this wide fit head")
    ap.add_argument("--no-cloud-fit", action="store_true", dest="no_cloud_fit",
                    help="only the methods on the raw stitch (no cloud fit head)")
    ap.add_argument("--cloud-fit-only", action="store_true", dest="cloud_fit_only",
                    help="skip the refinements of the raw stitch")
    ap.add_argument("--init", default=None,
                    help="no --head: a checkpoint's patch fit head on the stitched features")
    args = ap.parse_args()

    if args.head is not None:
        config, state = read_cloud_fit(args.head)
        head = build_cloud_fit(config)
        head.load_state_dict(state)
    elif args.init is not None:
        config, state = head_from_checkpoint(args.init)
        head = build_cloud_fit(config)
        head.load_state_dict(state)
    else:
        head = build_cloud_fit({"k": args.k, "iterations": args.iterations, "tau": args.tau,
                                "hidden": args.hidden})
    head.eval()
    config_features = head.features
    if any(k < 1 for k in args.wide):
        raise SystemExit(f"eval_cloud_fit: --wide needs neighbour counts >= 1, got {args.wide}")
    wide = {k: replace(SHIPPED, wide_neighbours=k) for k in args.wide}
    wide_head = None
    if args.wide_head is not None:
        if not wide:
            raise SystemExit("eval_cloud_fit: --wide-head needs --wide K")
        config, state = read_wide_head(args.wide_head)
        wide_head = build_wide_head(config)
        wide_head.load_state_dict(state)
        wide_head.eval()
    results = []
    for path in sorted(p for d in args.dumps for p in d.glob("*.npz")):
        cloud = load_cloud(path, head.k, config_features)
        stitched = cloud["stitched"].numpy()
        first = len(results)  # this cloud's rows start here
        results.append(result("mean", cloud, stitched, 0.0))
        if not args.cloud_fit_only:
            results += refinements("mean", cloud, stitched, wide, wide_head)
        if args.no_cloud_fit:
            print(path.stem, " ".join(f"{r.method}={r.rmse:.2f}" for r in results[first:]),
                  flush=True)
            write_csvs(results, args.out)
            continue
        t0 = time.perf_counter()
        with torch.inference_mode():
            fitted = head.forward_graph(cloud["points"], cloud["feat"], cloud["stitched"],
                                        cloud["neighbours"])["normal"].numpy()
        results.append(result("cloud fit", cloud, fitted, time.perf_counter() - t0))
        results += refinements("cloud fit", cloud, fitted, wide, wide_head)
        shown = len(results) - first
        print(path.stem, " ".join(f"{r.method}={r.rmse:.2f}" for r in results[-shown:]), flush=True)
        write_csvs(results, args.out)


if __name__ == "__main__":
    main()
