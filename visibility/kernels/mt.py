"""The Möller–Trumbore ray/triangle kernel (numba) and its numeric policy.

Numeric policy
--------------
- **Relative geometry.** Callers pass the triangle's vertices *relative to the ray origin*, computed in
  float64 (``vertex - origin``) once per vertex and camera (tile path) or per test (BVH path); the same
  subtraction gives the same bits in both, so both paths hit identically. Georeferenced coordinates
  (1e6 and beyond) therefore cost nothing in accuracy: float64 keeps ~1e-10 of a 5e6 coordinate.
- **Möller–Trumbore as derived.** With the origin at 0, solve ``[-D, B-A, C-A] (t, u, v)^T = -A`` by
  Cramer's rule: ``P = D x E2``, ``det = E1 . P``, ``u = (-A) . P / det``, ``Q = (-A) x E1``,
  ``v = D . Q / det``, ``t = E2 . Q / det``. Accept ``t > 0``, ``u >= 0``, ``v >= 0``, ``u + v <= 1``
  (inclusive). ``det > 0`` is a front face (outward normal ``(B-A) x (C-A)`` towards the ray origin);
  ``det == 0`` (ray in the plane, or a zero-area face) never hits. No determinant threshold: a hit that
  exists is reported however thin or grazing the face.
- **Watertight near edges.** Plain M-T in floating point can leak where two faces share an edge: the
  two faces compute their barycentrics with different roundings, and both may reject a ray on the edge.
  When a ray falls within ``EDGE_BAND`` (in barycentric units) of a face's boundary, the face is decided
  instead by the watertight test of Woop, Benthin and Wald (JCGT 2013) in float64: the vertices are
  sheared into the ray's own frame, once per vertex, and each edge function is the 2D cross product of
  its two endpoints. Both faces of a shared edge then see exactly opposite values for that edge (the
  same products, subtracted in the opposite order), so one of them always accepts, and every face
  around a shared vertex uses the same sheared vertex. An edge function that is exactly zero counts as
  inside (inclusive tie rule); the closest hit then breaks equal ``t`` by the smaller face id.
- **Why EDGE_BAND = 1e-7.** M-T's barycentric error is about ``eps * |A| / |E1|`` divided by the sine of
  the incidence angle: ~1e-13 for a unit object of 1e5 faces seen from 1.6 units at 1e-3 rad. 1e-7 is a
  million times that, so a ray on an edge is decided by the watertight test in *every* face that shares
  the edge, while only rays within ~1e-7 of an edge (a negligible share of pixels) pay for it.

- **t_min is 0, exclusive.** Any ``t > 0`` is a hit, so a ray that starts exactly on a surface may report
  that surface; callers that cast from surface points (shadow or occlusion rays) offset the origin or
  compare against a tolerance, as ``visibility.points`` does.

Rays are unit length where the callers make them so; ``t`` is then a distance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Barycentric distance from a face's boundary below which the watertight test decides (see module doc).
EDGE_BAND = 1e-7

INF = np.inf


@njit(cache=True, inline="always")
def mt_det(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """M-T's first half on origin-relative vertices: ``E1 = B - A``, ``E2 = C - A``, ``P = D x E2`` and
    ``det = E1 . P``. Returns (det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz). Shared by every M-T kernel,
    so they round alike. (These helpers take and return flat scalars: nested tuples upset the array
    analysis of the ``prange`` loops that call them.)"""
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    return e1x * px + e1y * py + e1z * pz, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz


@njit(cache=True, inline="always")
def mt_solve(ax, ay, az, dx, dy, dz, inv, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz):
    """M-T's second half, Cramer's rule with ``S = -A`` and ``inv = 1 / det``: ``u = (S . P) inv``,
    ``Q = S x E1``, ``v = (D . Q) inv``, ``t = (E2 . Q) inv``. Returns (t, u, v)."""
    sx, sy, sz = -ax, -ay, -az
    u = (sx * px + sy * py + sz * pz) * inv
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t, u, v


@njit(cache=True)
def shear(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """The watertight test's shear (Woop, Benthin and Wald 2013): kz the dominant axis of the direction,
    kx, ky the next two (cyclic), each vertex moved along D onto the plane through the origin normal to
    axis kz. Returns (a_x, a_y, b_x, b_y, c_x, c_y, a_kz, b_kz, c_kz, d_kz). The axes are not
    swapped for d_kz < 0: a front face then has negative edge functions, which the callers negate
    (exactly the values a swap would give)."""
    adx, ady, adz = abs(dx), abs(dy), abs(dz)
    if adx >= ady and adx >= adz:
        kz = 0
    elif ady >= adz:
        kz = 1
    else:
        kz = 2
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    d = (dx, dy, dz)
    a = (ax, ay, az)
    b = (bx, by, bz)
    c = (cx, cy, cz)
    dkz = d[kz]
    sx = d[kx] / dkz
    sy = d[ky] / dkz
    return (a[kx] - sx * a[kz], a[ky] - sy * a[kz], b[kx] - sx * b[kz], b[ky] - sy * b[kz],
            c[kx] - sx * c[kz], c[ky] - sy * c[kz], a[kz], b[kz], c[kz], dkz)


@njit(cache=True)
def edge_functions(a_x, a_y, b_x, b_y, c_x, c_y):
    """The unnormalised barycentrics of A, B, C: 2D cross products of the sheared edges' endpoints."""
    return c_x * b_y - c_y * b_x, a_x * c_y - a_y * c_x, b_x * a_y - b_y * a_x


@njit(cache=True)
def watertight_inside(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """Woop-Benthin-Wald inside test on origin-relative vertices; returns (inside, w_a, w_b, w_c, det)
    with the unnormalised barycentric weights of A, B, C and their sum ``det`` (sign: M-T's ``det``)."""
    a_x, a_y, b_x, b_y, c_x, c_y, _, _, _, dkz = shear(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    wa, wb, wc = edge_functions(a_x, a_y, b_x, b_y, c_x, c_y)
    if (wa < 0.0 or wb < 0.0 or wc < 0.0) and (wa > 0.0 or wb > 0.0 or wc > 0.0):
        return False, 0.0, 0.0, 0.0, 0.0
    s = wa + wb + wc
    if s == 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    # With (kx, ky, kz) cyclic, a front face (M-T det > 0) gives negative weights when d[kz] < 0.
    if dkz < 0.0:
        wa, wb, wc, s = -wa, -wb, -wc, -s
    return True, wa, wb, wc, s


@njit(cache=True, inline="always")
def intersect(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back):
    """Closest-hit test of one ray from the origin against one triangle.

    Parameters
    ----------
    ax..cz : float64
        Vertices A, B, C relative to the ray origin.
    dx, dy, dz : float64
        Ray direction (unit length for ``t`` to be a distance).
    cull_back : bool
        Reject back faces (M-T ``det < 0``).

    Returns
    -------
    t, u, v : float64
        Hit distance and barycentrics; ``t = inf`` on a miss.
    """
    det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz = mt_det(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    # The accept test as one expression of comparisons (no branch per test): where the ray misses is
    # unpredictable, and the tile loops run this once per pixel and face. The same tests as written out
    # one by one: det neither zero nor NaN (nor negative when culling), t > 0, and no barycentric below
    # -EDGE_BAND (``not (x < -EDGE_BAND)``, so a NaN passes, as it did).
    det_ok = (det > 0.0) | ((det < 0.0) & (not cull_back))
    t, u, v = mt_solve(ax, ay, az, dx, dy, dz, 1.0 / (det if det_ok else 1.0), e1x, e1y, e1z, e2x, e2y, e2z,
                       px, py, pz)
    w = 1.0 - u - v
    hit = det_ok & (t > 0.0) & (not (u < -EDGE_BAND)) & (not (v < -EDGE_BAND)) & (not (w < -EDGE_BAND))
    if hit & ((u < EDGE_BAND) | (v < EDGE_BAND) | (w < EDGE_BAND)):
        inside, wa, wb, wc, s = watertight_inside(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
        if not inside:
            return INF, 0.0, 0.0
        if cull_back and s < 0.0:
            return INF, 0.0, 0.0
        return t, wb / s, wc / s
    return (t if hit else INF), (u if hit else 0.0), (v if hit else 0.0)
