"""How often ``orient=mst`` gives the outward sign, on meshes/val clouds (a benchmark).

    .venv/bin/python benchmarks/orientation.py                     # 4 meshes, none + low, 100k
    .venv/bin/python benchmarks/orientation.py --meshes cow homer --categories none --points 20000

Ground truth: the exact face normals of the sampled mesh (oriented by the face winding; a
closed mesh whose signed volume is negative is wound inside out, so its normals are flipped
first). Two inputs are oriented with ``geometry.orient.orient_normals(mode="mst")``: the
true normals with random signs (orientation alone) and 18-neighbour PCA normals (an
estimate, as in use). Printed per cloud: the share of points whose sign is outward (either
the whole cloud flipped counts as wrong: MST seeds every part outward), and the seconds.
Open3D's ``orient_normals_consistent_tangent_plane`` runs on the same normals when open3d
is importable (it is not installed here: its wheel needs the system's libusb).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Sum of the tetrahedra (origin, face) volumes: < 0 for an inside-out closed mesh."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("nd,nd->n", a, np.cross(b, c)).sum() / 6.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=["cow", "homer", "screwdriver", "spot"])
    ap.add_argument("--categories", nargs="+", default=["none", "low"])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--neighbours", type=int, default=10)
    args = ap.parse_args()

    from normalstitch.baselines import make_baselines
    from normalstitch.data.sources import MeshSource, normalize_mesh
    from normalstitch.geometry.orient import orient_normals
    from normalstitch.io import read_mesh

    source = MeshSource(split="val", names=args.meshes, num_points=args.points,
                        categories=args.categories, eval_points=args.points, seed=0)
    (pca,) = make_baselines(methods=("pca",), scales=("small",))
    try:
        import open3d  # noqa: F401
        have_o3d = True
    except ImportError:
        have_o3d = False
    files = {p.stem: p for p in source.root.iterdir()}
    rng = np.random.default_rng(0)
    print(f"orient=mst, {args.neighbours} neighbours, {args.points} points "
          f"(share of outward signs; seconds)")
    print("| cloud | true normals, random signs | PCA-18 normals | open3d (PCA-18) |")
    print("|---|---|---|---|")
    rows = []
    for shape in source.shapes():
        vertices, faces = read_mesh(files[shape.base_name])
        truth = shape.normals.astype(np.float64)
        if signed_volume(normalize_mesh(vertices, faces), faces) < 0:
            truth = -truth
        signs = np.where(rng.random(len(truth)) < 0.5, -1.0, 1.0)[:, None]
        cells = []
        estimates = {"random": (truth * signs).astype(np.float32),
                     "pca": pca.predict(shape.points, np.arange(len(shape.points)))}
        for normals in estimates.values():
            t0 = time.perf_counter()
            oriented = orient_normals(shape.points, normals, {"mode": "mst",
                                                              "neighbours": args.neighbours})
            secs = time.perf_counter() - t0
            share = float((np.einsum("nd,nd->n", oriented, truth) > 0).mean())
            cells.append((share, secs))
        if have_o3d:
            import open3d as o3d

            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(shape.points))
            cloud.normals = o3d.utility.Vector3dVector(estimates["pca"].astype(np.float64))
            t0 = time.perf_counter()
            cloud.orient_normals_consistent_tangent_plane(args.neighbours)
            secs = time.perf_counter() - t0
            share = float((np.einsum("nd,nd->n", np.asarray(cloud.normals), truth) > 0).mean())
            o3d_cell = f"{100 * share:.1f} % ({secs:.1f} s)"
        else:
            o3d_cell = "not installed"
        rows.append(cells)
        print(f"| {shape.base_name} {shape.category} | {100 * cells[0][0]:.1f} % ({cells[0][1]:.1f} s)"
              f" | {100 * cells[1][0]:.1f} % ({cells[1][1]:.1f} s) | {o3d_cell} |")
    mean = np.mean([[c[0] for c in r] for r in rows], axis=0)
    print(f"| **mean** | {100 * mean[0]:.1f} % | {100 * mean[1]:.1f} % | |")


if __name__ == "__main__":
    main()
