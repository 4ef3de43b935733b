"""Triangle meshes (.off/.obj through trimesh, .ply through plyfile), vertices kept in order,
and the OFF/OBJ point-cloud format (their vertices) for the format table.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from normalstitch.io.cloud import FileFormat, PointCloud, to_float32_points
from normalstitch.io.errors import io_error, library_error
from normalstitch.io.ply import ply_vertices

MESH_SUFFIXES = (".off", ".obj", ".ply")


def triangulate_polygons(flat: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Fan-triangulates polygons given as one flat index list.

    Polygon ``f`` with vertices ``v0..v{L-1}`` becomes triangles ``(v0, vj, vj+1)`` for
    ``j = 1..L-2``; triangles stay in polygon order.

    Args:
        flat: (sum(lengths),) vertex indices, polygons one after another.
        lengths: (F,) vertex count of every polygon, each >= 3.

    Returns:
        (T, 3) int64 triangles with ``T = sum(lengths - 2)``.
    """
    flat = np.asarray(flat, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    if lengths.size and lengths.min() < 3:
        bad = int(np.argmin(lengths))
        raise ValueError(f"polygon {bad} has {lengths[bad]} vertices; faces need at least 3")
    if int(lengths.sum()) != flat.size:
        raise ValueError(f"lengths sum to {int(lengths.sum())} but flat has {flat.size} indices")
    starts = np.cumsum(lengths) - lengths
    per_face = lengths - 2
    face_of_tri = np.repeat(np.arange(lengths.size), per_face)
    # position of each triangle inside its fan: 0..L-3
    first_tri = np.cumsum(per_face) - per_face
    j = np.arange(face_of_tri.size) - first_tri[face_of_tri] + 1
    s = starts[face_of_tri]
    return np.stack([flat[s], flat[s + j], flat[s + j + 1]], axis=1)


def triangulate_polygons_naive(polygons: list[list[int]]) -> np.ndarray:
    """Loop reference for :func:`triangulate_polygons` (tests only).

    Args:
        polygons: list of vertex index lists.

    Returns:
        (T, 3) int64 triangles.
    """
    tris = [[p[0], p[j], p[j + 1]] for p in polygons for j in range(1, len(p) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Reads a polygon mesh as vertices and triangles, without merging or reordering vertices.

    Polygons are fan-triangulated. OFF/OBJ go through trimesh with ``process=False`` (and
    ``maintain_order`` for OBJ) so vertex ``i`` of the file is row ``i``; PLY is read with
    plyfile, which handles mixed polygon sizes (trimesh's binary PLY reader does not).

    Args:
        path: ``.off``, ``.obj`` or ``.ply`` file.

    Returns:
        ``(vertices (V, 3) float64, faces (F, 3) int64)``.

    Raises:
        PointCloudError: unsupported suffix, unreadable file, no faces, or face indices out
            of range.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise io_error(
            path, f"unsupported mesh suffix {suffix!r}", f"Give one of {', '.join(MESH_SUFFIXES)}."
        )
    if not path.is_file():
        raise io_error(path, "file not found", "Check the path.")
    if suffix == ".ply":
        vertices, faces = _read_ply_mesh(path)
    else:
        vertices, faces = _read_trimesh(path)
    if faces.shape[0] == 0:
        raise io_error(
            path,
            "the mesh has no faces",
            "Give a mesh with faces, or read it as a point cloud with read_point_cloud.",
        )
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise io_error(
            path,
            f"face indices span [{faces.min()}, {faces.max()}] but there are "
            f"{vertices.shape[0]} vertices",
            "The file is corrupt; re-export it.",
        )
    return vertices, faces


def read_mesh_vertices(path: str | os.PathLike) -> np.ndarray:
    """(V, 3) float64 vertices of an OFF/OBJ file in file order (faces may be absent).

    A vertex-only OBJ (``v x y z`` lines, a common point-cloud export) loses its vertices
    when loaded as a mesh; it is read as trimesh's point cloud instead.
    """
    path = Path(path)
    vertices = _read_trimesh(path)[0]
    if vertices.shape[0] == 0 and path.suffix.lower() == ".obj":
        import trimesh

        try:
            cloud = trimesh.load(str(path), process=False)
        except Exception as err:  # as in _trimesh_load
            raise library_error(path, "OBJ file", err) from err
        if isinstance(cloud, trimesh.PointCloud):
            vertices = np.asarray(cloud.vertices, dtype=np.float64).reshape(-1, 3)
    return vertices


def read_mesh_cloud(path: Path) -> PointCloud:
    """The vertices of an OFF/OBJ file as a point cloud, in file order (no normals).

    Raises:
        PointCloudError: unreadable file, or no vertices.
    """
    vertices = read_mesh_vertices(path)
    if vertices.shape[0] == 0:
        raise io_error(path, "the file contains no vertices", "Give a non-empty file.")
    points, offset = to_float32_points(vertices)
    return PointCloud(points=points, normals=None, path=str(path), offset=offset,
                      source=vertices)


def _trimesh_load(path: Path) -> object:
    import trimesh

    kwargs = {"maintain_order": True} if path.suffix.lower() == ".obj" else {}
    try:
        return trimesh.load(str(path), process=False, force="mesh", **kwargs)
    except Exception as err:  # trimesh raises many types (ValueError, IndexError, KeyError)
        raise library_error(path, f"{path.suffix.lstrip('.').upper()} mesh", err) from err


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    mesh = _trimesh_load(path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def _read_ply_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    ply, vertices = ply_vertices(path)
    if "face" not in [e.name for e in ply.elements]:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    face = ply["face"]
    names = [p.name for p in face.properties]
    key = next((n for n in ("vertex_indices", "vertex_index") if n in names), None)
    if key is None:
        raise io_error(
            path,
            f"PLY faces have no vertex_indices list (properties: {names})",
            "Re-export the mesh with a vertex_indices face list.",
        )
    polys = face[key]
    if polys.size == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    if polys.dtype != object:  # fixed-size list already parsed as a 2-D array
        polys = np.asarray(polys).reshape(len(polys), -1)
        lengths = np.full(polys.shape[0], polys.shape[1], dtype=np.int64)
        flat = polys.reshape(-1)
    else:
        # plyfile gives one small array per face; lengths need one pass over them
        lengths = np.fromiter(map(len, polys), dtype=np.int64, count=polys.size)
        flat = np.concatenate(polys)
    try:
        faces = triangulate_polygons(flat, lengths)
    except ValueError as err:
        raise io_error(path, str(err), "Remove degenerate faces.") from err
    return vertices, faces


#: OFF/OBJ meshes for the registry: read as their vertices, never written (a mesh PLY is
#: read by :data:`~normalstitch.io.ply.PLY`).
MESH = FileFormat(name="mesh", read_suffixes=(".off", ".obj"), read=read_mesh_cloud)
