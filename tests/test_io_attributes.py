"""Writers keep what the input had: every field, header and encoding, plus the normals.

Each test reads a file, writes it back through ``write_point_cloud(..., like=cloud)`` with
normals and a confidence, reads the output with the format's own library and compares
every field byte for byte. Files are built here (LAS with a CRS VLR and colour, organised
compressed PCD with packed rgb and NaN pixels, PLY meshes in ascii / big-endian / double)
and, where ``../shared/data`` exists, the real scans.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from normalstitch.io import PointCloudError, read_point_cloud, shared_data_dir, write_point_cloud

DATA = shared_data_dir()
RNG = np.random.default_rng(7)


def _normals(n: int) -> np.ndarray:
    v = RNG.normal(size=(n, 3)).astype(np.float32)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bytes (NaN pixels and packed-float rgb compare as stored)."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ----------------------------------------------------------------------------- LAS / LAZ

def _make_las(path: Path, n: int = 500) -> None:
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.01, 0.01, 0.01])
    header.offsets = np.array([637000.0, 851000.0, 400.0])
    header.vlrs.append(laspy.VLR(user_id="normalstitch", record_id=42,
                                 description="test vlr", record_data=b"keep me"))
    las = laspy.LasData(header)
    las.x = 637000 + RNG.uniform(0, 50, n)
    las.y = 851000 + RNG.uniform(0, 50, n)
    las.z = 400 + RNG.uniform(0, 5, n)
    las.intensity = RNG.integers(0, 65535, n, dtype=np.uint16)
    las.classification = RNG.integers(0, 31, n, dtype=np.uint8)
    las.return_number = RNG.integers(1, 4, n, dtype=np.uint8)
    las.gps_time = RNG.uniform(0, 1e6, n)
    las.red = RNG.integers(0, 65535, n, dtype=np.uint16)
    las.write(str(path))


@pytest.mark.parametrize("out_suffix", [".las", ".laz"])
def test_las_keeps_records_header_and_vlrs(tmp_path, out_suffix):
    import laspy

    src = tmp_path / "in.las"
    _make_las(src)
    cloud = read_point_cloud(src)
    normals, conf = _normals(len(cloud)), RNG.uniform(0, 1, len(cloud)).astype(np.float32)
    out = tmp_path / f"out{out_suffix}"
    write_point_cloud(out, cloud.points, normals, offset=cloud.offset, like=cloud,
                      fields={"confidence": conf})
    a, b = laspy.read(str(src)), laspy.read(str(out))
    assert b.header.point_format.id == a.header.point_format.id == 3
    assert str(b.header.version) == str(a.header.version)
    np.testing.assert_array_equal(b.header.scales, a.header.scales)
    np.testing.assert_array_equal(b.header.offsets, a.header.offsets)
    assert any(v.record_id == 42 and v.record_data == b"keep me" for v in b.header.vlrs)
    for name in a.point_format.dimension_names:  # raw X/Y/Z integers included
        assert _same(np.asarray(a[name]), np.asarray(b[name])), name
    np.testing.assert_array_equal(np.stack([b.nx, b.ny, b.nz], 1), normals)
    np.testing.assert_array_equal(np.asarray(b["confidence"]), conf)
    # the cloud as read is untouched: a second write adds the same dims again
    assert "nx" not in cloud.record.data.point_format.extra_dimension_names
    write_point_cloud(tmp_path / "again.las", cloud.points, normals, like=cloud)


def test_las_overwrites_existing_normal_dims(tmp_path):
    src = tmp_path / "in.las"
    _make_las(src, n=50)
    cloud = read_point_cloud(src)
    write_point_cloud(tmp_path / "a.las", cloud.points, _normals(50), like=cloud)
    first = read_point_cloud(tmp_path / "a.las")
    second_normals = _normals(50)
    write_point_cloud(tmp_path / "b.las", first.points, second_normals, like=first)
    again = read_point_cloud(tmp_path / "b.las")
    np.testing.assert_array_equal(again.normals, second_normals)
    assert list(again.record.data.point_format.extra_dimension_names) == ["nx", "ny", "nz"]


def test_las_attributes_go_to_other_formats(tmp_path):
    from plyfile import PlyData

    src = tmp_path / "in.las"
    _make_las(src, n=80)
    cloud = read_point_cloud(src)
    normals = _normals(80)
    write_point_cloud(tmp_path / "o.ply", cloud.points, normals, offset=cloud.offset, like=cloud)
    vertex = PlyData.read(str(tmp_path / "o.ply"))["vertex"]
    for name, values in cloud.record.attributes().items():
        assert _same(np.asarray(vertex[name]).astype(values.dtype), values), name
    assert vertex["x"].dtype == np.float64  # UTM-like coordinates keep their centimetres
    np.testing.assert_allclose(vertex["x"], cloud.absolute_points()[:, 0], atol=1e-6)
    write_point_cloud(tmp_path / "o.npz", cloud.points, normals, offset=cloud.offset, like=cloud)
    with np.load(tmp_path / "o.npz") as z:
        np.testing.assert_array_equal(z["intensity"], cloud.record.attributes()["intensity"])


def test_like_with_other_row_count_is_an_error(tmp_path):
    src = tmp_path / "in.las"
    _make_las(src, n=30)
    cloud = read_point_cloud(src)
    with pytest.raises(PointCloudError, match="like= holds 30 points but 29"):
        write_point_cloud(tmp_path / "o.las", cloud.points[:29], like=cloud)


def test_new_las_takes_standard_fields_that_fit_and_extra_dims_otherwise(tmp_path):
    import laspy

    points = RNG.uniform(0, 1, (40, 3)).astype(np.float32)
    fields = {
        "intensity": RNG.integers(0, 1000, 40).astype(np.uint16),   # standard, fits
        "classification": np.full(40, 200, dtype=np.uint8),          # 5-bit field: no
        "quality": RNG.uniform(0, 1, 40).astype(np.float32),        # no such field
    }
    write_point_cloud(tmp_path / "o.las", points, _normals(40), fields=fields)
    las = laspy.read(str(tmp_path / "o.las"))
    np.testing.assert_array_equal(las.intensity, fields["intensity"])
    np.testing.assert_array_equal(las["classification_value"], fields["classification"])
    np.testing.assert_array_equal(las["quality"], fields["quality"])


# ----------------------------------------------------------------------------------- PCD

def _make_pcd(path: Path, encoding: str) -> None:
    import pypcd4

    height, width = 6, 8
    n = height * width
    xyz = RNG.normal(size=(n, 3)).astype(np.float32)
    xyz[::7] = np.nan  # invalid pixels of an organised frame
    rgb = pypcd4.PointCloud.encode_rgb(RNG.integers(0, 255, (n, 3), dtype=np.uint8))
    label = RNG.integers(0, 9, n).astype(np.uint16)
    meta = pypcd4.MetaData(
        fields=("x", "y", "z", "rgb", "label"), size=(4, 4, 4, 4, 2),
        type=("F", "F", "F", "F", "U"), count=(1, 1, 1, 1, 1), points=n, width=width,
        height=height, viewpoint=(1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0),
        data=pypcd4.Encoding(encoding),
    )
    data = np.empty(n, dtype=meta.build_dtype())
    data["x"], data["y"], data["z"] = xyz.T
    data["rgb"], data["label"] = rgb, label
    pypcd4.PointCloud(meta, data).save(path, encoding=pypcd4.Encoding(encoding))


@pytest.mark.parametrize("encoding", ["binary_compressed", "binary", "ascii"])
def test_pcd_keeps_fields_organisation_viewpoint_and_encoding(tmp_path, encoding):
    import pypcd4

    src = tmp_path / "in.pcd"
    _make_pcd(src, encoding)
    cloud = read_point_cloud(src)
    normals, conf = _normals(len(cloud)), RNG.uniform(0, 1, len(cloud)).astype(np.float32)
    normals[~np.isfinite(cloud.points).all(1)] = np.nan
    write_point_cloud(tmp_path / "out.pcd", cloud.points, normals, like=cloud,
                      fields={"confidence": conf})
    a = pypcd4.PointCloud.from_path(src)
    b = pypcd4.PointCloud.from_path(tmp_path / "out.pcd")
    assert (b.metadata.width, b.metadata.height) == (8, 6)
    assert b.metadata.viewpoint == a.metadata.viewpoint
    assert b.metadata.data == a.metadata.data == pypcd4.Encoding(encoding)
    assert b.metadata.fields == a.metadata.fields + ("normal_x", "normal_y", "normal_z",
                                                      "confidence")
    if encoding != "ascii":  # ascii prints floats with %.10f: values, not bytes
        for name in a.metadata.fields:
            assert _same(a.pc_data[name], b.pc_data[name]), name
    np.testing.assert_array_equal(b.pc_data["label"], a.pc_data["label"])
    np.testing.assert_allclose(b.numpy(("normal_x", "normal_y", "normal_z")), normals,
                               atol=1e-9 if encoding != "ascii" else 1e-7)
    np.testing.assert_allclose(b.pc_data["confidence"], conf, atol=1e-7)


def test_pcd_attributes_go_to_ply(tmp_path):
    from plyfile import PlyData

    src = tmp_path / "in.pcd"
    _make_pcd(src, "binary")
    cloud = read_point_cloud(src)
    write_point_cloud(tmp_path / "o.ply", cloud.points, _normals(len(cloud)), like=cloud)
    vertex = PlyData.read(str(tmp_path / "o.ply"))["vertex"]
    assert _same(np.asarray(vertex["rgb"]), cloud.record.attributes()["rgb"])
    assert _same(np.asarray(vertex["label"]), cloud.record.attributes()["label"])


# ----------------------------------------------------------------------------------- PLY

@pytest.mark.parametrize("text,byte_order", [(False, "<"), (False, ">"), (True, "=")])
def test_ply_keeps_properties_faces_comments_and_format(tmp_path, text, byte_order):
    from plyfile import PlyData, PlyElement

    n = 30
    vertex = np.empty(n, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u1"),
                                ("quality", "f4")])
    for c in "xyz":
        vertex[c] = RNG.normal(size=n)
    vertex["red"] = RNG.integers(0, 255, n)
    vertex["quality"] = RNG.uniform(size=n)
    faces = np.empty(10, dtype=[("vertex_indices", "O")])
    faces["vertex_indices"] = [RNG.integers(0, n, 3).astype(np.int32) for _ in range(10)]
    ply = PlyData([PlyElement.describe(vertex, "vertex"),
                   PlyElement.describe(faces, "face", val_types={"vertex_indices": "i4"})],
                  text=text, byte_order=byte_order, comments=["scanned by hand"])
    ply.write(str(tmp_path / "in.ply"))
    cloud = read_point_cloud(tmp_path / "in.ply")
    normals, conf = _normals(n), RNG.uniform(size=n).astype(np.float32)
    write_point_cloud(tmp_path / "out.ply", cloud.points, normals, like=cloud,
                      fields={"confidence": conf})
    a, b = PlyData.read(str(tmp_path / "in.ply")), PlyData.read(str(tmp_path / "out.ply"))
    assert b.text == a.text and b.byte_order == a.byte_order
    assert b.comments == ["scanned by hand"]
    assert [p.name for p in b["vertex"].properties] == [
        "x", "y", "z", "red", "quality", "nx", "ny", "nz", "confidence"]
    for p in a["vertex"].properties:  # float64 coordinates stay double
        np.testing.assert_array_equal(b["vertex"][p.name], a["vertex"][p.name])
        assert b["vertex"][p.name].dtype.str[1:] == a["vertex"][p.name].dtype.str[1:]
    for fa, fb in zip(a["face"]["vertex_indices"], b["face"]["vertex_indices"]):
        np.testing.assert_array_equal(fa, fb)
    np.testing.assert_allclose(np.stack([b["vertex"][c] for c in ("nx", "ny", "nz")], 1),
                               normals, atol=1e-6 if text else 0)


def test_text_output_leaves_attributes_out_with_a_warning(tmp_path, caplog):
    src = tmp_path / "in.las"
    _make_las(src, n=20)
    cloud = read_point_cloud(src)
    with caplog.at_level("WARNING"):
        write_point_cloud(tmp_path / "o.xyz", cloud.points, _normals(20), offset=cloud.offset,
                          like=cloud)
    assert "left out: intensity" in caplog.text
    assert np.loadtxt(tmp_path / "o.xyz").shape == (20, 6)


def test_bad_fields_are_errors(tmp_path):
    points = np.zeros((5, 3), dtype=np.float32)
    with pytest.raises(PointCloudError, match="field 'c' has shape"):
        write_point_cloud(tmp_path / "o.ply", points, fields={"c": np.zeros(4)})
    with pytest.raises(PointCloudError, match="field 'c' has dtype"):
        write_point_cloud(tmp_path / "o.ply", points, fields={"c": np.array(list("abcde"))})


# -------------------------------------------------------------------- the real scans

REAL = [("scans/simple.las", ".las"), ("scans/simple.las", ".laz"),
        ("scans/autzen_trim.laz", ".laz"), ("scans/room_scan1.pcd", ".pcd"),
        ("scans/table_scene_mug_stereo_textured.pcd", ".pcd"), ("scans/biwi_face.pcd", ".pcd"),
        ("meshes/val/spot.ply", ".ply")]  # a real mesh PLY: its faces must survive


@pytest.mark.data
@pytest.mark.skipif(DATA is None, reason="shared data not found (NORMALSTITCH_SHARED_DATA)")
@pytest.mark.parametrize("name,out_suffix", REAL)
def test_real_scans_keep_every_field(tmp_path, name, out_suffix):
    cloud = read_point_cloud(DATA / name)
    normals = _normals(len(cloud))
    out = tmp_path / f"out{out_suffix}"
    write_point_cloud(out, cloud.points, normals, offset=cloud.offset, like=cloud,
                      fields={"confidence": np.ones(len(cloud), dtype=np.float32)})
    back = read_point_cloud(out)
    before, after = cloud.record.attributes(), back.record.attributes()
    assert set(after) == set(before) | {"confidence"}
    for field, values in before.items():
        assert _same(values, after[field]), field
    finite = np.isfinite(cloud.points).all(1)
    np.testing.assert_array_equal(back.points[finite], cloud.points[finite])
    np.testing.assert_array_equal(back.offset, cloud.offset)
    np.testing.assert_array_equal(back.normals, normals)
    if cloud.record.format == "las":
        a, b = cloud.record.data, back.record.data
        assert b.header.point_format.id == a.header.point_format.id
        assert [type(v).__name__ for v in b.header.vlrs if "ExtraBytes" not in type(v).__name__] \
            == [type(v).__name__ for v in a.header.vlrs]
        for dim in ("X", "Y", "Z"):
            np.testing.assert_array_equal(np.asarray(b[dim]), np.asarray(a[dim]))
    elif cloud.record.format == "pcd":
        a, b = cloud.record.data.metadata, back.record.data.metadata
        assert (b.width, b.height, b.viewpoint, b.data) == (a.width, a.height, a.viewpoint, a.data)
    else:
        a, b = cloud.record.data, back.record.data
        assert [e.name for e in b.elements] == [e.name for e in a.elements]
        assert (b.text, b.byte_order) == (a.text, a.byte_order)
        for face_a, face_b in zip(a["face"].data, b["face"].data):
            assert np.array_equal(face_a[0], face_b[0])
