"""How often ``orient=mst`` gives the outward sign on meshes/val clouds, beside Open3D's
``orient_normals_consistent_tangent_plane`` on the same normals (a benchmark).

    .venv/bin/python benchmarks/orientation.py                     # 4 meshes, none + low, 100k
    .venv/bin/python benchmarks/orientation.py --inputs pca        # PCA-18 only (half the time)
    .venv/bin/python benchmarks/orientation.py --meshes cow homer --categories none --points 20000

Ground truth: the exact face normals of the sampled mesh (oriented by the face winding; a
closed mesh whose signed volume is negative is wound inside out, so its normals are flipped
first). Two inputs are oriented: the true normals with random signs (orientation alone) and
18-neighbour PCA normals (an estimate, as in use), each by
``geometry.orient.orient_normals(mode="mst")`` and, when open3d is importable
(``pip install 'normalstitch[open3d]'``), by Open3D with the same ``k``. Printed per cloud
and input, for each method: the share of points whose sign is outward (the whole cloud
flipped counts as wrong: MST turns every part outward, Open3D's propagation keeps the sign
of wherever it starts), the share consistent up to one global flip (``max(s, 1 - s)``:
the propagation alone), the seconds, and the call's peak memory above what the process held
before it (Linux's ``VmHWM``, reset before each call; n/a elsewhere).
"""

from __future__ import annotations

import argparse
import ctypes
import time

import numpy as np


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Sum of the tetrahedra (origin, face) volumes: < 0 for an inside-out closed mesh."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("nd,nd->n", a, np.cross(b, c)).sum() / 6.0)


def _release_freed_memory() -> None:
    """glibc keeps freed blocks resident and, after a free, serves the next large arrays
    from them, so a later call's peak would not show above the resident set before it:
    large blocks get their own mappings (returned on free) and the heap is trimmed."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    libc.mallopt(-3, 1 << 17)  # M_MMAP_THRESHOLD, fixed: no dynamic growth
    libc.malloc_trim(0)


def _reset_peak() -> float | None:
    """Resets this process's peak resident set (Linux ``/proc/self/clear_refs``) and returns
    the current one, MiB; None where that is not available."""
    _release_freed_memory()
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return _status_mb("VmRSS")
    except OSError:
        return None


def _status_mb(key: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    raise OSError(f"no {key} in /proc/self/status")


def measured(run, normals: np.ndarray, truth: np.ndarray) -> tuple[float, float, float, float]:
    """``run()`` -> oriented normals; (outward share, share up to one flip, seconds, peak MiB
    above the resident set before the call, NaN where it cannot be read)."""
    before = _reset_peak()
    t0 = time.perf_counter()
    oriented = run()
    secs = time.perf_counter() - t0
    peak = _status_mb("VmHWM") - before if before is not None else float("nan")
    share = float((np.einsum("nd,nd->n", np.asarray(oriented, dtype=np.float64), truth) > 0).mean())
    return share, max(share, 1.0 - share), secs, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=["cow", "homer", "screwdriver", "spot"])
    ap.add_argument("--categories", nargs="+", default=["none", "low"])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--neighbours", type=int, default=10)
    ap.add_argument("--inputs", nargs="+", choices=["random", "pca"], default=["random", "pca"],
                    help="which normals to orient: the true ones with random signs, PCA-18")
    args = ap.parse_args()

    from normalstitch.baselines import make_baselines
    from normalstitch.data.sources import MeshSource, normalize_mesh
    from normalstitch.geometry.orient import orient_normals
    from normalstitch.io import read_mesh

    source = MeshSource(split="val", names=args.meshes, num_points=args.points,
                        categories=args.categories, eval_points=args.points, seed=0)
    (pca,) = make_baselines(methods=("pca",), scales=("small",))
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    files = {p.stem: p for p in source.root.iterdir()}
    rng = np.random.default_rng(0)
    version = f"open3d {o3d.__version__}" if o3d is not None else "open3d not installed"
    print(f"{args.neighbours} neighbours, {args.points} points, {version}; per method: outward"
          " / consistent up to one flip / seconds / peak MiB")
    print("| cloud | normals | mst outward | mst consistent | mst s | mst MiB "
          "| open3d outward | open3d consistent | open3d s | open3d MiB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    results: dict[tuple[str, str], list] = {}
    for shape in source.shapes():
        vertices, faces = read_mesh(files[shape.base_name])
        truth = shape.normals.astype(np.float64)
        if signed_volume(normalize_mesh(vertices, faces), faces) < 0:
            truth = -truth
        signs = np.where(rng.random(len(truth)) < 0.5, -1.0, 1.0)[:, None]
        estimates = {}
        if "random" in args.inputs:
            estimates["true, random signs"] = (truth * signs).astype(np.float32)
        if "pca" in args.inputs:
            estimates["PCA-18"] = pca.predict(shape.points, np.arange(len(shape.points)))
        for name, normals in estimates.items():
            ours = measured(lambda p=shape.points, n=normals: orient_normals(
                p, n, {"mode": "mst", "neighbours": args.neighbours}), normals, truth)
            theirs = None
            if o3d is not None:
                cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
                    shape.points.astype(np.float64)))
                cloud.normals = o3d.utility.Vector3dVector(normals.astype(np.float64))

                def run_open3d(c=cloud):
                    c.orient_normals_consistent_tangent_plane(args.neighbours)
                    return np.asarray(c.normals)

                theirs = measured(run_open3d, normals, truth)
            results.setdefault((name, "mst"), []).append(ours)
            cells = [f"{100 * ours[0]:.1f} %", f"{100 * ours[1]:.1f} %", f"{ours[2]:.1f}",
                     f"{ours[3]:.0f}"]
            if theirs is not None:
                results.setdefault((name, "open3d"), []).append(theirs)
                cells += [f"{100 * theirs[0]:.1f} %", f"{100 * theirs[1]:.1f} %",
                          f"{theirs[2]:.1f}", f"{theirs[3]:.0f}"]
            else:
                cells += ["not installed"] * 4
            print(f"| {shape.base_name} {shape.category} | {name} | " + " | ".join(cells) + " |",
                  flush=True)
    for name in ("true, random signs", "PCA-18"):
        if (name, "mst") not in results:
            continue
        cells = []
        for method in ("mst", "open3d"):
            rows = results.get((name, method))
            if rows is None:
                cells += [""] * 4
                continue
            mean = np.mean(rows, axis=0)
            cells += [f"**{100 * mean[0]:.1f} %**", f"**{100 * mean[1]:.1f} %**",
                      f"{mean[2]:.1f}", f"{np.max([r[3] for r in rows]):.0f} (max)"]
        print(f"| **mean** | {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
