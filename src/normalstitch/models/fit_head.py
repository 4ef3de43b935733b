"""The fit head: a learned weighted surface fit over each patch point's nearest neighbours.

For every patch point and each of its ``k`` nearest patch neighbours the head predicts a
correction to the log-weight of the hand-set guided-fit rule
(``log w_ij = -(1 - |n_i . n_j|) / tau + delta_ij``, from the two points' features and their
geometry relative to the current fit); a weighted plane or jet
(:mod:`normalstitch.geometry.fitting`) through the weighted neighbours gives the point's
normal, and a gate blends it with the guide. The correction's last layer starts at zero, so
the untrained head *is* the guided refinement inside the patch; degenerate neighbourhoods
keep the guide normal. Design, training and cost: docs/model.md, "The fit head".
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import torch
from torch import Tensor, nn

from normalstitch.geometry.fitting import (
    MIN_JET_NEIGHBOURS,
    agreement_log_weights,
    effective_count,
    jet_or_plane,
    weighted_plane_fit,
)
from normalstitch.models.ops import feature_knn_rows, gather_rows, take_rows

__all__ = ["FIT_HEADS", "FitHead"]

#: ``model.net.fit_head`` choices and the fit order each one runs.
FIT_HEADS = {"none": 0, "plane": 1, "jet": 2}

# Middle over largest eigenvalue of the weighted covariance below which the neighbourhood
# counts as collinear (no plane through it is determined).
_COLLINEAR = 1e-6

# Edges (patch points x neighbours) the head processes at once. Its edge tensors are
# (edges, hidden) floats; above glibc's largest mmap threshold (32 MiB) every one of them
# is a fresh mapping whose pages the kernel zero-fills on first touch, which made the
# head 1.5x slower at 64 patches of 256 points x 16 neighbours than in chunks of 8
# patches. 2**15 edges keep them at 4 MiB (hidden 32). Patches are independent, so the
# chunks change no value.
_EDGES_PER_CHUNK = 2**15


class FitHead(nn.Module):
    """Per-point weighted fits over the patch's kNN graph, with learned weights.

    Args:
        feat_dim: width of the network's per-point feature.
        mode: ``"plane"`` or ``"jet"`` (:data:`FIT_HEADS`).
        k: neighbours of each fit (itself included; clamped to the patch size).
        iterations: fits in a row, each guided by the previous one's normals.
        tau: temperature of the hand-set agreement weights.
        hidden: width of the edge-weight MLP.
    """

    def __init__(self, feat_dim: int, mode: str = "jet", k: int = 16, iterations: int = 1,
                 tau: float = 0.05, hidden: int = 32, gate_threshold: float | None = 0.08,
                 gate_quantile: float = 0.25):
        super().__init__()
        if mode not in FIT_HEADS or mode == "none":
            raise ValueError(f"FitHead: mode must be 'plane' or 'jet', got {mode!r}")
        # a jet is fitted only where the weights' effective count reaches MIN_JET_NEIGHBOURS
        least = 3 if mode == "plane" else int(MIN_JET_NEIGHBOURS) + 2
        if isinstance(k, bool) or int(k) < least:
            raise ValueError(f"FitHead: fit_k must be >= {least} for a {mode} head, got {k!r}")
        if isinstance(iterations, bool) or int(iterations) < 1:
            raise ValueError(f"FitHead: fit_iterations must be >= 1, got {iterations!r}")
        if not float(tau) > 0:
            raise ValueError(f"FitHead: fit_tau must be > 0, got {tau!r}")
        if int(hidden) < 1:
            raise ValueError(f"FitHead: fit_hidden must be >= 1, got {hidden!r}")
        self.mode, self.order = mode, FIT_HEADS[mode]
        self.k, self.iterations, self.tau = int(k), int(iterations), float(tau)
        # edge MLP, factorised: W [f_i, f_j, g_ij] = A f_i + B f_j + G g_ij, so the features
        # are projected once per point, not once per edge
        self.point_i = nn.Linear(feat_dim, hidden)
        self.point_j = nn.Linear(feat_dim, hidden, bias=False)
        self.geometry = nn.Linear(3, hidden, bias=False)
        self.act = nn.LeakyReLU(0.2, inplace=True)  # on the fresh addmm output, which backward does not need
        # no bias: a constant added to all log-weights of a neighbourhood changes no fit
        self.correction = nn.Linear(hidden, 1, bias=False)
        nn.init.zeros_(self.correction.weight)
        # The gate: how much of the fit replaces the network's normal. Initialised as a
        # smooth version of the shipped refinement's jet gate (fit where the neighbours'
        # jet residuals say the surface is clean), plus a learned term on the features.
        self.gate_threshold = None if gate_threshold is None else float(gate_threshold)
        if self.gate_threshold is not None:
            if not self.gate_threshold > 0:
                raise ValueError(f"FitHead: fit_gate_threshold must be > 0, got {gate_threshold!r}")
            if not 0.0 <= float(gate_quantile) <= 1.0:
                raise ValueError(f"FitHead: fit_gate_quantile must be in [0, 1], got {gate_quantile!r}")
            self.gate_quantile = float(gate_quantile)
            self.gate_scale = nn.Parameter(torch.tensor(4.0))
            self.gate_features = nn.Sequential(nn.Linear(feat_dim, hidden), nn.LeakyReLU(0.2),
                                               nn.Linear(hidden, 1))
            nn.init.zeros_(self.gate_features[2].weight)
            nn.init.zeros_(self.gate_features[2].bias)

    def forward(self, points: Tensor, feat: Tensor, guide: Tensor,
                neighbours: Tensor | None = None) -> dict[str, Tensor]:
        """Fits every patch point's neighbourhood.

        Args:
            points: (B, K, 3) patch coordinates (any frame: the fit is rotation-equivariant).
            feat: (B, K, C) per-point network features.
            guide: (B, K, 3) unit normals to start from (the network's), in ``points``' frame.
            neighbours: optional (B, K, k) indices of every point's ``k`` nearest patch points,
                itself first (the backbone's coordinate graph); computed here when absent.

        Returns:
            ``candidate (B, K, 3)``: the last fit's unit normals, signed to agree with its
            guide; ``normal (B, K, 3)``: the head's output, the gated blend of ``candidate``
            and its guide (``guide`` itself for one iteration; ``candidate`` without a
            gate); each iteration's blend guides the next; ``gate (B, K)``: the blend's share of
            the fit (with a gate); ``residual (B, K)``: the last fit's relative RMS residual
            (jet), or its off-plane ratio ``sqrt(l0 / (l1 + l2))`` (plane); ``fallback
            (B, K)`` bool: where the fit was degenerate and ``guide`` was kept.
        """
        work = points.float() if points.dtype not in (torch.float32, torch.float64) else points
        guide = guide.to(work.dtype)
        idx = feature_knn_rows(work, min(self.k, work.shape[1])) if neighbours is None else neighbours
        per_chunk = max(1, _EDGES_PER_CHUNK // (idx.shape[1] * idx.shape[2]))
        if work.shape[0] <= per_chunk:
            return self._forward_chunk(work, feat, guide, idx)
        parts = [self._forward_chunk(work[i:i + per_chunk], feat[i:i + per_chunk],
                                     guide[i:i + per_chunk], idx[i:i + per_chunk])
                 for i in range(0, work.shape[0], per_chunk)]
        return {key: torch.cat([part[key] for part in parts]) for key in parts[0]}

    def _forward_chunk(self, work: Tensor, feat: Tensor, guide: Tensor, idx: Tensor
                       ) -> dict[str, Tensor]:
        """:meth:`forward` on (b, K, ...) patches: ``work`` float32/64 coordinates, ``guide``
        in its dtype, ``idx`` the (b, K, k) neighbours."""
        rel = gather_rows(work, idx) - work.unsqueeze(2)  # (B, K, k, 3)
        tiny = torch.finfo(work.dtype).tiny
        # unit RMS radius: every quantity below is of order one whatever the patch scale
        radius = rel.square().sum(-1).mean(-1).sqrt()
        rel = rel / radius.clamp_min(tiny)[..., None, None]
        feat = feat.to(work.dtype)
        # the features' part of every edge's hidden layer, A f_i + B f_j + bias, is the same
        # in every iteration: summed once
        pair = self.point_i(feat).unsqueeze(2) + gather_rows(self.point_j(feat), idx)  # (B, K, k, H)
        distance = rel.square().sum(-1).sqrt()
        current = guide
        for _ in range(self.iterations):
            candidate, residual, fallback = self._fit_step(rel, distance, pair, current,
                                                           gather_rows(current, idx))
            out = {"candidate": candidate, "normal": candidate, "residual": residual,
                   "fallback": fallback}
            if self.gate_threshold is not None:
                # the gated blend guides the next fit: where the fit follows noise the next
                # weights come from the network's normals again, not from the noisy fit
                around = gather_rows(residual.unsqueeze(-1), idx).squeeze(-1)  # (B, K, k)
                gate = self._gate(around, feat)
                out["normal"] = _blend(gate, candidate, current)
                out["gate"] = gate
            current = out["normal"]
        return out

    def forward_graph(self, points: Tensor, feat: Tensor, guide: Tensor,
                      neighbours: Tensor | Callable[[slice], Tensor],
                      rows_per_chunk: int | None = None, projected: bool = False
                      ) -> dict[str, Tensor]:
        """:meth:`forward` on one neighbourhood graph of any size (a whole cloud), in chunks.

        The same fits as :meth:`forward` on a single patch of ``N`` points, but the edge
        tensors exist for ``rows_per_chunk`` points at a time (memory O(N C + chunk k H)):
        every iteration fits all points chunk by chunk, then gates them (the gate reads
        the neighbours' residuals of the same iteration).

        Args:
            points: (N, 3) coordinates; feat: (N, C) per-point features, or with
                ``projected`` their (N, :attr:`projected_dim`) projection (:meth:`project`);
                guide: (N, 3) unit normals to start from.
            neighbours: (N, k) int64 indices of every point's ``k`` nearest points, itself
                first; or a function of a ``slice`` of rows returning theirs (c, k), for
                clouds whose whole graph would not fit in memory (it is asked for every
                chunk twice per iteration).
            rows_per_chunk: points per chunk (default: :data:`_EDGES_PER_CHUNK` edges).
            projected: ``feat`` is already projected (:meth:`project`; a mean of projections is
                the projection of the mean, so a stitch can carry them instead of the
                wider features).

        Returns:
            As :meth:`forward`, with (N, ...) tensors.
        """
        work = points.float() if points.dtype not in (torch.float32, torch.float64) else points
        guide, feat = guide.to(work.dtype), feat.to(work.dtype)
        if projected and feat.shape[-1] != self.projected_dim:
            raise ValueError(f"FitHead: projected features must be {self.projected_dim} wide, "
                             f"got {tuple(feat.shape)}")
        graph = neighbours
        rows_of = (lambda rows: graph[rows]) if isinstance(graph, Tensor) else graph
        n = work.shape[0]
        step = rows_per_chunk or max(1, _EDGES_PER_CHUNK // self.k)
        chunks = [slice(i, min(i + step, n)) for i in range(0, n, step)]
        # B f_j: projected once per point and gathered per edge, unless the features are
        # narrower than the projection (the cloud head's one feature): then per edge, which
        # keeps no (N, H) array (1.3 GB at 10 million points)
        projected_j = None
        if not projected and feat.shape[-1] >= self.point_j.out_features:
            projected_j = self.point_j(feat)
        current, on_cpu = guide, work.device.type == "cpu"
        for _ in range(self.iterations):
            parts = map_chunks(lambda rows, guides=current: self.fit_graph_rows(
                work, feat, guides, rows, rows_of(rows), projected_j, projected), chunks, on_cpu)
            candidate, residual, fallback = (torch.cat(p) for p in zip(*parts))
            out = {"candidate": candidate, "normal": candidate, "residual": residual,
                   "fallback": fallback}
            if self.gate_threshold is not None:
                gate = torch.cat(map_chunks(lambda rows, fitted=residual: self._gate(
                    take_rows(fitted, rows_of(rows)), feat[rows], projected), chunks, on_cpu))
                out["normal"] = _blend(gate, candidate, current)
                out["gate"] = gate
            current = out["normal"]
        return out

    @property
    def projected_dim(self) -> int:
        """Width of :meth:`project`: ``A f + a``, ``B f`` and, with a gate, the gate's first
        layer, ``hidden`` each."""
        return self.point_i.out_features * (3 if self.gate_threshold is not None else 2)

    def project(self, feat: Tensor) -> Tensor:
        """(..., C) features -> (..., :attr:`projected_dim`): every linear map the head
        applies to a point's features, concatenated; the head's output on them
        (``projected=True``) equals its output on ``feat``."""
        parts = [self.point_i(feat), self.point_j(feat)]
        if self.gate_threshold is not None:
            parts.append(self.gate_features[0](feat))
        return torch.cat(parts, dim=-1)

    def fit_graph_rows(self, work: Tensor, feat: Tensor, current: Tensor, rows: Tensor | slice,
                       nb: Tensor, projected_j: Tensor | None = None, projected: bool = False
                       ) -> tuple[Tensor, Tensor, Tensor]:
        """One fit at some rows of a graph: ``work`` (N, 3) coordinates, ``feat`` (N, C)
        (or with ``projected`` its projection, :meth:`project`), ``current`` (N, 3) guides, ``rows``
        (an index or slice of R rows) and ``nb`` (R, k) their neighbours; ``projected_j``
        the (N, H) ``point_j(feat)`` when precomputed.
        Returns ``(normals, residual, fallback)`` as in :meth:`_fit`, for the R rows."""
        rel = take_rows(work, nb) - work[rows].unsqueeze(1)  # (R, k, 3)
        # unit RMS radius, as in the patch forward
        radius = rel.square().sum(-1).mean(-1).sqrt()
        rel = rel / radius.clamp_min(torch.finfo(work.dtype).tiny)[..., None, None]
        if projected:
            hidden = self.point_i.out_features
            pair = feat[rows, :hidden].unsqueeze(1) + take_rows(feat[:, hidden:2 * hidden], nb)
        else:
            part_j = (self.point_j(take_rows(feat, nb)) if projected_j is None
                      else take_rows(projected_j, nb))
            pair = self.point_i(feat[rows]).unsqueeze(1) + part_j
        return self._fit_step(rel, rel.square().sum(-1).sqrt(), pair, current[rows],
                              take_rows(current, nb))

    def _fit_step(self, rel: Tensor, distance: Tensor, pair: Tensor, current: Tensor,
                  current_j: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One learned-weight fit of (..., k) neighbourhoods: ``rel (..., k, 3)`` unit-RMS
        offsets, ``distance (..., k)`` their lengths, ``pair (..., k, H)`` the features' part
        of the edge layer, ``current (..., 3)`` the guides and ``current_j (..., k, 3)`` the
        neighbours' -> ``(normals, residual, fallback)`` as in :meth:`_fit`."""
        log_w = agreement_log_weights(current, current_j, self.tau)
        height = (rel * current.unsqueeze(-2)).sum(-1).abs()
        agreement = (current_j * current.unsqueeze(-2)).sum(-1).abs()
        geometry = torch.stack([height, distance, agreement], dim=-1)
        # pair + G g_ij in one fused multiply-add over the flattened edges; G^T contiguous:
        # addmm with the transposed (3, H) view measured 1.9x slower on the CPU
        hidden = torch.addmm(pair.reshape(-1, pair.shape[-1]), geometry.reshape(-1, 3),
                             self.geometry.weight.t().contiguous()).view_as(pair)
        hidden = self.act(hidden)
        log_w = log_w + self.correction(hidden).squeeze(-1)
        # a fit is invariant to a common factor of its weights: shift by the maximum so
        # that no learned correction can underflow all of them
        weights = torch.exp(log_w - log_w.amax(-1, keepdim=True).detach())
        return self._fit(rel, weights, current)

    def _gate(self, around: Tensor, feat: Tensor, projected: bool = False) -> Tensor:
        """(...) share of the fit in the output: ``sigmoid(s (log t - log q) + g(f))`` with
        ``q`` the ``gate_quantile`` of ``around`` (..., k), the jet residuals over the point's
        neighbours (the shipped gate's statistic; inf where a jet was underdetermined),
        ``t`` the threshold and ``g`` a learned term on the point's features ``feat``
        (..., C) (zero when untrained; with ``projected``, ``feat`` is its projection)."""
        k = around.shape[-1]
        rank = int(self.gate_quantile * (k - 1))
        quantile = around.kthvalue(rank + 1, dim=-1).values.detach()
        tiny = torch.finfo(around.dtype).tiny
        log_ratio = (torch.log(torch.tensor(self.gate_threshold, dtype=around.dtype))
                     - torch.log(quantile.clamp(min=tiny, max=1e30)))
        if projected:
            # the first layer is in the projection: the rest of the gate's MLP
            term = self.gate_features[1:](feat[..., 2 * self.point_i.out_features:])
        else:
            term = self.gate_features(feat)
        logit = self.gate_scale * log_ratio + term.squeeze(-1)
        return torch.sigmoid(logit)

    def _fit(self, rel: Tensor, weights: Tensor, guide: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One weighted fit per point: (B, K, k, 3), (B, K, k), (B, K, 3) guides ->
        ``(normals, residual, fallback)`` as in :meth:`forward`."""
        tiny = torch.finfo(rel.dtype).tiny
        with torch.no_grad():
            _, evals, frames = weighted_plane_fit(rel, weights)
            degenerate = (effective_count(weights) < 3.0) | (evals[..., 1] <= _COLLINEAR * evals[..., 2])
            degenerate = degenerate | ~torch.isfinite(evals).all(-1) | ~torch.isfinite(frames).all((-2, -1))
        # Degenerate rows are fitted on a harmless stand-in and then replaced by the guide:
        # a where() after the fit would keep NaN out of the values but not out of the
        # gradients (0 * inf in the eigen- and solve-backward of the singular rows).
        rel = torch.where(degenerate[..., None, None], _disc(rel), rel)
        weights = torch.where(degenerate.unsqueeze(-1), torch.ones_like(weights), weights)
        if self.order == 2:
            # the frame only chooses the height direction: no gradient through it (that
            # would go through the in-plane eigenvectors, unstable where l1 ~ l2); the
            # stand-in disc lies in z = 0, so its frame is (z, y, x)
            disc_frame = torch.eye(3, dtype=rel.dtype, device=rel.device).flip(-1)
            frames = torch.where(degenerate[..., None, None], disc_frame, frames)
            normal, residual, _ = jet_or_plane(rel, weights, frames)
        else:
            normal, evals, _ = weighted_plane_fit(rel, weights)
            residual = torch.sqrt(evals[..., 0] / (evals[..., 1] + evals[..., 2]).clamp_min(tiny))
        sign = torch.where((normal * guide).sum(-1) < 0, -1.0, 1.0).to(normal.dtype)
        normal = normal * sign.unsqueeze(-1)
        degenerate = degenerate | ~torch.isfinite(normal).all(-1)
        normal = torch.where(degenerate.unsqueeze(-1), guide, normal)
        # the stand-in's residual (0) is no noise level: a degenerate row must neither pass
        # the gate nor lower its neighbours' residual quantile
        residual = torch.where(degenerate, torch.full_like(residual, torch.inf), residual)
        return normal, residual, degenerate


def map_chunks(fn: Callable[[slice], Any], chunks: list[slice], on_cpu: bool = True) -> list[Any]:
    """``[fn(rows) for rows in chunks]``, on a pool of one-thread workers, one per torch
    thread, where no autograd records (inference) and the work is on the CPU (``on_cpu``).

    A chunk's fit is hundreds of small batched ops (3x3 eigen- and 6x6 solves over 512
    rows) that torch's own threads barely split: on 2 idle cores a 100k-point cloud's head
    took 4.7 s with 2 intra-op threads and 3.2 s on two one-thread workers (the same
    values: chunks are independent). torch is set to one intra-op thread while they run
    (each worker too, since a thread's OpenMP setting is its own) and restored after.
    With gradients recorded (training), one thread, or a GPU, the chunks run in order.
    """
    threads = torch.get_num_threads()
    if not on_cpu or threads < 2 or len(chunks) < 2 or torch.is_grad_enabled():
        return [fn(rows) for rows in chunks]
    inference = torch.is_inference_mode_enabled()  # thread-local, like the grad mode

    def run(rows: slice) -> Any:
        with torch.inference_mode(inference), torch.no_grad():
            return fn(rows)

    torch.set_num_threads(1)
    try:
        # each worker sets its own OpenMP thread count once, when it starts
        with ThreadPoolExecutor(threads, initializer=torch.set_num_threads, initargs=(1,)) as pool:
            return list(pool.map(run, chunks))
    finally:
        torch.set_num_threads(threads)


def _blend(gate: Tensor, candidate: Tensor, current: Tensor) -> Tensor:
    """The unit gated blend ``gate * candidate + (1 - gate) * current`` (gate (...), normals
    (..., 3))."""
    blend = gate.unsqueeze(-1) * candidate + (1.0 - gate.unsqueeze(-1)) * current
    return torch.nn.functional.normalize(blend, dim=-1, eps=1e-12)


def _disc(rel: Tensor) -> Tensor:
    """A well-conditioned stand-in neighbourhood shaped like ``rel`` (..., k, 3): the origin
    and a sunflower spiral of points on the unit disc in the z = 0 plane."""
    k = rel.shape[-2]
    index = torch.arange(k, dtype=rel.dtype, device=rel.device)
    radius = torch.sqrt(index / max(k - 1, 1))
    angle = index * 2.399963229728653  # the golden angle
    disc = torch.stack([radius * torch.cos(angle), radius * torch.sin(angle),
                        torch.zeros_like(radius)], dim=-1)
    return disc.expand(rel.shape)
