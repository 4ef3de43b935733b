"""Guided refinement (stitching/refine.py): analytic shapes with known normals, the naive
per-point reference beside the vectorised fit, options, and its use by the estimator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from normalstitch.stitching.refine import guided_fit, refine_normals, wide_fit
from normalstitch.stitching.refine_options import RefineOptions
from tests.reference import guided_fit_naive, wide_fit_naive


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.abs((np.asarray(a, np.float64) * np.asarray(b, np.float64)).sum(axis=1))
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def _perturb(normals: np.ndarray, degrees: float, seed: int) -> np.ndarray:
    """Unit normals tilted by roughly ``degrees`` in random directions."""
    rng = np.random.default_rng(seed)
    out = normals + np.radians(degrees) * rng.standard_normal(normals.shape)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _paraboloid(n: int, curvature: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """z = curvature/2 (x^2 + y^2) on [-1, 1]^2 with its exact normals."""
    xy = np.random.default_rng(seed).uniform(-1, 1, (n, 2))
    pts = np.c_[xy, 0.5 * curvature * (xy**2).sum(axis=1)]
    nrm = np.c_[-curvature * xy, np.ones(n)]
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def _crease(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two half-planes meeting at 90 degrees along the y axis (x = 0)."""
    rng = np.random.default_rng(seed)
    u, y = rng.uniform(0, 1, n), rng.uniform(-1, 1, n)
    left = rng.random(n) < 0.5
    pts = np.where(left[:, None], np.c_[-u, y, np.zeros(n)], np.c_[np.zeros(n), y, u])
    nrm = np.where(left[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    return pts, nrm


@pytest.mark.parametrize("order", [1, 2])
def test_vectorised_fit_equals_the_naive_reference(order):
    pts, gt = _paraboloid(300, 0.8, seed=1)
    guide = _perturb(gt, 4.0, seed=2)
    ref_n, ref_ratio = guided_fit_naive(pts, guide, k=12, tau=0.1, order=order)
    got, info = refine_normals(pts, guide, RefineOptions(mode="plane" if order == 1 else "jet",
                                                         neighbours=12, tau=0.1,
                                                         chunk_size=37))
    np.testing.assert_allclose(got, ref_n, atol=2e-4)  # float32 vs the float64 reference
    assert info["refined_fraction"] == 1.0
    # the residual ratio: the same test auto uses
    from scipy.spatial import cKDTree

    _, nbr = cKDTree(pts).query(pts, k=12)
    _, ratio = guided_fit(pts, pts[nbr], guide, guide[nbr], 0.1, order)
    np.testing.assert_allclose(ratio, ref_ratio, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("mode", ["plane", "jet"])
def test_crease_stays_sharp(mode):
    """Both sides keep their normal within a degree, right up to the crease (default tau;
    at tau=0.1 the jet tilted up to 2 degrees a few spacings from the crease)."""
    pts, gt = _crease(4000, seed=3)
    guide = _perturb(gt, 5.0, seed=4)
    out, _ = refine_normals(pts, guide, RefineOptions(mode=mode))
    err = _angle_deg(out, gt)
    near = np.abs(pts[:, 0]) + np.abs(pts[:, 2]) < 0.03  # within about one point spacing
    assert near.sum() > 50
    assert err.max() < 1.0, (mode, err.max())
    assert np.median(_angle_deg(guide, gt)) > 3.0  # the guide itself was far off
    # an unguided fit (all weights equal) would round the crease off
    blind, _ = refine_normals(pts, guide, RefineOptions(mode=mode, tau=1e6))
    assert _angle_deg(blind, gt)[near].max() > 10.0


def test_jet_beats_plane_on_a_clean_paraboloid():
    pts, gt = _paraboloid(5000, 2.0, seed=5)
    guide = _perturb(gt, 3.0, seed=6)
    plane, _ = refine_normals(pts, guide, RefineOptions(mode="plane"))
    jet, _ = refine_normals(pts, guide, RefineOptions(mode="jet"))
    e_plane, e_jet = _angle_deg(plane, gt).mean(), _angle_deg(jet, gt).mean()
    assert e_jet < 0.5 * e_plane, (e_jet, e_plane)
    assert e_jet < 0.2


def test_auto_leaves_a_noisy_sphere_nearly_unchanged():
    rng = np.random.default_rng(7)
    gt = rng.standard_normal((20000, 3))
    gt /= np.linalg.norm(gt, axis=1, keepdims=True)
    noisy = gt * (1.0 + 0.006 * np.sqrt(3) * rng.standard_normal((len(gt), 1)))  # 0.6 % diag
    guide = _perturb(gt, 2.0, seed=8)
    auto, info = refine_normals(noisy, guide, RefineOptions(mode="auto"))
    assert info["refined_fraction"] < 0.05
    assert np.median(_angle_deg(auto, guide)) < 0.01  # unrefined points: float32 rounding only
    # everywhere, the fit follows the noise and is far worse than the guide
    jet, _ = refine_normals(noisy, guide, RefineOptions(mode="jet"))
    assert _angle_deg(jet, gt).mean() > 2 * _angle_deg(guide, gt).mean()


@pytest.mark.parametrize("order", [1, 2])
def test_jet_gate_statistic_equals_the_naive_reference(order):
    pts, gt = _paraboloid(300, 0.8, seed=21)
    guide = _perturb(gt, 4.0, seed=22)
    ref_n, ref_res = guided_fit_naive(pts, guide, k=12, tau=0.1, order=order, gate="jet")
    from scipy.spatial import cKDTree

    _, nbr = cKDTree(pts).query(pts, k=12)
    got, res = guided_fit(pts, pts[nbr], guide, guide[nbr], 0.1, order, gate="jet")
    np.testing.assert_allclose(got, ref_n, atol=2e-4)
    finite = np.isfinite(ref_res)
    assert finite.mean() > 0.9 and (np.isfinite(res) == finite).all()
    np.testing.assert_allclose(res[finite], ref_res[finite], rtol=1e-2, atol=1e-5)


def test_jet_gate_refinement_equals_a_naive_per_point_reference():
    """auto + gate=jet: a point is refined where the lower quartile of its neighbours'
    naive jet residuals is below the threshold (half the cloud noisy, half clean)."""
    pts, gt = _paraboloid(400, 0.8, seed=27)
    rng = np.random.default_rng(28)
    noisy_half = pts[:, 0] > 0
    pts = pts + noisy_half[:, None] * 0.03 * rng.standard_normal(pts.shape)
    guide = _perturb(gt, 3.0, seed=29)
    k, q, h = 12, 0.25, 0.05
    fit, res = guided_fit_naive(pts, guide, k=k, tau=0.05, order=2, gate="jet")
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    nbr = np.argsort(d, axis=1, kind="stable")[:, :k]
    stat = np.array([np.sort(res[row])[int(np.floor(q * (k - 1)))] for row in nbr])
    want = np.where((stat < h)[:, None], fit, guide)
    got, info = refine_normals(pts, guide, RefineOptions(
        mode="auto", gate="jet", neighbours=k, tau=0.05, threshold=h, gate_quantile=q,
        chunk_size=53))
    assert info["refined_fraction"] == pytest.approx((stat < h).mean())
    assert 0.3 < info["refined_fraction"] < 0.8
    np.testing.assert_allclose(got, want, atol=2e-4)


def test_jet_gate_refines_a_clean_crease_up_to_the_edge():
    """A point at a sharp edge has a large residual of its own; its neighbours' lower
    quartile is small, so the clean crease is refined right up to the edge."""
    pts, gt = _crease(4000, seed=30)
    guide = _perturb(gt, 5.0, seed=31)
    out, info = refine_normals(pts, guide, RefineOptions(mode="auto", gate="jet",
                                                         threshold=0.05))
    assert info["refined_fraction"] > 0.99
    assert _angle_deg(out, gt).max() < 1.0


def test_jet_gate_passes_clean_curvature_that_the_plane_gate_refuses():
    """A strongly curved clean paraboloid: the plane fit's residual ratio grows with
    curvature (the plane gate leaves points unrefined), the jet's residual does not."""
    pts, gt = _paraboloid(2000, 12.0, seed=23)
    guide = _perturb(gt, 3.0, seed=24)
    opts = dict(mode="auto", neighbours=16, tau=0.05, order=2, threshold=0.04)
    _, by_plane = refine_normals(pts, guide, RefineOptions(**opts, gate="plane"))
    jet_gated, by_jet = refine_normals(pts, guide, RefineOptions(**opts, gate="jet"))
    assert by_plane["refined_fraction"] < 0.5
    assert by_jet["refined_fraction"] > 0.95
    assert _angle_deg(jet_gated, gt).mean() < 0.3 * _angle_deg(guide, gt).mean()


def test_jet_gate_refuses_a_noisy_sphere():
    rng = np.random.default_rng(25)
    gt = rng.standard_normal((20000, 3))
    gt /= np.linalg.norm(gt, axis=1, keepdims=True)
    noisy = gt * (1.0 + 0.006 * np.sqrt(3) * rng.standard_normal((len(gt), 1)))
    guide = _perturb(gt, 2.0, seed=26)
    out, info = refine_normals(noisy, guide, RefineOptions(mode="auto", gate="jet",
                                                           threshold=0.06))
    assert info["refined_fraction"] < 0.02
    assert np.median(_angle_deg(out, guide)) < 0.01


def test_auto_refines_a_clean_sphere():
    rng = np.random.default_rng(9)
    gt = rng.standard_normal((20000, 3))
    gt /= np.linalg.norm(gt, axis=1, keepdims=True)
    guide = _perturb(gt, 3.0, seed=10)
    auto, info = refine_normals(gt, guide, RefineOptions(mode="auto"))
    assert info["refined_fraction"] > 0.95
    assert _angle_deg(auto, gt).mean() < 0.2 * _angle_deg(guide, gt).mean()


def test_iterations_and_scale_invariance():
    pts, gt = _paraboloid(2000, 1.0, seed=11)
    guide = _perturb(gt, 8.0, seed=12)
    once, _ = refine_normals(pts, guide, RefineOptions(mode="jet"))
    twice, _ = refine_normals(pts, guide, RefineOptions(mode="jet", iterations=2))
    assert _angle_deg(twice, gt).mean() <= _angle_deg(once, gt).mean() + 1e-3
    scaled, _ = refine_normals(pts * 1000.0 + 5e3, guide, RefineOptions(mode="jet"))
    assert _angle_deg(scaled, once).max() < 0.05


def test_none_is_the_identity_and_refined_normals_are_unit_float32():
    pts, gt = _paraboloid(500, 1.0, seed=13)
    same, info = refine_normals(pts, gt, RefineOptions())
    np.testing.assert_array_equal(same, gt.astype(np.float32))
    assert info["refined_fraction"] == 0.0
    out, _ = refine_normals(pts, gt, RefineOptions(mode="jet"))
    assert out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    # signs follow the guide
    assert ((out * gt).sum(axis=1) > 0).all()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "spline"}, "refine.mode"),
        ({"neighbours": 2}, "neighbours"),
        ({"tau": 0.0}, "tau"),
        ({"threshold": -1.0}, "threshold"),
        ({"order": 3}, "order"),
        ({"iterations": 0}, "iterations"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"wide_neighbours": -1}, "wide_neighbours"),
        ({"mode": "auto", "gate": "jet", "wide_neighbours": 8}, "at least refine.neighbours"),
        ({"mode": "auto", "gate": "jet", "wide_neighbours": 64, "wide_frame_neighbours": 65},
         "wide_frame_neighbours"),
        ({"mode": "auto", "gate": "jet", "wide_neighbours": 64, "wide_tau": 0.0}, "wide_tau"),
        ({"mode": "auto", "gate": "jet", "wide_neighbours": 64, "wide_threshold": -0.1},
         "wide_threshold"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RefineOptions(**kwargs)
    with pytest.raises(ValueError, match="refine.gate must be one of"):
        RefineOptions(gate="cubic")
    with pytest.raises(ValueError, match="refine.gate_quantile must be in"):
        RefineOptions(gate_quantile=1.5)


def test_options_from_config():
    assert RefineOptions.from_config(None) == RefineOptions()
    assert RefineOptions.from_config("jet").mode == "jet"
    opts = RefineOptions.from_config({"mode": "auto", "threshold": 0.2})
    assert (opts.mode, opts.threshold, opts.neighbours) == ("auto", 0.2, 16)
    with pytest.raises(ValueError, match="unknown keys"):
        RefineOptions.from_config({"mode": "auto", "treshold": 0.2})


def test_bad_inputs():
    pts, gt = _paraboloid(100, 1.0, seed=14)
    with pytest.raises(ValueError, match="must both be"):
        refine_normals(pts, gt[:50], RefineOptions(mode="jet"))
    bad = gt.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        refine_normals(pts, bad, RefineOptions(mode="jet"))
    with pytest.raises(ValueError, match="fewer than refine.neighbours"):
        refine_normals(pts[:10], gt[:10], RefineOptions(mode="jet"))


def test_collinear_neighbourhoods_fall_back_to_finite_normals():
    """Points on a line inside a plane cloud: degenerate fits must not produce NaN."""
    pts, gt = _paraboloid(400, 0.0, seed=15)
    line = np.c_[np.linspace(-1, 1, 40), np.zeros(40), np.zeros(40)]
    pts = np.r_[pts, line]
    gt = np.r_[gt, np.tile([0.0, 0.0, 1.0], (40, 1))]
    out, _ = refine_normals(pts, gt, RefineOptions(mode="jet"))
    assert np.isfinite(out).all()


def _rings_naive(points: np.ndarray, at: np.ndarray, sizes: tuple[int, ...]) -> set[int]:
    """The support of refine_support by brute force: rings of nearest neighbours, the k of
    each ring in order."""
    support = {int(i) for i in at}
    for k in sizes:
        for i in list(support):
            d = np.linalg.norm(points - points[i], axis=1)
            support |= {int(j) for j in np.argsort(d, kind="stable")[:k]}
    return support


@pytest.mark.parametrize("opts,sizes", [
    ({"mode": "none"}, ()), ({"mode": "plane"}, (8,)), ({"mode": "jet"}, (8,)),
    ({"mode": "auto", "gate": "plane"}, (8,)), ({"mode": "auto", "gate": "jet"}, (8, 8)),
    ({"mode": "jet", "iterations": 2}, (8, 8)),
    ({"mode": "auto", "gate": "jet", "wide_neighbours": 40}, (40, 8, 8))])
def test_refine_support_matches_brute_force_rings(opts, sizes):
    from normalstitch.stitching.refine import refine_support

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(600, 3)).astype(np.float32)
    at = rng.choice(600, 7, replace=False)
    options = RefineOptions(neighbours=8, **opts)
    assert options.support_ring_sizes == sizes and options.support_rings == len(sizes)
    got = refine_support(pts, at, options)
    assert set(got.tolist()) == _rings_naive(pts, at, sizes)
    assert (np.diff(got) > 0).all()
    with pytest.raises(ValueError, match="indices must be in"):
        refine_support(pts, np.array([600]), options)


WIDE = {"mode": "auto", "gate": "jet", "wide_neighbours": 48, "wide_threshold": 0.05}


@pytest.mark.parametrize("opts", [{"mode": "plane"}, {"mode": "jet"},
                                  {"mode": "auto", "gate": "plane"},
                                  {"mode": "auto", "gate": "jet"}, WIDE])
def test_refining_at_a_subset_equals_refining_everything_there(opts):
    """refine_normals(at=S) gives at S the rows of the whole-cloud refinement, needs finite
    normals only on refine_support(S), and leaves the other rows as given."""
    from normalstitch.stitching.refine import refine_support

    rng = np.random.default_rng(5)
    pts, gt = _paraboloid(3000, 0.8, seed=11)
    noisy_half = pts[:, 0] > 0  # clean on one half, noisy on the other: auto's gate splits
    pts = (pts + noisy_half[:, None] * rng.normal(scale=0.02, size=pts.shape)).astype(np.float32)
    guide = _perturb(gt, 5.0, seed=12).astype(np.float32)
    options = RefineOptions(**opts, threshold=0.08 if opts.get("gate") == "jet" else 0.15,
                            chunk_size=500)
    full, full_info = refine_normals(pts, guide, options)
    if options.mode == "auto":
        assert 0.2 < full_info["refined_fraction"] < 0.8
    if options.wide:  # the noisy half
        assert 0.2 < full_info["wide_fraction"] < 0.8
    noisy = pts
    at = rng.choice(3000, 40, replace=False)
    support = refine_support(noisy, at, options)
    partial = np.full_like(guide, np.nan)
    partial[support] = guide[support]
    got, info = refine_normals(noisy, partial, options, at=at)
    np.testing.assert_array_equal(got[at], full[at])
    rest = np.setdiff1d(np.arange(3000), at)
    np.testing.assert_array_equal(np.isnan(got[rest]), np.isnan(partial[rest]))
    assert 0.0 <= info["refined_fraction"] <= 1.0
    # a hole in the support is an error naming it, not a silent wrong answer
    holed = partial.copy()
    holed[np.setdiff1d(support, at)[0]] = np.nan
    with pytest.raises(ValueError, match="refinement support"):
        refine_normals(noisy, holed, options, at=at)
    with pytest.raises(ValueError, match="iterations"):
        refine_normals(noisy, partial, RefineOptions(**opts, iterations=2), at=at)


@pytest.mark.parametrize("opts", [{"mode": "plane"}, {"mode": "jet"},
                                  {"mode": "auto", "gate": "plane"},
                                  {"mode": "auto", "gate": "jet"}, WIDE])
def test_reusing_the_support_neighbours_gives_the_query_paths_normals(opts):
    """refine_normals(at=S, neighbours=refine_support(S, return_neighbours=True)[1]) (what a
    tile runs, one kNN query of S fewer or two with the jet gate) equals the path that
    queries them itself, bit for bit, over several chunks; a misshapen array is refused."""
    from normalstitch.stitching.refine import refine_support

    rng = np.random.default_rng(6)
    pts, gt = _paraboloid(3000, 0.8, seed=13)
    noisy_half = pts[:, 0] > 0
    pts = (pts + noisy_half[:, None] * rng.normal(scale=0.02, size=pts.shape)).astype(np.float32)
    pts[:30] = pts[30:60]  # exact copies: ties in the neighbour lists
    guide = _perturb(gt, 5.0, seed=14).astype(np.float32)
    options = RefineOptions(**opts, threshold=0.08 if opts.get("gate") == "jet" else 0.15,
                            chunk_size=300)
    at = rng.choice(3000, 1000, replace=False)  # unsorted: the rows are the sorted unique at's
    support, ring = refine_support(pts, at, options, return_neighbours=True)
    np.testing.assert_array_equal(support, refine_support(pts, at, options))
    assert ring.shape == (1000, 16) and ring.dtype == np.int32
    partial = np.full_like(guide, np.nan)
    partial[support] = guide[support]
    queried, queried_info = refine_normals(pts, partial, options, at=at)
    reused, reused_info = refine_normals(pts, partial, options, at=at, neighbours=ring)
    np.testing.assert_array_equal(reused, queried)
    assert reused_info == queried_info
    assert np.isfinite(reused[at]).all()
    with pytest.raises(ValueError, match="neighbours must be"):
        refine_normals(pts, partial, options, at=at, neighbours=ring[:-1])
    with pytest.raises(ValueError, match="pass `at` too"):
        refine_normals(pts, guide, options, neighbours=ring)
    assert refine_support(pts, at, RefineOptions(), return_neighbours=True)[1] is None


def _noisy_sphere(n: int, noise: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A unit sphere with Gaussian noise of ``noise`` (a fraction of the radius) on each
    coordinate, and its exact normals."""
    rng = np.random.default_rng(seed)
    gt = rng.standard_normal((n, 3))
    gt /= np.linalg.norm(gt, axis=1, keepdims=True)
    return gt + noise * rng.standard_normal((n, 3)), gt


def test_wide_fit_equals_the_naive_reference():
    pts, gt = _noisy_sphere(3000, 0.01, seed=21)
    guide = _perturb(gt, 15.0, seed=22)
    at = np.random.default_rng(23).choice(len(pts), 25, replace=False)
    from scipy.spatial import cKDTree

    _, nbr = cKDTree(pts).query(pts[at], k=64)
    got = wide_fit(pts[at], pts[nbr], guide[at], guide[nbr], frame_neighbours=16, tau=0.3)
    ref = wide_fit_naive(pts, guide, at, k=64, frame_neighbours=16, tau=0.3)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, ref, atol=2e-4)  # float32 vs the float64 reference
    assert ((got * guide[at]).sum(axis=1) > 0).all()


def test_the_noise_test_is_the_median_of_the_neighbours_statistic():
    """The wide stage fits exactly the candidates whose wide_neighbours' gate statistic has a
    median (the lower middle order statistic) of at least wide_threshold: the vectorised
    count against a per-point sort, on random statistics with ties at the threshold and inf
    (underdetermined jets), for an even and an odd neighbour count."""
    from normalstitch.stitching.refine import _wide_stage

    rng = np.random.default_rng(31)
    pts, gt = _noisy_sphere(1500, 0.02, seed=31)
    tree = cKDTree(pts)
    # mostly below the threshold on one side of the sphere, mostly at or above it on the
    # other, mixed near x = 0: medians on both sides of the threshold, and on it
    above = rng.random(len(pts)) < 1.0 / (1.0 + np.exp(-6.0 * pts[:, 0]))
    statistic = np.where(above, rng.choice([0.25, 0.3, np.inf], len(pts)),
                         rng.choice([0.1, 0.2], len(pts))).astype(np.float32)
    candidates = rng.choice(len(pts), 300, replace=False)
    for kw in (48, 49):
        options = RefineOptions(mode="auto", gate="jet", wide_neighbours=kw, wide_threshold=0.25,
                                chunk_size=100)
        out = gt.astype(np.float32).copy()
        fitted = _wide_stage(pts, tree, gt.astype(np.float32), statistic, candidates, options, out)
        _, nbr = tree.query(pts[candidates], kw)
        naive = np.array([np.sort(statistic[row])[(kw - 1) // 2] >= 0.25 for row in nbr])
        assert 0.1 < naive.mean() < 0.9  # both outcomes occur
        np.testing.assert_array_equal(fitted[candidates], naive)
        assert not fitted[np.setdiff1d(np.arange(len(pts)), candidates)].any()


def test_wide_fit_on_a_noisy_sphere_beats_the_stitch_and_the_plain_refinement():
    """Noise the clean-surface test refuses (the guide is a noisy stitch's, 15 degrees off):
    the wide fit is what gains there, and it is the only thing that changes."""
    pts, gt = _noisy_sphere(20000, 0.03, seed=24)  # a median jet-gate statistic of 0.3
    guide = _perturb(gt, 15.0, seed=25)
    plain, plain_info = refine_normals(pts, guide, RefineOptions(mode="auto", gate="jet",
                                                                 threshold=0.08))
    wide, info = refine_normals(pts, guide, RefineOptions(
        mode="auto", gate="jet", threshold=0.08, wide_neighbours=128))
    assert plain_info["refined_fraction"] < 0.05 and info["wide_fraction"] > 0.9
    err_guide, err_plain, err_wide = (_angle_deg(n, gt).mean() for n in (guide, plain, wide))
    assert err_plain > 0.9 * err_guide
    assert err_wide < 0.5 * err_guide
    np.testing.assert_allclose(np.linalg.norm(wide, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("shape", ["crease", "sphere"])
def test_wide_fit_leaves_clean_surfaces_alone(shape):
    """On clean surfaces the noise test fails everywhere (a clean edge included): the result
    is the plain refinement's, bit for bit."""
    if shape == "crease":
        pts, gt = _crease(4000, seed=26)
    else:
        pts, gt = _noisy_sphere(8000, 0.0, seed=26)
    guide = _perturb(gt, 2.0, seed=27)
    base = RefineOptions(mode="auto", gate="jet", threshold=0.08)
    plain, _ = refine_normals(pts, guide, base)
    wide, info = refine_normals(pts, guide, RefineOptions(**{**base.__dict__,
                                                             "wide_neighbours": 96}))
    assert info["wide_fraction"] == 0.0
    np.testing.assert_array_equal(wide, plain)


def test_wide_settings_outside_auto_with_the_jet_gate_change_nothing():
    pts, gt = _noisy_sphere(3000, 0.03, seed=31)
    guide = _perturb(gt, 15.0, seed=32)
    for opts in ({"mode": "jet"}, {"mode": "plane"}, {"mode": "auto", "gate": "plane"}):
        wide = RefineOptions(**opts, wide_neighbours=64)
        assert not wide.wide and wide.support_ring_sizes == RefineOptions(**opts).support_ring_sizes
        got, info = refine_normals(pts, guide, wide)
        np.testing.assert_array_equal(got, refine_normals(pts, guide, RefineOptions(**opts))[0])
        assert "wide_fraction" not in info


def test_wide_fit_on_tiny_and_degenerate_clouds():
    """Fewer points than wide_neighbours: the wide fit takes them all; a collinear cloud
    (a noisy line) gives finite unit normals, never NaN."""
    pts, gt = _noisy_sphere(60, 0.05, seed=28)
    out, info = refine_normals(pts, _perturb(gt, 10.0, seed=29), RefineOptions(
        mode="auto", gate="jet", wide_neighbours=256, wide_threshold=0.0))
    assert info["wide_fraction"] > 0.5 and np.isfinite(out).all()
    line = np.c_[np.linspace(-1, 1, 300), np.zeros(300), np.zeros(300)]
    line += 1e-3 * np.random.default_rng(30).standard_normal(line.shape)
    normals = np.tile([0.0, 0.0, 1.0], (300, 1))
    out, info = refine_normals(line, normals, RefineOptions(
        mode="auto", gate="jet", wide_neighbours=64, wide_threshold=0.0))
    assert np.isfinite(out).all()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
