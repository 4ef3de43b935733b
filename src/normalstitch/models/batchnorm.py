"""BatchNorm re-estimation: a trained network's running statistics, recomputed exactly.

A network's BatchNorm running statistics are an exponential average (momentum 0.1) over the
last few dozen training batches, taken while the weights were still moving and with dropout
on. Recomputing them once with the final weights, as a plain average over many training
patches, is the step :func:`torch.optim.swa_utils.update_bn` does after weight averaging.
This module does the same with two differences that matter here:

- only the BatchNorm layers switch to training mode. ``update_bn`` calls ``model.train()``,
  which keeps a frozen backbone in eval mode (:meth:`PatchNet.train`, so it would change
  nothing) and turns dropout on;
- dropout stays off unless asked for (``dropout=True``). With it on, the layers after a
  dropout see a wider spread than they will at inference (the expert branches' second
  BatchNorm: dropout 0.3 before it). Off, the statistics are those of inference.

Layers under the ``skip`` prefixes (the fit heads, which train on the network's features
and carry their own statistics) keep theirs.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import torch
from torch import Tensor, nn

__all__ = ["batchnorm_layers", "recalibrate_batchnorm"]

_BatchNorm = nn.modules.batchnorm._BatchNorm


def batchnorm_layers(net: nn.Module, skip: Sequence[str] = ("fit_head",)) -> dict[str, _BatchNorm]:
    """``{name: layer}`` of the BatchNorm layers with running statistics outside ``skip``.

    Args:
        net: any module.
        skip: name prefixes (``"fit_head"`` skips ``fit_head`` and all under it).

    Returns:
        The layers, in module order.
    """
    def skipped(name: str) -> bool:
        return any(name == p or name.startswith(p + ".") for p in skip)

    return {name: m for name, m in net.named_modules()
            if isinstance(m, _BatchNorm) and m.track_running_stats and not skipped(name)}


def recalibrate_batchnorm(net: nn.Module, batches: Iterable[Tensor], *, dropout: bool = False,
                          skip: Sequence[str] = ("fit_head",), **forward_kwargs) -> int:
    """Recomputes the running statistics of ``net``'s BatchNorm layers from ``batches``.

    Every BatchNorm layer outside ``skip`` forgets its statistics and averages those of
    the batches equally (``momentum=None``, PyTorch's cumulative average); everything else
    runs in eval mode, so nothing but those buffers changes. Modes and momenta are restored
    afterwards, also when a forward pass raises (the statistics are then partial: reload the
    network).

    Args:
        net: the network, called as ``net(batch, **forward_kwargs)``.
        batches: input tensors, e.g. (B, K, 3) training patches; each is one BatchNorm
            batch, so use the training batch size or larger.
        dropout: run dropout layers in training mode too (the statistics training used).
        skip: module-name prefixes whose BatchNorm layers keep their statistics.
        **forward_kwargs: passed to every forward call (e.g. ``fit_head=False``).

    Returns:
        The number of samples (first dimension) seen.

    Raises:
        ValueError: when ``net`` has no BatchNorm layer to recalibrate, or ``batches`` is
            empty (checked before any statistic is reset).
    """
    layers = batchnorm_layers(net, skip)
    if not layers:
        raise ValueError("recalibrate_batchnorm: the network has no BatchNorm layer with running "
                         f"statistics outside {list(skip)}")
    stream = iter(batches)
    first = next(stream, None)
    if first is None:  # checked before anything is reset
        raise ValueError("recalibrate_batchnorm: no batches given")
    modes = {m: m.training for m in net.modules()}
    momenta = {m: m.momentum for m in layers.values()}
    seen = 0
    try:
        net.eval()
        for layer in layers.values():
            layer.reset_running_stats()
            layer.momentum = None
            layer.train()
        if dropout:
            for module in net.modules():
                if isinstance(module, nn.modules.dropout._DropoutNd):
                    module.train()
        with torch.no_grad():
            for batch in itertools.chain([first], stream):
                net(batch, **forward_kwargs)
                seen += int(batch.shape[0])
    finally:
        for layer, momentum in momenta.items():
            layer.momentum = momentum
        for module, mode in modes.items():
            module.training = mode
    return seen
