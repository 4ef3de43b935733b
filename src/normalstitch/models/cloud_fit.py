"""The cloud fit head: the learned fit run once per cloud point, on stitched normals.

The patch fit head (:mod:`normalstitch.models.fit_head`) fits every patch point inside
every patch, so at overlap ``r`` it fits each cloud point ``r`` times (a third of the
default's time at ``r = 12``). The cloud fit head is the same module applied once to the
whole stitched cloud: its guides are the stitched normals, its neighbourhoods the cloud's
``k`` nearest points, and its per-point input either the stitch's confidence (how well the
candidates of the patches covering a point agreed: where they disagree, a neighbour's
normal deserves less trust) or the network's per-point features, stitched like the normals
(``features: network``: the patch head's information at one fit per point; the stitch
carries the head's linear projections of them, :meth:`FitHead.project`, 96 floats a point
instead of 192). It is trained on dumped stitches of training clouds
(``experiments/train_cloud_fit.py``) and attached to a checkpoint by
``normalstitch.export --cloud-fit``; inference: :mod:`normalstitch.stitching.cloud_fit`.
Design and measurements: docs/model.md, "The cloud fit head".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from torch import Tensor

from normalstitch.models.fit_head import FitHead
from normalstitch.models.ops import take_rows

__all__ = ["CLOUD_FIT_KEYS", "CloudFitHead", "build_cloud_fit", "check_network_width",
           "cloud_features", "cloud_fit_at", "head_inputs", "patch_head_as_cloud_fit", "support_hops"]

#: The keys of a ``cloud_fit`` config (a checkpoint's hyper-parameter) and their defaults.
#: ``features``: what the head reads per point, ``"confidence"`` (the stitch's agreement,
#: :func:`cloud_features`) or ``"network"`` (the score-weighted mean of the network's
#: ``feature_dim`` per-point features over the candidates of the point, stitched like the
#: normals).
CLOUD_FIT_KEYS: dict[str, Any] = {"mode": "jet", "k": 64, "iterations": 2, "tau": 0.05,
                                  "hidden": 32, "gate_threshold": 0.08, "gate_quantile": 0.25,
                                  "features": "confidence", "feature_dim": 1}

#: Width of :func:`cloud_features`.
CLOUD_FEATURE_DIM = 1


class CloudFitHead(FitHead):
    """A :class:`FitHead` that knows what it reads per point (``features``: ``"confidence"``
    or ``"network"``, see :data:`CLOUD_FIT_KEYS`)."""

    def __init__(self, features: str, feature_dim: int, **kwargs: Any) -> None:
        super().__init__(feature_dim, **kwargs)
        self.features = features

    @property
    def reads_network(self) -> bool:
        """Whether the head reads stitched network features (the stitch must carry
        the head's projections of them, :func:`head_inputs`)."""
        return self.features == "network"


def build_cloud_fit(cfg: Mapping[str, Any] | None) -> CloudFitHead | None:
    """The head a ``cloud_fit`` config describes (None: no head).

    Raises:
        ValueError: unknown keys, or values :class:`FitHead` refuses.
    """
    if cfg is None:
        return None
    unknown = sorted(set(cfg) - set(CLOUD_FIT_KEYS))
    if unknown:
        raise ValueError(f"cloud_fit config: unknown keys {unknown} (known: {sorted(CLOUD_FIT_KEYS)})")
    kwargs = {**CLOUD_FIT_KEYS, **dict(cfg)}
    features, width = kwargs.pop("features"), kwargs.pop("feature_dim")
    if features not in ("confidence", "network"):
        raise ValueError(f"cloud_fit config: features must be 'confidence' or 'network', got {features!r}")
    if features == "confidence" and width != CLOUD_FEATURE_DIM:
        raise ValueError(f"cloud_fit config: the confidence is {CLOUD_FEATURE_DIM} feature, got "
                         f"feature_dim={width!r}")
    if isinstance(width, bool) or not isinstance(width, int) or width < 1:
        raise ValueError(f"cloud_fit config: feature_dim must be an int >= 1, got {width!r}")
    return CloudFitHead(features, width, **kwargs)


def check_network_width(cfg: Mapping[str, Any], feature_dim: int) -> None:
    """Raises ValueError unless a ``cloud_fit`` config fits a network whose per-point
    features are ``feature_dim`` wide (only a head on network features reads them)."""
    cfg = {**CLOUD_FIT_KEYS, **dict(cfg)}
    if cfg["features"] == "network" and cfg["feature_dim"] != feature_dim:
        raise ValueError(f"the cloud fit head reads {cfg['feature_dim']} network features a "
                         f"point, the network makes {feature_dim}")


def cloud_features(confidence: Tensor) -> Tensor:
    """(N,) stitch confidence in [0, 1] -> the head's (N, 1) per-point features (a point
    without one, e.g. NaN, counts as no agreement: 0)."""
    return torch.nan_to_num(confidence.float(), nan=0.0).clamp(0.0, 1.0).unsqueeze(-1)


def patch_head_as_cloud_fit(patch_head: FitHead) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """The ``(config, state_dict)`` of a cloud fit head on network features that *is* a
    network's patch fit head: the same module and weights, run once on the stitched cloud
    instead of in every patch (``normalstitch.export --cloud-fit-from-patch-head``; its
    guides must then be the network's own normals, ``fit_head=false``).

    Raises:
        ValueError: the head cannot be a cloud head (its ``k`` must fit a cloud).
    """
    config = {**CLOUD_FIT_KEYS, "mode": patch_head.mode, "k": patch_head.k,
              "iterations": patch_head.iterations, "tau": patch_head.tau,
              "hidden": patch_head.point_i.out_features,
              "gate_threshold": patch_head.gate_threshold,
              "gate_quantile": getattr(patch_head, "gate_quantile", CLOUD_FIT_KEYS["gate_quantile"]),
              "features": "network", "feature_dim": patch_head.point_i.in_features}
    state = {k: v.detach().clone() for k, v in patch_head.state_dict().items()}
    build_cloud_fit(config).load_state_dict(state, strict=True)  # the same module: checked
    return config, state


def head_inputs(head: CloudFitHead, inputs: Tensor) -> tuple[Tensor, bool]:
    """The per-point tensor a cloud fit head reads, and whether it is projected.

    Args:
        head: the head.
        inputs: for a confidence head the stitch's (N,) confidence; for a network head the
            (N, ``head.projected_dim``) stitched projections of the network's features
            (``head.project`` applied to every candidate's features, then the stitch's
            score-weighted mean).

    Returns:
        ``(feat, projected)`` for :meth:`FitHead.forward_graph`.

    Raises:
        ValueError: inputs of the wrong kind or width, or non-finite projections.
    """
    if not head.reads_network:
        if inputs.dim() != 1:
            raise ValueError(f"cloud_fit: this head reads the stitch's (N,) confidence, got "
                             f"{tuple(inputs.shape)}")
        return cloud_features(inputs), False
    if inputs.dim() != 2 or inputs.shape[1] != head.projected_dim:
        raise ValueError(f"cloud_fit: this head reads (N, {head.projected_dim}) stitched "
                         f"feature projections, got {tuple(inputs.shape)}")
    return inputs.float(), True


def support_hops(head: FitHead) -> int:
    """Graph hops from a row to the farthest row whose *guide* its output reads: ``T``
    iterations with the neighbourhood gate reach ``2T`` (``T`` without one)."""
    return 2 * head.iterations if head.gate_threshold is not None else head.iterations


def cloud_fit_at(head: FitHead, points: Tensor, feat: Tensor, guide: Tensor,
                 neighbours: Tensor | Callable[[Tensor], Tensor], query: Tensor,
                 projected: bool = False) -> Tensor:
    """The head's output normals at ``query`` rows only, equal to those of
    :meth:`FitHead.forward_graph` on the whole graph (the training step's forward).

    Only the rows the query depends on are fitted: an iteration's output at a row reads its
    neighbours' guides, and with the gate also their residuals, so ``T`` iterations reach
    ``2T - 1`` graph hops (``T - 1`` without a gate).

    Args:
        head: the cloud fit head.
        points: (N, 3) float32 coordinates; feat: (N, C) features; guide: (N, 3) unit
            stitched normals; neighbours: (N, k) int64 graph (itself first).
        query: (Q,) int64 rows.
        projected: ``feat`` is the head's projection of the features (:func:`head_inputs`).

    Returns:
        (Q, 3) normals (differentiable in the head's parameters).
    """
    graph = neighbours
    rows_of = (lambda rows: graph[rows]) if isinstance(graph, Tensor) else graph
    n, iterations = points.shape[0], head.iterations
    gated = head.gate_threshold is not None
    need = [query]  # need[h]: the rows within h hops of the query
    for _ in range(support_hops(head) - 1):
        need.append(torch.unique(rows_of(need[-1]).reshape(-1)))
    projected_j = None
    if not projected and feat.shape[-1] >= head.point_j.out_features:
        # wide features: B f_j once per row the fits read (the neighbours of the widest
        # fit set), not once per edge
        read = torch.unique(rows_of(need[-1]).reshape(-1))
        projected_j = torch.zeros(n, head.point_j.out_features, dtype=points.dtype).index_put(
            (read,), head.point_j(feat[read].to(points.dtype)))
    current = guide
    for t in range(iterations):
        fit = need[2 * (iterations - t) - 1] if gated else need[iterations - 1 - t]
        out_rows = need[2 * (iterations - t) - 2] if gated else fit
        candidate, residual, _ = head.fit_graph_rows(points, feat, current, fit, rows_of(fit),
                                                     projected_j, projected)
        if gated:
            # rows outside ``fit`` are never read: the gate at out_rows reads their
            # neighbours, all inside ``fit``
            residual_all = torch.full((n,), torch.inf, dtype=residual.dtype).index_put(
                (fit,), residual)
            candidate_all = current.index_put((fit,), candidate)
            gate = head._gate(take_rows(residual_all, rows_of(out_rows)), feat[out_rows], projected)
            blend = (gate.unsqueeze(-1) * candidate_all[out_rows]
                     + (1 - gate.unsqueeze(-1)) * current[out_rows])
            new = torch.nn.functional.normalize(blend, dim=-1, eps=1e-12)
        else:
            new = candidate
        current = current.index_put((out_rows,), new)
    return current[query]
