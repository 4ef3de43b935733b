"""Tests for normalstitch.stitching: vectorised ops against naive references and analytic shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from normalstitch.stitching import (
    Stitcher,
    StitchResult,
    distance_weights,
    stitch,
    stitch_mean,
    stitch_select,
)
from tests.reference import distance_weights_naive, stitch_mean_naive, stitch_select_naive

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def random_candidates(
    seed: int, m: int, k: int, n: int, tie_levels: int | None = 3
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random patches over ``n`` points; few score levels so ties are frequent."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, n, (m, k), generator=g)
    normals = torch.nn.functional.normalize(torch.randn(m, k, 3, generator=g), dim=-1)
    if tie_levels is None:
        scores = torch.rand(m, k, generator=g)
    else:
        scores = torch.randint(0, tie_levels, (m, k), generator=g).float() / tie_levels
    return idx, normals, scores


def sphere_patches(n: int = 400, k: int = 24, m: int = 60, seed: int = 0):
    """Unit-sphere cloud (normal = position) and kNN patches covering every point."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    tree = cKDTree(pts)
    centres = list(rng.choice(n, m, replace=False))
    _, idx = tree.query(pts[centres], k=k)
    covered = np.zeros(n, bool)
    covered[idx.ravel()] = True
    # Add patches at uncovered points until everything is covered (the inference contract).
    extra = []
    while not covered.all():
        c = int(np.flatnonzero(~covered)[0])
        _, e = tree.query(pts[c], k=k)
        covered[e] = True
        extra.append(e)
    if extra:
        idx = np.concatenate([idx, np.stack(extra)])
    return pts.astype(np.float32), idx.astype(np.int64)


def assert_same(a: StitchResult, b: StitchResult) -> None:
    assert torch.equal(a.covered.cpu(), b.covered.cpu())
    torch.testing.assert_close(a.normals.cpu(), b.normals.cpu(), equal_nan=True, rtol=0, atol=0)
    if a.best_slot is not None and b.best_slot is not None:
        assert torch.equal(a.best_slot.cpu(), b.best_slot.cpu())


def assert_same_axes(a: StitchResult, b: StitchResult, atol: float = 1e-5) -> None:
    assert torch.equal(a.covered.cpu(), b.covered.cpu())
    cov = a.covered.cpu()
    assert torch.isnan(a.normals.cpu()[~cov]).all() and torch.isnan(b.normals.cpu()[~cov]).all()
    dots = (a.normals.cpu()[cov] * b.normals.cpu()[cov]).sum(-1).abs()
    assert torch.all(dots > 1 - atol), dots.min()


# ---------------------------------------------------------------------------------- weights


def test_distance_weights_known_values():
    # Centroid at the origin: points at distance 0 and 1 get 1 and exp(-1 / (2 sigma^2)).
    pts = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 0]]])
    w = distance_weights(pts, sigma=0.5)
    torch.testing.assert_close(w, torch.tensor([[math.exp(-2.0), math.exp(-2.0), 1.0]]))


def test_distance_weights_uses_centroid_not_origin():
    pts = torch.tensor([[[3.0, 0, 0], [5.0, 0, 0]]])
    w = distance_weights(pts, sigma=1.0)
    torch.testing.assert_close(w, torch.full((1, 2), math.exp(-0.5)))


def test_distance_weights_matches_naive_and_accepts_numpy():
    pts = np.random.default_rng(1).normal(size=(5, 7, 3)).astype(np.float32)
    torch.testing.assert_close(distance_weights(pts, 0.3), distance_weights_naive(pts, 0.3))


@pytest.mark.parametrize("bad", [np.zeros((4, 3)), np.zeros((2, 4, 2))])
def test_distance_weights_rejects_bad_shape(bad):
    with pytest.raises(ValueError, match="local_points must be"):
        distance_weights(bad, 0.5)


def test_distance_weights_rejects_bad_sigma():
    with pytest.raises(ValueError, match="sigma"):
        distance_weights(np.zeros((1, 2, 3)), 0.0)


# ----------------------------------------------------------------------------------- select


def test_select_picks_highest_score():
    idx = torch.tensor([[0, 1], [1, 2]])
    normals = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0]], [[0, 0, 1.0], [1.0, 0, 0]]])
    scores = torch.tensor([[0.5, 0.2], [0.1, 0.9]])
    res = stitch_select(idx, normals, scores, num_points=4)
    # Point 1 has candidates (0,1,0) with 0.2 and (0,0,1) with 0.1 -> the first wins.
    torch.testing.assert_close(res.normals[:3], torch.tensor([[1.0, 0, 0], [0, 1, 0], [1, 0, 0]]))
    assert res.covered.tolist() == [True, True, True, False]
    assert torch.isnan(res.normals[3]).all()
    assert res.best_slot.tolist() == [0, 1, 3, -1]
    assert res.num_uncovered == 1


def test_select_ties_go_to_lowest_slot():
    idx = torch.tensor([[5, 5], [5, 2]])
    normals = torch.arange(12, dtype=torch.float32).reshape(2, 2, 3)
    scores = torch.ones(2, 2)
    res = stitch_select(idx, normals, scores, num_points=6)
    assert res.best_slot[5] == 0 and res.best_slot[2] == 3
    torch.testing.assert_close(res.normals[5], normals[0, 0])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("tie_levels", [None, 2])
def test_select_matches_naive(seed, tie_levels):
    idx, normals, scores = random_candidates(seed, m=13, k=9, n=150, tie_levels=tie_levels)
    assert_same(
        stitch_select(idx, normals, scores, 150), stitch_select_naive(idx, normals, scores, 150)
    )


def test_select_neg_inf_scores_still_cover():
    idx = torch.tensor([[0, 1]])
    res = stitch_select(idx, torch.ones(1, 2, 3), torch.full((1, 2), -torch.inf), 2)
    assert res.covered.all() and res.best_slot.tolist() == [0, 1]


@pytest.mark.parametrize("device", DEVICES)
def test_select_recovers_known_normals_on_sphere(device):
    pts, idx = sphere_patches()
    patch_normals = torch.from_numpy(pts[idx]).to(device)  # sphere: normal = position
    scores = distance_weights(torch.from_numpy(pts[idx]), 0.5).to(device)
    res = stitch_select(torch.from_numpy(idx).to(device), patch_normals, scores, len(pts))
    assert res.covered.all()
    assert torch.equal(res.normals.cpu(), torch.from_numpy(pts))


def test_select_large_cloud_has_no_row_limit():
    # The authors' sparse matrix stops at 100,000 rows; point ids past that must work.
    n = 250_000
    idx = torch.tensor([[0, 199_999, n - 1]])
    normals = torch.tensor([[[0.0, 0, 1], [0, 1, 0], [1, 0, 0]]])
    res = stitch_select(idx, normals, torch.ones(1, 3), n)
    assert res.covered.sum() == 3 and res.num_uncovered == n - 3
    torch.testing.assert_close(res.normals[n - 1], torch.tensor([1.0, 0, 0]))
    assert torch.isnan(res.normals[1]).all()  # never a made-up (1, 0, 0)


def test_select_accepts_numpy_and_int32():
    idx, normals, scores = random_candidates(3, 4, 5, 30)
    a = stitch_select(idx.numpy().astype(np.int32), normals.numpy(), scores.numpy(), 30)
    assert_same(a, stitch_select(idx, normals, scores, 30))
    assert a.best_slot.dtype == torch.int64 and a.normals.dtype == torch.float32


def test_select_empty_patch_set():
    res = stitch_select(
        torch.zeros(0, 4, dtype=torch.int64), torch.zeros(0, 4, 3), torch.zeros(0, 4), 3
    )
    assert not res.covered.any() and torch.isnan(res.normals).all()


@pytest.mark.parametrize("fn", [stitch_select, stitch_mean])
def test_bad_inputs_raise_clear_errors(fn):
    idx = torch.zeros(2, 3, dtype=torch.int64)
    good_n, good_s = torch.ones(2, 3, 3), torch.ones(2, 3)
    with pytest.raises(ValueError, match=r"normals must be \(M, K, 3\) = \(2, 3, 3\)"):
        fn(idx, torch.ones(2, 3), good_s, 5)
    with pytest.raises(ValueError, match=r"scores must be \(M, K\) = \(2, 3\)"):
        fn(idx, good_n, torch.ones(3, 2), 5)
    with pytest.raises(ValueError, match=r"patch_idx must be \(M, K\)"):
        fn(idx.reshape(-1), good_n, good_s, 5)
    with pytest.raises(ValueError, match="integers"):
        fn(idx.float(), good_n, good_s, 5)
    with pytest.raises(ValueError, match=r"\[0, 5\).*max 7"):
        fn(idx + 7, good_n, good_s, 5)
    with pytest.raises(ValueError, match=r"\[0, 5\).*min -1"):
        fn(idx - 1, good_n, good_s, 5)
    with pytest.raises(ValueError, match="NaN"):
        fn(idx, good_n, torch.full((2, 3), torch.nan), 5)
    with pytest.raises(ValueError, match="num_points"):
        fn(idx, good_n, good_s, -1)


# ------------------------------------------------------------------------------------- mean


def test_mean_is_sign_invariant():
    n = torch.tensor([[[0.6, 0.8, 0.0], [-0.6, -0.8, 0.0]]])
    res = stitch_mean(torch.tensor([[0, 0]]), n, torch.tensor([[1.0, 3.0]]), 1)
    assert abs(float((res.normals[0] * n[0, 0]).sum().abs()) - 1) < 1e-6
    # The heavier candidate's orientation is kept.
    torch.testing.assert_close(res.normals[0], n[0, 1])


def test_mean_of_symmetric_pair_is_bisector():
    t = 0.3
    n = torch.tensor([[[math.cos(t), math.sin(t), 0.0], [math.cos(t), -math.sin(t), 0.0]]])
    res = stitch_mean(torch.tensor([[0, 0]]), n, torch.ones(1, 2), 1)
    torch.testing.assert_close(res.normals[0], torch.tensor([1.0, 0, 0]))
    assert res.best_slot is None


def test_mean_weights_decide():
    n = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0]]])
    res = stitch_mean(torch.tensor([[0, 0]]), n, torch.tensor([[0.4, 0.6]]), 1)
    torch.testing.assert_close(res.normals[0].abs(), torch.tensor([0.0, 1, 0]))


def test_mean_zero_weight_is_uncovered_and_negative_rejected():
    idx = torch.tensor([[0, 1]])
    res = stitch_mean(idx, torch.ones(1, 2, 3), torch.tensor([[1.0, 0.0]]), 3)
    assert res.covered.tolist() == [True, False, False]
    with pytest.raises(ValueError, match="non-negative"):
        stitch_mean(idx, torch.ones(1, 2, 3), torch.tensor([[1.0, -1.0]]), 3)


@pytest.mark.parametrize("seed", range(3))
def test_mean_matches_naive(seed):
    idx, normals, scores = random_candidates(seed, m=10, k=8, n=60, tie_levels=None)
    assert_same_axes(
        stitch_mean(idx, normals, scores, 60), stitch_mean_naive(idx, normals, scores, 60)
    )


@pytest.mark.parametrize("device", DEVICES)
def test_mean_recovers_known_normals_with_random_flips(device):
    pts, idx = sphere_patches(seed=1)
    flips = np.where(np.random.default_rng(2).random(idx.shape) < 0.5, -1.0, 1.0)
    patch_normals = torch.from_numpy((pts[idx] * flips[..., None]).astype(np.float32))
    scores = torch.rand(idx.shape, generator=torch.Generator().manual_seed(0)) + 0.1
    res = stitch_mean(
        torch.from_numpy(idx).to(device), patch_normals.to(device), scores.to(device), len(pts)
    )
    assert res.covered.all()
    dots = (res.normals.cpu() * torch.from_numpy(pts)).sum(-1).abs()
    assert torch.all(dots > 1 - 1e-6)
    torch.testing.assert_close(res.normals.norm(dim=-1).cpu(), torch.ones(len(pts)))


# --------------------------------------------------------------------------------- streaming


@pytest.mark.parametrize("strategy", ["select", "mean"])
@pytest.mark.parametrize("chunk", [1, 3, 7, 100])
def test_stitcher_equals_one_shot_for_any_chunking(strategy, chunk):
    idx, normals, scores = random_candidates(5, m=20, k=6, n=70, tie_levels=2)
    st_ = Stitcher(70, strategy=strategy)
    for start in range(0, 20, chunk):
        st_.update(
            idx[start : start + chunk],
            normals[start : start + chunk],
            scores[start : start + chunk],
        )
    one = stitch(idx, normals, scores, 70, strategy=strategy)
    if strategy == "select":
        assert_same(st_.result(), one)
    else:
        assert_same_axes(st_.result(), one)


def test_stitcher_ties_across_chunks_in_reverse_order():
    # Every score equal: the lowest global slot must win even when it arrives last.
    idx, normals, _ = random_candidates(6, m=12, k=5, n=25)
    scores = torch.ones(12, 5)
    st_ = Stitcher(25)
    for start in reversed(range(0, 12, 4)):
        st_.update(
            idx[start : start + 4],
            normals[start : start + 4],
            scores[start : start + 4],
            slot_offset=start * 5,
        )
    assert_same(st_.result(), stitch_select_naive(idx, normals, scores, 25))


def test_stitcher_result_is_a_snapshot_and_reset_clears():
    st_ = Stitcher(3)
    st_.update(torch.tensor([[0]]), torch.tensor([[[0.0, 0, 1]]]), torch.tensor([[0.5]]))
    first = st_.result()
    st_.update(torch.tensor([[0]]), torch.tensor([[[1.0, 0, 0]]]), torch.tensor([[0.9]]))
    torch.testing.assert_close(first.normals[0], torch.tensor([0.0, 0, 1]))
    torch.testing.assert_close(st_.result().normals[0], torch.tensor([1.0, 0, 0]))
    assert st_.result().best_slot[0] == 1
    normals, covered = st_.result()
    assert covered.tolist() == [True, False, False] and normals.shape == (3, 3)
    st_.reset()
    assert not st_.result().covered.any()


def test_stitcher_validates():
    with pytest.raises(ValueError, match="strategy"):
        Stitcher(3, strategy="max")
    with pytest.raises(ValueError, match="num_points"):
        Stitcher(-2)
    st_ = Stitcher(3)
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        st_.update(torch.tensor([[3]]), torch.ones(1, 1, 3), torch.ones(1, 1))
    with pytest.raises(ValueError, match="slot_offset"):
        st_.update(torch.tensor([[0]]), torch.ones(1, 1, 3), torch.ones(1, 1), slot_offset=-1)


@pytest.mark.parametrize("strategy", ["select", "mean"])
def test_stitcher_merge_state_equals_single_stitcher(strategy):
    # Two "processes" see interleaved chunks (with their global slot offsets), then merge.
    idx, normals, scores = random_candidates(9, m=16, k=5, n=40, tie_levels=2)
    a, b = Stitcher(40, strategy), Stitcher(40, strategy)
    for start in range(0, 16, 2):
        target = a if (start // 2) % 2 else b
        sl = slice(start, start + 2)
        target.update(idx[sl], normals[sl], scores[sl], slot_offset=start * 5)
    a.merge_state(b.state())
    one = stitch(idx, normals, scores, 40, strategy=strategy)
    if strategy == "select":
        assert_same(a.result(), one)
    else:
        assert_same_axes(a.result(), one)
    with pytest.raises(ValueError, match="cannot merge"):
        a.merge_state(Stitcher(40, "select" if strategy == "mean" else "mean").state())
    with pytest.raises(ValueError, match="num_points=40"):
        a.merge_state(Stitcher(41, strategy).state())


# -------------------------------------------------------------------------------- properties


@st.composite
def candidate_sets(draw):
    n = draw(st.integers(1, 30))
    m = draw(st.integers(0, 8))
    k = draw(st.integers(1, 6))
    idx = draw(st.lists(st.integers(0, n - 1), min_size=m * k, max_size=m * k))
    levels = draw(st.lists(st.integers(0, 3), min_size=m * k, max_size=m * k))
    seed = draw(st.integers(0, 2**16))
    normals = torch.nn.functional.normalize(
        torch.randn(m, k, 3, generator=torch.Generator().manual_seed(seed)), dim=-1
    )
    cuts = sorted(draw(st.lists(st.integers(0, m), max_size=4)))
    return (
        torch.tensor(idx, dtype=torch.int64).reshape(m, k),
        normals,
        torch.tensor(levels, dtype=torch.float32).reshape(m, k) / 3,
        n,
        cuts,
    )


def _chunks(m: int, cuts: list[int]):
    bounds = [0, *cuts, m]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:])]


@settings(max_examples=60, deadline=None)
@given(candidate_sets())
def test_property_select_naive_and_streaming_agree(case):
    idx, normals, scores, n, cuts = case
    one = stitch_select(idx, normals, scores, n)
    assert_same(one, stitch_select_naive(idx, normals, scores, n))
    st_ = Stitcher(n)
    for a, b in _chunks(idx.shape[0], cuts):
        st_.update(idx[a:b], normals[a:b], scores[a:b])
    assert_same(st_.result(), one)
    # Covered exactly where some patch points at the point.
    expect = torch.zeros(n, dtype=torch.bool)
    expect[idx.reshape(-1)] = True
    assert torch.equal(one.covered, expect)


@settings(max_examples=40, deadline=None)
@given(candidate_sets())
def test_property_mean_naive_and_streaming_agree(case):
    idx, normals, scores, n, cuts = case
    scores = scores + 0.25  # strictly positive: every candidate counts
    one = stitch_mean(idx, normals, scores, n)
    # Points whose candidates nearly cancel have an ill-defined axis; compare the others.
    naive = stitch_mean_naive(idx, normals, scores, n)
    st_ = Stitcher(n, strategy="mean")
    for a, b in _chunks(idx.shape[0], cuts):
        st_.update(idx[a:b], normals[a:b], scores[a:b])
    stream = st_.result()
    assert torch.equal(one.covered, naive.covered) and torch.equal(one.covered, stream.covered)
    gap = _eigengap(idx, normals, scores, n)
    ok = one.covered & (gap > 1e-3)
    for other in (naive, stream):
        dots = (one.normals[ok] * other.normals[ok]).sum(-1).abs()
        assert torch.all(dots > 1 - 1e-4)


def _eigengap(idx, normals, scores, n) -> torch.Tensor:
    mats = torch.zeros(n, 3, 3, dtype=torch.float64)
    outer = scores.reshape(-1, 1, 1).double() * torch.einsum(
        "si,sj->sij", normals.reshape(-1, 3).double(), normals.reshape(-1, 3).double()
    )
    mats.index_add_(0, idx.reshape(-1), outer)
    vals = torch.linalg.eigvalsh(mats)
    return vals[:, 2] - vals[:, 1]


# ---------------------------------------------------------------- PatchStitcher (the path)


def _patch_chunks(seed: int, m: int, k: int, n: int):
    """Random patch predictions with local points in the unit ball and expert weights."""
    idx, normals, weights = random_candidates(seed, m, k, n, tie_levels=None)
    local = torch.nn.functional.normalize(
        torch.randn(m, k, 3, generator=torch.Generator().manual_seed(seed + 1)), dim=-1
    ) * torch.rand(m, k, 1, generator=torch.Generator().manual_seed(seed + 2))
    return idx, normals, weights, local


@pytest.mark.parametrize("chunk", [1, 4, 9])
def test_patch_stitcher_scores_and_stitches_like_the_one_shot_functions(chunk):
    from normalstitch.stitching import PatchStitcher

    idx, normals, weights, local = _patch_chunks(5, 11, 8, 40)
    ps = PatchStitcher(40, ["select", "mean"], sigma=0.4)
    for start in range(0, 11, chunk):
        sl = slice(start, start + chunk)
        ps.add(idx[sl], normals[sl], weights[sl], local[sl], slot_offset=start * 8)
    scores = weights * distance_weights_naive(local, 0.4)
    for strategy in ("select", "mean"):
        want = stitch(idx, normals, scores, 40, strategy)
        got = ps.result(strategy)
        torch.testing.assert_close(got.covered, want.covered)
        torch.testing.assert_close(got.normals[got.covered], want.normals[want.covered])
    assert ps.strategy == "select" and set(ps.seconds) == {"select", "mean"}


@pytest.mark.parametrize("chunk", [1, 4, 11])
def test_patch_stitcher_features_are_the_score_weighted_mean_of_each_points_candidates(chunk):
    from normalstitch.stitching import PatchStitcher

    idx, normals, weights, local = _patch_chunks(7, 11, 8, 60)
    feats = torch.randn(11, 8, 5, generator=torch.Generator().manual_seed(3))
    ps = PatchStitcher(60, ["mean"], sigma=0.4, feature_dim=5)
    for start in range(0, 11, chunk):
        sl = slice(start, start + chunk)
        ps.add(idx[sl], normals[sl], weights[sl], local[sl], features=feats[sl])
    got = ps.features()
    scores = weights * distance_weights_naive(local, 0.4)
    # the naive twin: one point at a time over its candidates
    for point in range(60):
        where = (idx == point).nonzero().tolist()
        if not where:
            assert np.isnan(got[point]).all()
            continue
        w = torch.stack([scores[m, j] for m, j in where]).double()
        f = torch.stack([feats[m, j] for m, j in where]).double()
        np.testing.assert_allclose(got[point], ((w[:, None] * f).sum(0) / w.sum()).numpy(),
                                   rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="exactly when"):
        ps.add(idx[:1], normals[:1], weights[:1], local[:1])
    with pytest.raises(ValueError, match=r"\(C, K, 5\)"):
        ps.add(idx[:1], normals[:1], weights[:1], local[:1], features=feats[:1, :, :4])
    with pytest.raises(ValueError, match="feature_dim > 0"):
        PatchStitcher(60, ["mean"]).features()
    with pytest.raises(ValueError, match="does not carry"):
        ps.state()


def test_patch_stitcher_refines_only_fully_covered_clouds():
    from normalstitch.stitching import PatchStitcher
    from normalstitch.stitching.refine import refine_normals
    from normalstitch.stitching.refine_options import RefineOptions

    rng = np.random.default_rng(3)
    pts = rng.standard_normal((300, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    noisy = torch.nn.functional.normalize(
        torch.from_numpy(pts).float() + 0.1 * torch.randn(300, 3), dim=-1)
    # every point once, as 30 patches of 10
    order = torch.randperm(300, generator=torch.Generator().manual_seed(0)).reshape(30, 10)
    local = torch.rand(30, 10, 3)
    jet = RefineOptions(mode="jet", neighbours=12)
    part = PatchStitcher(300, ["mean"])
    part.add(order[:20], noisy[order[:20]], torch.ones(20, 10), local[:20])
    raw, covered, info = part.normals(pts, jet)
    assert covered.sum() == 200 and np.isnan(raw[~covered]).all()
    assert info["refined_fraction"] == 0.0
    full = PatchStitcher(300, "mean")
    full.add(order, noisy[order], torch.ones(30, 10), local)
    got, covered, info = full.normals(pts, jet)
    want, _ = refine_normals(pts, full.result().normals.numpy(), jet)
    assert covered.all() and info["refined_fraction"] == 1.0 and info["refine_s"] > 0
    np.testing.assert_array_equal(got, want)


def test_patch_stitcher_merged_halves_equal_one_stitcher():
    from normalstitch.stitching import PatchStitcher

    idx, normals, weights, local = _patch_chunks(8, 10, 6, 30)
    whole = PatchStitcher(30, ["select", "mean"])
    whole.add(idx, normals, weights, local)
    a, b = PatchStitcher(30, ["select", "mean"]), PatchStitcher(30, ["select", "mean"])
    a.add(idx[:5], normals[:5], weights[:5], local[:5], slot_offset=0)
    b.add(idx[5:], normals[5:], weights[5:], local[5:], slot_offset=5 * 6)
    a.merge_state(b.state())
    for strategy in ("select", "mean"):
        torch.testing.assert_close(a.result(strategy).normals, whole.result(strategy).normals,
                                   equal_nan=True)
    with pytest.raises(ValueError, match="strategies"):
        PatchStitcher(30, ["mean"]).merge_state(b.state())
    a.reset()
    assert a.result("mean").num_uncovered == 30


def test_patch_stitcher_validates():
    from normalstitch.stitching import PatchStitcher

    with pytest.raises(ValueError, match="strategies must be"):
        PatchStitcher(10, ["median"])
    with pytest.raises(ValueError, match="strategies must be"):
        PatchStitcher(10, [])
    with pytest.raises(ValueError, match="sigma must be"):
        PatchStitcher(10, ["mean"], sigma=0)
    with pytest.raises(ValueError, match="was not accumulated"):
        PatchStitcher(10, ["mean"]).result("select")


# ------------------------------------------------------------------------------ confidence


def test_confidence_known_values():
    x, y, z = [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]
    idx = torch.tensor([[0, 0, 1, 1, 2, 2, 2]])
    normals = torch.tensor([[x, [-1.0, 0, 0], x, y, x, y, z]])
    res = stitch_mean(idx, normals, torch.ones(1, 7), 3)
    # parallel (either sign): 1; two orthogonal: a = 1/2 -> 0.25; three orthogonal: 0
    torch.testing.assert_close(res.confidence, torch.tensor([1.0, 0.25, 0.0]), atol=1e-6,
                               rtol=0)


@pytest.mark.parametrize("seed", range(3))
def test_confidence_matches_naive_and_streaming(seed):
    from normalstitch.stitching import PatchStitcher

    idx, normals, weights, local = _patch_chunks(seed, 12, 8, 50)
    scores = weights * distance_weights_naive(local, 0.5)
    naive = stitch_mean_naive(idx, normals, scores, 50)
    fast = stitch_mean(idx, normals, scores, 50)
    torch.testing.assert_close(fast.confidence, naive.confidence, equal_nan=True, atol=1e-5,
                               rtol=0)
    # a select-only PatchStitcher asked for confidence accumulates the mean scatter itself
    ps = PatchStitcher(50, ["select"], sigma=0.5, confidence=True)
    for start in range(0, 12, 5):
        sl = slice(start, start + 5)
        ps.add(idx[sl], normals[sl], weights[sl], local[sl])
    assert ps.strategy == "select"
    np.testing.assert_allclose(ps.confidence(), naive.confidence.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="confidence=True"):
        PatchStitcher(50, ["select"]).confidence()
