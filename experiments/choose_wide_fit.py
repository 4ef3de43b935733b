"""Choose the wide fit's settings on dumped stitches of training clouds (experiment).

    .venv/bin/python experiments/dump_stitched.py --split train --meshes angle-block armadillo \
        cycloidal fertility --ckpt v3 --out outputs/stitched/v3_train
    .venv/bin/python experiments/choose_wide_fit.py --dumps outputs/stitched/v3_train \
        --out outputs/choose_wide_fit

Scores, at each cloud's evaluation points, the shipped refinement (``mean+auto jet h0.08``)
and the same with the wide fit (docs/stitching.md, "The wide fit on noisy regions") at the
chosen settings and at one-at-a-time variations of each (``wide_neighbours``,
``wide_frame_neighbours``, ``wide_tau``, ``wide_threshold``). Every column is the library's
``refine_normals(..., at=eval_idx)``, which gives the whole-cloud refinement's rows there.
Writes ``per_shape.csv``/``results.csv`` in ``evaluate``'s format (``compare_models.py`` reads
them). Never run it on meshes/val: that split is for the measurement, not the choice.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_cloud_fit import SHIPPED  # noqa: E402

from normalstitch.evaluate import write_csvs  # noqa: E402
from normalstitch.metrics.angles import angle_errors_deg, pgp, rmse_deg  # noqa: E402
from normalstitch.stitching.evaluation import MethodResult  # noqa: E402
from normalstitch.stitching.refine import refine_normals  # noqa: E402

#: the chosen settings, and the values each is varied over (the others held)
CHOSEN = {"wide_neighbours": 256, "wide_frame_neighbours": 32, "wide_tau": 0.3,
          "wide_threshold": 0.25}
VARIED = {"wide_neighbours": (128, 192, 320, 450), "wide_frame_neighbours": (16, 64),
          "wide_tau": (0.2, 0.5), "wide_threshold": (0.2, 0.3)}
SHORT = {"wide_neighbours": "k", "wide_frame_neighbours": "frame", "wide_tau": "tau",
         "wide_threshold": "h"}


def settings() -> list[tuple[str, dict]]:
    """(method name, wide settings): the chosen ones first, then each variation."""
    out = [("wide (chosen)", dict(CHOSEN))]
    for key, values in VARIED.items():
        out += [(f"wide {SHORT[key]}={v}", {**CHOSEN, key: v}) for v in values]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dumps", type=Path, nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for path in sorted(p for d in args.dumps for p in d.glob("*.npz")):
        with np.load(path) as dump:
            points = dump["points"].astype(np.float64)
            stitched, truth = dump["stitched"], dump["normals"]
            at, category = dump["eval_idx"], str(dump["category"])
        tree = cKDTree(points)
        row = []
        for method, wide in [("mean+auto jet h0.08", None), *settings()]:
            options = SHIPPED if wide is None else replace(SHIPPED, **wide)
            t0 = time.perf_counter()
            refined, info = refine_normals(points, stitched, options, tree=tree, at=at)
            angles = np.asarray(angle_errors_deg(refined[at], truth[at]), np.float64)
            results.append(MethodResult(
                method=method, shape=path.stem, category=category, rmse=float(rmse_deg(angles)),
                pgp5=float(pgp(angles, 5.0)), pgp10=float(pgp(angles, 10.0)),
                seconds=time.perf_counter() - t0, timed_points=len(at)))
            row.append(f"{method}={results[-1].rmse:.2f}"
                       + (f" ({info['wide_fraction']:.2f})" if wide is not None else ""))
        print(path.stem, " ".join(row), flush=True)
        write_csvs(results, args.out)


if __name__ == "__main__":
    main()
