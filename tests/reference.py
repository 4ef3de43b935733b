"""The naive per-point references the vectorised operations are tested against.

They live beside the operation they check (each module keeps its own reference, several
are also the reference path of a model layer, ``naive=True``) but are not public API: no
package lists them in ``__all__``. Tests import them from here, one place."""

from __future__ import annotations

from normalstitch.baselines.jet import jet_normals_naive  # noqa: F401
from normalstitch.baselines.pca import pca_normals_naive  # noqa: F401
from normalstitch.data.mesh_sampling import face_areas_normals_naive, sample_mesh_naive  # noqa: F401
from normalstitch.data.protocol import keep_probability_naive  # noqa: F401
from normalstitch.geometry.duplicates import unique_rows_naive  # noqa: F401
from normalstitch.geometry.fitting import weighted_jet_fit_naive, weighted_plane_fit_naive  # noqa: F401
from normalstitch.geometry.knn import knn_naive  # noqa: F401
from normalstitch.geometry.orient import mst_graph_naive, orient_mst_naive  # noqa: F401
from normalstitch.geometry.patch_members import geodesic_patches_at_naive  # noqa: F401
from normalstitch.geometry.patch_sampling import normalize_patches_naive  # noqa: F401
from normalstitch.geometry.rotation import quaternion_to_matrix_naive  # noqa: F401
from normalstitch.geometry.sampling import farthest_point_sample_naive  # noqa: F401
from normalstitch.io.cloud import finite_mask_naive  # noqa: F401
from normalstitch.io.mesh import triangulate_polygons_naive  # noqa: F401
from normalstitch.io.text import read_text_matrix_naive  # noqa: F401
from normalstitch.metrics.angles import angle_errors_deg_naive  # noqa: F401
from normalstitch.models.ops import edge_conv_naive, feature_knn_naive  # noqa: F401
from normalstitch.stitching.mean import stitch_mean_naive  # noqa: F401
from normalstitch.stitching.refine import guided_fit_naive, wide_fit_naive  # noqa: F401
from normalstitch.stitching.select import stitch_select_naive  # noqa: F401
from normalstitch.stitching.weights import distance_weights_naive  # noqa: F401

__all__ = ["angle_errors_deg_naive", "distance_weights_naive", "edge_conv_naive", "face_areas_normals_naive", "farthest_point_sample_naive", "feature_knn_naive", "finite_mask_naive", "geodesic_patches_at_naive", "guided_fit_naive", "jet_normals_naive", "keep_probability_naive", "knn_naive", "mst_graph_naive", "normalize_patches_naive", "orient_mst_naive", "pca_normals_naive", "quaternion_to_matrix_naive", "read_text_matrix_naive", "sample_mesh_naive", "stitch_mean_naive", "stitch_select_naive", "triangulate_polygons_naive", "unique_rows_naive", "weighted_jet_fit_naive", "weighted_plane_fit_naive"]
