"""Analytic shapes, area-weighted mesh sampling and the Shape record."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from normalstitch.data import CATEGORIES, CATEGORY_LABELS, Shape
from normalstitch.data import synthetic as syn
from normalstitch.data.mesh_sampling import (
    face_areas_normals,
    face_areas_normals_naive,
    sample_mesh,
    sample_mesh_naive,
)

ALL = sorted(syn.SYNTHETIC_SHAPES)
IMPLICIT = sorted(syn.IMPLICIT_SURFACES)


def _draw(name: str, n: int = 20_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    return syn.SYNTHETIC_SHAPES[name](n, np.random.default_rng(seed))


def _fd_gradient(field, points: np.ndarray, h: float = 1e-6) -> np.ndarray:
    grad = np.empty_like(points)
    for axis in range(3):  # three evaluations, vectorised over the points
        step = np.zeros(3)
        step[axis] = h
        grad[:, axis] = (field(points + step) - field(points - step)) / (2 * h)
    return grad


def _sin_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.linalg.norm(np.cross(a, b), axis=1)


# ------------------------------------------------------------------ registry-wide checks


def test_registry_has_the_required_shapes():
    required = {"sphere", "ellipsoid", "cylinder", "cone", "torus", "sheet", "plane", "box",
                "box_union", "icosahedron", "octahedron", "star_sharp", "star_smooth"}
    assert required <= set(syn.SYNTHETIC_SHAPES)
    assert set(syn.IMPLICIT_SURFACES) <= set(syn.SYNTHETIC_SHAPES)


@pytest.mark.parametrize("name", ALL)
def test_shape_basics(name):
    points, normals = _draw(name, 5000)
    assert points.shape == normals.shape == (5000, 3)
    assert points.dtype == normals.dtype == np.float64
    assert np.isfinite(points).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    extent = np.ptp(points, axis=0).max()
    assert 0.4 < extent < 2.5  # "about unit size"
    assert np.abs(points.mean(axis=0)).max() < 0.5


@pytest.mark.parametrize("name", ALL)
def test_deterministic_and_seed_dependent(name):
    a, na = _draw(name, 2000, seed=3)
    b, nb = _draw(name, 2000, seed=3)
    c, _ = _draw(name, 2000, seed=4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(na, nb)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("name", IMPLICIT)
def test_points_on_implicit_surface_and_normals_along_gradient(name):
    points, normals = _draw(name)
    field = syn.IMPLICIT_SURFACES[name]
    assert np.abs(field(points)).max() < 1e-9
    sin = _sin_angle(_fd_gradient(field, points), normals)
    # the gradient is ambiguous only within ~h of a sharp edge: a vanishing share
    assert np.mean(sin < 1e-4) > 0.999, f"{name}: {np.mean(sin >= 1e-4):.4%} off"


@pytest.mark.parametrize("name", ALL)
def test_normals_agree_with_local_pca(name):
    """A finite-difference check that works for every shape, implicit function or not."""
    points, normals = _draw(name, 40_000)
    tree = cKDTree(points)
    query = np.arange(0, len(points), 40)
    _, nb = tree.query(points[query], k=12)
    local = points[nb] - points[nb].mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(local, full_matrices=False)
    sin = _sin_angle(vt[:, 2], normals[query])
    # points near sharp edges have mixed neighbourhoods; the bulk must match closely
    assert np.median(sin) < 0.03, f"{name}: median sin {np.median(sin):.3f}"


# ------------------------------------------------------------------ exact normals


def test_sphere_normal_is_point():
    points, normals = _draw("sphere")
    np.testing.assert_allclose(normals, points / np.linalg.norm(points, axis=1, keepdims=True))
    np.testing.assert_allclose(np.linalg.norm(points, axis=1), 1.0)


def test_plane_is_flat_disk_with_z_normal():
    points, normals = _draw("plane")
    np.testing.assert_array_equal(points[:, 2], 0.0)
    np.testing.assert_array_equal(normals, np.tile([0.0, 0.0, 1.0], (len(points), 1)))
    assert np.hypot(points[:, 0], points[:, 1]).max() <= 1.0


def test_cylinder_side_radial_caps_axial():
    points, normals = _draw("cylinder")
    cap = np.abs(np.abs(points[:, 2]) - syn.CYLINDER_HALF_HEIGHT) < 1e-12
    side = ~cap
    radial = points[side, :2] / np.linalg.norm(points[side, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(normals[side, :2], radial, atol=1e-12)
    np.testing.assert_array_equal(normals[side, 2], 0.0)
    np.testing.assert_array_equal(np.abs(normals[cap, 2]), 1.0)
    np.testing.assert_array_equal(np.sign(normals[cap, 2]), np.sign(points[cap, 2]))


def test_helix_points_sit_at_tube_radius_from_the_centre_line():
    points, normals = _draw("helix")
    centre = points - syn.HELIX_TUBE * normals
    t = centre[:, 2] / syn.HELIX_PITCH
    expected = syn.HELIX_RADIUS * np.stack([np.cos(t), np.sin(t)], axis=1)
    np.testing.assert_allclose(centre[:, :2], expected, atol=1e-12)


def test_box_union_only_exterior_surface():
    points, normals = _draw("box_union", 40_000)
    boxes = syn.BOX_UNION_BOXES
    eps = 1e-6
    inside = syn._inside_boxes(points + eps * normals, boxes).any(axis=1)
    assert not inside.any(), "a point's outside direction leads into the union"
    assert syn._inside_boxes(points - eps * normals, boxes).any(axis=1).all()
    # the glued face z = 0 over x < 0 (top of the lower block under the upper one) is buried
    glued = (np.abs(points[:, 2]) < 1e-12) & (points[:, 0] < -1e-9)
    assert not glued.any()


def test_box_union_density_uniform_across_shared_coplanar_faces():
    # the side y = 0.25 is the union of two boxes' coplanar faces: one density throughout
    points, normals = _draw("box_union", 200_000)
    side = (np.abs(points[:, 1] - 0.25) < 1e-12) & (points[:, 0] < 0.0)
    lower = side & (points[:, 2] < 0.0)
    upper = side & (points[:, 2] > 0.0)
    # both patches have area 0.5 x 0.5
    assert abs(lower.sum() / upper.sum() - 1.0) < 0.08


# ------------------------------------------------------------------ area uniformity


def test_sphere_area_uniform_archimedes():
    points, _ = _draw("sphere", 50_000)
    counts, _ = np.histogram(points[:, 2], bins=10, range=(-1, 1))
    assert np.abs(counts / counts.mean() - 1).max() < 0.06


@pytest.mark.parametrize(
    ("name", "selector", "fraction"),
    [
        # caps of area 2 pi r^2 against a side of 2 pi r * 2h
        ("cylinder", lambda p, n: np.abs(n[:, 2]) == 1.0, 0.5 / (0.5 + 1.0)),
        ("cone", lambda p, n: n[:, 2] == -1.0,
         np.pi * 0.25 / (np.pi * 0.25 + np.pi * 0.5 * np.hypot(0.5, 1.0))),
        # outer half of the torus (cos v > 0): (pi R + 2 r) / (2 pi R)
        ("torus", lambda p, n: np.hypot(p[:, 0], p[:, 1]) > syn.TORUS_R,
         (np.pi * syn.TORUS_R + 2 * syn.TORUS_TUBE) / (2 * np.pi * syn.TORUS_R)),
        ("capsule", lambda p, n: np.abs(p[:, 2]) > syn.CAPSULE_HALF_LENGTH, 0.36 / (0.36 + 0.48)),
        # paraboloid area inside rho: pi/6 ((1 + 4 rho^2)^1.5 - 1)
        ("paraboloid", lambda p, n: np.hypot(p[:, 0], p[:, 1]) < 0.35,
         ((1 + 4 * 0.35**2) ** 1.5 - 1) / ((1 + 4 * 0.7**2) ** 1.5 - 1)),
        ("box", lambda p, n: np.abs(n[:, 0]) == 1.0, 0.8 * 0.6 / (0.8 * 0.6 + 1.0 * 0.6 + 1.0 * 0.8)),
    ],
)
def test_area_fractions(name, selector, fraction):
    points, normals = _draw(name, 60_000)
    measured = selector(points, normals).mean()
    # binomial std at n=60k is < 0.002
    assert abs(measured - fraction) < 0.008, (measured, fraction)


def _ball_counts(points: np.ndarray, query: np.ndarray, radius: float) -> np.ndarray:
    return np.array([len(x) for x in cKDTree(points).query_ball_point(query, radius)])


@pytest.mark.parametrize(
    ("name", "region_a", "region_b"),
    [
        # naive sphere mapping would be twice as dense at the x poles as at the z poles
        ("ellipsoid", lambda p: np.abs(p[:, 0]) > 0.97, lambda p: np.abs(p[:, 2]) > 0.485),
        # naive direction sampling would be ~2x denser in the valleys than on the spike tips
        ("star_smooth", lambda p: np.linalg.norm(p, axis=1) > 0.97,
         lambda p: np.linalg.norm(p, axis=1) < 0.72),
    ],
)
def test_density_homogeneous_where_parametrisation_is_not(name, region_a, region_b):
    points, _ = _draw(name, 200_000)
    qa = points[region_a(points)][:300]
    qb = points[region_b(points)][:300]
    assert len(qa) > 50 and len(qb) > 50
    ca = _ball_counts(points, qa, 0.03).mean()
    cb = _ball_counts(points, qb, 0.03).mean()
    assert abs(ca / cb - 1.0) < 0.15, (ca, cb)


def test_speed_100k_points_well_under_a_second():
    import time

    for name in ALL:
        syn.SYNTHETIC_SHAPES[name](100, np.random.default_rng(0))  # warm per-shape caches
        start = time.perf_counter()
        syn.SYNTHETIC_SHAPES[name](100_000, np.random.default_rng(0))
        assert time.perf_counter() - start < 1.0, name


def test_bad_num_points():
    with pytest.raises(ValueError, match="num_points"):
        syn.sphere(0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="num_points"):
        syn.box_union(-5, np.random.default_rng(0))


# ------------------------------------------------------------------ mesh sampling


def _cube_mesh() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def test_sample_mesh_matches_naive():
    v, f = syn.star_sharp_mesh()
    fast = sample_mesh(v, f, 500, np.random.default_rng(1))
    slow = sample_mesh_naive(v, f, 500, np.random.default_rng(1))
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a, b, atol=1e-12)
    a1, n1 = face_areas_normals(v, f)
    a2, n2 = face_areas_normals_naive(v, f)
    np.testing.assert_allclose(a1, a2)
    np.testing.assert_allclose(n1, n2)


def test_sample_mesh_cube_points_on_faces_with_face_normals():
    v, f = _cube_mesh()
    points, normals, face_idx = sample_mesh(v, f, 30_000, np.random.default_rng(0))
    assert face_idx.dtype == np.int64
    assert ((points >= 0) & (points <= 1)).all()
    axis = np.abs(normals).argmax(axis=1)
    np.testing.assert_array_equal(np.abs(normals).max(axis=1), 1.0)
    coord = points[np.arange(len(points)), axis]
    assert np.all((np.abs(coord) < 1e-12) | (np.abs(coord - 1) < 1e-12))
    # each of the 12 equal triangles gets 1/12 of the points
    counts = np.bincount(face_idx, minlength=12) / len(points)
    np.testing.assert_allclose(counts, 1 / 12, atol=0.01)


def test_sample_mesh_uniform_within_a_triangle():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    points, _, _ = sample_mesh(v, np.array([[0, 1, 2]]), 40_000, np.random.default_rng(0))
    assert (points[:, 0] + points[:, 1] <= 1 + 1e-12).all()
    # area of {x < 0.5} inside the triangle is 3/4 of it
    assert abs((points[:, 0] < 0.5).mean() - 0.75) < 0.01


def test_sample_mesh_never_picks_degenerate_faces():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 2], [3, 3, 3]])
    # faces 0 and 2 are degenerate (a repeated vertex, collinear vertices)
    f = np.array([[3, 3, 4], [0, 1, 2], [0, 3, 4]])
    _, normals, face_idx = sample_mesh(v, f, 5000, np.random.default_rng(0))
    np.testing.assert_array_equal(face_idx, 1)
    assert np.isfinite(normals).all()
    with pytest.raises(ValueError, match="total area is 0"):
        sample_mesh(v, f[[0, 2]], 10, np.random.default_rng(0))


def test_sample_mesh_bad_input():
    v, f = _cube_mesh()
    with pytest.raises(ValueError, match="face indices"):
        sample_mesh(v, f + 100, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"faces \(triangles\) must be \(N, 3\)"):
        sample_mesh(v, f[:, :2], 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"vertices must be \(N, 3\)"):
        sample_mesh(v[:, :2], f, 10, np.random.default_rng(0))


# ------------------------------------------------------------------ Shape record


def _shape(**kw) -> Shape:
    pts, nrm = _draw("sphere", 100)
    args = dict(name="sphere", category="none", points=pts, normals=nrm,
                eval_idx=np.arange(10), base_name="sphere")
    args.update(kw)
    return Shape(**args)


def test_shape_coerces_dtypes():
    s = _shape(eval_idx=np.arange(10, dtype=np.int32))
    assert s.points.dtype == np.float32 and s.normals.dtype == np.float32
    assert s.eval_idx.dtype == np.int64
    assert len(s) == 100


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"category": "noisy"}, "category"),
        ({"points": np.zeros((100, 2))}, r"\(N, 3\)"),
        ({"normals": np.zeros((99, 3))}, "normals must have shape"),
        ({"normals": np.tile([0.0, 0.0, 2.0], (100, 1))}, "unit length"),
        ({"eval_idx": np.array([0, 100])}, r"\[0, 100\)"),
        ({"eval_idx": np.array([-1])}, r"\[0, 100\)"),
        ({"eval_idx": np.array([0.5])}, "integers"),
        ({"points": np.full((100, 3), np.nan)}, "NaN"),
    ],
)
def test_shape_rejects_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        _shape(**kw)


def test_category_names():
    assert CATEGORIES == ("none", "low", "med", "high", "gradient", "stripes")
    assert [CATEGORY_LABELS[c] for c in CATEGORIES] == ["None", "Low", "Med", "High",
                                                        "Gradient", "Stripes"]


def test_shape_rescales_near_unit_normals_without_touching_the_input():
    pts, nrm = _draw("sphere", 100)
    given = nrm * 1.0004
    s = _shape(normals=given)
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(given, nrm * 1.0004)  # caller's array unchanged
    again = _shape(normals=s.normals)  # float32 unit normals pass through bit for bit
    np.testing.assert_array_equal(again.normals, s.normals)
