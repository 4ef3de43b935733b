"""Two models on the same clouds: per-category RMSE side by side, from evaluate outputs.

    .venv/bin/python experiments/compare_models.py \\
        --a v1 experiments/results/inference_accuracy/all/per_shape.csv \\
        --b v2 RUN/shard0/per_shape.csv RUN/shard1/per_shape.csv \\
        --methods select "mean+auto t0.05 h0.15" [--baselines BASELINE_CSV] [--out FILE.md]

Reads ``per_shape.csv`` files written by ``normalstitch.evaluate`` (sharded runs may be
given together), keeps only the (shape, method) pairs that *both* models were scored on,
and prints one Markdown table per method: rows = the six categories + Average (the mean of
the categories, as in the paper), columns = the two models and their difference. Optional
baseline rows (PCA/Jet) come from any per_shape.csv holding them for the same shapes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from normalstitch.data import CATEGORIES, CATEGORY_LABELS
from normalstitch.evaluate import check_unique, read_per_shape


def _load(paths: list[str]) -> dict[tuple[str, str], float]:
    results = [r for p in paths for r in read_per_shape(Path(p))]
    check_unique(results)
    return {(r.method, r.shape): r for r in results}


def _category_means(rows) -> dict[str, float]:
    by_cat: dict[str, list[float]] = {}
    for r in rows:
        by_cat.setdefault(r.category, []).append(r.rmse)
    means = {c: sum(v) / len(v) for c, v in by_cat.items()}
    present = [c for c in CATEGORIES if c in means]
    means["average"] = sum(means[c] for c in present) / len(present)
    return means


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", nargs="+", required=True, metavar=("NAME", "CSV"))
    ap.add_argument("--b", nargs="+", required=True, metavar=("NAME", "CSV"))
    ap.add_argument("--methods", nargs="+", required=True)
    ap.add_argument("--baselines", nargs="*", default=[], metavar="CSV")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    (name_a, *csv_a), (name_b, *csv_b) = args.a, args.b
    a, b = _load(csv_a), _load(csv_b)
    base = _load(args.baselines) if args.baselines else {}
    lines = []
    for method in args.methods:
        shapes = sorted({s for (m, s) in a if m == method} & {s for (m, s) in b if m == method})
        if not shapes:
            raise SystemExit(f"compare_models: no shape scored with {method!r} by both models")
        ma = _category_means([a[(method, s)] for s in shapes])
        mb = _category_means([b[(method, s)] for s in shapes])
        baseline_names = sorted({m for (m, s) in base if s in shapes and m.startswith(("pca", "jet"))})
        bl = {m: _category_means([base[(m, s)] for s in shapes if (m, s) in base])
              for m in baseline_names}
        lines += [f"### `{method}` on {len(shapes)} clouds", "",
                  f"| category | {name_a} | {name_b} | {name_b} - {name_a} |"
                  + "".join(f" {m} |" for m in baseline_names),
                  "|---" * (4 + len(baseline_names)) + "|"]
        for cat in [c for c in CATEGORIES if c in ma] + ["average"]:
            label = "**Average**" if cat == "average" else CATEGORY_LABELS[cat]
            extra = "".join(f" {bl[m].get(cat, float('nan')):.2f} |" for m in baseline_names)
            lines.append(f"| {label} | {ma[cat]:.2f} | {mb[cat]:.2f} | {mb[cat] - ma[cat]:+.2f} |"
                         + extra)
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
