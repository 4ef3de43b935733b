"""Tests for normalstitch.baselines on analytic surfaces with known normals."""

from __future__ import annotations

import numpy as np
import pytest

from normalstitch.baselines import (
    SCALES,
    JetNormals,
    PCANormals,
    make_baselines,
)
from tests.reference import jet_normals_naive, pca_normals_naive


def unoriented_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.abs((a * b).sum(1)), 0, 1)))


def sphere(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p.astype(np.float32), p


def plane(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    u = np.array([2.0, -1.0, 0.0]) / np.sqrt(5)
    v = np.cross(normal, u)
    pts = 5.0 + uv[:, :1] * u + uv[:, 1:] * v
    return pts.astype(np.float32), np.tile(normal, (n, 1))


def cylinder(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n)
    h = rng.uniform(-2, 2, n)
    pts = np.stack([np.cos(t), np.sin(t), h], axis=1)
    return pts.astype(np.float32), np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)


@pytest.mark.parametrize("cls", [PCANormals, JetNormals])
def test_plane_is_exact(cls):
    pts, gt = plane(800)
    pred = cls("small").predict(pts)
    assert pred.shape == (800, 3) and pred.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(pred, axis=1), 1.0, atol=1e-6)
    assert unoriented_deg(pred, gt).max() < 0.05


@pytest.mark.parametrize(("cls", "tol"), [(PCANormals, 2.0), (JetNormals, 0.1)])
@pytest.mark.parametrize("shape", [sphere, cylinder])
def test_curved_surfaces_recovered(cls, tol, shape):
    pts, gt = shape(2000)
    err = unoriented_deg(cls(18).predict(pts), gt)
    assert np.sqrt((err**2).mean()) < tol


def test_jet_beats_pca_on_curved_surface_at_large_scale():
    # With 450 of 2000 points a neighbourhood spans a wide cap: the PCA plane is off the
    # tangent plane by the cap's asymmetry, while the quadratic jet models the curvature.
    pts, gt = sphere(2000, seed=8)
    q = np.arange(0, 2000, 5)
    k = SCALES["large"]
    pca = np.sqrt((unoriented_deg(PCANormals(k).predict(pts, q), gt[q]) ** 2).mean())
    jet = np.sqrt((unoriented_deg(JetNormals(k).predict(pts, q), gt[q]) ** 2).mean())
    assert jet < 0.5 * pca
    assert jet < 1.0


def test_higher_order_jet_is_more_accurate_on_a_quadric():
    # z = 0.3 x^2 + 0.6 y^2: in the tilted local frame the height field has cubic terms,
    # which a third-order jet captures.
    rng = np.random.default_rng(3)
    xy = rng.uniform(-1, 1, size=(2000, 2))
    pts = np.column_stack([xy, 0.3 * xy[:, 0] ** 2 + 0.6 * xy[:, 1] ** 2]).astype(np.float32)
    gt = np.column_stack([-0.6 * xy[:, 0], -1.2 * xy[:, 1], np.ones(2000)])
    q = np.flatnonzero(np.abs(xy).max(1) < 0.4)  # away from the open border
    err = [
        np.sqrt((unoriented_deg(cls.predict(pts, q), gt[q]) ** 2).mean())
        for cls in (PCANormals(450), JetNormals(450, order=2), JetNormals(450, order=3))
    ]
    assert err[2] < err[1] < err[0]
    assert err[2] < 0.1


@pytest.mark.parametrize("order", [1, 2, 3])
def test_jet_matches_naive(order):
    pts, _ = sphere(300, seed=4)
    pts = pts + np.random.default_rng(5).normal(scale=0.01, size=pts.shape).astype(np.float32)
    q = np.arange(0, 300, 7)
    batched = JetNormals(20, order=order).predict(pts, q)
    naive = jet_normals_naive(pts, 20, order, q)
    assert unoriented_deg(batched, naive).max() < 1e-3


def test_pca_matches_naive_and_query_subset():
    pts, _ = sphere(300, seed=6)
    pts = pts + np.random.default_rng(7).normal(scale=0.02, size=pts.shape).astype(np.float32)
    q = np.array([5, 0, 299, 5], dtype=np.int64)
    sub = PCANormals(30).predict(pts, q)
    assert unoriented_deg(sub, pca_normals_naive(pts, 30, q)).max() < 1e-3
    full = PCANormals(30).predict(pts)
    np.testing.assert_array_equal(sub, full[q])


def test_a_singular_jet_neighbourhood_stays_finite():
    """Points of a neighbourhood on one line make the jet's normal equations singular; the
    baseline's ridge keeps them solvable (before: a pseudo-inverse fallback)."""
    line = np.zeros((40, 3))
    line[:, 0] = np.linspace(0, 1, 40)
    line[20:, 1] = 0.5  # two parallel lines: every 12-neighbourhood near an end is collinear
    normals = JetNormals(12).predict(line)
    assert np.isfinite(normals).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)


def test_names_and_factory():
    bl = make_baselines()
    assert [b.name for b in bl] == [
        "pca_small", "pca_medium", "pca_large", "jet_small", "jet_medium", "jet_large",
    ]  # fmt: skip
    assert bl[1].k == 112 and bl[5].k == 450
    assert PCANormals(40).name == "pca_k40"
    assert [b.name for b in make_baselines(("jet",), ("medium",))] == ["jet_medium"]
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baselines(("svm",))


def test_errors():
    pts, _ = sphere(50)
    with pytest.raises(ValueError, match=r"k=112.*N=50"):
        PCANormals("medium").predict(pts)
    with pytest.raises(ValueError, match=r"points must be \(N, 3\)"):
        JetNormals(6).predict(pts[:, :2])
    with pytest.raises(ValueError, match=r"\[0, 50\)"):
        PCANormals(5).predict(pts, np.array([50]))
    with pytest.raises(ValueError, match="integer"):
        PCANormals(5).predict(pts, np.array([0.5]))
    with pytest.raises(ValueError, match="unknown scale"):
        PCANormals("huge")
    with pytest.raises(ValueError, match="needs k >= 6"):
        JetNormals(4)
    with pytest.raises(ValueError, match="k >= 3"):
        PCANormals(2)
