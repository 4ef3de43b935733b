"""Shape sources (synthetic, meshes, PCPNet files) and the generated-cloud cache."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from normalstitch.data import (
    CATEGORIES,
    CombinedSource,
    MeshSource,
    PCPNetSource,
    Shape,
    SyntheticSource,
)
from normalstitch.data import cache as cache_mod
from normalstitch.data.sources import generated as sources_mod
from normalstitch.io import shared_data_dir


def _shared(*parts: str) -> Path:
    root = shared_data_dir()
    folder = None if root is None else root.joinpath(*parts)
    if folder is None or not folder.exists():
        pytest.skip(f"shared data {'/'.join(parts)} not available (set NORMALSTITCH_SHARED_DATA)")
    return folder


def _same(a: list[Shape], b: list[Shape]) -> None:
    assert [s.name for s in a] == [s.name for s in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.points, y.points)
        np.testing.assert_array_equal(x.normals, y.normals)
        np.testing.assert_array_equal(x.eval_idx, y.eval_idx)


# ------------------------------------------------------------------ synthetic


def test_synthetic_one_shape_per_shape_and_category():
    shapes = SyntheticSource(["sphere", "cube"], num_points=2000, eval_points=500).shapes()
    assert len(shapes) == 12
    assert [s.category for s in shapes[:6]] == list(CATEGORIES)
    assert {s.base_name for s in shapes} == {"sphere", "cube"}
    for s in shapes:
        assert len(s) == 2000 and s.eval_idx.shape == (500,)
        np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-6)
    clean = shapes[0]
    np.testing.assert_allclose(clean.normals, clean.points / np.linalg.norm(
        clean.points, axis=1, keepdims=True), atol=1e-6)


def test_synthetic_deterministic_and_independent_per_variant():
    a = SyntheticSource(["torus"], num_points=1000, seed=5).shapes()
    b = SyntheticSource(["torus"], num_points=1000, seed=5).shapes()
    _same(a, b)
    c = SyntheticSource(["torus"], num_points=1000, seed=6).shapes()
    assert not np.array_equal(a[0].points, c[0].points)
    # a variant does not depend on which other categories are generated
    d = SyntheticSource(["torus"], num_points=1000, seed=5, categories=["high"]).shapes()
    np.testing.assert_array_equal(d[0].points, a[3].points)


def test_synthetic_bad_arguments():
    with pytest.raises(ValueError, match=r"unknown shapes \['spere'\].*sphere"):
        SyntheticSource(["spere"])
    with pytest.raises(ValueError, match="unknown categories"):
        SyntheticSource(["sphere"], categories=["noisy"])
    with pytest.raises(ValueError, match="num_points"):
        SyntheticSource(["sphere"], num_points=0)
    with pytest.raises(ValueError, match="seed"):
        SyntheticSource(["sphere"], seed=-1)
    with pytest.raises(ValueError, match="unknown key"):
        SyntheticSource(["sphere"], noise_fractions={"huge": 0.1})


def test_synthetic_noise_and_density_options_reach_the_variants():
    kw = dict(num_points=20_000, categories=["high", "gradient"])
    base = SyntheticSource(["plane"], density={"axis": 0}, **kw).shapes()
    louder = SyntheticSource(["plane"], noise_fractions={"high": 0.024}, **kw).shapes()
    ratio = louder[0].points[:, 2].std() / base[0].points[:, 2].std()
    assert abs(ratio - 2.0) < 0.1
    flat = SyntheticSource(["plane"], density={"axis": 0, "gradient_ratio": 1.0}, **kw).shapes()
    # ratio 1 means uniform: the gradient disappears
    assert abs((flat[1].points[:, 0] < 0).mean() - 0.5) < 0.02
    assert (base[1].points[:, 0] < 0).mean() > 0.6


# ------------------------------------------------------------------ cache


def test_cache_hit_returns_identical_arrays_without_regenerating(tmp_path, monkeypatch):
    kw = dict(num_points=1500, categories=["none", "med"], cache_dir=tmp_path)
    first = SyntheticSource(["cone"], **kw).shapes()
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 2

    def boom(*args, **kwargs):
        raise AssertionError("generated despite a warm cache")

    monkeypatch.setattr(sources_mod, "make_variant", boom)
    _same(first, SyntheticSource(["cone"], **kw).shapes())


@pytest.mark.parametrize(
    "change",
    [{"num_points": 1600}, {"seed": 1}, {"eval_points": 100},
     {"noise_fractions": {"med": 0.01}}, {"density": {"num_stripes": 4}}],
)
def test_cache_changed_parameter_misses(tmp_path, change):
    kw = dict(num_points=1500, categories=["med", "stripes"], cache_dir=tmp_path)
    SyntheticSource(["cone"], **kw).shapes()
    before = set(tmp_path.glob("*.npz"))
    shapes = SyntheticSource(["cone"], **{**kw, **change}).shapes()
    after = set(tmp_path.glob("*.npz"))
    # exactly the variants that the parameter affects get new files
    affects = {"noise_fractions": 1, "density": 1}.get(next(iter(change)), 2)
    assert len(after - before) == affects
    if "num_points" in change:
        assert len(shapes[0]) == 1600


def test_cache_key_covers_version(monkeypatch):
    key = cache_mod.cache_key({"a": 1})
    assert key == cache_mod.cache_key({"a": 1}) != cache_mod.cache_key({"a": 2})
    monkeypatch.setattr(cache_mod, "CACHE_VERSION", cache_mod.CACHE_VERSION + 1)
    assert cache_mod.cache_key({"a": 1}) != key


@pytest.mark.parametrize("damage", ["garbage", "truncate", "foreign", "invalid"])
def test_corrupt_cache_file_is_regenerated(tmp_path, damage, caplog):
    kw = dict(num_points=1000, categories=["low"], cache_dir=tmp_path)
    good = SyntheticSource(["capsule"], **kw).shapes()
    (path,) = tmp_path.glob("*.npz")
    if damage == "garbage":
        path.write_bytes(b"not an npz file at all")
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "foreign":
        np.savez(path, points=np.zeros((3, 3)))
    else:  # a well-formed file whose normals are not unit must not be trusted
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        arrays["normals"] = arrays["normals"] * 3
        np.savez(path, **arrays)
    with caplog.at_level(logging.WARNING):
        again = SyntheticSource(["capsule"], **kw).shapes()
    _same(good, again)
    assert "regenerating" in caplog.text
    # and the file was rewritten with the good cloud
    key = path.stem.rsplit("-", 1)[1]
    with np.load(path) as data:
        assert str(data["key"]).startswith(key)
        np.testing.assert_array_equal(data["points"], good[0].points)


# ------------------------------------------------------------------ meshes


CUBE_OFF = """OFF
8 12 0
0 0 0
4 0 0
4 4 0
0 4 0
0 0 4
4 0 4
4 4 4
0 4 4
3 0 2 1
3 0 3 2
3 4 5 6
3 4 6 7
3 0 1 5
3 0 5 4
3 2 3 7
3 2 7 6
3 1 2 6
3 1 6 5
3 0 4 7
3 0 7 3
"""


def test_mesh_source_cube_axis_aligned_normals(tmp_path):
    (tmp_path / "cube.off").write_text(CUBE_OFF)
    (tmp_path / "notes.txt").write_text("not a mesh")
    source = MeshSource(root=tmp_path, num_points=3000, eval_points=200)
    shapes = source.shapes()
    assert [s.name for s in shapes] == [f"cube{suffix}" for suffix in
                                         ("", "_noise_white_1.00e-02", "_noise_white_5.00e-02",
                                          "_noise_white_1.00e-01", "_ddist_minmax",
                                          "_ddist_minmax_layers")]
    clean = shapes[0]
    # normalised: centred, unit bounding-box diagonal (side 1/sqrt(3))
    side = 1 / np.sqrt(3)
    np.testing.assert_allclose(clean.points.min(axis=0), -side / 2, atol=1e-6)
    np.testing.assert_allclose(clean.points.max(axis=0), side / 2, atol=1e-6)
    for s in shapes:
        np.testing.assert_allclose(np.abs(s.normals).max(axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(np.sort(np.abs(s.normals), axis=1)[:, :2], 0.0, atol=1e-6)
    # clean points lie on the face their normal names
    axis = np.abs(clean.normals).argmax(axis=1)
    coord = clean.points[np.arange(len(clean)), axis]
    np.testing.assert_allclose(np.abs(coord), side / 2, atol=1e-6)


def test_mesh_source_open_mesh_names_and_cache(tmp_path):
    mesh_dir = tmp_path / "meshes"
    mesh_dir.mkdir()
    (mesh_dir / "cube.off").write_text(CUBE_OFF)
    # an open mesh: a single square, two triangles
    (mesh_dir / "square.off").write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
                                         "3 0 1 2\n3 0 2 3\n")
    only = MeshSource(root=mesh_dir, names=["square"], num_points=500, categories=["none"])
    (square,) = only.shapes()
    np.testing.assert_allclose(np.abs(square.normals[:, 2]), 1.0, atol=1e-6)
    np.testing.assert_allclose(square.points[:, 2], 0.0, atol=1e-7)
    with pytest.raises(ValueError, match=r"no mesh named \['sphere'\].*available"):
        MeshSource(root=mesh_dir, names=["sphere"])
    kw = dict(root=mesh_dir, num_points=500, categories=["low"], cache_dir=tmp_path / "c")
    first = MeshSource(**kw).shapes()
    _same(first, MeshSource(**kw).shapes())
    # an edited mesh (new size/mtime) is resampled
    (mesh_dir / "square.off").write_text("OFF\n4 2 0\n0 0 0\n2 0 0\n2 1 0\n0 1 0\n"
                                         "3 0 1 2\n3 0 2 3\n")
    assert len(list((tmp_path / "c").glob("square*.npz"))) == 1
    MeshSource(**kw).shapes()
    assert len(list((tmp_path / "c").glob("square*.npz"))) == 2


def test_mesh_source_missing_folder_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="not a folder"):
        MeshSource(root=tmp_path / "nope")
    with pytest.raises(ValueError, match="no mesh files"):
        MeshSource(root=tmp_path)
    monkeypatch.setenv("NORMALSTITCH_SHARED_DATA", str(tmp_path / "absent"))
    with pytest.raises(ValueError, match="NORMALSTITCH_SHARED_DATA"):
        MeshSource()


def test_mesh_source_real_train_meshes():
    _shared("meshes", "train")
    shapes = MeshSource(split="train", num_points=2000, categories=["none"],
                        eval_points=100).shapes()
    names = {s.name for s in shapes}
    from tests.test_io_shared_data import TRAIN_MESHES

    assert names == set(TRAIN_MESHES)  # every mesh of the folder, named by its file stem
    for s in shapes:
        assert len(s) == 2000
        diagonal = np.linalg.norm(s.points.max(axis=0) - s.points.min(axis=0))
        assert 0.9 < diagonal <= 1.0 + 1e-5, (s.name, diagonal)
        np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-5)


# ------------------------------------------------------------------ PCPNet


def test_pcpnet_source_real_armadillo(tmp_path):
    root = _shared("pcpnet")
    if not (root / "armadillo100k.xyz").is_file():
        pytest.skip("armadillo100k not in the shared data")
    (tmp_path / "mine.txt").write_text("armadillo100k\n")
    (shape,) = PCPNetSource(root=None, list_file=tmp_path / "mine.txt").shapes()
    assert shape.name == shape.base_name == "armadillo100k"
    assert shape.category == "none"
    assert shape.points.shape == (100_000, 3) and shape.points.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(shape.normals, axis=1), 1.0, atol=1e-5)
    assert shape.eval_idx.shape == (5000,)
    first = int((root / "armadillo100k.pidx").read_text().split()[0])
    assert shape.eval_idx[0] == first  # the published subset, in file order


def test_pcpnet_source_layout_and_missing_shapes(tmp_path, caplog):
    rng = np.random.default_rng(0)
    pts = rng.random((50, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (50, 1))
    for name in ("flat", "flat_noise_white_1.00e-01"):
        np.savetxt(tmp_path / f"{name}.xyz", pts)
        np.savetxt(tmp_path / f"{name}.normals", nrm)
    np.savetxt(tmp_path / "flat.pidx", np.array([3, 1, 4]), fmt="%d")
    np.savetxt(tmp_path / "ghost_ddist_minmax.xyz", pts)  # no normals
    (tmp_path / "lists").mkdir()
    (tmp_path / "lists" / "two.txt").write_text("flat\nflat_noise_white_1.00e-01\n")
    (tmp_path / "lists" / "three.txt").write_text(
        "flat\nflat_noise_white_1.00e-01\nghost_ddist_minmax\nnowhere\n")

    flat, noisy = PCPNetSource(root=tmp_path, list_file="two.txt", eval_points=20).shapes()
    np.testing.assert_array_equal(flat.eval_idx, [3, 1, 4])  # .pidx as published
    assert (noisy.category, noisy.base_name) == ("high", "flat")
    assert noisy.eval_idx.shape == (20,)  # no .pidx: seeded subset
    again = PCPNetSource(root=tmp_path, list_file="two.txt", eval_points=20).shapes()[1]
    np.testing.assert_array_equal(noisy.eval_idx, again.eval_idx)

    with pytest.raises(ValueError, match="ghost_ddist_minmax, nowhere"):
        PCPNetSource(root=tmp_path, list_file="three.txt")
    with caplog.at_level(logging.WARNING):
        kept = PCPNetSource(root=tmp_path, list_file="three.txt", skip_missing=True).shapes()
    assert [s.name for s in kept] == ["flat", "flat_noise_white_1.00e-01"]
    assert "ghost_ddist_minmax" in caplog.text
    with pytest.raises(ValueError, match="list file 'absent.txt' not found"):
        PCPNetSource(root=tmp_path, list_file="absent.txt")


# ------------------------------------------------------------------ combined


def test_combined_source_concatenates_parts_in_order(tmp_path):
    (tmp_path / "cube.off").write_text(CUBE_OFF)
    meshes = MeshSource(root=tmp_path, num_points=500, categories=["none", "high"],
                        eval_points=40)
    shapes = SyntheticSource(["sphere", "plane"], num_points=300, categories=["gradient"],
                             eval_points=30)
    combined = CombinedSource([meshes, shapes])
    _same(combined.shapes(), meshes.shapes() + shapes.shapes())
    assert [s.name for s in combined.shapes()] == [
        "cube", "cube_noise_white_1.00e-01", "sphere_ddist_minmax", "plane_ddist_minmax"]


def test_combined_source_errors(tmp_path):
    one = SyntheticSource(["sphere"], num_points=200, categories=["none"], eval_points=20)
    with pytest.raises(ValueError, match=r"\['sphere'\] occur in more than one source"):
        CombinedSource([one, SyntheticSource(["sphere"], num_points=300, categories=["none"],
                                             eval_points=20)]).shapes()
    with pytest.raises(ValueError, match="at least one source"):
        CombinedSource([])
    with pytest.raises(ValueError, match=r"entry 1 \(dict\) has no \.shapes\(\)"):
        CombinedSource([one, {"_target_": "x"}])
