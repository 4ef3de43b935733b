"""Tests of the weighted sign-invariant expert loss (normalstitch.models.loss)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from normalstitch.models.loss import PatchNormalLoss, expert_normal_loss, spatial_weights


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _unit(*shape: int, seed: int = 0) -> torch.Tensor:
    return F.normalize(torch.randn(*shape, 3, generator=_gen(seed)), dim=-1)


def _softmax_weights(b: int, k: int, e: int, seed: int = 1) -> torch.Tensor:
    return torch.randn(b, k, e, generator=_gen(seed)).softmax(-1)


OPTIONS = [
    dict(squared=s, normalize=n, spatial_temperature=t)
    for s in (True, False)
    for n in (True, False)
    for t in (None, 0.8)
]


@pytest.mark.parametrize("opts", OPTIONS)
def test_zero_for_perfect_prediction_with_either_sign(opts: dict) -> None:
    gt = _unit(2, 10)
    pts = torch.randn(2, 10, 3, generator=_gen(2))
    signs = torch.where(torch.rand(2, 3, 10, 1, generator=_gen(3)) < 0.5, -1.0, 1.0)
    experts = gt.unsqueeze(1) * signs  # every expert right up to sign
    loss = expert_normal_loss(experts, _softmax_weights(2, 10, 3), gt, pts, **opts)
    # not squared adds sqrt(eps) = 1e-4 per point, never more
    assert 0.0 <= float(loss) < 2e-4


@pytest.mark.parametrize("opts", OPTIONS)
def test_invariant_to_flipping_ground_truth_signs(opts: dict) -> None:
    gt = _unit(2, 12)
    experts = torch.randn(2, 3, 12, 3, generator=_gen(4))
    weights = _softmax_weights(2, 12, 3)
    pts = torch.randn(2, 12, 3, generator=_gen(2))
    flip = torch.where(torch.rand(2, 12, 1, generator=_gen(5)) < 0.5, -1.0, 1.0)
    a = expert_normal_loss(experts, weights, gt, pts, **opts)
    b = expert_normal_loss(experts, weights, gt * flip, pts, **opts)
    torch.testing.assert_close(a, b)
    assert a > 0.01


def test_squared_normalised_equals_two_one_minus_abs_cos() -> None:
    gt = _unit(1, 50)
    pred = 3.0 * _unit(1, 1, 50, seed=7)  # length must not matter once normalised
    w = torch.ones(1, 50, 1)
    cos = (F.normalize(pred[:, 0], dim=-1) * gt).sum(-1).abs()
    loss = expert_normal_loss(pred, w, gt, squared=True, normalize=True, spatial_temperature=None)
    torch.testing.assert_close(loss, (2 * (1 - cos)).mean())
    l2 = expert_normal_loss(pred, w, gt, squared=False, normalize=True, spatial_temperature=None)
    # |n_e -+ n| = 2 sin(theta / 2) for unit vectors
    theta = torch.arccos(cos.clamp(max=1.0))
    torch.testing.assert_close(l2, (2 * torch.sin(theta / 2)).mean(), atol=1e-4, rtol=1e-4)


def test_unnormalised_loss_penalises_length() -> None:
    gt = _unit(1, 8)
    w = torch.ones(1, 8, 1)
    long = (2.0 * gt).unsqueeze(1)
    assert expert_normal_loss(long, w, gt, normalize=True, spatial_temperature=None) < 1e-6
    torch.testing.assert_close(
        expert_normal_loss(long, w, gt, normalize=False, spatial_temperature=None),
        torch.tensor(1.0),  # |2n - n|^2 = 1
    )


def test_expert_weights_select_the_errors() -> None:
    gt = _unit(1, 6)
    right = gt.unsqueeze(1)
    wrong = torch.cross(gt, _unit(1, 6, seed=9), dim=-1).unsqueeze(1)  # perpendicular
    experts = torch.cat([right, F.normalize(wrong, dim=-1)], dim=1)
    kw = dict(squared=True, normalize=True, spatial_temperature=None)
    on_right = torch.tensor([1.0, 0.0]).expand(1, 6, 2)
    on_wrong = torch.tensor([0.0, 1.0]).expand(1, 6, 2)
    assert expert_normal_loss(experts, on_right, gt, **kw) < 1e-6
    torch.testing.assert_close(expert_normal_loss(experts, on_wrong, gt, **kw), torch.tensor(2.0))
    half = torch.full((1, 6, 2), 0.5)
    torch.testing.assert_close(expert_normal_loss(experts, half, gt, **kw), torch.tensor(1.0))


def test_gradient_reaches_the_weights_and_prefers_the_better_expert() -> None:
    gt = _unit(1, 6)
    experts = torch.cat([gt.unsqueeze(1), _unit(1, 1, 6, seed=3)], dim=1)
    logits = torch.zeros(1, 6, 2, requires_grad=True)
    expert_normal_loss(experts, logits.softmax(-1), gt, spatial_temperature=None).backward()
    # descending the loss raises the logit of the exact expert
    assert (logits.grad[..., 0] < 0).all() and (logits.grad[..., 1] > 0).all()


def test_l2_loss_has_finite_gradient_at_a_perfect_prediction() -> None:
    gt = _unit(1, 4)
    pred = gt.unsqueeze(1).clone().requires_grad_(True)
    loss = expert_normal_loss(pred, torch.ones(1, 4, 1), gt, squared=False, spatial_temperature=None)
    loss.backward()
    assert torch.isfinite(pred.grad).all()


def test_spatial_weights_formula() -> None:
    pts = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [0.0, 0.5, 0]]])
    mean = pts.mean(1, keepdim=True)
    d2 = (pts - mean).square().sum(-1)
    expected = torch.exp(-(d2 / d2.max()) / 0.8)
    torch.testing.assert_close(spatial_weights(pts, 0.8), expected)
    w = spatial_weights(pts)
    assert math.isclose(float(w.min()), math.exp(-1 / 0.8), rel_tol=1e-6)
    # a degenerate patch (all points equal) gets weight 1, not NaN
    torch.testing.assert_close(spatial_weights(torch.ones(1, 5, 3)), torch.ones(1, 5))
    with pytest.raises(ValueError, match="temperature"):
        spatial_weights(pts, 0.0)


def test_spatial_weighting_downweights_far_points() -> None:
    pts = torch.tensor([[[0.0, 0, 0], [0.1, 0, 0], [-0.1, 0, 0], [5.0, 0, 0]]])
    gt = torch.tensor([[[0.0, 0, 1]] * 4])
    experts = gt.clone().unsqueeze(1)
    experts[0, 0, 3] = torch.tensor([1.0, 0, 0])  # only the far point is wrong
    w = torch.ones(1, 4, 1)
    plain = expert_normal_loss(experts, w, gt, pts, spatial_temperature=None)
    weighted = expert_normal_loss(experts, w, gt, pts, spatial_temperature=0.8)
    assert weighted < 0.5 * plain


def test_module_wrapper_uses_the_patch_net_output_keys() -> None:
    gt = _unit(2, 7)
    out = {"experts": torch.randn(2, 3, 7, 3, generator=_gen()), "expert_weights": _softmax_weights(2, 7, 3)}
    pts = torch.randn(2, 7, 3, generator=_gen(2))
    crit = PatchNormalLoss(squared=False, normalize=False, spatial_weight=True, spatial_temperature=0.5)
    expected = expert_normal_loss(out["experts"], out["expert_weights"], gt, pts, squared=False,
                                  normalize=False, spatial_temperature=0.5)
    torch.testing.assert_close(crit(out, gt, pts), expected)
    no_sp = PatchNormalLoss(spatial_weight=False)
    torch.testing.assert_close(no_sp(out, gt), expert_normal_loss(out["experts"], out["expert_weights"],
                                                                 gt, spatial_temperature=None))


def test_loss_rejects_mismatched_shapes() -> None:
    experts = torch.zeros(2, 3, 7, 3)
    with pytest.raises(ValueError, match=r"\(2, 7, 3\).*\(2, 6, 3\)"):
        expert_normal_loss(experts, torch.ones(2, 7, 3), torch.zeros(2, 6, 3), spatial_temperature=None)
    with pytest.raises(ValueError, match="expert_weights"):
        expert_normal_loss(experts, torch.ones(2, 7, 2), torch.zeros(2, 7, 3), spatial_temperature=None)
    with pytest.raises(ValueError, match="spatial"):
        expert_normal_loss(experts, torch.ones(2, 7, 3), torch.zeros(2, 7, 3), None, spatial_temperature=0.8)
    with pytest.raises(ValueError, match=r"\(B, E, K, 3\)"):
        expert_normal_loss(torch.zeros(2, 7, 3), torch.ones(2, 7, 1), torch.zeros(2, 7, 3))


def test_loss_is_float32_under_bf16_autocast() -> None:
    gt = _unit(2, 9)
    experts = torch.randn(2, 3, 9, 3, generator=_gen()).bfloat16()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss = expert_normal_loss(experts, _softmax_weights(2, 9, 3).bfloat16(), gt, gt)
    assert loss.dtype == torch.float32 and torch.isfinite(loss)
