"""``predict`` over many files (issue 32 item 1): folders, globs, list files and lists into
``output_dir``; every LAS field of every tile kept; skip and resume; failures recorded with
an honest exit status; names checked before any work; ``estimate_files``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import normalstitch
from normalstitch.batch import plan_jobs, run_config
from normalstitch.io import read_point_cloud, write_point_cloud
from normalstitch.io.file_sets import expand_inputs
from tests.conftest import need_shared, predict_config, unit_sphere_points
from tests.test_predict import _cli, _leftovers

AUTZEN = "scans/autzen_trim.laz"


def split_las(src: Path, folder: Path, tiles: int, every: int = 1) -> list[Path]:
    """``src`` cut into ``tiles`` LAZ files along x (every ``every``-th point), each with
    the source's header: point format, scales, offsets, VLRs and every field."""
    import laspy

    las = laspy.read(str(src))
    keep = np.arange(0, len(las.points), every)
    order = keep[np.argsort(np.asarray(las.x)[keep], kind="stable")]
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, rows in enumerate(np.array_split(order, tiles)):
        tile = laspy.LasData(las.header)
        tile.points = las.points[np.sort(rows)]
        paths.append(folder / f"tile_{i:02d}.laz")
        tile.write(str(paths[-1]))
    return paths


def _same_las(a: Path, b: Path, *, normals_atol: float | None = None) -> None:
    """Every point record field and the header of ``b`` equal ``a``'s (``b`` may add the
    normals; with ``normals_atol`` both have them and they agree)."""
    import laspy

    x, y = laspy.read(str(a)), laspy.read(str(b))
    assert y.header.point_format.id == x.header.point_format.id
    assert y.header.version == x.header.version
    np.testing.assert_array_equal(y.header.scales, x.header.scales)
    np.testing.assert_array_equal(y.header.offsets, x.header.offsets)
    assert [v.record_id for v in y.header.vlrs if v.record_id != 4] == \
        [v.record_id for v in x.header.vlrs if v.record_id != 4]  # 4: extra-bytes description
    for name in x.point_format.dimension_names:
        if name in ("nx", "ny", "nz") and normals_atol is not None:
            np.testing.assert_allclose(y[name], x[name], atol=normals_atol, err_msg=f"{b}: {name}")
        else:
            np.testing.assert_array_equal(np.asarray(y[name]), np.asarray(x[name]),
                                          err_msg=f"{b}: {name}")


@pytest.fixture(scope="module")
def tiles(tmp_path_factory) -> list[Path]:
    """20 LAZ tiles of the Autzen scan, every 5th point (1,100 points each)."""
    return split_las(need_shared(AUTZEN), tmp_path_factory.mktemp("tiles") / "tiles", 20, every=5)


def _clouds(folder: Path, names: list[str], n: int = 400) -> list[Path]:
    """Small unit spheres saved under ``names`` in ``folder`` (any suffix, any subfolder)."""
    paths = []
    for k, name in enumerate(names):
        path = folder / name
        write_point_cloud(path, unit_sphere_points(n, seed=k))
        paths.append(path)
    return paths


def test_a_folder_of_20_laz_tiles_keeps_every_field_of_every_tile(tiles, tmp_path):
    out = tmp_path / "normals"
    summary = normalstitch.estimate_files(tiles[0].parent, out, method="jet_k18", progress=True)
    assert summary.ok and len(summary.written) == 20 and not summary.skipped
    assert summary.points == sum(read_point_cloud(t).points.shape[0] for t in tiles)
    assert sorted(p.name for p in out.iterdir()) == [t.name for t in tiles]  # no temporaries
    for tile in tiles:
        _same_las(tile, out / tile.name)
        normals = read_point_cloud(out / tile.name).normals
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    assert "20 files: 20 written (22,000 points), 0 skipped, 0 failed" in summary.report()


def test_folder_glob_list_file_and_list_name_the_inputs(tmp_path):
    data = tmp_path / "data"
    _clouds(data, ["b.xyz", "a.ply", "sub/c.pcd", ".hidden.xyz"], n=20)
    (data / "notes.md").write_text("not a cloud\n")
    (data / "out").mkdir()
    write_point_cloud(data / "out" / "a.ply", unit_sphere_points(20))  # an earlier output

    def names(spec, **kw):
        return [(str(src.resolve().relative_to(tmp_path.resolve())), str(name)) for src, name in
                expand_inputs(spec, exclude=data / "out", **kw)]

    assert names(data) == [("data/a.ply", "a.ply"), ("data/b.xyz", "b.xyz")]
    assert names(data, recursive=True) == [("data/a.ply", "a.ply"), ("data/b.xyz", "b.xyz"),
                                          ("data/sub/c.pcd", "sub/c.pcd")]
    assert names(str(data / "*.xyz")) == [("data/b.xyz", "b.xyz")]
    assert names(str(data / "**" / "*.pcd"), recursive=True) == [("data/sub/c.pcd", "c.pcd")]
    listing = tmp_path / "lists" / "todo.txt"
    listing.parent.mkdir()
    listing.write_text("# the good ones\n../data/b.xyz\n\n  ../data/sub/c.pcd  \n")
    assert names(f"@{listing}") == [("data/b.xyz", "b.xyz"), ("data/sub/c.pcd", "c.pcd")]
    assert names([str(data / "a.ply"), str(data / "sub")]) == [("data/a.ply", "a.ply"),
                                                               ("data/sub/c.pcd", "c.pcd")]
    with pytest.raises(ValueError, match="matches no file"):
        expand_inputs(str(data / "*.laz"))
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "notes.md").write_text("not a cloud\n")
    with pytest.raises(ValueError, match="holds no point-cloud file.*recursive=true"):
        expand_inputs(tmp_path / "docs")
    with pytest.raises(ValueError, match="list file not found"):
        expand_inputs("@" + str(tmp_path / "missing.txt"))


def test_a_hydra_list_and_format_run_through_predicts_config(tmp_path):
    a, b = _clouds(tmp_path, ["a.xyz", "b.npy"])
    cfg = predict_config(input=[str(a), str(b)], output_dir=tmp_path / "out", format="ply",
                         method="pca_k18", device="cpu")
    summary = run_config(cfg)
    assert summary.ok and [Path(s["output"]).name for s in summary.written] == ["a.ply", "b.ply"]
    for src in (a, b):
        out = read_point_cloud(tmp_path / "out" / f"{src.stem}.ply")
        np.testing.assert_allclose(out.points, read_point_cloud(src).points, atol=1e-6)
        cos = np.abs((out.normals * out.points).sum(axis=1))
        assert np.median(np.degrees(np.arccos(np.clip(cos, 0, 1)))) < 3.0
    with pytest.raises(ValueError, match="glob or list: give output_dir=DIR instead of output="):
        run_config(predict_config(input=str(tmp_path / "*.xyz"), output="x.ply"))
    with pytest.raises(ValueError, match="is a folder, glob or list: give output_dir=DIR"):
        run_config(predict_config(input=str(tmp_path)))
    with pytest.raises(ValueError, match="format=xyzw cannot be written"):
        run_config(predict_config(input=str(tmp_path), output_dir=tmp_path / "o", format="xyzw"))


def test_names_are_checked_before_any_work(tmp_path, monkeypatch):
    import normalstitch.predict as predict

    runs = tmp_path / "runs"
    _clouds(runs, ["one/x.xyz", "two/x.xyz"], n=20)
    (tmp_path / "m.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    monkeypatch.setattr(predict, "predict_file", lambda *a, **k: pytest.fail("work started"))
    with pytest.raises(ValueError, match=r"one/x.xyz, .*two/x.xyz -> .*out/x.xyz.*recursive=true"):
        normalstitch.estimate_files([runs / "one", runs / "two"], tmp_path / "out")
    with pytest.raises(ValueError, match="m.off: no writer keeps this format; give format="):
        normalstitch.estimate_files(tmp_path / "m.off", tmp_path / "out")
    with pytest.raises(ValueError, match="x.xyz: the output would replace its input"):
        normalstitch.estimate_files(runs / "one", runs / "one")
    with pytest.raises(ValueError, match="unknown settings orientation"):
        normalstitch.estimate_files(runs / "one", tmp_path / "out", orientation="up")
    assert not (tmp_path / "out").exists()
    # both subfolders under one recursive run keep their names apart
    jobs = plan_jobs(expand_inputs(runs, recursive=True), tmp_path / "out")
    assert [str(j.output.relative_to(tmp_path)) for j in jobs] == ["out/one/x.xyz", "out/two/x.xyz"]


def test_existing_outputs_are_skipped_and_overwrite_redoes_them(tmp_path):
    inputs = _clouds(tmp_path / "in", ["a.xyz", "b.xyz", "c.xyz"])
    out = tmp_path / "out"
    out.mkdir()
    (out / "b.xyz").write_text("done earlier\n")
    # what a SIGKILL while writing c.xyz leaves (atomic_write's temporary): removed on resume
    (out / ".c.xyz.k2j4_x9q.tmp").write_text("half")
    summary = normalstitch.estimate_files(tmp_path / "in", out, method="jet_k18", progress=False)
    assert [Path(s["input"]).name for s in summary.written] == ["a.xyz", "c.xyz"]
    assert [job.output.name for job in summary.skipped] == ["b.xyz"]
    assert (out / "b.xyz").read_text() == "done earlier\n" and _leftovers(out) == []
    assert "skipped, the output exists (overwrite=true redoes them): " in summary.report()
    again = normalstitch.estimate_files(tmp_path / "in", out, method="jet_k18", progress=False)
    assert not again.written and len(again.skipped) == 3 and again.ok
    redone = normalstitch.estimate_files(inputs, out, method="jet_k18", overwrite=True,
                                         progress=False)
    assert len(redone.written) == 3 and np.loadtxt(out / "b.xyz").shape == (400, 6)


def test_the_network_is_loaded_once_for_all_files(tmp_path, tiny_ckpt, monkeypatch):
    import normalstitch.inference as inference

    loads = []
    real = inference.load_model
    monkeypatch.setattr(inference, "load_model", lambda *a, **k: loads.append(a) or real(*a, **k))
    _clouds(tmp_path / "in", ["a.xyz", "b.ply", "c.pcd"])
    summary = normalstitch.estimate_files(tmp_path / "in", tmp_path / "out", checkpoint=tiny_ckpt,
                                          device="cpu", confidence=True, progress=False)
    assert summary.ok and len(loads) == 1
    assert all(s["method"] == "network" and s["patches"] for s in summary.written)
    assert "confidence" in read_point_cloud(tmp_path / "out" / "b.ply").record.attributes()


def test_the_bar_counts_points_from_las_headers_else_bytes(tiles, tmp_path):
    from normalstitch.batch import Job, _work_sizes
    from normalstitch.io.formats import header_point_count

    las_jobs = [Job(t, tmp_path / t.name) for t in tiles[:2]]
    assert _work_sizes(las_jobs, header_point_count) == ([1100, 1100], "point")
    (xyz,) = _clouds(tmp_path, ["a.xyz"])
    sizes, unit = _work_sizes([*las_jobs, Job(xyz, tmp_path / "o.xyz")], header_point_count)
    assert unit == "B" and sizes == [tiles[0].stat().st_size, tiles[1].stat().st_size,
                                     xyz.stat().st_size]


def test_cli_a_corrupt_file_among_good_ones_fails_alone_with_exit_1(tmp_path):
    _clouds(tmp_path / "in", ["a.xyz", "c.xyz"])
    (tmp_path / "in" / "b.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\ngarbage")
    proc = _cli(tmp_path, f"input='{tmp_path / 'in'}/*'", f"output_dir={tmp_path / 'out'}",
                "method=jet_k18")
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.xyz", "c.xyz"]
    assert "3 files: 2 written (800 points), 0 skipped, 1 failed" in proc.stdout
    assert "FAILED " in proc.stdout and "b.ply" in proc.stdout.split("FAILED ")[1]
    assert "not a readable PLY file" in proc.stdout and "Traceback" not in proc.stderr
    again = _cli(tmp_path, f"input={tmp_path / 'in'}", f"output_dir={tmp_path / 'out'}",
                 "method=jet_k18")  # a re-run redoes only the failure (and fails again)
    assert again.returncode == 1 and "3 files: 0 written (0 points), 2 skipped, 1 failed" in again.stdout


@pytest.mark.slow
def test_kill_9_then_the_same_command_resumes_to_a_clean_runs_outputs(tmp_path, tiny_ckpt):
    """SIGKILL once the first output appears, run again: every output complete, equal to a
    clean run's, with no temporary file left."""
    tiles = split_las(need_shared(AUTZEN), tmp_path / "tiles", 20, every=2)
    args = [sys.executable, "-m", "normalstitch.predict", f"input={tmp_path / 'tiles'}",
            f"ckpt={tiny_ckpt}", "device=cpu", "progress=false"]
    env = {**os.environ, "NORMALSTITCH_CACHE": str(tmp_path / "cache")}
    out = tmp_path / "out"
    proc = subprocess.Popen([*args, f"output_dir={out}"], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not any(out.glob("tile_*.laz")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(out.glob("tile_*.laz"))
    assert 1 <= len(done) < 20, "the run was not cut short; make the tiles larger"
    resumed = subprocess.run([*args, f"output_dir={out}"], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=1200)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"20 files: {20 - len(done)} written" in resumed.stdout
    assert f"{len(done)} skipped, 0 failed" in resumed.stdout
    clean = subprocess.run([*args, f"output_dir={tmp_path / 'clean'}"], env=env, cwd=tmp_path,
                           capture_output=True, text=True, timeout=1200)
    assert clean.returncode == 0, clean.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [t.name for t in tiles]
    for tile in tiles:
        _same_las(tile, out / tile.name)
        _same_las(tmp_path / "clean" / tile.name, out / tile.name, normals_atol=1e-6)
