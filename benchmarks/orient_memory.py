"""Time and peak memory of ``orient_normals(points, normals, "mst")`` on large clouds.

    .venv/bin/python benchmarks/orient_memory.py --sizes 1000000 10000000

Each size runs in a fresh subprocess so that its peak resident set size (``ru_maxrss``) is
its own. The cloud is a torus (``normalstitch.data.synthetic.torus``, exact normals with
random signs, plus Gaussian noise of 0.1 % of its diagonal on the points); printed per size:
the process's resident set before the call (Python, numpy, scipy and the cloud), its peak
during the call, the difference (what orientation itself costs), the seconds, and the share
of normals facing outward afterwards (a check that the run did its work). Run it with
``PYTHONPATH`` pointing at another checkout's ``src`` to measure that version of the code.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def _peak_mb() -> float:
    """This process's peak resident set so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_one(n: int, neighbours: int) -> dict:
    from normalstitch.data.synthetic import torus
    from normalstitch.geometry.orient import orient_normals

    rng = np.random.default_rng(0)
    points, outward = torus(n, rng)
    points = points + rng.normal(scale=1e-3 * np.ptp(points, axis=0).max(), size=points.shape)
    normals = (outward * np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]).astype(np.float32)
    del rng
    before = _peak_mb()
    t0 = time.perf_counter()
    oriented = orient_normals(points, normals, {"mode": "mst", "neighbours": neighbours})
    secs = time.perf_counter() - t0
    peak = _peak_mb()
    share = float((np.einsum("nd,nd->n", oriented.astype(np.float64), outward) > 0).mean())
    return {"n": n, "before_mb": before, "peak_mb": peak, "call_mb": peak - before,
            "seconds": secs, "outward": share}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000_000])
    ap.add_argument("--neighbours", type=int, default=10)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # the child's size
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(run_one(args.one, args.neighbours)))
        return
    print(f"orient=mst, {args.neighbours} neighbours, noisy torus with random signs")
    print("| points | RSS before (MiB) | peak RSS (MiB) | the call's share (MiB) | seconds "
          "| outward |")
    print("|---|---|---|---|---|---|")
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--one", str(n), "--neighbours", str(args.neighbours)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"| {n:,} | failed (exit {proc.returncode}): "
                  f"{proc.stderr.strip().splitlines()[-1:]} |")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        print(f"| {n:,} | {r['before_mb']:.0f} | {r['peak_mb']:.0f} | {r['call_mb']:.0f} "
              f"| {r['seconds']:.1f} | {100 * r['outward']:.2f} % |", flush=True)


if __name__ == "__main__":
    main()
