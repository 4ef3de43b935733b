"""The factorised / max-min EdgeConv paths agree with the literal edge-tensor reference.

Every comparison runs on random weights with non-trivial BatchNorm statistics (random
running means and variances, gammas of both signs), so the sign selection of the max/min
trick and the folded BatchNorm are both exercised. Whole networks are compared in float64:
the graphs are rebuilt from each layer's features, and float32 rounding differences of
1e-6 can flip a near-tie in the kNN ranking, which is a different (equally valid) graph,
not an error of the fast path. Single layers are also checked in float32 on a fixed graph.
"""

from __future__ import annotations

import copy

import pytest
import torch

from normalstitch.models import EdgeConv, PatchNet, QuaternionSpatialTransformer
from normalstitch.models.ops import edge_conv_naive, feature_knn
from normalstitch.models.patch_net import use_naive_edges
from tests.test_models import TINY

# the test_models widths without dropout, so fast and naive paths see the same activations
SMALL = dict(TINY, dropout=0.0)


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _randomise_batchnorm(net: torch.nn.Module, seed: int = 1) -> None:
    gen = _gen(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.weight.uniform_(-1.5, 1.5, generator=gen)  # negative gammas included
                m.bias.normal_(generator=gen)
                m.running_mean.normal_(std=0.3, generator=gen)
                m.running_var.uniform_(0.5, 2.0, generator=gen)
        for m in net.modules():
            if isinstance(m, QuaternionSpatialTransformer):
                m.head.weight.normal_(std=0.3, generator=gen)  # a non-identity rotation


def _pair(variant: str, **kwargs) -> tuple[PatchNet, PatchNet]:
    net = PatchNet(variant, **{**SMALL, **kwargs})
    _randomise_batchnorm(net)
    net = net.double()
    return net, use_naive_edges(copy.deepcopy(net))


@pytest.mark.parametrize("train", [False, True])
@pytest.mark.parametrize("in_channels", [3, 16])
def test_edgeconv_fast_matches_naive_on_a_fixed_graph(in_channels: int, train: bool) -> None:
    conv = EdgeConv(in_channels, 12, k=5)
    _randomise_batchnorm(conv)
    ref = copy.deepcopy(conv)
    conv.train(train)
    ref.train(train)
    x = torch.randn(3, in_channels, 30, generator=_gen()) * 2 + 0.5
    idx = feature_knn(x, 5, dilation=2)
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    fast = conv(xa, idx)
    slow = edge_conv_naive(xb, idx, ref.conv, ref.bn, 0.2)
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-5)
    grad = torch.randn(fast.shape, generator=_gen(2))
    (fast * grad).sum().backward()
    (slow * grad).sum().backward()
    torch.testing.assert_close(xa.grad, xb.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(conv.conv.weight.grad, ref.conv.weight.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(conv.bn.weight.grad, ref.bn.weight.grad, rtol=1e-4, atol=1e-4)
    # the batch statistics update the running buffers exactly as BatchNorm2d does
    torch.testing.assert_close(conv.bn.running_mean, ref.bn.running_mean)
    torch.testing.assert_close(conv.bn.running_var, ref.bn.running_var)
    assert int(conv.bn.num_batches_tracked) == int(ref.bn.num_batches_tracked)


@pytest.mark.parametrize("variant", ["basic", "multi_branch", "full"])
@pytest.mark.parametrize("num_points", [1, 7, 40])
def test_eval_fast_path_matches_the_plain_forward(variant: str, num_points: int) -> None:
    net, ref = _pair(variant)
    net.eval()
    ref.eval()
    pts = torch.randn(3, num_points, 3, generator=_gen(), dtype=torch.float64)
    with torch.inference_mode():
        fast, slow = net(pts), ref(pts)
        canonical = pts @ slow["rotation"]
        feat = net.backbone.forward_rows(canonical)  # (B, K, C) fast, on rows
        feat_ref = ref.backbone(canonical.transpose(1, 2))  # (B, C, K) reference
    # float64: the two paths differ by rounding only (~1e-15); 1e-10 catches any change of
    # the arithmetic, e.g. a BatchNorm eps (1e-5) dropped from the folded eval path
    for key in slow:
        assert (fast[key] - slow[key]).abs().max() <= 1e-10, key
    assert (feat - feat_ref.transpose(1, 2)).abs().max() <= 1e-10


@pytest.mark.parametrize("variant", ["basic", "full"])
def test_training_forward_and_gradients_match_the_plain_forward(variant: str) -> None:
    net, ref = _pair(variant)
    pts = torch.randn(4, 24, 3, generator=_gen(), dtype=torch.float64)
    fast, slow = net.train()(pts), ref.train()(pts)
    for key in slow:
        torch.testing.assert_close(fast[key], slow[key], rtol=1e-10, atol=1e-10)
    fast["experts"].square().mean().backward()
    slow["experts"].square().mean().backward()
    for (name, a), b in zip(net.named_parameters(), ref.parameters()):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-8, atol=1e-10, msg=name)
    for (name, a), b in zip(net.named_buffers(), ref.buffers()):
        torch.testing.assert_close(a, b, msg=name)


@pytest.mark.parametrize("train", [False, True])
def test_single_edgeconv_float32_is_tight_and_float64_exact(train: bool) -> None:
    """One layer, no chain of rounding: float32 within 2e-6 of the naive edge tensor, float64
    within 1e-12 (a changed eps or BatchNorm fold shows at once)."""
    for dtype, tol in ((torch.float32, 2e-6), (torch.float64, 1e-12)):
        conv = EdgeConv(8, 12, k=5)
        _randomise_batchnorm(conv)
        conv = conv.to(dtype)
        ref = copy.deepcopy(conv)
        conv.train(train)
        ref.train(train)
        x = torch.randn(2, 8, 25, generator=_gen(), dtype=dtype)
        idx = feature_knn(x, 5)
        with torch.no_grad():
            fast, slow = conv(x, idx), edge_conv_naive(x, idx, ref.conv, ref.bn, 0.2)
        assert (fast - slow).abs().max() <= tol, (dtype, (fast - slow).abs().max())


@pytest.mark.parametrize("dilation", [1, 3])
def test_feature_knn_equals_an_independent_brute_force_graph(dilation: int) -> None:
    """Both paths of every test above share feature_knn; check it against argsort of the
    explicit pairwise distances."""
    x = torch.randn(3, 6, 40, generator=_gen(), dtype=torch.float64)
    got = feature_knn(x, 5, dilation=dilation)
    pts = x.transpose(1, 2)  # (B, K, C)
    dist = ((pts[:, :, None, :] - pts[:, None, :, :]) ** 2).sum(-1)
    expected = dist.argsort(dim=-1, stable=True)[..., : 5 * dilation : dilation]
    assert torch.equal(got, expected)
    assert torch.equal(got[..., 0], torch.arange(40).expand(3, 40))  # itself first


def test_float32_eval_fast_path_is_close_on_small_patches() -> None:
    # float32, default widths of the QST's first layer: agrees to float32 rounding
    net, ref = _pair("full")
    net, ref = net.float().eval(), ref.float().eval()
    pts = torch.randn(2, 16, 3, generator=_gen())
    with torch.inference_mode():
        fast, slow = net(pts), ref(pts)
    assert (fast["normal"] - slow["normal"]).abs().max() <= 1e-4


@pytest.mark.parametrize("train", [False, True])
def test_qst_subsample(train: bool) -> None:
    qst = QuaternionSpatialTransformer(k=4, edge_widths=[8, 16], point_width=32, fc_widths=[16],
                                       num_points=10).train(train)
    pts = torch.randn(3, 50, 3, generator=_gen())
    canonical, rot = qst(pts)
    assert canonical.shape == (3, 50, 3) and rot.shape == (3, 3, 3)
    seen = qst._subsample(pts, qst.num_points)
    assert seen.shape == (3, 10, 3)
    if not train:  # deterministic in eval
        assert torch.equal(seen, qst._subsample(pts, qst.num_points))
    # fewer points than the subsample size: all of them
    assert qst._subsample(pts[:, :6], qst.num_points).shape == (3, 6, 3)
    with pytest.raises(ValueError, match="num_points"):
        QuaternionSpatialTransformer(num_points=0)


def test_neighbour_sums_and_extreme_equal_a_per_edge_loop() -> None:
    """S, T and the signed arg max of the training path against explicit per-edge loops."""
    from normalstitch.models.ops import neighbour_sums_and_extreme

    gen = _gen(3)
    batch, points, kk, channels = 2, 9, 4, 5
    p = torch.randn(batch, points, channels, generator=gen, dtype=torch.float64)
    q = torch.randn(batch, points, channels, generator=gen, dtype=torch.float64)
    idx = torch.randint(0, points, (batch, points, kk), generator=gen)
    sign = torch.tensor([1.0, -1.0, 1.0, -1.0, -1.0], dtype=torch.float64)
    s_sum, t_sum, point = neighbour_sums_and_extreme(p, q, idx, sign)
    s_ref, t_ref = torch.zeros_like(p), torch.zeros_like(q)
    point_ref = torch.zeros_like(point)
    for b in range(batch):
        for i in range(points):
            for c in range(channels):
                best = None
                for slot in range(kk):
                    j = int(idx[b, i, slot])
                    s_ref[b, i, c] += p[b, j, c]
                    t_ref[b, j, c] += q[b, i, c]
                    value = float(sign[c] * p[b, j, c])
                    if best is None or value > best:  # ties keep the first slot
                        best, point_ref[b, i, c] = value, j
    torch.testing.assert_close(s_sum, s_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(t_sum, t_ref, rtol=0, atol=1e-12)
    assert torch.equal(point, point_ref)


def test_max_values_has_amax_gradients_without_ties() -> None:
    from normalstitch.models.ops import max_values

    x = torch.randn(3, 7, 4, 6, generator=_gen(4), dtype=torch.float64, requires_grad=True)
    weight = torch.randn(3, 7, 6, generator=_gen(5), dtype=torch.float64)
    (grad_fast,) = torch.autograd.grad((max_values(x, 2) * weight).sum(), x)
    (grad_ref,) = torch.autograd.grad((x.amax(2) * weight).sum(), x)
    torch.testing.assert_close(max_values(x, 2), x.amax(2), rtol=0, atol=0)
    torch.testing.assert_close(grad_fast, grad_ref, rtol=0, atol=0)


def test_take_rows_equals_advanced_indexing_with_its_gradients() -> None:
    """``take_rows`` (one flat ``index_select``, the cloud fit head's gathers) is
    ``table[idx]`` for index tensors of 1-3 dimensions, tables of 1-2 dimensions and a
    column-slice view of a table, and has the same gradient (repeated rows accumulate)."""
    from normalstitch.models.ops import take_rows

    gen = _gen(5)
    base = torch.randn(50, 12, dtype=torch.float64, generator=gen)
    tables = [base, base[:, 4:8], base[:, 0]]  # whole, a column view, one column
    for table in tables:
        for shape in [(7,), (6, 5), (2, 3, 4)]:
            idx = torch.randint(0, 50, shape, generator=gen)
            assert torch.equal(take_rows(table, idx), table[idx])
    leaf = base.clone().requires_grad_(True)
    idx = torch.tensor([[3, 3, 7], [0, 3, 49]])
    weight = torch.randn(2, 3, 4, dtype=torch.float64, generator=gen)
    (take_rows(leaf[:, 2:6], idx) * weight).sum().backward()
    reference = base.clone().requires_grad_(True)
    (reference[:, 2:6][idx] * weight).sum().backward()
    assert torch.equal(leaf.grad, reference.grad) and leaf.grad[3].abs().sum() > 0
