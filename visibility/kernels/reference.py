"""Float64 brute force, written for clarity: every ray against every triangle. The tests' oracle.

Plain Möller–Trumbore by Cramer's rule on origin-relative vertices, inclusive tests, closest ``t > 0``,
equal ``t`` broken by the smaller face id. No acceleration, no watertight fallback: on rays that pass
exactly through shared edges it may differ from the engine, which is the point of comparing them.

Below it, each method of ``visibility.kernels.methods`` in numpy, one (ray, triangle) pair per row, in the
kernels' order of operations and in the inputs' dtype: ``tests/test_methods.py`` holds every kernel to the
bits of its reference, in float32 and in float64.
"""

from __future__ import annotations

import numpy as np

from ..hits import RayHits


def mt_all_pairs(origins, directions, tri, cull_back=False):
    """Möller–Trumbore for every (ray, triangle) pair.

    Parameters
    ----------
    origins, directions : (N, 3) float64
    tri : (F, 3, 3) float64
        Triangle vertices A, B, C in world coordinates.

    Returns
    -------
    t, u, v : (N, F) float64
        ``t = inf`` where the pair does not hit.
    """
    A = tri[None, :, 0, :] - origins[:, None, :]  # relative to each ray origin, float64
    B = tri[None, :, 1, :] - origins[:, None, :]
    C = tri[None, :, 2, :] - origins[:, None, :]
    D = np.broadcast_to(directions[:, None, :], A.shape)
    E1, E2, S = B - A, C - A, -A
    P = np.cross(D, E2)
    det = np.einsum("nfk,nfk->nf", E1, P)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("nfk,nfk->nf", S, P) / det
        Q = np.cross(S, E1)
        v = np.einsum("nfk,nfk->nf", D, Q) / det
        t = np.einsum("nfk,nfk->nf", E2, Q) / det
        ok = (det != 0) & (t > 0) & (u >= 0) & (v >= 0) & (u + v <= 1)
    if cull_back:
        ok &= det > 0
    return np.where(ok, t, np.inf), np.where(ok, u, 0.0), np.where(ok, v, 0.0)


def closest_hits(origins, directions, vertices, faces, cull_back=False, chunk=256) -> RayHits:
    """Closest hit of each ray against all faces (brute force, float64).

    Parameters
    ----------
    origins, directions : (N, 3) float
        Rays; directions are normalised here so ``t`` is a distance.
    vertices : (V, 3) float
    faces : (F, 3) int
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    directions = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    n = len(origins)
    face_id = np.full(n, -1, np.int32)
    t_best = np.full(n, np.inf)
    u_best = np.zeros(n)
    v_best = np.zeros(n)
    for s in range(0, n, chunk):
        t, u, v = mt_all_pairs(origins[s:s + chunk], directions[s:s + chunk], tri, cull_back)
        j = np.argmin(t, axis=1)  # argmin returns the first minimum: the smaller face id on ties
        rows = np.arange(len(j))
        tj = t[rows, j]
        hit = np.isfinite(tj)
        face_id[s:s + chunk] = np.where(hit, j, -1)
        t_best[s:s + chunk] = tj
        u_best[s:s + chunk] = np.where(hit, u[rows, j], 0.0)
        v_best[s:s + chunk] = np.where(hit, v[rows, j], 0.0)
    return RayHits(face_id, t_best, u_best, v_best)


# ------------------------------------------------------------------------- the methods, per pair
# The methods of ``visibility.kernels.methods`` in numpy, one (ray from the origin, triangle) pair per row,
# written in the kernels' order of operations and in the inputs' dtype (numpy keeps float32 float32), so
# a kernel and its reference agree to the bit in either precision.

def _dot(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _cross(a, b):
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _miss(ok, t, u, v):
    t = np.where(ok, t, np.inf).astype(np.float64)
    return t, np.where(ok, u, 0).astype(np.float64), np.where(ok, v, 0).astype(np.float64)


def _cramer(a, b, c, d):
    """M-T's solve of ``[-D, B-A, C-A] (t, u, v)^T = -A`` by Cramer's rule: (det, u, v, t), inf/NaN where
    det is 0 (the callers mask those)."""
    one = a.dtype.type(1)
    e1, e2 = b - a, c - a
    p = _cross(d, e2)
    det = _dot(e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = one / det
        s = -a
        u = _dot(s, p) * inv
        q = _cross(s, e1)
        v = _dot(d, q) * inv
        t = _dot(e2, q) * inv
    return det, u, v, t


def moller_trumbore_pairs(a, b, c, d, cull_back=False, eps=0.0):
    """Cramer's rule; ``|det| <= eps`` misses. (N, 3) inputs of one float dtype; returns (N,) float64 t, u, v."""
    det, u, v, t = _cramer(a, b, c, d)
    ok = np.abs(det) > a.dtype.type(eps)
    if cull_back:
        ok &= ~(det < 0)
    with np.errstate(invalid="ignore"):
        ok &= (t > 0) & (u >= 0) & (v >= 0) & (u + v <= a.dtype.type(1))
    return _miss(ok, t, u, v)


def plane_pairs(a, b, c, d, cull_back=False):
    """Plane, then the same-side test (see ``methods.plane``)."""
    e1, e2 = b - a, c - a
    n = _cross(e1, e2)
    dn = _dot(d, n)
    ok = (dn != 0) & ~np.isnan(dn)
    if cull_back:
        ok &= ~(dn > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _dot(a, n) / dn
        p = t[:, None] * d
        wa = _dot(n, _cross(c - b, p - b))
        wb = _dot(n, _cross(a - c, p - c))
        wc = _dot(n, _cross(e1, p - a))
        nn = _dot(n, n)
        ok &= (t > 0) & (wa >= 0) & (wb >= 0) & (wc >= 0)
        return _miss(ok, t, wb / nn, wc / nn)


def barycentric_2d_pairs(pa, pb, pc, xy, ray_z, cull_back=False):
    """2D coverage on the image plane (see ``methods.barycentric_2d``); camera-frame vertices (N, 3), the
    pixels' undistorted normalised (N, 2) and their unit rays' camera z (N,)."""
    one = pa.dtype.type(1)
    x, y = xy[:, 0], xy[:, 1]
    ok = (pa[:, 2] > 0) & (pb[:, 2] > 0) & (pc[:, 2] > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        xa, ya = pa[:, 0] / pa[:, 2], pa[:, 1] / pa[:, 2]
        xb, yb = pb[:, 0] / pb[:, 2], pb[:, 1] / pb[:, 2]
        xc, yc = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
        area = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
        ok &= (area != 0) & ~np.isnan(area)
        if cull_back:
            ok &= ~(area > 0)
        la = (xc - xb) * (y - yb) - (yc - yb) * (x - xb)
        lb = (xa - xc) * (y - yc) - (ya - yc) * (x - xc)
        lc = (xb - xa) * (y - ya) - (yb - ya) * (x - xa)
        pos = (la >= 0) & (lb >= 0) & (lc >= 0)
        neg = (la <= 0) & (lb <= 0) & (lc <= 0)
        ok &= np.where(area > 0, pos, neg)
        inv = one / area
        wa, wb, wc = la * inv / pa[:, 2], lb * inv / pb[:, 2], lc * inv / pc[:, 2]
        z = one / (wa + wb + wc)
        return _miss(ok, z / ray_z, wb * z, wc * z)


def _woop_weights(a, b, c, d):
    """Edge functions of the Woop–Benthin–Wald test: (inside, w_a, w_b, w_c, det, T) per row."""
    n = len(a)
    one = a.dtype.type(1)
    ad = np.abs(d)
    kz = np.where((ad[:, 0] >= ad[:, 1]) & (ad[:, 0] >= ad[:, 2]), 0, np.where(ad[:, 1] >= ad[:, 2], 1, 2))
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    rows = np.arange(n)
    dkz = d[rows, kz]
    swap = dkz < 0
    kx, ky = np.where(swap, ky, kx), np.where(swap, kx, ky)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sx = d[rows, kx] / dkz
        sy = d[rows, ky] / dkz
        sz = one / dkz
        sheared = [(p[rows, kx] - sx * p[rows, kz], p[rows, ky] - sy * p[rows, kz]) for p in (a, b, c)]
        (a_x, a_y), (b_x, b_y), (c_x, c_y) = sheared
        wu = c_x * b_y - c_y * b_x
        wv = a_x * c_y - a_y * c_x
        ww = b_x * a_y - b_y * a_x
        redo = (wu == 0) | (wv == 0) | (ww == 0)
        f8 = np.float64
        wu = np.where(redo, (f8(c_x) * f8(b_y) - f8(c_y) * f8(b_x)).astype(a.dtype), wu)
        wv = np.where(redo, (f8(a_x) * f8(c_y) - f8(a_y) * f8(c_x)).astype(a.dtype), wv)
        ww = np.where(redo, (f8(b_x) * f8(a_y) - f8(b_y) * f8(a_x)).astype(a.dtype), ww)
        det = wu + wv + ww
        inside = ~(((wu < 0) | (wv < 0) | (ww < 0)) & ((wu > 0) | (wv > 0) | (ww > 0))) & (det != 0)
        tt = wu * (sz * a[rows, kz]) + wv * (sz * b[rows, kz]) + ww * (sz * c[rows, kz])
    return inside, wu, wv, ww, det, tt


def watertight_pairs(a, b, c, d, cull_back=False):
    """Woop, Benthin and Wald (2013), the full test (see ``methods.watertight``)."""
    one = a.dtype.type(1)
    ok, wu, wv, ww, det, tt = _woop_weights(a, b, c, d)
    if cull_back:
        ok &= ~(det < 0)
    ok &= ((tt > 0) & (det > 0)) | ((tt < 0) & (det < 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = one / det
        return _miss(ok, tt * inv, wv * inv, ww * inv)


def moller_trumbore_watertight_pairs(a, b, c, d, cull_back=False, band=None):
    """The engine's rule (``mt.intersect``): M-T, and the watertight test within ``band`` of an edge
    (``mt.EDGE_BAND`` in float64, ``methods.EDGE_BAND_F32`` in float32, unless given)."""
    from .methods import EDGE_BAND_F32
    from .mt import EDGE_BAND
    f = a.dtype.type
    band = f(EDGE_BAND if a.dtype == np.float64 else EDGE_BAND_F32) if band is None else f(band)
    one = f(1)
    det, u, v, t = _cramer(a, b, c, d)
    ok = (det > 0) | (det < 0)
    if cull_back:
        ok &= ~(det < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = one - u - v
        ok &= (t > 0) & ~((u < -band) | (v < -band) | (w < -band))
        near = (u < band) | (v < band) | (w < band)
        inside, _, wb, wc, sw, _ = _woop_weights(a, b, c, d)
        if cull_back:
            inside &= ~(sw < 0)
        ok &= ~near | inside
        u = np.where(near, wb / sw, u)
        v = np.where(near, wc / sw, v)
    return _miss(ok, t, u, v)


def method_pairs(method, a, b, c, pa, pb, pc, d, xy, ray_z, cull_back=False):
    """The numpy reference of ``methods.method_pairs`` by method name (inputs of one float dtype)."""
    from .methods import MT_PAPER_EPS
    if method == "moller_trumbore_watertight":
        return moller_trumbore_watertight_pairs(a, b, c, d, cull_back)
    if method == "moller_trumbore":
        return moller_trumbore_pairs(a, b, c, d, cull_back)
    if method == "moller_trumbore_eps":
        return moller_trumbore_pairs(a, b, c, d, cull_back, MT_PAPER_EPS)
    if method == "plane":
        return plane_pairs(a, b, c, d, cull_back)
    if method == "barycentric_2d":
        return barycentric_2d_pairs(pa, pb, pc, xy, ray_z, cull_back)
    if method == "watertight":
        return watertight_pairs(a, b, c, d, cull_back)
    raise ValueError(f"unknown method {method!r}")
