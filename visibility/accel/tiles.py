"""One planar view: M-T per pixel against the faces binned to its cell, nearest first.

All rays of a camera leave its centre, so no 3D acceleration structure is needed for them.
``frustum.face_regions`` gives each face its region of the view (clipped to the viewing frustum, faces
crossing the camera plane included), ``binning`` lists the faces of each cell, and the loops below test
each pixel against its cell's faces with the engine's kernel.

- Pinhole views: the undistorted plane *is* the image, cells are square pixel tiles, and each face
  visits exactly the pixels inside its box.
- Scattered views (distorted cameras): each pixel's ray has undistorted coordinates (computed by
  ``calib``); cells form a regular grid on the undistorted plane, pixels are sorted into them, and each face
  visits the pixels of its cells whose undistorted coordinates fall in its box. Conservative under any
  distortion, since every test is made where the edges are straight.

In each cell the faces are taken nearest first: a face is skipped at a pixel once its depth bound lies
beyond that pixel's current hit, and a pinhole tile stops once all its pixels are hit and the next face
starts beyond the deepest of them (checked every ``TILE_FULL_CHECK`` faces; the deepest hit only decreases,
so a stale value is conservative). A pinhole tile sorts its faces by depth bound exactly (its stop needs
it); a scattered cell by depth bucket only (``depth_bucket``), keeping binning's order within a bucket,
which is faster there (``_sort_by_bucket``). The order changes the work, never the result: the closest-hit
rule does not depend on it. Before M-T, a pixel is tested against the face's
edge lines (``frustum.pretest``), which rejects only rays that lie outside by more than the lines' margins.

Vertices reach the kernel as ``vertex - origin``, one float64 subtraction per coordinate, exactly as
``Camera.center`` relative vertices and the BVH's leaves give them: the same bits on every path.

Numeric assumptions, stated once (the face regions' own are in ``frustum``):
- ``EARLY_OUT_REL``: a face is skipped at a pixel when its depth bound exceeds the pixel's current hit
  depth by more than this relative margin, so rounding never skips a face that ties.
- ``views.RECT_PAD_PX``: the view's rectangle reaches this far beyond the outermost pixel rays, so that
  every box padding fits inside it.

A view's pixels (the pinhole rectangle, or a scattered view's cells and sub-cells) are ``views``'. The
four loops stay together in this file, a little over 600 lines, because they share every helper and are
meant to be read side by side (see "the other methods, same loops" below).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from calib.rays import cam_to_world, normalized_to_ray, pixel_to_normalized

from ..kernels.methods import DEFAULT_METHOD, dtype_of, method_code, method_hit
from ..kernels.mt import intersect
from . import threads
from .binning import bin_faces, sub_index
from .frustum import cull_faces, face_regions, inside_lines, lines_of, pretest
from .views import pinhole_rect, scattered_pixels

TILE = 8
EARLY_OUT_REL = 1e-12
TILE_FULL_CHECK = 4
#: Longest face lists sorted by insertion, in a scattered cell (``_sort_by_bucket``) and in a pinhole tile
#: (``_sort_tile``); longer ones by merge sort, to stay O(n log n).
SORT_INSERTION_MAX = 48
TILE_INSERTION_MAX = 256
#: Runs sorted by insertion before a longer list's merges (``_sort_listed``).
MERGE_RUN = 16
#: Consecutive cells a thread of the scattered loop takes at a time.
CELLS_PER_CHUNK = 16


#: Depth buckets per octave of a scattered cell's face order (``depth_bucket``). Faces in a bucket stay in
#: binning's (the mesh's) order, which the loop runs faster than exact depth order. The loop alone, two
#: threads, against the exact sort: panorama in the room (6 views) 84 -> 75 ms, TUM-VI fisheye inside
#: nefertiti 24 -> 21.5, the room's OpenCV-lens down view 57 -> 52, a 6.4M-face close-up through that lens
#: 147 -> 117, the bunny through it 36 -> 36. 4 per octave kept only half the panorama's gain; 1 per
#: octave cost the bunny 15 %; no sort at all took the panorama to 73 ms but cost the bunny 13 %.
DEPTH_BUCKETS_PER_OCTAVE = 2
_NO_DEPTH_BUCKET = -(1 << 40)


@njit(cache=True, inline="always")
def depth_bucket(z):
    """The depth bucket of a depth bound ``z``: ``DEPTH_BUCKETS_PER_OCTAVE`` equal steps of each octave
    [2^(e-1), 2^e), non-decreasing in ``z`` (exact: ``frexp`` splits the float). Bounds <= 0 (and NaN)
    share the lowest bucket."""
    if not (z > 0.0):
        return _NO_DEPTH_BUCKET
    mant, e = math.frexp(z)  # z = mant * 2^e, 0.5 <= mant < 1
    return DEPTH_BUCKETS_PER_OCTAVE * e + int((mant - 0.5) * (2 * DEPTH_BUCKETS_PER_OCTAVE))


@njit(cache=True, inline="always")
def _insertion_sort(lst, keys, lo, hi):
    """Sort ``lst[lo:hi]`` and ``keys[lo:hi]`` together by key, stably, by insertion."""
    for i in range(lo + 1, hi):
        f = lst[i]
        key = keys[i]
        j = i - 1
        while j >= lo and keys[j] > key:
            lst[j + 1] = lst[j]
            keys[j + 1] = keys[j]
            j -= 1
        lst[j + 1] = f
        keys[j + 1] = key


@njit(cache=True, inline="always")
def _sort_listed(lst, keys, n, insertion_max):
    """Sort ``lst[:n]`` and ``keys[:n]`` together by key, stably: by insertion up to ``insertion_max``
    items; beyond, a bottom-up merge sort (O(n log n)) of runs of ``MERGE_RUN`` sorted by insertion.

    Written out rather than ``np.argsort(kind="mergesort")`` and two gathers: as fast on 300 to 4,000
    items (runs of 16, as numpy's 20), and numba compiles numpy's sort in 1-3 s per key type, on the first
    run's critical path (slice assignments cost as much again: the copies are loops)."""
    if n <= insertion_max:
        _insertion_sort(lst, keys, 0, n)
        return
    for lo in range(0, n, MERGE_RUN):
        _insertion_sort(lst, keys, lo, min(lo + MERGE_RUN, n))
    src_lst, src_keys = lst, keys
    dst_lst, dst_keys = np.empty(n, lst.dtype), np.empty(n, keys.dtype)
    width = MERGE_RUN
    in_scratch = False
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            if mid < hi and not (src_keys[mid] < src_keys[mid - 1]):
                for k in range(lo, hi):  # the two runs are in order already
                    dst_lst[k] = src_lst[k]
                    dst_keys[k] = src_keys[k]
                continue
            i, j, o = lo, mid, lo
            while i < mid and j < hi:
                key_i = src_keys[i]
                key_j = src_keys[j]
                if key_j < key_i:  # ties take the left run: stable
                    dst_lst[o] = src_lst[j]
                    dst_keys[o] = key_j
                    j += 1
                else:
                    dst_lst[o] = src_lst[i]
                    dst_keys[o] = key_i
                    i += 1
                o += 1
            while i < mid:
                dst_lst[o] = src_lst[i]
                dst_keys[o] = src_keys[i]
                i += 1
                o += 1
            while j < hi:
                dst_lst[o] = src_lst[j]
                dst_keys[o] = src_keys[j]
                j += 1
                o += 1
        src_lst, dst_lst = dst_lst, src_lst
        src_keys, dst_keys = dst_keys, src_keys
        in_scratch = not in_scratch
        width *= 2
    if in_scratch:
        for i in range(n):
            lst[i] = src_lst[i]
            keys[i] = src_keys[i]


@njit(cache=True)
def _sort_by_bucket(cell_faces, s0, s1, zmin, lst, keys):
    """Copy the cell's faces into ``lst`` by ascending ``depth_bucket`` of their depth bound, in their
    listed order within a bucket (``_sort_listed``, up to ``SORT_INSERTION_MAX`` by insertion);
    ``keys[:n]`` then holds their buckets. Returns n."""
    n = s1 - s0
    for i in range(n):
        lst[i] = cell_faces[s0 + i]
        keys[i] = depth_bucket(zmin[lst[i]])
    _sort_listed(lst, keys, n, SORT_INSERTION_MAX)
    return n


@njit(cache=True)
def _sort_tile(cell_faces, s0, s1, zmin, lst, lst_zmin):
    """A pinhole tile's faces into ``lst``, nearest first (ascending depth bound, exactly: its early outs
    need it); ``lst_zmin[:n]`` then holds their depth bounds. Returns n.

    Sorted on a local copy of the keys (``_sort_listed``), by insertion up to ``TILE_INSERTION_MAX`` faces:
    against indirect loads and an argsort beyond 48 faces, 4-6 % off the bunny's, the terrain's and the
    6.4M-face close-up's loops, the street's unchanged. The order among equal depth bounds does not
    matter: the closest-hit rule breaks ties by face id."""
    n = s1 - s0
    for i in range(n):
        lst[i] = cell_faces[s0 + i]
        lst_zmin[i] = zmin[lst[i]]
    _sort_listed(lst, lst_zmin, n, TILE_INSERTION_MAX)
    return n


@njit(cache=True)
def _tile_zmax(bt, rd, tw, th):
    """Deepest hit z over a tile's pixels, inf while any pixel has no hit."""
    z = 0.0
    for j in range(th):
        for i in range(tw):
            q = j * TILE + i
            zq = bt[q] * rd[3, q]
            if zq > z:
                z = zq
    return z


@njit(cache=True)
def _write(p, f, t, u, v, cz, out_f, out_t, out_depth, out_bary):
    out_f[p] = f
    out_t[p] = t
    out_depth[p] = np.float32(t * cz)
    out_bary[p, 0] = np.float32(u)
    out_bary[p, 1] = np.float32(v)


@njit(cache=True)
def _write_miss(p, out_f, out_t, out_depth, out_bary):
    out_f[p] = -1
    out_t[p] = np.inf
    out_depth[p] = 0.0
    out_bary[p, 0] = 0.0
    out_bary[p, 1] = 0.0


# ------------------------------------------------------------------ pieces the four cast loops share
# Helpers run per pixel or per (face, tile) carry ``inline="always"`` (numba inlines their IR into each
# loop): called as plain njit functions they made the loops 30% slower and binning 2x (bunny 1280x960:
# loop 25 against 33 ms, bin 3.5 against 6 ms). The rest stay plain: inlining every helper (5f7d8f7, then
# all of them) only lengthened the cold compile (the demo 51 -> 64 s) for no speed.

@njit(cache=True)
def _longest_run(start):
    """Largest ``start[c + 1] - start[c]``, at least 1: the size of a per-thread buffer."""
    n = 1
    for c in range(start.shape[0] - 1):
        n = max(n, start[c + 1] - start[c])
    return n


@njit(cache=True)
def _hit_buffers(n):
    """Per-thread closest hit (t, face, u, v) and ray (world direction, camera z) of ``n`` pixels."""
    return np.empty(n), np.empty(n, np.int32), np.empty(n), np.empty(n), np.empty((4, n))


@njit(cache=True, inline="always")
def _start_pixel(q, wx, wy, wz, cz, rd, bt, bf):
    rd[0, q] = wx
    rd[1, q] = wy
    rd[2, q] = wz
    rd[3, q] = cz
    bt[q] = np.inf
    bf[q] = -1


@njit(cache=True)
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
def _face_vertices(verts, ox, oy, oz, faces, f):
    """Face ``f``'s vertices relative to the origin (``vertex - origin``, the bits every path uses)."""
    i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
    return (verts[i, 0] - ox, verts[i, 1] - oy, verts[i, 2] - oz, verts[j, 0] - ox, verts[j, 1] - oy,
            verts[j, 2] - oz, verts[k, 0] - ox, verts[k, 1] - oy, verts[k, 2] - oz)


@njit(cache=True, inline="always")
def _tile_done(k, lst_zmin, zmax_tile, bt, rd, tw, th):
    """Tile-level early out: faces come nearest first, so once every pixel has a hit and the ``k``-th face
    starts beyond the deepest of them (its depth bound ``lst_zmin[k]``, ``_sort_tile``), no later face can be
    closer anywhere in the tile. Returns (done, zmax_tile), the deepest hit refreshed every
    TILE_FULL_CHECK faces while some pixel has none."""
    if k % TILE_FULL_CHECK == 0 and zmax_tile == np.inf:
        zmax_tile = _tile_zmax(bt, rd, tw, th)
    return lst_zmin[k] * (1.0 - EARLY_OUT_REL) > zmax_tile, zmax_tile


@njit(cache=True, inline="always")
def _pixel_range(box, m, tx, ty, tw, th):
    """The tile's pixels inside candidate ``m``'s box: (i0, i1, j0, j1), empty when i0 > i1 or j0 > j1."""
    i0 = max(int(np.ceil(box[m, 0])), tx)
    i1 = min(int(np.floor(box[m, 1])), tx + tw - 1)
    j0 = max(int(np.ceil(box[m, 2])), ty)
    j1 = min(int(np.floor(box[m, 3])), ty + th - 1)
    return i0, i1, j0, j1


@njit(cache=True, inline="always")
def _keep_closest(q, f, t, u, v, bt, bf, bu, bv):
    """The closest-hit rule: smaller t, or equal t and a smaller face id."""
    # selects, not a branch: which face wins a pixel is unpredictable
    b_t = bt[q]
    b_f = bf[q]
    better = (t < b_t) | ((t == b_t) & (t < np.inf) & (f < b_f))
    bt[q] = t if better else b_t
    bf[q] = f if better else b_f
    bu[q] = u if better else bu[q]
    bv[q] = v if better else bv[q]


@njit(cache=True, inline="always")
def _may_hit(ln, u, v, zf, z_hit):
    """``frustum.inside_lines`` and the depth early out in one expression without branches: the pixel at
    (u, v) whose current hit lies at depth ``z_hit`` may hit the face of lines ``ln`` and depth bound ``zf``."""
    return inside_lines(ln, u, v) & (not (zf > z_hit))


@njit(cache=True)
def _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary):
    for j in range(th):
        for i in range(tw):
            q = j * TILE + i
            p = (ty + j) * width + tx + i
            if bf[q] >= 0:
                _write(p, bf[q], bt[q], bu[q], bv[q], rd[3, q], out_f, out_t, out_depth, out_bary)
            else:
                _write_miss(p, out_f, out_t, out_depth, out_bary)


@njit(cache=True)
def _write_tile_misses(tx, ty, tw, th, width, out_f, out_t, out_depth, out_bary):
    for j in range(th):
        for i in range(tw):
            _write_miss((ty + j) * width + tx + i, out_f, out_t, out_depth, out_bary)


@threads.loop_kernel
def cast_pinhole_tiles(counter, verts, origin, faces, cand, box, zmin, lines, cell_start, cell_items, nx, ny, width,
                       height, fx, skew, cx, fy, cy, R, cull_back, out_f, out_t, out_depth, out_bary):
    """Pinhole views: cells are TILE x TILE pixel tiles; each face visits the pixels inside its box.

    ``verts`` are world vertices, made relative to ``origin`` on the fly; ``cand`` maps the candidate
    indices of ``box``, ``zmin``, ``lines`` and ``cell_items`` to face ids. Pixel rays are made on the fly
    by ``calib.rays`` (the same bits as ``Camera.pixel_rays``). Writes every pixel of ``out_*`` (flat,
    row-major): the closest hit, or the miss values (-1, inf, 0, 0).
    """
    max_list = _longest_run(cell_start)
    ox, oy, oz = origin[0], origin[1], origin[2]
    bt, bf, bu, bv, rd = _hit_buffers(TILE * TILE)
    sel = np.empty(TILE * TILE, np.int64)
    lst = np.empty(max_list, np.int32)
    lst_zmin = np.empty(max_list)
    while True:
        row = threads.claim(counter)  # tile rows one at a time: their costs differ widely
        if row >= ny:
            return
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
            n = _sort_tile(cell_items, s0, s1, zmin, lst, lst_zmin)
            zmax_tile = np.inf
            for k in range(n):
                m = lst[k]
                done, zmax_tile = _tile_done(k, lst_zmin, zmax_tile, bt, rd, tw, th)
                if done:
                    break
                i0, i1, j0, j1 = _pixel_range(box, m, tx, ty, tw, th)
                if i0 > i1 or j0 > j1:
                    continue
                f = cand[m]
                zf = zmin[m] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, ox, oy, oz, faces, f)
                ln = lines_of(lines, m)
                n_sel = 0
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        q = (j - ty) * TILE + (i - tx)
                        sel[n_sel] = q
                        n_sel += _may_hit(ln, float(i), float(j), zf, bt[q] * rd[3, q])
                for e in range(n_sel):
                    q = sel[e]
                    t, u, v = intersect(ax, ay, az, bx, by, bz, cx_, cy_, cz_,
                                        rd[0, q], rd[1, q], rd[2, q], cull_back)
                    _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


@njit(cache=True)
def cell_ray(q, cell_xy, cell_dcam, cell_zview, cell_dfac, R, from_dirs):
    """The ray of the ``q``-th pixel of a scattered view, in cell order: (unit world direction, its z in the
    view's frame, the factor that turns t into the depth written), made exactly as ``Camera.pixel_rays``
    makes it (from the undistorted normalised ``cell_xy``, or from the unit camera-frame ``cell_dcam``)."""
    if from_dirs:
        wx, wy, wz = cam_to_world(cell_dcam[q, 0], cell_dcam[q, 1], cell_dcam[q, 2], R)
        return wx, wy, wz, cell_zview[q], cell_dfac[q]
    _, _, cz, wx, wy, wz = normalized_to_ray(cell_xy[q, 0], cell_xy[q, 1], R)
    return wx, wy, wz, cz, cz


@njit(cache=True)
def _write_cell_rays(pix_list, p0, npix, bt, bf, bu, bv, dfac, out_f, out_t, out_depth, out_bary):
    """A cell's hits, depth = t times each pixel's depth factor (``dfac``); its misses are written up front,
    by ``cast_camera``."""
    for q in range(npix):
        if bf[q] >= 0:
            _write(pix_list[p0 + q], bf[q], bt[q], bu[q], bv[q], dfac[q], out_f, out_t, out_depth, out_bary)


@threads.loop_kernel
def cast_scattered_cells(counter, verts, origin, faces, cand, box, zmin, lines, cell_start, cell_items, pix_start,
                         pix_list, x0, y0, cell, nx, cell_sub, sub_base, sub_start, cell_uv, cell_xy, cell_dcam,
                         cell_zview, cell_dfac, from_dirs, R, cull_back, out_f, out_t, out_depth, out_bary):
    """Scattered views: cells on the view's undistorted plane, each with its own pixels; a face is tested at
    the cell's pixels whose undistorted coordinates lie in its box, read row by row from the sub-cells the
    box meets (``binning.sort_pixels_into_cells``: the grid's origin ``x0, y0``, ``cell`` and ``nx``, and
    the cells' sub-cells).

    ``cell_uv`` (G, 2) holds each pixel's undistorted pixel coordinates on the view's plane, in cell order
    (``pix_list`` gives each one's image index); its ray is made by ``cell_ray`` with the camera's
    rotation ``R``. A cell reads its pixels sequentially; cells are taken CELLS_PER_CHUNK consecutive ones
    at a time."""
    n_cells = cell_start.shape[0] - 1
    max_list = _longest_run(cell_start)
    max_pix = _longest_run(pix_start)
    n_chunks = (n_cells + CELLS_PER_CHUNK - 1) // CELLS_PER_CHUNK
    ox, oy, oz = origin[0], origin[1], origin[2]
    bt, bf, bu, bv, rd = _hit_buffers(max_pix)
    dfac = np.empty(max_pix)
    sel = np.empty(max_pix, np.int64)
    lst = np.empty(max_list, np.int32)
    keys = np.empty(max_list, np.int64)
    while True:
        chunk = threads.claim(counter)
        if chunk >= n_chunks:
            return
        for c in range(chunk * CELLS_PER_CHUNK, min(n_cells, (chunk + 1) * CELLS_PER_CHUNK)):
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            p0 = pix_start[c]
            p1 = pix_start[c + 1]
            if s0 == s1 or p0 == p1:
                continue
            npix = p1 - p0
            for q in range(npix):
                wx, wy, wz, zv, df = cell_ray(p0 + q, cell_xy, cell_dcam, cell_zview, cell_dfac, R, from_dirs)
                _start_pixel(q, wx, wy, wz, zv, rd, bt, bf)
                dfac[q] = df
            ns = cell_sub[c]
            sub = cell / ns
            si_first = (c % nx) * ns
            sj_first = (c // nx) * ns
            base = sub_base[c]
            n = _sort_by_bucket(cell_items, s0, s1, zmin, lst, keys)
            for k in range(n):
                m = lst[k]
                f = cand[m]
                zf = zmin[m] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, ox, oy, oz, faces, f)
                u0, u1, v0, v1 = box[m, 0], box[m, 1], box[m, 2], box[m, 3]
                i0 = sub_index(u0, x0, sub, si_first, ns)
                i1 = sub_index(u1, x0, sub, si_first, ns)
                j0 = sub_index(v0, y0, sub, sj_first, ns)
                j1 = sub_index(v1, y0, sub, sj_first, ns)
                ln = lines_of(lines, m)
                # every row's pixels into one list, then one M-T loop: an item spans 3.3 sub-cell rows on
                # average (the fisheye), and each loop's exit is a mispredicted branch
                n_sel = 0
                for sj in range(j0, j1 + 1):
                    row = base + sj * ns
                    for q in range(sub_start[row + i0] - p0, sub_start[row + i1 + 1] - p0):
                        x = cell_uv[p0 + q, 0]
                        y = cell_uv[p0 + q, 1]
                        ok = (x >= u0) & (x <= u1) & (y >= v0) & (y <= v1) & _may_hit(ln, x, y, zf, bt[q] * rd[3, q])
                        sel[n_sel] = q
                        n_sel += ok
                for e in range(n_sel):
                    q = sel[e]
                    t, u, v = intersect(ax, ay, az, bx, by, bz, cx_, cy_, cz_, rd[0, q], rd[1, q], rd[2, q],
                                        cull_back)
                    _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_cell_rays(pix_list, p0, npix, bt, bf, bu, bv, dfac, out_f, out_t, out_depth, out_bary)


def ray_sources(sp):
    """(cell_xy, cell_dcam, cell_zview, cell_dfac, from_dirs) of a scattered view, for ``cell_ray`` (the
    sources a view does not use are empty)."""
    if sp.cell_dcam is None:
        return sp.cell_xy, np.zeros((0, 3)), np.zeros(0), np.zeros(0), False
    return np.zeros((0, 2)), sp.cell_dcam, sp.cell_zview, sp.cell_dfac, True


# ------------------------------------------------------------------ the other methods, same loops
# The two kernels below are the two above with the engine's kernel replaced by ``methods.method_hit``
# (an integer code, one predictable branch per pair) on vertices and rays in the method's precision. The
# default configuration (``moller_trumbore_watertight``, float64) never runs them: it keeps the kernels
# above, so its results and its speed do not depend on the other methods existing (running the default
# through these, same bits, costs it ~50 % on the bunny: the second ray copy and the camera-frame vertex
# loads that ``barycentric_2d`` needs are paid by every method). One loop for both, the engine chosen by a
# ``numba.literally`` flag, was tried and reverted: the engine's loop ran 6x slower (bunny 1280x960: 138
# against 22 ms; 36x with numba's IR inlining), the method's array views staying in its hot loop. Every piece
# the four loops share is one of the helpers above; binning, boxes, pretests, early outs and rays are the
# same, so the chart compares kernels only.


@threads.loop_kernel
def cast_pinhole_tiles_method(counter, verts, verts_cam, faces, cand, box, zmin, lines, cell_start, cell_items,
                              nx, ny, width, height, fx, skew, cx, fy, cy, R, cull_back, code,
                              out_f, out_t, out_depth, out_bary):
    """``cast_pinhole_tiles`` with the method ``code``; ``verts``/``verts_cam`` (world axes / camera frame,
    relative to the centre) in the method's precision, which the rays are rounded to as well."""
    max_list = _longest_run(cell_start)
    bt, bf, bu, bv, rd = _hit_buffers(TILE * TILE)
    rf = np.empty((TILE * TILE, 6), verts.dtype)
    lst = np.empty(max_list, np.int32)
    lst_zmin = np.empty(max_list)
    while True:
        row = threads.claim(counter)
        if row >= ny:
            return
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
            n = _sort_tile(cell_items, s0, s1, zmin, lst, lst_zmin)
            zmax_tile = np.inf
            for k in range(n):
                m = lst[k]
                done, zmax_tile = _tile_done(k, lst_zmin, zmax_tile, bt, rd, tw, th)
                if done:
                    break
                i0, i1, j0, j1 = _pixel_range(box, m, tx, ty, tw, th)
                if i0 > i1 or j0 > j1:
                    continue
                f = cand[m]
                zf = zmin[m] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, 0.0, 0.0, 0.0, faces, f)
                pa = verts_cam[faces[f, 0]]
                pb = verts_cam[faces[f, 1]]
                pc = verts_cam[faces[f, 2]]
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        q = (j - ty) * TILE + (i - tx)
                        if zf > bt[q] * rd[3, q]:
                            continue
                        if not pretest(lines, m, float(i), float(j)):
                            continue
                        t, u, v = method_hit(code, ax, ay, az, bx, by, bz, cx_, cy_, cz_, pa, pb, pc,
                                             rf[q, 0], rf[q, 1], rf[q, 2], rf[q, 3], rf[q, 4], rf[q, 5], cull_back)
                        _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_tile(tx, ty, tw, th, width, bt, bf, bu, bv, rd, out_f, out_t, out_depth, out_bary)


@threads.loop_kernel
def cast_scattered_cells_method(counter, verts, verts_cam, faces, cand, box, zmin, lines, cell_start, cell_items,
                                pix_start, pix_list, cell_uv, cell_xy, R, cull_back, code, out_f, out_t, out_depth,
                                out_bary):
    """``cast_scattered_cells`` with the method ``code`` (see ``cast_pinhole_tiles_method``)."""
    n_cells = cell_start.shape[0] - 1
    max_list = _longest_run(cell_start)
    max_pix = _longest_run(pix_start)
    n_chunks = (n_cells + CELLS_PER_CHUNK - 1) // CELLS_PER_CHUNK
    bt, bf, bu, bv, rd = _hit_buffers(max_pix)
    rf = np.empty((max_pix, 6), verts.dtype)
    lst = np.empty(max_list, np.int32)
    keys = np.empty(max_list, np.int64)
    while True:
        chunk = threads.claim(counter)
        if chunk >= n_chunks:
            return
        for c in range(chunk * CELLS_PER_CHUNK, min(n_cells, (chunk + 1) * CELLS_PER_CHUNK)):
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            p0 = pix_start[c]
            p1 = pix_start[c + 1]
            if s0 == s1 or p0 == p1:
                continue
            npix = p1 - p0
            for q in range(npix):
                x, y = cell_xy[p0 + q, 0], cell_xy[p0 + q, 1]
                _, _, cz, wx, wy, wz = normalized_to_ray(x, y, R)
                _start_pixel_method(q, wx, wy, wz, x, y, cz, rd, rf, bt, bf)
            n = _sort_by_bucket(cell_items, s0, s1, zmin, lst, keys)
            for k in range(n):
                m = lst[k]
                f = cand[m]
                zf = zmin[m] * (1.0 - EARLY_OUT_REL)
                ax, ay, az, bx, by, bz, cx_, cy_, cz_ = _face_vertices(verts, 0.0, 0.0, 0.0, faces, f)
                pa = verts_cam[faces[f, 0]]
                pb = verts_cam[faces[f, 1]]
                pc = verts_cam[faces[f, 2]]
                u0, u1, v0, v1 = box[m, 0], box[m, 1], box[m, 2], box[m, 3]
                for q in range(npix):
                    x = cell_uv[p0 + q, 0]
                    y = cell_uv[p0 + q, 1]
                    if x < u0 or x > u1 or y < v0 or y > v1:
                        continue
                    if zf > bt[q] * rd[3, q]:
                        continue
                    if not pretest(lines, m, x, y):
                        continue
                    t, u, v = method_hit(code, ax, ay, az, bx, by, bz, cx_, cy_, cz_, pa, pb, pc,
                                         rf[q, 0], rf[q, 1], rf[q, 2], rf[q, 3], rf[q, 4], rf[q, 5], cull_back)
                    _keep_closest(q, f, t, u, v, bt, bf, bu, bv)
            _write_cell_rays(pix_list, p0, npix, bt, bf, bu, bv, rd[3], out_f, out_t, out_depth, out_bary)


def miss_outputs(n):
    """(face_id, t, depth, bary) for ``n`` pixels, every one a miss (-1, inf, 0, 0)."""
    return (np.full(n, -1, np.int32), np.full(n, np.inf), np.zeros(n, np.float32), np.zeros((n, 2), np.float32))


class _Clock:
    """Wall time of the phases of one cast, for its stats."""

    def __init__(self):
        self.t = time.perf_counter()
        self.laps = {}

    def lap(self, name):
        t = time.perf_counter()
        self.laps[name] = t - self.t
        self.t = t


def _candidates(verts, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, candidates):
    """The given candidates, or every face the frustum's outcodes do not cull."""
    if candidates is not None:
        return np.ascontiguousarray(candidates, dtype=np.int32)
    return cull_faces(verts, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect)


def cast_camera(verts, faces, face_ok, R, K, width, height, xy=None, valid=None, cull_back=False,
                method=DEFAULT_METHOD, precision="float64", default_kernels=True, origin=None, candidates=None,
                scattered=None, camera_R=None, outputs=None):
    """Closest hits of every pixel ray of one camera, by the tile path.

    Parameters
    ----------
    verts : (V, 3) float64
        Vertices, world axes: relative to the camera centre, or world coordinates with ``origin``.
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
    origin : (3,) float64, optional
        The camera centre when ``verts`` are world coordinates (each vertex is made relative to it in
        float64, on the fly); the zero vector by default.
    candidates : (M,) int32, optional
        The faces that can be in view (a culling pass's output); by default those ``frustum.cull_faces``
        leaves.
    scattered : ScatteredPixels, optional
        ``scattered_pixels(xy, valid, K)``, when the caller has it already; or a view of a camera whose rays
        are unit directions (``scattered_directions``), with ``R`` and ``K`` the view's and ``camera_R`` the
        camera's own rotation (its rays are made from it).
    outputs : tuple of 4 arrays, optional
        (face_id, t, depth, bary) to write the view's pixels into (holding the miss values elsewhere), for
        a camera cast as several views; new arrays by default.

    Returns
    -------
    face_id (N,) int32, t (N,) float64, depth_z (N,) float32, bary (N, 2) float32, stats dict
    """
    code = method_code(method)
    dtype = dtype_of(precision)
    default = default_kernels and code == method_code(DEFAULT_METHOD) and precision == "float64"
    n = width * height
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    face_ok = np.ascontiguousarray(face_ok, dtype=np.bool_)
    origin = np.zeros(3) if origin is None else np.ascontiguousarray(origin, dtype=np.float64)
    if outputs is not None:
        out_f, out_t, out_depth, out_bary = outputs
    elif xy is None and scattered is None:  # the pinhole kernel writes every pixel
        out_f, out_t = np.empty(n, np.int32), np.empty(n)
        out_depth, out_bary = np.empty(n, np.float32), np.empty((n, 2), np.float32)
    else:
        out_f, out_t, out_depth, out_bary = miss_outputs(n)
    R = np.ascontiguousarray(R, dtype=np.float64)
    fx, skew, cx, fy, cy = (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]))
    if not default:  # the method's own copies, rounded from the float64 relative geometry
        rel = verts - origin
        verts_m = np.ascontiguousarray(rel, dtype=dtype)
        verts_cam_m = np.ascontiguousarray(rel @ R.T, dtype=dtype)
    cell_items = np.zeros(0, np.int32)
    keep = np.zeros(0, np.bool_)
    cand = np.zeros(0, np.int32)
    clock = _Clock()
    if xy is None and scattered is None:
        rect = pinhole_rect(width, height)
        cand = _candidates(verts, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, candidates)
        clock.lap("cull")
        box, zmin, keep, lines = face_regions(verts, origin, faces, cand, face_ok, R, fx, skew, cx, fy, cy, rect,
                                              bool(cull_back), True)
        clock.lap("regions")
        nx = -(-width // TILE)
        ny = -(-height // TILE)
        # pixel centres sit at integers; tile k covers [k*TILE - 0.5, (k+1)*TILE - 0.5)
        start, cell_items = bin_faces(box, keep, lines, -0.5, -0.5, float(TILE), nx, ny)
        clock.lap("bin")
        if default:
            threads.run(cast_pinhole_tiles, verts, origin, faces, cand, box, zmin, lines, start, cell_items, nx, ny,
                        width, height, fx, skew, cx, fy, cy, R, cull_back, out_f, out_t, out_depth, out_bary)
        else:
            threads.run(cast_pinhole_tiles_method, verts_m, verts_cam_m, faces, cand, box, zmin, lines, start,
                        cell_items, nx, ny, width, height, fx, skew, cx, fy, cy, R, cull_back, code,
                        out_f, out_t, out_depth, out_bary)
        clock.lap("loop")
        path = "tiles/pinhole"
    else:
        sp = scattered if scattered is not None else scattered_pixels(xy, valid, K)
        if sp.cell_dcam is not None and not default:
            raise ValueError(f"{method!r} in {precision} runs on pinhole and OpenCV cameras only; cameras of "
                             "other models take the engine's own kernel")
        if sp.n_good:
            rect = sp.rect
            cand = _candidates(verts, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, candidates)
            clock.lap("cull")
            # pixel_grid passed, not omitted: one compiled signature for both calls
            box, zmin, keep, lines = face_regions(verts, origin, faces, cand, face_ok, R, fx, skew, cx, fy, cy,
                                                  rect, bool(cull_back), False)
            clock.lap("regions")
            start, cell_items = bin_faces(box, keep, lines, sp.x0, sp.y0, sp.cell, sp.nx, sp.ny)
            pstart, plist = sp.pix_start, sp.pix_list
            clock.lap("bin")
            # cells CELLS_PER_CHUNK consecutive ones at a time, the chunks claimed one at a time
            if default:
                threads.run(cast_scattered_cells, verts, origin, faces, cand, box, zmin, lines, start, cell_items,
                            pstart, plist, sp.x0, sp.y0, sp.cell, sp.nx, sp.cell_sub, sp.sub_base, sp.sub_start,
                            sp.cell_uv, *ray_sources(sp), R if camera_R is None else camera_R, cull_back,
                            out_f, out_t, out_depth, out_bary)
            else:
                threads.run(cast_scattered_cells_method, verts_m, verts_cam_m, faces, cand, box, zmin, lines,
                            start, cell_items, pstart, plist, sp.cell_uv, sp.cell_xy, R, cull_back, code,
                            out_f, out_t, out_depth, out_bary)
            clock.lap("loop")
        path = "tiles/distorted" if sp.cell_dcam is None else "tiles/directions"
    stats = {"path": path, "method": method, "precision": precision, "faces_in_view": int(keep.sum()),
             "faces_after_cull": int(len(cand)), "candidate_pairs": int(len(cell_items)), "phase_times": clock.laps}
    return out_f, out_t, out_depth, out_bary, stats
