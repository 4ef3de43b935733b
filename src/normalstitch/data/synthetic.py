"""Analytic shapes generated in code, with exact normals and area-uniform sampling.

Every generator has the signature ``(num_points, rng) -> (points, normals)`` with (N, 3)
float64 arrays; normals are exact unit normals at the points (outward for closed shapes,
although the project treats them as unoriented); all draws come from ``rng``. Sampling is
uniform over surface area, as the PCPNet benchmark samples its meshes.
:data:`IMPLICIT_SURFACES` gives, for the shapes that have one, a function of space that is
zero on the surface and whose gradient is parallel to the normal (tests use it). The
catalogue of shapes and their dimensions: docs/data.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from scipy.spatial import ConvexHull

from normalstitch.data.mesh_sampling import sample_mesh

#: ``(num_points, rng) -> (points (N, 3), normals (N, 3))``, float64.
SurfaceSampler = Callable[[int, np.random.Generator], tuple[np.ndarray, np.ndarray]]

_GOLDEN = (1.0 + 5.0**0.5) / 2.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _directions(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) directions uniform on the unit sphere (normalised Gaussians are isotropic)."""
    v = rng.standard_normal((n, 3))
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    # a draw of exactly 0 has probability 0 but would give NaN; replace it by +z
    v[norm[:, 0] == 0.0] = (0.0, 0.0, 1.0)
    norm[norm == 0.0] = 1.0
    return v / norm


def _check_count(num_points: int) -> None:
    if not isinstance(num_points, (int, np.integer)) or num_points < 1:
        raise ValueError(f"synthetic shape: num_points must be an int >= 1, got {num_points!r}")


def _rejection_fill(
    propose: Callable[[int, np.random.Generator], tuple[np.ndarray, np.ndarray]],
    num_points: int,
    rng: np.random.Generator,
    acceptance_guess: float = 0.8,
) -> tuple[np.ndarray, np.ndarray]:
    """Calls ``propose(m, rng)`` (which returns only its accepted points) until enough are kept.

    Accepted candidates are i.i.d. from the target density, so keeping the first
    ``num_points`` of them keeps that density.
    """
    _check_count(num_points)
    pts, nrm, have, rate = [], [], 0, acceptance_guess
    while have < num_points:
        m = int((num_points - have) / max(rate, 1e-3) * 1.1) + 64
        p, n = propose(m, rng)
        rate = max(len(p) / m, 1e-3)
        pts.append(p)
        nrm.append(n)
        have += len(p)
    return np.concatenate(pts)[:num_points], np.concatenate(nrm)[:num_points]


def _mix(
    parts: list[tuple[float, SurfaceSampler]], num_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Samples a surface made of pieces, each getting a multinomial share by its area."""
    _check_count(num_points)
    areas = np.array([a for a, _ in parts], dtype=np.float64)
    counts = rng.multinomial(num_points, areas / areas.sum())
    pts, nrm = [], []
    for count, (_, sampler) in zip(counts, parts):
        if count:
            p, n = sampler(int(count), rng)
            pts.append(p)
            nrm.append(n)
    # shuffle so that no prefix of the cloud is biased towards one piece
    order = rng.permutation(num_points)
    return np.concatenate(pts)[order], np.concatenate(nrm)[order]


def _disk(radius: float, z: float, normal_sign: float) -> SurfaceSampler:
    def sample(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        rho = radius * np.sqrt(rng.random(n))  # sqrt: area grows with rho^2
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        pts = np.stack([rho * np.cos(theta), rho * np.sin(theta), np.full(n, z)], axis=1)
        nrm = np.zeros((n, 3))
        nrm[:, 2] = normal_sign
        return pts, nrm

    return sample


# ----------------------------------------------------------------------------- smooth shapes


def sphere(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere; the normal is the point itself."""
    _check_count(num_points)
    u = _directions(num_points, rng)
    return u, u.copy()


ELLIPSOID_AXES = np.array([1.0, 0.75, 0.5])


def ellipsoid(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid with semi-axes :data:`ELLIPSOID_AXES`.

    The linear map ``u -> A u`` from the unit sphere stretches area by
    ``det(A) |A^-1 u|``; rejection on that factor makes the sample area-uniform, and
    ``A^-1 u`` is also the normal direction.
    """
    a = ELLIPSOID_AXES

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        u = _directions(m, rng)
        g = u / a
        stretch = np.linalg.norm(g, axis=1)
        keep = rng.random(m) * (1.0 / a.min()) < stretch
        return u[keep] * a, _unit(g[keep])

    return _rejection_fill(propose, num_points, rng, acceptance_guess=0.6)


CYLINDER_RADIUS, CYLINDER_HALF_HEIGHT = 0.5, 0.5


def cylinder(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Capped cylinder (radius 0.5, z in [-0.5, 0.5]); the cap rims are sharp edges."""
    r, h = CYLINDER_RADIUS, CYLINDER_HALF_HEIGHT

    def side(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        z = rng.uniform(-h, h, n)
        nrm = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
        pts = nrm * r
        pts[:, 2] = z
        return pts, nrm

    return _mix(
        [(2 * np.pi * r * 2 * h, side), (np.pi * r**2, _disk(r, h, 1.0)),
         (np.pi * r**2, _disk(r, -h, -1.0))],
        num_points,
        rng,
    )


CONE_RADIUS, CONE_HEIGHT = 0.5, 1.0


def cone(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cone with its base disk: apex at z = 0.5, base radius 0.5 at z = -0.5."""
    big_r, big_h = CONE_RADIUS, CONE_HEIGHT
    slant = float(np.hypot(big_r, big_h))

    def lateral(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        t = np.sqrt(rng.random(n))  # fraction of the way from apex to base; area ~ t^2
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        c, s = np.cos(theta), np.sin(theta)
        pts = np.stack([t * big_r * c, t * big_r * s, big_h / 2 - t * big_h], axis=1)
        nrm = np.stack([big_h * c, big_h * s, np.full(n, big_r)], axis=1) / slant
        return pts, nrm

    return _mix(
        [(np.pi * big_r * slant, lateral), (np.pi * big_r**2, _disk(big_r, -big_h / 2, -1.0))],
        num_points,
        rng,
    )


TORUS_R, TORUS_TUBE = 0.7, 0.25


def torus(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Torus around z, major radius 0.7, minor radius 0.25 (area element ~ R + r cos v)."""
    big_r, r = TORUS_R, TORUS_TUBE

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        v = rng.uniform(0.0, 2.0 * np.pi, m)
        keep = rng.random(m) * (big_r + r) < big_r + r * np.cos(v)
        v = v[keep]
        u = rng.uniform(0.0, 2.0 * np.pi, len(v))
        nrm = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=1)
        ring = np.stack([big_r * np.cos(u), big_r * np.sin(u), np.zeros(len(v))], axis=1)
        return ring + r * nrm, nrm

    return _rejection_fill(propose, num_points, rng, acceptance_guess=big_r / (big_r + r))


SHEET_AMPLITUDE, SHEET_FREQUENCY = 0.3, 2.0


def sheet(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Open height field ``z = 0.3 sin(2x) cos(2y)`` over ``[-1, 1]^2``.

    The area element ``sqrt(1 + |grad z|^2)`` is at most ``sqrt(1 + (0.3 * 2)^2)``, which
    bounds the rejection step.
    """
    amp, k = SHEET_AMPLITUDE, SHEET_FREQUENCY
    bound = np.sqrt(1.0 + (amp * k) ** 2)

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        xy = rng.uniform(-1.0, 1.0, (m, 2))
        x, y = xy[:, 0], xy[:, 1]
        zx = amp * k * np.cos(k * x) * np.cos(k * y)
        zy = -amp * k * np.sin(k * x) * np.sin(k * y)
        element = np.sqrt(1.0 + zx**2 + zy**2)
        keep = rng.random(m) * bound < element
        pts = np.stack([x, y, amp * np.sin(k * x) * np.cos(k * y)], axis=1)[keep]
        nrm = np.stack([-zx, -zy, np.ones(m)], axis=1)[keep] / element[keep, None]
        return pts, nrm

    return _rejection_fill(propose, num_points, rng, acceptance_guess=0.9)


def plane(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Flat disk of radius 1 in the plane z = 0 (normal +z)."""
    _check_count(num_points)
    return _disk(1.0, 0.0, 1.0)(num_points, rng)


PARABOLOID_RADIUS = 0.7


def paraboloid(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Open cup ``z = x^2 + y^2`` over the disk of radius 0.7.

    The area inside radius ``rho`` is ``pi/6 ((1 + 4 rho^2)^1.5 - 1)``, inverted exactly.
    """
    _check_count(num_points)
    top = (1.0 + 4.0 * PARABOLOID_RADIUS**2) ** 1.5 - 1.0
    w = rng.random(num_points)
    rho = np.sqrt(((1.0 + w * top) ** (2.0 / 3.0) - 1.0) / 4.0)
    theta = rng.uniform(0.0, 2.0 * np.pi, num_points)
    x, y = rho * np.cos(theta), rho * np.sin(theta)
    pts = np.stack([x, y, rho**2], axis=1)
    nrm = _unit(np.stack([-2.0 * x, -2.0 * y, np.ones(num_points)], axis=1))
    return pts, nrm


CAPSULE_RADIUS, CAPSULE_HALF_LENGTH = 0.3, 0.4


def capsule(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Capsule: radius 0.3 around the segment z in [-0.4, 0.4], hemispherical ends."""
    r, h = CAPSULE_RADIUS, CAPSULE_HALF_LENGTH

    def ends(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        u = _directions(n, rng)
        pts = r * u
        pts[:, 2] += np.where(u[:, 2] >= 0.0, h, -h)
        return pts, u

    def side(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        nrm = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
        pts = r * nrm
        pts[:, 2] = rng.uniform(-h, h, n)
        return pts, nrm

    return _mix([(4 * np.pi * r**2, ends), (2 * np.pi * r * 2 * h, side)], num_points, rng)


HELIX_RADIUS, HELIX_PITCH, HELIX_TURNS, HELIX_TUBE = 0.5, 0.1, 2.0, 0.12


def helix(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Open tube of radius 0.12 around the helix ``(0.5 cos t, 0.5 sin t, 0.1 t)``, 2 turns.

    In the Frenet frame (N towards the axis) the area element is
    ``rho |c'| (1 - kappa rho cos v)`` with curvature ``kappa = R / (R^2 + p^2)``.
    """
    big_r, p, rho = HELIX_RADIUS, HELIX_PITCH, HELIX_TUBE
    half_t = np.pi * HELIX_TURNS
    speed = np.hypot(big_r, p)
    kappa = big_r / speed**2

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        v = rng.uniform(0.0, 2.0 * np.pi, m)
        keep = rng.random(m) * (1.0 + kappa * rho) < 1.0 - kappa * rho * np.cos(v)
        v = v[keep]
        t = rng.uniform(-half_t, half_t, len(v))
        ct, st = np.cos(t), np.sin(t)
        centre = np.stack([big_r * ct, big_r * st, p * t], axis=1)
        frenet_n = np.stack([-ct, -st, np.zeros_like(t)], axis=1)
        frenet_b = np.stack([p * st, -p * ct, np.full_like(t, big_r)], axis=1) / speed
        nrm = np.cos(v)[:, None] * frenet_n + np.sin(v)[:, None] * frenet_b
        return centre + rho * nrm, nrm

    return _rejection_fill(propose, num_points, rng, acceptance_guess=0.8)


# ------------------------------------------------------------------------ boxes and polyhedra


def _sample_boxes_surface(
    boxes: np.ndarray, m: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform points on the surfaces of all boxes together (overlaps included).

    Args:
        boxes: (B, 2, 3) lower and upper corners.
        m: number of points.
        rng: random generator.

    Returns:
        (m, 3) points, (m, 3) axis-aligned outward unit normals and (m,) int64 index of the
        box each point was drawn on.
    """
    size = boxes[:, 1] - boxes[:, 0]  # (B, 3)
    # face (b, axis, side) has the area of the two other extents; flat index b*6 + axis*2 + side
    face_area = np.repeat((np.prod(size, axis=1, keepdims=True) / size)[:, :, None], 2, axis=2)
    cum = np.cumsum(face_area.reshape(-1))
    face = np.minimum(np.searchsorted(cum, rng.random(m) * cum[-1], side="right"), len(cum) - 1)
    b, axis, side = face // 6, (face // 2) % 3, face % 2
    pts = boxes[b, 0] + rng.random((m, 3)) * size[b]
    rows = np.arange(m)
    pts[rows, axis] = boxes[b, side, axis]
    nrm = np.zeros((m, 3))
    nrm[rows, axis] = np.where(side == 1, 1.0, -1.0)
    return pts, nrm, b.astype(np.int64)


def _inside_boxes(points: np.ndarray, boxes: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """(N, B) bool: point n lies in the closed box b grown by ``tol``."""
    p = points[:, None, :]
    return ((p >= boxes[None, :, 0] - tol) & (p <= boxes[None, :, 1] + tol)).all(axis=2)


def _union_surface_sampler(boxes: np.ndarray) -> SurfaceSampler:
    """Exterior surface of a union of boxes, with buried and glued faces removed.

    A point of box ``i``'s surface (outward normal ``n``) is kept when ``p + eps n`` lies
    outside every other box: that drops faces buried inside the union, including faces glued
    to another box's face. Where two boxes share a coplanar *exterior* face, only the first
    box contributes (points of box ``i`` inside a closed box ``j < i`` are dropped), so such
    faces are not sampled twice as densely.
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    eps = 1e-9 * float(np.ptp(boxes.reshape(-1, 3), axis=0).max())
    order = np.arange(len(boxes))

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        pts, nrm, owner = _sample_boxes_surface(boxes, m, rng)
        other = order[None, :] != owner[:, None]  # (m, B)
        buried = (_inside_boxes(pts + eps * nrm, boxes) & other).any(axis=1)
        earlier = order[None, :] < owner[:, None]
        shared = (_inside_boxes(pts, boxes, tol=eps) & earlier).any(axis=1)
        keep = ~buried & ~shared
        return pts[keep], nrm[keep]

    return propose


BOX_HALF_EXTENTS = np.array([0.5, 0.4, 0.3])


def box(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box with half extents :data:`BOX_HALF_EXTENTS`."""
    _check_count(num_points)
    corners = np.stack([-BOX_HALF_EXTENTS, BOX_HALF_EXTENTS])[None]
    return _sample_boxes_surface(corners, num_points, rng)[:2]


def cube(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned cube of side 1 centred at the origin."""
    _check_count(num_points)
    return _sample_boxes_surface(np.array([[[-0.5] * 3, [0.5] * 3]]), num_points, rng)[:2]


#: (B, 2, 3) corners of :func:`box_union`: an L-shaped step (two boxes sharing the face
#: z = 0 and the coplanar sides y = +-0.25, x = -0.5, z = -0.5 as a mix of shared exterior
#: and glued faces) and a bar that pierces the lower block along y.
BOX_UNION_BOXES = np.array(
    [
        [[-0.5, -0.25, -0.5], [0.5, 0.25, 0.0]],
        [[-0.5, -0.25, 0.0], [0.0, 0.25, 0.5]],
        [[0.1, -0.45, -0.4], [0.35, 0.45, -0.15]],
    ]
)


def box_union(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Exterior surface of the union of :data:`BOX_UNION_BOXES` (sharp convex and concave edges)."""
    return _rejection_fill(_union_surface_sampler(BOX_UNION_BOXES), num_points, rng, 0.7)


def _convex_polyhedron(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated hull of ``vertices`` with faces ordered so normals point outward."""
    hull = ConvexHull(vertices)
    faces = hull.simplices.astype(np.int64)
    return vertices, _orient_outward(vertices, faces)


def _orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flips faces whose right-hand normal points towards the origin (star-shaped meshes)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    inward = (np.cross(b - a, c - a) * (a + b + c)).sum(axis=1) < 0
    faces = faces.copy()
    faces[inward] = faces[inward][:, [0, 2, 1]]
    return faces


@functools.cache
def icosahedron_mesh() -> tuple[np.ndarray, np.ndarray]:
    """(12, 3) vertices (circumradius 1) and (20, 3) outward faces of the regular icosahedron."""
    base = [(0.0, s1, s2 * _GOLDEN) for s1 in (-1, 1) for s2 in (-1, 1)]
    verts = np.array([np.roll(v, k) for k in range(3) for v in base])
    return _convex_polyhedron(_unit(verts))


@functools.cache
def octahedron_mesh() -> tuple[np.ndarray, np.ndarray]:
    """(6, 3) vertices (circumradius 1) and (8, 3) outward faces of the regular octahedron."""
    return _convex_polyhedron(np.concatenate([np.eye(3), -np.eye(3)]))


STAR_CORE_RADIUS, STAR_SPIKE_RADIUS = 0.55, 1.0


@functools.cache
def star_sharp_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Stellated icosahedron: each face of a core icosahedron replaced by a 3-sided spike.

    Returns:
        (32, 3) vertices and (60, 3) outward faces.
    """
    core_v, core_f = icosahedron_mesh()
    core_v = core_v * STAR_CORE_RADIUS
    apex = _unit(core_v[core_f].mean(axis=1)) * STAR_SPIKE_RADIUS
    verts = np.concatenate([core_v, apex])
    apex_id = len(core_v) + np.arange(len(core_f))
    faces = np.concatenate(
        [np.stack([core_f[:, i], core_f[:, (i + 1) % 3], apex_id], axis=1) for i in range(3)]
    )
    return verts, _orient_outward(verts, faces)


def _mesh_sampler(mesh: Callable[[], tuple[np.ndarray, np.ndarray]]) -> SurfaceSampler:
    def sample(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        _check_count(num_points)
        v, f = mesh()
        pts, nrm, _ = sample_mesh(v, f, num_points, rng)
        return pts, nrm

    return sample


icosahedron = _mesh_sampler(icosahedron_mesh)
icosahedron.__doc__ = "Regular icosahedron, circumradius 1."
octahedron = _mesh_sampler(octahedron_mesh)
octahedron.__doc__ = "Regular octahedron, circumradius 1."
star_sharp = _mesh_sampler(star_sharp_mesh)
star_sharp.__doc__ = "Stellated icosahedron (20 sharp spikes), see :func:`star_sharp_mesh`."


# --------------------------------------------------------------------- smooth radial star

STAR_SMOOTH_BASE, STAR_SMOOTH_BUMP, STAR_SMOOTH_WIDTH = 0.6, 0.4, 0.08


def star_smooth_radius(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Radius of the smooth star along unit directions and its tangential gradient.

    ``r(u) = 0.6 + 0.4 sum_i exp((u . d_i - 1) / 0.08)`` with ``d_i`` the icosahedron's
    vertex directions; a polynomial-free, everywhere smooth function of ``u``.

    Args:
        u: (N, 3) unit directions.

    Returns:
        ``(r, g)``: (N,) radii and (N, 3) gradient of ``r`` on the unit sphere (tangent).
    """
    dirs = icosahedron_mesh()[0]  # (12, 3)
    bump = np.exp((u @ dirs.T - 1.0) / STAR_SMOOTH_WIDTH)  # (N, 12)
    r = STAR_SMOOTH_BASE + STAR_SMOOTH_BUMP * bump.sum(axis=1)
    grad = (STAR_SMOOTH_BUMP / STAR_SMOOTH_WIDTH) * (bump @ dirs)  # ambient gradient (N, 3)
    g = grad - (grad * u).sum(axis=1, keepdims=True) * u
    return r, g


def _radial_area_weight(r: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Area of the radial surface per unit solid angle: ``r^2 sqrt(1 + |g|^2 / r^2)``."""
    return r * np.sqrt(r**2 + (g**2).sum(axis=1))


@functools.cache
def _star_smooth_weight_bound() -> float:
    # A dense Fibonacci grid finds the maximum of a smooth weight to well within the 20%
    # margin; the sampler checks every draw against it and fails loudly if it is exceeded.
    n = 200_000
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    s = np.sqrt(1.0 - z**2)
    u = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)
    return 1.2 * float(_radial_area_weight(*star_smooth_radius(u)).max())


def star_smooth(num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Smooth 12-spike star ``x = r(u) u`` (see :func:`star_smooth_radius`).

    The normal is the gradient of ``|x| - r(x / |x|)``, i.e. ``u - g / r``; directions are
    accepted with probability proportional to the area per solid angle.
    """
    bound = _star_smooth_weight_bound()

    def propose(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        u = _directions(m, rng)
        r, g = star_smooth_radius(u)
        w = _radial_area_weight(r, g)
        if w.max() > bound:
            raise RuntimeError("star_smooth: rejection bound exceeded; raise the margin")
        keep = rng.random(m) * bound < w
        return u[keep] * r[keep, None], _unit(u[keep] - g[keep] / r[keep, None])

    return _rejection_fill(propose, num_points, rng, acceptance_guess=0.55)


# ----------------------------------------------------------------------------- registries

#: Every analytic shape by name.
SYNTHETIC_SHAPES: dict[str, SurfaceSampler] = {
    "sphere": sphere,
    "ellipsoid": ellipsoid,
    "cylinder": cylinder,
    "cone": cone,
    "torus": torus,
    "sheet": sheet,
    "plane": plane,
    "paraboloid": paraboloid,
    "capsule": capsule,
    "helix": helix,
    "box": box,
    "cube": cube,
    "box_union": box_union,
    "icosahedron": icosahedron,
    "octahedron": octahedron,
    "star_sharp": star_sharp,
    "star_smooth": star_smooth,
}


def _box_field(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    return (np.abs(points - centre) - half).max(axis=1)


def _convex_field(mesh: Callable[[], tuple[np.ndarray, np.ndarray]]) -> Callable:
    def field(points: np.ndarray) -> np.ndarray:
        v, f = mesh()
        n = _unit(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]))
        d = (n * v[f[:, 0]]).sum(axis=1)
        return (points @ n.T - d).max(axis=1)

    return field


def _capsule_field(p: np.ndarray) -> np.ndarray:
    z = np.clip(p[:, 2], -CAPSULE_HALF_LENGTH, CAPSULE_HALF_LENGTH)
    return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], axis=1), axis=1) - CAPSULE_RADIUS


def _star_smooth_field(p: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(p, axis=1)
    return norm - star_smooth_radius(p / norm[:, None])[0]


def _rho(p: np.ndarray) -> np.ndarray:
    return np.hypot(p[:, 0], p[:, 1])


#: Implicit functions ``F(points (N, 3)) -> (N,)``: zero on the shape's surface, with the
#: gradient along the normal wherever the surface is smooth (not on sharp edges).
IMPLICIT_SURFACES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sphere": lambda p: np.linalg.norm(p, axis=1) - 1.0,
    "ellipsoid": lambda p: np.linalg.norm(p / ELLIPSOID_AXES, axis=1) - 1.0,
    "cylinder": lambda p: np.maximum(_rho(p) - CYLINDER_RADIUS,
                                     np.abs(p[:, 2]) - CYLINDER_HALF_HEIGHT),
    "cone": lambda p: np.maximum(
        _rho(p) - CONE_RADIUS * (CONE_HEIGHT / 2 - p[:, 2]) / CONE_HEIGHT,
        -p[:, 2] - CONE_HEIGHT / 2,
    ),
    "torus": lambda p: np.hypot(_rho(p) - TORUS_R, p[:, 2]) - TORUS_TUBE,
    "sheet": lambda p: p[:, 2] - SHEET_AMPLITUDE * np.sin(SHEET_FREQUENCY * p[:, 0])
    * np.cos(SHEET_FREQUENCY * p[:, 1]),
    "plane": lambda p: p[:, 2].copy(),
    "paraboloid": lambda p: p[:, 2] - p[:, 0] ** 2 - p[:, 1] ** 2,
    "capsule": _capsule_field,
    "box": lambda p: _box_field(p, -BOX_HALF_EXTENTS, BOX_HALF_EXTENTS),
    "cube": lambda p: _box_field(p, np.full(3, -0.5), np.full(3, 0.5)),
    "box_union": lambda p: np.min(
        np.stack([_box_field(p, b[0], b[1]) for b in BOX_UNION_BOXES]), axis=0
    ),
    "icosahedron": _convex_field(icosahedron_mesh),
    "octahedron": _convex_field(octahedron_mesh),
    "star_smooth": _star_smooth_field,
}
