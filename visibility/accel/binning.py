"""Binning for one planar view: faces into cells of the ``u, v`` plane, pixels into the same cells.

Cells form a regular grid: cell (i, j) covers ``[x0 + i cell, x0 + (i + 1) cell) x [y0 + j cell, ...)``. For
a pinhole view the cells are the image's TILE x TILE pixel tiles (``x0 = y0 = -0.5``, ``cell = TILE``); for
a distorted view they are cells of the undistorted plane holding ~TILE^2 pixels each on average.

A face is listed in every cell its box touches, except those its outline misses: a cell wholly outside one
of its edge lines (``frustum.rect_outside``, the tile/edge test of binning rasterizers) holds no ray that
can hit it. Both passes (count, fill) run in parallel over contiguous parts of the faces, each part
writing its own slice of every cell's list, so a cell lists its faces in candidate order whatever the
number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange

from .frustum import rect_outside

#: Parts of the faces binned in parallel, per thread (more: better balance, larger count arrays).
PARTS_PER_THREAD = 4
#: A cell's rectangle is grown by this share of the cell size in the tile/edge test (the cell index of a
#: point is a rounded division).
CELL_SLACK_REL = 1e-9


@njit(cache=True, inline="always")
def _clamp_cell(x, origin, size, n):
    c = np.floor((x - origin) / size)
    if c < 0:
        return 0
    if c > n - 1:
        return n - 1
    return int(c)


@njit(cache=True, inline="always")
def _cell_range(box, m, x0, y0, cell, nx, ny):
    """Cells (i0, i1, j0, j1) the box of candidate ``m`` touches; i0 > i1 when it misses the grid."""
    if box[m, 1] < x0 or box[m, 0] > x0 + nx * cell or box[m, 3] < y0 or box[m, 2] > y0 + ny * cell:
        return 1, 0, 1, 0
    return (_clamp_cell(box[m, 0], x0, cell, nx), _clamp_cell(box[m, 1], x0, cell, nx),
            _clamp_cell(box[m, 2], y0, cell, ny), _clamp_cell(box[m, 3], y0, cell, ny))


@njit(cache=True, inline="always")
def _cell_passes(lines, m, i, j, i0, i1, j0, j1, x0, y0, cell):
    """Does cell (i, j) keep candidate ``m``? Always for a box of at most 2 x 2 cells (the test would
    rarely reject one of them, and costs about what a kept one does later); else the tile/edge test."""
    if i1 - i0 <= 1 and j1 - j0 <= 1:
        return True
    s = CELL_SLACK_REL * cell
    return not rect_outside(lines, m, x0 + i * cell - s, x0 + (i + 1) * cell + s,
                            y0 + j * cell - s, y0 + (j + 1) * cell + s)


@njit(cache=True, parallel=True)
def _bin(box, keep, lines, x0, y0, cell, nx, ny, n_parts):
    M = box.shape[0]
    n_cells = nx * ny
    counts = np.zeros((n_parts, n_cells), np.int64)
    per = (M + n_parts - 1) // n_parts
    for part in prange(n_parts):
        for m in range(part * per, min(M, (part + 1) * per)):
            if not keep[m]:
                continue
            i0, i1, j0, j1 = _cell_range(box, m, x0, y0, cell, nx, ny)
            for j in range(j0, j1 + 1):
                for i in range(i0, i1 + 1):
                    if _cell_passes(lines, m, i, j, i0, i1, j0, j1, x0, y0, cell):
                        counts[part, j * nx + i] += 1
    # cell c's list: part 0's faces, then part 1's, ...
    start = np.zeros(n_cells + 1, np.int64)
    offset = np.empty((n_parts, n_cells), np.int64)
    total = 0
    for c in range(n_cells):
        start[c] = total
        for part in range(n_parts):
            offset[part, c] = total
            total += counts[part, c]
    start[n_cells] = total
    items = np.empty(total, np.int32)
    for part in prange(n_parts):
        for m in range(part * per, min(M, (part + 1) * per)):
            if not keep[m]:
                continue
            i0, i1, j0, j1 = _cell_range(box, m, x0, y0, cell, nx, ny)
            for j in range(j0, j1 + 1):
                for i in range(i0, i1 + 1):
                    if _cell_passes(lines, m, i, j, i0, i1, j0, j1, x0, y0, cell):
                        c = j * nx + i
                        items[offset[part, c]] = m
                        offset[part, c] += 1
    return start, items


def bin_faces(box, keep, lines, x0, y0, cell, nx, ny):
    """CSR lists of candidates per cell of an ``nx`` x ``ny`` grid with origin (x0, y0) and square ``cell``.

    Parameters
    ----------
    box : (M, 4) float64
        Per candidate (umin, umax, vmin, vmax) (``frustum.face_regions``).
    keep : (M,) bool
    lines : (M, 12) float64
        Edge lines for the tile/edge test.

    Returns
    -------
    cell_start : (nx*ny + 1,) int64
    cell_items : (P,) int32
        Candidate indices, cell after cell.
    """
    n_parts = max(1, PARTS_PER_THREAD * get_num_threads())
    return _bin(box, keep, lines, float(x0), float(y0), float(cell), int(nx), int(ny), n_parts)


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


#: A node of a cell's pixel tree with more pixels than this is split in four (at the centre of its pixels'
#: box); at most ``PIXEL_TREE_DEPTH`` levels (pixels that coincide cannot be split).
PIXEL_LEAF = 16
PIXEL_TREE_DEPTH = 16


@njit(cache=True)
def _room_for(need, cap, node_box, node_range, node_child, node_depth):
    """The quadtree's node arrays with room for ``need`` nodes (capacity doubled when short)."""
    if need <= cap:
        return cap, node_box, node_range, node_child, node_depth
    cap *= 2
    return (cap, _grown_rows(node_box, cap), _grown_rows(node_range, cap), _grown(node_child, cap, -1),
            _grown(node_depth, cap, 0))


@njit(cache=True)
def pixel_trees(pix_uv, pix_start, pix_list):
    """Each cell's pixels as a quadtree, for views whose pixels are spread unevenly over the plane (a
    fisheye's rim, an equirectangular image's poles, where thousands of pixels crowd into one cell): a face
    then visits only the nodes its box meets.

    Returns
    -------
    order : (G,) int64
        ``pix_list`` reordered so that every node's pixels are contiguous.
    node_box : (M, 4) float64
        Each node's box of its pixels (umin, umax, vmin, vmax); empty nodes (+inf, -inf, ...).
    node_range : (M, 2) int64
        Its pixels, ``order[node_range[k, 0]:node_range[k, 1]]``.
    node_child : (M,) int64
        Its first child (the four are contiguous), -1 for a leaf.
    cell_root : (n_cells,) int64
        The root node of each cell.
    """
    n_cells = pix_start.shape[0] - 1
    G = pix_list.shape[0]
    order = pix_list.copy()
    scratch = np.empty(G, np.int64)
    cap = max(16, 2 * n_cells + G // 4)
    node_box = np.empty((cap, 4))
    node_range = np.empty((cap, 2), np.int64)
    node_child = np.full(cap, -1, np.int64)
    node_depth = np.zeros(cap, np.int64)
    cell_root = np.empty(n_cells, np.int64)
    n = 0
    work = np.empty(64 * PIXEL_TREE_DEPTH, np.int64)
    for c in range(n_cells):
        cap, node_box, node_range, node_child, node_depth = _room_for(n + 1, cap, node_box, node_range, node_child,
                                                                      node_depth)
        cell_root[c] = n
        node_range[n, 0] = pix_start[c]
        node_range[n, 1] = pix_start[c + 1]
        node_depth[n] = 0
        n += 1
        sp = 0
        work[sp] = n - 1
        sp += 1
        while sp > 0:
            sp -= 1
            k = work[sp]
            a, b = node_range[k, 0], node_range[k, 1]
            u0 = np.inf
            u1 = -np.inf
            v0 = np.inf
            v1 = -np.inf
            for q in range(a, b):
                p = order[q]
                u0 = min(u0, pix_uv[p, 0])
                u1 = max(u1, pix_uv[p, 0])
                v0 = min(v0, pix_uv[p, 1])
                v1 = max(v1, pix_uv[p, 1])
            node_box[k, 0], node_box[k, 1], node_box[k, 2], node_box[k, 3] = u0, u1, v0, v1
            if b - a <= PIXEL_LEAF or node_depth[k] >= PIXEL_TREE_DEPTH or (u0 == u1 and v0 == v1):
                continue
            cap, node_box, node_range, node_child, node_depth = _room_for(n + 4, cap, node_box, node_range,
                                                                          node_child, node_depth)
            um = 0.5 * (u0 + u1)
            vm = 0.5 * (v0 + v1)
            counts = np.zeros(4, np.int64)
            for q in range(a, b):
                p = order[q]
                counts[(1 if pix_uv[p, 0] >= um else 0) + (2 if pix_uv[p, 1] >= vm else 0)] += 1
            starts = np.empty(5, np.int64)
            starts[0] = a
            for j in range(4):
                starts[j + 1] = starts[j] + counts[j]
            fill = starts[:4].copy()
            for q in range(a, b):
                p = order[q]
                j = (1 if pix_uv[p, 0] >= um else 0) + (2 if pix_uv[p, 1] >= vm else 0)
                scratch[fill[j]] = p
                fill[j] += 1
            for q in range(a, b):
                order[q] = scratch[q]
            node_child[k] = n
            for j in range(4):
                node_range[n + j, 0] = starts[j]
                node_range[n + j, 1] = starts[j + 1]
                node_depth[n + j] = node_depth[k] + 1
                node_child[n + j] = -1
                if sp >= work.shape[0]:
                    work = np.concatenate((work, np.empty_like(work)))
                work[sp] = n + j
                sp += 1
            n += 4
    return order, node_box[:n].copy(), node_range[:n].copy(), node_child[:n].copy(), cell_root


@njit(cache=True)
def _grown_rows(a, cap):
    """``a`` (R, C) with room for ``cap`` rows."""
    out = np.empty((cap, a.shape[1]), a.dtype)
    out[:a.shape[0]] = a
    return out


@njit(cache=True)
def _grown(a, cap, fill):
    """``a`` (R,) with room for ``cap`` entries, the new ones ``fill``."""
    out = np.full(cap, fill, a.dtype)
    out[:a.shape[0]] = a
    return out
