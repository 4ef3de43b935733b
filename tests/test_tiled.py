"""Tiled estimation of large files (``normalstitch.inference.tiles`` / ``.tiled``): the plan
covers every point once with halos a patch wide, and a tiled run equals the whole-cloud run
(same FPS layout, same seed) on a LAS and an ``.npy``, keeping every field in input order."""

from __future__ import annotations

import laspy
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from normalstitch.data.synthetic import torus
from normalstitch.geometry.orient import orient_normals
from normalstitch.inference import NormalEstimator, estimate_tiled, load_model
from normalstitch.inference.tiles import (
    cell_index,
    grid_shape,
    halo_width,
    patch_radius,
    plan_tiles,
)
from normalstitch.io import PointCloudError, read_point_cloud


def _pca_predict(points, qst_points=None, fit_head=True):
    """A cheap stand-in network that still depends on the patch: every member gets the
    patch's PCA normal, so a different patch layout gives different normals."""
    centred = points - points.mean(dim=1, keepdim=True)
    _, vectors = torch.linalg.eigh(centred.transpose(1, 2) @ centred)
    normal = vectors[..., 0]
    b, k, _ = points.shape
    return normal[:, None, :].expand(b, k, 3).contiguous(), torch.ones(b, k)


@pytest.fixture(scope="module")
def estimator() -> NormalEstimator:
    model = load_model("fast_net", device="cpu")
    model.predict_patches = _pca_predict
    # the budgets here are sized for the jet gate's reach; the shipped wide fit's 256-neighbour
    # ring would need larger tiles (its subset exactness: tests/test_refine.py)
    return NormalEstimator(model, device="cpu", refine={"wide_neighbours": 0})


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.abs((a * b).sum(axis=1)), 0.0, 1.0)))


def _write_las(path, points: np.ndarray, rng) -> laspy.LasData:
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = [0.001] * 3, [637000.0, 850000.0, 0.0]
    header.add_extra_dims([laspy.ExtraBytesParams(name="height", type=np.float32)])
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    n = len(points)
    las.intensity = rng.integers(0, 65535, n).astype(np.uint16)
    las.classification = rng.integers(0, 31, n).astype(np.uint8)
    las.return_number = rng.integers(1, 4, n).astype(np.uint8)
    las.gps_time = np.arange(n, dtype=np.float64)
    las.height = rng.random(n).astype(np.float32)
    las.write(str(path))
    return las


def _scan(n: int, seed: int = 0) -> np.ndarray:
    """A noisy torus in geo-referenced metres (LAS recentring is exercised)."""
    rng = np.random.default_rng(seed)
    pts, _ = torus(n, rng)
    pts = pts * 10.0 + np.array([637000.0, 850000.0, 100.0])
    return pts + rng.normal(scale=0.02, size=pts.shape)


def test_plan_covers_every_cell_once_with_a_patch_wide_halo() -> None:
    rng = np.random.default_rng(1)
    pts = _scan(60_000) - np.array([637000.0, 850000.0, 100.0])
    lo, hi = pts.min(0), pts.max(0)
    shape = grid_shape(lo, hi, len(pts), 30_000)
    cells = cell_index(pts, lo, hi, shape)
    counts = np.bincount(cells, minlength=shape[0] * shape[1]).reshape(shape)
    radius = patch_radius(pts[rng.permutation(len(pts))[:5000]], len(pts), 256)
    # the sampled radius is the cloud's 256th-neighbour distance (90th percentile), roughly
    true = np.quantile(cKDTree(pts).query(pts[::40], k=256)[0][:, -1], 0.9)
    assert 0.7 * true < radius < 1.5 * true
    halo = halo_width(radius, (16, 16), 256)
    assert halo >= 2 * radius
    tiles = plan_tiles(counts, lo, hi, 30_000, halo)
    assert len(tiles) >= 4
    owner = np.zeros(shape, int)
    for tile in tiles:
        i0, i1, j0, j1 = tile.cells
        owner[i0:i1, j0:j1] += 1
        assert tile.points <= 30_000
        core, box = np.array(tile.core), np.array(tile.halo)
        finite = np.isfinite(core)  # the sides on the cloud's border stay infinite
        assert np.allclose(np.abs(core[finite] - box[finite]), halo)
    assert (owner == 1).all()  # every cell, so every point, in exactly one core
    in_cores = sum(tile.in_core(pts).astype(int) for tile in tiles)
    assert (in_cores == 1).all()


def test_plan_refuses_a_budget_below_one_cell() -> None:
    counts = np.full((8, 8), 1000)
    with pytest.raises(ValueError, match="raise max_points_in_memory"):
        plan_tiles(counts, np.zeros(2), np.ones(2), 500, 0.01)


def test_tiled_las_equals_the_whole_cloud_run_and_keeps_every_field(tmp_path, estimator) -> None:
    rng = np.random.default_rng(0)
    las = _write_las(tmp_path / "scan.laz", _scan(40_000), rng)
    summary = estimate_tiled(tmp_path / "scan.laz", tmp_path / "out.laz", estimator=estimator,
                             max_points_in_memory=20_000, chunk_size=7_000, confidence=True)
    assert summary["tiles"] >= 4 and summary["patches_cut"] == 0
    assert summary["max_tile_points"] <= 20_000
    reference, report = estimator.predict(read_point_cloud(tmp_path / "scan.laz").points,
                                          return_confidence=True)[::2]
    out = laspy.read(str(tmp_path / "out.laz"))
    normals = np.stack([out.nx, out.ny, out.nz], axis=1)
    assert summary["fps_patches"] == report.num_patches
    assert (_angles(normals, reference) < 0.1).mean() >= 0.999
    assert np.allclose(np.asarray(out.confidence), report.confidence, atol=1e-4)
    for name in las.point_format.dimension_names:  # every field, in input order
        assert np.array_equal(np.asarray(out[name]), np.asarray(las[name])), name
    assert out.header.point_format.id == las.header.point_format.id
    assert np.allclose(out.header.scales, las.header.scales)
    assert not list(tmp_path.glob(".*"))  # no temporary file or folder left


def test_tiled_npy_by_memory_map_with_a_nan_row(tmp_path, estimator) -> None:
    rng = np.random.default_rng(2)
    pts, true = torus(40_000, rng)
    pts = pts + rng.normal(scale=0.002, size=pts.shape)
    pts[123] = np.nan
    np.save(tmp_path / "cloud.npy", pts)
    summary = estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out.npy", estimator=estimator,
                             max_points_in_memory=20_000, orient="mst")
    assert summary["tiles"] >= 2 and summary["dropped_non_finite"] == 1
    out = np.load(tmp_path / "out.npy")
    assert out.shape == (40_000, 6) and out.dtype == np.float64
    assert np.array_equal(out[:, :3], pts, equal_nan=True)
    assert np.isnan(out[123, 3:]).all()
    good = np.isfinite(pts).all(axis=1)
    reference, _ = estimator.predict(pts)

    def consistency(normals: np.ndarray) -> float:
        outward = ((normals * true[good]).sum(axis=1) > 0).mean()
        return max(outward, 1 - outward)

    # mst across tiles (parity through the halos, one flip per connected part of a tile):
    # as consistent as over the whole cloud (one flip per tile left ~1 % wrong here)
    whole = orient_normals(pts[good], reference[good], "mst")
    assert consistency(whole) > 0.999
    assert consistency(out[good, 3:]) > 0.999
    assert (_angles(out[good, 3:], reference[good]) < 0.1).mean() >= 0.999
    estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out.npz", estimator=estimator,
                   max_points_in_memory=20_000, confidence=True)
    with np.load(tmp_path / "out.npz") as archive:
        assert np.array_equal(archive["points"], pts, equal_nan=True)
        # the same normals, unoriented this time
        assert (_angles(archive["normals"][good], out[good, 3:]) < 0.05).all()  # float32 rounding
        assert archive["confidence"].shape == (40_000,)


def test_tiled_merges_exact_duplicates_as_the_whole_cloud_run(tmp_path, estimator) -> None:
    """Copies (a few scattered, and one group larger than a patch) are merged before the
    farthest point sample, as the whole-cloud run merges them: the same FPS layout, and
    every copy gets its first copy's normal and confidence."""
    rng = np.random.default_rng(3)
    pts, _ = torus(40_000, rng)
    pts = pts + rng.normal(scale=0.002, size=pts.shape)
    pts[rng.choice(40_000, 40, replace=False)] = pts[rng.choice(40_000, 40, replace=False)]
    pts[1000:1300] = pts[5]  # 300 copies of one point: more than a patch
    np.save(tmp_path / "cloud.npy", pts)
    summary = estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out.npz", estimator=estimator,
                             max_points_in_memory=20_000, confidence=True)
    assert summary["tiles"] >= 2 and summary["merged_duplicates"] >= 300
    reference, report = estimator.predict(pts, return_confidence=True)[::2]
    assert summary["fps_patches"] == report.num_patches
    with np.load(tmp_path / "out.npz") as archive:
        normals, confidence = archive["normals"], archive["confidence"]
    assert (_angles(normals, reference) < 0.1).mean() >= 0.999
    assert np.allclose(confidence, report.confidence, atol=1e-4)
    assert np.array_equal(normals[1000:1300], np.repeat(normals[5:6], 300, axis=0))


def test_tiled_centres_per_tile_bound_the_sample_and_keep_the_accuracy(tmp_path, estimator) -> None:
    """``centres="tiles"`` (what clouds above WHOLE_CLOUD_FPS_MAX_POINTS get): a farthest
    point sample per tile core, at the whole cloud's overlap; a different layout, so the
    normals are not the whole-cloud run's, but as accurate against the true normals."""
    rng = np.random.default_rng(4)
    pts, true = torus(40_000, rng)
    pts = pts + rng.normal(scale=0.002, size=pts.shape)
    np.save(tmp_path / "cloud.npy", pts)
    kwargs = dict(estimator=estimator, max_points_in_memory=20_000)
    whole = estimate_tiled(tmp_path / "cloud.npy", tmp_path / "w.npy", centres="whole", **kwargs)
    tiles = estimate_tiled(tmp_path / "cloud.npy", tmp_path / "t.npy", centres="tiles", **kwargs)
    assert whole["centres"] == "whole" and tiles["centres"] == "tiles" and tiles["tiles"] >= 2
    # the same overlap up to one patch per tile
    assert abs(tiles["fps_patches"] - whole["fps_patches"]) <= tiles["tiles"]
    a, b = np.load(tmp_path / "w.npy")[:, 3:], np.load(tmp_path / "t.npy")[:, 3:]
    assert (_angles(a, b) < 0.1).mean() < 0.9  # a different layout ...
    rms = [np.sqrt(np.mean(_angles(x, true) ** 2)) for x in (a, b)]
    assert rms[1] < rms[0] + 0.3, rms  # ... as accurate (degrees)
    with pytest.raises(ValueError, match="centres must be one of"):
        estimate_tiled(tmp_path / "cloud.npy", tmp_path / "x.npy", centres="grid", **kwargs)


def test_tiled_refuses_an_output_that_cannot_keep_the_fields(tmp_path, estimator) -> None:
    np.save(tmp_path / "cloud.npy", np.zeros((10, 3)))
    with pytest.raises(PointCloudError, match=r"\.npy or \.npz"):
        estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out.ply", estimator=estimator)


@pytest.mark.slow
def test_tiled_300k_with_the_shipped_network_within_a_tenth_of_a_degree(tmp_path) -> None:
    """The issue's target: >= 99.9 % of a 300k cloud within 0.1 degrees of the whole run.

    On the LAS millimetre grid this torus has 2 exact duplicates, which both runs merge
    before their farthest point sample (without that, the layouts differ: 1.4 %)."""
    rng = np.random.default_rng(0)
    pts = _scan(300_000)
    _write_las(tmp_path / "scan.laz", pts, rng)
    estimator = NormalEstimator(load_model("fast_net", device="cpu"), device="cpu",
                                refine={"wide_neighbours": 0})  # as the fixture
    summary = estimate_tiled(tmp_path / "scan.laz", tmp_path / "out.laz", estimator=estimator,
                             max_points_in_memory=100_000)
    assert summary["tiles"] >= 4 and summary["merged_duplicates"] == 2
    reference, _ = estimator.predict(read_point_cloud(tmp_path / "scan.laz").points)
    out = laspy.read(str(tmp_path / "out.laz"))
    normals = np.stack([out.nx, out.ny, out.nz], axis=1)
    assert (_angles(normals, reference) < 0.1).mean() >= 0.999


def test_predict_streams_a_file_larger_than_its_budget_in_tiles(tmp_path, estimator) -> None:
    """``predict max_points_in_memory=N``: a LAS with more points goes through the tiles
    (the same normals as the whole-file run, every field kept); a smaller one, or a format
    the tiles do not stream, is read whole; options the tiles lack are refused up front."""
    from normalstitch.predict import predict_file
    from tests.conftest import predict_config

    rng = np.random.default_rng(1)
    las = _write_las(tmp_path / "scan.laz", _scan(40_000), rng)
    tiled = predict_file(predict_config(input=tmp_path / "scan.laz", output=tmp_path / "t.laz",
                                        max_points_in_memory=20_000), estimator=estimator)
    whole = predict_file(predict_config(input=tmp_path / "scan.laz", output=tmp_path / "w.laz"),
                         estimator=estimator)
    assert tiled["tiles"] >= 2 and "tiles" not in whole
    a, b = laspy.read(str(tmp_path / "t.laz")), laspy.read(str(tmp_path / "w.laz"))
    normals = [np.stack([x.nx, x.ny, x.nz], axis=1) for x in (a, b)]
    assert (_angles(*normals) < 0.1).mean() >= 0.999
    for name in las.point_format.dimension_names:
        assert np.array_equal(np.asarray(a[name]), np.asarray(las[name])), name
    from normalstitch.predict import _larger_than

    assert not _larger_than(tmp_path / "scan.laz", 50_000)  # within the budget: read whole
    np.savetxt(tmp_path / "scan.xyz", _scan(100))
    assert not _larger_than(tmp_path / "scan.xyz", 10)  # not a streamed format: read whole
    with pytest.raises(ValueError, match="do not support curvature=true"):
        predict_file(predict_config(input=tmp_path / "scan.laz", output=tmp_path / "c.laz",
                                    max_points_in_memory=20_000, curvature=True),
                     estimator=estimator)
