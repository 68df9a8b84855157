"""Binning for one planar view: faces into cells of the ``u, v`` plane, pixels into the same cells.

Cells form a regular grid: cell (i, j) covers ``[x0 + i cell, x0 + (i + 1) cell) x [y0 + j cell, ...)``. For
a pinhole view the cells are the image's TILE x TILE pixel tiles (``x0 = y0 = -0.5``, ``cell = TILE``); for
a distorted view they are cells of the undistorted plane holding ~``views.SCATTERED_CELL_PIXELS`` pixels
each on average.

A face is listed in every cell its box touches, except those its outline misses: a cell wholly outside one
of its edge lines (``frustum.rect_outside``, the tile/edge test of binning rasterizers) holds no ray that
can hit it. Both passes (count, fill) run in parallel over contiguous parts of the faces, each part
writing its own slice of every cell's list, so a cell lists its faces in candidate order whatever the
number of threads.

A scattered view's pixels are sorted into the same cells, and inside each cell into a grid of sub-cells
(``sort_pixels_into_cells``), so that a face reads only the pixels of the sub-cells its box meets.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import threads
from .frustum import part_offsets, rect_outside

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


@threads.loop_kernel
def _bin_parts(counter, n_parts, box, keep, lines, x0, y0, cell, nx, ny, at, items):
    """The kept faces, part after part (contiguous candidates), in each cell they reach: counted into
    ``at[part, c]`` when ``items`` is empty (the counting pass), else written at ``items[at[part, c]]`` on."""
    write = items.shape[0] > 0
    while True:
        part, lo, hi = threads.claim_range(counter, box.shape[0], n_parts)
        if part < 0:
            return
        for m in range(lo, hi):
            if not keep[m]:
                continue
            i0, i1, j0, j1 = _cell_range(box, m, x0, y0, cell, nx, ny)
            for j in range(j0, j1 + 1):
                for i in range(i0, i1 + 1):
                    if _cell_passes(lines, m, i, j, i0, i1, j0, j1, x0, y0, cell):
                        c = j * nx + i
                        if write:
                            items[at[part, c]] = m
                        at[part, c] += 1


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
    n_parts = PARTS_PER_THREAD * threads.n_threads()
    args = (box, keep, lines, float(x0), float(y0), float(cell), int(nx), int(ny))
    counts = np.zeros((n_parts, int(nx) * int(ny)), np.int64)
    threads.run(_bin_parts, n_parts, *args, counts, np.empty(0, np.int32))
    start, offset = part_offsets(counts)  # a cell lists part 0's faces, then part 1's, ...
    items = np.empty(start[-1], np.int32)
    threads.run(_bin_parts, n_parts, *args, offset, items)
    return start, items


#: A scattered view's cell is split into S x S sub-cells, S the smallest power of two (at most
#: ``SUB_MAX``) that leaves at most ``SUB_PIXELS`` pixels per sub-cell on average: a face then reads
#: only the rows of sub-cells its box meets. A cell of ~256 pixels gets 16 x 16; a fisheye's rim or an
#: equirectangular image's poles, which crowd thousands of pixels into one cell, get more. (2 against 4
#: and 8 pixels: the fisheye inside nefertiti's loop 31-35 ms against 33-36 and 38-39 ms, and 36-44 ms
#: with the quadtrees of 16-pixel leaves this replaced.)
SUB_PIXELS = 2
SUB_MAX = 64


@njit(cache=True, inline="always")
def sub_index(x, origin, sub, first, s):
    """The sub-cell column (or row) of ``x`` in a cell whose first sub-cell column is ``first`` (of the
    view's grid of sub-cells of size ``sub``), clamped to the cell's ``s`` columns. Monotone in ``x``, so a
    box's range of sub-cells, taken by the same function, holds every pixel inside the box. ``sub`` is
    ``cell / s`` with ``s`` a power of two, so that ``(x - origin) / sub`` is exactly ``s`` times the cell
    coordinate and a pixel's sub-cell lies in its cell."""
    k = np.floor((x - origin) / sub) - first
    if k < 0.0:
        return 0
    if k > s - 1:
        return s - 1
    return int(k)


@njit(cache=True)
def sort_pixels_into_cells(pix_uv, valid, x0, y0, cell, nx, ny):
    """The valid pixels per cell by their undistorted coordinates ``pix_uv`` (N, 2), and per sub-cell.

    Returns
    -------
    pix_start : (nx*ny + 1,) int64
    pix_list : (G,) int64
        The pixels of cell c are ``pix_list[pix_start[c]:pix_start[c + 1]]``, sub-cell after sub-cell
        (row-major in the cell), so that a row of sub-cells is one contiguous run.
    cell_sub : (nx*ny,) int64
        S, the cell's sub-cells per side (``SUB_PIXELS``).
    sub_base : (nx*ny,) int64
        The index of the cell's first sub-cell; its sub-cell (si, sj) is ``sub_base[c] + sj * S + si``.
    sub_start : (T + 1,) int64
        Each sub-cell's first position in ``pix_list`` (CSR over every cell's sub-cells).
    """
    N = pix_uv.shape[0]
    n_cells = nx * ny
    cell_of = np.full(N, -1, np.int64)
    counts = np.zeros(n_cells, np.int64)
    for p in range(N):
        if not valid[p]:
            continue
        i = _clamp_cell(pix_uv[p, 0], x0, cell, nx)
        j = _clamp_cell(pix_uv[p, 1], y0, cell, ny)
        c = j * nx + i
        cell_of[p] = c
        counts[c] += 1
    cell_sub = np.ones(n_cells, np.int64)
    sub_base = np.empty(n_cells, np.int64)
    total = 0
    for c in range(n_cells):
        s = 1
        while counts[c] > SUB_PIXELS * s * s and s < SUB_MAX:
            s *= 2
        cell_sub[c] = s
        sub_base[c] = total
        total += s * s
    key = np.full(N, -1, np.int64)
    sub_count = np.zeros(total + 1, np.int64)
    for p in range(N):
        c = cell_of[p]
        if c < 0:
            continue
        s = cell_sub[c]
        sub = cell / s
        si = sub_index(pix_uv[p, 0], x0, sub, (c % nx) * s, s)
        sj = sub_index(pix_uv[p, 1], y0, sub, (c // nx) * s, s)
        k = sub_base[c] + sj * s + si
        key[p] = k
        sub_count[k + 1] += 1
    sub_start = np.cumsum(sub_count)
    fill = sub_start[:-1].copy()
    pix_list = np.empty(sub_start[-1], np.int64)
    for p in range(N):
        k = key[p]
        if k >= 0:
            pix_list[fill[k]] = p
            fill[k] += 1
    pix_start = np.empty(n_cells + 1, np.int64)
    for c in range(n_cells):
        pix_start[c] = sub_start[sub_base[c]]
    pix_start[n_cells] = sub_start[total]
    return pix_start, pix_list, cell_sub, sub_base, sub_start
