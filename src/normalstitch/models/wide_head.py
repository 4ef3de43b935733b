"""The wide fit head: learned weights for the wide fit on noisy regions.

The wide fit (:func:`normalstitch.stitching.refine.wide_fit`) weights the ``k`` (256)
nearest neighbours of a point on a noisy region by how well their stitched normals agree
with its own, ``w_j = exp(-(1 - |n_i . n_j|) / tau)``, and fits a jet in the frame of the
mean stitched normal of the nearest ``frame_neighbours``. At medium and high noise those
weights barely tell the far side of an edge from noise: the same jet with weights from the
*true* normals was 1.4 (high) to 3 (medium) degrees better on four training meshes. The
head learns the difference: a small PointNet over the neighbourhood reads, for every
neighbour, features that a rotation about the frame's axis does not change (its height and
in-plane distance, its normal's tilt and radial component, its normal's agreement with the
point's, its misfit to the hand-set jet in units of that jet's residual) and the
neighbourhood's max-pooled summary, and predicts a correction to the log-weight. The
correction's last layer starts at zero, so the untrained head *is* the wide fit (to float
rounding: tested). It reads only coordinates and stitched normals, so one head serves every
network. Trained on dumped stitches of training clouds (``experiments/train_wide_head.py``),
attached to a checkpoint by ``normalstitch.export --wide-head`` and run by the refinement's
wide stage; design and measurements: docs/stitching.md, "The learned wide fit".
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from normalstitch.geometry.fitting import (
    JET_RIDGE,
    MIN_JET_NEIGHBOURS,
    agreement_log_weights,
    effective_count,
    mean_normal_frames,
    oriented_jet,
    weighted_jet_fit,
)

__all__ = ["EDGE_FEATURES", "WIDE_HEAD_KEYS", "WideFitHead", "build_wide_head"]

#: The keys of a ``wide_head`` config (a checkpoint's hyper-parameter) and their defaults:
#: ``frame_neighbours`` and ``tau`` are those of the hand-set wide fit the head corrects (a
#: refinement that runs the head reads them here, not its own ``wide_frame_neighbours`` and
#: ``wide_tau``), ``hidden`` the MLPs' width, ``iterations`` the learned fits in a row (each reads the
#: misfits to the one before; the first, to the hand-set jet).
WIDE_HEAD_KEYS: dict[str, Any] = {"frame_neighbours": 32, "tau": 0.3, "hidden": 16,
                                  "iterations": 1}

#: Per-neighbour inputs, in this order.
EDGE_FEATURES = ("height", "in_plane_distance", "normal_tilt", "normal_radial", "agreement",
                 "misfit_z")

# Neighbourhoods the inference pass fits at once: 128 x 256 edges x 32 hidden floats (the
# shipped head's width) are 4 MiB a tensor, the size fit_head's chunks settled on. At 512
# points (16 MiB tensors) the allocator hands out fresh pages the kernel zero-fills on
# first touch, and the same fits took 1.3-1.5x as long (benchmarks/README.md, "The learned
# wide fit"). Neighbourhoods are independent, so the chunks change no value.
_POINTS_PER_CHUNK = 128

# Misfit z-scores are clipped here: a neighbour 8 residuals off the surface is an outlier
# whatever its exact distance, and unbounded inputs make the MLP's scale arbitrary.
_MISFIT_CLIP = 8.0


class WideFitHead(nn.Module):
    """Learned per-neighbour weights for the wide jet.

    Args:
        frame_neighbours: neighbours whose sign-aligned mean normal is the jet's height axis.
        tau: temperature of the hand-set agreement weights the correction is added to.
        hidden: width of the edge and mixing MLPs.
        iterations: learned fits in a row, one shared network: each one's misfit feature is
            the neighbours' misfit to the fit before (the first's, the hand-set jet's).
    """

    def __init__(self, frame_neighbours: int = 32, tau: float = 0.3, hidden: int = 16,
                 iterations: int = 1):
        super().__init__()
        if isinstance(frame_neighbours, bool) or int(frame_neighbours) < 1:
            raise ValueError(f"WideFitHead: frame_neighbours must be >= 1, got {frame_neighbours!r}")
        if not float(tau) > 0:
            raise ValueError(f"WideFitHead: tau must be > 0, got {tau!r}")
        if isinstance(hidden, bool) or int(hidden) < 1:
            raise ValueError(f"WideFitHead: hidden must be >= 1, got {hidden!r}")
        if isinstance(iterations, bool) or int(iterations) < 1:
            raise ValueError(f"WideFitHead: iterations must be >= 1, got {iterations!r}")
        self.frame_neighbours, self.tau, self.hidden = int(frame_neighbours), float(tau), int(hidden)
        self.iterations = int(iterations)
        width = self.hidden
        self.edge = nn.Sequential(nn.Linear(len(EDGE_FEATURES), width), nn.LeakyReLU(0.2),
                                  nn.Linear(width, width), nn.LeakyReLU(0.2))
        # the edge's own code, the neighbourhood's max-pooled code and its noise level
        self.mix = nn.Linear(2 * width + 1, width)
        self.act = nn.LeakyReLU(0.2)
        # no bias: a constant added to all log-weights of a neighbourhood changes no fit
        self.correction = nn.Linear(width, 1, bias=False)
        nn.init.zeros_(self.correction.weight)

    @property
    def config(self) -> dict[str, Any]:
        """The ``wide_head`` hyper-parameter that rebuilds this head (:func:`build_wide_head`)."""
        return {"frame_neighbours": self.frame_neighbours, "tau": self.tau, "hidden": self.hidden,
                "iterations": self.iterations}

    def forward(self, rel: Tensor, guide: Tensor, near: Tensor) -> dict[str, Tensor]:
        """The learned wide fit of a batch of neighbourhoods.

        Args:
            rel: (C, k, 3) neighbours relative to the point, nearest first (itself included).
            guide: (C, 3) the points' unit stitched normals.
            near: (C, k, 3) the neighbours' unit stitched normals.

        Returns:
            ``normal (C, 3)``: unit normals signed to agree with ``guide`` (the frame's axis
            where the jet is underdetermined or not finite); ``delta (C, k)``: the learned
            log-weight corrections; ``determined (C,)`` bool: where the jet was fitted.
        """
        tiny = torch.finfo(rel.dtype).tiny
        radius = rel.square().sum(-1).mean(-1).sqrt()
        rel = rel / radius.clamp_min(tiny)[..., None, None]
        guide, near = guide.to(rel.dtype), near.to(rel.dtype)
        frames = mean_normal_frames(guide, near, self.frame_neighbours)
        log_w0 = agreement_log_weights(guide, near, self.tau)
        weights = torch.exp(log_w0)
        # the frame-independent part of the features is the same in every iteration
        geometry = self._geometry(rel, guide, near, frames)
        for _ in range(self.iterations):
            misfit, log_noise = self._misfit(rel, weights.detach(), frames)
            code = self.edge(torch.cat([geometry, misfit.unsqueeze(-1)], dim=-1))  # (C, k, H)
            # mix([code_j, pooled, noise]) factorised: the pooled code's and the noise level's
            # part is one (C, H) term per point, not a concatenated (C, k, 2H + 1) edge tensor
            width = code.shape[-1]
            weight = self.mix.weight
            per_point = torch.addmm(self.mix.bias, code.amax(-2),
                                    weight[:, width:2 * width].t()) + (
                log_noise.unsqueeze(-1) * weight[:, 2 * width])
            mixed = self.act(torch.matmul(code, weight[:, :width].t()) + per_point.unsqueeze(-2))
            delta = self.correction(mixed).squeeze(-1)
            log_w = log_w0 + delta
            # invariant to a common factor: shifted by the maximum, so no correction
            # underflows all weights (untrained: the point's own weight is exp(0) = 1)
            weights = torch.exp(log_w - log_w.amax(-1, keepdim=True).detach())
        normal, determined = oriented_jet(rel, weights, frames, guide)
        return {"normal": normal, "delta": delta, "determined": determined}

    @staticmethod
    @torch.no_grad()
    def _misfit(rel: Tensor, weights: Tensor, frames: Tensor) -> tuple[Tensor, Tensor]:
        """(C, k) every neighbour's misfit to the jet of ``weights`` in units of its residual
        (clipped; 0 where the jet is underdetermined) and the (C,) log residual (the
        neighbourhood's noise level). No gradient: they are inputs, as the guide is."""
        _, residual, misfit = weighted_jet_fit(rel, weights, frames, ridge=JET_RIDGE,
                                               return_misfit=True)
        determined = effective_count(weights) >= MIN_JET_NEIGHBOURS
        scale = residual.clamp_min(1e-6)
        z_score = torch.where(determined[..., None], misfit / scale[..., None],
                              torch.zeros_like(misfit)).clamp(-_MISFIT_CLIP, _MISFIT_CLIP)
        return z_score, torch.where(determined, torch.log(scale), torch.zeros_like(scale))

    @staticmethod
    def _geometry(rel: Tensor, guide: Tensor, near: Tensor, frames: Tensor) -> Tensor:
        """(C, k, 5) the edge inputs but the misfit (:data:`EDGE_FEATURES`' first five), none
        of which depends on the frame's in-plane axes."""
        local = torch.matmul(rel, frames)  # (C, k, 3): (z, y, x)
        in_plane = local[..., 1:].square().sum(-1).sqrt()
        dot = (near * guide.unsqueeze(-2)).sum(-1)  # (C, k)
        aligned = near * torch.where(dot.unsqueeze(-1) < 0, -1.0, 1.0).to(near.dtype)
        local_n = torch.matmul(aligned, frames)
        radial = (local_n[..., 1:] * local[..., 1:]).sum(-1) / in_plane.clamp_min(1e-6)
        agreement = dot.abs()
        return torch.stack([local[..., 0], in_plane, local_n[..., 0], radial, agreement], dim=-1)

    @torch.inference_mode()
    def fit(self, points_i: np.ndarray, neighbours: np.ndarray, normals_i: np.ndarray,
            neighbour_normals: np.ndarray) -> np.ndarray:
        """:func:`~normalstitch.stitching.refine.wide_fit`'s signature and contract, with
        the learned weights (float32, in chunks of :data:`_POINTS_PER_CHUNK` points on
        one-thread workers, as the cloud fit head's).

        Args:
            points_i: (C, 3); neighbours: (C, k, 3), nearest first; normals_i: (C, 3);
                neighbour_normals: (C, k, 3).

        Returns:
            (C, 3) float32 unit normals signed to agree with ``normals_i``.
        """
        from normalstitch.models.fit_head import map_chunks

        rel = torch.from_numpy(np.asarray(neighbours, np.float32)
                               - np.asarray(points_i, np.float32)[:, None, :])
        guide = torch.from_numpy(np.asarray(normals_i, np.float32))
        near = torch.from_numpy(np.asarray(neighbour_normals, np.float32))
        n = rel.shape[0]
        chunks = [slice(i, min(i + _POINTS_PER_CHUNK, n)) for i in range(0, n, _POINTS_PER_CHUNK)]
        if not chunks:
            return np.zeros((0, 3), np.float32)
        # (no layer behaves differently in training: no mode to switch)
        parts = map_chunks(lambda rows: self(rel[rows], guide[rows], near[rows])["normal"],
                           chunks)
        return torch.cat(parts).numpy().astype(np.float32, copy=False)


def build_wide_head(cfg: Mapping[str, Any] | None) -> WideFitHead | None:
    """The head a ``wide_head`` hyper-parameter describes (None: no head).

    Raises:
        ValueError: unknown keys (a misspelt setting is not silently ignored).
    """
    if cfg is None:
        return None
    unknown = sorted(set(cfg) - set(WIDE_HEAD_KEYS))
    if unknown:
        raise ValueError(f"wide_head: unknown keys {unknown} (known: {sorted(WIDE_HEAD_KEYS)})")
    return WideFitHead(**{**WIDE_HEAD_KEYS, **dict(cfg)})
