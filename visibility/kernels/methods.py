"""The ray/triangle methods side by side (numba), each in float32 and float64, for the speed/accuracy chart.

How to add a method
-------------------
1. Write its kernel here as a function of origin-relative inputs (see ``method_hit`` for the arguments),
   generic over the float type: every constant goes through ``like(x, value)``, so float32 inputs keep
   float32 arithmetic (a Python float literal would silently promote it to float64).
2. Give it the next code in ``METHODS`` and a branch in ``method_hit``.
3. Add its numpy reference to ``visibility.kernels.reference`` (``method_pairs``); ``tests/test_methods.py``
   and ``tests/test_stability.py`` are parametrised over ``METHODS`` and pick it up.

Numeric policy, shared by every method
--------------------------------------
- **Relative geometry, then the precision.** The tile path makes the vertices relative to the camera
  centre in float64 (``vertex - centre``) and rotates them into the camera frame in float64; the float32
  variants round those to float32 *afterwards*, together with the float64 ray, and do all of the method's
  arithmetic in float32. The rounding of a float32 coordinate is ``EPS32 = 2**-24`` (~6e-8) of its size,
  so only the scene's extent *as seen from the camera* matters, never where it sits in the world.
- **Inclusive tests, closest t > 0.** Every method accepts a point on an edge (weights ``>= 0``), reports
  ``t = inf`` on a miss, and the tile loop keeps the closest hit, equal ``t`` broken by the smaller face id.
- **IEEE division.** The kernels that run these methods are compiled with ``error_model="numpy"``: a
  division by zero gives inf or NaN, which every test above reads as a miss, instead of raising.
- **Back faces.** ``cull_back`` rejects faces whose outward normal ``(B-A) x (C-A)`` points away from the
  ray origin (M-T ``det < 0``), in every method by that method's own sign.
- **One call per pair.** The methods are compiled as functions of their own and called from the loops
  (not inlined by numba): inlining all six into a tile kernel took 25 s of compilation per kernel variant
  instead of 7 s, for 2-3 % of speed, which every method pays alike. The default configuration does not
  pay it: it runs the engine's own kernels, where ``mt.intersect`` is inlined.

The methods
-----------
``moller_trumbore_watertight`` (the engine's kernel, ``mt.intersect``)
    Möller–Trumbore with the Woop–Benthin–Wald test within ``EDGE_BAND`` of an edge (see ``mt``). In
    float32 the band is ``EDGE_BAND_F32``: float32 M-T errs by ~``EPS32 * |A| / |E1|`` over the sine of
    the incidence angle, ~2e-3 for a unit mesh of 1e5 faces at 1e-2 rad, so 1e-2 covers that and more.
``moller_trumbore``
    Cramer's rule exactly as derived, no determinant threshold (``det == 0`` never hits).
``moller_trumbore_eps``
    The same with the original paper's threshold: ``|det| < MT_PAPER_EPS = 1e-6`` is a miss. ``det``
    has units of length squared (``E1 . (D x E2)`` with a unit ``D``), so the threshold is absolute: it
    rejects small triangles and grazing rays (``|E1| |E2| sin(angle) < 1e-6``) wherever they are.
``plane``
    The traditional two steps: ``t = (A . N) / (D . N)`` with ``N = (B-A) x (C-A)``, the point
    ``P = t D``, then the same-side test of ``P`` against the three edges (``N . ((C-B) x (P-B))`` etc.),
    which are also the unnormalised barycentrics.
``barycentric_2d``
    As a rasterizer does it: project the camera-frame vertices (``x/z, y/z``), the pixel's own undistorted
    normalised coordinates against the three 2D edge functions (one 2D cross product each) over the
    projected area, perspective-correct depth ``1/z = sum(l_i / z_i)``, ``(u, v) = (l_1 z / z_B,
    l_2 z / z_C)``, ``t = z / d_z``. A face with a vertex at ``z <= 0`` is not drawn (a rasterizer would
    clip it against a near plane; this one does not, and the stability table shows what that costs).
``watertight``
    Woop, Benthin and Wald (JCGT 2013), the full test: permute so the direction's largest component is
    z (swapping x and y when it is negative, to keep the winding), shear the vertices into the ray's
    frame, edge functions as 2D cross products of sheared vertices, recomputed in float64 when one is
    exactly 0 in float32 (as in the paper), ``t`` from the scaled sheared z. Watertight by construction:
    both faces of a shared edge compute the same products. The robustness reference of the chart.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

from .floats import U32
from .mt import edge_functions, intersect, mt_det, mt_solve, shear

#: Each method's code inside the kernels (compile-time constants: a predictable branch per ray/triangle pair).
MT_WATERTIGHT, MT, MT_EPS, PLANE, BARYCENTRIC_2D, WATERTIGHT = range(6)
#: The methods by name, as the API and the CLI take them.
METHODS = {
    "moller_trumbore_watertight": MT_WATERTIGHT,
    "moller_trumbore": MT,
    "moller_trumbore_eps": MT_EPS,
    "plane": PLANE,
    "barycentric_2d": BARYCENTRIC_2D,
    "watertight": WATERTIGHT,
}
PRECISIONS = ("float32", "float64")
#: What a back face is to every caster and the rasterizer: hit like any face, or passed through.
BACKFACE_MODES = ("count", "cull")
#: The engine's own kernel (``mt.intersect``); with float64 it runs the unchanged default tile kernels.
DEFAULT_METHOD = "moller_trumbore_watertight"
#: The float64 watertight test: the reference every method is compared with in the chart.
REFERENCE = ("watertight", "float64")

#: Möller & Trumbore (1997), ``#define EPSILON 0.000001``: |det| below this is a miss.
MT_PAPER_EPS = 1e-6
#: Float32 variant of ``mt.EDGE_BAND`` (see the module docstring).
EDGE_BAND_F32 = 1e-2
#: Relative rounding of a float32 coordinate (half an ulp of 1).
EPS32 = U32

INF = np.inf


def like(x, value):
    """``value`` as the float type of ``x`` (inside numba: float32 stays float32)."""
    return type(x)(value)


@overload(like, inline="always")
def _like(x, value):
    if isinstance(x, types.Float) and x.bitwidth == 32:
        return lambda x, value: np.float32(value)
    return lambda x, value: np.float64(value)


def dtype_of(precision: str):
    """numpy dtype of a precision name; raises ValueError on an unknown one."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return np.float32 if precision == "float32" else np.float64


def method_code(method: str) -> int:
    """Kernel code of a method name; raises ValueError on an unknown one."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {tuple(METHODS)}, got {method!r}")
    return METHODS[method]


# --------------------------------------------------------------------------------------- kernels
@njit(cache=True)
def moller_trumbore(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back, eps):
    """Cramer's rule on origin-relative vertices; ``|det| <= eps`` is a miss (``eps = 0``: none).
    Returns (t, u, v, det) in the inputs' float type, ``t = inf`` on a miss."""
    zero = like(dx, 0.0)
    one = like(dx, 1.0)
    det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz = mt_det(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    if not (abs(det) > eps) or (cull_back and det < zero):
        return like(dx, INF), zero, zero, det
    t, u, v = mt_solve(ax, ay, az, dx, dy, dz, one / det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz)
    if not (t > zero) or u < zero or v < zero or u + v > one:
        return like(dx, INF), zero, zero, det
    return t, u, v, det


@njit(cache=True)
def watertight_weights(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """Woop–Benthin–Wald inside test. Returns (inside, w_a, w_b, w_c, det, T): the edge functions
    (unnormalised barycentrics of A, B, C), their sum (the sign of M-T's ``det``) and ``T = t * det``."""
    zero = like(dx, 0.0)
    one = like(dx, 1.0)
    a_x, a_y, b_x, b_y, c_x, c_y, a_kz, b_kz, c_kz, dkz = shear(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    wu, wv, ww = edge_functions(a_x, a_y, b_x, b_y, c_x, c_y)
    if wu == zero or wv == zero or ww == zero:
        # the paper's fallback: an edge function exactly 0 in float is recomputed in double
        # (in float64 this recomputes the same values)
        wu = like(dx, np.float64(c_x) * np.float64(b_y) - np.float64(c_y) * np.float64(b_x))
        wv = like(dx, np.float64(a_x) * np.float64(c_y) - np.float64(a_y) * np.float64(c_x))
        ww = like(dx, np.float64(b_x) * np.float64(a_y) - np.float64(b_y) * np.float64(a_x))
    if dkz < zero:  # keep the winding: a front face has det > 0 whatever the direction's sign
        wu, wv, ww = -wu, -wv, -ww
    sz = one / dkz
    det = wu + wv + ww
    inside = not ((wu < zero or wv < zero or ww < zero) and (wu > zero or wv > zero or ww > zero)) and det != zero
    tt = wu * (sz * a_kz) + wv * (sz * b_kz) + ww * (sz * c_kz)
    return inside, wu, wv, ww, det, tt


@njit(cache=True)
def watertight(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back):
    """Woop, Benthin and Wald (2013) on origin-relative vertices. Returns (t, u, v), ``t = inf`` on a miss."""
    zero = like(dx, 0.0)
    one = like(dx, 1.0)
    inside, wu, wv, ww, det, tt = watertight_weights(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    if not inside or (cull_back and det < zero):
        return like(dx, INF), zero, zero
    if not ((tt > zero and det > zero) or (tt < zero and det < zero)):  # t > 0
        return like(dx, INF), zero, zero
    inv = one / det
    return tt * inv, wv * inv, ww * inv


@njit(cache=True)
def plane(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back):
    """Plane first, ``t = (A . N) / (D . N)``, then the same-side test of ``P = t D``. Returns (t, u, v)."""
    zero = like(dx, 0.0)
    miss = like(dx, INF)
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    dn = dx * nx + dy * ny + dz * nz
    if dn == zero or not (dn == dn) or (cull_back and dn > zero):  # parallel (or zero-area), or a back face
        return miss, zero, zero
    t = (ax * nx + ay * ny + az * nz) / dn
    if not (t > zero):
        return miss, zero, zero
    px, py, pz = t * dx, t * dy, t * dz
    # weight of A: edge B -> C; of B: edge C -> A; of C: edge A -> B
    fx, fy, fz = cx - bx, cy - by, cz - bz
    gx, gy, gz = px - bx, py - by, pz - bz
    wa = nx * (fy * gz - fz * gy) + ny * (fz * gx - fx * gz) + nz * (fx * gy - fy * gx)
    fx, fy, fz = ax - cx, ay - cy, az - cz
    gx, gy, gz = px - cx, py - cy, pz - cz
    wb = nx * (fy * gz - fz * gy) + ny * (fz * gx - fx * gz) + nz * (fx * gy - fy * gx)
    fx, fy, fz = e1x, e1y, e1z
    gx, gy, gz = px - ax, py - ay, pz - az
    wc = nx * (fy * gz - fz * gy) + ny * (fz * gx - fx * gz) + nz * (fx * gy - fy * gx)
    if wa < zero or wb < zero or wc < zero:
        return miss, zero, zero
    nn = nx * nx + ny * ny + nz * nz
    return t, wb / nn, wc / nn


@njit(cache=True)
def barycentric_2d(pax, pay, paz, pbx, pby, pbz, pcx, pcy, pcz, x, y, ray_z, cull_back):
    """2D coverage on the image plane, as a rasterizer: camera-frame vertices (relative to the centre),
    the pixel's undistorted normalised ``(x, y)`` and its unit ray's camera-frame z. Returns (t, u, v)."""
    zero = like(x, 0.0)
    one = like(x, 1.0)
    miss = like(x, INF)
    if not (paz > zero and pbz > zero and pcz > zero):  # not drawn without near-plane clipping
        return miss, zero, zero
    xa, ya = pax / paz, pay / paz
    xb, yb = pbx / pbz, pby / pbz
    xc, yc = pcx / pcz, pcy / pcz
    area = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    if area == zero or not (area == area) or (cull_back and area > zero):  # front faces are clockwise here
        return miss, zero, zero
    la = (xc - xb) * (y - yb) - (yc - yb) * (x - xb)
    lb = (xa - xc) * (y - yc) - (ya - yc) * (x - xc)
    lc = (xb - xa) * (y - ya) - (yb - ya) * (x - xa)
    if area > zero:
        if la < zero or lb < zero or lc < zero:
            return miss, zero, zero
    elif la > zero or lb > zero or lc > zero:
        return miss, zero, zero
    inv = one / area
    la, lb, lc = la * inv, lb * inv, lc * inv
    wa, wb, wc = la / paz, lb / pbz, lc / pcz
    z = one / (wa + wb + wc)
    return z / ray_z, wb * z, wc * z


@njit(cache=True)
def moller_trumbore_watertight_f32(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back):
    """``mt.intersect`` in the inputs' type (the same ``mt_det``/``mt_solve`` core), with ``EDGE_BAND_F32``
    as the band. Its band cases go to the paper's full test (``watertight_weights``, which recomputes an
    edge function that is exactly 0 in float32 in double); the engine's float64-only fallback
    (``mt.watertight_inside``) has no use for that step and stays the smaller kernel. Both share
    ``mt.shear`` and ``mt.edge_functions``."""
    zero = like(dx, 0.0)
    one = like(dx, 1.0)
    band = like(dx, EDGE_BAND_F32)
    miss = like(dx, INF)
    det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz = mt_det(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    if not (det > zero or det < zero) or (cull_back and det < zero):
        return miss, zero, zero
    t, u, v = mt_solve(ax, ay, az, dx, dy, dz, one / det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz)
    if not (t > zero):
        return miss, zero, zero
    w = one - u - v
    if u < -band or v < -band or w < -band:
        return miss, zero, zero
    if u < band or v < band or w < band:
        inside, wa, wb, wc, s, _ = watertight_weights(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
        if not inside or (cull_back and s < zero):
            return miss, zero, zero
        u = wb / s
        v = wc / s
    return t, u, v


@njit(cache=True)
def method_hit(code, ax, ay, az, bx, by, bz, cx, cy, cz, pa, pb, pc, dx, dy, dz, x, y, ray_z, cull_back):
    """One ray from the origin against one triangle by the method ``code`` (``METHODS``).

    Parameters
    ----------
    code : int
    ax..cz : float32 or float64
        World-axis vertices relative to the ray origin (the precision of the method).
    pa, pb, pc : (3,) arrays of the same type
        The same vertices in the camera frame (``barycentric_2d`` only).
    dx, dy, dz : same type
        Unit ray direction, world axes.
    x, y, ray_z : same type
        The pixel's undistorted normalised coordinates and its unit ray's camera-frame z
        (``barycentric_2d`` only).
    cull_back : bool

    Returns
    -------
    t, u, v : float64
        ``t = inf`` on a miss.
    """
    if code == MT_WATERTIGHT:
        if isinstance_f64(dx):
            return intersect(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back)
        t, u, v = moller_trumbore_watertight_f32(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back)
    elif code == MT:
        t, u, v, _ = moller_trumbore(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back, like(dx, 0.0))
    elif code == MT_EPS:
        t, u, v, _ = moller_trumbore(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back,
                                     like(dx, MT_PAPER_EPS))
    elif code == PLANE:
        t, u, v = plane(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back)
    elif code == BARYCENTRIC_2D:
        t, u, v = barycentric_2d(pa[0], pa[1], pa[2], pb[0], pb[1], pb[2], pc[0], pc[1], pc[2], x, y, ray_z,
                                 cull_back)
    else:  # WATERTIGHT
        t, u, v = watertight(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back)
    return np.float64(t), np.float64(u), np.float64(v)


def isinstance_f64(x):
    """True when ``x`` is float64 (resolved at compile time inside numba)."""
    return isinstance(x, (float, np.float64))


@overload(isinstance_f64, inline="always")
def _isinstance_f64(x):
    is64 = isinstance(x, types.Float) and x.bitwidth == 64
    return lambda x: is64


@njit(cache=True, error_model="numpy")
def method_pairs(code, a, b, c, pa, pb, pc, d, xy, ray_z, cull_back):
    """``method_hit`` over (N,) independent pairs (row k: ray k from the origin against triangle k).

    Parameters
    ----------
    a, b, c, pa, pb, pc, d : (N, 3) float32 or float64
    xy : (N, 2), ray_z : (N,) of the same type

    Returns
    -------
    t, u, v : (N,) float64
    """
    n = a.shape[0]
    t = np.empty(n)
    u = np.empty(n)
    v = np.empty(n)
    for k in range(n):
        t[k], u[k], v[k] = method_hit(code, a[k, 0], a[k, 1], a[k, 2], b[k, 0], b[k, 1], b[k, 2],
                                      c[k, 0], c[k, 1], c[k, 2], pa[k], pb[k], pc[k], d[k, 0], d[k, 1], d[k, 2],
                                      xy[k, 0], xy[k, 1], ray_z[k], cull_back)
    return t, u, v


# ------------------------------------------------------------------- model no more than the scene needs
#: The precision ``Scene.cast`` uses when none is asked for. Measured on this project's 2-core machines
#: (README.md, section "Ray/triangle methods"): float32 is no faster than float64, in the engine (same Mrays
#: per CPU-second within noise) or in the kernels alone (same pairs/s, single thread): numba emits scalar
#: code, and a scalar float32 multiply costs what a float64 one does. The float32 variants also fail
#: stability cases float64 passes (grazing depth, slivers, tiny far triangles). So the default is float64
#: everywhere; ``float32_suffices`` tells a user who asks for float32 whether the scene allows it.
DEFAULT_PRECISION = "float64"
#: float32 is accurate enough when rounding the rays and the camera-relative vertices moves an image point
#: by at most this many pixels ...
FLOAT32_PIXEL_TOL = 1e-3
#: ... and moves a vertex by at most this share of the thinnest triangle's height (no face collapses or
#: flips, its barycentrics shift by at most this much).
FLOAT32_SHAPE_TOL = 1e-2


def float32_error_bounds(verts_rel, faces, face_ok, focal_px):
    """Worst-case effect of rounding camera-relative geometry and rays to float32.

    A coordinate rounds by ``EPS32`` of itself, so a point at distance ``r`` from the centre moves by at most
    ``sqrt(3) EPS32 r`` and a unit ray turns by ``sqrt(3) EPS32``: seen from the centre both are angles
    independent of ``r``, ``2 sqrt(3) EPS32 f`` pixels together at focal length ``f`` (px). Against the
    scene, the farthest vertex (``r_max``) moves by ``sqrt(3) EPS32 r_max``, compared with the smallest
    triangle height ``h_min`` (twice the area over the longest edge: slivers and needles both count).

    Parameters
    ----------
    verts_rel : (V, 3) float64
        Vertices minus the camera centre.
    faces : (F, 3) int
    face_ok : (F,) bool
    focal_px : float
        The larger focal length, in pixels.

    Returns
    -------
    dict
        ``pixel_px`` (image error, pixels), ``shape`` (vertex error over ``h_min``), ``r_max``, ``h_min``.
    """
    f = np.asarray(faces)[np.asarray(face_ok, bool)]
    if len(f) == 0:
        return {"pixel_px": 2 * np.sqrt(3) * EPS32 * focal_px, "shape": 0.0, "r_max": 0.0, "h_min": np.inf}
    tri = np.asarray(verts_rel, dtype=np.float64)[f]
    r_max = float(np.sqrt((tri ** 2).sum(axis=2)).max())
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.linalg.norm(tri - tri[:, [1, 2, 0]], axis=2).max(axis=1)
    h_min = float((area2 / longest).min())
    return {"pixel_px": 2 * np.sqrt(3) * EPS32 * focal_px, "shape": np.sqrt(3) * EPS32 * r_max / h_min,
            "r_max": r_max, "h_min": h_min}


def float32_suffices(verts_rel, faces, face_ok, focal_px) -> bool:
    """True when float32 relative to the camera keeps the image within ``FLOAT32_PIXEL_TOL`` and every
    triangle within ``FLOAT32_SHAPE_TOL`` of its height (see ``float32_error_bounds``)."""
    b = float32_error_bounds(verts_rel, faces, face_ok, focal_px)
    return bool(b["pixel_px"] <= FLOAT32_PIXEL_TOL and b["shape"] <= FLOAT32_SHAPE_TOL)
