"""Orientation of unoriented normals: direction, viewpoint and the MST propagation."""

from __future__ import annotations

import numpy as np
import pytest

from normalstitch.geometry.orient import OrientOptions, orient_mst_naive, orient_normals


def _sphere(n: int, seed: int, centre=(0.0, 0.0, 0.0), radius: float = 1.0):
    rng = np.random.default_rng(seed)
    p = rng.standard_normal((n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    signs = np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    return p * radius + np.asarray(centre), (p * signs).astype(np.float32), p


def test_mst_makes_two_spheres_face_outward():
    """Two separate spheres (two components) with random signs: every normal ends up
    outward, as the exact normals say."""
    a_pts, a_nrm, a_out = _sphere(1500, 0)
    b_pts, b_nrm, b_out = _sphere(1000, 1, centre=(5.0, 0.0, 0.0), radius=0.5)
    pts, nrm = np.concatenate([a_pts, b_pts]), np.concatenate([a_nrm, b_nrm])
    oriented = orient_normals(pts, nrm, "mst")
    outward = np.concatenate([a_out, b_out])
    assert (np.einsum("nd,nd->n", oriented, outward) > 0).all()
    np.testing.assert_array_equal(np.abs(oriented), np.abs(nrm))  # only signs change


def test_mst_equals_the_per_node_reference():
    pts, nrm, _ = _sphere(600, 2)
    nrm = nrm + np.random.default_rng(3).normal(scale=0.2, size=nrm.shape).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    np.testing.assert_array_equal(orient_normals(pts, nrm, "mst"), orient_mst_naive(pts, nrm))


def test_mst_keeps_nan_rows_and_orients_a_creased_surface():
    """A folded sheet (two half-planes at 90 degrees) stays consistent across the crease."""
    rng = np.random.default_rng(4)
    u, v = rng.uniform(0, 1, 2000), rng.uniform(-1, 1, 2000)
    left = u < 0.5
    pts = np.where(left[:, None], np.stack([u - 0.5, v, np.zeros_like(u)], 1),
                   np.stack([np.zeros_like(u), v, u - 0.5], 1))
    true = np.where(left[:, None], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0])
    signs = np.where(rng.random(2000) < 0.5, -1.0, 1.0)[:, None]
    nrm = (true * signs).astype(np.float32)
    nrm[7] = np.nan
    oriented = orient_normals(pts, nrm, "mst")
    assert np.isnan(oriented[7]).all()
    agree = np.einsum("nd,nd->n", np.delete(oriented, 7, 0), np.delete(true, 7, 0))
    assert (agree > 0).all() or (agree < 0).all()


def test_direction_and_viewpoint_modes():
    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(-1, 1, (100, 2)), np.zeros(100)]
    nrm = np.tile(np.array([0, 0, 1], np.float32), (100, 1)) * rng.choice([-1, 1], (100, 1))
    assert (orient_normals(pts, nrm, "up")[:, 2] == 1).all()
    down = orient_normals(pts, nrm, {"mode": "direction", "direction": [0, 0, -2]})
    assert (down[:, 2] == -1).all()
    below = orient_normals(pts, nrm, {"mode": "viewpoint", "viewpoint": [0, 0, -10]})
    assert (below[:, 2] == -1).all()
    sensor = orient_normals(pts + [0, 0, 3], nrm, "viewpoint")  # default: the origin
    assert (sensor[:, 2] == -1).all()
    np.testing.assert_array_equal(orient_normals(pts, nrm, "none"), nrm)


@pytest.mark.parametrize("options, match", [
    ("outward", "mode must be one of"),
    ({"mode": "direction"}, "needs direction"),
    ({"mode": "direction", "direction": [0, 0, 0]}, "zero vector"),
    ({"mode": "viewpoint", "viewpoint": [0, float("nan"), 0]}, "3 finite numbers"),
    ({"mode": "mst", "neighbours": 0}, "neighbours must be >= 1"),
])
def test_bad_orient_options_are_named(options, match):
    with pytest.raises(ValueError, match=match):
        OrientOptions.from_config(options)


def test_mst_turns_open_terrain_up():
    """An airborne-like tile has no inside: its MST component faces +z (the autzen tile came
    out 94.7 % down by the centroid vote; 93.9 % up with this rule and PCA-30 normals)."""
    from normalstitch.baselines import baseline_normals
    from normalstitch.geometry.orient import orient_normals

    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 100, (6000, 2))
    # a shallow bowl (5 m deep over 100 m): the centroid vote turned it all down
    z = 0.002 * ((xy - 50) ** 2).sum(axis=1) + rng.normal(0, 0.05, 6000)
    pts = np.c_[xy, z]
    normals = baseline_normals("pca_k20", pts)
    normals[rng.random(6000) < 0.5] *= -1
    out = orient_normals(pts, normals, "mst")
    assert (out[:, 2] > 0).mean() > 0.99
    # a closed part still faces outward
    sphere = rng.normal(size=(3000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    out = orient_normals(sphere, sphere * np.where(rng.random(3000) < 0.5, -1, 1)[:, None], "mst")
    assert ((out * sphere).sum(axis=1) > 0).all()


def _same_csr(a, b) -> bool:
    return (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
            and np.array_equal(a.data, b.data))


@pytest.mark.parametrize("block", [1, 7, 1 << 16])
def test_blocked_mst_graph_is_the_whole_cloud_one_bit_for_bit(block):
    """The graph built a block of points at a time (bounded memory) is scipy's
    ``G.maximum(G.T)`` entry for entry and so is its spanning forest, also where weights
    tie (a creased sheet of exact normals), points repeat (a grid with copies: self-loops,
    equal distances) and there are fewer points than neighbours."""
    from scipy.sparse import coo_matrix

    from normalstitch.geometry.knn import build_tree
    from normalstitch.geometry.orient import (
        _edge_weights,
        _knn_graph,
        _mst_graph,
        _symmetric_graph,
    )
    from tests.reference import mst_graph_naive

    rng = np.random.default_rng(6)
    sphere, signed, _ = _sphere(800, 7)
    u, v = rng.uniform(0, 1, 600), rng.uniform(-1, 1, 600)
    left = u < 0.5
    crease = np.where(left[:, None], np.stack([u - 0.5, v, np.zeros_like(u)], 1),
                      np.stack([np.zeros_like(u), v, u - 0.5], 1))
    crease_nrm = np.where(left[:, None], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]).astype(np.float32)
    grid = np.stack(np.meshgrid(*[np.arange(8.0)] * 2, np.arange(2.0)), -1).reshape(-1, 3)
    grid = np.concatenate([grid, grid[:40]])
    tiny = rng.random((6, 3))
    clouds = [(sphere, signed), (crease, crease_nrm),
              (grid, np.tile(np.float32([0, 0, 1]), (len(grid), 1))),
              (tiny, rng.standard_normal((6, 3)).astype(np.float32))]
    for pts, nrm in clouds:
        for neighbours in (1, 10):
            n = len(pts)
            k = min(neighbours + 1, n)
            _, idx = build_tree(pts).query(pts, k=k)
            rows, cols = np.repeat(np.arange(n), k - 1), idx[:, 1:].ravel()
            whole = coo_matrix((_edge_weights(pts, nrm, rows, cols), (rows, cols)),
                               shape=(n, n)).tocsr()
            graph = _symmetric_graph(*_knn_graph(pts, nrm, neighbours, block), block)
            assert graph.indices.dtype == np.int32
            assert _same_csr(graph, whole.maximum(whole.T))
            assert _same_csr(_mst_graph(pts, nrm, neighbours, block),
                             mst_graph_naive(pts, nrm, neighbours))


def test_orient_mst_parts_labels_the_connected_parts_it_orients():
    """Two spheres far apart: two parts, each labelled on all its points, the normals those
    of ``orient_normals(..., "mst")``; a NaN row gets part -1."""
    from normalstitch.geometry.orient import orient_mst_parts

    rng = np.random.default_rng(5)
    a = rng.normal(size=(600, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    points = np.concatenate([a, a + 10.0])
    normals = np.concatenate([a, a]) * rng.choice([-1.0, 1.0], size=(1200, 1))
    points[7] = np.nan
    oriented, parts = orient_mst_parts(points, normals, neighbours=10)
    assert np.array_equal(oriented, orient_normals(points, normals, "mst"), equal_nan=True)
    assert parts[7] == -1
    assert len(set(parts[:600]) - {-1}) == 1 and len(set(parts[600:])) == 1
    assert parts[0] != parts[600]
