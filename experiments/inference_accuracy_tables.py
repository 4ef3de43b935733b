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
from normalstitch.evaluate import check_unique, read_per_shape, write_tables


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--label", default="meshes/val", help="what the clouds are, for titles")
    args = ap.parse_args()

    results = [r for run in args.runs for r in read_per_shape(run / "per_shape.csv")]
    check_unique(results)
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
    print(compact_table([r for r in results if split_name(r.shape)[0] in complete]))


COMPACT = ["select", "mean", "mean+plane", "mean+jet", "mean+auto t0.05 h0.15", "pca_small",
           "pca_medium", "jet_small", "jet_large"]


def compact_table(results) -> str:
    """The README's RMSE table: the main variants and baselines (default in bold)."""
    from normalstitch.data import CATEGORY_LABELS
    from normalstitch.evaluate import summarise

    summary = summarise(results)
    cols = [c for c in COMPACT if c in summary]
    names = {"select": "select (paper)", "mean+auto t0.05 h0.15": "**mean+auto (default)**"}
    lines = ["| | " + " | ".join(names.get(c, c) for c in cols) + " |",
             "|---|" + "---:|" * len(cols)]
    for cat in [*CATEGORIES, "average"]:
        label = "**Average**" if cat == "average" else CATEGORY_LABELS[cat]
        cells = []
        for c in cols:
            value = f"{summary[c][cat]['rmse']:.2f}"
            cells.append(f"**{value}**" if c == "mean+auto t0.05 h0.15" else value)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
