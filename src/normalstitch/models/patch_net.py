"""The patch-level network: QST -> residual DGCNN -> [attention] -> planar experts."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from normalstitch.models.attention import PointSelfAttention
from normalstitch.models.dgcnn import EdgeConv, ResidualDGCNN
from normalstitch.models.experts import PlanarExperts
from normalstitch.models.fit_head import FIT_HEADS, FitHead
from normalstitch.models.ops import at_least_float32, feature_knn_rows
from normalstitch.models.qst import QuaternionSpatialTransformer

__all__ = ["VARIANTS", "PatchNet", "check_points", "use_naive_edges"]

# Table 1 of the paper: what each ablation column switches on. Explicit constructor
# arguments override these (None means "take the variant's value").
VARIANTS: dict[str, dict[str, int | bool]] = {
    "basic": {"num_experts": 1, "use_attention": False},
    "multi_branch": {"num_experts": 3, "use_attention": False},
    "full": {"num_experts": 3, "use_attention": True},
}


def check_points(points: Tensor, name: str = "points") -> None:
    """Raises ``ValueError`` unless ``points`` is a finite floating (B, K, 3) tensor, K >= 1."""
    if not isinstance(points, Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape (B, K, 3), got {type(points)}")
    if points.ndim != 3 or points.shape[-1] != 3 or points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"{name}: expected shape (B, K, 3) with B, K >= 1, got {tuple(points.shape)}")
    if not points.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor, got dtype {points.dtype}")
    if not bool(torch.isfinite(points).all()):
        raise ValueError(
            f"{name}: shape {tuple(points.shape)} contains NaN or inf coordinates; "
            "drop or repair those points before building patches"
        )


def use_naive_edges(net: nn.Module, naive: bool = True) -> nn.Module:
    """Switches every EdgeConv and QST edge stack of ``net`` to the literal edge tensor.

    The reference computation (``ops.edge_conv_naive``: the ``(B, 2C, K, k)`` edge tensor
    through Conv2d, BatchNorm2d, LeakyReLU and a max) that the factorised default must
    reproduce; for tests and benchmarks only. Weights are shared, nothing is copied.

    Args:
        net: a module containing EdgeConv / QST layers.
        naive: True for the reference, False for the factorised default.

    Returns:
        ``net`` itself.
    """
    for module in net.modules():
        if isinstance(module, (EdgeConv, QuaternionSpatialTransformer)):
            module.naive = naive
    return net


class PatchNet(nn.Module):
    """Per-point normals of a patch, with the paper's ablation variants.

    ``forward(points (B, K, 3)) -> dict`` with ``normal (B, K, 3)`` (unit, input frame,
    from the highest-weight expert), ``weight (B, K)``, ``experts (B, E, K, 3)`` (input
    frame, not normalised), ``expert_weights (B, K, E)`` and ``rotation (B, 3, 3)``.
    Works for any patch size K; neighbourhoods are clamped to the K points available.

    Args:
        variant: ``"basic"`` (one regressor, weight 1), ``"multi_branch"`` (E experts) or
            ``"full"`` (experts + attention); sets the defaults of the None arguments.
        num_experts: expert branches E (None: 1 for basic, else 3).
        use_qst: rotate patches to a learned canonical pose first.
        use_attention: add the aggregation layer (None: only for ``full``).
        k: EdgeConv neighbours per point.
        dilations: one dilation per EdgeConv layer (its length = number of layers).
        edge_channels: width of every EdgeConv layer.
        num_concat: how many of the last EdgeConv layers form the per-point feature.
        head_widths: hidden widths of the experts and the weight branch.
        dropout: dropout inside the expert branches.
        qst_k: neighbours of the QST edge graph (None: ``k``).
        qst_points: points of each patch the QST sees (random subsample in training,
            strided in eval); None: all K. See docs/model.md for the cost/accuracy trade.
        qst_edge_widths: QST edge-MLP widths.
        qst_point_width: QST per-point width before the max over points.
        qst_fc_widths: QST fully connected widths.
        num_heads: attention heads.
        attention_scale: ``"sqrt_k"`` (paper), ``"sqrt_d"`` or ``"learnable"`` (authors).
        feedforward_dim: attention feed-forward width (0: none; authors: 2048).
        residual_norm: residual + post-LayerNorm around the attention (authors' encoder).
        attention_dropout: dropout inside the attention layer.
        validate_input: check shape, dtype and finiteness of every input (costs a device
            sync on GPU, so the inference pipeline may switch it off after its own check).
        fit_head: ``"none"``, ``"plane"`` or ``"jet"``: a learned weighted fit over each
            point's patch neighbours (:class:`~normalstitch.models.fit_head.FitHead`) whose
            normal becomes the output ``normal`` (the network's own stays as
            ``net_normal``).
        fit_k: neighbours of each fit (itself included).
        fit_iterations: fits in a row, each guided by the previous one's normals.
        fit_tau: temperature of the hand-set agreement weights the head corrects.
        fit_hidden: width of the head's edge-weight MLP.
        fit_gate_threshold: the jet-residual level where the head's gate starts at one half
            (None: no gate, the fit replaces the network's normal everywhere).
        freeze_backbone: train only the fit head: everything before it runs in eval mode
            without autograd and its parameters do not train.
    """

    def __init__(
        self,
        variant: str = "full",
        num_experts: int | None = None,
        use_qst: bool = True,
        use_attention: bool | None = None,
        k: int = 20,
        dilations: list[int] | tuple[int, ...] = (1, 1, 4, 4),
        edge_channels: int = 64,
        num_concat: int = 3,
        head_widths: list[int] | tuple[int, ...] = (64, 32),
        dropout: float = 0.3,
        qst_k: int | None = None,
        qst_points: int | None = None,
        qst_edge_widths: list[int] | tuple[int, ...] = (64, 128),
        qst_point_width: int = 1024,
        qst_fc_widths: list[int] | tuple[int, ...] = (512, 256),
        num_heads: int = 8,
        attention_scale: str = "learnable",
        feedforward_dim: int = 0,
        residual_norm: bool = True,
        attention_dropout: float = 0.0,
        validate_input: bool = True,
        fit_head: str = "none",
        fit_k: int = 16,
        fit_iterations: int = 1,
        fit_tau: float = 0.05,
        fit_hidden: int = 32,
        fit_gate_threshold: float | None = 0.08,
        freeze_backbone: bool = False,
    ):
        super().__init__()
        if fit_head not in FIT_HEADS:
            raise ValueError(f"PatchNet: fit_head must be one of {sorted(FIT_HEADS)}, got {fit_head!r}")
        if freeze_backbone and fit_head == "none":
            raise ValueError("PatchNet: freeze_backbone=true trains only the fit head; set "
                             "model.net.fit_head=jet (or plane), or freeze_backbone=false")
        if variant not in VARIANTS:
            raise ValueError(f"PatchNet: variant must be one of {sorted(VARIANTS)}, got {variant!r}")
        defaults = VARIANTS[variant]
        self.variant = variant
        self.num_experts = int(defaults["num_experts"] if num_experts is None else num_experts)
        self.use_attention = bool(defaults["use_attention"] if use_attention is None else use_attention)
        self.validate_input = validate_input
        self.qst = (
            QuaternionSpatialTransformer(
                k=k if qst_k is None else qst_k,
                edge_widths=list(qst_edge_widths),
                point_width=qst_point_width,
                fc_widths=list(qst_fc_widths),
                num_points=qst_points,
            )
            if use_qst
            else None
        )
        self.backbone = ResidualDGCNN(
            in_channels=3, channels=edge_channels, k=k, dilations=list(dilations), num_concat=num_concat
        )
        feat_dim = self.backbone.out_channels
        #: width of the per-point features (``forward(features=True)``)
        self.feature_dim = feat_dim
        self.attention = (
            PointSelfAttention(
                dim=feat_dim,
                num_heads=num_heads,
                scale=attention_scale,
                feedforward_dim=feedforward_dim,
                residual_norm=residual_norm,
                dropout=attention_dropout,
            )
            if self.use_attention
            else None
        )
        self.experts = PlanarExperts(
            in_channels=feat_dim, num_experts=self.num_experts, widths=list(head_widths), dropout=dropout
        )
        self.fit_head = (
            FitHead(feat_dim, mode=fit_head, k=fit_k, iterations=fit_iterations, tau=fit_tau,
                    hidden=fit_hidden, gate_threshold=fit_gate_threshold)
            if fit_head != "none"
            else None
        )
        self.freeze_backbone = bool(freeze_backbone)
        if self.freeze_backbone:
            for name, param in self.named_parameters():
                param.requires_grad_(name.startswith("fit_head."))
            # eval mode from the start, not only from the first train() call: Lightning
            # captures every submodule's mode before validation (the sanity check too) and
            # restores the flags directly afterwards, bypassing train() below, so a backbone
            # built in train mode stayed there and its BatchNorm statistics drifted
            self.train(self.training)

    def train(self, mode: bool = True) -> PatchNet:
        """``nn.Module.train``, except that a frozen backbone stays in eval mode (its
        BatchNorm statistics and dropout are those it was trained with)."""
        super().train(mode)
        if self.freeze_backbone:
            for name, child in self.named_children():
                if name != "fit_head":
                    child.train(False)
        return self

    def forward(self, points: Tensor, validate: bool | None = None,
                qst_points: int | None | str = "configured",
                fit_head: bool = True, features: bool = False) -> dict[str, Tensor]:
        """Predicts per-point normals of every patch.

        Args:
            points: (B, K, 3) normalised patch coordinates.
            validate: check the input for this call (None: ``validate_input``).
            qst_points: the QST's point subsample for this call (None: all K points;
                ``"configured"``: the QST's own ``num_points``).
            fit_head: run the fit head (when there is one); False returns the network's
                own output (the ablation ``fit_head=none`` on the same weights).
            features: also return ``feature (B, K, C)``, the per-point features the fit
                head reads (a cloud fit head's input, stitched).

        Returns:
            Dict with ``normal (B, K, 3)``, ``weight (B, K)``, ``experts (B, E, K, 3)``,
            ``expert_weights (B, K, E)``, ``rotation (B, 3, 3)``; all float32. With a fit
            head also ``net_normal (B, K, 3)`` (the experts' choice), ``fit_normal``
            (= ``normal``: the gated blend), ``fit_candidate (B, K, 3)`` (the fit itself),
            ``fit_gate (B, K)``, ``fit_residual (B, K)`` and ``fit_fallback (B, K)`` bool.
        """
        if self.validate_input if validate is None else validate:
            check_points(points)
        if self.freeze_backbone:
            with torch.no_grad():
                out, feat, graph = self._network(points, qst_points)
        else:
            out, feat, graph = self._network(points, qst_points)
        if features:
            out["feature"] = feat
        if self.fit_head is None or not fit_head:
            return out
        with torch.autocast(device_type=points.device.type, enabled=False):
            neighbours = None if graph is None else graph[..., : self.fit_head.k]
            fit = self.fit_head(at_least_float32(points), feat, out["normal"], neighbours)
        out["net_normal"] = out["normal"]
        out["normal"] = out["fit_normal"] = fit["normal"].to(out["net_normal"].dtype)
        out["fit_residual"], out["fit_fallback"] = fit["residual"], fit["fallback"]
        out["fit_candidate"] = fit["candidate"]
        if "gate" in fit:
            out["fit_gate"] = fit["gate"]
        return out

    def _network(self, points: Tensor, qst_points: int | None | str
                 ) -> tuple[dict[str, Tensor], Tensor, Tensor | None]:
        """QST, backbone, attention and experts: the output dict of :meth:`forward`
        without the fit head, the (B, K, C) per-point features, and the first layer's
        (B, K, k) coordinate graph where the fit head can reuse it (else None)."""
        batch = points.shape[0]
        if self.qst is not None:
            canonical, rotation = self.qst(points, qst_points)
        else:
            canonical = at_least_float32(points)
            rotation = torch.eye(3, device=points.device, dtype=canonical.dtype).expand(batch, 3, 3)
        # point rows (B, K, C) all the way through backbone and attention: no big permutes
        first = self.backbone.layers[0]
        graph = None
        if self.fit_head is not None and first.dilation == 1 and first.k >= self.fit_head.k:
            # the first layer's coordinate graph, built here once: its nearest neighbours
            # are the fit head's too (a rotation changes no distance)
            graph = feature_knn_rows(canonical, first.k)
        feat = self.backbone.forward_rows(canonical, graph)
        if self.attention is not None:
            feat = self.attention(feat)
        experts, weights = self.experts(feat.transpose(1, 2))
        with torch.autocast(device_type=points.device.type, enabled=False):
            # back to the input frame: n_input = n_canonical @ R^T (R orthonormal)
            experts = torch.matmul(at_least_float32(experts).to(rotation.dtype), rotation.transpose(1, 2).unsqueeze(1))
            weight, best = weights.max(dim=-1)  # (B, K)
            # pick the highest-weight expert per point without a loop over points
            chosen = torch.take_along_dim(
                experts, best.unsqueeze(1).unsqueeze(-1).expand(-1, 1, -1, 3), dim=1
            ).squeeze(1)
            normal = F.normalize(chosen, dim=-1, eps=1e-12)
        return {
            "normal": normal,
            "weight": weight,
            "experts": experts,
            "expert_weights": weights,
            "rotation": rotation,
        }, feat, graph
