"""Tables of the inference-accuracy runs on meshes/val (experiments/results/inference_accuracy/).

    .venv/bin/python experiments/inference_accuracy_tables.py RUN_DIR [RUN_DIR ...] --out DIR

Reads the ``per_shape.csv`` of finished ``normalstitch.evaluate ... variants=stitching`` runs
(sharded or split by category/mesh), and writes two table sets into ``--out``:

- ``complete/``: only meshes scored in all six categories (so "Average" is the benchmark's
  mean of six categories, over the same meshes for every method);
- ``all/``: every scored cloud (categories may cover different mesh sets; each category's
  value is the mean over the meshes scored in it).

Every method of a run is scored on identical clouds (one network pass per cloud, the
baselines on the same points), so the columns compare like with like.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from normalstitch.data import CATEGORIES
from normalstitch.data.protocol import split_name
from normalstitch.evaluate import read_per_shape, write_tables


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--label", default="meshes/val", help="what the clouds are, for titles")
    args = ap.parse_args()

    results = [r for run in args.runs for r in read_per_shape(run / "per_shape.csv")]
    seen = set()
    for r in results:
        if (r.method, r.shape) in seen:
            raise SystemExit(f"{r.method} on {r.shape} appears twice")
        seen.add((r.method, r.shape))
    cats_of = defaultdict(set)
    for r in results:
        cats_of[split_name(r.shape)[0]].add(r.category)
    complete = sorted(m for m, cats in cats_of.items() if cats >= set(CATEGORIES))
    partial = sorted(set(cats_of) - set(complete))
    write_tables([r for r in results if split_name(r.shape)[0] in complete],
                 args.out / "complete",
                 f"{args.label}, meshes scored in all six categories ({len(complete)}: "
                 f"{', '.join(complete)})")
    write_tables(results, args.out / "all",
                 f"{args.label}, every scored cloud ({len({r.shape for r in results})} clouds; "
                 f"complete: {', '.join(complete)}; None/Med/Gradient only: "
                 f"{', '.join(partial)})")
    print((args.out / "complete" / "results.md").read_text().split("### PGP5")[0])
    print((args.out / "all" / "results.md").read_text().split("### PGP5")[0])


if __name__ == "__main__":
    main()
