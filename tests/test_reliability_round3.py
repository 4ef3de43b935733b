"""Reliability, round 3 (issue 34): each test here failed on the main before the fix.
Coordinates (item 1, 4) are in test_io_exact.py, checkpoints that run code (item 8) in
test_checkpoint_security.py, the damaged last.ckpt rename (16) in test_train.py."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import laspy
import numpy as np
import pytest
import torch
from plyfile import PlyData, PlyElement

from normalstitch.io import PointCloudError, check_output_path, read_point_cloud, write_point_cloud
from normalstitch.io.formats import check_field_names
from tests.conftest import unit_sphere_points

# ----------------------------------------------------------------- 2: headers that lie


def _ply(path: Path, n: int, text: bool) -> None:
    v = np.zeros(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    v["x"], v["y"], v["z"] = unit_sphere_points(n).T
    PlyData([PlyElement.describe(v, "vertex")], text=text).write(str(path))


@pytest.mark.parametrize("text", [False, True])
def test_a_ply_header_understating_its_vertices_is_refused(tmp_path, text):
    _ply(tmp_path / "a.ply", 3000, text)
    raw = (tmp_path / "a.ply").read_bytes().replace(b"element vertex 3000", b"element vertex 2500")
    (tmp_path / "b.ply").write_bytes(raw)
    with pytest.raises(PointCloudError, match="declares 2500 vertices"):
        read_point_cloud(tmp_path / "b.ply")
    assert len(read_point_cloud(tmp_path / "a.ply")) == 3000


def test_pcd_headers_that_understate_or_disagree_are_refused(tmp_path):
    import pypcd4

    pypcd4.PointCloud.from_xyz_points(unit_sphere_points(3000)).save(
        tmp_path / "a.pcd", encoding=pypcd4.Encoding.BINARY)
    raw = (tmp_path / "a.pcd").read_bytes()
    (tmp_path / "short.pcd").write_bytes(raw.replace(b"WIDTH 3000", b"WIDTH 2500")
                                         .replace(b"POINTS 3000", b"POINTS 2500"))
    with pytest.raises(PointCloudError, match="declares 2500 points but the binary data holds 3000"):
        read_point_cloud(tmp_path / "short.pcd")
    (tmp_path / "odd.pcd").write_bytes(raw.replace(b"POINTS 3000", b"POINTS 2500"))
    with pytest.raises(PointCloudError, match=r"WIDTH x HEIGHT = 3000 x 1 = 3000 but POINTS is 2500"):
        read_point_cloud(tmp_path / "odd.pcd")


def test_a_binary_compressed_pcd_understating_its_points_is_refused(tmp_path):
    from normalstitch.io import shared_data_dir

    root = shared_data_dir()
    if root is None or not (root / "scans" / "room_scan1.pcd").is_file():
        pytest.skip("shared data scans/room_scan1.pcd not available")
    raw = (root / "scans" / "room_scan1.pcd").read_bytes()
    assert b"binary_compressed" in raw[:400]
    (tmp_path / "r.pcd").write_bytes(raw.replace(b"WIDTH 112586", b"WIDTH 112000")
                                     .replace(b"POINTS 112586", b"POINTS 112000"))
    with pytest.raises(PointCloudError, match="declares 112000 points but the binary_compressed data holds 112586"):
        read_point_cloud(tmp_path / "r.pcd")


@pytest.mark.parametrize("count,match", [(2500, "declares 2500 points but the file holds 3000"),
                                         (3500, "declares 3500 points but only 3000")])
def test_a_las_header_with_the_wrong_count_is_refused(tmp_path, count, match):
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = [0.01] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = (unit_sphere_points(3000).astype(np.float64) * 100).T
    las.write(str(tmp_path / "a.las"))
    raw = bytearray((tmp_path / "a.las").read_bytes())
    struct.pack_into("<I", raw, 107, count)  # LAS 1.2 legacy point count
    (tmp_path / "b.las").write_bytes(bytes(raw))
    with pytest.raises(PointCloudError, match=match):
        read_point_cloud(tmp_path / "b.las")


# ----------------------------------------------------------------- 3: attributes kept


def test_npz_extra_arrays_travel_to_ply(tmp_path):
    rng = np.random.default_rng(0)
    pts = unit_sphere_points(50).astype(np.float64)
    colors = rng.integers(0, 255, (50, 3)).astype(np.uint8)
    np.savez(tmp_path / "a.npz", points=pts, colors=colors, intensity=rng.random(50))
    cloud = read_point_cloud(tmp_path / "a.npz")
    write_point_cloud(tmp_path / "b.ply", cloud.points, pts.astype(np.float32), like=cloud)
    vertex = PlyData.read(str(tmp_path / "b.ply"))["vertex"]
    assert np.array_equal(vertex["colors_1"], colors[:, 1])
    write_point_cloud(tmp_path / "c.npz", cloud.points, like=cloud)
    assert np.array_equal(np.load(tmp_path / "c.npz")["colors"], colors)


def test_six_text_columns_that_are_not_unit_vectors_are_attributes(tmp_path, caplog):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (40, 3))
    np.savetxt(tmp_path / "a.xyz", np.c_[unit_sphere_points(40) * 5, rgb], fmt="%.4f")
    with caplog.at_level("WARNING"):
        cloud = read_point_cloud(tmp_path / "a.xyz")
    assert cloud.normals is None and "not unit vectors" in caplog.text
    assert np.array_equal(cloud.record.attributes()["green"], rgb[:, 1])
    normals = unit_sphere_points(40, seed=3)
    np.savetxt(tmp_path / "n.xyz", np.c_[unit_sphere_points(40), normals], fmt="%.6f")
    assert read_point_cloud(tmp_path / "n.xyz").normals is not None


def test_ply_list_properties_left_out_are_named(tmp_path, caplog):
    v = np.zeros(30, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("ids", "O")])
    v["x"], v["y"], v["z"] = unit_sphere_points(30).T
    for i in range(30):
        v["ids"][i] = np.array([i, i + 1], dtype=np.int32)
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "l.ply"))
    cloud = read_point_cloud(tmp_path / "l.ply")
    with caplog.at_level("WARNING"):
        write_point_cloud(tmp_path / "l.npz", cloud.points, like=cloud)
    assert "ids" in caplog.text and "left out" in caplog.text


# ----------------------------------------------------------------- 9: permissions


def test_overwriting_keeps_the_mode_refuses_protected_files_and_writes_through_links(tmp_path):
    pts = unit_sphere_points(20)
    private = tmp_path / "p.xyz"
    write_point_cloud(private, pts)
    os.chmod(private, 0o600)
    write_point_cloud(private, pts * 2)
    assert (private.stat().st_mode & 0o777) == 0o600
    protected = tmp_path / "r.xyz"
    write_point_cloud(protected, pts)
    os.chmod(protected, 0o444)
    before = protected.read_bytes()
    with pytest.raises(PointCloudError, match="write-protected"):
        check_output_path(protected)
    with pytest.raises(PointCloudError, match="write-protected"):
        write_point_cloud(protected, pts * 2)
    assert protected.read_bytes() == before
    target = tmp_path / "target.xyz"
    write_point_cloud(target, pts)
    link = tmp_path / "link.xyz"
    link.symlink_to(target)
    write_point_cloud(link, pts * 3)
    assert link.is_symlink()
    np.testing.assert_allclose(read_point_cloud(target).points, pts * 3, atol=1e-6)


# ----------------------------------------------------------------- 10: integer fields


def test_integer_normal_and_confidence_fields_become_float(tmp_path):
    import pypcd4

    pts = unit_sphere_points(100)
    normals = unit_sphere_points(100, seed=5)
    v = np.zeros(100, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "i1"), ("ny", "i1"),
                             ("nz", "i1"), ("confidence", "u1")])
    v["x"], v["y"], v["z"] = pts.T
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "i.ply"))
    header = laspy.LasHeader(point_format=0, version="1.4")
    header.add_extra_dims([laspy.ExtraBytesParams(name=k, type=np.int8) for k in ("nx", "ny", "nz")])
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts.T
    las.write(str(tmp_path / "i.las"))
    meta = pypcd4.MetaData.model_validate({
        "fields": ("x", "y", "z", "normal_x", "normal_y", "normal_z"), "size": (4, 4, 4, 1, 1, 1),
        "type": ("F", "F", "F", "I", "I", "I"), "count": (1,) * 6, "width": 100, "points": 100})
    data = np.zeros(100, dtype=meta.build_dtype())
    data["x"], data["y"], data["z"] = pts.T
    pypcd4.PointCloud(meta, data).save(tmp_path / "i.pcd")
    for suffix in (".ply", ".las", ".pcd"):
        cloud = read_point_cloud(tmp_path / f"i{suffix}")
        write_point_cloud(tmp_path / f"o{suffix}", cloud.points, normals, like=cloud,
                          fields={"confidence": np.full(100, 0.7, np.float32)})
        back = read_point_cloud(tmp_path / f"o{suffix}")
        np.testing.assert_allclose(back.normals, normals, atol=1e-6, err_msg=suffix)
        np.testing.assert_allclose(back.record.attributes()["confidence"], 0.7, atol=1e-6)


# ----------------------------------------------------------------- 12, 13, 16: estimate


def test_inputs_that_used_to_fail_deep_or_silently(tiny_ckpt):
    from normalstitch.inference import NormalEstimator, load_model

    est = NormalEstimator(load_model(tiny_ckpt))
    pts = unit_sphere_points(300)
    with pytest.raises(ValueError, match="complex"):
        est.estimate(pts.astype(np.complex64))
    with pytest.raises(ValueError, match="complex"):
        est.estimate(torch.from_numpy(pts.astype(np.complex64)))
    with pytest.raises(ValueError, match="list of 3-number rows"):
        est.estimate(pts.tolist())
    with pytest.raises(ValueError, match="meta"):
        est.estimate(torch.empty(300, 3, device="meta"))
    with pytest.raises(ValueError, match="empty batch"):
        est.estimate(np.zeros((0, 300, 3), np.float32))
    with pytest.raises(ValueError, match="unknown keys"):
        est.estimate(pts, orient={"mdoe": "mst"})


def test_a_small_sigma_covers_every_point(tiny_ckpt):
    from normalstitch.inference import NormalEstimator, load_model

    est = NormalEstimator(load_model(tiny_ckpt), sigma=0.03)
    normals = est.estimate(unit_sphere_points(400))
    assert np.isfinite(normals).all()


def test_npz_offset_of_the_wrong_shape_is_named(tmp_path):
    np.savez(tmp_path / "o.npz", points=unit_sphere_points(10), offset=np.zeros(2))
    with pytest.raises(PointCloudError, match=r"'offset' has shape \(2,\), expected \(3,\)"):
        read_point_cloud(tmp_path / "o.npz")


def test_a_degenerate_mesh_in_a_folder_is_named(tmp_path):
    from normalstitch.data.sources import MeshSource

    (tmp_path / "bad.off").write_text("OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n")
    source = MeshSource(root=tmp_path, categories=["none"], num_points=100, eval_points=10,
                        cache_dir=tmp_path / "cache")
    with pytest.raises(ValueError, match=r"bad\.off"):
        _ = source.shapes()[0].points  # sampled lazily, on first access


# ----------------------------------------------------------------- 14: names checked early


def test_long_names_pass_or_fail_before_the_work(tmp_path):
    name = "n" * 245 + ".xyz"  # 249 bytes: valid, and its temporary file must be too
    write_point_cloud(tmp_path / name, unit_sphere_points(10))
    assert (tmp_path / name).is_file()
    with pytest.raises(PointCloudError, match="255-byte limit"):
        check_output_path(tmp_path / ("n" * 252 + ".xyz"))
    with pytest.raises(PointCloudError, match="at most 32 bytes"):
        check_field_names(tmp_path / "o.las", ["a_rather_long_attribute_name_of_40_chars"])


# ----------------------------------------------------------------- 5: export


def test_export_refuses_its_source_and_non_checkpoint_outputs(tiny_ckpt, tmp_path):
    src = tmp_path / "last.ckpt"
    shutil.copyfile(tiny_ckpt, src)
    before = src.read_bytes()
    (tmp_path / "p.yaml").write_text("name: x\n")
    for args, match in [([str(src), str(tmp_path / "out.yaml"), "--provenance", str(tmp_path / "p.yaml")], "must end in"),
                        ([str(src), str(src)], "source checkpoint itself"),
                        ([str(src), str(tmp_path / "o.ckpt"), "--set", "patch_size=abc"], "must be int"),
                        ([str(src), str(tmp_path / "o.ckpt"), "--set", "refine.mode=bogus"], "refine.mode must be")]:
        proc = subprocess.run([sys.executable, "-m", "normalstitch.export", *args],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode != 0 and match in proc.stderr, proc.stderr[-500:]
        assert "Traceback" not in proc.stderr
    assert src.read_bytes() == before and not (tmp_path / "o.ckpt").exists()


# ----------------------------------------------------------------- 6, 11, 15: training


def test_a_moved_run_resumes_into_one_last_checkpoint(compose_cfg, tmp_path):
    from normalstitch.train import train

    cfg = compose_cfg("trainer.max_epochs=1")
    train(cfg)
    old = Path(cfg.paths.output_dir)
    moved = tmp_path / "moved"
    shutil.copytree(old, moved)
    shutil.rmtree(old)
    cfg.paths.output_dir = str(moved)
    cfg.trainer.max_epochs = 2
    train(cfg)
    names = sorted(p.name for p in (moved / "checkpoints").glob("last*"))
    assert names == ["last.ckpt"]
    assert torch.load(moved / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] == 1


def test_resuming_with_a_changed_optimiser_or_architecture_is_refused(compose_cfg):
    from normalstitch.train import train

    cfg = compose_cfg("trainer.max_epochs=1")
    train(cfg)
    cfg.trainer.max_epochs = 2
    cfg.model.optimizer.lr = 0.5
    with pytest.raises(ValueError, match=r"changed optimiser \(model.optimizer.lr: .* -> 0.5\)"):
        train(cfg)
    cfg.model.optimizer.lr = compose_cfg().model.optimizer.lr
    cfg.model.net.edge_channels = 12
    with pytest.raises(ValueError, match="changed architecture .*edge_channels"):
        train(cfg)


def test_a_diverged_loss_stops_training_with_a_message(compose_cfg):
    from normalstitch.train import train

    with pytest.raises(FloatingPointError, match="training diverged"):
        train(compose_cfg("model.optimizer.lr=1e30", "trainer.max_epochs=3",
                          "trainer.limit_train_batches=4"))


def test_a_quoted_unicode_path_works_on_the_command_line(tiny_ckpt, tmp_path):
    """Hydra's override lexer refuses non-ASCII in an unquoted value (LexerNoViableAlt);
    the documented quoting (docs/reliability.md) works."""
    folder = tmp_path / "ü dir"
    folder.mkdir()
    np.savetxt(folder / "Überflug 3.xyz", unit_sphere_points(300))
    out = folder / "out ü.ply"
    proc = subprocess.run(
        [sys.executable, "-m", "normalstitch.predict", f"input=\"{folder / 'Überflug 3.xyz'}\"",
         f"output=\"{out}\"", f"ckpt={tiny_ckpt}", "progress=false"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert len(read_point_cloud(out)) == 300
