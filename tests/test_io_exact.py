"""Coordinates come back bit for bit through every reader x writer pair (issue 34, item 1),
and the LAS grid never quantises silently (item 4)."""

from __future__ import annotations

import numpy as np
import pytest

from normalstitch.io import PointCloudError, read_point_cloud, write_point_cloud
from normalstitch.io.las import las_grid

FORMATS = [".xyz", ".txt", ".ply", ".pcd", ".npy", ".npz", ".las", ".laz"]


def _sphere(n: int = 400, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).standard_normal((n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def _clouds() -> dict[str, np.ndarray]:
    """Three clouds float32 cannot hold: UTM (mm), mm resolution near 9e4, a 0.001 LAS grid."""
    utm = np.round(_sphere() * 20 + [637012.0, 5_105_000.0, 420.0], 3)
    near_9e4 = np.round(_sphere(seed=1) * 10 + [9e4, 9e4, 50], 3)
    ints = np.random.default_rng(2).integers(-50_000, 50_000, (400, 3))
    las_grid_cloud = ints * 0.001 + np.array([637000.0, 850000.0, 400.0])  # as laspy scales
    return {"utm": utm, "near_9e4": near_9e4, "las_0.001": las_grid_cloud}


LAS = (".las", ".laz")


def _same(a: np.ndarray, b: np.ndarray, via_las_grid: bool) -> bool:
    """Bit for bit; through a new LAS grid (``X * scale + offset`` rounds twice) the same
    decimal values to within 4 ulps."""
    if not via_las_grid:
        return np.array_equal(a, b)
    return bool(np.all(np.abs(a - b) <= 4 * np.spacing(np.abs(b))))


@pytest.mark.parametrize("name", ["utm", "near_9e4", "las_0.001"])
@pytest.mark.parametrize("first", FORMATS)
def test_every_reader_writer_pair_keeps_coordinates_bit_for_bit(tmp_path, name, first):
    exact = _clouds()[name]
    normals = _sphere(len(exact)).astype(np.float32)
    src = tmp_path / f"src{first}"
    write_point_cloud(src, exact.astype(np.float32), normals, source=exact)
    cloud = read_point_cloud(src)
    read = cloud.absolute_points()
    assert _same(read, exact, first in LAS), f"{first} moved points when written"
    for second in FORMATS:
        dst = tmp_path / f"dst{second}"
        # what predict does: float32 points for the network, the cloud as read for output
        write_point_cloud(dst, cloud.points, normals, offset=cloud.offset, like=cloud)
        back = read_point_cloud(dst).absolute_points()
        # LAS -> LAS writes the file's own integers back: bit for bit as well
        via_grid = second in LAS and first not in LAS
        assert _same(back, read, via_grid), \
            f"{first} -> {second}: moved {np.abs(back - read).max()}"


def test_a_double_ply_keeps_coordinates_float32_cannot_hold(tmp_path):
    exact = _sphere() * 1.2345678901234 + 0.1  # no decimal grid, no float32 value
    write_point_cloud(tmp_path / "a.ply", exact.astype(np.float32), source=exact)
    cloud = read_point_cloud(tmp_path / "a.ply")
    for suffix in [".npz", ".xyz", ".pcd", ".npy", ".ply"]:
        write_point_cloud(tmp_path / f"b{suffix}", cloud.points, like=cloud)
        assert np.array_equal(read_point_cloud(tmp_path / f"b{suffix}").absolute_points(), exact)
    # LAS cannot hold arbitrary doubles: its finest int32 grid, ~1e-9 of the extent here
    write_point_cloud(tmp_path / "b.las", cloud.points, like=cloud)
    moved = np.abs(read_point_cloud(tmp_path / "b.las").absolute_points() - exact).max()
    assert moved < 1e-8


def test_the_shared_simple_las_keeps_its_coordinates_in_ply_and_pcd(tmp_path):
    from normalstitch.io import shared_data_dir

    root = shared_data_dir()
    if root is None or not (root / "scans" / "simple.las").is_file():
        pytest.skip("shared data scans/simple.las not available")
    cloud = read_point_cloud(root / "scans" / "simple.las")
    for suffix in [".ply", ".pcd", ".xyz", ".npz"]:
        write_point_cloud(tmp_path / f"s{suffix}", cloud.points, like=cloud)
        assert np.array_equal(read_point_cloud(tmp_path / f"s{suffix}").absolute_points(),
                              cloud.absolute_points()), suffix


def test_plain_float32_clouds_stay_float32(tmp_path):
    pts = _sphere().astype(np.float32)
    write_point_cloud(tmp_path / "a.npy", pts)
    assert np.load(tmp_path / "a.npy").dtype == np.float32


def test_an_outlier_cannot_collapse_a_las_grid(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, (3000, 3)) + rng.uniform(0, 1e-7, (3000, 3))  # no decimal grid
    pts[0] = 1e10
    with pytest.raises(PointCloudError, match="would merge points"):
        write_point_cloud(tmp_path / "o.las", pts.astype(np.float32), source=pts)
    assert not (tmp_path / "o.las").exists()
    # without the outlier the finest grid keeps every point apart
    scales, _ = las_grid(pts[1:])
    assert (scales < 1e-8).all()


def test_decimal_clouds_get_their_exact_grid():
    pts = np.round(_sphere() * 10 + 100, 2)
    scales, offsets = las_grid(pts)
    np.testing.assert_array_equal(scales, 0.01)
