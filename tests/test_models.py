"""Tests of the patch-level network and its parts (normalstitch.models)."""

from __future__ import annotations

import math

import pytest
import torch

from normalstitch.models import (
    EdgeConv,
    PatchNet,
    PlanarExperts,
    PointSelfAttention,
    QuaternionSpatialTransformer,
    ResidualDGCNN,
    feature_knn,
)
from normalstitch.models.ops import gather_neighbours
from tests.reference import feature_knn_naive

# small widths keep every test well under a second on 2 cores
TINY = dict(
    k=6,
    edge_channels=8,
    head_widths=[8, 4],
    qst_edge_widths=[8, 16],
    qst_point_width=32,
    qst_fc_widths=[16, 8],
    num_heads=2,
)


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# --------------------------------------------------------------------------- kNN, EdgeConv


@pytest.mark.parametrize("dilation", [1, 3])
def test_feature_knn_matches_naive(dilation: int) -> None:
    x = torch.randn(3, 5, 40, generator=_gen())
    fast = feature_knn(x, k=4, dilation=dilation)
    slow = feature_knn_naive(x, k=4, dilation=dilation)
    assert fast.shape == (3, 40, 4) and fast.dtype == torch.int64
    assert torch.equal(fast, slow)
    # the point itself is its own nearest neighbour
    assert torch.equal(fast[..., 0], torch.arange(40).expand(3, 40))


def test_feature_knn_clamps_to_patch_size() -> None:
    x = torch.randn(2, 3, 5, generator=_gen())
    assert feature_knn(x, k=20).shape == (2, 5, 5)
    # 5 candidates, every 4th kept -> indices 0 and 4 of the sorted list
    assert feature_knn(x, k=20, dilation=4).shape == (2, 5, 2)


def test_feature_knn_under_bf16_autocast_is_float32_exact() -> None:
    x = torch.randn(2, 8, 30, generator=_gen())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        idx = feature_knn(x, k=5)
    assert torch.equal(idx, feature_knn_naive(x, k=5))


def test_feature_knn_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match=r"\(B, C, K\)"):
        feature_knn(torch.zeros(4, 3), k=2)
    with pytest.raises(ValueError, match="dilation"):
        feature_knn(torch.zeros(1, 3, 4), k=2, dilation=0)


def test_gather_neighbours_picks_the_indexed_columns() -> None:
    x = torch.randn(2, 4, 7, generator=_gen())
    idx = torch.randint(0, 7, (2, 7, 3), generator=_gen(1))
    got = gather_neighbours(x, idx)
    for b in range(2):
        for i in range(7):
            for j in range(3):
                assert torch.equal(got[b, :, i, j], x[b, :, idx[b, i, j]])


def test_edgeconv_weight_factorises_as_a_xj_plus_b_minus_a_xi() -> None:
    # the layout promised to the speed work: conv([x_j - x_i, x_i]) = A x_j + (B - A) x_i
    conv = EdgeConv(5, 7, k=4).eval()
    x = torch.randn(2, 5, 12, generator=_gen())
    idx = feature_knn(x, 4)
    weight = conv.conv.weight[:, :, 0, 0]
    a, b = weight[:, :5], weight[:, 5:]
    xj = gather_neighbours(x, idx)  # (B, C, K, k)
    pre = torch.einsum("oc,bckn->bokn", a, xj) + torch.einsum("oc,bck->bok", b - a, x)[..., None]
    expected = conv.act(conv.bn(pre)).amax(-1)
    torch.testing.assert_close(conv(x), expected, rtol=1e-5, atol=1e-5)


def test_residual_dgcnn_shapes_and_residual_structure() -> None:
    net = ResidualDGCNN(channels=8, k=5, dilations=[1, 2, 1, 2]).eval()
    x = torch.randn(3, 3, 25, generator=_gen())
    out = net(x)
    assert net.out_channels == 24 and out.shape == (3, 24, 25)
    f1, f2, f3 = out.split(8, dim=1)
    # f3 = EdgeConv_3(f2) + f2 and an EdgeConv output is a max of LeakyReLU values
    torch.testing.assert_close(f3 - f2, net.layers[3](f2))
    with pytest.raises(ValueError, match="num_concat"):
        ResidualDGCNN(dilations=[1, 1], num_concat=3)


# --------------------------------------------------------------------------- QST


def test_qst_training_batch_of_one_is_a_clear_error() -> None:
    qst = QuaternionSpatialTransformer(k=3, edge_widths=[4], point_width=8, fc_widths=[4]).train()
    with pytest.raises(ValueError, match=r"B >= 2.*\(1, 9, 3\)"):
        qst(torch.randn(1, 9, 3, generator=_gen()))
    qst.eval()(torch.randn(1, 9, 3, generator=_gen()))  # fine at inference


def test_qst_subsample_is_a_per_call_argument() -> None:
    """``qst(points, num_points)`` equals a QST configured with that subsample, and leaves
    the module's own setting alone (calls are re-entrant)."""
    torch.manual_seed(0)
    qst = QuaternionSpatialTransformer(k=3, edge_widths=[4], point_width=8, fc_widths=[4])
    with torch.no_grad():
        qst.head.weight.normal_(generator=_gen(3))
    qst.eval()
    pts = torch.randn(3, 20, 3, generator=_gen())
    _, per_call = qst(pts, 6)
    assert qst.num_points is None
    qst.num_points = 6
    _, configured = qst(pts)
    torch.testing.assert_close(per_call, configured)
    _, everything = qst(pts, None)
    assert not torch.allclose(everything, configured)
    with pytest.raises(ValueError, match="num_points must be >= 1 or None"):
        qst(pts, 0)


def test_qst_starts_at_identity_and_is_orthonormal() -> None:
    qst = QuaternionSpatialTransformer(k=5, edge_widths=[8, 16], point_width=32, fc_widths=[16])
    pts = torch.randn(4, 30, 3, generator=_gen())
    canonical, rot = qst(pts)
    torch.testing.assert_close(rot, torch.eye(3).expand(4, 3, 3))
    torch.testing.assert_close(canonical, pts)
    with torch.no_grad():
        qst.head.bias.copy_(torch.tensor([0.3, -0.5, 0.8, 0.1]))
        qst.head.weight.normal_(generator=_gen(2))
    canonical, rot = qst(pts)
    eye = torch.eye(3).expand(4, 3, 3)
    torch.testing.assert_close(rot @ rot.transpose(1, 2), eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(rot), torch.ones(4), atol=1e-5, rtol=0)
    assert (rot - eye).abs().amax() > 0.1  # no longer the identity
    torch.testing.assert_close(canonical, pts @ rot)


# --------------------------------------------------------------------------- attention


@pytest.mark.parametrize("scale", ["sqrt_k", "sqrt_d", "learnable"])
@pytest.mark.parametrize(("ff", "residual_norm"), [(0, False), (0, True), (16, True), (16, False)])
def test_attention_matches_manual_formula(scale: str, ff: int, residual_norm: bool) -> None:
    att = PointSelfAttention(dim=12, num_heads=3, scale=scale, feedforward_dim=ff,
                             residual_norm=residual_norm).eval()
    x = torch.randn(2, 9, 12, generator=_gen())
    q, k, v = att.qkv(x).view(2, 9, 3, 3, 4).permute(2, 0, 3, 1, 4)
    factor = {"sqrt_k": 1 / math.sqrt(9), "sqrt_d": 1 / math.sqrt(4), "learnable": 0.5}[scale]
    heads = torch.softmax(q @ k.transpose(-1, -2) * factor, dim=-1) @ v
    attended = att.proj(heads.transpose(1, 2).reshape(2, 9, 12))
    torch.testing.assert_close(att.attend(x), attended, rtol=1e-5, atol=1e-5)
    out = att(x)
    assert out.shape == x.shape
    if ff == 0 and not residual_norm:
        torch.testing.assert_close(out, attended, rtol=1e-5, atol=1e-5)
    if residual_norm:
        # post-LayerNorm output has zero mean per point
        torch.testing.assert_close(out.mean(-1), torch.zeros(2, 9), atol=1e-5, rtol=0)


def test_attention_is_permutation_equivariant() -> None:
    att = PointSelfAttention(dim=8, num_heads=2).eval()
    x = torch.randn(1, 10, 8, generator=_gen())
    perm = torch.randperm(10, generator=_gen(3))
    torch.testing.assert_close(att(x)[:, perm], att(x[:, perm]), rtol=1e-5, atol=1e-5)


def test_attention_rejects_bad_config_and_input() -> None:
    with pytest.raises(ValueError, match="divisible"):
        PointSelfAttention(dim=10, num_heads=3)
    with pytest.raises(ValueError, match="scale"):
        PointSelfAttention(dim=8, num_heads=2, scale="sqrt")
    with pytest.raises(ValueError, match=r"\(B, K, 8\)"):
        PointSelfAttention(dim=8, num_heads=2)(torch.zeros(1, 4, 6))


# --------------------------------------------------------------------------- experts


def test_grouped_experts_equal_separate_branches() -> None:
    experts = PlanarExperts(in_channels=6, num_experts=3, widths=[5, 4], dropout=0.0).eval()
    with torch.no_grad():  # non-trivial BatchNorm statistics
        for m in experts.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.normal_(generator=_gen(4))
                m.running_var.uniform_(0.5, 2.0, generator=_gen(5))
    feat = torch.randn(2, 6, 11, generator=_gen())
    out, weights = experts(feat)
    assert out.shape == (2, 3, 11, 3) and weights.shape == (2, 11, 3)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2, 11))
    conv1, bn1, _, conv2, bn2, _, conv3 = experts.experts
    act = torch.nn.LeakyReLU(0.2)
    for e in range(3):
        # branch e alone: its slice of every weight and BatchNorm channel
        h = torch.nn.functional.conv1d(feat, conv1.weight[e * 5:(e + 1) * 5])
        h = act(torch.nn.functional.batch_norm(h, bn1.running_mean[e * 5:(e + 1) * 5],
                                               bn1.running_var[e * 5:(e + 1) * 5],
                                               bn1.weight[e * 5:(e + 1) * 5],
                                               bn1.bias[e * 5:(e + 1) * 5]))
        h = torch.nn.functional.conv1d(h, conv2.weight[e * 4:(e + 1) * 4])
        h = act(torch.nn.functional.batch_norm(h, bn2.running_mean[e * 4:(e + 1) * 4],
                                               bn2.running_var[e * 4:(e + 1) * 4],
                                               bn2.weight[e * 4:(e + 1) * 4],
                                               bn2.bias[e * 4:(e + 1) * 4]))
        h = torch.nn.functional.conv1d(h, conv3.weight[e * 3:(e + 1) * 3],
                                       conv3.bias[e * 3:(e + 1) * 3])
        torch.testing.assert_close(out[:, e], h.transpose(1, 2), rtol=1e-5, atol=1e-5)


def test_single_expert_has_unit_weight_and_no_weight_branch() -> None:
    experts = PlanarExperts(in_channels=6, num_experts=1, widths=[4]).eval()
    out, weights = experts(torch.randn(2, 6, 5, generator=_gen()))
    assert experts.weights is None
    assert out.shape == (2, 1, 5, 3)
    assert torch.equal(weights, torch.ones(2, 5, 1))


# --------------------------------------------------------------------------- PatchNet


@pytest.mark.parametrize("variant", ["basic", "multi_branch", "full"])
@pytest.mark.parametrize(("batch", "k"), [(1, 1), (2, 5), (3, 33)])
def test_patch_net_output_contract(variant: str, batch: int, k: int) -> None:
    net = PatchNet(variant=variant, **TINY).eval()
    pts = torch.randn(batch, k, 3, generator=_gen())
    with torch.inference_mode():
        out = net(pts)
    e = 1 if variant == "basic" else 3
    assert out["normal"].shape == (batch, k, 3)
    assert out["weight"].shape == (batch, k)
    assert out["experts"].shape == (batch, e, k, 3)
    assert out["expert_weights"].shape == (batch, k, e)
    assert out["rotation"].shape == (batch, 3, 3)
    assert all(t.dtype == torch.float32 for t in out.values())
    torch.testing.assert_close(out["normal"].norm(dim=-1), torch.ones(batch, k))
    # the reported normal is the highest-weight expert, normalised
    best = out["expert_weights"].argmax(-1)
    chosen = out["experts"][torch.arange(batch)[:, None], best, torch.arange(k)[None, :]]
    torch.testing.assert_close(out["normal"], torch.nn.functional.normalize(chosen, dim=-1))
    torch.testing.assert_close(out["weight"], out["expert_weights"].amax(-1))
    if variant == "basic":
        assert torch.equal(out["weight"], torch.ones(batch, k))


def test_variant_defaults_and_explicit_overrides() -> None:
    assert PatchNet("basic", **TINY).num_experts == 1
    assert PatchNet("basic", **TINY).attention is None
    assert PatchNet("multi_branch", **TINY).attention is None
    assert PatchNet("full", **TINY).attention is not None
    net = PatchNet("full", num_experts=5, use_attention=False, use_qst=False, **TINY)
    assert net.num_experts == 5 and net.attention is None and net.qst is None
    with pytest.raises(ValueError, match="variant"):
        PatchNet("huge")


def test_predictions_rotate_back_to_the_input_frame() -> None:
    # with a fixed, non-trivial QST rotation: canonical-frame experts @ R^T = returned experts
    net = PatchNet("multi_branch", **TINY).eval()
    with torch.no_grad():
        net.qst.head.bias.copy_(torch.tensor([0.2, 0.7, -0.4, 0.3]))
    pts = torch.randn(2, 16, 3, generator=_gen())
    out = net(pts)
    rot = out["rotation"]
    canonical = pts @ rot
    raw, _ = net.experts(net.backbone(canonical.transpose(1, 2)))
    torch.testing.assert_close(out["experts"], raw @ rot.transpose(1, 2).unsqueeze(1),
                               rtol=1e-4, atol=1e-5)


def test_without_qst_the_rotation_is_the_identity() -> None:
    net = PatchNet("basic", use_qst=False, **TINY).eval()
    out = net(torch.randn(2, 10, 3, generator=_gen()))
    assert torch.equal(out["rotation"], torch.eye(3).expand(2, 3, 3))


def test_patch_net_rejects_bad_input() -> None:
    net = PatchNet("basic", **TINY)
    with pytest.raises(ValueError, match=r"\(B, K, 3\).*\(4, 3\)"):
        net(torch.zeros(4, 3))
    with pytest.raises(ValueError, match=r"\(2, 5, 2\)"):
        net(torch.zeros(2, 5, 2))
    with pytest.raises(ValueError, match="floating"):
        net(torch.zeros(2, 5, 3, dtype=torch.int64))
    bad = torch.zeros(2, 5, 3)
    bad[1, 2, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        net(bad)


@pytest.mark.parametrize("variant", ["basic", "multi_branch", "full"])
def test_gradients_reach_every_parameter(variant: str) -> None:
    net = PatchNet(variant=variant, feedforward_dim=8, **TINY).train()
    # start the QST away from its zero-initialised head so gradients flow through it too
    with torch.no_grad():
        net.qst.head.weight.normal_(std=0.1, generator=_gen(1))
    pts = torch.randn(3, 20, 3, generator=_gen())
    out = net(pts)
    loss = out["experts"].square().mean() + out["expert_weights"][..., 0].mean()
    loss.backward()
    for name, param in net.named_parameters():
        assert param.grad is not None, name
        assert torch.isfinite(param.grad).all(), name
        assert param.grad.abs().sum() > 0, name


def test_bf16_autocast_keeps_unit_normals_and_orthonormal_rotations() -> None:
    net = PatchNet("full", **TINY).eval()
    with torch.no_grad():
        net.qst.head.bias.copy_(torch.tensor([0.2, 0.7, -0.4, 0.3]))
    pts = torch.randn(2, 24, 3, generator=_gen())
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(pts)
    with torch.inference_mode():
        ref = net(pts)
    assert out["normal"].dtype == torch.float32
    torch.testing.assert_close(out["normal"].norm(dim=-1), torch.ones(2, 24))
    rot = out["rotation"]
    torch.testing.assert_close(rot @ rot.transpose(1, 2), torch.eye(3).expand(2, 3, 3),
                               atol=1e-5, rtol=0)
    # only the raw quaternion is bf16 (~3 significant digits); the matrix itself is float32
    torch.testing.assert_close(rot, ref["rotation"], atol=5e-3, rtol=0)
    cos = (out["normal"] * ref["normal"]).sum(-1).abs()
    assert cos.median() > 0.99  # bf16 agrees with float32 on almost every point


def test_training_step_under_bf16_autocast_backpropagates() -> None:
    net = PatchNet("full", **TINY).train()
    pts = torch.randn(2, 16, 3, generator=_gen())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(pts)
        loss = out["experts"].float().square().mean()
    loss.backward()
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
