"""Readers and writers for every point-cloud and mesh format users bring (no torch.nn).

Conventions: points are (N, 3) float32 relative to ``PointCloud.offset`` (float64), which is
non-zero only for LAS/LAZ and clouds with coordinates above 1e5; readers keep NaN/inf rows;
every failure is a :class:`PointCloudError` naming the file; every writer is atomic.
"""

from normalstitch.io.cloud import (
    LARGE_COORDINATE,
    PointCloud,
    drop_non_finite,
    finite_mask,
    to_float32_points,
)
from normalstitch.io.errors import PointCloudError
from normalstitch.io.formats import (
    SUPPORTED_READ_SUFFIXES,
    SUPPORTED_WRITE_SUFFIXES,
    check_output_path,
    read_point_cloud,
    write_point_cloud,
)
from normalstitch.io.mesh import read_mesh, triangulate_polygons
from normalstitch.io.paths import shared_data_dir
from normalstitch.io.pcpnet import (
    read_pcpnet_shape,
    read_shape_list,
    write_pcpnet_normals,
    write_pcpnet_shape,
)

__all__ = [
    "LARGE_COORDINATE",
    "SUPPORTED_READ_SUFFIXES",
    "SUPPORTED_WRITE_SUFFIXES",
    "PointCloud",
    "PointCloudError",
    "check_output_path",
    "drop_non_finite",
    "finite_mask",
    "read_mesh",
    "read_pcpnet_shape",
    "read_point_cloud",
    "read_shape_list",
    "shared_data_dir",
    "to_float32_points",
    "triangulate_polygons",
    "write_pcpnet_normals",
    "write_pcpnet_shape",
    "write_point_cloud",
]
