"""Open3D interop against the real package: an ``open3d.geometry.PointCloud`` through
``NormalEstimator.estimate`` (a copy with normals set, its points and other attributes
untouched, the numpy path's normals in Open3D's float64), and files passing between
Open3D's readers/writers and this package's (PLY and PCD, binary, ASCII and compressed).
Skipped where open3d is not installed (``pip install 'normalstitch[open3d]'``; its Linux
wheel needs the system's libusb-1.0, which ``scripts/setup.sh`` installs as root on
Debian/Ubuntu); ``test_inference.py`` keeps a stand-in for the adapter there."""

from __future__ import annotations

import numpy as np
import pytest

from normalstitch.data.synthetic import sphere
from normalstitch.inference import NormalEstimator, load_model
from normalstitch.inference.inputs import is_open3d_cloud
from normalstitch.io import read_point_cloud, write_point_cloud

o3d = pytest.importorskip(
    "open3d", reason="open3d is not installed: pip install 'normalstitch[open3d]' (its Linux "
    "wheel needs libusb-1.0: apt-get install libusb-1.0-0; scripts/setup.sh does both)")


@pytest.fixture(scope="module")
def estimator(tiny_ckpt) -> NormalEstimator:
    return NormalEstimator(load_model(tiny_ckpt), device="cpu")


@pytest.fixture(scope="module")
def ball() -> tuple[np.ndarray, np.ndarray]:
    """(400, 3) float64 points off float32's grid (Open3D keeps them exactly) and their
    exact outward normals."""
    points, normals = sphere(400, np.random.default_rng(0))
    return points.astype(np.float64) * (1.0 + 1e-9), normals.astype(np.float64)


def _cloud(points: np.ndarray, normals: np.ndarray | None = None):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


def test_a_real_open3d_cloud_comes_back_as_a_copy_with_the_numpy_paths_normals(estimator, ball):
    points, _ = ball
    cloud = _cloud(points)
    colours = np.random.default_rng(1).random(points.shape)
    cloud.colors = o3d.utility.Vector3dVector(colours)
    assert is_open3d_cloud(cloud) and not is_open3d_cloud(points)
    out, confidence = estimator.estimate(cloud, return_confidence=True)
    assert isinstance(out, o3d.geometry.PointCloud) and out is not cloud
    assert not cloud.has_normals()  # the input is left as it was
    assert out.has_normals()
    normals = np.asarray(out.normals)
    assert normals.dtype == np.float64 and normals.shape == points.shape
    np.testing.assert_array_equal(np.asarray(out.points), points)  # bit for bit
    np.testing.assert_array_equal(np.asarray(out.colors), colours)
    expected, expected_confidence = estimator.estimate(points, return_confidence=True)
    np.testing.assert_array_equal(normals, expected.astype(np.float64))
    np.testing.assert_array_equal(confidence, expected_confidence)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


def test_orientation_and_lists_of_open3d_clouds(estimator, ball):
    points, outward = ball
    oriented = np.asarray(estimator.estimate(_cloud(points), orient="mst").normals)
    np.testing.assert_array_equal(oriented, estimator.estimate(points, orient="mst"))
    assert (np.einsum("nd,nd->n", oriented, outward) > 0).mean() > 0.95  # a sphere: outward
    half = _cloud(points[:200])
    both = estimator.estimate([_cloud(points), half])
    assert [len(c.points) for c in both] == [400, 200]
    assert all(c.has_normals() for c in both)


def test_files_this_package_writes_read_in_open3d(tmp_path, ball):
    """PLY in both of Open3D's readers, float64 coordinates bit for bit; PCD where the
    coordinates are float32-exact (written ``F 4``, like the normals)."""
    points, normals = ball
    write_point_cloud(tmp_path / "cloud.ply", points, normals.astype(np.float32))
    legacy = o3d.io.read_point_cloud(str(tmp_path / "cloud.ply"))
    np.testing.assert_array_equal(np.asarray(legacy.points), points)
    np.testing.assert_array_equal(np.asarray(legacy.normals), normals.astype(np.float32))
    tensor = o3d.t.io.read_point_cloud(str(tmp_path / "cloud.ply"))
    np.testing.assert_array_equal(tensor.point.positions.numpy(), points)
    np.testing.assert_array_equal(tensor.point.normals.numpy(), normals.astype(np.float32))
    single = points.astype(np.float32).astype(np.float64)
    write_point_cloud(tmp_path / "cloud.pcd", single, normals.astype(np.float32))
    legacy = o3d.io.read_point_cloud(str(tmp_path / "cloud.pcd"))
    np.testing.assert_array_equal(np.asarray(legacy.points), single)
    np.testing.assert_array_equal(np.asarray(legacy.normals), normals.astype(np.float32))


@pytest.mark.xfail(reason="Open3D 0.20's legacy PCD reader returns F 8 (double) coordinates "
                   "as zeros, and its tensor reader misreads the F 4 normals beside them; "
                   "write .ply for Open3D when coordinates need float64", strict=False)
def test_a_float64_pcd_reads_in_open3d(tmp_path, ball):
    points, normals = ball
    write_point_cloud(tmp_path / "cloud.pcd", points, normals.astype(np.float32))
    cloud = o3d.io.read_point_cloud(str(tmp_path / "cloud.pcd"))
    np.testing.assert_array_equal(np.asarray(cloud.points), points)
    np.testing.assert_array_equal(np.asarray(cloud.normals), normals.astype(np.float32))


@pytest.mark.parametrize("suffix, options", [
    (".ply", {}), (".ply", {"write_ascii": True}),
    (".pcd", {}), (".pcd", {"write_ascii": True}), (".pcd", {"compressed": True}),
])
def test_files_open3d_writes_read_here_with_their_normals(tmp_path, ball, suffix, options):
    points, normals = ball
    path = tmp_path / f"cloud{suffix}"
    assert o3d.io.write_point_cloud(str(path), _cloud(points, normals), **options)
    cloud = read_point_cloud(path)
    assert cloud.normals is not None
    if options.get("write_ascii"):  # Open3D prints a fixed number of digits
        np.testing.assert_allclose(cloud.absolute_points(), points, rtol=0, atol=1e-6)
    else:  # binary: its PLY writer keeps float64, its PCD writer stores float32
        stored = points if suffix == ".ply" else points.astype(np.float32)
        np.testing.assert_array_equal(cloud.absolute_points(), stored)
    np.testing.assert_allclose(cloud.normals, normals, rtol=0, atol=1e-6)
