"""Tests of NormalStitchModule and conf/model (normalstitch.models.module)."""

from __future__ import annotations

import math
from pathlib import Path

import hydra
import lightning as L
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader, Dataset

from normalstitch.models.module import NormalStitchModule
from normalstitch.models.patch_net import PatchNet
from tests.conftest import CONF_DIR

#: overrides (relative to the model group) that make the network tiny
TINY_NET = [
    "net.k=6",
    "net.edge_channels=8",
    "net.head_widths=[8,4]",
    "net.qst_edge_widths=[8,16]",
    "net.qst_point_width=32",
    "net.qst_fc_widths=[16,8]",
    "net.num_heads=2",
]


def compose_model(*overrides: str) -> DictConfig:
    """``conf/model/patch_net.yaml`` composed with ``overrides`` (as ``model.*`` would be).

    The model group refers to ``data`` and ``trainer`` keys by interpolation, so the result
    is hung under a root that provides them, as in ``conf/train.yaml``.
    """
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR / "model"), version_base="1.3"):
            cfg = compose("patch_net", overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()
    root = OmegaConf.create(
        {"data": {"patch_size": 32, "overlap": 12.0, "patch_mode": "euclidean"},
         "trainer": {"max_epochs": 4},
         "stitch": OmegaConf.load(CONF_DIR / "stitch" / "default.yaml")}
    )
    root.model = cfg
    return root.model


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _rotation(gen: torch.Generator) -> torch.Tensor:
    q = F.normalize(torch.randn(4, generator=gen), dim=0)
    w, x, y, z = q
    return torch.stack([
        torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def plane_and_sphere_patches(num: int, k: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Half planes, half sphere caps, randomly rotated, centred and scaled to the unit ball.

    Returns:
        (num, k, 3) points and (num, k, 3) unit normals.
    """
    gen = _gen(seed)
    pts, nrm = [], []
    for i in range(num):
        uv = torch.rand(k, 2, generator=gen) * 2 - 1
        if i % 2 == 0:
            p = torch.cat([uv, torch.zeros(k, 1)], dim=1)
            n = torch.tensor([0.0, 0.0, 1.0]).expand(k, 3)
        else:
            radius = 1.0 + i / num
            p = torch.cat([uv, torch.full((k, 1), radius)], dim=1)
            p = radius * F.normalize(p, dim=1)
            n = F.normalize(p, dim=1)
        rot = _rotation(gen)
        p, n = p @ rot, n @ rot
        p = p - p[0]
        p = p / p.norm(dim=1).max()
        pts.append(p)
        nrm.append(n)
    return torch.stack(pts), torch.stack(nrm)


class PatchDataset(Dataset):
    """Training (or, with ``val=True``, validation) batches of the documented layout."""

    def __init__(self, points: torch.Tensor, normals: torch.Tensor, val: bool = False):
        self.points, self.normals, self.val = points, normals, val

    def __len__(self) -> int:
        return self.points.shape[0]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        item = {"points": self.points[i], "normals": self.normals[i]}
        if self.val:
            k = self.points.shape[1]
            item["patch_idx"] = torch.arange(i * k, (i + 1) * k)
            item["shape_id"] = torch.tensor(i % 2)
        return item


def _angle_deg(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    cos = (F.normalize(pred, dim=-1) * gt).sum(-1).abs().clamp(max=1.0)
    return torch.rad2deg(torch.arccos(cos))


def _trainer(tmp_path: Path, **kwargs) -> L.Trainer:
    opts = dict(
        accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, default_root_dir=str(tmp_path),
        num_sanity_val_steps=0,
    )
    opts.update(kwargs)
    return L.Trainer(**opts)


# --------------------------------------------------------------------------- configs


@pytest.mark.parametrize(
    ("variant", "experts", "attention"),
    [("basic", 1, False), ("multi_branch", 3, False), ("full", 3, True)],
)
def test_each_variant_instantiates_from_config(variant: str, experts: int, attention: bool) -> None:
    cfg = compose_model(f"net.variant={variant}", *TINY_NET)
    model = hydra.utils.instantiate(cfg)
    assert isinstance(model, NormalStitchModule) and isinstance(model.net, PatchNet)
    assert model.net.num_experts == experts
    assert (model.net.attention is not None) == attention
    assert model.net.qst is not None
    # hyper-parameters are plain containers with the interpolations resolved
    assert isinstance(model.hparams.net, dict) and not isinstance(model.hparams.net, DictConfig)
    stitch = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "stitch" / "default.yaml"))
    assert model.hparams.inference == {"patch_size": 32, "overlap": 12.0,
                                       "sigma": stitch["sigma"], "strategy": stitch["strategy"],
                                       "refine": stitch["refine"], "qst_points": None,
                                       "precision": "32", "patch_mode": "euclidean",
                                       "fit_head": True}
    assert isinstance(model.hparams.inference["refine"], dict)


def test_default_config_is_the_full_variant() -> None:
    cfg = compose_model()
    assert cfg.net.variant == "full"
    assert cfg._recursive_ is False
    net = hydra.utils.instantiate(cfg.net)
    assert net.num_experts == 3 and net.attention is not None


def test_explicit_net_keys_override_the_variant() -> None:
    cfg = compose_model("net.use_attention=false", "net.num_experts=4", "net.use_qst=false",
                        *TINY_NET)
    net = hydra.utils.instantiate(cfg).net
    assert net.attention is None and net.num_experts == 4 and net.qst is None
    with pytest.raises(Exception, match="attenton"):  # struct mode rejects typos
        compose_model("net.use_attenton=false")


@pytest.mark.parametrize(
    ("overrides", "optim", "sched"),
    [
        ([], torch.optim.Adam, torch.optim.lr_scheduler.StepLR),
        (["optimizer=sgd", "scheduler=cosine"], torch.optim.SGD,
         torch.optim.lr_scheduler.CosineAnnealingLR),
        (["scheduler=none"], torch.optim.Adam, None),
        (["~scheduler"], torch.optim.Adam, None),
    ],
)
def test_configure_optimizers(overrides: list[str], optim: type, sched: type | None) -> None:
    model = hydra.utils.instantiate(compose_model(*overrides, *TINY_NET))
    conf = model.configure_optimizers()
    if sched is None:
        assert isinstance(conf, optim)
        return
    assert isinstance(conf["optimizer"], optim)
    scheduler = conf["lr_scheduler"]["scheduler"]
    assert isinstance(scheduler, sched)
    assert conf["lr_scheduler"]["interval"] == "epoch"
    if sched is torch.optim.lr_scheduler.StepLR:
        assert scheduler.step_size == 50 and scheduler.gamma == 0.5
    else:
        assert scheduler.T_max == 4  # ${trainer.max_epochs}
    if optim is torch.optim.SGD:
        group = conf["optimizer"].param_groups[0]
        assert group["momentum"] == 0.9 and group["weight_decay"] == 1e-4
    n_params = sum(p.numel() for g in conf["optimizer"].param_groups for p in g["params"])
    assert n_params == sum(p.numel() for p in model.parameters())


def test_bad_scheduler_interval_is_rejected() -> None:
    cfg = OmegaConf.to_container(compose_model(*TINY_NET), resolve=True)
    args = {key: cfg[key] for key in ("net", "loss", "optimizer", "scheduler")}
    with pytest.raises(ValueError, match="scheduler_interval.*'batch'"):
        NormalStitchModule(**args, scheduler_interval="batch")


def test_variant_override_through_the_training_config(compose_cfg) -> None:
    cfg = compose_cfg("model.net.variant=multi_branch")
    assert cfg.model.net.variant == "multi_branch"
    model = hydra.utils.instantiate(cfg.model)
    assert isinstance(model, NormalStitchModule) and model.net.attention is None
    assert model.hparams.inference["patch_size"] == cfg.data.patch_size  # interpolated


# --------------------------------------------------------------------------- steps


class _Capture(L.Callback):
    def __init__(self) -> None:
        self.outputs: list[dict] = []

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx,
                                dataloader_idx=0) -> None:
        self.outputs.append(outputs)


def test_training_and_validation_steps_follow_the_contract(tmp_path: Path) -> None:
    model = hydra.utils.instantiate(compose_model(*TINY_NET))
    pts, nrm = plane_and_sphere_patches(6, 16)
    capture = _Capture()
    trainer = _trainer(tmp_path, max_epochs=1, callbacks=[capture])
    trainer.fit(
        model,
        train_dataloaders=DataLoader(PatchDataset(pts, nrm), batch_size=3),
        val_dataloaders=DataLoader(PatchDataset(pts, nrm, val=True), batch_size=4),
    )
    metrics = trainer.callback_metrics
    for key in ("train/loss", "train/rmse", "train/pgp5", "train/pgp10", "val/patch_rmse"):
        assert key in metrics and torch.isfinite(metrics[key]), key
    assert 0.0 <= float(metrics["train/pgp5"]) <= float(metrics["train/pgp10"]) <= 1.0
    assert len(capture.outputs) == 2  # 6 patches, batch 4
    out = capture.outputs[0]
    assert set(out) == {"patch_normals", "patch_weights", "patch_idx", "shape_id", "points"}
    assert out["patch_normals"].shape == (4, 16, 3) and out["patch_weights"].shape == (4, 16)
    assert out["patch_idx"].dtype == torch.int64 and out["shape_id"].shape == (4,)
    torch.testing.assert_close(out["points"], pts[:4])
    # val/patch_rmse is the pooled unoriented RMSE of the eval-mode patch predictions
    model.eval()
    with torch.no_grad():
        errs = _angle_deg(model(pts)["normal"], nrm)
    assert math.isclose(float(metrics["val/patch_rmse"]), float(errs.square().mean().sqrt()),
                        rel_tol=1e-4)


def test_steps_reject_incomplete_batches() -> None:
    model = hydra.utils.instantiate(compose_model(*TINY_NET))
    pts, nrm = plane_and_sphere_patches(2, 8)
    with pytest.raises(ValueError, match="patch_idx"):
        model.validation_step({"points": pts, "normals": nrm}, 0)
    with pytest.raises(ValueError, match=r"\(2, 7, 3\)"):
        model.training_step({"points": pts, "normals": nrm[:, :7]}, 0)


def test_predict_patches_is_eval_mode_and_restores_training() -> None:
    model = hydra.utils.instantiate(compose_model(*TINY_NET)).train()
    pts, _ = plane_and_sphere_patches(3, 12)
    normals, weights = model.predict_patches(pts)
    assert model.training  # restored
    assert normals.shape == (3, 12, 3) and weights.shape == (3, 12)
    assert not normals.requires_grad
    torch.testing.assert_close(normals.norm(dim=-1), torch.ones(3, 12))
    model.eval()
    with torch.no_grad():
        ref = model(pts)
    assert torch.equal(normals, ref["normal"]) and torch.equal(weights, ref["weight"])
    # dropout is off: two calls agree exactly
    again, _ = model.train().predict_patches(pts)
    assert torch.equal(normals, again)


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path: Path) -> None:
    model = hydra.utils.instantiate(compose_model("net.variant=full", "optimizer=sgd", *TINY_NET))
    pts, nrm = plane_and_sphere_patches(4, 16)
    trainer = _trainer(tmp_path, max_steps=2, limit_val_batches=0)
    trainer.fit(model, train_dataloaders=DataLoader(PatchDataset(pts, nrm), batch_size=2))
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)
    loaded = NormalStitchModule.load_from_checkpoint(path, map_location="cpu")
    assert loaded.hparams.net == model.hparams.net
    assert loaded.hparams.inference["patch_size"] == 32
    model.eval()
    loaded.eval()
    with torch.no_grad():
        a, b = model(pts), loaded(pts)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    # the checkpoint's hyper-parameters are plain Python (no OmegaConf objects)
    raw = torch.load(path, map_location="cpu", weights_only=False)
    assert type(raw["hyper_parameters"]["net"]) is dict


# --------------------------------------------------------------------------- learning


@pytest.fixture
def single_thread():
    """One intra-op thread: these ops are tiny, and on a busy 2-core machine two spinning
    OpenMP threads made this test 30x slower (90 s instead of 3 s)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("variant", ["basic", "full"])
@pytest.mark.usefixtures("single_thread")
def test_tiny_model_overfits_planes_and_spheres(variant: str) -> None:
    torch.manual_seed(0)
    cfg = compose_model(f"net.variant={variant}", "net.dropout=0.0", "optimizer.lr=0.01",
                        "scheduler=none", *TINY_NET)
    model = hydra.utils.instantiate(cfg)
    pts, nrm = plane_and_sphere_patches(8, 32)
    opt = model.configure_optimizers()
    model.eval()
    with torch.no_grad():
        start = _angle_deg(model(pts)["normal"], nrm).mean()
    model.train()
    for _ in range(150):
        opt.zero_grad()
        loss = model.criterion(model.net(pts), nrm, pts)
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        end = _angle_deg(model(pts)["normal"], nrm).mean()
    assert start > 30.0
    assert end < 15.0, (float(start), float(end))
