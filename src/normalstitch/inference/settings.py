"""Inference settings: the checkpoint's inference block, the device and the precision.

One validator (:func:`check_inference_settings`) for every place that reads or writes an
inference block (the estimator, ``export``, the checkpoint loader), and the policies that
turn "not set" / ``"auto"`` into a concrete device and precision.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import torch

from normalstitch.geometry.patch_members import check_patch_mode
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.checks import integer_at_least, positive_number

#: Patches per network call when neither the caller nor the checkpoint says (memory bound:
#: about 64 x K x 1024 floats in the spatial transformer).
DEFAULT_BATCH_SIZE = 64

#: Network precisions of :class:`NormalEstimator`.
PRECISIONS = ("32", "bf16", "auto")


def check_inference_settings(settings: dict[str, Any], where: str = "") -> dict[str, Any]:
    """Validates an inference block (a checkpoint's, or arguments merged over it).

    ``None`` means "not set" and is kept; every other value must be valid, so that ``0``,
    ``63.7`` or ``True`` never silently become a default or get truncated.

    Args:
        settings: any of ``patch_size``, ``overlap``, ``num_patches``, ``batch_size``,
            ``sigma``, ``strategy``, ``precision``, ``qst_points``, ``patch_mode``, ``fit_head``, ``cloud_fit``, ``wide_head`` (``refine`` is checked by
            :class:`RefineOptions`).
        where: prefix for messages, e.g. ``"checkpoint x.ckpt: "``.

    Returns:
        The settings with numbers converted (ints and floats).

    Raises:
        ValueError: naming the setting, its value and what it must be.
    """
    from normalstitch.stitching import STRATEGIES

    out = dict(settings)
    try:
        for key, minimum in (("patch_size", 2), ("num_patches", 1), ("batch_size", 1)):
            if out.get(key) is not None:
                out[key] = integer_at_least(key, out[key], minimum)
        for key in ("overlap", "sigma"):
            if out.get(key) is not None:
                out[key] = positive_number(key, out[key])
        if out.get("qst_points") is not None:
            out["qst_points"] = integer_at_least("qst_points (0 = all K)", out["qst_points"], 0)
        if out.get("strategy") is not None and out["strategy"] not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {out['strategy']!r}")
        if out.get("patch_mode") is not None:
            check_patch_mode(out["patch_mode"])
        if out.get("precision") is not None and str(out["precision"]) not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {out['precision']!r}")
        for key in ("fit_head", "cloud_fit", "wide_head"):
            if out.get(key) is not None and not isinstance(out[key], bool):
                raise ValueError(f"{key} must be true or false, got {out[key]!r}")
    except ValueError as exc:
        raise ValueError(f"{where}{exc}") from None
    return out


def resolve_device(device: str | torch.device | None) -> torch.device:
    """The torch device for ``device`` (None: CUDA when available, else CPU).

    Raises:
        ValueError: an unknown device name, or a CUDA/MPS device this torch cannot use
            (instead of torch's AssertionError deep inside the first transfer).
    """
    if device is None or device == "":
        return default_device()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device={device!r} is not a torch device ({exc}); use 'cpu' or "
                         "'cuda' / 'cuda:N'") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={device!r}, but this torch build has no usable CUDA "
                         "(torch.cuda.is_available() is False); use device='cpu'")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device={device!r}, but only {torch.cuda.device_count()} CUDA "
                         "device(s) exist")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device={device!r}, but MPS is not available here; use device='cpu'")
    return dev


def resolve_precision(requested: str, device: torch.device) -> str:
    """``"auto"`` -> ``"bf16"`` where bfloat16 is native (CUDA with bf16, or a CPU with
    AVX-512 BF16 / AMX), else ``"32"``: emulated bf16 is slower than float32."""
    if requested != "auto":
        return requested
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "32"
    if device.type == "cpu":
        native = getattr(torch.cpu, "_is_avx512_bf16_supported", None)  # private, may vanish
        return "bf16" if native is not None and native() else "32"
    return "32"


def resolve_refine(
    requested: str | dict | RefineOptions | None, saved: dict | None
) -> RefineOptions:
    """The refinement settings of an estimator: ``requested`` over the checkpoint's block.

    Args:
        requested: a mode name, a mapping of :class:`RefineOptions` fields (only those it
            names change), :class:`RefineOptions` (used as it is), or None (the saved ones).
        saved: the checkpoint's ``inference.refine`` block, or None ("none").
    """
    if isinstance(requested, RefineOptions):
        return requested
    base = RefineOptions.from_config(saved)
    if requested is None:
        return base
    if isinstance(requested, str):
        return base.with_mode(requested)
    return RefineOptions.from_config({**asdict(base), **dict(requested)})


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
