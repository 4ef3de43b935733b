"""Every file of the shared real data loads, with the counts its README gives.

Skipped, with the reason, where ``../shared/data`` (or ``$NORMALSTITCH_SHARED_DATA``) is
absent, as in a user's fresh clone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from normalstitch.io import (
    finite_mask,
    read_mesh,
    read_pcpnet_shape,
    read_point_cloud,
    read_shape_list,
    shared_data_dir,
)

DATA = shared_data_dir()
pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(
        DATA is None,
        reason="shared data not found: set NORMALSTITCH_SHARED_DATA or put it at ../shared/data",
    ),
]

# (file, points, has normals) from the table in shared/data/README.md
SCANS = [
    ("kitti_0000000000.xyz", 120_498, False),
    ("autzen_trim.laz", 110_000, False),
    ("simple.las", 1_065, False),
    ("room_scan1.pcd", 112_586, False),
    ("table_scene_mug_stereo_textured.pcd", 307_200, False),
    ("biwi_face.pcd", 100_000, False),
    ("cgal_cube.pwn", 50_000, True),
    ("cgal_oni.xyz", 1_435, True),
]
TRAIN_MESHES = [
    "3holes",
    "armadillo",
    "beetle",
    "bumpy-cube",
    "bunny",
    "camelhead",
    "cheburashka",
    "elephant",
    "fandisk",
    "fertility",
    # 19 CAD-like parts (sharp edges, flat faces, holes, fillets)
    "adis16480",
    "angle-block",
    "box",
    "busted",
    "capsule",
    "chair",
    "counter",
    "cycloidal",
    "featuretype",
    "fixed-top",
    "idler-riser",
    "octagonal-pocket",
    "plate-holes",
    "quadknot",
    "round",
    "suzanne",
    "target",
    "torus",
    "tray-bottom",
]
VAL_MESHES = [
    "beast",
    "cow",
    "decimated-knight",
    "decimated-max",
    "halftunnel",
    "homer",
    "lion",
    "nefertiti",
    "screwdriver",
    "spot",
    "truck",
]


def _mesh_files() -> list[Path]:
    if DATA is None:
        return []
    return sorted((DATA / "meshes").glob("*/*.*"))


@pytest.mark.parametrize(("name", "count", "has_normals"), SCANS)
def test_scans_load_with_readme_counts(name: str, count: int, has_normals: bool) -> None:
    cloud = read_point_cloud(DATA / "scans" / name)
    assert cloud.points.shape == (count, 3) and cloud.points.dtype == np.float32
    assert (cloud.normals is not None) == has_normals
    if has_normals:
        finite = finite_mask(cloud.normals)
        lengths = np.linalg.norm(cloud.normals[finite], axis=1)
        assert np.median(lengths) == pytest.approx(1.0, abs=1e-3)


def test_organised_pcd_keeps_nan_pixels() -> None:
    cloud = read_point_cloud(DATA / "scans" / "table_scene_mug_stereo_textured.pcd")
    finite = finite_mask(cloud.points)
    # 640x480 stereo frame: a real share of pixels has no depth, and they stay in place
    assert 0 < (~finite).sum() < len(cloud)
    assert np.abs(cloud.points[finite]).max() < 10  # metres, finite rows are real


def test_pwn_cube_normals_are_axis_aligned() -> None:
    cloud = read_point_cloud(DATA / "scans" / "cgal_cube.pwn")
    # a cube: every normal is (close to) a coordinate axis
    assert np.median(np.abs(cloud.normals).max(axis=1)) > 0.99


@pytest.mark.parametrize("name", ["autzen_trim.laz", "simple.las"])
def test_airborne_lidar_is_recentred_and_keeps_centimetres(name: str) -> None:
    import laspy

    path = DATA / "scans" / name
    cloud = read_point_cloud(path)
    assert np.abs(cloud.offset).max() > 1e5  # projected coordinates, hundreds of km
    assert np.abs(cloud.points).max() < 1e4
    las = laspy.read(str(path))
    truth = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    # float32 relative to the centre keeps well under the 1 cm grid of these files
    assert np.abs(cloud.absolute_points() - truth).max() < 2e-3
    np.testing.assert_allclose(cloud.absolute_points().min(axis=0), las.header.mins, atol=2e-3)


def test_all_meshes_present() -> None:
    stems = {p.parent.name + "/" + p.stem for p in _mesh_files()}
    assert stems == {f"train/{m}" for m in TRAIN_MESHES} | {f"val/{m}" for m in VAL_MESHES}


@pytest.mark.parametrize("path", _mesh_files(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_meshes_load(path: Path) -> None:
    vertices, faces = read_mesh(path)
    assert vertices.shape[1] == 3 and faces.shape[1] == 3 and len(faces) > 0
    assert faces.min() >= 0 and faces.max() < len(vertices)
    assert np.isfinite(vertices).all()
    # the point-cloud reader gives the same vertices in the same order
    cloud = read_point_cloud(path)
    np.testing.assert_allclose(cloud.absolute_points(), vertices, rtol=1e-6, atol=1e-6)
    # non-degenerate: the total triangle area is positive
    e1 = vertices[faces[:, 1]] - vertices[faces[:, 0]]
    e2 = vertices[faces[:, 2]] - vertices[faces[:, 0]]
    assert np.linalg.norm(np.cross(e1, e2), axis=1).sum() > 0


def test_pcpnet_armadillo() -> None:
    shape = read_pcpnet_shape(DATA / "pcpnet", "armadillo100k")
    assert len(shape) == 100_000
    assert shape.normals.shape == (100_000, 3)
    assert shape.curvatures.shape == (100_000, 2)
    assert shape.eval_idx.shape == (5_000,) and shape.eval_idx.dtype == np.int64
    assert len(np.unique(shape.eval_idx)) == 5_000
    np.testing.assert_allclose(np.linalg.norm(shape.normals, axis=1), 1.0, atol=1e-4)


def test_pcpnet_noisy_variant_has_points_only() -> None:
    shape = read_pcpnet_shape(DATA / "pcpnet", "armadillo100k_noise_white_1.00e-01")
    assert len(shape) == 100_000
    assert shape.normals is None and shape.eval_idx is None and shape.curvatures is None


def test_pcpnet_lists() -> None:
    lists = sorted((DATA / "pcpnet" / "lists").glob("*.txt"))
    assert len(lists) >= 8
    for path in lists:
        names = read_shape_list(path)
        assert names and all(n == n.strip() and " " not in n for n in names), path.name
    all_names = read_shape_list(DATA / "pcpnet" / "lists" / "testset_all.txt")
    no_noise = read_shape_list(DATA / "pcpnet" / "lists" / "testset_no_noise.txt")
    assert len(no_noise) == 19 and set(no_noise) <= set(all_names)
    high = read_shape_list(DATA / "pcpnet" / "lists" / "testset_high_noise.txt")
    assert all(n.endswith("_noise_white_1.00e-01") for n in high)
