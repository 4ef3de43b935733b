"""Patch-level network (QST, residual DGCNN, attention, planar experts), loss and module."""

from normalstitch.models.attention import PointSelfAttention
from normalstitch.models.dgcnn import EdgeConv, ResidualDGCNN
from normalstitch.models.experts import PlanarExperts
from normalstitch.models.loss import PatchNormalLoss, expert_normal_loss, spatial_weights
from normalstitch.models.module import NormalStitchModule
from normalstitch.models.ops import feature_knn
from normalstitch.models.patch_net import VARIANTS, PatchNet
from normalstitch.models.qst import QuaternionSpatialTransformer

__all__ = [
    "VARIANTS",
    "EdgeConv",
    "NormalStitchModule",
    "PatchNet",
    "PatchNormalLoss",
    "PlanarExperts",
    "PointSelfAttention",
    "QuaternionSpatialTransformer",
    "ResidualDGCNN",
    "expert_normal_loss",
    "feature_knn",
    "spatial_weights",
]
