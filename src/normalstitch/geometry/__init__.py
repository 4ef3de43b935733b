"""Pure geometric functions: kNN, farthest point sampling, patches, rotations."""

from normalstitch.geometry.rotation import (
    quaternion_to_matrix,
    quaternion_to_matrix_naive,
    random_rotations,
)

__all__ = [
    "quaternion_to_matrix",
    "quaternion_to_matrix_naive",
    "random_rotations",
]
