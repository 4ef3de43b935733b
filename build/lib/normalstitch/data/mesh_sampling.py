"""Area-weighted point sampling on triangle meshes, with exact per-face normals.

This is how the PCPNet benchmark made its ground truth: every point is drawn uniformly over
the surface area and takes the unit normal of the face it lies on.
"""

from __future__ import annotations

import numpy as np

from normalstitch.utils.checks import rows_of_three

#: Faces whose doubled area is at most this fraction of the largest one are degenerate:
#: their cross product is dominated by rounding, so their "normal" would be noise.
DEGENERATE_RELATIVE_AREA = 1e-14


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = rows_of_three("sample_mesh: vertices", vertices, np.float64)
    faces = rows_of_three("sample_mesh: faces (triangles)", faces)
    if faces.shape[0] == 0:
        raise ValueError("sample_mesh: the mesh has no faces")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"sample_mesh: faces must hold integer indices, got dtype {faces.dtype}")
    faces = faces.astype(np.int64)
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise ValueError(
            f"sample_mesh: face indices must lie in [0, {vertices.shape[0]}), got range "
            f"[{faces.min()}, {faces.max()}]"
        )
    if not np.isfinite(vertices[faces.reshape(-1)]).all():
        raise ValueError("sample_mesh: a face uses a vertex with a NaN/inf coordinate")
    return vertices, faces


def face_areas_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area and unit normal of every triangle.

    Args:
        vertices: (V, 3) coordinates.
        faces: (F, 3) int vertex indices.

    Returns:
        ``(areas, normals)``: (F,) float64 areas and (F, 3) float64 unit normals oriented by
        the vertex order (right-hand rule); degenerate faces get area 0 and normal NaN.
    """
    vertices, faces = _check_mesh(vertices, faces)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    doubled = np.linalg.norm(cross, axis=1)
    degenerate = doubled <= DEGENERATE_RELATIVE_AREA * max(float(doubled.max()), 0.0)
    degenerate |= doubled == 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = cross / doubled[:, None]
    normals[degenerate] = np.nan
    areas = np.where(degenerate, 0.0, 0.5 * doubled)
    return areas, normals


def face_areas_normals_naive(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Face-by-face reference for :func:`face_areas_normals` (tests only)."""
    vertices, faces = _check_mesh(vertices, faces)
    doubled = []
    crosses = []
    for f in faces:
        a, b, c = vertices[f[0]], vertices[f[1]], vertices[f[2]]
        e1, e2 = b - a, c - a
        cr = np.array(
            [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]]
        )
        crosses.append(cr)
        doubled.append(float(np.sqrt(cr @ cr)))
    largest = max(doubled)
    areas = np.zeros(len(faces))
    normals = np.full((len(faces), 3), np.nan)
    for i, (cr, d) in enumerate(zip(crosses, doubled)):
        if d > 0.0 and d > DEGENERATE_RELATIVE_AREA * largest:
            areas[i] = 0.5 * d
            normals[i] = cr / d
    return areas, normals


def _draws(
    areas: np.ndarray, num_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The random numbers of one sampling run, shared by the fast and the naive version."""
    if not isinstance(num_points, (int, np.integer)) or num_points < 0:
        raise ValueError(f"sample_mesh: num_points must be an int >= 0, got {num_points!r}")
    total = float(areas.sum())
    if not total > 0.0:
        raise ValueError(
            "sample_mesh: the mesh's total area is 0 (all faces are degenerate); "
            "nothing can be sampled"
        )
    pick = rng.random(num_points)
    uv = rng.random((num_points, 2))
    return pick, uv, np.cumsum(areas)


def sample_mesh(
    vertices: np.ndarray, faces: np.ndarray, num_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draws points uniformly over a mesh's surface area.

    Open (non-watertight) and non-manifold meshes are fine; degenerate (zero-area) faces
    are never picked. Normals follow the face's vertex order and are unoriented as far as
    the project is concerned.

    Args:
        vertices: (V, 3) coordinates.
        faces: (F, 3) int vertex indices of triangles.
        num_points: ``N``, how many points to draw.
        rng: the random generator (seed it for reproducible clouds).

    Returns:
        ``(points, normals, face_idx)``: (N, 3) float64, (N, 3) float64 unit face normals and
        (N,) int64 index of the face each point lies on.

    Raises:
        ValueError: bad array shapes/indices, or a total area of 0.
    """
    vertices, faces = _check_mesh(vertices, faces)
    areas, face_normals = face_areas_normals(vertices, faces)
    pick, uv, cum = _draws(areas, num_points, rng)
    # side="right" maps a draw in [cum[i-1], cum[i]) to face i, so a zero-area face (an empty
    # interval) can never be chosen; the clip guards against cum[-1] rounding.
    face_idx = np.searchsorted(cum, pick * cum[-1], side="right").astype(np.int64)
    face_idx = np.minimum(face_idx, len(faces) - 1)
    # Folding the unit square onto the triangle keeps the density uniform.
    u, v = uv[:, 0], uv[:, 1]
    fold = u + v > 1.0
    u = np.where(fold, 1.0 - u, u)
    v = np.where(fold, 1.0 - v, v)
    tri = faces[face_idx]
    a = vertices[tri[:, 0]]
    points = a + u[:, None] * (vertices[tri[:, 1]] - a) + v[:, None] * (vertices[tri[:, 2]] - a)
    return points, face_normals[face_idx], face_idx


def sample_mesh_naive(
    vertices: np.ndarray, faces: np.ndarray, num_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-by-point reference for :func:`sample_mesh`; same draws, same result (tests only)."""
    vertices, faces = _check_mesh(vertices, faces)
    areas, face_normals = face_areas_normals_naive(vertices, faces)
    pick, uv, cum = _draws(areas, num_points, rng)
    points = np.zeros((num_points, 3))
    normals = np.zeros((num_points, 3))
    face_idx = np.zeros(num_points, dtype=np.int64)
    for k in range(num_points):
        target = pick[k] * cum[-1]
        f = 0
        while f < len(faces) - 1 and cum[f] <= target:
            f += 1
        u, v = uv[k]
        if u + v > 1.0:
            u, v = 1.0 - u, 1.0 - v
        a, b, c = (vertices[i] for i in faces[f])
        points[k] = a + u * (b - a) + v * (c - a)
        normals[k] = face_normals[f]
        face_idx[k] = f
    return points, normals, face_idx
