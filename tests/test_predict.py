"""``python -m normalstitch.predict``: formats, atomic output, NaN rows, a real scan."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from normalstitch.data.synthetic import sphere
from normalstitch.io import read_point_cloud, shared_data_dir, write_point_cloud
from tests.conftest import predict_config

MUG = "scans/table_scene_mug_stereo_textured.pcd"


def _cli(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable, "-m", "normalstitch.predict", "progress=false", "device=cpu",
        f"hydra.run.dir={tmp_path / 'run'}", *overrides,
    ]
    env = {**os.environ, "NORMALSTITCH_CACHE": str(tmp_path / "cache")}
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env,
                          timeout=1200)


def _predict(**overrides) -> dict:
    """``predict_file`` in this process (a subprocess costs ~10 s of imports per test)."""
    from normalstitch.predict import predict_file

    return predict_file(predict_config(device="cpu", **overrides))


def _leftovers(folder: Path) -> list[str]:
    """Temporary files of the atomic writers (``.<name>.*``) left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def ball() -> tuple[np.ndarray, np.ndarray]:
    return sphere(300, np.random.default_rng(0))


def test_cli_xyz_to_ply(tmp_path, tiny_ckpt, ball):  # noqa: F811
    points, _ = ball
    src, dst = tmp_path / "in.xyz", tmp_path / "out" / "cloud.ply"
    write_point_cloud(src, points)
    proc = _cli(tmp_path, f"input={src}", f"output={dst}", f"ckpt={tiny_ckpt}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "300 normals ->" in proc.stdout
    out = read_point_cloud(dst)
    np.testing.assert_allclose(out.points, points, atol=1e-6)
    assert out.normals is not None and np.isfinite(out.normals).all()
    np.testing.assert_allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-5)
    assert _leftovers(dst.parent) == []


def test_pcd_with_nan_to_six_column_xyz(tmp_path, tiny_ckpt, ball, caplog):  # noqa: F811
    points, _ = ball
    points = points.copy()
    bad = [0, 10, 299]
    points[bad] = np.nan
    src, dst = tmp_path / "in.pcd", tmp_path / "out.xyz"
    write_point_cloud(src, points)
    with pytest.warns(UserWarning, match="3 of 300 points"):
        summary = _predict(input=src, output=dst, ckpt=tiny_ckpt)
    assert summary["dropped_non_finite"] == 3 and summary["points"] == 300
    table = np.loadtxt(dst)
    assert table.shape == (300, 6)
    nan_rows = np.flatnonzero(np.isnan(table[:, 3:]).any(axis=1))
    np.testing.assert_array_equal(nan_rows, bad)
    assert "3 points had NaN/inf coordinates" in caplog.text
    assert _leftovers(tmp_path) == []


@pytest.mark.slow
def test_cli_without_ckpt_uses_the_shipped_model(tmp_path):
    points, gt = sphere(3000, np.random.default_rng(1))
    src = tmp_path / "in.xyz"
    write_point_cloud(src, points)
    proc = _cli(tmp_path, f"input={src}", f"output={tmp_path / 'out.ply'}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    normals = read_point_cloud(tmp_path / "out.ply").normals
    cos = np.abs(np.einsum("nd,nd->n", normals.astype(np.float64), gt))
    assert np.median(np.degrees(np.arccos(np.clip(cos, 0, 1)))) < 3.0


def test_failed_run_leaves_existing_output_intact(tmp_path, ball):
    from normalstitch.inference import CheckpointError

    src, dst = tmp_path / "in.xyz", tmp_path / "out.ply"
    write_point_cloud(src, ball[0])
    dst.write_bytes(b"previous result")
    bad_ckpt = tmp_path / "broken.ckpt"
    bad_ckpt.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError):
        _predict(input=src, output=dst, ckpt=bad_ckpt)
    assert dst.read_bytes() == b"previous result"
    assert _leftovers(tmp_path) == []


def test_write_failing_midway_keeps_old_output(tmp_path, tiny_ckpt, ball, monkeypatch):  # noqa: F811
    src, dst = tmp_path / "in.xyz", tmp_path / "out.xyz"
    write_point_cloud(src, ball[0])
    dst.write_text("previous result\n")

    def half_then_fail(handle, table, **kwargs):
        handle.write("1 2 3 0 0 1\n")  # some bytes reach the temporary file ...
        raise OSError("disk full")  # ... then the write dies

    monkeypatch.setattr(np, "savetxt", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        _predict(input=src, output=dst, ckpt=tiny_ckpt)
    assert dst.read_text() == "previous result\n"
    assert _leftovers(tmp_path) == []


def test_predict_file_keeps_large_coordinates(tmp_path, tiny_ckpt, ball):  # noqa: F811
    points = ball[0].astype(np.float64) * 10.0 + np.array([5e5, 4e6, 100.0])
    src, dst = tmp_path / "in.xyz", tmp_path / "out.npz"
    np.savetxt(src, points, fmt="%.4f")
    summary = _predict(input=src, output=dst, ckpt=tiny_ckpt)
    assert summary["points"] == 300
    out = read_point_cloud(dst)
    np.testing.assert_allclose(out.points.astype(np.float64) + out.offset, points, atol=1e-3)
    assert np.isfinite(out.normals).all()


@pytest.fixture(scope="module")
def mug_subsample(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """Every 60th row of the organised mug scan (5,120 rows, NaN pixels included)."""
    shared = shared_data_dir()
    if shared is None or not (shared / MUG).is_file():
        pytest.skip(f"shared data {MUG} not available (set NORMALSTITCH_SHARED_DATA)")
    cloud = read_point_cloud(shared / MUG)
    points = cloud.points[::60]
    path = tmp_path_factory.mktemp("mug") / "mug_sub.pcd"
    write_point_cloud(path, points, offset=cloud.offset)
    return path, points


def test_real_scan_with_nan_points(tmp_path, tiny_ckpt, mug_subsample):  # noqa: F811
    src, points = mug_subsample
    nan_in = ~np.isfinite(points).all(axis=1)
    assert nan_in.any() and (~nan_in).sum() > 500  # the scan really has NaN pixels
    dst = tmp_path / "mug_normals.ply"
    with pytest.warns(UserWarning, match="NaN/inf"):
        summary = _predict(input=src, output=dst, ckpt=tiny_ckpt)
    assert summary["dropped_non_finite"] == int(nan_in.sum())
    out = read_point_cloud(dst)
    assert out.points.shape == points.shape
    nan_out = ~np.isfinite(out.normals).all(axis=1)
    np.testing.assert_array_equal(nan_out, nan_in)
    np.testing.assert_allclose(
        np.linalg.norm(out.normals[~nan_out], axis=1), 1.0, atol=1e-5
    )
    np.testing.assert_allclose(out.points[~nan_in], points[~nan_in], atol=1e-5)


@pytest.mark.slow
def test_real_scan_full_file(tmp_path, tiny_ckpt):  # noqa: F811
    shared = shared_data_dir()
    if shared is None or not (shared / MUG).is_file():
        pytest.skip(f"shared data {MUG} not available (set NORMALSTITCH_SHARED_DATA)")
    dst = tmp_path / "mug.npy"
    proc = _cli(tmp_path, f"input={shared / MUG}", f"output={dst}", f"ckpt={tiny_ckpt}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    table = np.load(dst)
    assert table.shape == (307_200, 6)
    nan_in = ~np.isfinite(table[:, :3]).all(axis=1)
    np.testing.assert_array_equal(~np.isfinite(table[:, 3:]).all(axis=1), nan_in)


@pytest.fixture(scope="module")
def wavy_plane_with_nan():
    """A gently curved sheet (its exact normals known) with NaN rows mixed in."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-1, 1, (3000, 2))
    z = 0.1 * np.sin(2 * xy[:, 0])
    pts = np.c_[xy, z]
    gt = np.c_[-0.2 * np.cos(2 * xy[:, 0]), np.zeros(len(xy)), np.ones(len(xy))]
    gt /= np.linalg.norm(gt, axis=1, keepdims=True)
    bad = np.zeros(len(pts), bool)
    bad[[5, 700, 2999]] = True
    pts[bad] = np.nan
    return pts, gt, bad


@pytest.mark.parametrize("suffix", [".ply", ".xyz", ".txt", ".npy", ".npz", ".pcd", ".las",
                                    ".laz"])
def test_every_output_suffix_with_the_shipped_model(tmp_path, suffix, wavy_plane_with_nan):
    """predict with the shipped model, written in every format and read back: rows stay
    aligned (NaN rows where the input was NaN) and the normals are accurate."""
    pts, gt, bad = wavy_plane_with_nan
    if suffix in (".las", ".laz"):
        # LAS stores scaled integer coordinates: NaN rows are refused with a clear error
        # (tests/test_io.py); here the finite rows only
        pts, gt, bad = pts[~bad], gt[~bad], bad[~bad]
    src = tmp_path / "in.npy"
    np.save(src, pts)
    dst = tmp_path / f"out{suffix}"
    summary = _predict(input=src, output=dst)
    assert summary["points"] == len(pts) and summary["dropped_non_finite"] == bad.sum()
    back = read_point_cloud(dst)
    assert back.normals is not None and len(back.points) == len(pts)
    normals = np.asarray(back.normals, np.float64)
    assert np.isnan(normals[bad]).all() and np.isfinite(normals[~bad]).all()
    # rows are the input's rows, in order (LAS stores millimetre-scaled coordinates)
    np.testing.assert_allclose(back.absolute_points()[~bad], pts[~bad], atol=2e-3)
    cos = np.abs((normals[~bad] * gt[~bad]).sum(axis=1))
    angles = np.degrees(np.arccos(np.clip(cos, 0, 1)))
    assert np.median(angles) < 2.0, (suffix, np.median(angles))


def _no_work(monkeypatch):
    import normalstitch.inference as inference

    def refuse(*args, **kwargs):
        raise AssertionError("the inference started before the output was checked")

    monkeypatch.setattr(inference, "load_model", refuse)


@pytest.mark.parametrize("case, match", [
    ("suffix", "unsupported output suffix"),
    ("directory", "is a directory"),
    ("file_parent", "is a file"),
    ("read_only", "is not writable"),
])
def test_bad_output_fails_before_reading_or_inference(tmp_path, ball, monkeypatch, case, match):
    from normalstitch.io import PointCloudError

    points, _ = ball
    src = tmp_path / "in.xyz"
    write_point_cloud(src, points)
    out = {"suffix": tmp_path / "out.xyzw", "directory": tmp_path,
           "file_parent": src / "out.ply", "read_only": tmp_path / "ro" / "sub" / "out.ply"}[case]
    if case == "read_only":
        (tmp_path / "ro").mkdir(mode=0o500)
        # root may write anywhere: report the folder unwritable as a normal user's would be
        real_access = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == tmp_path / "ro"
                            else real_access(p, mode))
    _no_work(monkeypatch)
    with pytest.raises(PointCloudError, match=match):
        _predict(input=str(src), output=str(out))


def test_nan_rows_bound_for_las_fail_before_inference(tmp_path, ball, monkeypatch):
    from normalstitch.io import PointCloudError

    points, _ = ball
    points = points.copy()
    points[3] = np.nan
    src = tmp_path / "in.npy"
    np.save(src, points.astype(np.float32))
    _no_work(monkeypatch)
    with pytest.raises(PointCloudError, match="NaN/inf coordinates .* LAS cannot store"):
        _predict(input=str(src), output=str(tmp_path / "out.las"))
    assert not (tmp_path / "out.las").exists()


def test_a_terminated_predict_leaves_no_temporary_file(tmp_path, ball, monkeypatch):
    """SIGTERM while the output is being written: the handler turns it into SystemExit, the
    atomic writer removes its temporary file, an existing output stays as it was."""
    import signal

    import normalstitch.io.ply as ply
    from normalstitch.predict import _terminate

    points, _ = ball
    src, dst = tmp_path / "in.xyz", tmp_path / "out.ply"
    write_point_cloud(src, points)
    dst.write_bytes(b"previous result")
    real_write = ply.PlyData.write

    def killed_midway(self, stream):
        stream.write(b"ply\n")
        _terminate(signal.SIGTERM, None)  # what the installed handler does on `kill`

    monkeypatch.setattr(ply.PlyData, "write", killed_midway)
    with pytest.raises(SystemExit) as info:
        write_point_cloud(dst, points)
    assert info.value.code == 128 + signal.SIGTERM
    assert dst.read_bytes() == b"previous result"
    assert _leftovers(tmp_path) == []
    monkeypatch.setattr(ply.PlyData, "write", real_write)


@pytest.mark.parametrize("orient", ["up", "mst"])
def test_predict_orients_on_request(tmp_path, tiny_ckpt, orient):  # noqa: F811
    """orient=up: every normal has nz >= 0; orient=mst on a sphere: all outward."""
    rng = np.random.default_rng(0)
    p = rng.standard_normal((600, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    src, dst = tmp_path / "ball.xyz", tmp_path / "out.npy"
    write_point_cloud(src, p)
    summary = _predict(input=str(src), output=str(dst), ckpt=str(tiny_ckpt), orient=orient,
                       progress=False)
    assert summary["orient"] == orient
    normals = read_point_cloud(dst).normals
    if orient == "up":
        assert (normals[:, 2] >= 0).all()
    else:
        # the tiny model's normals are rough; the signs must still agree with outward
        # wherever the normal is within 60 degrees of the true one
        cos = np.einsum("nd,nd->n", normals, p)
        assert (cos[np.abs(cos) > 0.5] > 0).mean() > 0.95


def test_predict_keeps_the_inputs_fields_and_adds_a_confidence(tmp_path, tiny_ckpt, ball):  # noqa: F811
    import laspy

    points, _ = ball
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.full(3, 1e-4)
    header.offsets = np.array([500000.0, 4000000.0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = (points.astype(np.float64) + header.offsets).T
    las.intensity = np.arange(points.shape[0], dtype=np.uint16)
    las.classification = np.full(points.shape[0], 2, dtype=np.uint8)
    las.gps_time = np.linspace(0.0, 1.0, points.shape[0])
    src = tmp_path / "in.las"
    las.write(str(src))
    summary = _predict(input=src, output=tmp_path / "out.laz", ckpt=tiny_ckpt, confidence=True)
    assert summary["kept_attributes"] is True
    out = laspy.read(str(tmp_path / "out.laz"))
    assert out.header.point_format.id == 3
    for name in las.point_format.dimension_names:
        np.testing.assert_array_equal(np.asarray(out[name]), np.asarray(las[name]), err_msg=name)
    normals = np.stack([out.nx, out.ny, out.nz], 1)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    conf = np.asarray(out["confidence"])
    assert conf.shape == (points.shape[0],) and (conf >= 0).all() and (conf <= 1).all()
    plain = _predict(input=src, output=tmp_path / "plain.las", ckpt=tiny_ckpt,
                     keep_attributes=False)
    assert plain["kept_attributes"] is False
    again = laspy.read(str(tmp_path / "plain.las"))
    assert again.header.point_format.id == 0
    assert "confidence" not in again.point_format.extra_dimension_names
