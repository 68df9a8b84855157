"""One centre of projection through the BVH: a camera's pixel rays traced one by one, in tile order.

The per-camera path for views where binning faces to tiles would cost more than tracing rays: many
faces per pixel (a dense mesh seen whole). The rays are made on the fly exactly as the tile loops and
``Camera.pixel_rays`` make them (``calib.rays``), cell after cell, so that neighbouring rays visit the
same records and leaves; each is traced by ``bvh.trace_ray`` with the engine's kernel at the leaves, so a
pixel gets the same bits here as on the tile path and through ``Scene.cast_rays``.

A cell whose frustum (the pyramid through the centre and the cell's pixel rectangle) misses every box
of the BVH's root record holds no ray that can hit anything: its pixels are written as misses without
tracing (``_cell_misses_scene``). The test is conservative: a box counts as outside only beyond the
rounding of the plane values (``PLANE_ERR``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from calib.rays import normalized_to_ray, pixel_to_normalized

from . import threads
from .bvh import WIDTH, trace_ray, trace_scratch
from .tiles import TILE, _write, _write_miss, cell_ray, ray_sources

#: A box lies outside a cell's plane when its nearest corner is beyond this share of the plane's scale
#: (the plane's coefficients times the size of the coordinates): far above the rounding of one value.
PLANE_ERR = 1e-12
#: Pixels beyond each side of a cell's pixel rectangle that its frustum still holds.
CELL_PAD_PX = 0.5


def root_boxes(bvh):
    """(8, 6) float64: the boxes of the root record's children (lo xyz, hi xyz), world frame, empty lanes
    as (+inf, -inf). Their union holds every face of the BVH."""
    rec = bvh.records[0].astype(np.float64)
    lo = np.stack([rec[0:WIDTH], rec[WIDTH:2 * WIDTH], rec[2 * WIDTH:3 * WIDTH]], axis=1) + bvh.centre
    hi = np.stack([rec[3 * WIDTH:4 * WIDTH], rec[4 * WIDTH:5 * WIDTH], rec[5 * WIDTH:6 * WIDTH]], axis=1) + bvh.centre
    return np.ascontiguousarray(np.concatenate([lo, hi], axis=1))


@njit(cache=True, inline="always")
def _box_outside(boxes, b, nx, ny, nz, ox, oy, oz):
    """Is box ``b`` wholly on the negative side of the plane through (ox, oy, oz) with normal n?"""
    px = boxes[b, 3] if nx >= 0.0 else boxes[b, 0]
    py = boxes[b, 4] if ny >= 0.0 else boxes[b, 1]
    pz = boxes[b, 5] if nz >= 0.0 else boxes[b, 2]
    dx, dy, dz = px - ox, py - oy, pz - oz
    e = nx * dx + ny * dy + nz * dz
    scale = abs(nx * dx) + abs(ny * dy) + abs(nz * dz) + (abs(nx) + abs(ny) + abs(nz)) * (
        abs(px) + abs(py) + abs(pz) + abs(ox) + abs(oy) + abs(oz))
    return e < -PLANE_ERR * scale


@njit(cache=True)
def _cell_misses_scene(boxes, origin, R, fx, skew, cx, fy, cy, x0, x1, y0, y1):
    """True when the frustum through the centre and the pixel rectangle [x0, x1] x [y0, y1] misses every
    box of ``boxes``: no ray through the rectangle meets the scene."""
    # the four side planes, camera frame, inside >= 0 (as frustum.frustum_planes), then world frame
    planes = ((fx, skew, cx - x0), (-fx, -skew, x1 - cx), (0.0, fy, cy - y0), (0.0, -fy, y1 - cy))
    ox, oy, oz = origin[0], origin[1], origin[2]
    for b in range(boxes.shape[0]):
        if not (boxes[b, 0] <= boxes[b, 3]):
            continue  # empty lane
        out = False
        for k in range(4):
            a, bb, c = planes[k]
            nx = R[0, 0] * a + R[1, 0] * bb + R[2, 0] * c
            ny = R[0, 1] * a + R[1, 1] * bb + R[2, 1] * c
            nz = R[0, 2] * a + R[1, 2] * bb + R[2, 2] * c
            if _box_outside(boxes, b, nx, ny, nz, ox, oy, oz):
                out = True
                break
        if not out:
            return False
    return True


# Loop kernels, not ``prange`` loops: their speed from numba's cache (the ``threads`` module doc).
@threads.loop_kernel
def _cast_pinhole(counter, recf, tri, face, centre, half_diag, stack_size, boxes, origin, R, fx, skew, cx, fy, cy,
                  width, height, cull_back, out_f, out_t, out_depth, out_bary):
    """The rows of tiles of a pinhole view, one at a time from ``counter``: their costs differ widely."""
    nx = (width + TILE - 1) // TILE
    ny = (height + TILE - 1) // TILE
    ox, oy, oz = origin[0], origin[1], origin[2]
    stack, tuv = trace_scratch(stack_size)
    while True:
        row = threads.claim(counter)
        if row >= ny:
            return
        ty = row * TILE
        th = min(TILE, height - ty)
        for col in range(nx):
            tx = col * TILE
            tw = min(TILE, width - tx)
            if _cell_misses_scene(boxes, origin, R, fx, skew, cx, fy, cy, tx - CELL_PAD_PX,
                                  tx + tw - 1 + CELL_PAD_PX, ty - CELL_PAD_PX, ty + th - 1 + CELL_PAD_PX):
                for j in range(th):
                    for i in range(tw):
                        _write_miss((ty + j) * width + tx + i, out_f, out_t, out_depth, out_bary)
                continue
            for j in range(th):
                for i in range(tw):
                    p = (ty + j) * width + tx + i
                    x, y = pixel_to_normalized(float(tx + i), float(ty + j), fx, skew, cx, fy, cy)
                    _, _, cz, wx, wy, wz = normalized_to_ray(x, y, R)
                    f, t, u, v = trace_ray(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz,
                                           wx, wy, wz, cull_back)
                    if f >= 0:
                        _write(p, f, t, u, v, cz, out_f, out_t, out_depth, out_bary)
                    else:
                        _write_miss(p, out_f, out_t, out_depth, out_bary)


@threads.loop_kernel
def _cast_scattered(counter, recf, tri, face, centre, half_diag, stack_size, boxes, origin, R, fx, skew, cx, fy,
                    cy, cell_rects, pix_start, pix_list, cell_xy, cell_dcam, cell_zview, cell_dfac, from_dirs,
                    camera_R, cull_back, out_f, out_t, out_depth, out_bary):
    """The cells of a scattered view, one at a time from ``counter``."""
    n_cells = pix_start.shape[0] - 1
    ox, oy, oz = origin[0], origin[1], origin[2]
    stack, tuv = trace_scratch(stack_size)
    while True:
        c = threads.claim(counter)
        if c >= n_cells:
            return
        p0 = pix_start[c]
        p1 = pix_start[c + 1]
        if p0 == p1:
            continue
        if _cell_misses_scene(boxes, origin, R, fx, skew, cx, fy, cy, cell_rects[c, 0], cell_rects[c, 1],
                              cell_rects[c, 2], cell_rects[c, 3]):
            continue  # misses were written up front
        for q in range(p0, p1):
            wx, wy, wz, _, df = cell_ray(q, cell_xy, cell_dcam, cell_zview, cell_dfac, camera_R, from_dirs)
            f, t, u, v = trace_ray(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz, wx, wy, wz, cull_back)
            if f >= 0:
                _write(pix_list[q], f, t, u, v, df, out_f, out_t, out_depth, out_bary)


def cast_pinhole(bvh, origin, R, fx, skew, cx, fy, cy, width, height, cull_back, out_f, out_t, out_depth, out_bary):
    """Every pixel of a pinhole view through ``bvh``: writes the closest hit or the miss values into the
    flat ``out_*`` arrays (row-major)."""
    threads.run(_cast_pinhole, bvh.records, bvh.leaf_tri, bvh.leaf_face, bvh.centre, bvh.half_diag, bvh.stack_size,
                root_boxes(bvh), np.ascontiguousarray(origin, dtype=np.float64), R, fx, skew, cx, fy, cy,
                width, height, bool(cull_back), out_f, out_t, out_depth, out_bary)


def cast_scattered(bvh, origin, R, fx, skew, cx, fy, cy, sp, camera_R, cull_back, out_f, out_t, out_depth,
                   out_bary):
    """The valid pixels of a scattered view ``sp`` (``views.ScatteredPixels``) through ``bvh``, cell after
    cell: ``R`` and ``fx .. cy`` are the view's (its cells' frusta), ``camera_R`` the camera's (its rays,
    ``tiles.cell_ray``). Writes their hits into ``out_*``, which must hold the miss values already."""
    sources = ray_sources(sp)
    rects = sp.cell_rects()
    threads.run(_cast_scattered, bvh.records, bvh.leaf_tri, bvh.leaf_face, bvh.centre, bvh.half_diag,
                bvh.stack_size, root_boxes(bvh), np.ascontiguousarray(origin, dtype=np.float64), R, fx, skew, cx,
                fy, cy, rects, sp.pix_start, sp.pix_list, *sources, np.ascontiguousarray(camera_R, dtype=np.float64),
                bool(cull_back), out_f, out_t, out_depth, out_bary)
