"""The whole path from one cloud's patch predictions to its per-point normals.

Both the estimator (``NormalEstimator.predict_variants``) and the validation callback
(``StitchEvalCallback``) feed network outputs chunk by chunk into a :class:`PatchStitcher`,
which owns the three steps between a patch batch and a normal:

1. the candidate score, ``expert weight x distance weight`` (paper Sec. 5), with the
   distance weight :func:`~normalstitch.stitching.weights.distance_weights` of the patch
   point's normalised position;
2. the streaming :class:`~normalstitch.stitching.stitcher.Stitcher` of each requested
   strategy (several strategies share one pass of the network and one score);
3. the guided refinement of :mod:`normalstitch.stitching.refine`, applied to fully
   covered clouds only (a partial pass, e.g. ``fast_dev_run``, scores the raw stitch).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from normalstitch.stitching.refine import IncompleteSupportError, WideFit, refine_normals
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.stitching.result import StitchResult
from normalstitch.stitching.stitcher import STRATEGIES, Stitcher
from normalstitch.stitching.weights import distance_weights

__all__ = ["PatchStitcher"]


class PatchStitcher:
    """Scores, stitches and refines the patch predictions of one cloud.

    Args:
        num_points: size ``N`` of the cloud.
        strategies: the stitching strategies to accumulate (each of :data:`STRATEGIES`),
            all from the same candidates; the first is the default of the methods below.
        sigma: distance-weight standard deviation, relative to the unit patch radius.
        device: where the accumulators live.
        confidence: also accumulate what :meth:`confidence` needs (the ``mean``
            strategy's scatter, added when ``strategies`` lacks it).
        feature_dim: also stitch a per-candidate vector of this width (0: none), the
            score-weighted mean over each point's candidates (:meth:`features`: what a
            cloud fit head on network features reads).

    Attributes:
        seconds: per strategy, wall seconds spent scoring (shared, charged to each) and
            stitching so far, refinement excluded.
    """

    def __init__(
        self,
        num_points: int,
        strategies: Sequence[str] = ("mean",),
        sigma: float = 0.5,
        device: torch.device | str = "cpu",
        confidence: bool = False,
        feature_dim: int = 0,
    ) -> None:
        strategies = [strategies] if isinstance(strategies, str) else list(strategies)
        if not strategies or any(s not in STRATEGIES for s in strategies):
            raise ValueError(f"strategies must be a non-empty list of {STRATEGIES}, "
                             f"got {strategies!r}")
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not sigma > 0:
            raise ValueError(f"sigma must be a number > 0, got {sigma!r}")
        self.sigma = float(sigma)
        self.device = torch.device(device)
        if confidence and "mean" not in strategies:
            strategies.append("mean")  # after the others: the default strategy is unchanged
        self.stitchers = {s: Stitcher(num_points, s, device=self.device)
                          for s in dict.fromkeys(strategies)}
        self.seconds = dict.fromkeys(self.stitchers, 0.0)
        self._results: dict[str, StitchResult] = {}
        if isinstance(feature_dim, bool) or not isinstance(feature_dim, int) or feature_dim < 0:
            raise ValueError(f"feature_dim must be an int >= 0, got {feature_dim!r}")
        self.feature_dim = feature_dim
        # sum of score * vector and sum of score per point (float32: 4 (P + 1) bytes a point)
        self._feature_sums = (torch.zeros(num_points, feature_dim, device=self.device)
                              if feature_dim else None)
        self._feature_weights = (torch.zeros(num_points, device=self.device)
                                 if feature_dim else None)

    @property
    def num_points(self) -> int:
        """Size ``N`` of the cloud."""
        return next(iter(self.stitchers.values())).num_points

    @property
    def strategy(self) -> str:
        """The default (first) strategy."""
        return next(iter(self.stitchers))

    def add(
        self,
        patch_idx: Any,
        normals: torch.Tensor,
        weights: torch.Tensor,
        local_points: torch.Tensor,
        slot_offset: int | None = None,
        features: torch.Tensor | None = None,
    ) -> None:
        """Adds one chunk of patch predictions.

        Args:
            patch_idx: (C, K) int64 indices of the patch points into the cloud.
            normals: (C, K, 3) predicted unit normals.
            weights: (C, K) expert weights of those predictions.
            local_points: (C, K, 3) the patch points in normalised patch coordinates (the
                network's input), for the distance weight.
            slot_offset: flat slot index of the chunk's first candidate (``K`` times the
                index of its first patch in the patch set); None continues after the last
                chunk (right when chunks arrive in order). It decides ``select``'s ties.
            features: (C, K, P) vectors to stitch, required when ``feature_dim`` is P.

        Raises:
            ValueError: bad shapes or indices (from the stitchers and the distance weight).
        """
        if (features is None) != (self._feature_sums is None):
            raise ValueError(f"PatchStitcher(feature_dim={self.feature_dim}): pass features "
                             "to add() exactly when the stitcher was built with a width")
        if features is not None and tuple(features.shape) != (*normals.shape[:2], self.feature_dim):
            raise ValueError(f"features {tuple(features.shape)} must be (C, K, "
                             f"{self.feature_dim}) for normals {tuple(normals.shape)}")
        t0 = time.perf_counter()
        scores = weights.float() * distance_weights(local_points, self.sigma)
        score_s = time.perf_counter() - t0
        for strategy, stitcher in self.stitchers.items():
            t1 = time.perf_counter()
            stitcher.update(patch_idx, normals, scores, slot_offset=slot_offset)
            self.seconds[strategy] += score_s + time.perf_counter() - t1
        if features is not None:
            # after update(), which has checked the indices and the scores
            t1 = time.perf_counter()
            flat = torch.as_tensor(patch_idx, device=self.device).reshape(-1)
            w = scores.reshape(-1).to(self.device)
            self._feature_sums.index_add_(0, flat, features.reshape(flat.shape[0], -1).to(
                self.device, torch.float32) * w[:, None])
            self._feature_weights.index_add_(0, flat, w)
            for strategy in self.stitchers:
                self.seconds[strategy] += time.perf_counter() - t1
        self._results.clear()

    def result(self, strategy: str | None = None) -> StitchResult:
        """The stitch of everything added so far (cached until the next :meth:`add`).

        Args:
            strategy: one of the accumulated strategies (default: the first).
        """
        strategy = self._strategy(strategy)
        if strategy not in self._results:
            t0 = time.perf_counter()
            self._results[strategy] = self.stitchers[strategy].result()
            self.seconds[strategy] += time.perf_counter() - t0
        return self._results[strategy]

    def confidence(self) -> np.ndarray:
        """Per-point agreement of the candidate normals, in [0, 1] (1: all on one axis).

        The same for every strategy: it describes the candidates, not how they were
        combined (:func:`~normalstitch.stitching.mean.agreement_confidence`).

        Returns:
            (N,) float32 numpy, NaN where uncovered.

        Raises:
            ValueError: if neither ``mean`` nor ``confidence=True`` was accumulated.
        """
        if "mean" not in self.stitchers:
            raise ValueError("confidence needs the mean scatter: build the PatchStitcher "
                             "with confidence=True")
        return self.result("mean").confidence.cpu().numpy()

    def features(self) -> np.ndarray:
        """(N, P) float32 numpy: every point's score-weighted mean of its candidates'
        ``features`` (NaN where uncovered or where all its scores are zero).

        Raises:
            ValueError: if the stitcher was built without ``feature_dim``.
        """
        if self._feature_sums is None:
            raise ValueError("features needs a PatchStitcher built with feature_dim > 0")
        w = self._feature_weights
        out = self._feature_sums / torch.where(w > 0, w, torch.nan).unsqueeze(-1)
        return out.cpu().numpy()

    def normals(
        self,
        points: np.ndarray,
        refine: RefineOptions | None = None,
        strategy: str | None = None,
        tree: cKDTree | None = None,
        at: np.ndarray | None = None,
        neighbours: np.ndarray | None = None,
        cloud_fit: Callable[[np.ndarray], np.ndarray] | None = None,
        wide_head: WideFit | None = None,
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """Per-point normals: the stitch, refined where its inputs are complete.

        With every point covered the whole cloud is refined. Otherwise, when ``at`` is
        given and every point of its :func:`~normalstitch.stitching.refine.refine_support`
        is covered, only ``at`` is refined; where those points carry all of their patches
        (a patch set cut to the patches that reach a scored subset, ``patches_reaching``)
        that is exactly what refining the complete stitch gives at ``at``. Else nothing is
        refined (a partial run scores the raw stitch).

        Args:
            points: (N, 3) the cloud the patch indices point into (the refinement's
                neighbourhoods).
            refine: guided refinement settings (None: none).
            strategy: as in :meth:`result`.
            tree: a cKDTree of ``points`` to reuse.
            at: optional (Q,) indices of the points that matter (the scored ones).
            neighbours: optional (Q, k) neighbours of the sorted unique ``at``
                (``refine_support(..., return_neighbours=True)``'s), reused when only
                ``at`` is refined (see :func:`~normalstitch.stitching.refine.refine_normals`).
            wide_head: the learned weights of the refinement's wide fit (see
                :func:`~normalstitch.stitching.refine.refine_normals`); None: hand-set.
            cloud_fit: applied to the stitch before the refinement ((N, 3) -> (N, 3)
                normals: the estimator's cloud fit head). It gets the stitch as it is (NaN
                where uncovered): a partial one (a tile's) must be handled by the function.

        Returns:
            normals: (N, 3) float32 numpy normals (NaN rows where uncovered).
            covered: (N,) bool numpy mask.
            info: ``{"refined_fraction", "refine_s", "cloud_fit_s"}`` (0 when not run).
        """
        result = self.result(strategy)
        normals = result.normals.cpu().numpy()
        covered = result.covered.cpu().numpy()
        info = {"refined_fraction": 0.0, "refine_s": 0.0, "cloud_fit_s": 0.0}
        if cloud_fit is not None:
            t0 = time.perf_counter()
            normals = cloud_fit(normals)
            info["cloud_fit_s"] = time.perf_counter() - t0
        if refine is None or not refine.active:
            return normals, covered, info
        t0 = time.perf_counter()
        if bool(covered.all()):
            normals, fit = refine_normals(points, normals, refine, tree=tree,
                                          wide_head=wide_head)
        elif at is not None and refine.iterations == 1:
            try:  # uncovered points carry NaN normals: refine_normals checks the support
                normals, fit = refine_normals(points, normals, refine, tree=tree, at=at,
                                              neighbours=neighbours, wide_head=wide_head)
            except IncompleteSupportError:
                return normals, covered, info
        else:
            return normals, covered, info
        return normals, covered, {**info, **fit, "refine_s": time.perf_counter() - t0}

    def reset(self) -> None:
        """Forgets every candidate (and the timings)."""
        for stitcher in self.stitchers.values():
            stitcher.reset()
        if self._feature_sums is not None:
            self._feature_sums.zero_()
            self._feature_weights.zero_()
        self.seconds = dict.fromkeys(self.stitchers, 0.0)
        self._results.clear()

    def state(self) -> dict[str, torch.Tensor]:
        """Every stitcher's accumulators, keyed ``"<strategy>/<name>"`` (for all-gathers).

        Raises:
            ValueError: for a stitcher with ``feature_dim`` (its vectors are not carried).
        """
        if self._feature_sums is not None:
            raise ValueError("state() does not carry stitched features (feature_dim > 0)")
        return {f"{s}/{k}": v for s, st in self.stitchers.items() for k, v in st.state().items()}

    def merge_state(self, other: dict[str, torch.Tensor]) -> None:
        """Folds in another :class:`PatchStitcher`'s :meth:`state` (same cloud, strategies).

        Raises:
            ValueError: if the strategies, keys or shapes differ.
        """
        theirs = {s for s in (k.split("/", 1)[0] for k in other)}
        if theirs != set(self.stitchers):
            raise ValueError(f"cannot merge the state of strategies {sorted(theirs)} into "
                             f"one of {sorted(self.stitchers)}")
        for strategy, stitcher in self.stitchers.items():
            prefix = f"{strategy}/"
            stitcher.merge_state({k[len(prefix):]: v for k, v in other.items()
                                  if k.startswith(prefix)})
        self._results.clear()

    def _strategy(self, strategy: str | None) -> str:
        if strategy is None:
            return self.strategy
        if strategy not in self.stitchers:
            raise ValueError(f"strategy {strategy!r} was not accumulated (have "
                             f"{sorted(self.stitchers)})")
        return strategy
