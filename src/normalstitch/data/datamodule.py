"""``PatchDataModule``: training patches drawn per epoch, cached inference patch sets."""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
from torch.utils.data import DataLoader
from typing_extensions import override

from normalstitch.data.datasets import (
    InferencePatchDataset,
    TrainPatchDataset,
    build_patch_sets,
    check_shapes,
    scored_subset,
)
from normalstitch.data.shapes import CATEGORIES, Shape
from normalstitch.data.sources import ShapeSource
from normalstitch.geometry import InferencePatches
from normalstitch.geometry.patch_members import check_patch_mode
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.checks import integer_at_least, positive_number

__all__ = ["PatchDataModule", "ShapeSource"]


#: Keys of ``conf/data/`` that only sources interpolate (``${data.points_per_shape}``...),
#: accepted and ignored by :class:`PatchDataModule`.
INTERPOLATION_KEYS = frozenset({
    "cache_dir", "eval_points", "meshes_root", "pcpnet_root", "points_per_shape",
    "skip_missing", "test_list", "train_categories", "train_list", "train_shapes",
    "val_categories", "val_list", "val_points_per_shape", "val_seed", "val_shapes",
})


class PatchDataModule(L.LightningDataModule):
    """Patch batches for training, validation and testing.

    Training batches are ``{"points", "normals"}`` (B, K, 3) float32, fresh random patches
    every epoch (see :class:`~normalstitch.data.datasets.TrainPatchDataset`). Validation and
    test batches add ``patch_idx`` (B, K) int64 and ``shape_id`` (B,) int64 indexing
    :attr:`val_shapes` / :attr:`test_shapes`; their patch sets are built once in ``setup``
    (complete coverage, FPS seeded by ``seed``) and cover every patch exactly once per epoch.

    With ``val_num_patches = [M1, M2, ...]`` one model is stitched with several patch counts
    (the paper's patch size x count table without retraining): every evaluation shape gets
    one patch set per count (:attr:`val_patch_sets_by_count`, :attr:`test_patch_sets_by_count`),
    the single evaluation loader serves all of them, every patch of every set exactly once
    per epoch, and its batches carry ``set_id`` (B,) int64, the position of the count in
    ``val_num_patches``. :attr:`val_patch_sets` / :attr:`test_patch_sets` are then the first
    count's sets. One loader rather than one per count keeps ``validation_step`` free of a
    ``dataloader_idx`` and the logged keys free of Lightning's ``/dataloader_idx_<i>``.

    Args:
        train_source: source of training shapes, or None (no training).
        val_source: source of validation shapes, or None.
        test_source: source of test shapes; None tests on the validation shapes.
        patch_size: ``K`` points per patch.
        num_patches: FPS centres per evaluation shape (exclusive with ``overlap``).
        overlap: target patches per point ``r`` for evaluation (exclusive with
            ``num_patches``; if both are given, ``num_patches`` wins, so a sweep over
            ``data.num_patches`` overrides the default overlap).
        patch_mode: how evaluation patch members are gathered, ``"euclidean"`` (K nearest)
            or ``"geodesic"`` (K closest along a kNN graph; see
            :func:`~normalstitch.geometry.patch_members.geodesic_patches_at`).
        val_num_patches: patch counts to evaluate (validation and test) with, each a full
            patch set per shape; None evaluates the one set of ``num_patches``/``overlap``.
        val_scored_points: score each validation cloud on only this many of its evaluation
            points (a seeded random draw) and keep only the patches that reach them or their
            refinement support (:func:`~normalstitch.data.datasets.scored_subset`): the
            validation score is then the full-cloud score of a sample of points, so a monitor
            can run at the benchmark's 100k-point density for a fraction of the cost. None
            scores every evaluation point. Test clouds are never cut.
        val_scored_refine: the refinement validation is stitched with (``stitch.refine``;
            mode name, mapping or None), which decides how far the kept support reaches.
        batch_size: training batch size.
        val_batch_size: evaluation batch size (default: ``batch_size``).
        patches_per_shape: random training patches per shape per epoch.
        category_weights: optional ``{category: weight}``; a training shape of that category
            gets ``round(patches_per_shape * weight)`` patches per epoch (at least one), so
            e.g. the noisy categories can be drawn more often. Categories not named weigh 1.
        augment_rotation: random rotation of training patches.
        num_workers: DataLoader workers (0 = main process).
        seed: base seed for training draws and evaluation FPS.
        **kwargs: the keys of :data:`INTERPOLATION_KEYS`, which exist in ``conf/data/`` only
            for the sources to interpolate (``points_per_shape``, ``eval_points``...);
            ignored here. Any other key is an error, so a misspelt ``data.`` setting does not
            silently fall back to a default.
    """

    def __init__(
        self,
        train_source: ShapeSource | None = None,
        val_source: ShapeSource | None = None,
        test_source: ShapeSource | None = None,
        patch_size: int = 256,
        num_patches: int | None = None,
        overlap: float | None = 12.0,
        patch_mode: str = "euclidean",
        val_num_patches: Sequence[int] | None = None,
        val_scored_points: int | None = None,
        val_scored_refine: str | Mapping[str, Any] | RefineOptions | None = None,
        batch_size: int = 128,
        val_batch_size: int | None = None,
        patches_per_shape: int = 3840,
        category_weights: Mapping[str, float] | None = None,
        augment_rotation: bool = False,
        num_workers: int = 0,
        seed: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__()
        unknown = sorted(set(kwargs) - INTERPOLATION_KEYS)
        if unknown:
            known = sorted(set(inspect.signature(PatchDataModule.__init__).parameters)
                           - {"self", "kwargs"} | INTERPOLATION_KEYS)
            raise ValueError(f"PatchDataModule: unknown data keys {unknown}; known: {known}")
        if num_patches is None and overlap is None:
            raise ValueError("PatchDataModule: set one of data.num_patches or data.overlap")
        self.train_source = train_source
        self.val_source = val_source
        self.test_source = test_source
        # named as in the config, so `data.patch_size=abc` says which key is wrong
        self.patch_size = integer_at_least("data.patch_size", patch_size, 2)
        self.num_patches = (None if num_patches is None
                            else integer_at_least("data.num_patches", num_patches, 1))
        self.overlap = (None if num_patches is not None
                        else positive_number("data.overlap", overlap))
        self.patch_mode = check_patch_mode(patch_mode, "data.patch_mode")
        self.val_num_patches = _check_counts(val_num_patches)
        self.val_scored_points = (None if val_scored_points is None else
                                  integer_at_least("data.val_scored_points", val_scored_points, 1))
        self.val_scored_refine = RefineOptions.from_config(val_scored_refine)
        self.batch_size = integer_at_least("data.batch_size", batch_size, 1)
        self.val_batch_size = (self.batch_size if val_batch_size is None
                               else integer_at_least("data.val_batch_size", val_batch_size, 1))
        self.patches_per_shape = integer_at_least("data.patches_per_shape", patches_per_shape, 1)
        self.category_weights = _check_category_weights(category_weights)
        if not isinstance(augment_rotation, bool):
            raise ValueError(f"data.augment_rotation must be true or false, got {augment_rotation!r}")
        self.augment_rotation = augment_rotation
        self.num_workers = integer_at_least("data.num_workers", num_workers, 0)
        self.seed = integer_at_least("data.seed", seed, 0)
        self.train_shapes: list[Shape] = []
        self.val_shapes: list[Shape] = []
        self.test_shapes: list[Shape] = []
        self.val_patch_sets: list[InferencePatches] = []
        self.test_patch_sets: list[InferencePatches] = []
        self.val_patch_sets_by_count: dict[int, list[InferencePatches]] = {}
        self.test_patch_sets_by_count: dict[int, list[InferencePatches]] = {}
        self._train_set: TrainPatchDataset | None = None
        self._val_complete: tuple[list[Shape], dict[int, list[InferencePatches]],
                                  list[InferencePatches]] = ([], {}, [])

    def patches_per_training_shape(self) -> list[int]:
        """Patches per epoch of each training shape, ``data.category_weights`` applied."""
        return [
            max(1, round(self.patches_per_shape * self.category_weights.get(s.category, 1.0)))
            for s in self.train_shapes
        ]

    def _eval_split(
        self, source: ShapeSource, what: str
    ) -> tuple[list[Shape], dict[int, list[InferencePatches]], list[InferencePatches]]:
        """Shapes, patch sets per count (empty without ``val_num_patches``), first sets."""
        shapes = list(source.shapes())
        check_shapes(shapes, self.patch_size, what)
        if self.val_num_patches is None:
            sets = build_patch_sets(shapes, self.patch_size, self.num_patches, self.overlap,
                                    self.seed, self.patch_mode)
            return shapes, {}, sets
        by_count = {
            m: build_patch_sets(shapes, self.patch_size, m, None, self.seed, self.patch_mode)
            for m in self.val_num_patches
        }
        return shapes, by_count, by_count[self.val_num_patches[0]]

    def _setup_val(self) -> None:
        if not self.val_shapes and self.val_source:
            self.val_shapes, self.val_patch_sets_by_count, self.val_patch_sets = (
                self._eval_split(self.val_source, "validation source")
            )
            # the complete split, for testing on the validation shapes (never cut)
            self._val_complete = (self.val_shapes, self.val_patch_sets_by_count,
                                  self.val_patch_sets)
            if self.val_scored_points is not None:
                self._cut_val_to_scored_points()

    def _cut_val_to_scored_points(self) -> None:
        """``data.val_scored_points``: every validation shape scored on a sample of its
        evaluation points, every patch set cut to the patches those need."""
        by_count = self.eval_patch_sets("val")  # {M: sets}, or {None: sets} for one set
        cut: dict[int | None, list[InferencePatches]] = {m: [] for m in by_count}
        shapes = []
        for i, shape in enumerate(self.val_shapes):
            shape, sets = scored_subset(shape, [s[i] for s in by_count.values()],
                                        self.val_scored_points, self.val_scored_refine,
                                        seed=(self.seed, i))
            shapes.append(shape)
            for m, ps in zip(cut, sets):
                cut[m].append(ps)
        self.val_shapes = shapes
        self.val_patch_sets = next(iter(cut.values()))
        if self.val_patch_sets_by_count:
            self.val_patch_sets_by_count = cut

    @override
    def setup(self, stage: str | None = None) -> None:
        # every split is loaded and its patch sets built once, then cached across stages
        if stage in (None, "fit") and self._train_set is None and self.train_source:
            self.train_shapes = list(self.train_source.shapes())
            self._train_set = TrainPatchDataset(
                self.train_shapes, self.patch_size, self.patches_per_training_shape(),
                self.batch_size,
                self.augment_rotation, self.seed,
            )
        if stage in (None, "fit", "validate"):
            self._setup_val()
        if stage in (None, "test") and not self.test_shapes:
            if self.test_source is not None:
                self.test_shapes, self.test_patch_sets_by_count, self.test_patch_sets = (
                    self._eval_split(self.test_source, "test source")
                )
            else:
                self._setup_val()
                self.test_shapes, self.test_patch_sets_by_count, self.test_patch_sets = (
                    self._val_complete)

    def eval_patch_sets(self, stage: str) -> dict[int | None, list[InferencePatches]]:
        """The inference patch sets of a stage, by patch count.

        Args:
            stage: ``"val"`` or ``"test"``.

        Returns:
            ``{M: [one InferencePatches per shape]}`` for each count of
            ``val_num_patches``, or ``{None: [...]}`` for the single set of
            ``num_patches``/``overlap``; empty before :meth:`setup` built them.
        """
        if stage not in ("val", "test"):
            raise ValueError(f"eval_patch_sets: stage must be 'val' or 'test', got {stage!r}")
        by_count = self.val_patch_sets_by_count if stage == "val" else self.test_patch_sets_by_count
        if by_count:
            return dict(by_count)
        sets = self.val_patch_sets if stage == "val" else self.test_patch_sets
        return {None: sets} if sets else {}

    def _loader(self, dataset: Any, sampler: Any = None) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=None,  # the datasets return whole batches
            sampler=sampler,
            shuffle=False,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=False,
        )

    @override
    def train_dataloader(self) -> DataLoader:
        if self._train_set is None:
            raise ValueError("PatchDataModule: no training data (data.train_source is null)")
        return self._loader(self._train_set, self._train_set.sampler())

    @override
    def val_dataloader(self) -> DataLoader:
        if not self.val_shapes:
            raise ValueError("PatchDataModule: no validation data (data.val_source is null)")
        sets = self.val_patch_sets_by_count or self.val_patch_sets
        return self._loader(InferencePatchDataset(self.val_shapes, sets, self.val_batch_size))

    @override
    def test_dataloader(self) -> DataLoader:
        if not self.test_shapes:
            raise ValueError("PatchDataModule: no test data (test and val sources are null)")
        sets = self.test_patch_sets_by_count or self.test_patch_sets
        return self._loader(InferencePatchDataset(self.test_shapes, sets, self.val_batch_size))


def _check_category_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    """``data.category_weights`` as ``{protocol category: weight > 0}`` (None: empty)."""
    if weights is None:
        return {}
    if not isinstance(weights, Mapping):
        raise ValueError(
            f"data.category_weights must map categories to weights, got {weights!r}"
        )
    unknown = sorted(set(weights) - set(CATEGORIES))
    if unknown:
        raise ValueError(
            f"data.category_weights: unknown categories {unknown}; known: {list(CATEGORIES)}"
        )
    return {str(c): positive_number(f"data.category_weights.{c}", w)
            for c, w in weights.items()}


def _check_counts(counts: Sequence[int] | None) -> list[int] | None:
    """``data.val_num_patches`` as a list of distinct positive ints (None stays None)."""
    if counts is None:
        return None
    if isinstance(counts, (int, str)):
        raise ValueError(
            f"PatchDataModule: val_num_patches must be a list of patch counts, got {counts!r}"
        )
    out = [int(m) for m in counts]
    if not out or min(out) < 1 or len(set(out)) != len(out):
        raise ValueError(
            "PatchDataModule: val_num_patches must be a non-empty list of distinct positive "
            f"patch counts, got {out}"
        )
    return out
