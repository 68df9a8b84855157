"""The hard cases of ray/triangle tests, as seeded geometry (numpy, float64): where methods fail.

Each generator returns rays from the origin (vertices already relative to the ray origin, as the kernels
take them) together with what exact arithmetic says should happen, so a failure is a plain comparison.
Scales are log-uniform over many orders of magnitude, and every generator takes its own
``numpy.random.Generator``, so a case is the same on every run. Used by ``tests/test_stability.py``,
``tests/test_methods.py`` and ``scripts/speed_accuracy.py``; ``pair_inputs`` (with ``camera_frames``) turns a
case into the arguments of ``methods.method_pairs``.
"""

from __future__ import annotations

import numpy as np

#: Targets on edges and vertices are taken only where every incident face is seen at more than this
#: cosine from grazing, so a target rounded by 1e-16 of its coordinates moves the hit by far less than the
#: tie tolerance.
MIN_INCIDENCE_COS = 0.01
#: Interior targets lie at least this far (in barycentric units) from every edge.
INTERIOR_MARGIN = 0.05


def log_uniform(rng, lo, hi, size):
    """Samples spread evenly over the orders of magnitude between ``lo`` and ``hi``."""
    return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size=size)


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _perpendicular(n, rng):
    """A random unit vector perpendicular to each row of ``n`` (unit)."""
    r = rng.normal(size=n.shape)
    return _unit(r - np.einsum("ij,ij->i", r, n)[:, None] * n)


def _interior_weights(rng, n, margin=INTERIOR_MARGIN):
    """Barycentric weights (n, 3), each at least ``margin``."""
    w = rng.dirichlet((2.0, 2.0, 2.0), size=n)
    return margin + (1.0 - 3.0 * margin) * w


def camera_frames(d, rng, max_angle=0.5):
    """Rotations (N, 3, 3), world to camera, whose optical axis lies within ``max_angle`` rad of each ray
    ``d`` (N, 3) unit, in a random direction: the ray is one pixel of a camera looking near it."""
    n = len(d)
    off = _perpendicular(d, rng) * np.tan(rng.uniform(0.0, max_angle, n))[:, None]
    z = _unit(d + off)
    x = _perpendicular(z, rng)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def pair_inputs(a, b, c, d, R):
    """The arguments of ``methods.method_pairs`` (after ``code``) for rays ``d`` from the origin against
    triangles ``a, b, c`` (all (N, 3) float64) seen by cameras of rotation ``R`` ((N, 3, 3) or (3, 3), world
    to camera): world-axis vertices, camera-frame vertices, the ray, its undistorted normalised ``(x, y)``
    and its camera-frame z. Returns a tuple of float64 arrays; cast them to the method's precision."""
    R = np.broadcast_to(R, (len(d), 3, 3))
    pa, pb, pc, dc = (np.einsum("nij,nj->ni", R, p) for p in (a, b, c, d))
    xy = dc[:, :2] / dc[:, 2:3]
    return a, b, c, pa, pb, pc, d, xy, dc[:, 2].copy()


def in_front(*inputs):
    """Rows of ``pair_inputs`` results whose camera-frame vertices all lie in front of the camera (z > 0):
    the cases below keep only those, so that a vertex behind the camera (a case of its own) does not count
    against the 2D method everywhere else."""
    keep = np.ones(len(inputs[0][0]), bool)
    for _, _, _, pa, pb, pc, *_ in inputs:
        keep &= (pa[:, 2] > 0) & (pb[:, 2] > 0) & (pc[:, 2] > 0)
    return keep


def select(inputs, keep):
    """The rows ``keep`` of a ``pair_inputs`` tuple."""
    return tuple(x[keep] for x in inputs)


# ------------------------------------------------------------------------ shared edges and vertices
def shared_edges(rng, n, scale=(1e-2, 1e4)):
    """Faces ABC and BAD sharing edge AB, a ray from a random origin through an exact edge point, kept where
    C and D lie on opposite sides of the plane (O, A, B): the ray passes from one face to the other and
    must hit one of them. Returns (A, B, C, D, d) relative to the origin, d unit."""
    s_ = log_uniform(rng, *scale, (n, 1))
    A, B, C, D = (rng.normal(size=(n, 3)) * s_ for _ in range(4))
    s = rng.uniform(0.01, 0.99, size=(n, 1))
    O = rng.normal(size=(n, 3)) * s_ * log_uniform(rng, 1.0, 100.0, (n, 1))
    d = _unit(A + s * (B - A) - O)
    plane = np.cross(A - O, B - O)
    k = np.einsum("ij,ij->i", plane, C - O) * np.einsum("ij,ij->i", plane, D - O) < 0
    return A[k] - O[k], B[k] - O[k], C[k] - O[k], D[k] - O[k], d[k]


def vertex_fans(rng, n_fans, scale=(1e-2, 1e4)):
    """Fans of 3..9 faces around a vertex V, seen from one side, and a ray through V exactly.

    Returns (a, b, c, d, fan) with one row per face, relative to the ray origin; ``fan`` (rows,) numbers the
    fans, and a ray leaks when no face of its fan hits."""
    rows = []
    for i in range(n_fans):
        for _ in range(20):
            k = int(rng.integers(3, 10))
            scale_ = float(log_uniform(rng, *scale, 1)[0])
            V = rng.normal(size=3) * scale_
            normal = _unit(rng.normal(size=3))
            e1 = _unit(np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0]))
            e2 = np.cross(normal, e1)
            theta = np.sort(rng.uniform(0, 2 * np.pi, k))
            gaps = np.diff(np.concatenate([theta, theta[:1] + 2 * np.pi]))
            if gaps.max() >= np.pi * 0.9:  # the fan must surround the vertex
                continue
            r = scale_ * rng.uniform(0.2, 1.0, k)
            ring = V + r[:, None] * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2) \
                + 0.1 * scale_ * rng.normal(size=(k, 1)) * normal
            O = V + scale_ * float(log_uniform(rng, 1.0, 100.0, 1)[0]) * (normal + 0.3 * rng.normal(size=3))
            d = (V - O) / np.linalg.norm(V - O)
            a = np.broadcast_to(V - O, (k, 3)).copy()
            b, c = ring - O, np.roll(ring, -1, axis=0) - O
            facing = np.cross(b - a, c - a) @ d
            if not (np.all(facing < 0) or np.all(facing > 0)):  # seen from O the fan must not fold over
                continue
            rows.append((a, b, c, np.broadcast_to(d, (k, 3)).copy(), np.full(k, i)))
            break
    return tuple(np.concatenate(x) for x in zip(*rows))


def edge_and_vertex_targets(v, f, origin, points_per_edge, rng, min_cos=MIN_INCIDENCE_COS):
    """Points on shared edges and at vertices of a closed mesh where a ray from ``origin`` crosses the
    surface: every face incident to the point faces the origin (the ray passes from one side of all of them
    to the other), at more than ``min_cos`` from grazing.

    Returns
    -------
    points : (N, 3) float64
        Edge points first, then vertices.
    edge_faces : (N_edge, 2) int64
        The two faces of each edge point's edge (the first ``N_edge`` points).
    """
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    to_origin = origin - tri[:, 0]
    cos = np.einsum("ij,ij->i", n, to_origin) / (np.linalg.norm(n, axis=1) * np.linalg.norm(to_origin, axis=1))
    front = cos > min_cos
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    face_of = np.tile(np.arange(len(f)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, face_of = e[order], face_of[order]
    first = np.nonzero(np.all(e[:-1] == e[1:], axis=1))[0]
    pair = np.stack([face_of[first], face_of[first + 1]], axis=1)
    keep = front[pair[:, 0]] & front[pair[:, 1]]
    edges, pair = e[first][keep], pair[keep]
    s = rng.uniform(0.02, 0.98, size=(len(edges), points_per_edge))
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    pts = (a[:, None, :] * (1 - s[..., None]) + b[:, None, :] * s[..., None]).reshape(-1, 3)
    all_front = np.ones(len(v), bool)
    np.logical_and.at(all_front, f.ravel(), np.repeat(front, 3))
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    return np.concatenate([pts, v[all_front & used]]), np.repeat(pair, points_per_edge, axis=0)


# ----------------------------------------------------------------------------------- thin and grazing
def grazing(rng, n, angles=(1e-6, 1e-1), scale=(1e-2, 1e4)):
    """Rays meeting a triangle at an interior point (``INTERIOR_MARGIN``) at a small angle to its plane,
    log-uniform over ``angles`` (rad). Returns (a, b, c, d, t_true, angle)."""
    s = log_uniform(rng, *scale, (n, 1))
    normal = _unit(rng.normal(size=(n, 3)))
    e1 = _perpendicular(normal, rng)
    e2 = np.cross(normal, e1)
    # a well-shaped triangle around the target P, in the plane
    ang = rng.uniform(0, 2 * np.pi, (n, 1)) + np.array([0.0, 2.1, 4.2]) + rng.uniform(-0.3, 0.3, (n, 3))
    r = s * rng.uniform(0.5, 1.0, (n, 3))
    P = rng.normal(size=(n, 3)) * s * 10
    verts = P[:, None, :] + r[..., None] * (np.cos(ang)[..., None] * e1[:, None] + np.sin(ang)[..., None] * e2[:, None])
    w = _interior_weights(rng, n)
    P = np.einsum("nk,nkj->nj", w, verts)
    theta = log_uniform(rng, *angles, n)
    T = _perpendicular(normal, rng)
    side = np.where(rng.random(n) < 0.5, 1.0, -1.0)[:, None]
    d = _unit(np.cos(theta)[:, None] * T - side * np.sin(theta)[:, None] * normal)
    L = s[:, 0] * log_uniform(rng, 1.0, 100.0, n)
    O = P - L[:, None] * d
    rel = verts - O[:, None, :]
    return rel[:, 0], rel[:, 1], rel[:, 2], d, L, theta


def _ray_through(rng, points, s, cos_min=0.3, normals=None):
    """Origins at a distance of 1..100 x ``s`` from each point, not more than acos(cos_min) off the normal."""
    n = len(points)
    if normals is None:
        normals = _unit(rng.normal(size=(n, 3)))
    tilt = _perpendicular(normals, rng) * np.tan(rng.uniform(0, np.arccos(cos_min), n))[:, None]
    side = np.where(rng.random(n) < 0.5, 1.0, -1.0)[:, None]
    d = _unit(side * normals + tilt)
    L = s[:, 0] * log_uniform(rng, 1.0, 100.0, n)
    return points - L[:, None] * d, d, L


def slivers_and_needles(rng, n, aspect=(1e-8, 1e-2), scale=(1e-2, 1e4)):
    """Half slivers (C at ``aspect`` x |AB| from the middle of AB), half needles (|AB| = ``aspect`` x |AC|),
    each with a ray through an interior point (``INTERIOR_MARGIN``) at a safe incidence. Every ray must
    hit. Returns (a, b, c, d, t_true, aspect)."""
    s = log_uniform(rng, *scale, (n, 1))
    asp = log_uniform(rng, *aspect, n)
    normal = _unit(rng.normal(size=(n, 3)))
    e1 = _perpendicular(normal, rng)
    e2 = np.cross(normal, e1)
    centre = rng.normal(size=(n, 3)) * s * 10
    sliver = rng.random(n) < 0.5
    A = np.where(sliver[:, None], centre - s * e1, centre)
    B = np.where(sliver[:, None], centre + s * e1, centre + asp[:, None] * s * e1)
    C = np.where(sliver[:, None], centre + asp[:, None] * s * e2, centre + s * e2 + 0.5 * asp[:, None] * s * e1)
    w = _interior_weights(rng, n, 0.15)
    P = w[:, :1] * A + w[:, 1:2] * B + w[:, 2:] * C
    O, d, L = _ray_through(rng, P, s, normals=normal)
    return A - O, B - O, C - O, d, L, asp


def zero_area(rng, n, scale_exp=(-6, 12)):
    """Exactly degenerate triangles (repeated vertex, or three collinear points), on a dyadic grid so that
    the degeneracy survives relative coordinates and float32 alike, with rays through points of the
    segment. Nothing may be hit. Returns (a, b, c, d)."""
    e = rng.integers(*scale_exp, size=(n, 1)).astype(float)
    unit = 2.0 ** e
    A = rng.integers(-64, 64, size=(n, 3)) * unit
    B = A + rng.integers(1, 16, size=(n, 3)) * unit
    repeated = rng.random(n) < 0.5
    C = np.where(repeated[:, None], B, A + 2 * (B - A))
    s = rng.integers(1, 8, size=(n, 1)) / 8.0
    P = A + s * (B - A)
    O = P + rng.integers(-64, 64, size=(n, 3)) * unit * 4
    d = _unit(P - O)
    return A - O, B - O, C - O, d


# --------------------------------------------------------------------------------- depth resolution
def tiny_far_pairs(rng, n, size=(1e-7, 1e-3), gap=(1e-6, 1e-3), distance=(1.0, 1e4)):
    """A tiny triangle far away (size x distance across) in front of a copy of it scaled by (1 + gap) from
    the origin (the same silhouette, a relative depth gap behind), a ray through an interior point. The
    front face must win; the back face has the *smaller* id, so a tie counts as a failure.
    Returns (front (a, b, c), back (a, b, c), d, t_true)."""
    D = log_uniform(rng, *distance, n)
    sz = log_uniform(rng, *size, n) * D
    g = log_uniform(rng, *gap, n)
    d = _unit(rng.normal(size=(n, 3)))
    normal = _unit(-d + 0.5 * _perpendicular(d, rng) * rng.random((n, 1)))
    e1 = _perpendicular(normal, rng)
    e2 = np.cross(normal, e1)
    P = D[:, None] * d
    ang = rng.uniform(0, 2 * np.pi, (n, 1)) + np.array([0.0, 2.1, 4.2])
    verts = P[:, None, :] + sz[:, None, None] * (np.cos(ang)[..., None] * e1[:, None] + np.sin(ang)[..., None] * e2[:, None])
    w = _interior_weights(rng, n)
    P = np.einsum("nk,nkj->nj", w, verts)
    t = np.linalg.norm(P, axis=1)
    d = P / t[:, None]
    back = verts * (1.0 + g)[:, None, None]
    return (verts[:, 0], verts[:, 1], verts[:, 2]), (back[:, 0], back[:, 1], back[:, 2]), d, t


def coplanar_pairs(rng, n, scale=(1e-2, 1e4)):
    """Two different triangles in one plane that overlap (the second is the first turned about its centroid
    and rescaled), a ray through a point inside both. Returns (first (a, b, c), second (a, b, c), d)."""
    s = log_uniform(rng, *scale, (n, 1))
    normal = _unit(rng.normal(size=(n, 3)))
    e1 = _perpendicular(normal, rng)
    e2 = np.cross(normal, e1)
    centre = rng.normal(size=(n, 3)) * s * 10
    base = np.array([0.0, 2.0944, 4.1888])

    def tri(phase, radius):
        ang = phase + base
        return centre[:, None, :] + radius[:, None, None] * s[:, None, :] * (
            np.cos(ang)[..., None] * e1[:, None] + np.sin(ang)[..., None] * e2[:, None])

    first = tri(rng.uniform(0, 2 * np.pi, (n, 1)), np.ones(n))
    second = tri(rng.uniform(0, 2 * np.pi, (n, 1)), rng.uniform(0.9, 1.1, n))
    # a point well inside both: near the common centroid (the inscribed circle has radius s/2)
    P = centre + 0.25 * s * (rng.uniform(-1, 1, (n, 1)) * e1 + rng.uniform(-1, 1, (n, 1)) * e2)
    O, d, _ = _ray_through(rng, P, s, normals=normal)
    rel = lambda t: (t[:, 0] - O, t[:, 1] - O, t[:, 2] - O)  # noqa: E731
    return rel(first), rel(second), d


def faces_around_origin(rng, n_vertices=60, n_faces=40):
    """A random triangle soup around the origin (vertices in [-1, 1] x [-3, 3] x [-1, 1], faces of three
    distinct vertices), so that a camera at the origin looking along y has faces on both sides of its
    plane, many with a vertex behind it. Returns (vertices (V, 3), faces (F, 3))."""
    v = rng.uniform(-1, 1, size=(n_vertices, 3))
    v[:, 1] *= 3.0
    f = rng.integers(0, n_vertices, size=(n_faces, 3))
    return v, f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
