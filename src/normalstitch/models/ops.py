"""Kernels of the EdgeConv layers (the DGCNN backbone and the QST): kNN, gathers, folded
BatchNorm and the factorised edge maximum, each with its naive reference where it is not a
one-liner. The layers run on point rows ``(B, K, C)`` so no large tensor is ever permuted,
and EdgeConv is computed factorised (exact, same weights: the edge maximum needs only
per-point products, never the ``(B, K, k, C)`` edge tensor); the derivation and the exact
training-time BatchNorm statistics are in docs/model.md, "How the fast paths work".
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = [
    "at_least_float32",
    "batch_norm_rows",
    "bn_scale_shift",
    "feature_knn",
    "feature_knn_rows",
    "gather_max",
    "gather_neighbours",
    "gather_rows",
    "max_values",
    "neighbour_sums_and_extreme",
]


def at_least_float32(t: Tensor) -> Tensor:
    """``t`` in float32 unless it is already float32 or float64 (half types are upcast)."""
    return t if t.dtype in (torch.float32, torch.float64) else t.float()


def feature_knn_rows(rows: Tensor, k: int, dilation: int = 1) -> Tensor:
    """:func:`feature_knn` on point rows ``(B, K, C)`` (the layout used inside the net).

    Args:
        rows: (B, K, C) per-point features.
        k: neighbours per point, ``>= 1``.
        dilation: keep every ``dilation``-th of the ``k * dilation`` nearest, ``>= 1``.

    Returns:
        (B, K, k') int64 neighbour indices, nearest first, ``k' = ceil(min(k d, K) / d)``.
    """
    if rows.ndim != 3:
        raise ValueError(f"feature_knn: expected 3-d features, got shape {tuple(rows.shape)}")
    if k < 1 or dilation < 1:
        raise ValueError(f"feature_knn: k and dilation must be >= 1, got k={k}, {dilation=}")
    num_points = rows.shape[1]
    candidates = min(k * dilation, num_points)
    with torch.autocast(device_type=rows.device.type, enabled=False):
        xf = at_least_float32(rows.detach())
        sq = (xf * xf).sum(dim=2)  # (B, K)
        # -|xi - xj|^2 = 2 xi.xj - |xi|^2 - |xj|^2 via one batched matmul; |xi|^2 is
        # constant along a row, so it does not change the ranking and is left out
        neg_dist = torch.baddbmm(sq.unsqueeze(1), xf, xf.transpose(1, 2), beta=-1.0, alpha=2.0)
        idx = neg_dist.topk(candidates, dim=-1, sorted=True).indices  # (B, K, candidates)
    return idx[..., ::dilation] if dilation > 1 else idx


def feature_knn(x: Tensor, k: int, dilation: int = 1) -> Tensor:
    """Dilated k nearest neighbours of every point of every patch, in feature space.

    Takes the ``k * dilation`` nearest points (the point itself included, at distance 0)
    and keeps every ``dilation``-th, as dilated DGCNN does. When the patch is too small the
    candidate count is clamped to ``K``, so fewer than ``k`` neighbours come back.

    Args:
        x: (B, C, K) per-point features (channel-first).
        k: neighbours per point, ``>= 1``.
        dilation: keep every ``dilation``-th of the ``k * dilation`` nearest, ``>= 1``.

    Returns:
        (B, K, k') int64 neighbour indices into the K points, nearest first, with
        ``k' = ceil(min(k * dilation, K) / dilation)``.
    """
    if x.ndim != 3:
        raise ValueError(f"feature_knn: expected (B, C, K) features, got shape {tuple(x.shape)}")
    return feature_knn_rows(x.transpose(1, 2), k, dilation)


def feature_knn_naive(x: Tensor, k: int, dilation: int = 1) -> Tensor:
    """Reference for :func:`feature_knn`: explicit distances, one patch at a time.

    Args:
        x: (B, C, K) features.
        k: neighbours per point.
        dilation: dilation factor.

    Returns:
        (B, K, k') neighbour indices, as :func:`feature_knn`.
    """
    out = []
    candidates = min(k * dilation, x.shape[-1])
    for patch in x.double():
        pts = patch.T  # (K, C)
        dist = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
        out.append(dist.argsort(dim=-1, stable=True)[:, :candidates:dilation])
    return torch.stack(out)


def max_values(x: Tensor, dim: int) -> Tensor:
    """``x.amax(dim)`` with a cheaper backward: the gradient goes to the arg max.

    ``amax``'s backward compares the input with the result, masks and divides over the
    whole input (it splits the gradient between ties); ``max(dim)`` records the indices and
    scatters through them, which measured 1.7-3x faster forward + backward on the
    ``(B, K, k, C)`` edge tensors here. Values are identical; at exact ties the gradient
    goes to one of the tied entries (a valid subgradient) instead of being shared.

    Args:
        x: any tensor.
        dim: the reduced dimension.

    Returns:
        ``x`` reduced by its maximum along ``dim``.
    """
    if not (torch.is_grad_enabled() and x.requires_grad):
        return x.amax(dim=dim)
    return x.max(dim=dim).values


def _flat_index(idx: Tensor) -> Tensor:
    """(B, K, k) per-patch indices -> (B*K*k,) indices into the B*K stacked point rows."""
    batch, num_points = idx.shape[:2]
    offset = torch.arange(batch, device=idx.device).view(batch, 1, 1) * num_points
    return (idx + offset).reshape(-1)


def gather_rows(rows: Tensor, idx: Tensor) -> Tensor:
    """Neighbour rows ``x_j`` for every (point, neighbour) pair, channels last.

    Args:
        rows: (B, K, C) features.
        idx: (B, K, k) int64 indices into the K points.

    Returns:
        (B, K, k, C) contiguous gathered features.
    """
    batch, num_points, channels = rows.shape
    # one flat index_select over all patches instead of a loop over the batch
    flat = rows.reshape(batch * num_points, channels).index_select(0, _flat_index(idx))
    return flat.view(batch, num_points, idx.shape[-1], channels)


def take_rows(table: Tensor, idx: Tensor) -> Tensor:
    """``table[idx]`` for a table of rows and an index tensor of any shape, as one flat
    ``index_select``: on the CPU, advanced indexing of a (100k, 32) table by (512, 64)
    neighbours measured 6-10x slower (7-11 ms against 1.2-1.3 ms; a column slice of the
    table, as the cloud fit head reads, costs nothing extra here).

    Args:
        table: (N, ...) rows (a view is fine).
        idx: (...) int64 row indices.

    Returns:
        (*idx.shape, ...) rows, differentiable in ``table``.
    """
    flat = table.index_select(0, idx.reshape(-1))
    return flat.view(*idx.shape, *table.shape[1:])


def gather_max(rows: Tensor, idx: Tensor) -> Tensor:
    """``max_j rows_j`` over every point's neighbours, without the (B, K, k, C) tensor.

    One neighbour slot at a time: each step gathers a (B*K, C) block that stays in cache
    and folds it into a running maximum, which measured 2.5x faster on CPU than
    ``gather_rows(...).amax(2)`` (that writes and re-reads the whole edge tensor).
    With autograd recording it falls back to the gather + amax (differentiable).

    Args:
        rows: (B, K, C) features.
        idx: (B, K, k) int64 indices into the K points.

    Returns:
        (B, K, C) per-channel maximum over the neighbours.
    """
    if torch.is_grad_enabled() and rows.requires_grad:
        # eval mode with autograd on (e.g. gradients w.r.t. the input): the plain version
        return max_values(gather_rows(rows, idx), dim=2)
    batch, num_points, channels = rows.shape
    table = rows.reshape(batch * num_points, channels)
    slots = _flat_index(idx).view(batch * num_points, -1).t().contiguous()  # (k, B*K)
    out = table.index_select(0, slots[0])
    for slot in slots[1:]:
        torch.maximum(out, table.index_select(0, slot), out=out)
    return out.view(batch, num_points, channels)


def gather_neighbours(x: Tensor, idx: Tensor) -> Tensor:
    """Neighbour features ``x_j`` for every (point, neighbour) pair, channel-first.

    Args:
        x: (B, C, K) features.
        idx: (B, K, k) int64 indices into the K points.

    Returns:
        (B, C, K, k) gathered features (a permuted view of :func:`gather_rows`).
    """
    return gather_rows(x.transpose(1, 2), idx).permute(0, 3, 1, 2)


def bn_scale_shift(bn: nn.modules.batchnorm._BatchNorm) -> tuple[Tensor, Tensor]:
    """Running-statistics BatchNorm as ``y = s x + b`` per channel (eval mode).

    Args:
        bn: a BatchNorm with running statistics.

    Returns:
        ``(s, b)``: (C,) scale and shift.
    """
    inv = torch.rsqrt(bn.running_var + bn.eps)
    scale = inv if bn.weight is None else bn.weight * inv
    shift = -bn.running_mean * scale
    return scale, shift if bn.bias is None else shift + bn.bias


def _uses_batch_stats(bn: nn.modules.batchnorm._BatchNorm) -> bool:
    return bn.training or bn.running_mean is None


def batch_norm_rows(bn: nn.modules.batchnorm._BatchNorm, rows: Tensor) -> Tensor:
    """Applies any BatchNorm module to a ``(N, C)`` row matrix, as the module itself would.

    ``BatchNorm2d`` insists on 4-d input; on rows (channels last, contiguous) the same
    normalisation avoids permuting a large edge tensor to ``(B, C, K, k)`` and back.

    Args:
        bn: BatchNorm1d/2d module (its mode, buffers and momentum are honoured).
        rows: (N, C) features.

    Returns:
        (N, C) normalised features.
    """
    factor = 0.0
    if bn.training and bn.track_running_stats and bn.num_batches_tracked is not None:
        bn.num_batches_tracked.add_(1)
        factor = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
    return F.batch_norm(rows, bn.running_mean, bn.running_var, bn.weight, bn.bias,
                        _uses_batch_stats(bn), factor, bn.eps)


def _update_running_stats(
    bn: nn.modules.batchnorm._BatchNorm, mean: Tensor, var: Tensor, count: int
) -> None:
    """The running-statistics update ``F.batch_norm`` does, from given batch statistics."""
    if not (bn.training and bn.track_running_stats and bn.running_mean is not None):
        return
    with torch.no_grad():
        bn.num_batches_tracked.add_(1)
        momentum = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
        unbiased = var * (count / max(count - 1, 1))
        bn.running_mean.lerp_(mean.to(bn.running_mean.dtype), momentum)
        bn.running_var.lerp_(unbiased.to(bn.running_var.dtype), momentum)


def edge_conv_naive(
    x: Tensor, idx: Tensor, conv: nn.Conv2d, bn: nn.BatchNorm2d, slope: float = 0.2
) -> Tensor:
    """Reference EdgeConv: the literal ``(B, 2C, K, k)`` edge tensor through conv and BN.

    Args:
        x: (B, C, K) features.
        idx: (B, K, k) neighbour indices.
        conv: the 1x1 ``Conv2d(2C, O)`` on ``[x_j - x_i, x_i]``.
        bn: its ``BatchNorm2d(O)``.
        slope: LeakyReLU negative slope.

    Returns:
        (B, O, K) features.
    """
    neighbours = gather_neighbours(x, idx)  # (B, C, K, k)
    center = x.unsqueeze(-1).expand_as(neighbours)
    edge = torch.cat([neighbours - center, center], dim=1)  # (B, 2C, K, k)
    return F.leaky_relu(bn(conv(edge)), slope).amax(dim=-1)


def factorised_products(rows: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Per-point halves of an edge conv: ``P = A x``, ``Q = (B - A) x`` for ``W = [A | B]``.

    Args:
        rows: (B, K, C) features.
        weight: (O, 2C) edge weight, ``x_j - x_i`` channels first.

    Returns:
        ``(P, Q)``: (B, K, O) each, contiguous.
    """
    channels = rows.shape[-1]
    a, b = weight[:, :channels], weight[:, channels:]
    return rows @ a.t(), rows @ (b - a).t()


def edge_max_eval(p: Tensor, q: Tensor, idx: Tensor, scale: Tensor, shift: Tensor,
                  slope: float) -> Tensor:
    """``max_j LeakyReLU(s (P_j + Q_i) + b)`` without an activated edge tensor (inference).

    Args:
        p: (B, K, O) neighbour half ``P``.
        q: (B, K, O) centre half ``Q``.
        idx: (B, K, k) neighbour indices.
        scale: (O,) folded BatchNorm scale ``s``.
        shift: (O,) folded BatchNorm shift ``b``.
        slope: LeakyReLU negative slope.

    Returns:
        (B, K, O) layer output.
    """
    sign = torch.where(scale >= 0, 1.0, -1.0).to(p.dtype)
    # max of sign * P is max P where s > 0 and -min P where s < 0; |s| restores the scale
    extreme = gather_max(p * sign, idx)
    return F.leaky_relu(torch.addcmul(shift + q * scale, extreme, scale.abs()), slope)


def neighbour_sums_and_extreme(
    p: Tensor, q: Tensor, idx: Tensor, sign: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """The per-point terms of :func:`edge_max_train` (no autograd; pass detached tensors).

    The arg max uses ``max(dim=2)``, several times faster on CPU than ``argmax(dim=2)``
    across the strided neighbour axis (160-220 ms against 30 ms per 32x256x20x64 layer
    here); ties keep the first slot either way. ``T`` is accumulated one neighbour slot at a
    time (a ``(B*K, O)`` ``index_add_`` per slot) instead of expanding ``Q`` to every edge.

    Args:
        p: (B, K, O) neighbour half ``P``.
        q: (B, K, O) centre half ``Q``.
        idx: (B, K, k) neighbour indices.
        sign: optional (O,) +-1 per channel: the extreme is the arg max of ``sign * P``.

    Returns:
        ``(S, T, point)``: (B, K, O) ``S_i = sum_{j in N(i)} P_j``, (B, K, O)
        ``T_j = sum_{i: j in N(i)} Q_i``, and (B, K, O) int64 index (into the K points) of
        the neighbour whose ``sign * P`` is largest, per channel.
    """
    batch, num_points, channels = p.shape
    rows = batch * num_points
    signed = gather_rows(p if sign is None else p * sign, idx)  # (B, K, k, O)
    pick = signed.max(dim=2).indices  # (B, K, O) neighbour slot
    s_sum = signed.sum(dim=2)
    if sign is not None:
        s_sum.mul_(sign)  # exact: sign is +-1
    q_rows = q.reshape(rows, channels)
    t_sum = torch.zeros_like(q_rows)
    for slot in _flat_index(idx).view(rows, -1).t():
        t_sum.index_add_(0, slot, q_rows)
    return s_sum, t_sum.view(batch, num_points, channels), torch.gather(idx, 2, pick)


def edge_max_train(p: Tensor, q: Tensor, idx: Tensor, bn: nn.modules.batchnorm._BatchNorm,
                   slope: float) -> Tensor:
    """``max_j LeakyReLU(BN(P_j + Q_i))`` with batch statistics over all edges, exactly.

    The edge mean and variance are rebuilt from per-point terms: with ``deg_j`` the number
    of edges that use point ``j`` as neighbour, ``S_i = sum_{j in N(i)} P_j`` and
    ``T_j = sum_{i: j in N(i)} Q_i``, ``sum y = sum_j deg_j P_j + k sum_i Q_i`` and
    ``sum y^2 = sum_j deg_j P_j^2 + k sum_i Q_i^2 + 2 sum_i Q_i S_i``. The cross term is
    written so that autograd sees its exact gradients (``S`` for ``Q``, ``T`` for ``P``)
    while ``S`` and ``T`` are computed without graph. The output picks per channel the
    extreme neighbour (max where gamma >= 0, min otherwise), which is the arg max of the
    activated edges, and gathers it with autograd (a (B, K, O) scatter in backward).
    The running statistics are updated as ``F.batch_norm`` would.

    Args:
        p: (B, K, O) neighbour half ``P``.
        q: (B, K, O) centre half ``Q``.
        idx: (B, K, k) neighbour indices.
        bn: the layer's BatchNorm (its affine parameters and running buffers).
        slope: LeakyReLU negative slope.

    Returns:
        (B, K, O) layer output.
    """
    batch, num_points, channels = p.shape
    kk = idx.shape[-1]
    count = batch * num_points * kk
    p, q = at_least_float32(p), at_least_float32(q)
    # shift by detached per-channel means first: the variance is shift invariant and the
    # sums of squares below then do not cancel catastrophically in float32
    pc = p - p.detach().mean(dim=(0, 1))
    qc = q - q.detach().mean(dim=(0, 1))
    flat = _flat_index(idx)
    deg = torch.bincount(flat, minlength=batch * num_points).view(batch, num_points, 1).to(p.dtype)
    gamma = bn.weight if bn.weight is not None else None
    sign = None if gamma is None else torch.where(gamma >= 0, 1.0, -1.0).to(p.dtype)
    with torch.no_grad():
        s_sum, t_sum, point = neighbour_sums_and_extreme(pc.detach(), qc.detach(), idx, sign)
    extreme = torch.gather(pc, 1, point)
    sum_y = (deg * pc).sum(dim=(0, 1)) + kk * qc.sum(dim=(0, 1))
    cross = (qc * s_sum).sum(dim=(0, 1)) + ((pc - pc.detach()) * t_sum).sum(dim=(0, 1))
    sum_y2 = (deg * pc.square()).sum(dim=(0, 1)) + kk * qc.square().sum(dim=(0, 1)) + 2 * cross
    mean_c = sum_y / count
    var = (sum_y2 / count - mean_c.square()).clamp_min(0.0)
    _update_running_stats(
        bn, (mean_c + p.detach().mean(dim=(0, 1)) + q.detach().mean(dim=(0, 1))).detach(),
        var.detach(), count,
    )
    scale = torch.rsqrt(var + bn.eps)
    if gamma is not None:
        scale = scale * gamma
    out = (extreme + qc - mean_c) * scale
    if bn.bias is not None:
        out = out + bn.bias
    return F.leaky_relu(out, slope)
