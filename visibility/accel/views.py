"""A view's pixels, as the tile loops take them: the rectangle of a pinhole view, or the cells and pixel
trees of a scattered one (a distorted camera's pixels on its undistorted plane; a wide camera's on one
of its planar views).

Numeric assumption: ``RECT_PAD_PX``, the view's rectangle reaches this far beyond the outermost pixel rays,
so that every box padding fits inside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .binning import sort_pixels_into_cells

RECT_PAD_PX = 0.5
#: Pixels per cell of a scattered view, on average over its undistorted extent. A face reads only the
#: pixels of the ~2-pixel sub-cells its box meets (``binning.SUB_PIXELS``), whatever the cell's size, so
#: larger cells mostly mean fewer (face, cell) items: 256 against 64, one process alternating, the same
#: bits: the panorama 108.3 -> 96.2 and 90.7 -> 75.9 ms, the fisheye 36.6 -> 34.5, 34.7 -> 32.7 and
#: 37.4 -> 34.2, the OpenCV-lens room 43.7 -> 40.9, 28.8 -> 28.1 and 55.2 -> 50.9, the fox-lens views within
#: -8 .. +0 % (medians of 20 on the room); 512 was no faster than 256; 16 and 8 were slower than 64.
SCATTERED_CELL_PIXELS = 256


def pinhole_rect(width, height) -> np.ndarray:
    """The rectangle of a pinhole view: its pixel centres, grown by ``RECT_PAD_PX``."""
    return np.array([-RECT_PAD_PX, width - 1 + RECT_PAD_PX, -RECT_PAD_PX, height - 1 + RECT_PAD_PX])


@dataclass
class ScatteredPixels:
    """The pixels of a distorted view on its undistorted plane, and the grid of cells they are binned to.

    Attributes
    ----------
    xy : (N, 2) float64
        Undistorted normalised coordinates of each pixel's ray.
    pix_uv : (N, 2) float64
        The same in undistorted pixels (K applied).
    good : (N,) bool
        Pixels whose ray exists.
    rect : (4,) float64
        The view's rectangle: the extent of ``pix_uv`` over good pixels, grown by ``RECT_PAD_PX``.
    x0, y0, cell : float
        Origin and size of the square cells, sized for ~SCATTERED_CELL_PIXELS pixels each on average.
    nx, ny : int
    pix_start : (nx*ny + 1,) int64
    pix_list : (G,) int64
        The good pixels of each cell, sub-cell after sub-cell (CSR, ``binning.sort_pixels_into_cells``).
    cell_sub, sub_base, sub_start :
        Each cell's sub-cells per side, its first sub-cell, and each sub-cell's first position in
        ``pix_list`` (``binning.sort_pixels_into_cells``).
    cell_uv, cell_xy : (G, 2) float64
        ``pix_uv`` and ``xy`` of those pixels, in the same (cell, sub-cell) order.
    cell_dcam : (G, 3) float64 or None
        For a view of a camera whose rays are unit directions (``scattered_directions``): each pixel's
        camera-frame direction, in cell order; its rays are made from it rather than from ``cell_xy``.
    cell_zview, cell_dfac : (G,) float64 or None
        With ``cell_dcam``: the direction's z in the view's frame, and the factor that turns t into the
        depth written (its camera-frame z for z-depth, 1 for the ray distance).
    K : (3, 3) float64
        The view's intrinsics (``pix_uv`` = K applied to ``xy``).

    It depends on the intrinsics only, so a scene keeps it for the views that share them.
    """

    xy: np.ndarray
    pix_uv: np.ndarray
    good: np.ndarray
    rect: np.ndarray
    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    pix_start: np.ndarray
    pix_list: np.ndarray
    cell_sub: np.ndarray
    sub_base: np.ndarray
    sub_start: np.ndarray
    cell_uv: np.ndarray
    cell_xy: np.ndarray
    cell_dcam: np.ndarray | None = None
    cell_zview: np.ndarray | None = None
    cell_dfac: np.ndarray | None = None
    K: np.ndarray | None = None

    @cached_property
    def n_good(self) -> int:
        """How many pixels have a ray (kept: a 2-megapixel panorama's count costs a millisecond a view)."""
        return int(self.good.sum())

    def cell_rects(self) -> np.ndarray:
        """(nx*ny, 4) float64: each cell's (u0, u1, v0, v1), row-major."""
        i, j = np.meshgrid(np.arange(self.nx), np.arange(self.ny))
        i, j = i.ravel().astype(np.float64), j.ravel().astype(np.float64)
        return np.ascontiguousarray(np.stack([self.x0 + i * self.cell, self.x0 + (i + 1) * self.cell,
                                              self.y0 + j * self.cell, self.y0 + (j + 1) * self.cell], axis=1))


def scattered_pixels(xy, valid, K) -> ScatteredPixels:
    """A distorted view's pixels on its undistorted plane (``xy`` (N, 2) normalised, ``valid`` (N,) or
    None), with their rectangle and cell grid."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    fx, skew, cx, fy, cy = (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]))
    pix_uv = np.empty_like(xy)
    pix_uv[:, 0] = fx * xy[:, 0] + skew * xy[:, 1] + cx
    pix_uv[:, 1] = fy * xy[:, 1] + cy
    good = np.ones(len(xy), bool) if valid is None else np.asarray(valid, bool).copy()
    good &= np.all(np.isfinite(pix_uv), axis=1)
    if not good.any():
        return ScatteredPixels(xy, pix_uv, good, np.zeros(4), 0.0, 0.0, 1.0, 1, 1, np.zeros(2, np.int64),
                               np.zeros(0, np.int64), np.ones(1, np.int64), np.zeros(1, np.int64), np.zeros(2, np.int64),
                               np.zeros((0, 2)), np.zeros((0, 2)), K=np.asarray(K, dtype=np.float64))
    lo = pix_uv[good].min(axis=0)
    hi = pix_uv[good].max(axis=0)
    rect = np.array([lo[0] - RECT_PAD_PX, hi[0] + RECT_PAD_PX, lo[1] - RECT_PAD_PX, hi[1] + RECT_PAD_PX])
    area = max((hi[0] - lo[0]) * (hi[1] - lo[1]), 1e-12)
    cell = float(np.sqrt(area * SCATTERED_CELL_PIXELS / good.sum()))
    cell = max(cell, 1e-9 * max(np.abs(lo).max(), np.abs(hi).max(), 1.0))
    nx = int(np.floor((hi[0] - lo[0]) / cell)) + 1
    ny = int(np.floor((hi[1] - lo[1]) / cell)) + 1
    x0, y0 = float(lo[0]), float(lo[1])
    pix_start, pix_list, cell_sub, sub_base, sub_start = sort_pixels_into_cells(pix_uv, good, x0, y0, cell, nx, ny)
    return ScatteredPixels(xy, pix_uv, good, rect, x0, y0, cell, nx, ny, pix_start, pix_list, cell_sub, sub_base,
                           sub_start, np.ascontiguousarray(pix_uv[pix_list]),
                           np.ascontiguousarray(xy[pix_list]), K=np.asarray(K, dtype=np.float64))


def scattered_directions(dirs_cam, valid, R_face, focal, distance=False) -> ScatteredPixels:
    """The pixels of a camera whose rays are unit directions, on one planar view: the plane z = 1 of the
    frame ``R_face`` (camera to view), in units of ``focal`` pixels per unit (a view pixel about the size of
    a camera pixel). Only the valid pixels whose direction has view z > 0 belong to it.

    Parameters
    ----------
    dirs_cam : (N, 3) float64
        Unit directions, camera frame (``Camera.rays_cam``).
    valid : (N,) bool
    R_face : (3, 3) float64
        Camera-to-view rotation.
    focal : float
    distance : bool
        The depth written is the ray distance (True) or the camera-frame z (False).
    """
    dirs_cam = np.ascontiguousarray(dirs_cam, dtype=np.float64)
    d_view = dirs_cam @ np.asarray(R_face, dtype=np.float64).T
    good = np.asarray(valid, bool) & (d_view[:, 2] > 0.0)
    z = np.where(good, d_view[:, 2], 1.0)
    xy = np.where(good[:, None], d_view[:, :2] / z[:, None], 0.0)
    sp = scattered_pixels(xy, good, np.array([[focal, 0.0, 0.0], [0.0, focal, 0.0], [0.0, 0.0, 1.0]]))
    order = sp.pix_list
    sp.cell_dcam = np.ascontiguousarray(dirs_cam[order])
    sp.cell_zview = np.ascontiguousarray(d_view[order, 2])
    sp.cell_dfac = np.ones(len(order)) if distance else np.ascontiguousarray(dirs_cam[order, 2])
    return sp
