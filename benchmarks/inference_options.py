"""Accuracy and speed of the approximate inference options, against the plain path.

    .venv/bin/python benchmarks/inference_options.py --ckpt outputs/default_model/checkpoints/last.ckpt
    .venv/bin/python benchmarks/inference_options.py --ckpt CKPT --options plain qst64 bf16+qst64

Options: ``plain`` (float32, the QST sees all K points), ``saved`` (the checkpoint's own
inference settings), ``qstN`` (the QST on an evenly strided N-point subsample of each
patch), ``bf16`` (bfloat16 autocast), ``rN`` (overlap N) and combinations such as
``bf16+qst64``. Every option runs on the same clouds with the same patch sets, shape by
shape and interleaved (so machine load hits them alike), and is scored like the benchmark:
RMSE per shape on its evaluation subset, mean per category, average of the six categories.

The clouds are the held-out analytic validation shapes (never meshes/val, which is only
for reporting): by default the six ``val_shapes`` of conf/evaluate.yaml in all six
categories, at ``--points`` points each (seed 1042, as validation during training). An
option is acceptable when its average RMSE is within ``--budget`` degrees (0.2) of plain.
Prints a table and writes benchmarks/results/inference_options.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
VAL_SHAPES = ["ellipsoid", "capsule", "box_union", "octahedron", "star_smooth", "paraboloid"]


def parse_option(name: str) -> dict:
    """``"bf16+qst64"`` -> ``{"precision": "bf16", "qst_points": 64}``.

    ``plain`` is float32 with the QST on all K points whatever the checkpoint saved;
    ``saved`` starts from the checkpoint's own inference block instead (its precision, QST
    subsample and overlap: what a user of that checkpoint gets). ``rN`` sets the overlap
    (``r6``, ``r4.5``). Stitching parts: ``select`` / ``mean`` set the strategy,
    ``norefine`` / ``plane`` / ``jet`` / ``auto`` the guided refinement (unset: the
    checkpoint's); ``wideN`` sets its ``wide_neighbours`` (``wide0``: off, ``wide256``: the
    wide fit on noisy regions over 256); ``head`` / ``nohead`` run or skip a fit head
    (unset: the checkpoint's); ``nowidehead`` runs the wide fit with its hand-set weights
    instead of a checkpoint's wide fit head.
    """
    parts = name.split("+")
    out: dict = {} if "saved" in parts else {"precision": "32", "qst_points": 0}
    wide = None
    for part in parts:
        if part in ("plain", "saved"):
            continue
        if part == "bf16":
            out["precision"] = "bf16"
        elif m := re.fullmatch(r"qst(\d+)", part):
            out["qst_points"] = int(m.group(1))
        elif m := re.fullmatch(r"r(\d+(?:\.\d+)?)", part):
            out["overlap"] = float(m.group(1))
        elif part in ("select", "mean"):
            out["strategy"] = part
        elif part in ("norefine", "plane", "jet", "auto"):
            out["refine"] = "none" if part == "norefine" else part
        elif m := re.fullmatch(r"wide(\d+)", part):
            wide = int(m.group(1))
        elif part in ("head", "nohead"):
            out["fit_head"] = part == "head"
        elif part == "nowidehead":
            out["wide_head"] = False
        else:
            raise SystemExit(f"unknown option part {part!r} in {name!r} (plain, saved, bf16, "
                             "qstN, rN, select, mean, norefine, plane, jet, auto, wideN, head, "
                             "nohead, nowidehead)")
    if wide is not None:  # a mapping changes only the fields it names of the checkpoint's block
        mode = out.get("refine")
        out["refine"] = {"wide_neighbours": wide, **({"mode": mode} if mode else {})}
    return out


def main() -> None:
    """Run the comparison from the command line."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--options", nargs="+", default=["plain", "qst64", "qst128", "bf16",
                                                     "bf16+qst64"])
    ap.add_argument("--shapes", nargs="+", default=VAL_SHAPES)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1042)
    ap.add_argument("--budget", type=float, default=0.2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" /
                                         "inference_options.json"))
    a = ap.parse_args()
    if "plain" not in a.options:
        a.options = ["plain", *a.options]

    from normalstitch.data import SyntheticSource
    from normalstitch.evaluate import score, summarise
    from normalstitch.inference import NormalEstimator, load_model

    model = load_model(a.ckpt)
    shapes = SyntheticSource(a.shapes, num_points=a.points, eval_points=5000,
                             seed=a.seed).shapes()
    estimators = {o: NormalEstimator(model, device="cpu", **parse_option(o)) for o in a.options}
    results, seconds = [], dict.fromkeys(a.options, 0.0)
    for shape in shapes:
        for option, est in estimators.items():
            t0 = time.perf_counter()
            normals, _ = est.predict(shape.points)
            dt = time.perf_counter() - t0
            seconds[option] += dt
            results.append(score(option, shape, normals[shape.eval_idx], dt, len(shape.points)))
        print(f"  {shape.name}: " + ", ".join(
            f"{r.method} {r.rmse:.2f}" for r in results[-len(a.options):]), flush=True)

    table = summarise(results)
    total_points = sum(len(s.points) for s in shapes)
    base_avg, base_s = table["plain"]["average"]["rmse"], seconds["plain"]
    rows = []
    print(f"\n{len(shapes)} clouds x {a.points} points, K={estimators['plain'].patch_size}, "
          f"r={estimators['plain'].overlap:g}, {torch.get_num_threads()} threads")
    print(f"| option | avg RMSE | vs plain | ms/point | speed-up | within {a.budget} deg |")
    print("|---|---:|---:|---:|---:|:---:|")
    for option in a.options:
        avg = table[option]["average"]["rmse"]
        row = {"option": option, **parse_option(option), "rmse_avg": avg,
               "delta_deg": avg - base_avg, "ms_per_point": 1e3 * seconds[option] / total_points,
               "speedup": base_s / seconds[option],
               "categories": {c: v["rmse"] for c, v in table[option].items()}}
        row["within_budget"] = bool(abs(row["delta_deg"]) <= a.budget)
        rows.append(row)
        print(f"| {option} | {avg:.3f} | {row['delta_deg']:+.3f} | {row['ms_per_point']:.3f} | "
              f"{row['speedup']:.2f}x | {'yes' if row['within_budget'] else 'no'} |")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "ckpt": a.ckpt, "points": a.points, "shapes": a.shapes, "seed": a.seed,
        "machine": {"cpu": platform.processor() or platform.machine(),
                    "threads": torch.get_num_threads()},
        "rows": rows,
    }, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
