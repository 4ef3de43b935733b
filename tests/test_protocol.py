"""PCPNet protocol variants: names, noise levels, density variants, evaluation subsets."""

from __future__ import annotations

import numpy as np
import pytest

from normalstitch.data import CATEGORIES
from normalstitch.data import protocol as P
from normalstitch.data.synthetic import sphere


def square(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Unit square in z = 0: equal area per x-bin, so counts per bin measure density."""
    pts = np.zeros((n, 3))
    pts[:, :2] = rng.random((n, 2))
    pts[:, 0] *= 2.0  # x is the longest axis (2 x 1 rectangle)
    nrm = np.zeros((n, 3))
    nrm[:, 2] = 1.0
    return pts, nrm


# ------------------------------------------------------------------ names


@pytest.mark.parametrize(
    ("name", "base", "category"),
    [
        ("armadillo100k", "armadillo100k", "none"),
        ("galera100k_noise_white_1.00e-02", "galera100k", "low"),
        ("boxunion2_100k_noise_white_5.00e-02", "boxunion2_100k", "med"),
        ("icosahedron100k_noise_white_1.00e-01", "icosahedron100k", "high"),
        ("netsuke100k_ddist_minmax", "netsuke100k", "gradient"),
        ("netsuke100k_ddist_minmax_layers", "netsuke100k", "stripes"),
    ],
)
def test_split_name(name, base, category):
    assert P.split_name(name) == (base, category)
    assert P.category_from_name(name) == category
    assert P.variant_name(base, category) == name


def test_names_roundtrip_every_category():
    for cat in CATEGORIES:
        assert P.split_name(P.variant_name("star_sharp", cat)) == ("star_sharp", cat)
    assert len({P.variant_name("x", c) for c in CATEGORIES}) == len(CATEGORIES)


def test_unknown_names_and_categories_are_errors():
    with pytest.raises(ValueError, match="noise level '2.00e-02'"):
        P.category_from_name("sphere_noise_white_2.00e-02")
    with pytest.raises(ValueError, match="unknown category"):
        P.variant_name("sphere", "medium")


def test_real_list_files_have_known_categories():
    from normalstitch.io import read_shape_list, shared_data_dir

    shared = shared_data_dir()
    lists = None if shared is None else shared / "pcpnet" / "lists"
    if lists is None or not lists.is_dir():
        pytest.skip("shared data (pcpnet/lists) not available")
    expected = {"testset_no_noise.txt": "none", "testset_low_noise.txt": "low",
                "testset_med_noise.txt": "med", "testset_high_noise.txt": "high",
                "testset_vardensity_gradient.txt": "gradient",
                "testset_vardensity_striped.txt": "stripes"}
    for file, category in expected.items():
        names = read_shape_list(lists / file)
        assert names and {P.category_from_name(n) for n in names} == {category}, file
    every = read_shape_list(lists / "testset_all.txt")
    counts = {c: sum(P.category_from_name(n) == c for n in every) for c in CATEGORIES}
    assert counts["none"] == counts["high"] == len(read_shape_list(lists / "testset_no_noise.txt"))


# ------------------------------------------------------------------ noise


@pytest.mark.parametrize("category", ["low", "med", "high"])
def test_noise_std_along_normal_matches_fraction_of_diagonal(category):
    s = P.make_variant("square", square, category, 40_000, np.random.default_rng(0))
    clean, _ = square(40_000, np.random.default_rng(1))
    diagonal = P.bbox_diagonal(clean)  # noise is relative to the clean cloud's diagonal
    measured = float(s.points[:, 2].astype(np.float64).std()) / diagonal
    expected = P.NOISE_FRACTIONS[category]
    assert abs(measured / expected - 1.0) < 0.03, (measured, expected)
    # ground truth stays the surface's normal
    np.testing.assert_array_equal(s.normals, np.tile(np.float32([0, 0, 1]), (len(s), 1)))
    assert s.name == P.variant_name("square", category)
    assert s.category == category and s.base_name == "square"


def test_none_has_no_noise_and_overrides_apply():
    s = P.make_variant("square", square, "none", 5000, np.random.default_rng(0))
    np.testing.assert_array_equal(s.points[:, 2], 0.0)
    s = P.make_variant("square", square, "high", 40_000, np.random.default_rng(0),
                       noise_fractions={"high": 0.0165})
    assert abs(s.points[:, 2].std() / np.sqrt(5.0) / 0.0165 - 1) < 0.03
    with pytest.raises(ValueError, match="unknown key"):
        P.make_variant("square", square, "high", 10, np.random.default_rng(0),
                       noise_fractions={"extreme": 0.1})
    with pytest.raises(ValueError, match=">= 0"):
        P.resolve_noise_fractions({"low": -1.0})


def test_noise_moves_points_off_the_sphere_normals_stay_radial():
    s = P.make_variant("sphere", sphere, "high", 20_000, np.random.default_rng(0))
    radial = np.linalg.norm(s.points, axis=1) - 1.0
    assert abs(radial.std() / (0.012 * 2 * np.sqrt(3)) - 1) < 0.05
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-6)


# ------------------------------------------------------------------ density


def test_keep_probability_matches_naive():
    pts, _ = square(2000, np.random.default_rng(0))
    for cat in P.DENSITY_CATEGORIES:
        opts = P.DensityOptions(gradient_ratio=0.2, stripes_ratio=0.3, num_stripes=6)
        np.testing.assert_allclose(P.keep_probability(pts, cat, opts),
                                   P.keep_probability_naive(pts, cat, opts))


def test_gradient_density_falls_linearly_along_the_axis():
    ratio = 0.1
    s = P.make_variant("square", square, "gradient", 60_000, np.random.default_rng(0),
                       density=P.DensityOptions(gradient_ratio=ratio))
    assert len(s) == 60_000
    counts, edges = np.histogram(s.points[:, 0], bins=10, range=(0.0, 2.0))
    centres = (edges[:-1] + edges[1:]) / 2 / 2.0
    expected = 1.0 - (1.0 - ratio) * centres
    expected = expected / expected.sum() * len(s)
    assert np.all(np.diff(counts) < 0), counts
    np.testing.assert_allclose(counts, expected, rtol=0.06)
    np.testing.assert_array_equal(s.points[:, 2], 0.0)  # density variants are noise-free


def test_stripes_alternate_dense_and_sparse_slabs():
    opts = P.DensityOptions(stripes_ratio=0.25, num_stripes=8)
    s = P.make_variant("square", square, "stripes", 60_000, np.random.default_rng(0), density=opts)
    assert len(s) == 60_000
    counts, _ = np.histogram(s.points[:, 0], bins=8, range=(0.0, 2.0))
    dense, sparse = counts[0::2], counts[1::2]
    assert dense.min() > sparse.max()
    np.testing.assert_allclose(sparse.mean() / dense.mean(), 0.25, rtol=0.06)


def test_density_axis_option():
    s = P.make_variant("square", square, "gradient", 20_000, np.random.default_rng(0),
                       density=P.DensityOptions(axis=1, gradient_ratio=0.1))
    below = (s.points[:, 1] < 0.5).sum()
    # density 1 - 0.9 t along y: the halves hold int_0^.5 = 0.3875 and int_.5^1 = 0.1625
    assert abs(below / (len(s) - below) / (0.3875 / 0.1625) - 1) < 0.04
    with pytest.raises(ValueError, match="axis"):
        P.DensityOptions(axis=3)
    with pytest.raises(ValueError, match="gradient_ratio"):
        P.DensityOptions(gradient_ratio=0.0)


# ------------------------------------------------------------------ evaluation subsets


def test_eval_idx_distinct_sorted_clamped():
    s = P.make_variant("sphere", sphere, "none", 8000, np.random.default_rng(0))
    assert s.eval_idx.shape == (5000,) and s.eval_idx.dtype == np.int64
    assert np.all(np.diff(s.eval_idx) > 0) and s.eval_idx.max() < 8000
    small = P.make_variant("sphere", sphere, "low", 300, np.random.default_rng(0))
    np.testing.assert_array_equal(small.eval_idx, np.arange(300))
    quick = P.make_variant("sphere", sphere, "low", 1000, np.random.default_rng(0),
                           eval_points=100)
    assert quick.eval_idx.shape == (100,)
    with pytest.raises(ValueError, match="eval_points"):
        P.choose_eval_idx(10, 0, np.random.default_rng(0))


@pytest.mark.parametrize("category", CATEGORIES)
def test_variants_deterministic(category):
    a = P.make_variant("sphere", sphere, category, 3000, np.random.default_rng(7))
    b = P.make_variant("sphere", sphere, category, 3000, np.random.default_rng(7))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.normals, b.normals)
    np.testing.assert_array_equal(a.eval_idx, b.eval_idx)
    np.testing.assert_allclose(np.linalg.norm(a.normals, axis=1), 1.0, atol=1e-6)


# The benchmark's constants, pinned against the published values (PCPNet, Guerrero et al.
# 2018: noise std 0.125 %, 0.6 % and 1.2 % of the bounding-box diagonal), not against the
# table the code reads: swapping two of them must turn this red (issue 31, item 6).
PUBLISHED_NOISE = {"low": 0.00125, "med": 0.006, "high": 0.012}


@pytest.mark.parametrize("category", ["low", "med", "high"])
def test_noise_levels_are_the_published_ones(category):
    s = P.make_variant("square", square, category, 40_000, np.random.default_rng(0))
    clean, _ = square(40_000, np.random.default_rng(1))
    measured = float(s.points[:, 2].astype(np.float64).std()) / P.bbox_diagonal(clean)
    assert abs(measured / PUBLISHED_NOISE[category] - 1.0) < 0.03, (category, measured)
    assert P.CATEGORY_SUFFIXES[category] == {
        "low": "_noise_white_1.00e-02", "med": "_noise_white_5.00e-02",
        "high": "_noise_white_1.00e-01"}[category]
