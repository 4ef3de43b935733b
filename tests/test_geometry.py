"""Tests for normalstitch.geometry: knn, farthest point sampling, rotations."""

import numpy as np
import pytest
import torch

from normalstitch.geometry import (
    build_tree,
    farthest_point_sample,
    knn,
    quaternion_to_matrix,
    random_rotations,
)
from tests.conftest import unit_sphere_points as _sphere
from tests.reference import farthest_point_sample_naive, knn_naive, quaternion_to_matrix_naive


def _fps_violations(points: np.ndarray, order: np.ndarray, tol: float = 1e-5) -> int:
    """Number of picks that are not a farthest point from the picks before them."""
    p = points.astype(np.float64)
    mind = np.linalg.norm(p - p[order[0]], axis=1)
    bad = 0
    for j in order[1:]:
        bad += int(mind[j] < mind.max() - tol)
        mind = np.minimum(mind, np.linalg.norm(p - p[j], axis=1))
    return bad


def test_knn_matches_naive_and_sorted():
    p = np.random.default_rng(1).random((500, 3)).astype(np.float32)
    q = p[:40] + 0.01
    d, i = knn(p, q, 12)
    dn, inn = knn_naive(p, q, 12)
    assert d.dtype == np.float32 and i.dtype == np.int64 and d.shape == (40, 12)
    np.testing.assert_array_equal(i, inn)
    np.testing.assert_allclose(d, dn, atol=1e-6)
    assert (np.diff(d, axis=1) >= 0).all()
    tree = build_tree(p)
    np.testing.assert_array_equal(knn(p, q, 12, tree=tree)[1], i)
    assert knn(p, q, 1)[1].shape == (40, 1)


def test_knn_errors():
    p = np.zeros((5, 3), np.float32)
    with pytest.raises(ValueError, match=r"k=6.*N=5"):
        knn(p, p, 6)
    with pytest.raises(ValueError, match="shape"):
        knn(np.zeros((5, 2)), p, 1)
    with pytest.raises(ValueError, match="NaN"):
        knn(np.full((5, 3), np.nan), p, 1)


def test_fps_is_exact_fps_and_matches_naive_from_same_start():
    p = _sphere(3000)
    s = farthest_point_sample(p, 100, seed=3)
    assert s.dtype == np.int64 and s.shape == (100,) and np.unique(s).size == 100
    assert _fps_violations(p, s) == 0
    # fpsample picks its own first point; from that start the naive FPS gives the same order
    np.testing.assert_array_equal(s, farthest_point_sample_naive(p, 100, start_idx=int(s[0])))
    np.testing.assert_array_equal(s, farthest_point_sample(p, 100, seed=3))  # deterministic


def test_fps_covering_radius_beats_random():
    p = _sphere(4000, seed=2)
    s = farthest_point_sample(p, 64)
    rand = np.random.default_rng(0).choice(4000, 64, replace=False)
    radius = [knn(p[x], p, 1)[0].max() for x in (s, rand)]
    assert radius[0] < radius[1]


def test_fps_duplicates_and_edges():
    p = np.zeros((500, 3), np.float32)
    p[:10] = np.random.default_rng(0).random((10, 3))
    s = farthest_point_sample(p, 50)
    assert np.unique(s).size == 50  # distinct even with fewer distinct positions than m
    assert _fps_violations(p, s) == 0
    assert np.sort(farthest_point_sample(p[:6], 6)).tolist() == list(range(6))
    assert farthest_point_sample(p, 0).shape == (0,)
    with pytest.raises(ValueError, match="m=501.*N=500"):
        farthest_point_sample(p, 501)


def test_random_rotations_are_rotations_and_uniform():
    r = random_rotations(20000, np.random.default_rng(0))
    assert r.shape == (20000, 3, 3) and r.dtype == np.float32
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-5)
    # Haar measure: E[R] = 0, and R e_z is uniform on the sphere (mean z ~ 0, var 1/3)
    np.testing.assert_allclose(r.mean(axis=0), 0, atol=0.02)
    z = r[:, 2, 2]
    assert abs(z.var() - 1 / 3) < 0.02
    same = random_rotations(3, np.random.default_rng(5))
    np.testing.assert_array_equal(same, random_rotations(3, np.random.default_rng(5)))


def test_quaternion_to_matrix():
    g = torch.Generator().manual_seed(0)
    q = torch.randn(4, 5, 4, generator=g)
    m = quaternion_to_matrix(q)
    assert m.shape == (4, 5, 3, 3)
    torch.testing.assert_close(m.double(), quaternion_to_matrix_naive(q), atol=1e-6, rtol=0)
    torch.testing.assert_close(quaternion_to_matrix(torch.tensor([2.0, 0, 0, 0])), torch.eye(3))
    torch.testing.assert_close(quaternion_to_matrix(q), quaternion_to_matrix(-3 * q))
    # 90 degrees about z: (cos 45, 0, 0, sin 45) maps x to y
    qz = torch.tensor([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], dtype=torch.float32)
    torch.testing.assert_close(quaternion_to_matrix(qz) @ torch.tensor([1.0, 0, 0]),
                               torch.tensor([0.0, 1, 0]), atol=1e-6, rtol=0)
    q.requires_grad_(True)
    quaternion_to_matrix(q).sum().backward()
    assert torch.isfinite(q.grad).all()
    with pytest.raises(ValueError, match="4"):
        quaternion_to_matrix(torch.zeros(3, 3))
