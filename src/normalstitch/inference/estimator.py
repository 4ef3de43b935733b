"""The estimator loop: chunked patch set -> network -> :class:`~normalstitch.stitching.PatchStitcher`.

:class:`NormalEstimator` holds a loaded network and its settings; ``predict_variants`` is
the one loop every caller goes through (``estimate_normals``, ``predict``, ``evaluate``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.orient import OrientOptions, orient_normals
from normalstitch.geometry.patch_sampling import normalize_patches
from normalstitch.geometry.patch_sets import inference_patch_count, iter_inference_patches
from normalstitch.inference.inputs import is_open3d_cloud, prepare_cloud
from normalstitch.inference.settings import (
    DEFAULT_BATCH_SIZE,
    check_inference_settings,
    resolve_device,
    resolve_precision,
    resolve_refine,
)
from normalstitch.io.cloud import PointCloud
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.cloud_fit import cloud_fit_normals
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.timing import StageTimer

log = logging.getLogger(__name__)


@dataclass
class InferenceReport:
    """What one :meth:`NormalEstimator.predict` call did and how long each stage took."""

    num_points: int
    num_dropped: int
    patch_size: int
    num_patches: int
    overlap: float
    seconds: dict[str, float] = field(default_factory=dict)
    #: share of points whose normal the guided refinement replaced (0 without refinement)
    refined_fraction: float = 0.0
    #: share of points whose normal the wide fit on noisy regions replaced (0 when off)
    wide_fraction: float = 0.0
    #: (N,) float32 per-point confidence in [0, 1] (NaN rows where the input was not
    #: finite) when it was asked for, else None; see ``PatchStitcher.confidence``
    confidence: np.ndarray | None = field(default=None, repr=False)

    @property
    def ms_per_point(self) -> float:
        """End-to-end milliseconds per input point."""
        return 1000.0 * sum(self.seconds.values()) / max(self.num_points, 1)

    @property
    def ms_per_usable_point(self) -> float:
        """End-to-end milliseconds per finite input point (NaN/inf rows excluded): the
        figure to compare across clouds, e.g. organised frames with many NaN pixels."""
        return 1000.0 * sum(self.seconds.values()) / max(self.num_points - self.num_dropped, 1)


class NormalEstimator:
    """A loaded network plus its inference settings.

    Args:
        model: a :class:`NormalStitchModule` (its ``hparams.inference`` holds the defaults that
            were saved with the checkpoint: patch size, overlap, sigma, strategy).
        patch_size: K; default from the checkpoint.
        overlap: target r = M K / N; default from the checkpoint.
        num_patches: M directly (overrides ``overlap``).
        batch_size: patches per network call; bounds memory.
        sigma: distance-weight bandwidth in normalised patch units (patch radius 1).
        strategy: ``"select"`` (the paper) or ``"mean"`` (sign-aligned weighted mean);
            default from the checkpoint.
        refine: guided refinement after stitching (:mod:`normalstitch.stitching.refine`):
            a mode name (``"none"``, ``"plane"``, ``"jet"``, ``"auto"``), a mapping of
            :class:`RefineOptions` fields, or :class:`RefineOptions`; a name or mapping
            overrides only what it names of the checkpoint's ``refine`` block ("none"
            when the checkpoint has none).
        device: torch device.
        seed: seeds farthest point sampling, so repeated calls give the same normals.
        qst_points: points of each patch the spatial transformer looks at (an evenly strided
            subsample; the QST predicts one rotation per patch and is about half of the
            network's cost). ``0`` means all K; default from the checkpoint (all).
        precision: ``"32"`` (float32), ``"bf16"`` (bfloat16 autocast; faster on CPUs with
            AMX/AVX-512 BF16 and recent GPUs, not bit-exact) or ``"auto"`` (bf16 only where
            the hardware runs it natively); default from the checkpoint ("32").
            Both approximations were measured on validation data (docs/stitching.md).
        patch_mode: ``"euclidean"`` (K nearest neighbours, the paper) or ``"geodesic"``
            (K closest along a kNN graph, so patches keep to one sheet of thin parts);
            default from the checkpoint (euclidean).
        fit_head: for a network with a fit head (``model.net.fit_head``), False stitches
            the network's own normals instead of the head's (the ablation); default from the
            checkpoint (True). No effect on a network without one.
        cloud_fit: for a checkpoint with a cloud fit head (``normalstitch.export
            --cloud-fit``), False skips it: the stitch goes straight to the refinement (the
            ablation); default from the checkpoint (True). No effect without one.
        wide_head: for a checkpoint with a wide fit head (``normalstitch.export
            --wide-head``), False runs the refinement's wide fit with its hand-set weights
            instead of the learned ones (the ablation); default from the checkpoint (True).
            No effect without one, or where the refinement runs no wide fit.
    """

    def __init__(
        self,
        model,
        patch_size: int | None = None,
        overlap: float | None = None,
        num_patches: int | None = None,
        batch_size: int | None = None,
        sigma: float | None = None,
        strategy: str | None = None,
        device: str | torch.device | None = None,
        seed: int = 0,
        qst_points: int | None = None,
        precision: str | None = None,
        refine: str | dict | RefineOptions | None = None,
        patch_mode: str | None = None,
        fit_head: bool | None = None,
        cloud_fit: bool | None = None,
        wide_head: bool | None = None,
    ) -> None:
        saved = check_inference_settings(
            dict(getattr(model.hparams, "inference", None) or {}),
            "NormalEstimator: the model's saved inference block: ")
        given = check_inference_settings(
            {"patch_size": patch_size, "overlap": overlap, "num_patches": num_patches,
             "batch_size": batch_size, "sigma": sigma, "strategy": strategy,
             "qst_points": qst_points, "precision": precision, "patch_mode": patch_mode,
             "fit_head": fit_head, "cloud_fit": cloud_fit, "wide_head": wide_head},
            "NormalEstimator: ")
        # None = "the checkpoint's"; a checkpoint made by normalstitch.train saves every
        # key but batch_size (which is not a property of the model)
        settings = {**saved, **{k: v for k, v in given.items() if v is not None}}
        missing = [k for k in ("patch_size", "overlap", "sigma", "strategy") if settings.get(k) is None]
        if missing:
            raise ValueError(
                f"NormalEstimator: the model saves no inference default for {missing} and "
                "none was passed; pass them (e.g. patch_size=256, overlap=12, sigma=0.5, "
                "strategy='mean')")
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.patch_size = settings["patch_size"]
        self.num_patches = settings.get("num_patches")
        self.overlap = settings["overlap"]
        self.batch_size = settings.get("batch_size") or DEFAULT_BATCH_SIZE
        self.sigma = settings["sigma"]
        self.strategy = settings["strategy"]
        self.seed = seed
        self.qst_points = settings.get("qst_points") or None  # None (and 0): all K points
        requested = str(settings.get("precision") or "32")
        #: the precision in use: "auto" resolves to bf16 only where the hardware has it
        self.precision = resolve_precision(requested, self.device)
        self.refine = resolve_refine(refine, saved.get("refine"))
        #: how patch members are gathered; checkpoints older than the option: euclidean
        self.patch_mode = settings.get("patch_mode") or "euclidean"
        #: a network with a fit head stitches the head's normals unless this is False
        self.fit_head = settings.get("fit_head") is not False
        #: the checkpoint's cloud fit head, unless switched off (None: no cloud fit)
        head = getattr(model, "cloud_fit", None)
        self.cloud_fit = head if settings.get("cloud_fit") is not False else None
        #: the checkpoint's wide fit head (learned weights of the refinement's wide fit),
        #: unless switched off (None: the hand-set weights)
        wide = getattr(model, "wide_head", None)
        self.wide_head = wide if settings.get("wide_head") is not False else None

    @property
    def stitch_features(self) -> bool:
        """Whether the stitch carries the network's features (projected): for a cloud fit
        head on them."""
        return bool(getattr(self.cloud_fit, "reads_network", False))

    @classmethod
    def from_config(cls, model, cfg: Any) -> NormalEstimator:
        """The estimator of a ``predict`` / ``evaluate`` config (their shared inference keys:
        ``patch_size overlap num_patches batch_size sigma strategy device seed qst_points
        precision fit_head cloud_fit wide_head patch_mode refine``; missing or null keys mean the
        checkpoint's)."""
        from normalstitch.utils.config import to_plain

        get = cfg.get
        return cls(model, patch_size=get("patch_size"), overlap=get("overlap"),
                   num_patches=get("num_patches"), batch_size=get("batch_size"),
                   sigma=get("sigma"), strategy=get("strategy"), device=get("device"),
                   seed=get("seed") or 0, qst_points=get("qst_points"),
                   precision=get("precision"), fit_head=get("fit_head"),
                   cloud_fit=get("cloud_fit"), wide_head=get("wide_head"),
                   patch_mode=get("patch_mode"), refine=to_plain(get("refine")))

    def _predict_patches(self, local: torch.Tensor, features: bool = False
                         ) -> tuple[torch.Tensor, ...]:
        """The network on (B, K, 3) normalised patches with this estimator's QST subsample
        and precision; returns float32 (B, K, 3) normals and (B, K) expert weights, and with
        ``features`` the cloud fit head's (B, K, P) float32 CPU projections of the
        network's per-point features (what the stitch carries for it)."""
        with torch.autocast(self.device.type, dtype=torch.bfloat16,
                            enabled=self.precision == "bf16"):
            extra = {"features": True} if features else {}  # stand-in models lack the key
            out = self.model.predict_patches(local, qst_points=self.qst_points,
                                             fit_head=self.fit_head, **extra)
        normals, weights = out[0], out[1]
        # bf16 outputs are re-normalised in float32, so callers always get unit normals
        normals = torch.nn.functional.normalize(normals.float(), dim=-1)
        if not features:
            return normals, weights.float()
        with torch.inference_mode():
            projected = self.cloud_fit.cpu().project(out[2].float().cpu())
        return normals, weights.float(), projected

    def predict(
        self, points: np.ndarray, progress: Callable[[int, int], None] | None = None,
        return_confidence: bool = False,
    ) -> tuple[np.ndarray, InferenceReport] | tuple[np.ndarray, np.ndarray, InferenceReport]:
        """Estimates unoriented unit normals for every point of a cloud.

        Args:
            points: (N, 3) coordinates, any float dtype and any scale. Rows with NaN/inf are
                dropped before estimation and get NaN normals, so the output stays aligned
                with the input.
            progress: called after each chunk as ``progress(done, total)``: patches finished
                and the patches planned (the FPS count ``M``, known ahead; the few
                coverage patches after it raise ``total`` to ``done``).
            return_confidence: also return the per-point confidence: how much the
                candidate normals of the patches covering a point agree, in [0, 1]
                (low values mark likely errors; docs/stitching.md "Confidence").

        Returns:
            normals: (N, 3) float32 unit normals (NaN rows where the input row was not finite).
            confidence: (N,) float32, only with ``return_confidence``.
            report: sizes and per-stage timings.

        Raises:
            ValueError: wrong shape, fewer finite points than the patch size, or a cloud whose
                points are all (nearly) on one line or one point, where normals are undefined.
        """
        out = self.predict_variants(points, {"": (self.strategy, self.refine)}, progress,
                                    confidence=return_confidence)
        normals, report = out[""]
        if return_confidence:
            return normals, report.confidence, report
        return normals, report

    def estimate(
        self,
        points: Any,
        orient: str | dict | None = "none",
        return_confidence: bool = False,
        progress: bool = False,
    ) -> Any:
        """Normals for a cloud, a batch or a list of clouds, in the kind of the input.

        What :func:`estimate_normals` does with an already loaded model: see there for
        the accepted inputs and what comes back. Each cloud of a batch or list is
        estimated on its own (its own patch set), one after the other.
        """
        options = OrientOptions.from_config(orient)  # a bad mode fails before the work
        if isinstance(points, (list, tuple)):
            if points and all(np.ndim(p) == 1 and len(p) == 3 for p in points):
                raise ValueError(
                    "estimate() got a list of 3-number rows, which reads as a list of clouds "
                    "of one point each; pass one cloud as an array: np.asarray(points) "
                    "(a list of clouds is a list of (N, 3) arrays).")
            return [self.estimate(p, orient, return_confidence, progress) for p in points]
        if is_open3d_cloud(points):
            return self._estimate_open3d(points, options, return_confidence, progress)
        if isinstance(points, PointCloud):
            return self._estimate_cloud(points, options, return_confidence, progress)
        if getattr(points, "ndim", None) == 3:
            if points.shape[0] == 0:
                raise ValueError(f"estimate() got an empty batch of clouds, shape "
                                 f"{tuple(points.shape)}; pass (B, N, 3) with B >= 1.")
            results = [self.estimate(p, orient, return_confidence, progress) for p in points]
            stack = torch.stack if isinstance(points, torch.Tensor) else np.stack
            if return_confidence:
                return stack([r[0] for r in results]), stack([r[1] for r in results])
            return stack(results)
        normals, confidence = self._estimate_array(points, options, progress, return_confidence)
        if isinstance(points, torch.Tensor):
            normals = torch.from_numpy(normals).to(points.device)
            if return_confidence:
                confidence = torch.from_numpy(confidence).to(points.device)
        return (normals, confidence) if return_confidence else normals

    def _estimate_array(
        self, points: Any, options: OrientOptions, progress: bool, with_confidence: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(N, 3) array-like -> float32 numpy normals (N, 3) and, when asked, the
        confidence (N,) (else None: a ``select`` stitch then skips the mean scatter)."""
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(desc="normalstitch", unit="patch", total=None)

        def _update(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        try:
            result = self.predict(points, progress=_update if bar is not None else None,
                                  return_confidence=with_confidence)
            normals, report = result[0], result[-1]  # the confidence rides in the report
        finally:
            if bar is not None:
                bar.close()
        log.info(
            "estimated %d normals with %d patches (r=%.1f) in %.2f ms/point",
            report.num_points, report.num_patches, report.overlap, report.ms_per_point,
        )
        if options.mode != "none":
            if isinstance(points, torch.Tensor):
                points = points.detach().cpu().double().numpy()
            normals = orient_normals(np.asarray(points, dtype=np.float64), normals, options)
        return normals, report.confidence

    def _estimate_open3d(self, cloud: Any, options: OrientOptions, return_confidence: bool,
                         progress: bool) -> Any:
        """An Open3D ``PointCloud`` -> a copy with its normals set (and the confidence)."""
        import copy

        import open3d as o3d

        normals, confidence = self._estimate_array(np.asarray(cloud.points), options, progress,
                                                   return_confidence)
        out = copy.deepcopy(cloud)
        out.normals = o3d.utility.Vector3dVector(normals.astype(np.float64))
        return (out, confidence) if return_confidence else out

    def _estimate_cloud(self, cloud: PointCloud, options: OrientOptions, return_confidence: bool,
                        progress: bool) -> Any:
        """A :class:`~normalstitch.io.PointCloud` (e.g. from ``read_point_cloud``) -> a copy
        with ``normals`` set, its coordinates, offset and file record (attributes) kept, so
        ``write_point_cloud(path, out.points, out.normals, like=out)`` writes it back."""
        import dataclasses

        # orientation works in the file's own frame (a viewpoint is given in it)
        normals, confidence = self._estimate_array(cloud.points, OrientOptions(), progress,
                                                   return_confidence)
        if options.mode != "none":
            normals = orient_normals(cloud.absolute_points(), normals, options)
        out = dataclasses.replace(cloud, normals=normals)
        return (out, confidence) if return_confidence else out

    @torch.inference_mode()
    def predict_variants(
        self,
        points: np.ndarray,
        variants: dict[str, tuple[str, RefineOptions]],
        progress: Callable[[int, int], None] | None = None,
        confidence: bool = False,
    ) -> dict[str, tuple[np.ndarray, InferenceReport]]:
        """Several stitching/refinement variants of one cloud from a single network pass.

        The patch set and the network run once; every distinct strategy gets its own
        streaming stitcher and every variant its own refinement (how ``evaluate`` compares
        ``select``, ``mean`` and the refinements on exactly the same predictions).

        Args:
            points: as in :meth:`predict`.
            variants: ``{name: (strategy, RefineOptions)}``, or ``(strategy, RefineOptions,
                False)`` for a variant without the cloud fit head.
            progress: as in :meth:`predict`.
            confidence: fill every report's ``confidence`` (the same array for all).

        Returns:
            ``{name: (normals, report)}``; each report's times are the shared stages
            (patches, network) plus that variant's stitching and refinement.
        """
        if not variants:
            raise ValueError("predict_variants: name at least one variant")
        cloud = prepare_cloud(points, self.patch_size)
        pts, n = cloud.points, cloud.points.shape[0]

        # Patches are streamed: only the FPS centres, an (N,) coverage mask and one batch of
        # (C, K) indices exist at a time, so a 10-million-point cloud never holds its whole
        # (M, K) index (about 1 GB); the stitchers keep O(N) state.
        timer = StageTimer(self.device)
        with timer("patches"):
            tree = build_tree(pts)
            chunks = iter_inference_patches(
                pts, self.patch_size, num_patches=self.num_patches,
                overlap=None if self.num_patches else self.overlap, seed=self.seed, tree=tree,
                chunk_size=self.batch_size, patch_mode=self.patch_mode,
            )
        planned = inference_patch_count(n, self.patch_size, self.num_patches,
                                        None if self.num_patches else self.overlap)

        # the cloud fit head reads the stitch's confidence (the mean scatter)
        stitcher = PatchStitcher(n, [spec[0] for spec in variants.values()],
                                 sigma=self.sigma, device="cpu",
                                 confidence=confidence or self.cloud_fit is not None,
                                 feature_dim=self.cloud_fit.projected_dim if self.stitch_features else 0)
        done = 0
        while True:
            with timer("patches"):  # FPS/kNN of the next chunk happen lazily, in next()
                chunk = next(chunks, None)
                if chunk is None:
                    break
                center_chunk, idx_chunk = chunk
                local_chunk, _ = normalize_patches(pts, idx_chunk, center_chunk)
            with timer("network"):  # includes the copy to the device
                local = torch.as_tensor(local_chunk, device=self.device)
                # (called with one argument when there are no features to stitch, as
                # subclasses that wrap the network expect)
                normals, weights, *projected = (self._predict_patches(local, True)
                                                if self.stitch_features else self._predict_patches(local))
            stitcher.add(torch.as_tensor(idx_chunk), normals.cpu(), weights.cpu(),
                         local.cpu(), slot_offset=done * self.patch_size,
                         features=projected[0] if projected else None)
            done += idx_chunk.shape[0]
            if progress is not None:
                progress(done, max(planned, done))

        for strategy in stitcher.stitchers:
            missing = stitcher.result(strategy).num_uncovered
            if missing:
                # iter_inference_patches guarantees coverage; reaching this is a bug, never a
                # reason to hand out a made-up normal.
                raise RuntimeError(f"{missing} points were covered by no patch (internal error).")

        per_point_confidence = cloud.to_input_rows(stitcher.confidence()) if confidence else None
        out: dict[str, tuple[np.ndarray, InferenceReport]] = {}
        # the cloud fit head, once per strategy however many variants refine its output:
        # {strategy: (normals, seconds)}
        fitted: dict[str, tuple[np.ndarray, float]] = {}

        def fit_of(strategy: str) -> Callable[[np.ndarray], np.ndarray]:
            def fit(normals: np.ndarray) -> np.ndarray:
                if strategy not in fitted:
                    t0 = time.perf_counter()
                    inputs = stitcher.features() if self.stitch_features else stitcher.confidence()
                    head_normals = cloud_fit_normals(self.cloud_fit.cpu(), pts, normals,
                                                     inputs, tree=tree)
                    fitted[strategy] = (head_normals, time.perf_counter() - t0)
                return fitted[strategy][0]
            return fit

        for name, (strategy, options, *fit) in variants.items():
            use = self.cloud_fit is not None and (not fit or fit[0])
            normals_np, _, info = stitcher.normals(pts, options, strategy, tree=tree,
                                                   cloud_fit=fit_of(strategy) if use else None,
                                                   wide_head=self.wide_head)
            full = cloud.to_input_rows(normals_np)
            seconds = {"patches": timer.seconds["patches"],
                       "network": timer.seconds.get("network", 0.0),
                       "stitching": stitcher.seconds[strategy]}
            if use:  # the head's own time, also for the variants that reuse its output
                seconds["cloud_fit"] = fitted[strategy][1]
            if options.active:
                seconds["refine"] = info["refine_s"]
            out[name] = (full, InferenceReport(
                num_points=int(cloud.finite.shape[0]), num_dropped=int((~cloud.finite).sum()),
                patch_size=self.patch_size, num_patches=done,
                overlap=done * self.patch_size / n, seconds=seconds,
                refined_fraction=info["refined_fraction"],
                wide_fraction=info.get("wide_fraction", 0.0), confidence=per_point_confidence,
            ))
        return out

