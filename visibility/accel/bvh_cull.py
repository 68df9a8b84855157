"""Frustum culling on the BVH: the faces a view's frustum may hold, found by the hierarchy.

A view's frustum (the pyramid through the centre and the rectangle of its ``u, v`` plane, see ``frustum``)
is tested against the boxes of the BVH's records, from the root down: a box wholly outside one of its
planes holds no face of the view, a box wholly inside all of them holds only faces of the view and is not
tested further. So the work follows what is in view: a close-up of a large mesh visits the records around
its part of the mesh, not every face. ``count_in_view`` stops at boxes wholly inside (each record keeps
its children's face counts, ``subtree_counts``), for the path rule; ``faces_in_view`` lists the faces, in
the BVH's order (neighbours in space are neighbours in the list), for the tile path.

Conservative: a box is outside a plane only beyond ``frustum.PLANE_ERR`` of the plane's scale (far above the
rounding of one plane value), and the records' boxes hold their faces' vertices (rounded outward), so no
face the kernel could hit at a pixel of the view is left out. Faces the BVH leaves out (degenerate ones,
or with non-finite vertices) are never hit on any path.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .bvh import CHILD, COUNT_BITS, COUNT_MASK, WIDTH
from .frustum import BOX_CROSS, BOX_IN, BOX_OUT, box_class, world_planes

#: Box classes (``frustum.box_class``; a box lies outside or inside a plane only beyond ``frustum.PLANE_ERR``
#: of the plane's scale).
_OUT, _CROSS, _IN = BOX_OUT, BOX_CROSS, BOX_IN


@njit(cache=True)
def subtree_counts(reci):
    """(R, WIDTH) int64: the faces under each child of each record (a record's children come after it,
    so one backward pass adds them up)."""
    n_rec = reci.shape[0]
    counts = np.zeros((n_rec, WIDTH), np.int64)
    for r in range(n_rec - 1, -1, -1):
        for q in range(WIDTH):
            word = reci[r, CHILD + q]
            cnt = word & COUNT_MASK
            ref = word >> COUNT_BITS
            if cnt > 0:
                counts[r, q] = cnt
            elif word != 0:  # a record (empty lanes hold 0; the root is nobody's child)
                s = 0
                for k in range(WIDTH):
                    s += counts[ref, k]
                counts[r, q] = s
    return counts


@njit(cache=True, inline="always")
def _classify(recf, r, q, ex, ey, ez, planes):
    """Child ``q`` of record ``r`` against the planes (world normals through the centre; ``e`` = the BVH's
    centre minus the camera centre): outside one, inside all, or crossing (``frustum.box_class``)."""
    lx = np.float64(recf[r, q])
    hx = np.float64(recf[r, 3 * WIDTH + q])
    if not (lx <= hx):
        return _OUT  # an empty lane
    return box_class(lx, np.float64(recf[r, WIDTH + q]), np.float64(recf[r, 2 * WIDTH + q]), hx,
                     np.float64(recf[r, 4 * WIDTH + q]), np.float64(recf[r, 5 * WIDTH + q]), ex, ey, ez, planes)


@njit(cache=True)
def _walk(recf, reci, leaf_face, counts, ex, ey, ez, planes, collect, out):
    """Depth-first over the records: the number of faces in view, and (``collect``) their ids in ``out``."""
    stack = np.empty(64 * WIDTH, np.int64)
    flags = np.empty(64 * WIDTH, np.bool_)
    stack[0] = 0
    flags[0] = False
    sp = 1
    n = 0
    while sp > 0:
        sp -= 1
        r = stack[sp]
        inside = flags[sp]
        for q in range(WIDTH):
            word = reci[r, CHILD + q]
            if inside:
                if not (recf[r, q] <= recf[r, 3 * WIDTH + q]):
                    continue
                c = _IN
            else:
                c = _classify(recf, r, q, ex, ey, ez, planes)
                if c == _OUT:
                    continue
            cnt = word & COUNT_MASK
            ref = word >> COUNT_BITS
            if cnt > 0:
                if collect:
                    for k in range(cnt):
                        out[n + k] = leaf_face[ref, k]
                n += cnt
            elif c == _IN and not collect:
                n += counts[r, q]
            else:
                if sp >= stack.shape[0]:
                    stack = np.concatenate((stack, np.empty_like(stack)))
                    flags = np.concatenate((flags, np.empty_like(flags)))
                stack[sp] = ref
                flags[sp] = c == _IN
                sp += 1
    return n


def _world_planes(R, K, rect):
    """(5, 3): the four side planes of the frustum and the camera plane (z >= 0), as world normals."""
    return world_planes(R, float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]), rect)


def _counts(bvh):
    """The BVH's ``subtree_counts``, made on first use and kept with it."""
    counts = getattr(bvh, "_subtree_counts", None)
    if counts is None:
        counts = bvh._subtree_counts = subtree_counts(bvh.record_refs)
    return counts


def count_in_view(bvh, origin, R, K, rect) -> int:
    """How many faces the view's frustum may hold (as ``faces_in_view`` would list), without listing them."""
    if bvh.n_prims == 0:
        return 0
    counts = _counts(bvh)
    e = bvh.centre - np.asarray(origin, dtype=np.float64)
    return int(_walk(bvh.records, bvh.record_refs, bvh.leaf_face, counts, e[0], e[1], e[2],
                     _world_planes(R, K, rect), False, np.zeros(0, np.int32)))


def faces_in_view(bvh, origin, R, K, rect) -> np.ndarray:
    """(M,) int32: the faces of every leaf whose box the view's frustum may hold, in the BVH's order."""
    if bvh.n_prims == 0:
        return np.zeros(0, np.int32)
    e = bvh.centre - np.asarray(origin, dtype=np.float64)
    planes = _world_planes(R, K, rect)
    out = np.empty(bvh.n_prims, np.int32)
    n = _walk(bvh.records, bvh.record_refs, bvh.leaf_face, _counts(bvh), e[0], e[1], e[2], planes, True, out)
    return out[:n]


__all__ = ["count_in_view", "faces_in_view", "subtree_counts"]
