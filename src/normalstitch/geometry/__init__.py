"""Pure geometric functions: kNN, farthest point sampling, patches, rotations."""

from normalstitch.geometry.duplicates import unique_rows
from normalstitch.geometry.knn import build_tree, knn
from normalstitch.geometry.patch_sampling import normalize_patches, sample_training_patches
from normalstitch.geometry.patch_sets import (
    InferencePatches,
    build_inference_patches,
    iter_inference_patches,
    iter_patch_chunks,
    patches_reaching,
)
from normalstitch.geometry.rotation import quaternion_to_matrix, random_rotations
from normalstitch.geometry.sampling import farthest_point_sample, fps_start_index

__all__ = [
    "InferencePatches",
    "build_inference_patches",
    "build_tree",
    "farthest_point_sample",
    "fps_start_index",
    "iter_inference_patches",
    "iter_patch_chunks",
    "knn",
    "normalize_patches",
    "patches_reaching",
    "quaternion_to_matrix",
    "random_rotations",
    "sample_training_patches",
    "unique_rows",
]
