"""BatchNorm re-estimation: the exact average of the batches' statistics, nothing else
changed, dropout off unless asked, skipped layers and modes left as they were."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from normalstitch.models.batchnorm import batchnorm_layers, recalibrate_batchnorm
from normalstitch.models.patch_net import PatchNet


class _Branch(nn.Module):
    """Linear-BN-ReLU-Dropout-Linear-BN: the shape of an expert branch."""

    def __init__(self) -> None:
        super().__init__()
        self.first = nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8), nn.ReLU(), nn.Dropout(0.5))
        self.second = nn.Linear(8, 6)
        self.bn = nn.BatchNorm1d(6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bn(self.second(self.first(x)))


class _Net(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.body = _Branch()
        self.fit_head = nn.Sequential(nn.Linear(6, 3), nn.BatchNorm1d(3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fit_head(self.body(x))


def _batches(n: int = 5, size: int = 16, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(size, 4, generator=g) * 3 + 1 for _ in range(n)]


def test_statistics_are_the_plain_average_over_batches_with_dropout_off():
    torch.manual_seed(0)
    net = _Net()
    batches = _batches()
    # naive reference: each layer's batch statistics, layer by layer, in eval mode except
    # that every BatchNorm normalises with its batch (what the following layers see)
    ref = copy.deepcopy(net).eval()
    means, vars_ = {1: [], 2: []}, {1: [], 2: []}
    with torch.no_grad():
        for x in batches:
            pre1 = ref.body.first[0](x)
            means[1].append(pre1.mean(0))
            vars_[1].append(pre1.var(0, unbiased=True))
            h = (pre1 - pre1.mean(0)) / torch.sqrt(pre1.var(0, unbiased=False) + 1e-5)
            h = torch.relu(h * ref.body.first[1].weight + ref.body.first[1].bias)
            pre2 = ref.body.second(h)  # dropout off: the identity
            means[2].append(pre2.mean(0))
            vars_[2].append(pre2.var(0, unbiased=True))
    head_before = {k: v.clone() for k, v in net.fit_head[1].state_dict().items()}
    params_before = {k: v.clone() for k, v in net.named_parameters()}
    net.train()
    seen = recalibrate_batchnorm(net, batches)
    assert seen == 5 * 16
    for layer, key in ((net.body.first[1], 1), (net.body.bn, 2)):
        torch.testing.assert_close(layer.running_mean, torch.stack(means[key]).mean(0))
        torch.testing.assert_close(layer.running_var, torch.stack(vars_[key]).mean(0))
        assert layer.momentum == 0.1  # restored
    # the skipped head, the parameters and the modes are untouched
    for k, v in net.fit_head[1].state_dict().items():
        assert torch.equal(v, head_before[k])
    for k, v in net.named_parameters():
        assert torch.equal(v, params_before[k])
    assert all(m.training for m in net.modules())


def test_dropout_on_widens_the_statistics_after_it():
    torch.manual_seed(0)
    net = _Net()
    batches = _batches(n=20, size=64)
    off, on = copy.deepcopy(net), copy.deepcopy(net)
    recalibrate_batchnorm(off, batches)
    torch.manual_seed(1)
    recalibrate_batchnorm(on, batches, dropout=True)
    # the layer before the dropout is the same; the one after it sees a wider spread
    torch.testing.assert_close(on.body.first[1].running_var, off.body.first[1].running_var)
    assert (on.body.bn.running_var > off.body.bn.running_var).float().mean() > 0.8


def test_empty_batches_raise_before_anything_is_reset():
    net = _Net().eval()
    before = copy.deepcopy(net.state_dict())
    with pytest.raises(ValueError, match="no batches"):
        recalibrate_batchnorm(net, iter([]))
    for k, v in net.state_dict().items():
        assert torch.equal(v, before[k])
    with pytest.raises(ValueError, match="no BatchNorm"):
        recalibrate_batchnorm(nn.Linear(4, 4), _batches())


def test_modes_and_momenta_are_restored_when_a_forward_fails():
    net = _Net().eval()
    bad = [torch.randn(8, 4), torch.randn(8, 5)]  # the second batch has the wrong width
    with pytest.raises(RuntimeError):
        recalibrate_batchnorm(net, bad)
    assert not any(m.training for m in net.modules())
    assert all(m.momentum == 0.1 for m in batchnorm_layers(net, skip=()).values())


def test_a_frozen_backbone_is_recalibrated_and_its_fit_head_kept():
    """``update_bn``'s ``model.train()`` keeps a frozen backbone in eval mode (PatchNet.train)
    and would change nothing; here the backbone's statistics move, the head's do not."""
    torch.manual_seed(0)
    net = PatchNet(variant="full", k=12, edge_channels=16, qst_point_width=32, qst_fc_widths=[32, 16],
                   head_widths=[16, 8], num_heads=2, fit_head="jet", fit_k=12,
                   freeze_backbone=True).eval()
    layers = batchnorm_layers(net)
    assert layers and not any(name.startswith("fit_head") for name in layers)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    g = torch.Generator().manual_seed(0)
    patches = [torch.randn(4, 32, 3, generator=g) * 0.3 for _ in range(3)]
    recalibrate_batchnorm(net, patches, fit_head=False)
    after = net.state_dict()
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert moved and all(".running_" in k or "num_batches_tracked" in k for k in moved)
    assert not any(k.startswith("fit_head.") for k in moved)
    assert {k.rsplit(".", 1)[0] for k in moved} == set(layers)
    # eval-mode outputs are deterministic and finite with the new statistics
    out = net(patches[0], fit_head=False)["normal"]
    assert torch.isfinite(out).all()


def test_export_recalibrates_the_network_statistics_and_records_it(tiny_ckpt, tmp_path, monkeypatch):
    from normalstitch.export import main as export_main
    from normalstitch.inference import load_model

    monkeypatch.setenv("NORMALSTITCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "recal.ckpt"
    export_main([str(tiny_ckpt), str(out), "--recalibrate-bn", "96", "--recipe", "none",
                 "--recipe-override", "scale=tiny"])
    before = torch.load(tiny_ckpt, weights_only=True)["state_dict"]
    raw = torch.load(out, weights_only=True)
    after = raw["state_dict"]
    moved = {k for k in after if not torch.equal(after[k], before[k])}
    assert moved and all(".running_" in k or "num_batches_tracked" in k for k in moved)
    assert {k.rsplit(".", 1)[0] for k in moved} == {
        f"net.{name}" for name in batchnorm_layers(load_model(tiny_ckpt).net)}
    info = raw["normalstitch_export"]["batchnorm_recalibration"]
    assert info["patches_seen"] == 96 and info["dropout"] is False and info["recipe"] is None
    assert info["overrides"] == ["scale=tiny"]
    model = load_model(out)
    normals, _ = model.predict_patches(torch.randn(3, 16, 3) * 0.3)
    assert torch.isfinite(normals).all()
    # a recipe whose patches are not the network's K is refused before any data is drawn
    with pytest.raises(SystemExit, match="256-point patches; the network's are 16"):
        export_main([str(tiny_ckpt), str(tmp_path / "bad.ckpt"), "--recalibrate-bn", "96"])
    assert not (tmp_path / "bad.ckpt").exists()
    with pytest.raises(SystemExit, match="at least one batch"):
        export_main([str(tiny_ckpt), str(tmp_path / "bad.ckpt"), "--recalibrate-bn", "1"])
