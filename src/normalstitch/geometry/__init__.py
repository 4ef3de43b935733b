"""Pure geometric functions: kNN, farthest point sampling, patches, rotations."""

from normalstitch.geometry.duplicates import unique_rows, unique_rows_naive
from normalstitch.geometry.knn import build_tree, knn, knn_naive
from normalstitch.geometry.patch_sampling import (
    normalize_patches,
    normalize_patches_naive,
    sample_training_patches,
)
from normalstitch.geometry.patch_sets import (
    InferencePatches,
    build_inference_patches,
    iter_inference_patches,
    iter_patch_chunks,
    patches_reaching,
)
from normalstitch.geometry.rotation import (
    quaternion_to_matrix,
    quaternion_to_matrix_naive,
    random_rotations,
)
from normalstitch.geometry.sampling import (
    farthest_point_sample,
    farthest_point_sample_naive,
    fps_start_index,
)

__all__ = [
    "InferencePatches",
    "build_inference_patches",
    "build_tree",
    "farthest_point_sample",
    "farthest_point_sample_naive",
    "fps_start_index",
    "iter_inference_patches",
    "iter_patch_chunks",
    "knn",
    "knn_naive",
    "normalize_patches",
    "normalize_patches_naive",
    "patches_reaching",
    "quaternion_to_matrix",
    "quaternion_to_matrix_naive",
    "random_rotations",
    "sample_training_patches",
    "unique_rows",
    "unique_rows_naive",
]
