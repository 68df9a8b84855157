"""One centre of projection: project the faces once, bin them to cells, M-T per pixel against its candidates.

All rays of a camera leave its centre, so no 3D acceleration structure is needed. Every face is
projected into the camera once; straight edges stay straight on the undistorted image plane, so the
bounding box of a face's projected (clipped) vertices there contains every ray that can hit it.

- Pinhole cameras: the undistorted plane *is* the image, cells are square pixel tiles, and each face
  visits exactly the pixels inside its box.
- Distorted cameras: each pixel's ray has undistorted coordinates (computed by ``calib``); cells form a
  regular grid on the undistorted plane, pixels are sorted into them, and each face visits the pixels of
  its cells whose undistorted coordinates fall in its box. Conservative under any distortion, since the
  box test is made where the edges are straight.

In each cell the candidates are taken nearest first (ascending smallest vertex depth): a face is skipped
at a pixel once its smallest depth lies beyond that pixel's current hit, and a pinhole tile stops once all
its pixels are hit and the next face starts beyond the deepest of them (checked every ``TILE_FULL_CHECK``
faces; the deepest hit only decreases, so a stale value is conservative).

Numeric assumptions, stated once:
- ``BOX_PAD_PX``: boxes are padded by this many pixels (plus a relative share), because binning uses
  rotated camera-frame coordinates while the kernel works in world axes; their roundings differ by
  ~1e-12 px, and a pixel exactly on an edge must reach both faces' tests.
- ``CLIP_Z_REL``: faces are clipped at z = CLIP_Z_REL * (scene distance scale) before projection, so a
  vertex behind the camera does not flip the box. Only hits closer to the centre than that are lost.
- ``EARLY_OUT_REL``: a face is skipped at a pixel when its smallest depth exceeds the pixel's current
  hit depth by more than this relative margin, so rounding never skips a face that ties.
- ``EDGE_PRETEST_PX``: before M-T, a pixel is tested against the face's projected edges (2D, either
  winding) and skipped only when it lies more than 1e-4 px (plus 1e-9 of the coordinates' size) outside.
  The projection's rounding is ~1e-10 px, so the pretest never rejects a ray M-T would accept; it only
  spares M-T the box corners outside the triangle. Faces crossing z_clip, or with an edge shorter than
  ``EDGE_PRETEST_MIN_PX`` on the image (seen end-on), skip the pretest.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from calib.rays import normalized_to_ray, pixel_to_normalized

from ..kernels.methods import DEFAULT_METHOD, dtype_of, method_code, method_hit
from ..kernels.mt import intersect

TILE = 8
BOX_PAD_PX = 1e-6
BOX_PAD_REL = 1e-9
CLIP_Z_REL = 1e-12
EARLY_OUT_REL = 1e-12
EDGE_PRETEST_PX = 1e-4
TILE_FULL_CHECK = 4
SORT_INSERTION_MAX = 48
EDGE_PRETEST_REL = 1e-9
EDGE_PRETEST_MIN_PX = 1e-6


@njit(cache=True, parallel=True)
def face_boxes(points_cam, faces, face_ok, fx, skew, cx, fy, cy, z_clip):
    """Per face, from camera-frame vertices relative to the centre:

    - ``box`` (F, 4): undistorted-pixel box (umin, umax, vmin, vmax) of its part with z >= z_clip;
    - ``zmin`` (F,): smallest vertex z (clamped at 0), the nearest any of its points can be;
    - ``keep`` (F,): some part lies in front;
    - ``edges`` (F, 10): for faces wholly in front, the three edge lines in undistorted pixels as
      ``a x + b y + c`` (unit normals, so values are distances in pixels) and a margin (column 9);
      column 9 is -1 when there is no usable 2D pretest (clipped, or an edge seen end-on).
    """
    F = faces.shape[0]
    box = np.empty((F, 4))
    zmin = np.empty(F)
    keep = np.zeros(F, np.bool_)
    edges = np.empty((F, 10))
    for f in prange(F):
        edges[f, 9] = -1.0
        if not face_ok[f]:
            continue
        umin = np.inf
        umax = -np.inf
        vmin = np.inf
        vmax = -np.inf
        zlo = np.inf
        n_front = 0
        any_front = False
        for k in range(3):
            p = points_cam[faces[f, k]]
            zlo = min(zlo, p[2])
            if p[2] >= z_clip:
                n_front += 1
            # the clipped polygon's points: this vertex if in front, and the crossing if the edge to the
            # next vertex crosses the plane z = z_clip
            q = points_cam[faces[f, (k + 1) % 3]]
            for case in range(2):
                if case == 0:
                    if p[2] < z_clip:
                        continue
                    x, y, z = p[0], p[1], p[2]
                else:
                    if (p[2] < z_clip) == (q[2] < z_clip):
                        continue
                    s = (z_clip - p[2]) / (q[2] - p[2])
                    x = p[0] + s * (q[0] - p[0])
                    y = p[1] + s * (q[1] - p[1])
                    z = z_clip
                any_front = True
                xn = x / z
                yn = y / z
                u = fx * xn + skew * yn + cx
                v = fy * yn + cy
                umin = min(umin, u)
                umax = max(umax, u)
                vmin = min(vmin, v)
                vmax = max(vmax, v)
        if not any_front:
            continue
        mag = max(abs(umin), abs(umax), abs(vmin), abs(vmax))
        pad = BOX_PAD_PX + BOX_PAD_REL * mag
        box[f, 0] = umin - pad
        box[f, 1] = umax + pad
        box[f, 2] = vmin - pad
        box[f, 3] = vmax + pad
        zmin[f] = max(zlo, 0.0)
        keep[f] = True
        if n_front == 3:
            pu = np.empty(3)
            pv = np.empty(3)
            for k in range(3):
                p = points_cam[faces[f, k]]
                xn = p[0] / p[2]
                yn = p[1] / p[2]
                pu[k] = fx * xn + skew * yn + cx
                pv[k] = fy * yn + cy
            usable = True
            for k in range(3):
                k1 = (k + 1) % 3
                du = pu[k1] - pu[k]
                dv = pv[k1] - pv[k]
                length = np.sqrt(du * du + dv * dv)
                if not (length > EDGE_PRETEST_MIN_PX):
                    usable = False
                    break
                a = -dv / length
                b = du / length
                edges[f, 3 * k] = a
                edges[f, 3 * k + 1] = b
                edges[f, 3 * k + 2] = -(a * pu[k] + b * pv[k])
            if usable:
                edges[f, 9] = EDGE_PRETEST_PX + EDGE_PRETEST_REL * mag
    return box, zmin, keep, edges


@njit(cache=True, inline="always")
def _pretest(edges, f, x, y):
    """Conservative 2D test: can the ray through undistorted pixel (x, y) hit face f? (either winding)"""
    m = edges[f, 9]
    if m < 0.0:
        return True
    e0 = edges[f, 0] * x + edges[f, 1] * y + edges[f, 2]
    e1 = edges[f, 3] * x + edges[f, 4] * y + edges[f, 5]
    e2 = edges[f, 6] * x + edges[f, 7] * y + edges[f, 8]
    return (e0 >= -m and e1 >= -m and e2 >= -m) or (e0 <= m and e1 <= m and e2 <= m)


@njit(cache=True)
def _clamp_cell(x, origin, size, n):
    c = np.floor((x - origin) / size)
    if c < 0:
        return 0
    if c > n - 1:
        return n - 1
    return int(c)


@njit(cache=True)
def bin_faces(box, keep, x0, y0, cell, nx, ny):
    """CSR lists of faces per cell of an ``nx`` x ``ny`` grid with origin (x0, y0) and square ``cell`` size.
    Faces whose box misses the grid are not binned. Returns (cell_start (nx*ny+1,), cell_faces)."""
    F = box.shape[0]
    lo = np.empty((F, 4), np.int64)
    counts = np.zeros(nx * ny + 1, np.int64)
    xmax = x0 + nx * cell
    ymax = y0 + ny * cell
    for f in range(F):
        lo[f, 0] = -1
        if not keep[f]:
            continue
        if box[f, 1] < x0 or box[f, 0] > xmax or box[f, 3] < y0 or box[f, 2] > ymax:
            continue
        i0 = _clamp_cell(box[f, 0], x0, cell, nx)
        i1 = _clamp_cell(box[f, 1], x0, cell, nx)
        j0 = _clamp_cell(box[f, 2], y0, cell, ny)
        j1 = _clamp_cell(box[f, 3], y0, cell, ny)
        lo[f, 0], lo[f, 1], lo[f, 2], lo[f, 3] = i0, i1, j0, j1
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                counts[j * nx + i + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    out = np.empty(start[-1], np.int32)
    for f in range(F):
        if lo[f, 0] < 0:
            continue
        for j in range(lo[f, 2], lo[f, 3] + 1):
            for i in range(lo[f, 0], lo[f, 1] + 1):
                c = j * nx + i
                out[fill[c]] = f
                fill[c] += 1
    return start, out


@njit(cache=True, inline="always")
def _sort_by_zmin(cell_faces, s0, s1, zmin, lst):
    """Copy the cell's faces into ``lst``, nearest first. Short lists (the common case) by insertion sort;
    long ones (a dense mesh seen small puts thousands of faces in one tile) by argsort, to stay O(n log n).
    The order among equal ``zmin`` does not matter: the closest-hit rule breaks ties by face id."""
    n = s1 - s0
    if n > SORT_INSERTION_MAX:
        order = np.argsort(zmin[cell_faces[s0:s1]])
        for i in range(n):
            lst[i] = cell_faces[s0 + order[i]]
        return n
    for i in range(n):
        f = cell_faces[s0 + i]
        key = zmin[f]
        j = i - 1
        while j >= 0 and zmin[lst[j]] > key:
            lst[j + 1] = lst[j]
            j -= 1
        lst[j + 1] = f
    return n


@njit(cache=True, inline="always")
def _tile_zmax(bt, rd, tw, th):
    """Deepest hit z over a tile's pixels, inf while any pixel has no hit."""
    z = 0.0
    for j in range(th):
        for i in range(tw):
            q = j * TILE + i
            zq = bt[q] * rd[q, 3]
            if zq > z:
                z = zq
    return z


@njit(cache=True, inline="always")
def _write(p, f, t, u, v, cz, out_f, out_t, out_depth, out_bary):
    out_f[p] = f
    out_t[p] = t
    out_depth[p] = np.float32(t * cz)
    out_bary[p, 0] = np.float32(u)
    out_bary[p, 1] = np.float32(v)


@njit(cache=True, inline="always")
def _write_miss(p, out_f, out_t, out_depth, out_bary):
    out_f[p] = -1
    out_t[p] = np.inf
    out_depth[p] = 0.0
    out_bary[p, 0] = 0.0
    out_bary[p, 1] = 0.0


# ------------------------------------------------------------------ pieces the four cast loops share
# (inline: each loop compiles to the code it had with them written out)

@njit(cache=True, inline="always")
def _longest_run(start):
    """Largest ``start[c + 1] - start[c]``, at least 1: the size of a per-thread buffer."""
    n = 1
    for c in range(start.shape[0] - 1):
        n = max(n, start[c + 1] - start[c])
    return n


@njit(cache=True, inline="always")
def _hit_buffers(n):
    """Per-thread closest hit (t, face, u, v) and ray (world direction, camera z) of ``n`` pixels."""
    return np.empty(n), np.empty(n, np.int32), np.empty(n), np.empty(n), np.empty((n, 4))


@njit(cache=True, inline="always")
def _start_pixel(q, wx, wy, wz, cz, rd, bt, bf):
    rd[q, 0] = wx
    rd[q, 1] = wy
    rd[q, 2] = wz
    rd[q, 3] = cz
    bt[q] = np.inf
    bf[q] = -1


@njit(cache=True, inline="always")
def _start_pixel_method(q, wx, wy, wz, x, y, cz, rd, rf, bt, bf):
    """``_start_pixel``, and the ray in the method's precision with its normalised point (``rf``)."""
    _start_pixel(q, wx, wy, wz, cz, rd, bt, bf)
    rf[q, 0] = wx
    rf[q, 1] = wy
    rf[q, 2] = wz
    rf[q, 3] = x
    rf[q, 4] = y
    rf[q, 5] = cz


@njit(cache=True, inline="always")
def _face_vertices(verts, faces, f):
    a = verts[faces[f, 0]]
    b = verts[faces[f, 1]]
    c = verts[faces[f, 2]]
    return a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]


@njit(cache=True, inline="always")
def _tile_done(k, f, zmin, zmax_tile, bt, rd, tw, th):
    """Tile-level early out: faces come nearest first, so once every pixel has a hit and face ``f``
    starts beyond the deepest of them, no later face can be closer anywhere in the tile. Returns (done,
    zmax_tile), the deepest hit refreshed every TILE_FULL_CHECK faces while some pixel has none."""
    if k % TILE_FULL_CHECK == 0 and zmax_tile == np.inf:
        zmax_tile = _tile_zmax(bt, rd, tw, th)
    return zmin[f] * (1.0 - EARLY_OUT_REL) > zmax_tile, zmax_tile


@njit(cache=True, inline="always")
def _pixel_range(box, f, tx, ty, tw, th):
    """The tile's pixels inside face ``f``'s box: (i0, i1, j0, j1), empty when i0 > i1 or j0 > j1."""
    i0 = max(int(np.ceil(box[f, 0])), tx)
    i1 = min(int(np.floor(box[f, 1])), tx + tw - 1)
    j0 = max(int(np.ceil(box[f, 2])), ty)
    j1 = min(int(np.floor(box[f, 3])), ty + th - 1)
    return i0, i1, j0, j1


@njit(cache=True, inline="always")
def _keep_closest(q, f, t, u, v, bt, bf, bu, bv):
    """The closest-hit rule: smaller t, or equal t and a smaller face id."""
    if t < bt[q] or (t == bt[q] and t < np.inf and f < bf[q]):
        bt[q] = t
        bf[q] = f
        bu[q] = u
        bv[q] = v


@njit(cache=True, inline="always")
def _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary):
    for j in range(th):
        for i in range(tw):
            q = j * TILE + i
            p = (ty + j) * width + tx + i
            if bf[q] >= 0:
                _write(p, bf[q], bt[q], bu[q], bv[q], rd[q, 3], out_f, out_t, out_depth, out_bary)
            else:
                _write_miss(p, out_f, out_t, out_depth, out_bary)


@njit(cache=True, inline="always")
def _write_tile_misses(tx, ty, tw, th, width, out_f, out_t, out_depth, out_bary):
    for j in range(th):
        for i in range(tw):
            _write_miss((ty + j) * width + tx + i, out_f, out_t, out_depth, out_bary)


@njit(cache=True, inline="always")
def _write_cell(pix_list, p0, m, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary):
    """A cell's hits (its misses are written up front, by ``cast_camera``)."""
    for q in range(m):
        if bf[q] >= 0:
            _write(pix_list[p0 + q], bf[q], bt[q], bu[q], bv[q], rd[q, 3], out_f, out_t, out_depth, out_bary)


@njit(cache=True, parallel=True)
def cast_pinhole_tiles(verts, faces, box, zmin, edges, cell_start, cell_faces, nx, ny, width, height,
                       fx, skew, cx, fy, cy, R, cull_back, out_f, out_t, out_depth, out_bary):
    """Pinhole cameras: cells are TILE x TILE pixel tiles; each face visits the pixels inside its box.

    ``verts`` are world-axis vertices relative to the camera centre. Pixel rays are made on the fly by
    ``calib.rays`` (the same bits as ``Camera.pixel_rays``). Writes every pixel of ``out_*`` (flat,
    row-major): the closest hit, or the miss values (-1, inf, 0, 0).
    """
    max_list = _longest_run(cell_start)
    for row in prange(ny):
        bt, bf, bu, bv, rd = _hit_buffers(TILE * TILE)
        lst = np.empty(max_list, np.int32)
        ty = row * TILE
        th = min(TILE, height - ty)
        for col in range(nx):
            c = row * nx + col
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            tx = col * TILE
            tw = min(TILE, width - tx)
            if s0 == s1:
                _write_tile_misses(tx, ty, tw, th, width, out_f, out_t, out_depth, out_bary)
                continue
            for j in range(th):
                for i in range(tw):
                    x, y = pixel_to_normalized(float(tx + i), float(ty + j), fx, skew, cx, fy, cy)
                    _, _, cz, wx, wy, wz = normalized_to_ray(x, y, R)
                    _start_pixel(j * TILE + i, wx, wy, wz, cz, rd, bt, bf)
            n = _sort_by_zmin(cell_faces, s0, s1, zmin, lst)
            zmax_tile = np.inf
            for k in range(n):
                f = lst[k]
                done, zmax_tile = _tile_done(k, f, zmin, zmax_tile, bt, rd, tw, th)
                if done:
                    break
                i0, i1, j0, j1 = _pixel_range(box, f, tx, ty, tw, th)
                if i0 > i1 or j0 > j1:
                    continue
                zf = zmin[f] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, faces, f)
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        q = (j - ty) * TILE + (i - tx)
                        if zf > bt[q] * rd[q, 3]:
                            continue
                        if not _pretest(edges, f, float(i), float(j)):
                            continue
                        t, u, v = intersect(ax, ay, az, bx, by, bz, cx_, cy_, cz_,
                                            rd[q, 0], rd[q, 1], rd[q, 2], cull_back)
                        _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


@njit(cache=True)
def sort_pixels_into_cells(pix_uv, valid, x0, y0, cell, nx, ny):
    """CSR lists of valid pixels per cell by their undistorted coordinates ``pix_uv`` (N, 2)."""
    N = pix_uv.shape[0]
    cell_of = np.full(N, -1, np.int64)
    counts = np.zeros(nx * ny + 1, np.int64)
    for p in range(N):
        if not valid[p]:
            continue
        i = _clamp_cell(pix_uv[p, 0], x0, cell, nx)
        j = _clamp_cell(pix_uv[p, 1], y0, cell, ny)
        c = j * nx + i
        cell_of[p] = c
        counts[c + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    out = np.empty(start[-1], np.int64)
    for p in range(N):
        c = cell_of[p]
        if c >= 0:
            out[fill[c]] = p
            fill[c] += 1
    return start, out


@njit(cache=True, parallel=True)
def cast_scattered_cells(verts, faces, box, zmin, edges, cell_start, cell_faces, pix_start, pix_list, pix_uv, xy, R,
                         cull_back, out_f, out_t, out_depth, out_bary):
    """Distorted cameras: cells on the undistorted plane, each with its own pixels; a face is tested at
    the cell's pixels whose undistorted coordinates lie in its box. Rays come from the undistorted
    normalised coordinates ``xy`` through ``calib.rays`` (the same bits as ``Camera.pixel_rays``)."""
    n_cells = cell_start.shape[0] - 1
    max_list = _longest_run(cell_start)
    max_pix = _longest_run(pix_start)
    n_chunks = min(n_cells, 256)
    for chunk in prange(n_chunks):
        bt, bf, bu, bv, rd = _hit_buffers(max_pix)
        lst = np.empty(max_list, np.int32)
        for c in range(chunk, n_cells, n_chunks):
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            p0 = pix_start[c]
            p1 = pix_start[c + 1]
            if s0 == s1 or p0 == p1:
                continue
            m = p1 - p0
            for q in range(m):
                p = pix_list[p0 + q]
                _, _, cz, wx, wy, wz = normalized_to_ray(xy[p, 0], xy[p, 1], R)
                _start_pixel(q, wx, wy, wz, cz, rd, bt, bf)
            n = _sort_by_zmin(cell_faces, s0, s1, zmin, lst)
            for k in range(n):
                f = lst[k]
                zf = zmin[f] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, faces, f)
                u0, u1, v0, v1 = box[f, 0], box[f, 1], box[f, 2], box[f, 3]
                for q in range(m):
                    p = pix_list[p0 + q]
                    x = pix_uv[p, 0]
                    y = pix_uv[p, 1]
                    if x < u0 or x > u1 or y < v0 or y > v1:
                        continue
                    if zf > bt[q] * rd[q, 3]:
                        continue
                    if not _pretest(edges, f, x, y):
                        continue
                    t, u, v = intersect(ax, ay, az, bx, by, bz, cx_, cy_, cz_, rd[q, 0], rd[q, 1], rd[q, 2],
                                        cull_back)
                    _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_cell(pix_list, p0, m, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


# ------------------------------------------------------------------ the other methods, same loops
# The two kernels below are the two above with the engine's kernel replaced by ``methods.method_hit``
# (an integer code, one predictable branch per pair) on vertices and rays in the method's precision. The
# default configuration (``moller_trumbore_watertight``, float64) never runs them: it keeps the kernels
# above, unchanged, so its results and its speed do not depend on the other methods existing. Measured on
# a quiet machine, running the default through these (same bits) costs 52% on the bunny at 1280x960
# (42.7 against 28.0 ms) and 10% on nefertiti at 1920x1080: the second ray copy and the camera-frame
# vertex loads that ``barycentric_2d`` needs are paid by every method. That is why the loops are twice;
# every piece the four loops share is one of the inline helpers above.
# Binning, boxes, pretest, early outs and rays are the same, so the chart compares kernels only.


@njit(cache=True, parallel=True, error_model="numpy")
def cast_pinhole_tiles_method(verts, verts_cam, faces, box, zmin, edges, cell_start, cell_faces, nx, ny, width,
                              height, fx, skew, cx, fy, cy, R, cull_back, code, out_f, out_t, out_depth, out_bary):
    """``cast_pinhole_tiles`` with the method ``code``; ``verts``/``verts_cam`` (world axes / camera frame,
    relative to the centre) in the method's precision, which the rays are rounded to as well."""
    max_list = _longest_run(cell_start)
    for row in prange(ny):
        bt, bf, bu, bv, rd = _hit_buffers(TILE * TILE)
        rf = np.empty((TILE * TILE, 6), verts.dtype)
        lst = np.empty(max_list, np.int32)
        ty = row * TILE
        th = min(TILE, height - ty)
        for col in range(nx):
            c = row * nx + col
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            tx = col * TILE
            tw = min(TILE, width - tx)
            if s0 == s1:
                _write_tile_misses(tx, ty, tw, th, width, out_f, out_t, out_depth, out_bary)
                continue
            for j in range(th):
                for i in range(tw):
                    x, y = pixel_to_normalized(float(tx + i), float(ty + j), fx, skew, cx, fy, cy)
                    _, _, cz, wx, wy, wz = normalized_to_ray(x, y, R)
                    _start_pixel_method(j * TILE + i, wx, wy, wz, x, y, cz, rd, rf, bt, bf)
            n = _sort_by_zmin(cell_faces, s0, s1, zmin, lst)
            zmax_tile = np.inf
            for k in range(n):
                f = lst[k]
                done, zmax_tile = _tile_done(k, f, zmin, zmax_tile, bt, rd, tw, th)
                if done:
                    break
                i0, i1, j0, j1 = _pixel_range(box, f, tx, ty, tw, th)
                if i0 > i1 or j0 > j1:
                    continue
                zf = zmin[f] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, faces, f)
                pa = verts_cam[faces[f, 0]]
                pb = verts_cam[faces[f, 1]]
                pc = verts_cam[faces[f, 2]]
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        q = (j - ty) * TILE + (i - tx)
                        if zf > bt[q] * rd[q, 3]:
                            continue
                        if not _pretest(edges, f, float(i), float(j)):
                            continue
                        t, u, v = method_hit(code, ax, ay, az, bx, by, bz, cx_, cy_, cz_, pa, pb, pc,
                                             rf[q, 0], rf[q, 1], rf[q, 2], rf[q, 3], rf[q, 4], rf[q, 5], cull_back)
                        _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


@njit(cache=True, parallel=True, error_model="numpy")
def cast_scattered_cells_method(verts, verts_cam, faces, box, zmin, edges, cell_start, cell_faces, pix_start,
                                pix_list, pix_uv, xy, R, cull_back, code, out_f, out_t, out_depth, out_bary):
    """``cast_scattered_cells`` with the method ``code`` (see ``cast_pinhole_tiles_method``)."""
    n_cells = cell_start.shape[0] - 1
    max_list = _longest_run(cell_start)
    max_pix = _longest_run(pix_start)
    n_chunks = min(n_cells, 256)
    for chunk in prange(n_chunks):
        bt, bf, bu, bv, rd = _hit_buffers(max_pix)
        rf = np.empty((max_pix, 6), verts.dtype)
        lst = np.empty(max_list, np.int32)
        for c in range(chunk, n_cells, n_chunks):
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            p0 = pix_start[c]
            p1 = pix_start[c + 1]
            if s0 == s1 or p0 == p1:
                continue
            m = p1 - p0
            for q in range(m):
                p = pix_list[p0 + q]
                _, _, cz, wx, wy, wz = normalized_to_ray(xy[p, 0], xy[p, 1], R)
                _start_pixel_method(q, wx, wy, wz, xy[p, 0], xy[p, 1], cz, rd, rf, bt, bf)
            n = _sort_by_zmin(cell_faces, s0, s1, zmin, lst)
            for k in range(n):
                f = lst[k]
                zf = zmin[f] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, faces, f)
                pa = verts_cam[faces[f, 0]]
                pb = verts_cam[faces[f, 1]]
                pc = verts_cam[faces[f, 2]]
                u0, u1, v0, v1 = box[f, 0], box[f, 1], box[f, 2], box[f, 3]
                for q in range(m):
                    p = pix_list[p0 + q]
                    x = pix_uv[p, 0]
                    y = pix_uv[p, 1]
                    if x < u0 or x > u1 or y < v0 or y > v1:
                        continue
                    if zf > bt[q] * rd[q, 3]:
                        continue
                    if not _pretest(edges, f, x, y):
                        continue
                    t, u, v = method_hit(code, ax, ay, az, bx, by, bz, cx_, cy_, cz_, pa, pb, pc,
                                         rf[q, 0], rf[q, 1], rf[q, 2], rf[q, 3], rf[q, 4], rf[q, 5], cull_back)
                    _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_cell(pix_list, p0, m, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


@njit(cache=True)
def face_pixel_counts(face_id, n_faces):
    """Sorted visible face ids and their pixel counts from a flat face-id image."""
    counts = np.zeros(n_faces, np.int64)
    for p in range(face_id.shape[0]):
        f = face_id[p]
        if f >= 0:
            counts[f] += 1
    faces = np.nonzero(counts)[0]
    return faces.astype(np.int64), counts[faces]


def cast_camera(verts_rel, faces, face_ok, R, K, width, height, xy=None, valid=None, cull_back=False,
                method=DEFAULT_METHOD, precision="float64", default_kernels=True):
    """Closest hits of every pixel ray of one camera.

    Parameters
    ----------
    verts_rel : (V, 3) float64
        Vertices minus the camera centre, world axes.
    faces : (F, 3) int32
    face_ok : (F,) bool
        Faces that can be hit (not degenerate).
    R, K : (3, 3) float64
        World-to-camera rotation and intrinsics.
    width, height : int
    xy : (H*W, 2) float64, optional
        Undistorted normalised coordinates of each pixel's ray (row-major); ``None`` for a camera without
        distortion, whose rays are made on the fly from K.
    valid : (H*W,) bool, optional
        Rays that exist (with ``xy``); invalid rays never hit.
    method : str
        Ray/triangle method, a name of ``visibility.kernels.methods.METHODS``; the engine's own kernel
        (``moller_trumbore_watertight``) by default.
    precision : {"float64", "float32"}
        The method's arithmetic. float32 rounds the camera-relative float64 vertices and the float64 rays.
        The default pair runs the default kernels; any other runs the ``*_method`` kernels, same loops.
    default_kernels : bool
        False sends even the default pair through the ``*_method`` kernels (same bits, tested), so that a
        comparison of methods compares kernels in one loop.

    Returns
    -------
    face_id (N,) int32, t (N,) float64, depth_z (N,) float32, bary (N, 2) float32, stats dict
    """
    code = method_code(method)
    dtype = dtype_of(precision)
    default = default_kernels and code == method_code(DEFAULT_METHOD) and precision == "float64"
    n = width * height
    if xy is None:  # the pinhole kernel writes every pixel
        out_f, out_t = np.empty(n, np.int32), np.empty(n)
        out_depth, out_bary = np.empty(n, np.float32), np.empty((n, 2), np.float32)
    else:
        out_f, out_t = np.full(n, -1, np.int32), np.full(n, np.inf)
        out_depth, out_bary = np.zeros(n, np.float32), np.zeros((n, 2), np.float32)
    R = np.ascontiguousarray(R, dtype=np.float64)
    points_cam = verts_rel @ R.T
    scale = float(np.abs(points_cam).max()) if len(points_cam) else 1.0
    fx, skew, cx, fy, cy = (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]))
    box, zmin, keep, edges = face_boxes(points_cam, faces, face_ok, fx, skew, cx, fy, cy, CLIP_Z_REL * scale)
    if not default:  # the method's own copies, rounded from the float64 relative geometry
        verts_m = np.ascontiguousarray(verts_rel, dtype=dtype)
        verts_cam_m = np.ascontiguousarray(points_cam, dtype=dtype)
    cell_faces = np.zeros(0, np.int32)
    if xy is None:
        nx = -(-width // TILE)
        ny = -(-height // TILE)
        # pixel centres sit at integers; tile k covers [k*TILE - 0.5, (k+1)*TILE - 0.5)
        start, cell_faces = bin_faces(box, keep, -0.5, -0.5, float(TILE), nx, ny)
        if default:
            cast_pinhole_tiles(verts_rel, faces, box, zmin, edges, start, cell_faces, nx, ny, width, height,
                               fx, skew, cx, fy, cy, R, cull_back, out_f, out_t, out_depth, out_bary)
        else:
            cast_pinhole_tiles_method(verts_m, verts_cam_m, faces, box, zmin, edges, start, cell_faces, nx, ny,
                                      width, height, fx, skew, cx, fy, cy, R, cull_back, code,
                                      out_f, out_t, out_depth, out_bary)
        path = "tiles/pinhole"
    else:
        xy = np.ascontiguousarray(xy, dtype=np.float64)
        pix_uv = np.empty_like(xy)
        pix_uv[:, 0] = fx * xy[:, 0] + skew * xy[:, 1] + cx
        pix_uv[:, 1] = fy * xy[:, 1] + cy
        good = np.ones(n, bool) if valid is None else np.asarray(valid, bool).copy()
        good &= np.all(np.isfinite(pix_uv), axis=1)
        if good.any():
            lo = pix_uv[good].min(axis=0)
            hi = pix_uv[good].max(axis=0)
            # cells sized for ~TILE*TILE pixels each on average over the undistorted extent
            area = max((hi[0] - lo[0]) * (hi[1] - lo[1]), 1e-12)
            cell = float(np.sqrt(area * TILE * TILE / good.sum()))
            cell = max(cell, 1e-9 * max(np.abs(lo).max(), np.abs(hi).max(), 1.0))
            nx = int(np.floor((hi[0] - lo[0]) / cell)) + 1
            ny = int(np.floor((hi[1] - lo[1]) / cell)) + 1
            start, cell_faces = bin_faces(box, keep, lo[0], lo[1], cell, nx, ny)
            pstart, plist = sort_pixels_into_cells(pix_uv, good, lo[0], lo[1], cell, nx, ny)
            if default:
                cast_scattered_cells(verts_rel, faces, box, zmin, edges, start, cell_faces, pstart, plist, pix_uv,
                                     xy, R, cull_back, out_f, out_t, out_depth, out_bary)
            else:
                cast_scattered_cells_method(verts_m, verts_cam_m, faces, box, zmin, edges, start, cell_faces,
                                            pstart, plist, pix_uv, xy, R, cull_back, code,
                                            out_f, out_t, out_depth, out_bary)
        path = "tiles/distorted"
    stats = {"path": path, "method": method, "precision": precision, "faces_in_view": int(keep.sum()),
             "candidate_pairs": int(len(cell_faces))}
    return out_f, out_t, out_depth, out_bary, stats
