"""geometry/fitting.py: batched weighted plane and jet fits against their per-point twins,
analytic surfaces, gradients, and the shape checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from normalstitch.geometry.fitting import (
    agreement_log_weights,
    effective_count,
    monomial_exponents,
    weighted_jet_fit,
    weighted_jet_fit_naive,
    weighted_plane_fit,
    weighted_plane_fit_naive,
)


def _neighbourhoods(count: int = 40, k: int = 16, seed: int = 0, noise: float = 0.02):
    """(C, k, 3) samples of random quadrics z = c x^2 + d xy + e y^2 (+ noise), rotated, with
    the point the fit is made at, (0, 0, 0), in slot 0; (C, k) random weights; and the
    (C, 3, 3) rotations (column 2: the true normal at the origin)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1, 1, (count, k, 2))
    xy[:, 0] = 0.0
    coef = rng.normal(0, 0.5, (count, 3))
    z = coef[:, :1] * xy[..., 0] ** 2 + coef[:, 1:2] * xy[..., 0] * xy[..., 1] + coef[:, 2:] * xy[..., 1] ** 2
    z += rng.normal(0, noise, z.shape)
    z[:, 0] = 0.0
    local = np.concatenate([xy, z[..., None]], axis=-1)
    rot = np.linalg.qr(rng.normal(size=(count, 3, 3)))[0]
    weights = rng.uniform(0.05, 1.0, (count, k))
    return np.einsum("ckj,cij->cki", local, rot), weights, rot


def test_monomials_put_the_slopes_second_and_third():
    assert monomial_exponents(2) == [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]
    assert len(monomial_exponents(3)) == 10
    with pytest.raises(ValueError, match="order"):
        monomial_exponents(0)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_weighted_plane_fit_matches_its_naive_twin(dtype):
    rel, w, _ = _neighbourhoods()
    normal, evals, frames = weighted_plane_fit(torch.tensor(rel, dtype=dtype), torch.tensor(w, dtype=dtype))
    ref_normal, ref_evals = weighted_plane_fit_naive(rel, w)
    tol = 1e-10 if dtype == torch.float64 else 2e-5
    assert normal.dtype == dtype and frames.shape == (40, 3, 3)
    np.testing.assert_allclose(np.abs((normal.double().numpy() * ref_normal).sum(1)), 1.0, atol=tol * 10)
    np.testing.assert_allclose(evals.double().numpy(), ref_evals, atol=tol)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_weighted_jet_fit_matches_its_naive_twin_in_float64(order):
    rel, w, _ = _neighbourhoods(k=24)
    rel_t, w_t = torch.tensor(rel), torch.tensor(w)
    _, _, frames = weighted_plane_fit(rel_t, w_t)
    normal, residual = weighted_jet_fit(rel_t, w_t, frames, order=order, ridge=0.0)
    ref_normal, ref_residual = weighted_jet_fit_naive(rel, w, frames.numpy(), order=order)
    np.testing.assert_allclose(normal.numpy(), ref_normal, atol=1e-9)
    np.testing.assert_allclose(residual.numpy(), ref_residual, atol=1e-9)


def test_float32_jet_stays_close_to_the_float64_reference():
    rel, w, _ = _neighbourhoods()
    _, _, frames = weighted_plane_fit(torch.tensor(rel), torch.tensor(w))
    normal, _ = weighted_jet_fit(torch.tensor(rel, dtype=torch.float32), torch.tensor(w, dtype=torch.float32),
                                 frames.float())
    ref, _ = weighted_jet_fit_naive(rel, w, frames.numpy())
    # a float32 unit vector is itself only good to ~0.02 degrees
    assert np.degrees(np.arccos(np.clip((normal.double().numpy() * ref).sum(1), -1, 1))).max() < 0.05


def test_a_jet_is_exact_on_clean_quadrics_in_their_tangent_frame():
    rel, w, rot = _neighbourhoods(noise=0.0)
    true_normal = rot[:, :, 2]
    # columns (height, second, first) as the fit expects
    frames = torch.tensor(rot[:, :, [2, 1, 0]].copy())
    rel_t, w_t = torch.tensor(rel), torch.tensor(w)
    jet, residual = weighted_jet_fit(rel_t, w_t, frames, ridge=0.0)
    plane = weighted_plane_fit(rel_t, w_t)[0]
    jet_err = np.degrees(np.arccos(np.clip(np.abs((jet.numpy() * true_normal).sum(1)), 0, 1)))
    plane_err = np.degrees(np.arccos(np.clip(np.abs((plane.numpy() * true_normal).sum(1)), 0, 1)))
    assert jet_err.max() < 1e-5 and residual.max() < 1e-8
    assert plane_err.mean() > 1.0


def test_weights_select_one_side_of_a_sharp_edge():
    """Two half-planes at 90 degrees: weights on one of them give that plane's normal."""
    rng = np.random.default_rng(1)
    a = np.c_[rng.uniform(0, 1, (12, 2)), np.zeros(12)]                  # z = 0, x >= 0
    b = np.c_[np.zeros(12), rng.uniform(-1, 1, 12), rng.uniform(0, 1, 12)]  # x = 0
    rel = torch.tensor(np.r_[a, b][None])
    w = torch.tensor(np.r_[np.ones(12), np.full(12, 1e-9)][None])
    normal, evals, _ = weighted_plane_fit(rel, w)
    assert abs(float(normal[0, 2])) == pytest.approx(1.0, abs=1e-6)


def test_gradients_through_both_fits_pass_gradcheck():
    rel, w, _ = _neighbourhoods(count=3, k=10)
    rel_t = torch.tensor(rel)
    frames = weighted_plane_fit(rel_t, torch.tensor(w))[2].detach()
    w_t = torch.tensor(w, requires_grad=True)
    assert torch.autograd.gradcheck(lambda ww: weighted_jet_fit(rel_t, ww, frames)[0], (w_t,))
    assert torch.autograd.gradcheck(
        lambda ww: weighted_plane_fit(rel_t, ww)[0] * torch.sign(weighted_plane_fit(rel_t, ww)[0][..., 2:]).detach(),
        (w_t,))


def test_agreement_weights_and_effective_count():
    n_i = torch.tensor([[0.0, 0.0, 1.0]])
    n_j = torch.tensor([[[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]])
    log_w = agreement_log_weights(n_i, n_j, tau=0.1)
    np.testing.assert_allclose(log_w.numpy(), [[0.0, -10.0]], atol=1e-6)  # sign-blind
    assert float(effective_count(torch.ones(1, 9))) == pytest.approx(9.0)
    assert float(effective_count(torch.tensor([[1.0, 0.0, 0.0]]))) == pytest.approx(1.0)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(\.\.\., k, 3\)"):
        weighted_plane_fit(torch.zeros(4, 5, 2), torch.ones(4, 5))
    with pytest.raises(ValueError, match="weights must be"):
        weighted_plane_fit(torch.zeros(4, 5, 3), torch.ones(4, 6))
    with pytest.raises(ValueError, match="frames must be"):
        weighted_jet_fit(torch.zeros(4, 8, 3), torch.ones(4, 8), torch.eye(3))
