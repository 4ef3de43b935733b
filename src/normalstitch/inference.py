"""Normals for any point cloud: chunked patch set -> network -> streaming stitching.

This is the one inference path: :func:`estimate_normals` (Python API), ``normalstitch.predict``
(CLI) and ``normalstitch.evaluate`` all go through :class:`NormalEstimator`.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from normalstitch.geometry.duplicates import unique_rows
from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.orient import OrientOptions, orient_normals
from normalstitch.geometry.patches import (
    inference_patch_count,
    iter_inference_patches,
    normalize_patches,
)
from normalstitch.stitching import PatchStitcher
from normalstitch.stitching.refine import RefineOptions
from normalstitch.utils.checks import integer_at_least, positive_number, rows_of_three

log = logging.getLogger(__name__)

#: Where the project's trained default model is shipped (inside the package).
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
DEFAULT_CHECKPOINT = PRETRAINED_DIR / "default.ckpt"


#: Clouds whose extent lies outside this range are scaled to unit extent (in float64)
#: before the float32 cast of :func:`validate_cloud`; normals are scale-invariant.
UNIT_SCALE_RANGE = (1e-4, 1e4)

#: Relative off-line spread (90th percentile of distances to the main line, over the
#: extent) at or below which :func:`validate_cloud` calls a cloud collinear.
COLLINEAR_TOLERANCE = 1e-4

#: A patch covering more than this share of the (distinct, finite) cloud is far from what
#: the network was trained on (K=256 of 100k points: 0.26 %); :meth:`NormalEstimator.predict`
#: then warns. Shrinking the patch does not fix it: on the 1,435-point cgal_oni scan the
#: shipped model gave 27.3 degrees at K=256, 26.3 at K=32, an 18-neighbour jet 21.6.
SMALL_CLOUD_PATCH_SHARE = 0.10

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
            ``sigma``, ``strategy``, ``precision``, ``qst_points`` (``refine`` is checked by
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
        if out.get("precision") is not None and str(out["precision"]) not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {out['precision']!r}")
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
        return _default_device()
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


def _resolve_precision(requested: str, device: torch.device) -> str:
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


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or was made for an incompatible configuration."""


class NoDefaultModelError(CheckpointError):
    """``checkpoint=None`` was asked for, but no trained default model ships yet."""


def default_checkpoint() -> Path:
    """Path of the shipped default model.

    Raises:
        NoDefaultModelError: when the package does not contain one yet.
    """
    if not DEFAULT_CHECKPOINT.is_file():
        raise NoDefaultModelError(
            "No default model ships with this version of normalstitch "
            f"(looked for {DEFAULT_CHECKPOINT}). Train one with "
            "`python -m normalstitch.train` (checkpoints land in "
            "<run dir>/checkpoints/) and pass it: estimate_normals(points, checkpoint=PATH) "
            "or `python -m normalstitch.predict input=... output=... ckpt=PATH`."
        )
    return DEFAULT_CHECKPOINT


def load_model(checkpoint: str | Path | None = None, device: str | torch.device = "cpu"):
    """Loads a :class:`~normalstitch.models.module.NormalStitchModule` for inference.

    Args:
        checkpoint: a Lightning checkpoint written by ``normalstitch.train``; ``None`` for the
            shipped default model.
        device: where to put the network.

    Returns:
        The module in eval mode on ``device``.

    Raises:
        CheckpointError: missing, unreadable, or not a normalstitch checkpoint, or made for an
            architecture this version cannot build (the message says which).
    """
    path = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    return model_from_checkpoint(read_checkpoint(path), path).to(device).eval()


def read_checkpoint(path: Path) -> dict:
    """The checkpoint dict of ``path``, with the errors of :func:`load_model`."""
    if path.is_dir():
        raise CheckpointError(
            f"Checkpoint {path} is a directory, not a checkpoint file (pass e.g. "
            f"{path / 'checkpoints' / 'last.ckpt'})."
        )
    if not path.is_file():
        raise CheckpointError(f"Checkpoint {path} does not exist (pass the .ckpt file of a run).")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for damaged files
        raise CheckpointError(
            f"Checkpoint {path} could not be read ({type(exc).__name__}: {exc}); "
            "the file is corrupt or truncated — use another checkpoint (e.g. last.ckpt)."
        ) from exc
    if not isinstance(raw, dict) or "state_dict" not in raw:
        raise CheckpointError(f"{path} is not a Lightning checkpoint (no 'state_dict').")
    return raw


def model_from_checkpoint(raw: dict, path: Path):
    """Builds the module a checkpoint dict describes (``path`` only names it in errors)."""
    from normalstitch.models.module import NormalStitchModule

    hparams = raw.get("hyper_parameters") or {}
    if "net" not in hparams:
        raise CheckpointError(
            f"{path} was not written by normalstitch.train (no 'net' hyper-parameters)."
        )
    try:
        check_inference_settings(dict(hparams.get("inference") or {}))
        RefineOptions.from_config((hparams.get("inference") or {}).get("refine"))
    except (ValueError, TypeError) as exc:  # an edited or foreign block: say so on load
        raise CheckpointError(f"Checkpoint {path}: its inference block is invalid: {exc}") from exc
    # Build from the dict already in memory rather than load_from_checkpoint(path), which
    # would read and unpickle the file a second time.
    try:
        model = NormalStitchModule(**hparams)
    except Exception as exc:
        raise CheckpointError(
            f"Checkpoint {path} could not be turned into a model ({type(exc).__name__}: {exc})."
        ) from exc
    try:
        model.load_state_dict(raw["state_dict"], strict=True)
    except RuntimeError as exc:  # state-dict mismatch: another architecture
        raise CheckpointError(
            f"Checkpoint {path} does not match the architecture it describes "
            f"(net config {hparams.get('net')}): {str(exc).splitlines()[0]}"
        ) from exc
    return model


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
    ) -> None:
        saved = check_inference_settings(
            dict(getattr(model.hparams, "inference", None) or {}),
            "NormalEstimator: the model's saved inference block: ")
        given = check_inference_settings(
            {"patch_size": patch_size, "overlap": overlap, "num_patches": num_patches,
             "batch_size": batch_size, "sigma": sigma, "strategy": strategy,
             "qst_points": qst_points, "precision": precision}, "NormalEstimator: ")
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
        self.precision = _resolve_precision(requested, self.device)
        self.refine = resolve_refine(refine, saved.get("refine"))

    def _predict_patches(self, local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network on (B, K, 3) normalised patches with this estimator's QST subsample
        and precision; returns float32 (B, K, 3) normals and (B, K) expert weights."""
        with torch.autocast(self.device.type, dtype=torch.bfloat16,
                            enabled=self.precision == "bf16"):
            normals, weights = self.model.predict_patches(local, qst_points=self.qst_points)
        # bf16 outputs are re-normalised in float32, so callers always get unit normals
        normals = torch.nn.functional.normalize(normals.float(), dim=-1)
        return normals, weights.float()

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
            return [self.estimate(p, orient, return_confidence, progress) for p in points]
        if _is_open3d_cloud(points):
            return self._estimate_open3d(points, options, return_confidence, progress)
        if getattr(points, "ndim", None) == 3:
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
            variants: ``{name: (strategy, RefineOptions)}``.
            progress: as in :meth:`predict`.
            confidence: fill every report's ``confidence`` (the same array for all).

        Returns:
            ``{name: (normals, report)}``; each report's times are the shared stages
            (patches, network) plus that variant's stitching and refinement.
        """
        if not variants:
            raise ValueError("predict_variants: name at least one variant")
        pts, finite = validate_cloud(points, self.patch_size)
        # exact duplicates: estimate on the distinct points, every copy gets its point's
        # normal (groups larger than K would otherwise fill patches with one position)
        keep, copies = unique_rows(pts)
        if keep is not None:
            pts = pts[keep]
            if pts.shape[0] < self.patch_size:
                raise ValueError(
                    f"The cloud has {pts.shape[0]} distinct finite points, fewer than the "
                    f"patch size {self.patch_size}; pass a smaller patch_size (at most "
                    f"{pts.shape[0]}).")
        n = pts.shape[0]
        if self.patch_size > SMALL_CLOUD_PATCH_SHARE * n:
            warnings.warn(
                f"Each {self.patch_size}-point patch covers {100 * self.patch_size / n:.0f} % "
                f"of this {n}-point cloud; the model was trained on patches of about 0.3 % "
                "of a cloud, so expect lower accuracy (docs/reliability.md, 'Small clouds': "
                "a small-neighbourhood fit, e.g. the jet baseline, may do better here).",
                stacklevel=_caller_stacklevel(),
            )

        # Patches are streamed: only the FPS centres, an (N,) coverage mask and one batch of
        # (C, K) indices exist at a time, so a 10-million-point cloud never holds its whole
        # (M, K) index (about 1 GB); the stitchers keep O(N) state.
        t0 = time.perf_counter()
        tree = build_tree(pts)
        chunks = iter_inference_patches(
            pts, self.patch_size, num_patches=self.num_patches,
            overlap=None if self.num_patches else self.overlap, seed=self.seed, tree=tree,
            chunk_size=self.batch_size,
        )
        patch_s = time.perf_counter() - t0
        planned = inference_patch_count(n, self.patch_size, self.num_patches,
                                        None if self.num_patches else self.overlap)

        stitcher = PatchStitcher(n, [strategy for strategy, _ in variants.values()],
                                 sigma=self.sigma, device="cpu", confidence=confidence)
        net_s = 0.0
        done = 0
        while True:
            t0 = time.perf_counter()
            chunk = next(chunks, None)
            if chunk is None:
                patch_s += time.perf_counter() - t0
                break
            center_chunk, idx_chunk = chunk
            local_chunk, _ = normalize_patches(pts, idx_chunk, center_chunk)
            t1 = time.perf_counter()
            local = torch.as_tensor(local_chunk, device=self.device)
            normals, weights = self._predict_patches(local)
            t2 = time.perf_counter()
            patch_s += t1 - t0
            net_s += t2 - t1
            stitcher.add(torch.as_tensor(idx_chunk), normals.cpu(), weights.cpu(),
                         local.cpu(), slot_offset=done * self.patch_size)
            done += idx_chunk.shape[0]
            if progress is not None:
                progress(done, max(planned, done))

        for strategy in stitcher.stitchers:
            missing = stitcher.result(strategy).num_uncovered
            if missing:
                # iter_inference_patches guarantees coverage; reaching this is a bug, never a
                # reason to hand out a made-up normal.
                raise RuntimeError(f"{missing} points were covered by no patch (internal error).")

        def _to_input_rows(values: np.ndarray) -> np.ndarray:
            """Per distinct finite point -> per input row (copies share, NaN rows NaN)."""
            full = np.full((finite.shape[0], *values.shape[1:]), np.nan, dtype=np.float32)
            full[finite] = values if copies is None else values[copies]
            return full

        per_point_confidence = _to_input_rows(stitcher.confidence()) if confidence else None
        out: dict[str, tuple[np.ndarray, InferenceReport]] = {}
        for name, (strategy, options) in variants.items():
            normals_np, _, info = stitcher.normals(pts, options, strategy, tree=tree)
            full = _to_input_rows(normals_np)
            seconds = {"patches": patch_s, "network": net_s,
                       "stitching": stitcher.seconds[strategy]}
            if options.active:
                seconds["refine"] = info["refine_s"]
            out[name] = (full, InferenceReport(
                num_points=int(finite.shape[0]), num_dropped=int((~finite).sum()),
                patch_size=self.patch_size, num_patches=done,
                overlap=done * self.patch_size / n, seconds=seconds,
                refined_fraction=info["refined_fraction"], confidence=per_point_confidence,
            ))
        return out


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


def _caller_stacklevel() -> int:
    """``stacklevel`` of the first frame outside normalstitch and torch (whose ``no_grad``
    decorators add frames), so a warning names the user's line, not a library's."""
    import sys

    skip = (str(Path(__file__).resolve().parent), str(Path(torch.__file__).resolve().parent))
    frame, level = sys._getframe(1), 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(skip):
        frame, level = frame.f_back, level + 1
    return level


def validate_cloud(points: np.ndarray, patch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Checks a cloud and returns its finite points, centred, as float32.

    Centring happens in float64 so that clouds far from the origin (geo-referenced scans,
    kilometre coordinates) keep their local detail when cast to float32; patches are
    normalised per patch afterwards, so the overall scale does not matter.

    Args:
        points: (N, 3) array-like.
        patch_size: K, the number of points per patch.

    Returns:
        finite_points: (F, 3) float32, centred on their bounding-box centre; scaled to
            unit extent when the extent is outside :data:`UNIT_SCALE_RANGE`.
        finite_mask: (N,) bool, which input rows are kept.
    """
    if isinstance(points, torch.Tensor):
        # numpy has no bfloat16/float16 view of a tensor: widen those (exact) first
        t = points.detach().cpu()
        points = (t.float() if t.is_floating_point() and t.dtype != torch.float64 else t).numpy()
    arr = rows_of_three("points", points)
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"points must be numeric, got dtype {arr.dtype}.")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr).all(axis=1)
    dropped = int((~finite).sum())
    if dropped:
        warnings.warn(
            f"{dropped} of {arr.shape[0]} points have NaN/inf coordinates; they are skipped "
            "and get NaN normals in the output.",
            stacklevel=_caller_stacklevel(),
        )
    pts = arr[finite]
    if pts.shape[0] < patch_size:
        raise ValueError(
            f"The cloud has {pts.shape[0]} finite points, fewer than the patch size "
            f"{patch_size}; pass a smaller patch_size (at most {pts.shape[0]})."
        )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    # halves first: (lo + hi) and (hi - lo) overflow float64 near 1e308
    pts = pts - (lo / 2.0 + hi / 2.0)
    extent = float((hi / 2.0 - lo / 2.0).max()) * 2.0
    if extent == 0.0:
        raise ValueError("All points of the cloud coincide: normals are undefined.")
    if not math.isfinite(extent):
        raise ValueError("The cloud's extent overflows float64 (coordinates near 1e308): "
                         "rescale it first.")
    if not UNIT_SCALE_RANGE[0] <= extent <= UNIT_SCALE_RANGE[1]:
        # Normals do not depend on scale, but float32 does: squared distances overflow
        # above ~1e19 and underflow below ~1e-19, and out there plausible-looking but wrong
        # normals came back. Such clouds are scaled to unit extent in float64 first;
        # ordinary ones are left bit-identical.
        pts = pts / extent
    # Collinear clouds have no surface, so no normal: the spread orthogonal to the main axis
    # is then negligible against the extent.
    sample = pts[:: max(1, pts.shape[0] // 200_000)]
    sv = np.linalg.svd(sample - sample.mean(axis=0), compute_uv=False) / np.sqrt(len(sample))
    if sv[1] <= 1e-6 * sv[0]:
        raise ValueError(
            "The cloud is collinear (all points on one line): normals are undefined."
        )
    # The spectrum above is not robust: one outlier, or jitter of 1e-5, lifts sv[1] above
    # the threshold. Robustly: most points (90 %) within 1e-4 of the extent from one line
    # through the median, along the main axis, also means there is no surface.
    inliers = sample
    for _ in range(2):  # refit on the 90 % closest: outliers tilt a plain least-squares line
        centre = np.median(inliers, axis=0)
        axis = np.linalg.svd(inliers - centre, full_matrices=False)[2][0]
        rel = sample - centre
        off_line = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
        spread = float(np.quantile(off_line, 0.9))
        inliers = sample[off_line <= spread]
    size = float((sample.max(axis=0) - sample.min(axis=0)).max())
    if spread <= COLLINEAR_TOLERANCE * size:
        raise ValueError(
            f"The cloud is (nearly) collinear: 90% of its points lie within {spread:.3g} of "
            f"one line across an extent of {size:.3g} (below {COLLINEAR_TOLERANCE:g} of it); "
            "normals are undefined there. Remove the line-like part or the outliers."
        )
    return pts.astype(np.float32), finite


def _is_open3d_cloud(points: Any) -> bool:
    """Whether ``points`` is an ``open3d.geometry.PointCloud`` (without importing open3d)."""
    kind = type(points)
    return kind.__name__ == "PointCloud" and kind.__module__.startswith("open3d")


def _default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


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
) -> Any:
    """Estimates unit normals of a point cloud with a trained patch-stitching model.

    For repeated calls, build a :class:`NormalEstimator` once (``load_model`` reads the
    checkpoint) and call its :meth:`NormalEstimator.estimate`, which takes the same inputs.

    Args:
        points: the cloud(s): an (N, 3) numpy array or torch tensor (any float dtype, any
            device, any unit), a (B, N, 3) batch, a list of clouds, or an Open3D
            ``PointCloud``. Rows containing NaN/inf are skipped and get NaN normals, so
            the result stays aligned with the input.
        checkpoint: a ``.ckpt`` from ``normalstitch.train``; ``None`` uses the model shipped
            with the package (a clear error says how to get one if none ships).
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

    Returns:
        Normals in the input's kind: (N, 3) float32 numpy for numpy, a float32 tensor on
        the input's device for a tensor, (B, N, 3) for a batch, a list for a list, a copy
        of an Open3D cloud with its normals set. With ``return_confidence``: ``(normals,
        confidence)``, confidence (N,) / (B, N) / a list (for Open3D: a numpy array).
    """
    model = load_model(checkpoint, device=device or _input_device(points) or _default_device())
    estimator = NormalEstimator(
        model, patch_size=patch_size, overlap=overlap, batch_size=batch_size,
        device=device or _input_device(points), strategy=strategy, refine=refine,
    )
    return estimator.estimate(points, orient=orient, return_confidence=return_confidence,
                              progress=progress)


def _input_device(points: Any) -> torch.device | None:
    """A GPU tensor's device (the network then runs there), else None."""
    if isinstance(points, torch.Tensor) and points.device.type != "cpu":
        return points.device
    return None
