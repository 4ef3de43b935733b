"""The first hour of a new user (issue 33): the top-level API, the project's own cloud
object as input, and thread settings that keep a busy machine usable."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import numpy as np
import pytest

import normalstitch
from normalstitch.io import read_point_cloud, write_point_cloud
from tests.conftest import CONF_DIR, predict_config, unit_sphere_points


def test_the_top_level_api_has_real_signatures_and_names():
    public = {"NormalEstimator", "estimate_normals", "load_model", "read_point_cloud",
              "write_point_cloud"}
    assert public <= set(dir(normalstitch)) and public <= set(normalstitch.__all__)
    params = inspect.signature(normalstitch.estimate_normals).parameters
    assert "checkpoint" in params and "orient" in params  # not (*args, **kwargs)
    assert "Estimates unit normals" in normalstitch.estimate_normals.__doc__


def test_estimate_takes_the_projects_own_cloud_and_keeps_its_attributes(tiny_ckpt, tmp_path):
    from normalstitch import NormalEstimator, load_model

    pts = unit_sphere_points(400)
    write_point_cloud(tmp_path / "a.ply", pts, fields={"intensity": np.arange(400, dtype=np.uint16)})
    cloud = read_point_cloud(tmp_path / "a.ply")
    out = NormalEstimator(load_model(tiny_ckpt)).estimate(cloud, orient="up")
    assert out is not cloud and cloud.normals is None
    assert out.normals.shape == (400, 3) and np.isfinite(out.normals).all()
    assert (out.normals[:, 2] >= 0).all()  # oriented in the file's frame
    write_point_cloud(tmp_path / "b.ply", out.points, out.normals, like=out)
    back = read_point_cloud(tmp_path / "b.ply")
    assert np.array_equal(back.record.attributes()["intensity"], np.arange(400))
    np.testing.assert_allclose(back.normals, out.normals, atol=1e-6)


def test_importing_normalstitch_makes_openmp_threads_wait_passively():
    """Spinning OpenMP waits doubled the demo's CPU time beside one busy process (60 s
    against 31 s for one epoch); the policy must be set before torch loads the runtime."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    code = "import normalstitch, os, torch; print(os.environ['OMP_WAIT_POLICY'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "PASSIVE"
    env["OMP_WAIT_POLICY"] = "ACTIVE"  # a user's own choice wins
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "ACTIVE"


def test_a_missing_input_is_one_clear_line_not_a_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "normalstitch.predict", "input=missing.xyz",
                           "output=out.ply"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300, env={k: v for k, v in os.environ.items()
                                            if k != "HYDRA_FULL_ERROR"})
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert "normalstitch-predict: error: 'missing.xyz': file not found" in proc.stderr
    debug = subprocess.run([sys.executable, "-m", "normalstitch.predict", "input=missing.xyz",
                            "output=out.ply"], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300, env={**os.environ, "HYDRA_FULL_ERROR": "1"})
    assert debug.returncode != 0 and "Traceback" in debug.stderr


def test_predict_help_explains_every_option_with_examples():
    from omegaconf import OmegaConf

    proc = subprocess.run([sys.executable, "-m", "normalstitch.predict", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    # its own keys and those of the inference node it shares with evaluate
    keys = [k for name in ("predict.yaml", "inference/default.yaml")
            for k in OmegaConf.load(CONF_DIR / name) if k not in ("defaults", "hydra")]
    assert {"ckpt", "refine", "fit_head"} <= set(keys)
    lines = {line.split()[0]: line for line in proc.stdout.splitlines()
             if line.startswith("  ") and line.split()}
    for key in keys:
        assert key in lines, key
        assert len(lines[key].split("]", 1)[1].strip()) > 3, f"{key} has no explanation"
    assert "examples:" in proc.stdout and "normalstitch-predict input=" in proc.stdout
    assert "data/" not in proc.stdout  # not the training groups


def test_predict_runs_a_classical_baseline_by_name(tmp_path):
    from omegaconf import OmegaConf

    from normalstitch.predict import predict_file

    pts = unit_sphere_points(2000)
    pts[5] = np.nan
    np.savetxt(tmp_path / "s.xyz", pts)
    cfg = predict_config(input=tmp_path / "s.xyz", output=tmp_path / "o.ply", method="jet_k18")
    summary = predict_file(cfg)
    assert summary["method"] == "jet_k18" and summary["dropped_non_finite"] == 1
    normals = read_point_cloud(tmp_path / "o.ply").normals
    good = np.isfinite(pts).all(axis=1)
    cos = np.abs((normals[good] * pts[good]).sum(axis=1))
    assert np.degrees(np.arccos(np.clip(cos, 0, 1))).max() < 1.0
    assert np.isnan(normals[5]).all()
    with pytest.raises(ValueError, match="confidence=true needs the network"):
        predict_file(OmegaConf.merge(cfg, {"confidence": True}))
    with pytest.raises(ValueError, match="expected <method>_<scale>"):
        predict_file(OmegaConf.merge(cfg, {"method": "svm"}))


def _predict_cfg(tmp_path, **overrides):
    return predict_config(**overrides)


def test_pdal_naming_curvature_kept_dates_and_replaced_normals_said(tmp_path, caplog):
    """What PDAL and CloudCompare users expect of a LAS output (issue 33, item 11)."""
    import laspy

    from normalstitch.predict import predict_file

    pts = unit_sphere_points(800).astype(np.float64) * 10
    header = laspy.LasHeader(point_format=0, version="1.4")
    header.scales = [0.001] * 3
    header.add_extra_dims([laspy.ExtraBytesParams(name=n, type=np.float32) for n in ("nx", "ny", "nz")])
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts.T
    las.write(str(tmp_path / "in.las"))
    raw = bytearray((tmp_path / "in.las").read_bytes())
    raw[90:94] = b"\x00\x00\x00\x00"  # no creation date, as simple.las
    (tmp_path / "in.las").write_bytes(bytes(raw))
    with caplog.at_level("WARNING"):
        predict_file(_predict_cfg(tmp_path, input=str(tmp_path / "in.las"),
                                  output=str(tmp_path / "out.las"), method="pca_k20",
                                  normal_names="pdal", curvature=True))
    assert "already has its normals" in caplog.text
    out = laspy.read(str(tmp_path / "out.las"))
    assert {"NormalX", "NormalY", "NormalZ", "Curvature"} <= set(out.point_format.extra_dimension_names)
    assert out.header.creation_date is None  # kept unset, not today's date
    normal = np.c_[out["NormalX"], out["NormalY"], out["NormalZ"]]
    assert np.degrees(np.arccos(np.clip(np.abs((normal * pts / 10).sum(1)), 0, 1))).max() < 10
    assert 0 <= float(np.min(out["Curvature"])) and float(np.max(out["Curvature"])) < 0.05


def test_ply_colours_become_standard_las_rgb(tmp_path):
    import laspy
    from plyfile import PlyData, PlyElement

    from normalstitch.predict import predict_file

    pts = unit_sphere_points(500)
    v = np.zeros(500, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    v["x"], v["y"], v["z"] = pts.T
    v["red"], v["green"], v["blue"] = 255, 128, 0
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "c.ply"))
    predict_file(_predict_cfg(tmp_path, input=str(tmp_path / "c.ply"),
                              output=str(tmp_path / "c.las"), method="jet_k18"))
    out = laspy.read(str(tmp_path / "c.las"))
    assert out.header.point_format.id == 2
    assert int(out.red[0]) == 65535 and int(out.green[0]) == 128 * 257 and int(out.blue[0]) == 0


def test_the_readme_says_how_to_run_the_commands_and_shows_the_quick_switches():
    readme = (CONF_DIR.parent / "README.md").read_text()
    assert "source .venv/bin/activate" in readme  # the .venv the python -m lines need
    assert "scale=tiny" in readme and "debug=fast" in readme
    assert "Angle-error render:" in readme  # what make demo ends with now
    assert "val/rmse_avg                   12.054" in readme  # and the average it prints
