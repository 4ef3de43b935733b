"""Tests for the patch modules of normalstitch.geometry: patch_members, patch_sets,
patch_sampling."""

import numpy as np
import pytest

from normalstitch.geometry import (
    build_inference_patches,
    iter_inference_patches,
    iter_patch_chunks,
    knn,
    normalize_patches,
    sample_training_patches,
)
from tests.conftest import unit_sphere_points as _sphere
from tests.reference import normalize_patches_naive


def _plane(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points on a tilted plane and its unit normal."""
    rng = np.random.default_rng(seed)
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    basis = np.linalg.svd(normal[None])[2][1:]  # two vectors orthogonal to the normal
    uv = rng.uniform(-1, 1, (n, 2))
    return (uv @ basis + 0.3).astype(np.float32), normal.astype(np.float32)


def test_normalize_patches_matches_naive_and_unit_ball():
    p = _sphere(800) * 7.0 + 3.0
    centers = np.arange(0, 800, 20)
    _, idx = knn(p, p[centers], 32)
    local, scale = normalize_patches(p, idx, centers)
    ln, sn = normalize_patches_naive(p, idx, centers)
    assert local.shape == (40, 32, 3) and local.dtype == np.float32 and scale.dtype == np.float32
    np.testing.assert_allclose(local, ln, atol=1e-5)
    np.testing.assert_allclose(scale, sn, rtol=1e-5)
    r = np.linalg.norm(local, axis=2)
    np.testing.assert_allclose(r.max(axis=1), 1.0, atol=1e-5)  # farthest point at distance 1
    np.testing.assert_allclose(local[:, 0], 0.0, atol=1e-7)  # the centre (own 1-NN) at 0


def test_normalize_all_duplicate_patch_has_unit_scale():
    p = np.zeros((10, 3), np.float32)
    local, scale = normalize_patches(p, np.arange(10)[None], np.array([0]))
    assert scale.tolist() == [1.0] and np.isfinite(local).all() and not local.any()
    with pytest.raises(ValueError, match="out of range"):
        normalize_patches(p, np.array([[0, 10]]), np.array([0]))


def test_training_patches_shapes_and_normalisation():
    p = _sphere(2000)
    out = sample_training_patches(p, p.copy(), 16, 64, np.random.default_rng(0))
    assert out["points"].shape == out["normals"].shape == (16, 64, 3)
    assert out["points"].dtype == out["normals"].dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out["points"], axis=2).max(axis=1), 1, atol=1e-5)
    np.testing.assert_allclose(out["points"][:, 0], 0, atol=1e-7)
    again = sample_training_patches(p, p, 16, 64, np.random.default_rng(0))
    np.testing.assert_array_equal(out["points"], again["points"])
    with pytest.raises(ValueError, match="K=3000.*N=2000"):
        sample_training_patches(p, p, 4, 3000, np.random.default_rng(0))


def test_training_rotation_keeps_normals_with_points():
    p, normal = _plane(3000)
    nrm = np.broadcast_to(normal, p.shape)
    out = sample_training_patches(p, nrm, 32, 50, np.random.default_rng(1), rotate=True)
    pts, n = out["points"], out["normals"]
    # the rotated normal stays orthogonal to the rotated plane: (p_i - p_0) . n_i == 0
    np.testing.assert_allclose(np.einsum("bkd,bkd->bk", pts - pts[:, :1], n), 0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(n, axis=2), 1, atol=1e-5)
    # and the patches really were rotated: normals differ from the unrotated one
    assert np.abs(n[:, 0] @ normal).min() < 0.99
    # sphere: rotation preserves the radius structure, and the normal is still parallel to
    # the (rotated) position relative to the sphere centre -> check via norms only
    s = _sphere(2000)
    plain = sample_training_patches(s, s, 8, 40, np.random.default_rng(2))
    rot = sample_training_patches(s, s, 8, 40, np.random.default_rng(2), rotate=True)
    np.testing.assert_allclose(np.linalg.norm(rot["points"], axis=2),
                               np.linalg.norm(plain["points"], axis=2), atol=1e-5)


def _awkward_clouds() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "clusters": np.concatenate([
            rng.random((3000, 3)), rng.random((70, 3)) * 0.01 + 100,
            rng.random((400, 3)) * 5 - 300]),
        "outliers": np.concatenate([_sphere(2000), rng.random((7, 3)) * 1e4 + 1e3]),
        "n_equals_k": _sphere(64),
        "line": np.linspace(0, 1, 1500)[:, None] * np.array([[1.0, -2.0, 0.5]]),
        "duplicates": np.concatenate([np.zeros((900, 3)), np.ones((70, 3)), _sphere(500)]),
        "all_same": np.full((300, 3), 2.0),
    }


@pytest.mark.parametrize("name", list(_awkward_clouds()))
@pytest.mark.parametrize("m", [1, 5])
def test_inference_patches_cover_awkward_clouds(name, m):
    p = _awkward_clouds()[name].astype(np.float32)
    k = 64
    ps = build_inference_patches(p, k, num_patches=m, seed=1)
    assert ps.patch_idx.dtype == np.int64 and ps.center_idx.dtype == np.int64
    assert ps.patch_idx.shape[1] == k and ps.center_idx.shape == (ps.patch_idx.shape[0],)
    covered = np.zeros(len(p), bool)
    covered[ps.patch_idx.ravel()] = True
    assert covered.all()
    np.testing.assert_array_equal(ps.patch_idx[:, 0], ps.center_idx)
    # no index repeats within a patch
    s = np.sort(ps.patch_idx, axis=1)
    assert (np.diff(s, axis=1) > 0).all()
    assert ps.overlap == pytest.approx(ps.patch_idx.size / len(p))
    # the fix does not flood: at most a few times the minimum ceil(N/K) patches
    assert ps.num_patches <= max(m, 4 * int(np.ceil(len(p) / k)) + 8)


def test_inference_patches_overlap_and_errors():
    p = _sphere(5000)
    ps = build_inference_patches(p, 100, overlap=6)
    assert ps.num_patches >= 300 and ps.overlap >= 6
    again = build_inference_patches(p, 100, overlap=6)
    np.testing.assert_array_equal(ps.patch_idx, again.patch_idx)
    with pytest.raises(ValueError, match="exactly one"):
        build_inference_patches(p, 100)
    with pytest.raises(ValueError, match="exactly one"):
        build_inference_patches(p, 100, num_patches=3, overlap=2)
    with pytest.raises(ValueError, match=r"N=50.*K=100.*lower the patch size"):
        build_inference_patches(p[:50], 100, num_patches=2)


def test_iter_patch_chunks_concatenate_to_full():
    p = _sphere(3000)
    ps = build_inference_patches(p, 32, num_patches=250)
    local, _ = normalize_patches(p, ps.patch_idx, ps.center_idx)
    chunks = list(iter_patch_chunks(p, ps, 64))
    assert [c[0] for c in chunks] == list(range(0, ps.num_patches, 64))
    np.testing.assert_array_equal(np.concatenate([c[1] for c in chunks]), ps.patch_idx)
    np.testing.assert_array_equal(np.concatenate([c[2] for c in chunks]), local)


@pytest.mark.parametrize("name", ["clusters", "outliers", "duplicates"])
@pytest.mark.parametrize("chunk", [1, 7, 64])
def test_streamed_patch_set_does_not_depend_on_chunk_size(name, chunk):
    # clouds whose FPS patches leave gaps, so coverage rounds are streamed too
    p = _awkward_clouds()[name].astype(np.float32)
    whole = list(iter_inference_patches(p, 64, num_patches=3, seed=2, chunk_size=1 << 40))
    parts = list(iter_inference_patches(p, 64, num_patches=3, seed=2, chunk_size=chunk))
    assert len(whole) > 1, "the cloud should need coverage rounds"
    assert max(c.shape[0] for c, _ in parts) <= chunk
    for pick in (0, 1):
        np.testing.assert_array_equal(np.concatenate([x[pick] for x in parts]),
                                      np.concatenate([x[pick] for x in whole]))
    idx = np.concatenate([i for _, i in parts])
    assert np.unique(idx).size == len(p)  # complete coverage
    np.testing.assert_array_equal(idx[:, 0], np.concatenate([c for c, _ in parts]))


def test_streamed_patch_set_rejects_bad_sizes():
    p = _sphere(500)
    with pytest.raises(ValueError, match="chunk_size"):
        next(iter_inference_patches(p, 32, num_patches=4, chunk_size=0))
    with pytest.raises(ValueError, match="exactly one"):
        next(iter_inference_patches(p, 32))


def test_a_patch_set_records_how_long_it_took_to_build():
    from normalstitch.geometry.patch_sets import build_inference_patches

    points = np.random.default_rng(0).normal(size=(3000, 3)).astype(np.float32)
    a = build_inference_patches(points, 32, overlap=4, seed=1)
    b = build_inference_patches(points, 32, overlap=4, seed=1)
    assert 0 < a.build_seconds < 60
    np.testing.assert_array_equal(a.patch_idx, b.patch_idx)  # timing is not part of the set


def _two_sheets(n: int = 1500, gap: float = 0.06, seed: int = 0) -> np.ndarray:
    """Two parallel unit squares ``gap`` apart: closer than a 64-point patch is wide
    (about 0.12), farther than a point's 8 nearest neighbours (about 0.04)."""
    rng = np.random.default_rng(seed)
    a = np.c_[rng.uniform(0, 1, (n, 2)), np.zeros(n)]
    b = np.c_[rng.uniform(0, 1, (n, 2)), np.full(n, gap)]
    return np.r_[a, b].astype(np.float32)


def test_geodesic_patches_match_the_naive_reference():
    from normalstitch.geometry import build_tree
    from normalstitch.geometry.patch_members import geodesic_patches_at, geodesic_patches_at_naive

    points = _two_sheets(400)
    centers = np.array([0, 17, 401, 799, 250], dtype=np.int64)
    fast = geodesic_patches_at(points, centers, 24, build_tree(points))
    slow = geodesic_patches_at_naive(points, centers, 24)
    assert (fast[:, 0] == centers).all()
    for f, s in zip(fast, slow):
        assert len(set(f)) == 24 and set(f) == set(s)


def test_geodesic_patches_keep_to_the_sheet_of_their_centre():
    from normalstitch.geometry import build_tree
    from normalstitch.geometry.patch_members import _patches_at, geodesic_patches_at

    points = _two_sheets()
    tree = build_tree(points)
    centers = np.random.default_rng(1).choice(len(points), 40, replace=False)
    upper = points[:, 2] > 0.03

    def straddling(idx):
        return float(np.mean(upper[idx] != upper[centers][:, None]))

    assert straddling(_patches_at(points, centers, 64, tree)) > 0.2  # Euclidean: both sheets
    assert straddling(geodesic_patches_at(points, centers, 64, tree)) < 0.03


def test_geodesic_patch_sets_still_cover_every_point():
    from normalstitch.geometry.patch_sets import build_inference_patches

    points = _two_sheets(600)
    ps = build_inference_patches(points, 32, overlap=2, seed=3, patch_mode="geodesic")
    assert np.isin(np.arange(len(points)), ps.patch_idx).all()
    assert (ps.patch_idx[:, 0] == ps.center_idx).all()
    assert all(len(set(row)) == 32 for row in ps.patch_idx)
    with pytest.raises(ValueError, match="patch_mode must be one of"):
        build_inference_patches(points, 32, overlap=2, patch_mode="manifold")


def test_patches_reaching_keeps_exactly_the_patches_with_a_needed_member():
    """Against a per-patch loop; every needed point keeps all of its covering patches."""
    from normalstitch.geometry import build_inference_patches, patches_reaching

    rng = np.random.default_rng(8)
    pts = rng.normal(size=(1500, 3)).astype(np.float32)
    full = build_inference_patches(pts, 32, overlap=6, seed=0)
    needed = np.zeros(1500, bool)
    needed[rng.choice(1500, 20, replace=False)] = True
    cut = patches_reaching(full, needed)
    want = [m for m in range(full.num_patches) if needed[full.patch_idx[m]].any()]
    np.testing.assert_array_equal(cut.patch_idx, full.patch_idx[want])
    np.testing.assert_array_equal(cut.center_idx, full.center_idx[want])
    assert cut.overlap == pytest.approx(len(want) * 32 / 1500)
    for i in np.flatnonzero(needed):
        assert (cut.patch_idx == i).any(axis=1).sum() == (full.patch_idx == i).any(axis=1).sum()
    with pytest.raises(ValueError, match="needed must be an"):
        patches_reaching(full, needed[:100])


def test_scored_subset_keeps_every_point_when_asked_for_as_many():
    from normalstitch.data.datasets import scored_subset
    from normalstitch.data.shapes import Shape
    from normalstitch.geometry import build_inference_patches
    from normalstitch.stitching.refine_options import RefineOptions

    rng = np.random.default_rng(9)
    pts = rng.normal(size=(400, 3)).astype(np.float32)
    shape = Shape("s", "none", pts, pts / np.linalg.norm(pts, axis=1, keepdims=True),
                  np.arange(0, 400, 4), "s")
    sets = [build_inference_patches(pts, 16, overlap=4, seed=0)]
    same, same_sets = scored_subset(shape, sets, 100, RefineOptions(mode="jet"), seed=0)
    assert same is shape and same_sets[0] is sets[0]
    cut, cut_sets = scored_subset(shape, sets, 5, RefineOptions(mode="none"), seed=(0, 1))
    again, _ = scored_subset(shape, sets, 5, RefineOptions(mode="none"), seed=(0, 1))
    np.testing.assert_array_equal(cut.eval_idx, again.eval_idx)  # seeded
    assert len(cut.eval_idx) == 5 and np.isin(cut.eval_idx, shape.eval_idx).all()
    covered = np.zeros(400, bool)
    covered[cut_sets[0].patch_idx.ravel()] = True
    assert covered[cut.eval_idx].all()


def _fps_separation_and_cover(points: np.ndarray, centres: np.ndarray) -> tuple[float, float]:
    """(smallest distance between two centres, largest distance of a point to its nearest
    centre). Farthest point sampling picks each centre at the current covering radius, and
    the radii only shrink, so its centres are at least the final covering radius apart."""
    from scipy.spatial import cKDTree
    from scipy.spatial.distance import pdist

    cover = cKDTree(points[centres]).query(points)[0].max()
    return float(pdist(points[centres]).min()), float(cover)


@pytest.mark.parametrize("seed", [0, 3])
def test_inference_patch_centres_are_farthest_point_samples(seed):
    """The first M centres of an inference patch set (built whole or streamed) are a farthest
    point sample of the cloud: separated by at least their covering radius, which random or
    evenly indexed centres are not (checked on the same cloud)."""
    points = _sphere(3000, seed=seed)
    m = 48
    whole = build_inference_patches(points, 32, num_patches=m, seed=seed)
    streamed = np.concatenate([c for c, _ in iter_inference_patches(
        points, 32, num_patches=m, seed=seed, chunk_size=7)])
    np.testing.assert_array_equal(whole.center_idx, streamed)
    separation, cover = _fps_separation_and_cover(points, whole.center_idx[:m])
    assert separation >= cover * (1 - 1e-6)
    # the property is not automatic: other centre choices of the same size fail it
    for other in (np.random.default_rng(seed).choice(len(points), m, replace=False),
                  np.linspace(0, len(points) - 1, m).astype(np.int64)):
        separation, cover = _fps_separation_and_cover(points, other)
        assert separation < 0.5 * cover
