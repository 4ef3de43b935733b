"""Torch datasets over lists of :class:`~normalstitch.data.shapes.Shape`.

Both datasets return whole batches from ``__getitem__`` (use ``DataLoader(batch_size=None)``)
so patches are extracted vectorised, one kNN query per shape per batch, never one Python
call per patch.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch.utils.data import Dataset, Sampler

from normalstitch.data.shapes import Shape
from normalstitch.geometry import (
    InferencePatches,
    build_inference_patches,
    build_tree,
    normalize_patches,
    patches_reaching,
    sample_training_patches,
)
from normalstitch.stitching.refine import refine_support
from normalstitch.stitching.refine_options import RefineOptions

__all__ = [
    "EpochBatchSampler",
    "InferencePatchDataset",
    "TrainPatchDataset",
    "build_patch_sets",
    "check_shapes",
    "scored_subset",
]


def check_shapes(shapes: Sequence[Shape], patch_size: int, what: str) -> None:
    """Raise ``ValueError`` naming the first shape with fewer points than ``patch_size``."""
    if len(shapes) == 0:
        raise ValueError(f"{what}: the source returned no shapes")
    for s in shapes:
        if s.points.shape[0] < patch_size:
            raise ValueError(
                f"{what}: shape {s.name!r} has N={s.points.shape[0]} points, fewer than the "
                f"patch size K={patch_size}; lower data.patch_size or sample more points"
            )


def build_patch_sets(
    shapes: Sequence[Shape],
    patch_size: int,
    num_patches: int | None,
    overlap: float | None,
    seed: int,
    patch_mode: str = "euclidean",
) -> list[InferencePatches]:
    """One complete-coverage inference patch set per shape (seeded by ``seed``)."""
    return [
        build_inference_patches(s.points, patch_size, num_patches=num_patches,
                                overlap=overlap, seed=seed, patch_mode=patch_mode)
        for s in shapes
    ]


def scored_subset(
    shape: Shape, sets: Sequence[InferencePatches], count: int, refine: RefineOptions,
    seed: int | Sequence[int],
) -> tuple[Shape, list[InferencePatches]]:
    """A shape scored on ``count`` of its evaluation points, with only the patches they need.

    The points are drawn without replacement (seeded). Each patch set is cut to the patches
    that reach the points' refinement support (:func:`~normalstitch.stitching.refine.
    refine_support` with ``refine``; the points themselves when refinement is off), so
    stitching and refining give at the kept points exactly what the complete set gives:
    the score is the full-cloud score of a random sample of its points, at a fraction of
    the network's cost.

    Args:
        shape: the evaluation shape (its ``eval_idx`` are the candidates).
        sets: its complete patch sets (one per patch count).
        count: evaluation points to keep; at least the shape's own count keeps all.
        refine: the refinement the scores are stitched with.
        seed: seed of the draw (anything ``numpy.random.default_rng`` takes).

    Returns:
        The shape with the kept ``eval_idx`` (sorted) and the cut patch sets; the inputs
        unchanged when nothing is dropped.
    """
    eval_idx = np.asarray(shape.eval_idx)
    if count >= len(eval_idx):
        return shape, list(sets)
    keep = np.sort(np.random.default_rng(seed).choice(eval_idx, size=count, replace=False))
    needed = np.zeros(len(shape.points), dtype=bool)
    needed[refine_support(shape.points, keep, refine)] = True
    return replace(shape, eval_idx=keep), [patches_reaching(ps, needed) for ps in sets]


class EpochBatchSampler(Sampler):
    """Yields ``(epoch, batch)`` keys so every batch is a pure function of its key.

    Lightning calls :meth:`set_epoch` on a loader's sampler before each epoch; passing the
    epoch inside the key (rather than in dataset state) keeps draws reproducible and
    identical for any ``num_workers``, including persistent workers.

    Args:
        num_batches: batches per epoch.
    """

    def __init__(self, num_batches: int) -> None:
        self.num_batches = num_batches
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose batches the next iteration yields."""
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        """Yield ``(epoch, batch_index)`` for every batch of the current epoch.

        A generator: the epoch is read at the first batch, not when the iterator is made.
        On a resume Lightning makes the loader's iterator *before* it calls
        :meth:`set_epoch`; an eager key list replayed epoch 0's batches in the first resumed
        epoch (tests: the in-process crash/resume run ends bit-identical to an uninterrupted
        one; the slow SIGKILL test still saves every checkpoint).
        """
        epoch = self.epoch  # runs at the first next(), after any set_epoch
        for b in range(self.num_batches):
            yield epoch, b

    def __len__(self) -> int:
        """Batches per epoch."""
        return self.num_batches


class TrainPatchDataset(Dataset):
    """Fresh random training patches every epoch.

    An epoch holds ``patches_per_shape`` patches of every shape (or, given a sequence, that
    many of each shape in turn), shuffled across shapes and cut into batches of
    ``batch_size`` (a final partial batch is dropped when at least one full batch exists,
    so BatchNorm never sees a batch of one). Batch ``b`` of epoch ``e``
    is drawn with ``numpy.random.default_rng([seed, e, b])``, so runs are reproducible and
    independent of the number of workers.

    Args:
        shapes: training shapes (each with at least ``patch_size`` points).
        patch_size: ``K``.
        patches_per_shape: patches drawn per shape per epoch: one count for every shape, or
            one count per shape (e.g. more patches of the noisy clouds).
        batch_size: ``B``.
        augment_rotation: rotate each patch (points and normals) uniformly at random.
        seed: base seed.
    """

    def __init__(
        self,
        shapes: Sequence[Shape],
        patch_size: int,
        patches_per_shape: int | Sequence[int],
        batch_size: int,
        augment_rotation: bool = False,
        seed: int = 0,
    ) -> None:
        check_shapes(shapes, patch_size, "TrainPatchDataset")
        self.shapes = list(shapes)
        counts = np.asarray(patches_per_shape)
        if counts.ndim == 0:
            counts = np.full(len(self.shapes), counts)
        if (counts.shape != (len(self.shapes),) or counts.dtype.kind not in "iu"
                or (counts < 1).any() or batch_size < 1):
            raise ValueError(
                f"TrainPatchDataset: patches_per_shape ({patches_per_shape}) must be one int or "
                f"one per shape ({len(self.shapes)}), each >= 1, and batch_size ({batch_size}) "
                ">= 1"
            )
        self.patch_size = patch_size
        # (S,) patches of each shape per epoch
        self.patches_per_shape = counts.astype(np.int64)
        self.batch_size = batch_size
        self.augment_rotation = augment_rotation
        self.seed = seed
        total = int(self.patches_per_shape.sum())
        self.num_batches = max(1, total // batch_size)
        self._trees: dict[int, cKDTree] = {}
        self._plan: tuple[int, np.ndarray] | None = None

    def __getstate__(self) -> dict[str, Any]:
        # trees and plans are rebuilt lazily in each worker instead of being pickled over
        state = self.__dict__.copy()
        state["_trees"], state["_plan"] = {}, None
        return state

    def __len__(self) -> int:
        """Batches per epoch."""
        return self.num_batches

    def sampler(self) -> EpochBatchSampler:
        """The matching sampler of ``(epoch, batch)`` keys."""
        return EpochBatchSampler(self.num_batches)

    def _tree(self, i: int) -> cKDTree:
        if i not in self._trees:
            self._trees[i] = build_tree(self.shapes[i].points)
        return self._trees[i]

    def _epoch_plan(self, epoch: int) -> np.ndarray:
        """(sum of patches_per_shape,) shuffled shape ids of one epoch (cached per epoch)."""
        if self._plan is None or self._plan[0] != epoch:
            ids = np.repeat(np.arange(len(self.shapes)), self.patches_per_shape)
            np.random.default_rng([self.seed, epoch]).shuffle(ids)
            self._plan = (epoch, ids)
        return self._plan[1]

    def __getitem__(self, key: tuple[int, int] | int) -> dict[str, torch.Tensor]:
        """One batch ``{"points": (B, K, 3), "normals": (B, K, 3)}`` float32 tensors."""
        epoch, b = key if isinstance(key, tuple) else (0, int(key))
        if not 0 <= b < self.num_batches:
            raise IndexError(f"batch {b} out of range [0, {self.num_batches})")
        ids = self._epoch_plan(epoch)[b * self.batch_size : (b + 1) * self.batch_size]
        rng = np.random.default_rng([self.seed, epoch, b])
        shape_ids, counts = np.unique(ids, return_counts=True)
        parts = [
            sample_training_patches(
                self.shapes[i].points, self.shapes[i].normals, int(c), self.patch_size, rng,
                tree=self._tree(int(i)), rotate=self.augment_rotation,
            )
            for i, c in zip(shape_ids, counts)
        ]
        # shapes are grouped after np.unique; shuffle so a batch is not sorted by shape
        order = rng.permutation(len(ids))
        return {
            key_: torch.from_numpy(np.concatenate([p[key_] for p in parts])[order])
            for key_ in ("points", "normals")
        }


class InferencePatchDataset(Dataset):
    """Every patch of every shape's patch set(s) exactly once, in fixed order, batched.

    With one patch set per shape (a sequence), batches are cut from the patches in shape
    order. With several sets per shape (a mapping ``count -> one set per shape``, as built
    for ``data.val_num_patches``), each batch also carries ``set_id`` (B,) int64, the
    position of the set's key in the mapping, and the sets are interleaved in proportion to
    their sizes: patch ``j`` of a set with ``T`` patches sits at ``(j + 0.5) / T`` of the
    epoch. So every batch samples every set (``fast_dev_run`` and ``limit_val_batches`` see
    all of them), while each set's patches keep their order and appear exactly once.

    Args:
        shapes: the shapes.
        patch_sets: one :class:`InferencePatches` per shape, or a mapping from a label (the
            patch count) to one such list per shape.
        batch_size: patches per batch (the last batch may be smaller).
    """

    def __init__(
        self,
        shapes: Sequence[Shape],
        patch_sets: Sequence[InferencePatches] | Mapping[Any, Sequence[InferencePatches]],
        batch_size: int,
    ) -> None:
        self.multi_set = isinstance(patch_sets, Mapping)
        sets = [list(v) for v in patch_sets.values()] if self.multi_set else [list(patch_sets)]
        if not sets:
            raise ValueError("InferencePatchDataset: the mapping of patch sets is empty")
        for ps in sets:
            if len(shapes) != len(ps):
                raise ValueError(
                    f"InferencePatchDataset: {len(shapes)} shapes but {len(ps)} patch sets"
                )
        if batch_size < 1:
            raise ValueError(f"InferencePatchDataset: batch_size must be >= 1, got {batch_size}")
        self.shapes = list(shapes)
        self.sets = sets
        self.patch_sets = sets[0]
        self.batch_size = batch_size
        # (S, num_shapes) patches per set and shape; the flat index g runs set-major, then
        # shape, then patch row, so sorting a batch's g groups it by (set, shape) in order.
        counts = np.array([[ps.num_patches for ps in s] for s in sets], np.int64)
        flat = counts.ravel()
        group = np.repeat(np.arange(flat.size, dtype=np.int64), flat)
        self._set_of, self._shape_of = np.divmod(group, len(self.shapes))
        self._row_of = np.arange(flat.sum(), dtype=np.int64) - np.repeat(
            np.cumsum(flat) - flat, flat
        )
        per_set = counts.sum(1)
        pos = np.arange(flat.sum(), dtype=np.int64) - np.repeat(
            np.cumsum(per_set) - per_set, per_set
        )
        frac = (pos + 0.5) / per_set[self._set_of]
        # interleave the sets by relative position; ties go to the lower set id
        self._order = np.lexsort((self._set_of, frac)) if len(sets) > 1 else np.arange(pos.size)

    def __len__(self) -> int:
        """Number of batches."""
        return -(-self._order.size // self.batch_size)

    def __getitem__(self, b: int) -> dict[str, torch.Tensor]:
        """Batch ``b``: ``points``/``normals`` (B, K, 3) float32, ``patch_idx`` (B, K) int64,
        ``shape_id`` (B,) int64, and with several sets ``set_id`` (B,) int64."""
        if not 0 <= b < len(self):
            raise IndexError(f"batch {b} out of range [0, {len(self)})")
        g = np.sort(self._order[b * self.batch_size : (b + 1) * self.batch_size])
        set_id, sid, rows = self._set_of[g], self._shape_of[g], self._row_of[g]
        group = set_id * len(self.shapes) + sid
        pts, nrm, idx = [], [], []
        # a batch spans few (set, shape) groups (consecutive runs after the sort above),
        # each gathered in one vectorised call
        for key in np.unique(group):
            r = rows[group == key]
            s, i = divmod(int(key), len(self.shapes))
            ps, shape = self.sets[s][i], self.shapes[i]
            local, _ = normalize_patches(shape.points, ps.patch_idx[r], ps.center_idx[r])
            pts.append(local)
            nrm.append(shape.normals[ps.patch_idx[r]])
            idx.append(ps.patch_idx[r])
        batch = {
            "points": torch.from_numpy(np.concatenate(pts)),
            "normals": torch.from_numpy(np.concatenate(nrm).astype(np.float32, copy=False)),
            "patch_idx": torch.from_numpy(np.concatenate(idx)),
            "shape_id": torch.from_numpy(sid.copy()),
        }
        if self.multi_set:
            batch["set_id"] = torch.from_numpy(set_id.copy())
        return batch
