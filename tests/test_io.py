"""Tests of normalstitch.io on small files written here (no shared data needed)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from plyfile import PlyData, PlyElement

from normalstitch.io import (
    SUPPORTED_READ_SUFFIXES,
    SUPPORTED_WRITE_SUFFIXES,
    PointCloud,
    PointCloudError,
    drop_non_finite,
    finite_mask,
    read_mesh,
    read_pcpnet_shape,
    read_point_cloud,
    read_shape_list,
    shared_data_dir,
    to_float32_points,
    triangulate_polygons,
    write_pcpnet_normals,
    write_point_cloud,
)
from normalstitch.io.cloud import finite_mask_naive
from normalstitch.io.mesh import triangulate_polygons_naive
from normalstitch.io.text import read_text_matrix, read_text_matrix_naive


def sphere(n: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere points; their normals are the points themselves."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p.astype(np.float32), p.astype(np.float32).copy()


def no_temp_files(folder: Path) -> bool:
    return not [f for f in os.listdir(folder) if f.startswith(".")]


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("suffix", SUPPORTED_WRITE_SUFFIXES)
@pytest.mark.parametrize("with_normals", [False, True])
def test_write_read_round_trip(tmp_path: Path, suffix: str, with_normals: bool) -> None:
    points, normals = sphere()
    path = tmp_path / f"cloud{suffix}"
    write_point_cloud(path, points, normals if with_normals else None)
    cloud = read_point_cloud(path)
    assert cloud.points.dtype == np.float32 and cloud.points.shape == points.shape
    # text keeps 6 decimals, LAS a 1e-6 grid; binary formats are exact float32
    atol = 2e-6 if suffix in (".xyz", ".txt", ".las", ".laz") else 0.0
    np.testing.assert_allclose(cloud.absolute_points(), points, atol=atol, rtol=0)
    if with_normals:
        assert cloud.normals is not None
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-6 if atol else 0.0)
        # sphere: the normal is the point itself, so this still holds after the round trip
        cos = np.abs(np.sum(cloud.normals * cloud.absolute_points(), axis=1))
        assert cos.min() > 1 - 1e-5
    else:
        assert cloud.normals is None
    assert cloud.path == str(path)
    assert no_temp_files(tmp_path)


def test_every_write_suffix_is_readable() -> None:
    assert set(SUPPORTED_WRITE_SUFFIXES) <= set(SUPPORTED_READ_SUFFIXES)


@pytest.mark.parametrize("suffix", [".xyz", ".txt", ".pwn", ".xyzn"])
def test_text_suffixes_read_3_and_6_columns(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"plane{suffix}"
    path.write_text("# plane z=0\n0 0 0 0 0 1\n\n1 0 0 0 0 1\r\n0 1 0 0 0 1\n")
    cloud = read_point_cloud(path)
    np.testing.assert_array_equal(cloud.points[:, 2], 0)
    np.testing.assert_array_equal(cloud.normals, np.tile([0, 0, 1], (3, 1)))
    path.write_text("0 0 0\n1 0 0\n")
    assert read_point_cloud(path).normals is None


def test_suffix_dispatch_is_case_insensitive(tmp_path: Path) -> None:
    points, _ = sphere(10)
    write_point_cloud(tmp_path / "a.PLY", points)
    np.testing.assert_array_equal(read_point_cloud(tmp_path / "a.PLY").points, points)


def test_ascii_ply_with_extra_properties(tmp_path: Path) -> None:
    v = np.array(
        [(0, 0, 1, 0, 0, 1, 7), (1, 0, 1, 0, 0, 1, 8)],
        dtype=[
            ("x", "f8"),
            ("y", "f8"),
            ("z", "f8"),
            ("nx", "f4"),
            ("ny", "f4"),
            ("nz", "f4"),
            ("red", "u1"),
        ],
    )
    path = tmp_path / "a.ply"
    PlyData([PlyElement.describe(v, "vertex")], text=True).write(str(path))
    cloud = read_point_cloud(path)
    np.testing.assert_array_equal(cloud.points, [[0, 0, 1], [1, 0, 1]])
    np.testing.assert_array_equal(cloud.normals, [[0, 0, 1], [0, 0, 1]])


def test_ascii_pcd_with_nan_rows_and_normals(tmp_path: Path) -> None:
    path = tmp_path / "organised.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\n"
        "TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nWIDTH 2\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\n"
        "POINTS 4\nDATA ascii\n0 0 0 0 0 1\nnan nan nan nan nan nan\n1 0 0 0 0 1\n"
        "0 1 0 0 0 1\n"
    )
    cloud = read_point_cloud(path)
    assert len(cloud) == 4  # NaN rows are kept, in place
    np.testing.assert_array_equal(finite_mask(cloud.points), [True, False, True, True])
    cleaned, kept = drop_non_finite(cloud)
    assert len(cleaned) == 3 and kept.tolist() == [True, False, True, True]
    np.testing.assert_array_equal(cleaned.normals, np.tile([0, 0, 1], (3, 1)))


def test_off_and_obj_point_clouds_give_vertices_in_order(tmp_path: Path) -> None:
    verts = np.array([[3, 0, 0], [0, 2, 0], [0, 0, 1], [1, 1, 1]], dtype=np.float64)
    off = tmp_path / "a.off"
    off.write_text("OFF\n4 1 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in verts) + "3 0 1 2\n")
    obj = tmp_path / "a.obj"
    obj.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in verts) + "f 1 2 3\n")
    for path in (off, obj):
        np.testing.assert_array_equal(read_point_cloud(path).points, verts)


def test_npz_with_offset_round_trip(tmp_path: Path) -> None:
    points, normals = sphere(20)
    offset = np.array([637000.25, 850000.5, 400.125])
    write_point_cloud(tmp_path / "a.npz", points, normals, offset=offset)
    cloud = read_point_cloud(tmp_path / "a.npz")
    # the absolute coordinates written (float64: float32 cannot hold them) come back exactly
    np.testing.assert_array_equal(cloud.absolute_points(), points.astype(np.float64) + offset)
    np.testing.assert_allclose(cloud.points.astype(np.float64) + cloud.offset,
                               points.astype(np.float64) + offset, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- precision and offsets


def test_large_coordinates_are_recentred_in_float64(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    # airborne-like: 637 km east, centimetre detail
    absolute = np.round(np.array([637000.0, 850000.0, 400.0]) + rng.uniform(0, 50, (100, 3)), 2)
    path = tmp_path / "aerial.xyz"
    np.savetxt(path, absolute, fmt="%.2f")
    cloud = read_point_cloud(path)
    assert np.abs(cloud.offset).max() > 1e5
    assert np.abs(cloud.points).max() < 30  # centred on the bounding box
    np.testing.assert_allclose(cloud.absolute_points(), absolute, atol=1e-5, rtol=0)
    # a plain float32 cast would have lost the centimetres
    assert np.abs(absolute.astype(np.float32) - absolute).max() > 1e-3


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_keeps_centimetres_and_is_always_recentred(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(2)
    absolute = np.round(np.array([637000.0, 850000.0, 400.0]) + rng.uniform(0, 50, (64, 3)), 2)
    points, offset = to_float32_points(absolute)
    write_point_cloud(tmp_path / f"a{suffix}", points, offset=offset)
    back = read_point_cloud(tmp_path / f"a{suffix}")
    np.testing.assert_allclose(back.absolute_points(), absolute, atol=1e-4, rtol=0)
    # small clouds are recentred too (LAS always is)
    write_point_cloud(tmp_path / f"b{suffix}", np.full((2, 3), 5.0, dtype=np.float32))
    np.testing.assert_allclose(read_point_cloud(tmp_path / f"b{suffix}").offset, 5.0)


def test_small_coordinates_keep_zero_offset(tmp_path: Path) -> None:
    points, _ = sphere(10)
    write_point_cloud(tmp_path / "a.xyz", points * 1000)
    np.testing.assert_array_equal(read_point_cloud(tmp_path / "a.xyz").offset, 0)


def test_to_float32_points_ignores_nan_rows_for_the_centre() -> None:
    pts = np.array([[637000.0, 0, 0], [np.nan, np.nan, np.nan], [637002.0, 2, 2]])
    out, offset = to_float32_points(pts)
    np.testing.assert_allclose(offset, [637001.0, 1, 1])
    assert np.isnan(out[1]).all()
    np.testing.assert_allclose(out[[0, 2]], [[-1, -1, -1], [1, 1, 1]])


# ---------------------------------------------------------------- non-finite rows


def test_finite_mask_matches_naive() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(300, 3))
    pts[rng.integers(0, 300, 40), rng.integers(0, 3, 40)] = np.nan
    pts[rng.integers(0, 300, 10), rng.integers(0, 3, 10)] = np.inf
    np.testing.assert_array_equal(finite_mask(pts), finite_mask_naive(pts))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        finite_mask(np.zeros((4, 2)))


def test_readers_keep_nan_rows_and_drop_non_finite_remaps_eval_idx(tmp_path: Path) -> None:
    path = tmp_path / "a.xyz"
    path.write_text("0 0 0\nnan 0 0\n1 0 0\ninf 1 1\n2 0 0\n")
    cloud = read_point_cloud(path)
    assert len(cloud) == 5
    cloud.eval_idx = np.array([0, 1, 4], dtype=np.int64)
    cleaned, kept = drop_non_finite(cloud)
    assert kept.tolist() == [True, False, True, False, True]
    np.testing.assert_array_equal(cleaned.points[:, 0], [0, 1, 2])
    # old 0 -> new 0, old 1 dropped, old 4 -> new 2
    np.testing.assert_array_equal(cleaned.eval_idx, [0, 2])


# ---------------------------------------------------------------- meshes


def test_read_mesh_triangulates_polygons_and_keeps_vertex_order(tmp_path: Path) -> None:
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0], [2, 2, 2]], float)
    off = tmp_path / "quad.off"
    # duplicate vertex 4 == vertex 0 must not be merged (process=False)
    off.write_text(
        "OFF\n6 2 0\n"
        + "".join(" ".join(map(str, v)) + "\n" for v in verts)
        + "4 0 1 2 3\n3 1 5 2\n"
    )
    obj = tmp_path / "quad.obj"
    obj.write_text(
        "".join("v " + " ".join(map(str, v)) + "\n" for v in verts) + "f 1 2 3 4\nf 2 6 3\n"
    )
    ply = tmp_path / "quad.ply"
    v = np.array([tuple(r) for r in verts], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    f = np.empty(2, dtype=[("vertex_indices", "O")])
    f["vertex_indices"] = [np.array([0, 1, 2, 3], np.int32), np.array([1, 5, 2], np.int32)]
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")]).write(str(ply))
    expected = {(0, 1, 2), (0, 2, 3), (1, 5, 2)}
    for path in (off, obj, ply):
        vertices, faces = read_mesh(path)
        assert vertices.dtype == np.float64 and faces.dtype == np.int64
        np.testing.assert_array_equal(vertices, verts)
        # same oriented triangles; trimesh may reorder faces and rotate a triangle's corners
        assert {_canonical(t) for t in faces} == expected, path.suffix
    # plane z=0 triangles: normals (0, 0, +-1)
    vertices, faces = read_mesh(off)
    quad = faces[:2] if set(faces[2]) == {1, 5, 2} else faces[-2:]
    n = np.cross(
        vertices[quad[:, 1]] - vertices[quad[:, 0]], vertices[quad[:, 2]] - vertices[quad[:, 0]]
    )
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0)


def _canonical(tri: np.ndarray) -> tuple[int, ...]:
    """Rotates a triangle so its smallest index comes first (keeps its orientation)."""
    k = int(np.argmin(tri))
    return tuple(int(i) for i in np.roll(tri, -k))


def test_read_mesh_without_faces_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "points.off"
    path.write_text("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(PointCloudError, match="no faces"):
        read_mesh(path)
    assert len(read_point_cloud(path)) == 3  # still fine as a point cloud
    points, _ = sphere(5)
    write_point_cloud(tmp_path / "p.ply", points)
    with pytest.raises(PointCloudError, match="no faces"):
        read_mesh(tmp_path / "p.ply")
    with pytest.raises(PointCloudError, match="unsupported mesh suffix"):
        read_mesh(tmp_path / "a.stl")


def test_read_mesh_face_index_out_of_range(tmp_path: Path) -> None:
    path = tmp_path / "bad.ply"
    v = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    f = np.empty(1, dtype=[("vertex_indices", "O")])
    f["vertex_indices"] = [np.array([0, 1, 7], np.int32)]
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")]).write(str(path))
    with pytest.raises(PointCloudError, match="face indices"):
        read_mesh(path)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(3, 7), min_size=1, max_size=20), st.integers(0, 2**31 - 1))
def test_triangulate_polygons_matches_naive(lengths: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    polys = [list(rng.integers(0, 100, n)) for n in lengths]
    flat = np.concatenate([np.asarray(p) for p in polys])
    fast = triangulate_polygons(flat, np.asarray(lengths))
    np.testing.assert_array_equal(fast, triangulate_polygons_naive(polys))
    assert fast.shape == (sum(lengths) - 2 * len(lengths), 3)


def test_triangulate_polygons_rejects_degenerate_faces() -> None:
    with pytest.raises(ValueError, match="polygon 1 has 2 vertices"):
        triangulate_polygons(np.arange(5), np.array([3, 2]))


# ---------------------------------------------------------------- PCPNet layout


def write_pcpnet(root: Path, name: str, n: int = 50, pidx: np.ndarray | None = None) -> None:
    points, normals = sphere(n)
    write_point_cloud(root / f"{name}.xyz", points)
    write_pcpnet_normals(root / f"{name}.normals", normals)
    np.savetxt(root / f"{name}.curv", np.ones((n, 2)), fmt="%.6f")
    np.savetxt(root / f"{name}.pidx", np.arange(0, n, 5) if pidx is None else pidx, fmt="%d")


def test_read_pcpnet_shape(tmp_path: Path) -> None:
    write_pcpnet(tmp_path, "sphere100k")
    shape = read_pcpnet_shape(tmp_path, "sphere100k")
    assert len(shape) == 50 and shape.eval_idx.dtype == np.int64
    np.testing.assert_array_equal(shape.eval_idx, np.arange(0, 50, 5))
    assert shape.curvatures.shape == (50, 2)
    # unit sphere: the normal equals the point (to print precision)
    np.testing.assert_allclose(shape.normals, shape.points, atol=2e-6)
    # side files are optional
    (tmp_path / "sphere100k.curv").unlink()
    (tmp_path / "sphere100k.pidx").unlink()
    shape = read_pcpnet_shape(tmp_path, "sphere100k")
    assert shape.curvatures is None and shape.eval_idx is None and shape.normals is not None


def test_read_point_cloud_does_not_load_pcpnet_side_files(tmp_path: Path) -> None:
    write_pcpnet(tmp_path, "s")
    cloud = read_point_cloud(tmp_path / "s.xyz")
    assert cloud.normals is None and cloud.eval_idx is None and cloud.curvatures is None


def test_pcpnet_count_mismatch_names_both_counts(tmp_path: Path) -> None:
    write_pcpnet(tmp_path, "s", n=50)
    write_pcpnet_normals(tmp_path / "s.normals", sphere(49)[1])
    with pytest.raises(PointCloudError, match=r"49 rows.*50 points"):
        read_pcpnet_shape(tmp_path, "s")


def test_pcpnet_pidx_out_of_range(tmp_path: Path) -> None:
    write_pcpnet(tmp_path, "s", n=50, pidx=np.array([0, 10, 50]))
    with pytest.raises(PointCloudError, match=r"s\.pidx.*\[0, 50\].*50 points"):
        read_pcpnet_shape(tmp_path, "s")
    write_pcpnet(tmp_path, "t", n=50, pidx=np.array([-1, 3]))
    with pytest.raises(PointCloudError, match="indices span"):
        read_pcpnet_shape(tmp_path, "t")


def test_pcpnet_missing_shape(tmp_path: Path) -> None:
    with pytest.raises(PointCloudError, match="'nope' not found"):
        read_pcpnet_shape(tmp_path, "nope")


def test_read_shape_list(tmp_path: Path) -> None:
    path = tmp_path / "list.txt"
    path.write_bytes(b"galera100k\r\n\r\nsphere100k \r\n  \ncylinder100k")
    assert read_shape_list(path) == ["galera100k", "sphere100k", "cylinder100k"]
    path.write_text("\n\n")
    with pytest.raises(PointCloudError, match="empty"):
        read_shape_list(path)


# ---------------------------------------------------------------- malformed input


@pytest.mark.parametrize("suffix", [".xyz", ".ply", ".npy", ".npz", ".pcd", ".las", ".off"])
def test_empty_file_is_an_error(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(PointCloudError, match=str(path.name)):
        read_point_cloud(path)


def test_text_with_only_comments_has_no_points(tmp_path: Path) -> None:
    path = tmp_path / "a.xyz"
    path.write_text("# nothing\n\n")
    with pytest.raises(PointCloudError, match="no points"):
        read_point_cloud(path)


def test_wrong_column_count_names_count_and_line(tmp_path: Path) -> None:
    path = tmp_path / "a.xyz"
    path.write_text("0 0 0 1\n1 1 1 1\n")
    with pytest.raises(PointCloudError, match=r"a\.xyz.*line 1 has 4 columns.*3 or 6"):
        read_point_cloud(path)
    path.write_text("0 0 0\n1 1 1\n\n2 2 2 2 2 2\n")
    with pytest.raises(PointCloudError, match="line 4 has 6 columns"):
        read_point_cloud(path)


def test_unparsable_number_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "a.xyz"
    path.write_text("0 0 0\n1 1 1\n2 x2 2\n")
    with pytest.raises(PointCloudError, match=r"line 3 .*not a number.*'2 x2 2'"):
        read_point_cloud(path)
    path.write_bytes(b"0 0 0\n\xff\xfe 1 1\n")
    with pytest.raises(PointCloudError, match="line 2"):
        read_point_cloud(path)


def test_truncated_binary_ply(tmp_path: Path) -> None:
    points, normals = sphere(100)
    path = tmp_path / "a.ply"
    write_point_cloud(path, points, normals)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    with pytest.raises(PointCloudError, match=r"a\.ply.*truncated") as info:
        read_point_cloud(path)
    assert info.value.__cause__ is not None  # chained from the library's exception


@pytest.mark.parametrize("suffix", [".pcd", ".las", ".laz", ".npy", ".npz"])
def test_truncated_binary_formats(tmp_path: Path, suffix: str) -> None:
    points, _ = sphere(100)
    path = tmp_path / f"a{suffix}"
    write_point_cloud(path, points)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(PointCloudError, match=rf"a\{suffix}"):
        read_point_cloud(path)


def test_unknown_suffix_lists_supported(tmp_path: Path) -> None:
    path = tmp_path / "a.stl"
    path.write_text("solid")
    with pytest.raises(PointCloudError, match=r"'\.stl'.*\.xyz.*\.pcd"):
        read_point_cloud(path)
    with pytest.raises(PointCloudError, match=r"'\.stl'.*\.ply"):
        write_point_cloud(path, np.zeros((1, 3)))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(PointCloudError, match="not found"):
        read_point_cloud(tmp_path / "missing.ply")


def test_npy_wrong_shape_and_dtype(tmp_path: Path) -> None:
    np.save(tmp_path / "a.npy", np.zeros((5, 4)))
    with pytest.raises(PointCloudError, match=r"\(5, 4\)"):
        read_point_cloud(tmp_path / "a.npy")
    np.save(tmp_path / "b.npy", np.array(["a", "b"]))
    with pytest.raises(PointCloudError, match="non-numeric"):
        read_point_cloud(tmp_path / "b.npy")
    np.savez(tmp_path / "c.npz", pts=np.zeros((5, 3)))
    with pytest.raises(PointCloudError, match="no 'points'"):
        read_point_cloud(tmp_path / "c.npz")
    np.savez(tmp_path / "d.npz", points=np.zeros((5, 3)), normals=np.zeros((4, 3)))
    with pytest.raises(PointCloudError, match=r"\(4, 3\)"):
        read_point_cloud(tmp_path / "d.npz")


def test_ply_without_vertex_element(tmp_path: Path) -> None:
    el = PlyElement.describe(np.zeros(2, dtype=[("a", "f4")]), "thing")
    PlyData([el]).write(str(tmp_path / "a.ply"))
    with pytest.raises(PointCloudError, match="no 'vertex' element"):
        read_point_cloud(tmp_path / "a.ply")


def test_writer_validates_and_leaves_nothing_on_error(tmp_path: Path) -> None:
    points, _ = sphere(10)
    with pytest.raises(PointCloudError, match=r"normals have shape \(9, 3\)"):
        write_point_cloud(tmp_path / "a.ply", points, points[:9])
    with pytest.raises(PointCloudError, match=r"\(N, 3\)"):
        write_point_cloud(tmp_path / "a.ply", points[:, :2])
    with pytest.raises(PointCloudError, match="N >= 1"):
        write_point_cloud(tmp_path / "a.ply", np.zeros((0, 3)))
    assert os.listdir(tmp_path) == []


def test_pointcloud_validates_shapes() -> None:
    with pytest.raises(PointCloudError, match=r"\(N, 3\)"):
        PointCloud(points=np.zeros((4, 2)), normals=None)
    with pytest.raises(PointCloudError, match=r"normals must have shape \(4, 3\)"):
        PointCloud(points=np.zeros((4, 3)), normals=np.zeros((3, 3)))
    with pytest.raises(PointCloudError, match="eval_idx must lie in"):
        PointCloud(points=np.zeros((4, 3)), normals=None, eval_idx=np.array([4]))
    with pytest.raises(PointCloudError, match="to_float32_points"):
        PointCloud(points=np.full((4, 3), 637000.01), normals=None)
    cloud = PointCloud(points=np.zeros((4, 3), dtype=np.float64), normals=None)
    assert cloud.points.dtype == np.float32 and cloud.offset.dtype == np.float64


# ---------------------------------------------------------------- text parser


def test_text_matrix_fast_matches_naive(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    table = rng.normal(size=(200, 6)) * 10
    path = tmp_path / "a.txt"
    with open(path, "w") as handle:
        handle.write("# header\n")
        np.savetxt(handle, table, fmt="%.9g")
    np.testing.assert_array_equal(
        read_text_matrix(path, (3, 6)), read_text_matrix_naive(path, (3, 6))
    )


# ---------------------------------------------------------------- shared data location


def test_shared_data_dir_env_var(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NORMALSTITCH_SHARED_DATA", str(tmp_path))
    assert shared_data_dir() == tmp_path
    monkeypatch.setenv("NORMALSTITCH_SHARED_DATA", str(tmp_path / "absent"))
    assert shared_data_dir() is None


# ---------------------------------------------------------------- properties

finite32 = arrays(
    np.float32,
    st.tuples(st.integers(1, 30), st.just(3)),
    elements=st.floats(-1e4, 1e4, width=32, allow_nan=False, allow_infinity=False),
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(points=finite32)
def test_property_round_trip_binary_is_exact(tmp_path: Path, points: np.ndarray) -> None:
    for suffix in (".ply", ".npy"):
        write_point_cloud(tmp_path / f"p{suffix}", points, points)
        cloud = read_point_cloud(tmp_path / f"p{suffix}")
        np.testing.assert_array_equal(cloud.points, points)
        np.testing.assert_array_equal(cloud.normals, points)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(points=finite32)
def test_property_round_trip_xyz_within_print_precision(
    tmp_path: Path, points: np.ndarray
) -> None:
    write_point_cloud(tmp_path / "p.xyz", points)
    cloud = read_point_cloud(tmp_path / "p.xyz")
    # %.6f rounds to 5e-7; float32 spacing at 1e4 adds ~1e-3 relative to the printed digits
    tol = 5e-7 + np.abs(points.astype(np.float64)) * 2**-23
    assert np.all(np.abs(cloud.absolute_points() - points) <= tol + 1e-12)


# ---------------------------------------------------------------- NaN rows and atomicity


@pytest.mark.parametrize("suffix", [".ply", ".xyz", ".npy", ".npz", ".pcd"])
def test_nan_rows_survive_a_round_trip_in_place(tmp_path: Path, suffix: str) -> None:
    points, _ = sphere(6)
    points[2] = np.nan
    points[4, 1] = np.inf
    write_point_cloud(tmp_path / f"a{suffix}", points)
    cloud = read_point_cloud(tmp_path / f"a{suffix}")
    np.testing.assert_array_equal(finite_mask(cloud.points), [1, 1, 0, 1, 0, 1])
    keep = finite_mask(points)
    np.testing.assert_allclose(cloud.points[keep], points[keep], atol=1e-6)


def test_las_writer_rejects_non_finite(tmp_path: Path) -> None:
    points, _ = sphere(6)
    points[3, 0] = np.nan
    with pytest.raises(PointCloudError, match=r"1 points have NaN/inf.*row 3"):
        write_point_cloud(tmp_path / "a.las", points)
    assert not (tmp_path / "a.las").exists()


def test_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    points, _ = sphere(10)
    path = tmp_path / "a.ply"
    write_point_cloud(path, points)
    before = path.read_bytes()

    def crash(self: PlyData, stream: object) -> None:
        stream.write(b"ply\npartial")
        raise OSError("disk full")

    monkeypatch.setattr(PlyData, "write", crash)
    with pytest.raises(OSError, match="disk full"):
        write_point_cloud(path, points * 2)
    assert path.read_bytes() == before
    assert no_temp_files(tmp_path)


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    """mkstemp makes 0o600 files; outputs must look like any file the user writes."""
    import os

    from normalstitch.utils.atomic import atomic_path, atomic_write

    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "a.txt", "w") as fh:
            fh.write("x")
        with atomic_path(tmp_path / "b.npy") as tmp:
            tmp.write_bytes(b"y")
        write_point_cloud(tmp_path / "c.ply", np.zeros((3, 3), np.float32))
    finally:
        os.umask(old)
    for name in ("a.txt", "b.npy", "c.ply"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name


def _utm_cloud() -> tuple[np.ndarray, np.ndarray]:
    """A 0.5 m grid around UTM northing 5.4e6 (float32 spacing there is 0.5 m)."""
    gx, gy = np.meshgrid(np.arange(45.0) * 0.5, np.arange(44.0) * 0.5)
    pts = np.stack([500_123.25 + gx.ravel(), 5_400_000.75 + gy.ravel(),
                    312.125 + 0.01 * gx.ravel()], axis=1)
    normals = np.tile(np.array([0.0, 0.0, 1.0], dtype=np.float32), (len(pts), 1))
    return pts, normals


@pytest.mark.parametrize("suffix", SUPPORTED_WRITE_SUFFIXES)
def test_geo_referenced_clouds_survive_every_writer(tmp_path: Path, suffix: str) -> None:
    """Absolute coordinates of a UTM cloud read back to 1e-6 m from every format (float32
    storage would move them by up to 0.25 m and merge distinct x values)."""
    from normalstitch.io.cloud import to_float32_points

    absolute, normals = _utm_cloud()
    points, offset = to_float32_points(absolute)  # what a reader hands to the estimator
    path = tmp_path / f"utm{suffix}"
    write_point_cloud(path, points, normals, offset=offset)
    back = read_point_cloud(path)
    restored = back.points.astype(np.float64) + back.offset
    np.testing.assert_allclose(restored, absolute, rtol=0, atol=1e-6)
    assert len(np.unique(restored[:, 0])) == len(np.unique(absolute[:, 0]))
    np.testing.assert_allclose(back.normals, normals, atol=1e-6)


def test_float32_on_disk_exactly_where_it_holds_the_coordinates(tmp_path: Path) -> None:
    from normalstitch.io.cloud import float32_exact

    pts = np.random.default_rng(0).uniform(-1, 1, (50, 3))  # float64 values float32 cannot hold
    assert float32_exact(pts.astype(np.float32)) and not float32_exact(pts)
    write_point_cloud(tmp_path / "a.ply", pts.astype(np.float32))
    assert PlyData.read(str(tmp_path / "a.ply"))["vertex"]["x"].dtype == np.float32
    write_point_cloud(tmp_path / "a.npy", pts.astype(np.float32))
    assert np.load(tmp_path / "a.npy").dtype == np.float32
    # float64 input is kept bit for bit (before: cast to float32, moved by up to 6e-8)
    write_point_cloud(tmp_path / "b.npy", pts.astype(np.float32), source=pts)
    assert np.array_equal(np.load(tmp_path / "b.npy"), pts)
    write_point_cloud(tmp_path / "b.ply", _utm_cloud()[0])
    assert PlyData.read(str(tmp_path / "b.ply"))["vertex"]["x"].dtype == np.float64


def test_coordinates_beyond_float32_range_are_named_not_called_nan(tmp_path: Path) -> None:
    path = tmp_path / "huge.xyz"
    pts = np.random.default_rng(0).uniform(-1, 1, (20, 3)) * 1e200
    np.savetxt(path, pts)
    with pytest.raises(PointCloudError, match="beyond float32's range"):
        read_point_cloud(path)


def test_a_vertex_only_obj_is_a_point_cloud(tmp_path: Path) -> None:
    path = tmp_path / "points.obj"
    path.write_text("# exported points\nv 0 0 0\nv 1 0 0\nv 0 1 0.5\nv 1 1 1 0.2 0.3 0.4\n")
    cloud = read_point_cloud(path)
    np.testing.assert_array_equal(
        cloud.points, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5], [1, 1, 1]], np.float32))
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(PointCloudError, match="no vertices"):
        read_point_cloud(empty)


def test_an_error_quotes_at_most_200_characters_of_a_bad_line(tmp_path: Path) -> None:
    path = tmp_path / "long.xyz"
    path.write_text("0 0 0\n" + " ".join(["1.5"] * 5000) + "\n")
    with pytest.raises(PointCloudError) as info:
        read_point_cloud(path)
    message = str(info.value)
    assert "line 2 has 5000 columns" in message and "characters)" in message
    assert len(message) < 600
