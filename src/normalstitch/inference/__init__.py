"""Normals for any point cloud: chunked patch set -> network -> streaming stitching.

This is the one inference path: :func:`estimate_normals` (Python API), ``normalstitch.predict``
(CLI) and ``normalstitch.evaluate`` all go through :class:`NormalEstimator`. By concern:

* :mod:`.settings`: the inference block's validator, device and precision policies;
* :mod:`.checkpoint`: the shipped model, reading checkpoints, their errors;
* :mod:`.inputs`: checking an input cloud (shape, NaN/inf, scale, collinear), merging its
  duplicates (and mapping results back to its rows), and its kind;
* :mod:`.estimator`: :class:`NormalEstimator`, the patch -> network -> stitcher loop;
  :class:`NetworkColumns` (the network as a predictor) is in :mod:`normalstitch.predictor`;
* :mod:`.tiles` and :mod:`.tiled`: files larger than memory, :func:`estimate_tiled` (the
  tile plan with halos, the streaming passes over the file, and the prepare / tiles /
  assemble stages whose tiles :mod:`normalstitch.batch_lightning` splits over ranks).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from normalstitch.inference.checkpoint import (
    DEFAULT_CHECKPOINT,
    PRETRAINED_DIR,
    CheckpointError,
    NoDefaultModelError,
    default_checkpoint,
    load_model,
    model_from_checkpoint,
    pretrained_names,
    read_checkpoint,
    resolve_checkpoint,
)
from normalstitch.inference.estimator import InferenceReport, NormalEstimator
from normalstitch.inference.inputs import (
    COLLINEAR_TOLERANCE,
    SMALL_CLOUD_PATCH_SHARE,
    UNIT_SCALE_RANGE,
    input_device,
    validate_cloud,
)
from normalstitch.inference.settings import (
    DEFAULT_BATCH_SIZE,
    PRECISIONS,
    check_inference_settings,
    default_device,
    resolve_device,
    resolve_refine,
)
from normalstitch.inference.tiled import DEFAULT_MAX_POINTS_IN_MEMORY, estimate_tiled
from normalstitch.predictor import NetworkColumns
from normalstitch.stitching.refine_options import RefineOptions

__all__ = [
    "COLLINEAR_TOLERANCE", "DEFAULT_BATCH_SIZE", "DEFAULT_CHECKPOINT",
    "DEFAULT_MAX_POINTS_IN_MEMORY", "PRECISIONS",
    "PRETRAINED_DIR", "SMALL_CLOUD_PATCH_SHARE", "UNIT_SCALE_RANGE", "CheckpointError",
    "InferenceReport", "NetworkColumns", "NoDefaultModelError", "NormalEstimator", "check_inference_settings",
    "default_checkpoint", "estimate_normals", "estimate_tiled", "load_model", "model_from_checkpoint",
    "pretrained_names", "read_checkpoint", "resolve_checkpoint", "resolve_device",
    "resolve_refine", "validate_cloud",
]


def estimate_normals(
    points: Any,
    checkpoint: str | Path | None = None,
    patch_size: int | None = None,
    overlap: float | None = None,
    batch_size: int | None = None,
    device: str | torch.device | None = None,
    strategy: str | None = None,
    refine: str | dict | RefineOptions | None = None,
    orient: str | dict | None = "none",
    return_confidence: bool = False,
    progress: bool = False,
    patch_mode: str | None = None,
) -> Any:
    """Estimates unit normals of a point cloud with a trained patch-stitching model.

    For repeated calls, build a :class:`NormalEstimator` once (``load_model`` reads the
    checkpoint) and call its :meth:`NormalEstimator.estimate`, which takes the same inputs.

    Args:
        points: the cloud(s): an (N, 3) numpy array or torch tensor (any float dtype, any
            device, any unit), a (B, N, 3) batch, a list of clouds, an Open3D
            ``PointCloud``, or this package's :class:`~normalstitch.io.PointCloud` (what
            ``read_point_cloud`` returns). Rows containing NaN/inf are skipped and get NaN normals, so
            the result stays aligned with the input.
        checkpoint: a ``.ckpt`` from ``normalstitch.train``, or the name of a model shipped
            with the package (``"default"``, ``"fast"``, ``"fast_fit"``, ``"fast_net"``, ``"v3"``:
            ``pretrained_names()``); ``None`` uses the default one (a clear error says how to
            get one if none ships).
        patch_size: K points per patch (default: the checkpoint's training patch size).
        overlap: target mean number of patches covering a point, r = M K / N (default: the
            checkpoint's, 12 unless changed).
        batch_size: patches per network call; lower it to bound memory.
        device: where the network runs, ``"cpu"``, ``"cuda"``, ...; default: a tensor
            input's device when it is a GPU, else CUDA when available.
        strategy: ``"mean"`` or ``"select"`` (the paper's); default: the checkpoint's.
        refine: guided refinement, ``"none"`` | ``"plane"`` | ``"jet"`` | ``"auto"`` or a
            mapping of its settings (:class:`RefineOptions`); default: the checkpoint's.
        orient: signs (:mod:`normalstitch.geometry.orient`): ``"none"`` (arbitrary, the
            method is unoriented), ``"up"``, ``"mst"`` (consistent over the surface, closed
            parts outward), ``{"mode": "direction", "direction": (x, y, z)}`` or
            ``{"mode": "viewpoint", "viewpoint": (x, y, z)}`` (a sensor position; the
            origin by default).
        return_confidence: also return the per-point confidence in [0, 1] (how much the
            candidate normals of a point agree; low values mark likely errors).
        progress: show a progress bar (patches done of the planned total, with an ETA).
        patch_mode: ``"euclidean"`` (K nearest neighbours) or ``"geodesic"`` (K closest
            along a kNN graph: patches keep to one sheet of thin walls and nearby parts);
            default: the checkpoint's.

    Returns:
        Normals in the input's kind: (N, 3) float32 numpy for numpy, a float32 tensor on
        the input's device for a tensor, (B, N, 3) for a batch, a list for a list, a copy
        of an Open3D cloud with its normals set, a copy of a ``PointCloud`` with
        ``normals`` set (coordinates, offset and attributes kept: ``write_point_cloud(path,
        out.points, out.normals, like=out)`` writes it with every field). With ``return_confidence``: ``(normals,
        confidence)``, confidence (N,) / (B, N) / a list (for Open3D: a numpy array).
    """
    model = load_model(checkpoint, device=device or input_device(points) or default_device())
    estimator = NormalEstimator(
        model, patch_size=patch_size, overlap=overlap, batch_size=batch_size,
        device=device or input_device(points), strategy=strategy, refine=refine,
        patch_mode=patch_mode,
    )
    return estimator.estimate(points, orient=orient, return_confidence=return_confidence,
                              progress=progress)
