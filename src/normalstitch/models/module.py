"""The LightningModule: builds the network, loss and optimiser from plain config dicts.

The module's Hydra config sets ``_recursive_: false``, so ``net``, ``loss``, ``optimizer``
and ``scheduler`` arrive as configs and are instantiated here. They are stored as plain
containers by ``save_hyperparameters``, which makes every checkpoint self-describing:
``NormalStitchModule.load_from_checkpoint(path)`` rebuilds the model without Hydra.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor, nn
from torchmetrics import MetricCollection
from typing_extensions import override

from normalstitch.metrics import PGP, UnorientedRMSE
from normalstitch.models.cloud_fit import build_cloud_fit, check_network_width
from normalstitch.models.loss import PatchNormalLoss
from normalstitch.models.patch_net import PatchNet
from normalstitch.models.wide_head import build_wide_head

__all__ = ["NormalStitchModule"]

SCHEDULER_INTERVALS = ("epoch", "step")


def _plain(cfg: Any) -> Any:
    """DictConfig -> dict (resolved), so hyper-parameters pickle without OmegaConf."""
    if isinstance(cfg, (DictConfig, ListConfig)):
        return OmegaConf.to_container(cfg, resolve=True)
    if isinstance(cfg, Mapping):
        return {key: _plain(value) for key, value in cfg.items()}
    if isinstance(cfg, (list, tuple)):
        return [_plain(value) for value in cfg]
    return cfg


#: The classes a ``net`` / ``loss`` config may name: checkpoints carry these configs, so
#: ``_target_`` is looked up here instead of being imported and called (a crafted
#: checkpoint could otherwise name any callable, e.g. ``shutil.rmtree``).
BUILDABLE: dict[str, type[nn.Module]] = {
    "normalstitch.models.patch_net.PatchNet": PatchNet,
    "normalstitch.models.loss.PatchNormalLoss": PatchNormalLoss,
}


def _build(cfg: dict[str, Any], default: type[nn.Module]) -> nn.Module:
    """``default(**cfg)``, or the allow-listed class its ``_target_`` names (:data:`BUILDABLE`).

    Raises:
        ValueError: a ``_target_`` outside :data:`BUILDABLE`, or Hydra keys (``_partial_``,
            ``_args_``, ...) that would change what is called.
    """
    kwargs = dict(cfg)
    target = kwargs.pop("_target_", None)
    cls = default
    if target is not None:
        if target not in BUILDABLE:
            raise ValueError(
                f"_target_ {target!r} is not one of the classes normalstitch builds "
                f"({', '.join(sorted(BUILDABLE))})")
        cls = BUILDABLE[target]
    kwargs.pop("_recursive_", None)
    special = sorted(key for key in kwargs if key.startswith("_") and key.endswith("_"))
    if special:
        raise ValueError(f"{cls.__name__} config: unsupported keys {special}")
    return cls(**kwargs)


class NormalStitchModule(L.LightningModule):
    """Trains a :class:`PatchNet` on patches and exposes it for stitched inference.

    Args:
        net: ``PatchNet`` config (``_target_`` plus its arguments).
        loss: ``PatchNormalLoss`` config (``_target_`` optional).
        optimizer: ``_partial_: true`` optimiser config, called with ``params=``.
        scheduler: ``_partial_: true`` LR-scheduler config called with ``optimizer=``; None
            (or a null ``_target_``, ``conf/model/scheduler/none.yaml``) for a constant rate.
        inference: patch/stitching defaults saved with the checkpoint (``patch_size``,
            ``overlap``, ``sigma``, ``strategy``); read by ``normalstitch.inference``.
        scheduler_interval: step the scheduler every ``"epoch"`` or every ``"step"``.
        cloud_fit: config of a cloud fit head (:func:`~normalstitch.models.cloud_fit.build_cloud_fit`)
            run on the stitched cloud at inference; None (the training configs) for none.
            It is trained apart, on stitched clouds (``experiments/train_cloud_fit.py``), and
            attached by ``normalstitch.export --cloud-fit``: Lightning never trains it.
        wide_head: config of a wide fit head (:func:`~normalstitch.models.wide_head.
            build_wide_head`): learned weights for the refinement's wide fit at inference;
            None for none. Trained apart (``experiments/train_wide_head.py``), attached by
            ``normalstitch.export --wide-head``: Lightning never trains it.
    """

    def __init__(
        self,
        net: dict,
        loss: dict,
        optimizer: dict,
        scheduler: dict | None = None,
        inference: dict | None = None,
        scheduler_interval: str = "epoch",
        cloud_fit: dict | None = None,
        wide_head: dict | None = None,
    ) -> None:
        super().__init__()
        if scheduler_interval not in SCHEDULER_INTERVALS:
            raise ValueError(
                f"NormalStitchModule: scheduler_interval must be one of {SCHEDULER_INTERVALS}, "
                f"got {scheduler_interval!r}"
            )
        # rebinding the arguments matters: save_hyperparameters reads them from this frame
        net, loss, optimizer = _plain(net), _plain(loss or {}), _plain(optimizer)
        scheduler, inference = _plain(scheduler), _plain(inference or {})
        cloud_fit, wide_head = _plain(cloud_fit), _plain(wide_head)
        self.save_hyperparameters()
        self.net: PatchNet = _build(net, PatchNet)  # type: ignore[assignment]
        self.criterion: PatchNormalLoss = _build(loss, PatchNormalLoss)  # type: ignore[assignment]
        self.cloud_fit = build_cloud_fit(cloud_fit)
        if self.cloud_fit is not None:
            self.cloud_fit.requires_grad_(False)  # not Lightning's to train
            try:
                check_network_width(cloud_fit, self.net.feature_dim)
            except ValueError as exc:
                raise ValueError(f"NormalStitchModule: {exc}") from None
        self.wide_head = build_wide_head(wide_head)
        if self.wide_head is not None:
            self.wide_head.requires_grad_(False)  # not Lightning's to train either
        self.train_metrics = MetricCollection(
            {"rmse": UnorientedRMSE(), "pgp5": PGP(5.0), "pgp10": PGP(10.0)}, prefix="train/"
        )
        self.val_rmse = UnorientedRMSE()
        self.test_rmse = UnorientedRMSE()

    @override
    def forward(self, points: Tensor) -> dict[str, Tensor]:
        return self.net(points)

    def predict_patches(self, points: Tensor, qst_points: int | None | str = "configured",
                        fit_head: bool = True, features: bool = False
                        ) -> tuple[Tensor, Tensor] | tuple[Tensor, Tensor, Tensor]:
        """Inference on a batch of normalised patches (eval mode, no autograd).

        Args:
            points: (B, K, 3) normalised patch coordinates on the module's device.
            qst_points: the QST's point subsample (None: all K; ``"configured"``: the
                network's own setting).
            fit_head: run the network's fit head, if it has one (False: its own normals).
            features: also return the (B, K, C) per-point features (a cloud fit head's input).

        Returns:
            ``(normals, weights)``: (B, K, 3) unit normals and (B, K) expert weights; with
            ``features``, ``(normals, weights, features)``.
        """
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                # the inference driver validates the whole cloud once; a per-batch
                # finiteness check would only add a device sync per chunk
                out = self.net(points, validate=False, qst_points=qst_points, fit_head=fit_head,
                               features=features)
        finally:
            self.train(was_training)
        if features:
            return out["normal"], out["weight"], out["feature"]
        return out["normal"], out["weight"]

    def _check_batch(self, batch: Mapping[str, Tensor], keys: tuple[str, ...]) -> None:
        missing = [key for key in keys if key not in batch]
        if missing:
            raise ValueError(f"NormalStitchModule: batch lacks {missing}; it has {sorted(batch)}")
        if batch["normals"].shape != batch["points"].shape:
            raise ValueError(
                f"NormalStitchModule: normals {tuple(batch['normals'].shape)} must match points "
                f"{tuple(batch['points'].shape)}"
            )

    @override
    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> Tensor:
        self._check_batch(batch, ("points", "normals"))
        out = self.net(batch["points"])
        loss = self.criterion(out, batch["normals"], batch["points"])
        if not bool(torch.isfinite(loss)):
            # stop here: an optimiser step on a NaN loss makes every weight NaN, and the run
            # would go on to fail in validation with "scores contain NaN values"
            lrs = [group["lr"] for group in self.optimizers().optimizer.param_groups] \
                if self._trainer is not None else []
            raise FloatingPointError(
                f"training diverged: the loss is {float(loss.detach())} at epoch {self.current_epoch}, "
                f"step {self.global_step} (learning rate {lrs}); lower model.optimizer.lr or "
                "resume from an earlier checkpoint")
        size = batch["points"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=size)
        self.train_metrics.update(
            out["normal"].detach().reshape(-1, 3), batch["normals"].reshape(-1, 3)
        )
        self.log_dict(self.train_metrics, on_step=False, on_epoch=True, batch_size=size)
        return loss

    def _eval_step(self, batch: Mapping[str, Tensor], stage: str) -> dict[str, Tensor]:
        self._check_batch(batch, ("points", "normals", "patch_idx", "shape_id"))
        out = self.net(batch["points"])
        metric = self.val_rmse if stage == "val" else self.test_rmse
        metric.update(out["normal"].reshape(-1, 3), batch["normals"].reshape(-1, 3))
        self.log(f"{stage}/patch_rmse", metric, on_step=False, on_epoch=True,
                 batch_size=batch["points"].shape[0])
        return {
            "patch_normals": out["normal"],
            "patch_weights": out["weight"],
            "patch_idx": batch["patch_idx"],
            "shape_id": batch["shape_id"],
            "points": batch["points"],
        }

    @override
    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        return self._eval_step(batch, "val")

    @override
    def test_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        return self._eval_step(batch, "test")

    @override
    def configure_optimizers(self) -> Any:
        try:
            # only what trains (a frozen backbone's parameters have requires_grad off)
            trainable = [p for p in self.parameters() if p.requires_grad]
            optimizer = hydra.utils.instantiate(self.hparams.optimizer)(params=trainable)
        except (TypeError, ValueError) as exc:  # e.g. lr=fast: torch's message names no key
            raise ValueError(f"model.optimizer {dict(self.hparams.optimizer)}: {exc}") from exc
        if not self.hparams.scheduler or self.hparams.scheduler.get("_target_") is None:
            return optimizer
        try:
            scheduler = hydra.utils.instantiate(self.hparams.scheduler)(optimizer=optimizer)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"model.scheduler {dict(self.hparams.scheduler)}: {exc}") from exc
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": self.hparams.scheduler_interval},
        }

    def num_parameters(self) -> int:
        """Trainable parameters of the network."""
        return sum(p.numel() for p in self.net.parameters() if p.requires_grad)
