"""The fit head: the untrained head is the guided jet refinement inside the patch, degenerate
neighbourhoods keep the network's normal, a frozen backbone stays frozen, and a tiny
train + stitch runs with it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from normalstitch.models.fit_head import FitHead
from normalstitch.models.patch_net import PatchNet
from normalstitch.stitching.refine import guided_fit
from tests.conftest import unit_sphere_points


def _sphere_patch(k_points: int = 128, seed: int = 0, noise: float = 0.0):
    """(1, K, 3) points of a sphere cap, their true normals, and noisy unit guides."""
    pts = unit_sphere_points(4000, seed)
    cap = pts[np.argsort(-pts[:, 2])[:k_points]]
    rng = np.random.default_rng(seed)
    guide = cap + rng.normal(0, 0.15, cap.shape)
    guide /= np.linalg.norm(guide, axis=1, keepdims=True)
    cap = cap + rng.normal(0, noise, cap.shape)
    return (torch.tensor(cap[None], dtype=torch.float32), cap,
            torch.tensor(guide[None], dtype=torch.float32))


@pytest.mark.parametrize("mode,order", [("jet", 2), ("plane", 1)])
def test_the_untrained_head_is_the_guided_refinement_inside_the_patch(mode, order):
    points, cap, guide = _sphere_patch()
    head = FitHead(feat_dim=8, mode=mode, k=16, tau=0.05)
    feat = torch.randn(1, points.shape[1], 8)
    out = head(points, feat, guide)
    # the reference: refine's guided fit with the patch's 16 nearest points as neighbours
    d = ((cap[:, None, :] - cap[None, :, :]) ** 2).sum(-1)
    nbr = np.argsort(d, axis=1, kind="stable")[:, :16]
    ref, _ = guided_fit(cap, cap[nbr], guide[0].numpy(), guide[0].numpy()[nbr], 0.05, order)
    got = out["candidate"][0].detach().numpy()
    assert not out["fallback"].any()
    np.testing.assert_allclose(got, ref, atol=2e-4)
    # and the fit is much better than the noisy guide on this clean sphere
    err = np.degrees(np.arccos(np.clip((got * cap).sum(1), -1, 1))).mean()
    guide_err = np.degrees(np.arccos(np.clip((guide[0].numpy() * cap).sum(1), -1, 1))).mean()
    assert err < guide_err / 3


def test_the_gate_starts_as_the_jet_gate_clean_surfaces_fit_noisy_ones_keep_the_network():
    head = FitHead(feat_dim=8, mode="jet", k=16)
    gates = []
    for noise in (0.0, 0.03):
        points, _, guide = _sphere_patch(256, noise=noise)
        out = head(points, torch.randn(1, 256, 8), guide)
        gates.append(float(out["gate"].mean()))
        blend = torch.nn.functional.normalize(
            out["gate"][..., None] * out["candidate"] + (1 - out["gate"][..., None]) * guide, dim=-1)
        torch.testing.assert_close(out["normal"], blend)
    assert gates[0] > 0.99 and gates[1] < 0.1
    ungated = FitHead(feat_dim=8, mode="jet", k=16, gate_threshold=None)
    out = ungated(points, torch.randn(1, 256, 8), guide)
    assert "gate" not in out and torch.equal(out["normal"], out["candidate"])


def test_degenerate_neighbourhoods_keep_the_guide_and_stay_finite_with_finite_gradients():
    head = FitHead(feat_dim=4, mode="jet", k=10)
    with torch.no_grad():  # a trained head: non-zero corrections
        for p in head.parameters():
            p.normal_(0, 0.5)
    line = torch.zeros(2, 20, 3)
    line[0, :, 0] = torch.linspace(0, 1, 20)          # collinear
    line[1] = 0.3                                      # all one position
    guide = torch.nn.functional.normalize(torch.randn(2, 20, 3), dim=-1)
    feat = torch.randn(2, 20, 4, requires_grad=True)
    out = head(line, feat, guide)
    assert out["fallback"].all()
    assert torch.equal(out["candidate"], guide)
    torch.testing.assert_close(out["normal"], guide)
    out["normal"].sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in head.parameters() if p.grad is not None)
    assert torch.isfinite(feat.grad).all()


def test_heavy_learned_corrections_cannot_underflow_the_weights():
    points, _, guide = _sphere_patch(64)
    head = FitHead(feat_dim=4, mode="jet", k=16)
    feat = torch.randn(1, 64, 4)
    untrained = head(points, feat, guide)["candidate"]
    with torch.no_grad():  # a correction of -500 on every edge: exp() of it is 0 in float32
        for p in head.parameters():
            p.zero_()
        head.point_i.bias.fill_(10.0)
        head.correction.weight.fill_(-5.0)
    out = head(points, feat, guide)
    assert not out["fallback"].any()
    torch.testing.assert_close(out["candidate"], untrained)



def test_patches_in_chunks_give_the_same_values_and_gradients(monkeypatch):
    """The head runs a big batch of patches in chunks of a bounded number of edges (memory
    that stays in the allocator's pools): the same outputs and gradients as one pass."""
    import normalstitch.models.fit_head as fit_head_module

    torch.manual_seed(3)
    head = FitHead(feat_dim=4, mode="jet", k=12, iterations=2)
    with torch.no_grad():  # a trained head: non-zero corrections and gate features
        for p in head.parameters():
            p.normal_(0, 0.3)
    caps = [_sphere_patch(64, seed=s, noise=0.005) for s in range(5)]
    points = torch.cat([c[0] for c in caps])
    guide = torch.cat([c[2] for c in caps])
    feat = torch.randn(5, 64, 4)

    def run():
        x = feat.clone().requires_grad_(True)
        head.zero_grad()
        out = head(points, x, guide)
        (out["normal"] * torch.linspace(-1, 1, 3)).sum().backward()
        return out, x.grad, head.correction.weight.grad.clone()

    whole, whole_grad, whole_wgrad = run()
    monkeypatch.setattr(fit_head_module, "_EDGES_PER_CHUNK", 2 * 64 * 12)  # chunks of 2 patches
    chunked, chunked_grad, chunked_wgrad = run()
    assert set(chunked) == set(whole)
    for key in whole:
        torch.testing.assert_close(chunked[key], whole[key], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(chunked_grad, whole_grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(chunked_wgrad, whole_wgrad, rtol=1e-4, atol=1e-5)

def _tiny_net(**kw):
    return PatchNet(**{"k": 6, "dilations": [1, 1, 2, 2], "edge_channels": 8, "head_widths": [8, 8],
                       "qst_edge_widths": [8, 8], "qst_point_width": 16, "qst_fc_widths": [16, 8],
                       "num_heads": 2, **kw})


def test_a_frozen_backbone_stays_in_eval_mode_and_only_the_head_trains():
    torch.manual_seed(0)
    net = _tiny_net(fit_head="jet", fit_k=12, freeze_backbone=True)
    net.train()
    assert net.fit_head.training
    assert not any(m.training for name, m in net.named_modules()
                   if name and not name.startswith("fit_head"))
    trainable = {n for n, p in net.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("fit_head.") for n in trainable)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    opt = torch.optim.SGD([p for p in net.parameters() if p.requires_grad], lr=0.1)
    points = torch.randn(4, 32, 3)
    for _ in range(2):
        out = net(points)
        loss = (1 - (out["normal"] * torch.tensor([0.0, 0.0, 1.0])).sum(-1).abs()).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = net.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    # BatchNorm running statistics included: nothing outside the head moved
    assert changed and all(k.startswith("fit_head.") for k in changed)
    assert set(out) >= {"net_normal", "fit_normal", "fit_residual", "fit_fallback"}
    assert torch.equal(out["normal"], out["fit_normal"])


def test_fit_head_options_are_checked():
    with pytest.raises(ValueError, match="fit_head must be one of"):
        _tiny_net(fit_head="quadric")
    with pytest.raises(ValueError, match="freeze_backbone"):
        _tiny_net(freeze_backbone=True)
    with pytest.raises(ValueError, match="fit_k must be >= 10"):
        FitHead(8, k=8)


def test_init_from_a_network_without_a_head_starts_the_head_fresh(compose_cfg, tiny_ckpt):
    import hydra

    from normalstitch.inference import CheckpointError
    from normalstitch.train import init_weights

    model = hydra.utils.instantiate(compose_cfg("model.net.fit_head=jet", "model.net.fit_k=12").model)
    init_weights(model, tiny_ckpt)
    saved = torch.load(tiny_ckpt, map_location="cpu", weights_only=True)["state_dict"]
    for key, value in model.state_dict().items():
        if key.startswith("net.fit_head."):
            continue
        assert torch.equal(value, saved[key]), key
    # the other way round (a head's checkpoint into a model without one) is still refused
    with pytest.raises(CheckpointError, match="do not fit"):
        init_weights(hydra.utils.instantiate(compose_cfg("model.net.edge_channels=24").model), tiny_ckpt)


def test_tiny_train_and_stitch_with_the_fit_head(compose_cfg):
    from normalstitch.inference import estimate_normals
    from normalstitch.train import train

    cfg = compose_cfg("model.net.fit_head=jet", "model.net.fit_k=12")
    metrics = train(cfg)
    assert math.isfinite(metrics["val/rmse_avg"])
    ckpt = f"{cfg.paths.output_dir}/checkpoints/last.ckpt"
    pts = unit_sphere_points(600)
    normals = estimate_normals(pts, checkpoint=ckpt)
    assert normals.shape == (600, 3) and np.isfinite(normals).all()


def test_the_head_can_be_switched_off_at_inference_for_the_ablation():
    """``fit_head=False`` (predict/evaluate ``fit_head=false``) stitches the same weights'
    network normals: the ``fit_head=none`` row without a second checkpoint."""
    torch.manual_seed(0)
    net = _tiny_net(fit_head="jet", fit_k=12).eval()
    points = torch.randn(2, 32, 3)
    with torch.no_grad():
        on, off = net(points), net(points, fit_head=False)
    assert "fit_normal" in on and "fit_normal" not in off
    torch.testing.assert_close(off["normal"], on["net_normal"])


def test_the_flops_benchmark_measures_the_head_as_a_difference(tmp_path):
    from tests.conftest import load_script, train_tiny

    train_tiny(tmp_path, "model.net.fit_head=jet", "model.net.fit_k=12")
    bench = load_script("benchmarks/network_flops.py")
    rows = bench.measure(str(tmp_path / "checkpoints" / "last.ckpt"), batch=2, repeats=1)
    on, off = rows
    assert on["fit_head"] is True and off["fit_head"] is False
    # the head adds matrix products (its edge MLP and the 6x6 normal equations)
    assert on["mflops_per_patch_point"] > off["mflops_per_patch_point"] > 0
    assert on["mflops_per_cloud_point"] == pytest.approx(on["mflops_per_patch_point"] * on["overlap"])


def test_the_head_reuses_the_backbones_coordinate_graph(monkeypatch):
    """Inside PatchNet the head takes its neighbours from the first EdgeConv layer's
    coordinate graph (computed once, on the rotated patch: the same nearest points) instead
    of a kNN of its own, with the same result as its own kNN gives; a backbone graph too
    small or dilated is not reused."""
    import normalstitch.models.fit_head as fit_head_module

    torch.manual_seed(0)
    net = _tiny_net(k=8, fit_head="plane", fit_k=6).eval()
    points = torch.tensor(unit_sphere_points(300)[None, :64] * 0.7, dtype=torch.float32)
    with torch.no_grad():
        shared = net(points)
        out, feat, graph = net._network(points, None)
        own = net.fit_head(points, feat, out["normal"])  # its own kNN
    assert graph is not None and graph.shape[-1] == 8
    cos = (shared["fit_normal"] * own["normal"]).sum(-1).abs().clamp(max=1.0)
    assert torch.rad2deg(torch.acos(cos)).max() < 0.05

    def no_knn(*args, **kwargs):
        raise AssertionError("the head computed a kNN of its own")

    monkeypatch.setattr(fit_head_module, "feature_knn_rows", no_knn)
    with torch.no_grad():
        net(points)  # reuses the graph
        wide = _tiny_net(k=4, fit_head="plane", fit_k=6).eval()  # the backbone's graph has too few neighbours
        with pytest.raises(AssertionError, match="kNN of its own"):
            wide(points)
