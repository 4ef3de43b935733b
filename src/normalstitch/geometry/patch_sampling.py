"""The single patch normalisation used everywhere, and random training patches.

A patch is a centre point plus its K nearest neighbours (Euclidean, cKDTree), translated so
the centre sits at the origin and divided by the distance to the farthest patch point, so
the patch lies in the unit ball. Training, validation and prediction all go through
:func:`normalize_patches`; :func:`sample_training_patches` draws random patches of one
shape in that frame, with their ground-truth normals.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from normalstitch.geometry.knn import build_tree
from normalstitch.geometry.patch_members import _patches_at
from normalstitch.geometry.rotation import random_rotations
from normalstitch.utils.checks import rows_of_three

__all__ = [
    "normalize_patches",
    "sample_training_patches",
]


def _check_cloud(name: str, points: np.ndarray) -> np.ndarray:
    return rows_of_three(f"{name}: points", points)


def normalize_patches(
    points: np.ndarray, patch_idx: np.ndarray, center_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centre every patch on its centre point and scale it into the unit ball.

    Args:
        points: (N, 3) cloud.
        patch_idx: (M, K) int indices into ``points``.
        center_idx: (M,) int index of each patch's centre point.

    Returns:
        ``(local, scale)``: (M, K, 3) float32 coordinates ``(p - c) / scale`` and (M,)
        float32 ``scale`` = distance from the centre to the farthest patch point. A patch
        whose points all coincide with its centre (all duplicates) has scale 1, so its
        local coordinates are all zero instead of NaN.
    """
    points = _check_cloud("normalize_patches points", points)
    patch_idx = np.asarray(patch_idx)
    center_idx = np.asarray(center_idx)
    if patch_idx.ndim != 2 or center_idx.shape != (patch_idx.shape[0],):
        raise ValueError(
            f"normalize_patches: expected patch_idx (M, K) and center_idx (M,), got "
            f"{patch_idx.shape} and {center_idx.shape}"
        )
    n = points.shape[0]
    if patch_idx.size and (patch_idx.min() < 0 or patch_idx.max() >= n):
        raise ValueError(f"normalize_patches: patch_idx out of range for N={n} points")
    if center_idx.size and (center_idx.min() < 0 or center_idx.max() >= n):
        raise ValueError(f"normalize_patches: center_idx out of range for N={n} points")
    local = (points[patch_idx] - points[center_idx][:, None, :]).astype(np.float32, copy=False)
    scale = np.sqrt(np.einsum("mkd,mkd->mk", local, local).max(axis=1, initial=0.0))
    scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
    local /= scale[:, None, None]
    return local, scale


def normalize_patches_naive(
    points: np.ndarray, patch_idx: np.ndarray, center_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One-patch-at-a-time reference for :func:`normalize_patches` (tests only)."""
    m, k = np.asarray(patch_idx).shape
    local = np.zeros((m, k, 3), np.float32)
    scale = np.ones(m, np.float32)
    for i in range(m):
        centre = np.asarray(points[center_idx[i]], np.float64)
        rel = np.asarray(points[patch_idx[i]], np.float64) - centre
        r = max(float(np.linalg.norm(p)) for p in rel)
        if r > 0:
            scale[i] = r
        local[i] = rel / scale[i]
    return local, scale


def sample_training_patches(
    points: np.ndarray,
    normals: np.ndarray,
    num_patches: int,
    patch_size: int,
    rng: np.random.Generator,
    tree: cKDTree | None = None,
    rotate: bool = False,
) -> dict[str, np.ndarray]:
    """Random training patches of one shape, with their ground-truth normals.

    Args:
        points: (N, 3) cloud.
        normals: (N, 3) unit ground-truth normals.
        num_patches: ``B`` patches to draw (centres uniform, with replacement).
        patch_size: ``K`` points per patch, ``K <= N``.
        rng: numpy generator (centres and rotations).
        tree: optional prebuilt :func:`~normalstitch.geometry.knn.build_tree` of ``points``.
        rotate: apply one uniform random rotation per patch to points and normals together.

    Returns:
        ``{"points": (B, K, 3) float32, "normals": (B, K, 3) float32}`` in the normalised
        patch frame (unit ball, centre at the origin).
    """
    points = _check_cloud("sample_training_patches points", points)
    normals = np.asarray(normals)
    if normals.shape != points.shape:
        raise ValueError(
            f"sample_training_patches: normals shape {normals.shape} != points shape "
            f"{points.shape}"
        )
    n = points.shape[0]
    if patch_size > n:
        raise ValueError(
            f"sample_training_patches: patch_size K={patch_size} exceeds the cloud's N={n} "
            "points; lower the patch size"
        )
    if num_patches < 0:
        raise ValueError(f"sample_training_patches: num_patches must be >= 0, got {num_patches}")
    if tree is None:
        tree = build_tree(points)
    centers = rng.integers(0, n, size=num_patches).astype(np.int64)
    patch_idx = _patches_at(points, centers, patch_size, tree)
    local, _ = normalize_patches(points, patch_idx, centers)
    patch_normals = normals[patch_idx].astype(np.float32, copy=False)
    if rotate:
        rot = random_rotations(num_patches, rng)
        # row vectors: x' = x R^T; normals are rotated the same way (R is orthogonal)
        local = np.einsum("bkj,bij->bki", local, rot)
        patch_normals = np.einsum("bkj,bij->bki", patch_normals, rot)
    return {
        "points": np.ascontiguousarray(local, dtype=np.float32),
        "normals": np.ascontiguousarray(patch_normals, dtype=np.float32),
    }
