"""Two checkpoints on the same sampled monitor: the paired difference and its bootstrap error.

    .venv/bin/python experiments/compare_monitor.py A.json B.json [--boot 2000]

A and B are ``experiments/monitor_score.py --json`` files of the same preset and overrides
(the same clouds and scored points; checked). The score is the benchmark's: per cloud the
RMSE of its scored points' angle errors, averaged per category, then over the categories.
The error bar resamples each cloud's scored points (the same draw for A and B, so what the
two share cancels): with a monitor of 64 points per cloud (``data.val_scored_points``) the
per-cloud RMSEs are noisy, but the difference of two checkpoints on the same points much
less so. Prints A, B, B - A with its standard error, per category and on average.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def load(path: Path) -> dict:
    """A monitor_score JSON: ``{shape: (category, eval_idx (E,), angles (E,))}``."""
    data = json.loads(Path(path).read_text())
    if "points" not in data:
        raise ValueError(f"{path}: no per-point angles; rerun monitor_score.py with --json")
    from normalstitch.data.protocol import category_from_name

    # shape names carry the category as PCPNet's do (``_noise_white_1.00e-02``, ...)
    return {name: (category_from_name(name), np.asarray(pts["eval_idx"]),
                   np.asarray(pts["angles"], float))
            for name, pts in data["points"].items()}


def paired_difference(a: dict, b: dict, boot: int = 2000, seed: int = 0) -> dict:
    """Per category and ``"average"``: ``(score A, score B, B - A, bootstrap SE of B - A)``.

    Args:
        a, b: :func:`load` results over the same shapes and scored points.
        boot: bootstrap resamples of each cloud's points.
        seed: the resampling seed.

    Raises:
        ValueError: if the shapes or their scored points differ.
    """
    if set(a) != set(b):
        raise ValueError(f"the monitors score different shapes: {sorted(set(a) ^ set(b))}")
    rng = np.random.default_rng(seed)
    per_cat: dict[str, list[np.ndarray]] = defaultdict(list)  # (2, boot + 1) per cloud
    for name in sorted(a):
        cat, idx_a, ang_a = a[name]
        _, idx_b, ang_b = b[name]
        if not np.array_equal(idx_a, idx_b):
            raise ValueError(f"{name}: the monitors scored different points")
        n = len(ang_a)
        draws = np.vstack([np.arange(n), rng.integers(0, n, size=(boot, n))])  # row 0: as is
        sq = np.stack([ang_a, ang_b])[:, draws] ** 2                            # (2, boot+1, n)
        per_cat[cat].append(np.sqrt(sq.mean(axis=2)))
    table = {cat: np.mean(v, axis=0) for cat, v in per_cat.items()}         # (2, boot + 1)
    table["average"] = np.mean([table[c] for c in per_cat], axis=0)
    out = {}
    for cat, v in table.items():
        diff = v[1] - v[0]
        out[cat] = (float(v[0, 0]), float(v[1, 0]), float(diff[0]), float(diff[1:].std()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--boot", type=int, default=2000)
    args = ap.parse_args()
    result = paired_difference(load(args.a), load(args.b), args.boot)
    print(f"{'category':<10s} {'A':>8s} {'B':>8s} {'B - A':>8s} {'+-':>6s}")
    for cat, (sa, sb, d, se) in result.items():
        print(f"{cat:<10s} {sa:8.3f} {sb:8.3f} {d:+8.3f} {se:6.3f}")


if __name__ == "__main__":
    main()
