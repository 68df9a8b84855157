"""One planar view: each face's region of the image, clipped to the viewing frustum, for the tile loops.

A planar view is a centre of projection, a rotation and a pinhole ``K`` (undistorted pixels ``u, v``),
and a rectangle of the ``u, v`` plane that holds every pixel ray cast through it (the image, or for a
distorted camera the bounding box of its undistorted pixels). The pyramid through the rectangle's borders
is the viewing frustum. For each face this module computes, conservatively (never excluding a pixel
whose ray the engine's kernel could accept):

- ``box`` (umin, umax, vmin, vmax): a box of the rectangle holding every such pixel;
- ``zmin``: a lower bound on the camera-frame depth z of the face inside the frustum;
- ``lines``: its three edge lines on the ``u, v`` plane, for the 2D pretests (per pixel and per tile);
- ``keep``: whether any part of it lies in the frustum.

Edge lines through the camera centre (2D homogeneous rasterization, Olano and Greer 1997)
------------------------------------------------------------------------------------------
With ``H = K P`` the homogeneous image point of a camera-frame vertex ``P``, the ray through pixel
``(u, v)`` has direction ``(u, v, 1)`` in the same space, and it hits the triangle at ``t > 0`` exactly
when ``(u, v, 1) = a H0 + b H1 + c H2`` with ``a, b, c >= 0``: when it lies inside the cone the three
vertices span from the centre. With ``D = det[H0, H1, H2]`` and the edge lines ``L_ij = H_i x H_j``,
``a = L_12 . (u, v, 1) / D`` and so on, so the inside test is ``sign(D) L_ij . (u, v, 1) >= 0`` for the
three edges. It holds for faces crossing the camera plane, or partly behind it, without clipping any
vertex: the lines are stored oriented by ``sign(D)`` and normalised to unit ``(a, b)``, so that a line's
value is a distance in pixels.

The region of a face in the view is then the rectangle intersected with the three half-planes, a convex
polygon. Its vertices are among the rectangle's corners, the lines' crossings with the rectangle's edges
and the lines' pairwise crossings, so its box is the box of those of the 19 candidates that satisfy every
constraint. Faces that project wholly inside the rectangle (every vertex well in front) take the box of
their projected vertices, which is the same box, more cheaply.

Depth bound
-----------
On the face's plane the depth along the ray through ``(u, v)`` is ``z = (N . H0) / (N . (u, v, 1))`` with
``N = (H1 - H0) x (H2 - H0)``; ``1 / z`` is affine in ``(u, v)``, so over the convex region the smallest z
is at one of its vertices. Faces wholly in front take the smallest vertex z.

Numeric assumptions, stated once
--------------------------------
- ``FRONT_REL``: a vertex is well in front when its z exceeds this share of its largest coordinate;
  below it, its projection loses more than ~1e-10 of its size to rounding, and the face takes the
  clipped (line) path.
- ``LINE_ERR``: the lines are computed from camera-frame vertices, which round the engine's world-axis
  geometry; ``LINE_ERR * |H_i| |H_j| (|u| + |v| + 1)`` bounds the error of a line's value anywhere in the
  rectangle (a few hundred times the rounding of one rotation, one K and one cross product), and is added
  to its margin, as is ``EDGE_PRETEST_PX`` (1e-4 px, about 1e6 times the kernel's own boundary rounding).
  A face whose ``D`` is within its rounding (seen exactly edge-on, or through the centre) is not oriented:
  it keeps no lines, and takes the box of its projected vertices when wholly in front, else the whole
  rectangle, and a depth bound of 0.
- ``BOX_PAD_PX`` and ``BOX_PAD_REL``: boxes are grown by these, as before (the kernel's world-axis
  arithmetic and the view's rotated arithmetic round differently, by ~1e-12 px).
- ``CANDIDATE_SLACK_PX``: a candidate vertex is accepted when within this of every constraint, so that
  rounding in the test never drops a true vertex of the region (accepting a near one only grows the box).
- Depth bounds are lowered by their rounding (``ZMIN_EPS`` of the vertex size for vertex depths, a bound
  from the plane's condition for the clipped ones), and set to 0 where that bound is not small.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..kernels.floats import EPS64
from . import threads


#: The light loops here (face regions, outcodes, culling) run in this many parts per thread, claimed one at
#: a time (``threads``): more parts balance better, each costs a claim.
PARTS_PER_THREAD = 4
FRONT_REL = 1e-6
LINE_ERR = 256.0 * EPS64
EDGE_PRETEST_PX = 1e-4
EDGE_PRETEST_REL = 1e-9
BOX_PAD_PX = 1e-6
BOX_PAD_REL = 1e-9
CANDIDATE_SLACK_PX = 1e-6
ZMIN_EPS = 16.0 * EPS64
#: A clipped depth bound whose relative rounding bound exceeds this is replaced by 0 (never skipped).
ZMIN_COND_MAX = 1e-6
#: A vertex is outside a frustum plane when beyond this share of its size times the plane's largest
#: coefficient: far above the rounding of the camera-frame vertex and of the plane's value.
OUTCODE_ERR = 64.0 * EPS64
#: A line whose rounding bound exceeds this many pixels is dropped (kept as "everything inside").
MAX_LINE_MARGIN_PX = 1e6
#: Width of a face's ``lines`` row: (a, b, c, margin) per edge.
LINE_WORDS = 12


@njit(cache=True)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def _accept(u, v, u0, u1, v0, v1, lines, f, slack):
    """Is (u, v) within ``slack`` of the rectangle and of the three (pushed) lines of row ``f``?"""
    if not (u >= u0 - slack and u <= u1 + slack and v >= v0 - slack and v <= v1 + slack):
        return False
    for k in range(3):
        e = lines[f, 4 * k] * u + lines[f, 4 * k + 1] * v + lines[f, 4 * k + 2] + lines[f, 4 * k + 3]
        if e < -slack:
            return False
    return True


@njit(cache=True)
def _vertex(vertices, i, ox, oy, oz, R):
    """Camera-frame (view-frame) vertex ``i``: R (w - origin), and its size |X| + |Y| + |Z|."""
    px = vertices[i, 0] - ox
    py = vertices[i, 1] - oy
    pz = vertices[i, 2] - oz
    X = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
    Y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
    Z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
    return X, Y, Z, abs(X) + abs(Y) + abs(Z)


@njit(cache=True)
def _set_line(lines, m, k, lx, ly, lz, sgn, err, kt, extra):
    """Store edge ``k`` of row ``m``: the normalised-plane line ``L . (x, y, 1)`` taken to undistorted pixels
    (``K^-T L``, with ``kt`` = (1/fx, 1/fy, skew/(fx fy), cy/fy, (skew cy - cx fy)/(fx fy))), oriented by
    ``sgn`` and scaled to unit (a, b), so that its value is a distance in pixels. ``err`` bounds the
    rounding of ``L . (x, y, 1)`` over the rectangle; ``extra`` is the fixed margin. Returns False when no
    pixel of the rectangle can be inside it."""
    a = lx * kt[0]
    b = ly * kt[1] - lx * kt[2]
    c = lz - ly * kt[3] + lx * kt[4]
    g = math.sqrt(a * a + b * b)
    if not (g > 0.0) or not (err < MAX_LINE_MARGIN_PX * g):
        # the edge's plane is the camera plane (its line at infinity), or the line is lost in rounding:
        # kept as "everything inside", unless its constant alone puts every pixel outside
        lines[m, 4 * k] = 0.0
        lines[m, 4 * k + 1] = 0.0
        lines[m, 4 * k + 2] = 0.0
        lines[m, 4 * k + 3] = 0.0
        return not (g == 0.0 and sgn * lz < -err)
    inv = 1.0 / g
    s = sgn * inv
    lines[m, 4 * k] = a * s
    lines[m, 4 * k + 1] = b * s
    lines[m, 4 * k + 2] = c * s
    lines[m, 4 * k + 3] = extra + err * inv
    return True


@njit(cache=True)
def _candidate(c, lines, m, u0, u1, v0, v1):
    """Candidate vertex ``c`` (0..18) of the region: a rectangle corner (0-3), a pushed line's crossing
    with a rectangle edge (4-15), or two pushed lines' crossing (16-18). Returns (ok, u, v)."""
    if c < 4:
        return True, (u0 if (c & 1) == 0 else u1), (v0 if (c & 2) == 0 else v1)
    if c < 16:
        k = (c - 4) // 4
        side = (c - 4) % 4
        a = lines[m, 4 * k]
        b = lines[m, 4 * k + 1]
        cc = lines[m, 4 * k + 2] + lines[m, 4 * k + 3]
        if side < 2:
            uu = u0 if side == 0 else u1
            if b == 0.0:
                return False, 0.0, 0.0
            return True, uu, -(a * uu + cc) / b
        vv = v0 if side == 2 else v1
        if a == 0.0:
            return False, 0.0, 0.0
        return True, -(b * vv + cc) / a, vv
    k = c - 16
    k2 = (k + 1) % 3
    wx, wy, ww = _cross(lines[m, 4 * k], lines[m, 4 * k + 1], lines[m, 4 * k + 2] + lines[m, 4 * k + 3],
                        lines[m, 4 * k2], lines[m, 4 * k2 + 1], lines[m, 4 * k2 + 2] + lines[m, 4 * k2 + 3])
    if ww == 0.0:
        return False, 0.0, 0.0
    return True, wx / ww, wy / ww


def face_regions(vertices, origin, faces, candidates, face_ok, R, fx, skew, cx, fy, cy, rect, cull_back,
                 pixel_grid=False):
    """Per candidate face of one planar view: its box, depth bound, edge lines and whether it is in view.

    Parameters
    ----------
    vertices : (V, 3) float64
        World coordinates (any offset: each vertex is made relative to ``origin`` first, in float64).
    origin : (3,) float64
        The centre of projection, world frame.
    faces : (F, 3) int32
    candidates : (M,) int32
        The faces to set up (all of them, or those a culling pass left).
    face_ok : (F,) bool
        Faces that can be hit (not degenerate).
    R : (3, 3) float64
        World-to-view rotation.
    fx, skew, cx, fy, cy : float
        The view's pinhole intrinsics (undistorted pixels).
    rect : (4,) float64
        (u0, u1, v0, v1): the part of the ``u, v`` plane that holds every pixel ray of the view.
    cull_back : bool
        Leave out faces whose back the centre sees (``det[P0, P1, P2] > 0``: M-T's ``det < 0`` for every
        ray that meets them).
    pixel_grid : bool
        The view's rays pass through integer ``u, v`` only (a pinhole image): a face whose box holds no
        integer point is out of view, whatever its size (it lies between pixel centres).

    Returns
    -------
    box : (M, 4) float64
        (umin, umax, vmin, vmax), inside ``rect``.
    zmin : (M,) float64
        Lower bound on the face's depth z inside the frustum (0 when unknown).
    keep : (M,) bool
        Some part of the face may lie in the frustum.
    lines : (M, 12) float64
        Per edge (a, b, c, margin) with unit (a, b): ``a u + b v + c >= -margin`` wherever the face can be
        hit; the first margin is < 0 when the face keeps no lines.
    """
    M = candidates.shape[0]
    box = np.empty((M, 4))
    zmin = np.zeros(M)
    keep = np.zeros(M, np.bool_)
    lines = np.zeros((M, LINE_WORDS))
    threads.run(_face_regions_parts, PARTS_PER_THREAD * threads.n_threads(), vertices,
                np.ascontiguousarray(origin, dtype=np.float64), faces, candidates, face_ok,
                np.ascontiguousarray(R, dtype=np.float64), float(fx), float(skew), float(cx), float(fy), float(cy),
                np.ascontiguousarray(rect, dtype=np.float64), bool(cull_back), bool(pixel_grid),
                box, zmin, keep, lines)
    return box, zmin, keep, lines


@threads.loop_kernel
def _face_regions_parts(counter, n_parts, vertices, origin, faces, candidates, face_ok, R, fx, skew, cx, fy, cy,
                        rect, cull_back, pixel_grid, box, zmin, keep, lines):
    while True:
        part, lo, hi = threads.claim_range(counter, candidates.shape[0], n_parts)
        if part < 0:
            return
        _face_regions_range(lo, hi, vertices, origin, faces, candidates, face_ok, R, fx, skew, cx,
                            fy, cy, rect, cull_back, pixel_grid, box, zmin, keep, lines)


@njit(cache=True)
def _face_regions_range(lo, hi, vertices, origin, faces, candidates, face_ok, R, fx, skew, cx, fy, cy, rect,
                        cull_back, pixel_grid, box, zmin, keep, lines):
    """``face_regions`` for candidates ``lo`` to ``hi``, into its outputs."""
    u0, u1, v0, v1 = rect[0], rect[1], rect[2], rect[3]
    umax = max(abs(u0), abs(u1), abs(v0), abs(v1))
    pad = BOX_PAD_PX + BOX_PAD_REL * umax
    slack = CANDIDATE_SLACK_PX + BOX_PAD_REL * umax
    extra = EDGE_PRETEST_PX + EDGE_PRETEST_REL * umax
    # the largest |x| + |y| + 1 of the rectangle on the normalised plane (its corners)
    reach = 0.0
    for cu in (u0, u1):
        for cv in (v0, v1):
            yy = (cv - cy) / fy
            xx = (cu - cx - skew * yy) / fx
            reach = max(reach, abs(xx) + abs(yy) + 1.0)
    ox, oy, oz = origin[0], origin[1], origin[2]
    kt = (1.0 / fx, 1.0 / fy, skew / (fx * fy), cy / fy, (skew * cy - cx * fy) / (fx * fy))
    for m in range(lo, hi):
        lines[m, 3] = -1.0
        f = candidates[m]
        if not face_ok[f]:
            continue
        X0, Y0, Z0, a0 = _vertex(vertices, np.int64(faces[f, 0]), ox, oy, oz, R)
        X1, Y1, Z1, a1 = _vertex(vertices, np.int64(faces[f, 1]), ox, oy, oz, R)
        X2, Y2, Z2, a2 = _vertex(vertices, np.int64(faces[f, 2]), ox, oy, oz, R)
        if not math.isfinite(a0 + a1 + a2):
            continue
        if Z0 < -ZMIN_EPS * a0 and Z1 < -ZMIN_EPS * a1 and Z2 < -ZMIN_EPS * a2:
            continue  # wholly behind the camera plane: no ray of the view reaches it
        # a lower bound on depth from the vertices, lowered by their rounding
        zv = min(Z0 - ZMIN_EPS * a0, Z1 - ZMIN_EPS * a1, Z2 - ZMIN_EPS * a2)
        front = Z0 > FRONT_REL * a0 and Z1 > FRONT_REL * a1 and Z2 > FRONT_REL * a2
        # oriented edge lines through the centre, on the normalised plane (the other two below, once the
        # face is known to need them)
        l12x, l12y, l12z = _cross(X1, Y1, Z1, X2, Y2, Z2)
        det = X0 * l12x + Y0 * l12y + Z0 * l12z
        oriented = abs(det) > 3.0 * LINE_ERR * a0 * a1 * a2
        if oriented and cull_back and det > 0.0:
            continue
        inside = False
        bu0 = bu1 = bv0 = bv1 = 0.0
        if front:
            iz0, iz1, iz2 = 1.0 / Z0, 1.0 / Z1, 1.0 / Z2
            x0_, y0_ = X0 * iz0, Y0 * iz0
            x1_, y1_ = X1 * iz1, Y1 * iz1
            x2_, y2_ = X2 * iz2, Y2 * iz2
            pu0, pu1, pu2 = fx * x0_ + skew * y0_ + cx, fx * x1_ + skew * y1_ + cx, fx * x2_ + skew * y2_ + cx
            pv0, pv1, pv2 = fy * y0_ + cy, fy * y1_ + cy, fy * y2_ + cy
            bu0 = min(pu0, pu1, pu2)
            bu1 = max(pu0, pu1, pu2)
            bv0 = min(pv0, pv1, pv2)
            bv1 = max(pv0, pv1, pv2)
            if bu1 + pad < u0 or bu0 - pad > u1 or bv1 + pad < v0 or bv0 - pad > v1:
                continue  # wholly outside the frustum
            inside = bu0 - pad >= u0 and bu1 + pad <= u1 and bv0 - pad >= v0 and bv1 + pad <= v1
            if inside and oriented and pixel_grid and (math.floor(bu1 + pad) < math.ceil(bu0 - pad) or
                                                       math.floor(bv1 + pad) < math.ceil(bv0 - pad)):
                continue  # between pixel centres: no ray of the view meets it (lines[m, 3] stays -1)
        if not oriented:
            # seen edge-on, or through the centre: no lines
            if front:
                box[m, 0] = max(bu0 - pad, u0)
                box[m, 1] = min(bu1 + pad, u1)
                box[m, 2] = max(bv0 - pad, v0)
                box[m, 3] = min(bv1 + pad, v1)
                zmin[m] = max(zv, 0.0)
            else:
                box[m, 0] = u0
                box[m, 1] = u1
                box[m, 2] = v0
                box[m, 3] = v1
            keep[m] = True
            continue
        l20x, l20y, l20z = _cross(X2, Y2, Z2, X0, Y0, Z0)
        l01x, l01y, l01z = _cross(X0, Y0, Z0, X1, Y1, Z1)
        sgn = 1.0 if det > 0.0 else -1.0
        ok = _set_line(lines, m, np.int64(0), l12x, l12y, l12z, sgn, LINE_ERR * a1 * a2 * reach, kt, extra)
        ok &= _set_line(lines, m, np.int64(1), l20x, l20y, l20z, sgn, LINE_ERR * a2 * a0 * reach, kt, extra)
        ok &= _set_line(lines, m, np.int64(2), l01x, l01y, l01z, sgn, LINE_ERR * a0 * a1 * reach, kt, extra)
        if not ok:
            lines[m, 3] = -1.0
            continue
        if front and inside:
            # wholly inside: the box of the projected vertices, depth from the vertices
            box[m, 0] = bu0 - pad
            box[m, 1] = bu1 + pad
            box[m, 2] = bv0 - pad
            box[m, 3] = bv1 + pad
            zmin[m] = max(zv, 0.0)
            keep[m] = True
            continue
        # the region: rectangle and three half-planes; its box from the candidates that pass every test.
        # The face's plane (normal N, camera frame) gives the depth along (x, y, 1): z = N.P0 / N.(x, y, 1).
        e1x, e1y, e1z = X1 - X0, Y1 - Y0, Z1 - Z0
        e2x, e2y, e2z = X2 - X0, Y2 - Y0, Z2 - Z0
        nx, ny, nz = _cross(e1x, e1y, e1z, e2x, e2y, e2z)
        num = nx * X0 + ny * Y0 + nz * Z0
        n_err = LINE_ERR * max(a0, a1, a2) * (abs(e1x) + abs(e1y) + abs(e1z) + abs(e2x) + abs(e2y) + abs(e2z))
        num_rel = (n_err * a0 + LINE_ERR * (abs(nx * X0) + abs(ny * Y0) + abs(nz * Z0))) / max(abs(num), 1e-300)
        z_abs = ZMIN_EPS * max(a0, a1, a2)
        bu0 = np.inf
        bu1 = -np.inf
        bv0 = np.inf
        bv1 = -np.inf
        zlo = np.inf
        for c in range(19):
            has, uu, vv = _candidate(c, lines, m, u0, u1, v0, v1)
            if not has or not (math.isfinite(uu) and math.isfinite(vv)):
                continue
            if not _accept(uu, vv, u0, u1, v0, v1, lines, m, slack):
                continue
            bu0 = min(bu0, uu)
            bu1 = max(bu1, uu)
            bv0 = min(bv0, vv)
            bv1 = max(bv1, vv)
            yy = (vv - cy) / fy
            xx = (uu - cx - skew * yy) / fx
            den = nx * xx + ny * yy + nz
            den_err = n_err * (abs(xx) + abs(yy) + 1.0) + LINE_ERR * (abs(nx * xx) + abs(ny * yy) + abs(nz))
            z = num / den
            rel = num_rel + den_err / abs(den) if den != 0.0 else np.inf
            if not (z > 0.0) or not math.isfinite(z) or not (rel < ZMIN_COND_MAX):
                zlo = 0.0
            else:
                zlo = min(zlo, z * (1.0 - 2.0 * rel) - z_abs)
        if bu0 > bu1:
            lines[m, 3] = -1.0
            continue  # no candidate passed: the face misses the frustum
        box[m, 0] = max(bu0 - pad, u0)
        box[m, 1] = min(bu1 + pad, u1)
        box[m, 2] = max(bv0 - pad, v0)
        box[m, 3] = min(bv1 + pad, v1)
        zmin[m] = max(zlo, zv, 0.0)  # both are lower bounds
        keep[m] = True


@njit(cache=True, inline="always")
def lines_of(lines, m):
    """Candidate ``m``'s row of ``lines`` (three edge lines and margins) as one tuple: loaded once, tested at
    many pixels (``inside_lines``)."""
    return (lines[m, 0], lines[m, 1], lines[m, 2], lines[m, 3], lines[m, 4], lines[m, 5], lines[m, 6], lines[m, 7],
            lines[m, 8], lines[m, 9], lines[m, 10], lines[m, 11])


@njit(cache=True, inline="always")
def inside_lines(ln, u, v):
    """Can the ray through (u, v) hit the face of lines ``ln`` (``lines_of``)? False only when it lies outside
    an edge line by more than that line's margin (conservative); always True for a face that keeps no lines.
    One expression without branches: the tile loops run it per pixel, where its outcome is unpredictable."""
    e0 = ln[0] * u + ln[1] * v + ln[2]
    e1 = ln[4] * u + ln[5] * v + ln[6]
    e2 = ln[8] * u + ln[9] * v + ln[10]
    return (ln[3] < 0.0) | ((e0 >= -ln[3]) & (e1 >= -ln[7]) & (e2 >= -ln[11]))


@njit(cache=True, inline="always")
def pretest(lines, m, u, v):
    """``inside_lines`` of candidate ``m``'s row of ``lines``."""
    return inside_lines(lines_of(lines, m), u, v)


@njit(cache=True, inline="always")
def rect_outside(lines, m, x0, x1, y0, y1):
    """True when the rectangle [x0, x1] x [y0, y1] lies wholly outside one of candidate ``m``'s edge lines
    (beyond its margin): no ray through it can hit the face. The test of binning rasterizers: a line's
    largest value over a rectangle is at the corner its normal points to."""
    if lines[m, 3] < 0.0:
        return False
    for k in range(3):
        a = lines[m, 4 * k]
        b = lines[m, 4 * k + 1]
        e = lines[m, 4 * k + 2] + a * (x1 if a > 0.0 else x0) + b * (y1 if b > 0.0 else y0)
        if e < -lines[m, 4 * k + 3]:
            return True
    return False


# ------------------------------------------------------------------------------ culling by outcodes
@threads.loop_kernel
def _vertex_outcodes(counter, n_parts, vertices, origin, R, planes, codes):
    """Per vertex, its ``_outcode`` against the view's ``planes`` (1, 4, 4), into ``codes``."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    while True:
        part, lo, hi = threads.claim_range(counter, vertices.shape[0], n_parts)
        if part < 0:
            return
        for i in range(lo, hi):
            X, Y, Z, a = _vertex(vertices, i, ox, oy, oz, R)
            codes[i] = _outcode(X, Y, Z, a, planes, 0)


@njit(cache=True, inline="always")
def _outcode(X, Y, Z, a, planes, v):
    """The outcode of a view-frame point of size ``a`` against view ``v``'s planes ``planes[v]``: a bit per
    side plane it lies wholly outside of (beyond its rounding), bit 4 when behind the camera plane, none
    when not finite."""
    code = 0
    for k in range(4):
        e = planes[v, k, 0] * X + planes[v, k, 1] * Y + planes[v, k, 2] * Z
        if e < -OUTCODE_ERR * planes[v, k, 3] * a:
            code |= 1 << k
    if Z < -ZMIN_EPS * a:
        code |= 16
    if not math.isfinite(a):
        code = 0
    return code


@threads.loop_kernel
def _not_culled_parts(counter, n_parts, faces, face_ok, codes, n_views, at, out):
    """The faces each view keeps, part after part of the faces: counted into ``at[part, v]`` when ``out`` is
    empty (the counting pass), else written at ``out[at[part, v]]`` on. View v's outcode is bits 5v to
    5v + 4 of ``codes``."""
    write = out.shape[0] > 0
    while True:
        part, lo, hi = threads.claim_range(counter, faces.shape[0], n_parts)
        if part < 0:
            return
        for f in range(lo, hi):
            if not face_ok[f]:
                continue
            c = np.int64(codes[faces[f, 0]] & codes[faces[f, 1]] & codes[faces[f, 2]])
            for v in range(n_views):
                if ((c >> (5 * v)) & 31) == 0:
                    if write:
                        out[at[part, v]] = f
                    at[part, v] += 1


def _faces_not_culled(faces, face_ok, codes, n_views, n_parts):
    """Every view's kept faces: (starts (n_views + 1,), ascending face ids view after view)."""
    counts = np.zeros((n_parts, n_views), np.int64)
    threads.run(_not_culled_parts, n_parts, faces, face_ok, codes, n_views, counts, np.empty(0, np.int32))
    starts, offsets = part_offsets(counts)  # a view lists part 0's faces, then part 1's, ...
    out = np.empty(starts[n_views], np.int32)
    threads.run(_not_culled_parts, n_parts, faces, face_ok, codes, n_views, offsets, out)
    return starts, out


@njit(cache=True)
def part_offsets(counts):
    """Lists filled in parallel parts, ``counts[part, c]`` items of list c from each part: list c holds
    part 0's items, then part 1's, ... Returns the lists' starts (n_lists + 1,) and where each part writes
    in each list (n_parts, n_lists). (Binning's cell lists and the views' candidates share it.)"""
    n_parts, n_lists = counts.shape
    start = np.zeros(n_lists + 1, np.int64)
    offset = np.empty((n_parts, n_lists), np.int64)
    total = 0
    for c in range(n_lists):
        start[c] = total
        for part in range(n_parts):
            offset[part, c] = total
            total += counts[part, c]
    start[n_lists] = total
    return start, offset


def frustum_planes(fx, skew, cx, fy, cy, rect):
    """(4, 4) float64: the four planes through the centre and the rectangle's borders, camera frame, as
    (normal, row magnitude): inside is ``normal . P >= 0``."""
    u0, u1, v0, v1 = rect
    planes = np.array([[fx, skew, cx - u0], [-fx, -skew, u1 - cx], [0.0, fy, cy - v0], [0.0, -fy, v1 - cy]])
    return np.concatenate([planes, np.abs(planes).max(axis=1, keepdims=True)], axis=1)


def cull_faces(vertices, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, n_parts=16, groups=None):
    """The faces that may lie in the view's frustum: not wholly outside one of its four side planes, nor
    wholly behind the camera (Cohen-Sutherland outcodes per vertex, ANDed per face). Conservative: a vertex
    is outside a plane only beyond ``OUTCODE_ERR`` of its size. With the mesh's ``groups``
    (``FaceGroups.for_mesh``), whole groups are decided by their boxes first (see "culling by groups").

    Returns
    -------
    candidates : (M,) int32
        Ascending face ids.
    """
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    R = np.ascontiguousarray(R, dtype=np.float64)
    planes = np.ascontiguousarray(frustum_planes(fx, skew, cx, fy, cy, rect)[None])
    if groups is not None:
        return _cull_by_groups(groups, vertices, origin, faces, face_ok, R, planes,
                               world_planes(R, fx, skew, cx, fy, cy, rect), n_parts)
    codes = np.zeros(vertices.shape[0], np.uint8)
    threads.run(_vertex_outcodes, n_parts, vertices, origin, R, planes, codes)
    return _faces_not_culled(faces, face_ok, codes, 1, n_parts)[1]


# ------------------------------------------------------------------------------ culling by groups of faces
# A big mesh culled face by face costs the same in every view (a close-up of 6.4M faces: 37 ms of its
# 123). Its faces in their own order, ``GROUP_FACES`` at a time, mostly lie together (scans, terrains and
# subdivisions are written so): one box per group, made once per mesh (``face_groups``), is tested against
# the frustum first. A group wholly outside one plane is skipped, one wholly inside all of them keeps every
# face, and only the faces of the groups that cross a plane are tested by their vertices' outcodes, as
# ``cull_faces`` tests every face. Which faces are kept differs from face-by-face culling only near the
# planes, where both are conservative; the casts' bits never depend on it.

#: Consecutive faces per group.
GROUP_FACES = 32
#: Meshes with fewer faces are culled face by face (already a millisecond or two; and a run on a small
#: mesh, as the demo's first run, compiles no group kernels).
GROUP_MIN_FACES = 200_000
#: Groups are used only when their boxes are small against the mesh (median group diagonal at most this
#: share of the mesh's): a mesh whose faces come in no spatial order is culled face by face.
GROUP_SPREAD_MAX = 0.1
#: A box lies outside (inside) a plane when its nearest (farthest) corner is beyond this share of the
#: plane's scale (the plane's coefficients times the size of the coordinates): far above the rounding of
#: one plane value. (``bvh_cull`` tests the BVH's records so too.)
PLANE_ERR = 1e-12
#: Box classes.
BOX_OUT, BOX_CROSS, BOX_IN = 0, 1, 2


@njit(cache=True, inline="always")
def box_class(lx, ly, lz, hx, hy, hz, ex, ey, ez, planes):
    """The box [l, h] shifted by ``e`` against the planes through the origin with normals ``planes[k, :3]``
    (inside: n . P >= 0): wholly outside one (``BOX_OUT``), wholly inside all (``BOX_IN``), or crossing."""
    inside = True
    for k in range(planes.shape[0]):
        nx, ny, nz = planes[k, 0], planes[k, 1], planes[k, 2]
        # the corner farthest along n, and the nearest
        fx = hx if nx >= 0.0 else lx
        fy = hy if ny >= 0.0 else ly
        fz = hz if nz >= 0.0 else lz
        gx = lx if nx >= 0.0 else hx
        gy = ly if ny >= 0.0 else hy
        gz = lz if nz >= 0.0 else hz
        far = nx * (fx + ex) + ny * (fy + ey) + nz * (fz + ez)
        near = nx * (gx + ex) + ny * (gy + ey) + nz * (gz + ez)
        scale = PLANE_ERR * (abs(nx) + abs(ny) + abs(nz)) * (max(abs(fx), abs(gx)) + max(abs(fy), abs(gy)) +
                                                           max(abs(fz), abs(gz)) + abs(ex) + abs(ey) + abs(ez))
        if far < -scale:
            return BOX_OUT
        if near < scale:
            inside = False
    return BOX_IN if inside else BOX_CROSS


def world_planes(R, fx, skew, cx, fy, cy, rect):
    """(5, 3): the four side planes of the view's frustum and its camera plane (z >= 0), as world normals."""
    cam = np.concatenate([frustum_planes(fx, skew, cx, fy, cy, rect)[:, :3], [[0.0, 0.0, 1.0]]])
    return np.ascontiguousarray(cam @ np.asarray(R, dtype=np.float64))  # n_world = R^T n_cam, row-wise


class FaceGroups:
    """The boxes of a mesh's faces taken ``GROUP_FACES`` at a time, in their order (world frame).

    Attributes
    ----------
    boxes : (G, 6) float64
        (lo xyz, hi xyz) over the group's faces that can be hit; an empty group's is (+inf, -inf).
    finite : (G,) bool
        Whether every such face's vertices are finite (a group that is not is always tested face by face).
    spread : float
        Median group diagonal over the mesh's diagonal.
    """

    def __init__(self, vertices, faces, face_ok):
        n_groups = -(-faces.shape[0] // GROUP_FACES)
        self.boxes = np.empty((n_groups, 6))
        self.finite = np.empty(n_groups, np.bool_)
        threads.run(_group_boxes_parts, PARTS_PER_THREAD * threads.n_threads(), vertices, faces, face_ok,
                    self.boxes, self.finite)
        used = self.finite & (self.boxes[:, 0] <= self.boxes[:, 3])
        if used.any():
            diag = np.linalg.norm(self.boxes[used, 3:] - self.boxes[used, :3], axis=1)
            mesh = np.linalg.norm(self.boxes[used, 3:].max(axis=0) - self.boxes[used, :3].min(axis=0))
            self.spread = float(np.median(diag) / mesh) if mesh > 0.0 else 1.0
        else:
            self.spread = 1.0

    @classmethod
    def for_mesh(cls, vertices, faces, face_ok):
        """The groups of a mesh when culling by them pays (``GROUP_MIN_FACES``, ``GROUP_SPREAD_MAX``), else None."""
        if faces.shape[0] < GROUP_MIN_FACES:
            return None
        groups = cls(vertices, faces, face_ok)
        return groups if groups.spread <= GROUP_SPREAD_MAX else None


@threads.loop_kernel
def _group_boxes_parts(counter, n_parts, vertices, faces, face_ok, boxes, finite):
    """``FaceGroups``' boxes and finite flags, part after part of the groups."""
    n_faces = faces.shape[0]
    while True:
        part, g_lo, g_hi = threads.claim_range(counter, boxes.shape[0], n_parts)
        if part < 0:
            return
        for g in range(g_lo, g_hi):
            lo0 = lo1 = lo2 = np.inf
            hi0 = hi1 = hi2 = -np.inf
            ok = True
            for f in range(g * GROUP_FACES, min(n_faces, (g + 1) * GROUP_FACES)):
                if not face_ok[f]:
                    continue
                for k in range(3):
                    v = faces[f, k]
                    x, y, z = vertices[v, 0], vertices[v, 1], vertices[v, 2]
                    ok &= math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
                    lo0, lo1, lo2 = min(lo0, x), min(lo1, y), min(lo2, z)
                    hi0, hi1, hi2 = max(hi0, x), max(hi1, y), max(hi2, z)
            boxes[g, 0], boxes[g, 1], boxes[g, 2] = lo0, lo1, lo2
            boxes[g, 3], boxes[g, 4], boxes[g, 5] = hi0, hi1, hi2
            finite[g] = ok


@threads.loop_kernel
def _group_cull_parts(counter, n_parts, vertices, origin, faces, face_ok, boxes, finite, R, planes_world, planes,
                      group_count, keep):
    """The count pass: each group's kept faces into ``group_count``, and whether each face of a group not
    wholly outside is kept into ``keep`` (every hittable one of a group wholly inside; by its vertices'
    outcodes, ``cull_faces``' rule, in a group that crosses a plane)."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    n_faces = faces.shape[0]
    while True:
        part, g_lo, g_hi = threads.claim_range(counter, boxes.shape[0], n_parts)
        if part < 0:
            return
        for g in range(g_lo, g_hi):
            if finite[g]:
                c = box_class(boxes[g, 0], boxes[g, 1], boxes[g, 2], boxes[g, 3], boxes[g, 4], boxes[g, 5],
                              -ox, -oy, -oz, planes_world)
            else:
                c = BOX_CROSS
            n = 0
            if c != BOX_OUT:
                for f in range(g * GROUP_FACES, min(n_faces, (g + 1) * GROUP_FACES)):
                    kept = face_ok[f]
                    if kept and c == BOX_CROSS:
                        code = 31
                        for k in range(3):
                            X, Y, Z, a = _vertex(vertices, np.int64(faces[f, k]), ox, oy, oz, R)
                            code &= _outcode(X, Y, Z, a, planes, 0)
                        kept = code == 0
                    keep[f] = kept
                    if kept:
                        n += 1
            group_count[g] = n


@threads.loop_kernel
def _group_emit_parts(counter, n_parts, group_count, group_start, keep, out):
    """The fill pass: each group's kept faces at ``out[group_start[g]]`` on, ascending."""
    n_faces = keep.shape[0]
    while True:
        part, g_lo, g_hi = threads.claim_range(counter, group_count.shape[0], n_parts)
        if part < 0:
            return
        for g in range(g_lo, g_hi):
            if group_count[g] == 0:
                continue  # (its faces' ``keep`` is not written when it lies wholly outside)
            at = group_start[g]
            for f in range(g * GROUP_FACES, min(n_faces, (g + 1) * GROUP_FACES)):
                if keep[f]:
                    out[at] = f
                    at += 1


def _cull_by_groups(groups, vertices, origin, faces, face_ok, R, planes_cam, planes_world, n_parts):
    n_groups = groups.boxes.shape[0]
    group_count = np.empty(n_groups, np.int64)
    keep = np.empty(faces.shape[0], np.bool_)  # written for the faces of groups not wholly outside
    threads.run(_group_cull_parts, n_parts, vertices, origin, faces, face_ok, groups.boxes, groups.finite, R,
                planes_world, planes_cam, group_count, keep)
    group_start = np.zeros(n_groups + 1, np.int64)
    np.cumsum(group_count, out=group_start[1:])
    out = np.empty(group_start[-1], np.int32)
    threads.run(_group_emit_parts, n_parts, group_count, group_start, keep, out)
    return out


# ------------------------------------------------------------------------------ culling several views at once
# A camera cast through the faces of a cube (``central.direction_views``) culls the same mesh once per view.
# These two kernels do it for all its views in one pass over the vertices and one over the faces: each
# vertex is rotated once into the camera frame and then into each view's by a signed permutation
# (``R_face``, exact), and each view's outcodes are those ``cull_faces`` computes from the view's rotation
# ``R_face @ R`` (whose rows are the camera's rows, signed: the same products, the same bits).

@threads.loop_kernel
def _vertex_outcodes_views(counter, n_parts, vertices, origin, R, R_faces, planes, codes):
    """(V,) int64 into ``codes``: ``_vertex_outcodes`` of every view, view k's 5 bits from bit 5k on (at most
    6 views), the views' rotations ``R_faces[k] @ R`` and planes ``planes[k]``."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    while True:
        part, lo, hi = threads.claim_range(counter, vertices.shape[0], n_parts)
        if part < 0:
            return
        for i in range(lo, hi):
            X, Y, Z, _ = _vertex(vertices, i, ox, oy, oz, R)
            all_codes = 0
            for v in range(R_faces.shape[0]):
                F = R_faces[v]
                Xv = F[0, 0] * X + F[0, 1] * Y + F[0, 2] * Z
                Yv = F[1, 0] * X + F[1, 1] * Y + F[1, 2] * Z
                Zv = F[2, 0] * X + F[2, 1] * Y + F[2, 2] * Z
                all_codes |= _outcode(Xv, Yv, Zv, abs(Xv) + abs(Yv) + abs(Zv), planes, v) << (5 * v)
            codes[i] = all_codes


def cull_faces_views(vertices, origin, faces, face_ok, R, views, n_parts=16):
    """``cull_faces`` for several planar views around one centre at once: ``views`` a list of
    (R_face, K, rect), each view's rotation ``R_face @ R`` with ``R_face`` a signed permutation (a cube's
    face, ``central.CUBE_FACES``). Returns each view's candidates, the same as ``cull_faces`` gives it."""
    if not 1 <= len(views) <= 6:
        raise ValueError(f"cull_faces_views takes 1 to 6 views, not {len(views)}")
    R_faces = np.ascontiguousarray(np.stack([np.asarray(v[0], dtype=np.float64) for v in views]))
    if not np.all(np.isin(R_faces, (-1.0, 0.0, 1.0))) or not np.all(np.abs(R_faces).sum(axis=2) == 1.0):
        raise ValueError("cull_faces_views takes views whose rotations are signed permutations")
    planes = np.ascontiguousarray(np.stack([
        frustum_planes(float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]), rect)
        for _, K, rect in views]))
    codes = np.zeros(vertices.shape[0], np.int64)
    threads.run(_vertex_outcodes_views, n_parts, vertices, np.ascontiguousarray(origin, dtype=np.float64),
                np.ascontiguousarray(R, dtype=np.float64), R_faces, planes, codes)
    starts, ids = _faces_not_culled(faces, face_ok, codes, len(views), n_parts)
    return [ids[starts[v]:starts[v + 1]] for v in range(len(views))]
