"""A binned-SAH bounding volume hierarchy for arbitrary rays, traversed with the shared M-T kernel.

``Scene.cast_rays`` uses this path; ``Scene.cast`` (one centre of projection) uses ``tiles``. Both run
``visibility.kernels.mt.intersect`` (at the leaves as its four-lane vector twin ``kernels.mt_lanes.intersect_lanes``, the same
bits per lane) on vertices made relative to the ray origin in float64, one
``vertex - origin`` subtraction per coordinate, so for rays from a camera centre the kernel receives the
same bits on both paths, and the closest hit is chosen by the same rule: ``t < best_t``, or equal ``t``
and a smaller (original) face id. The hierarchy only decides *which* faces are tested; it must never
skip a face the kernel would accept and that could win (``tests/test_bvh.py`` checks it bit for bit
against a brute force with the same kernel, and against the tile path).


The package, one concern a module:

- ``build``: the binned-SAH binary tree (float64), built in parallel;
- ``layout``: the traversal layout (8-wide records of float32 boxes rounded outward, leaves as blocks of
  four faces) and the collapse into it;
- ``simd``: the vector box tests and the stack push, as LLVM IR, with their scalar twins for the tests;
- ``order``: rays sorted into packed rows by a coarse spatial key, hits gathered back, unit directions;
- ``traverse``: one ray's traversal (``_trace``, ``trace_ray``) and the parallel cast (``_cast``), with the
  numeric argument for the box tests;
- here, the class that ties them together.

What was measured and tried, with the numbers, is in ``docs/bvh.md``.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from .. import threads
from .build import MAX_LEAF_SIZE, build_tree, prim_boxes
from .layout import (CHILD, COUNT_BITS, COUNT_MASK, LEAF_WIDTH, MAX_REF, REC_WORDS, WIDTH, aligned_records,
                     aligned_rows, collapse, gather_leaves, number_leaves)
from .order import RAY_BATCH, SORT_MIN_RAYS, _inv, _sort_rays, _unsort_hits, unit_rays
from .simd import _box_lanes, _box_lanes32, _box_lanes_scalar, _box_push, _box_push32
from .traverse import (BOX_PAD_REL, BOX_PAD_REL32, INV_MAX, RAY_CHUNK, TAME_MAX, UNIT_TOL, _cast, trace_ray,
                       trace_scratch)


class BVH:
    """Binned-SAH BVH over a triangle mesh, for closest-hit queries of arbitrary rays.

    Parameters
    ----------
    vertices : (V, 3) float64
        World coordinates, used as given (georeferenced offsets cost no accuracy: the kernel sees
        ``vertex - origin`` in float64, the boxes are stored relative to ``centre``).
    faces : (F, 3) int32
    face_ok : (F,) bool
        Faces that can be hit; the others (degenerate) are left out of the tree.

    Attributes
    ----------
    records : (R, REC_WORDS) float32
        One 256-byte record per node of the 8-wide tree (record 0: the root's children): the boxes
        of its WIDTH children relative to ``centre``, rounded outward, as ``lo_x[W] lo_y[W] lo_z[W]
        hi_x[W] hi_y[W] hi_z[W]``. ``record_refs`` (R, REC_WORDS) int32 views the same memory:
        ``[_REF + q]`` the reference of child ``q`` and ``[_CNT + q]`` its count; count 0 means a
        record index, count > 0 a leaf (its block in ``leaf_tri``), an empty lane has lo +inf, hi -inf.
    n_nodes : int
        Nodes of the binary build tree (before the collapse).
    n_prims : int
        Faces in the tree (those with ``face_ok`` and finite vertices).
    leaf_tri : (B, 9 LEAF_WIDTH) float64
        One block per leaf: the vertices of its faces (exact copies of ``vertices``) as ``ax[L] ay[L]
        az[L] bx[L] .. cz[L]``, NaN in unused lanes.
    leaf_face : (B, LEAF_WIDTH) int32
        Original face ids of each block's lanes, -1 in unused lanes.
    centre : (3,) float64
        Centre of the scene box; ``half_extent`` (3,) its half size, ``half_diag`` its half diagonal.
    depth : int
        Largest root-to-leaf depth of the binary tree (the traversal stack is sized from it).
    build_s : float
        Wall time of the build, seconds; ``build_phases_s`` per phase (face boxes, binned-SAH tree,
        wide records, leaf blocks).
    """

    def __init__(self, vertices, faces, face_ok):
        t0 = time.perf_counter()
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        face_ok = np.asarray(face_ok, dtype=bool)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"vertices (V, 3) and faces (F, 3) expected, got {vertices.shape}, {faces.shape}")
        if face_ok.shape != (len(faces),):
            raise ValueError(f"face_ok must be ({len(faces)},), got {face_ok.shape}")
        ids = np.flatnonzero(face_ok).astype(np.int32)
        pb, finite = prim_boxes(vertices, faces, ids)
        t1 = time.perf_counter()
        if not finite.all():
            ids = ids[finite]
            pb = np.ascontiguousarray(pb[finite])
        pid = ids
        m = len(pid)
        if m >= MAX_REF:
            raise ValueError(f"at most {MAX_REF - 1} faces fit the traversal records, got {m}")
        self.n_prims = m
        if m == 0:
            self.records, self.record_refs = aligned_records(1)
            self.records[0, :3 * WIDTH] = np.inf
            self.records[0, 3 * WIDTH:6 * WIDTH] = -np.inf
            self.record_refs[0, CHILD:] = 0
            self.leaf_tri = np.zeros((0, 9 * LEAF_WIDTH))
            self.leaf_face = np.zeros((0, LEAF_WIDTH), np.int32)
            self.depth = 0
            self.n_nodes = 0
            self.centre = np.zeros(3)
            self.half_extent = np.zeros(3)
            self.half_diag = 0.0
            self.build_s = time.perf_counter() - t0
            self.build_phases_s = {}
            return
        nbox, nfirst, ncount, self.n_nodes, self.depth = build_tree(pb, pid)
        t2 = time.perf_counter()
        root_box = nbox[0]
        self.centre = 0.5 * (root_box[:3] + root_box[3:])
        self.half_extent = 0.5 * (root_box[3:] - root_box[:3])
        self.half_diag = float(np.linalg.norm(self.half_extent))
        # a binary tree of n nodes has at most n // 2 + 1 inner ones, each making at most one record;
        # the rows beyond the records used are never touched, so they cost no memory
        recf, reci = aligned_records(self.n_nodes // 2 + 2)
        n_rec = collapse(nbox, nfirst, ncount, self.centre, recf, reci)
        self.records, self.record_refs = recf[:n_rec], reci[:n_rec]
        del nbox, nfirst, ncount
        first = number_leaves(self.record_refs, n_rec)
        count = np.zeros(len(first), np.int64)
        child = self.record_refs[:, CHILD:CHILD + WIDTH]
        leaf = (child & COUNT_MASK) > 0
        count[child[leaf] >> COUNT_BITS] = child[leaf] & COUNT_MASK
        t3 = time.perf_counter()
        self.leaf_tri, self.leaf_face = gather_leaves(vertices, faces, pid, first, count)
        t4 = time.perf_counter()
        self.build_s = t4 - t0
        self.build_phases_s = {"boxes": t1 - t0, "sah": t2 - t1, "records": t3 - t2, "leaf blocks": t4 - t3}

    def cast(self, origins, dirs, ok=None, cull_back=False, normalise=False):
        """Closest hit of each ray.

        Parameters
        ----------
        origins : (N, 3) float64
        dirs : (N, 3) float64
            Finite non-zero directions, used exactly as given; ``t`` is in units of their length (a
            distance for unit ones, which ``Scene.cast_rays`` makes). Unit ones (to ``UNIT_TOL``) take the
            float32 box test, others the float64 one.
        ok : (N,) bool, optional
            Rays to cast (default: all); the others report a miss.
        cull_back : bool
            Ignore back faces (M-T ``det < 0``).
        normalise : bool
            Make the directions unit (``_unit_dir``, as ``unit_rays``) while sorting them, and leave out
            rays with a non-finite value or a zero direction; ``t`` is then a distance.

        Returns
        -------
        face_id : (N,) int32
            Original face id, -1 on a miss.
        t : (N,) float64
            ``inf`` on a miss.
        u, v : (N,) float64
            Barycentrics of the hit, 0 on a miss.
        """
        origins = np.ascontiguousarray(origins, dtype=np.float64)
        dirs = np.ascontiguousarray(dirs, dtype=np.float64)
        n = len(origins)
        ok = np.ones(n, np.bool_) if ok is None else np.ascontiguousarray(ok, dtype=np.bool_)
        if origins.shape != (n, 3) or dirs.shape != (n, 3) or ok.shape != (n,):
            raise ValueError(f"origins, dirs (N, 3) and ok (N,) expected, got {origins.shape}, {dirs.shape}, "
                             f"{ok.shape}")
        out = (np.empty(n, np.int32), np.empty(n), np.empty(n), np.empty(n))
        with self.__dict__.setdefault("_cast_lock", threading.Lock()):  # the scratch rows are this BVH's
            for b0 in range(0, n, RAY_BATCH):
                self._cast_batch(origins, dirs, ok, cull_back, normalise, b0, min(n, b0 + RAY_BATCH), out)
        return out

    def _cast_batch(self, origins, dirs, ok, cull_back, normalise, b0, b1, out):
        rays, hits = self._scratch_rows(int(np.count_nonzero(ok[b0:b1])))
        pos, m = _sort_rays(origins[b0:b1], dirs[b0:b1], ok[b0:b1], self.centre, self.half_extent,
                            b1 - b0 >= SORT_MIN_RAYS, normalise, rays)
        rays, hits = rays[:m], hits[:m]
        threads.run(_cast, self.records, self.leaf_tri, self.leaf_face, self.centre, self.half_diag,
                    self.stack_size, rays, bool(cull_back), hits)
        _unsort_hits(hits, pos, *(x[b0:b1] for x in out))

    @property
    def stack_size(self) -> int:
        """Child keys a traversal's stack holds at most: each record on a root-to-leaf path leaves at most
        WIDTH - 1 of its hit children waiting (``trace_scratch`` adds room for a record's pushes)."""
        return (WIDTH - 1) * (self.depth + 2) + 2

    def _scratch_rows(self, m):
        """The packed rays (m, 8) and hits (m, 4) of a batch: views of buffers kept for the next cast
        (at most RAY_BATCH rows, 96 bytes a row), since fresh ones cost page faults, ~6 ms a cast of 10^6
        rays. One cast at a time per BVH: ``cast`` holds the BVH's lock."""
        rays, hits = getattr(self, "_scratch", (None, None))
        if rays is None or len(rays) < m:
            rays, hits = aligned_rows(m, 8, np.float64), np.empty((m, 4))
            self._scratch = rays, hits
        return rays[:m], hits[:m]

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_scratch", None)
        state.pop("_cast_lock", None)
        return state


__all__ = ["BVH", "trace_ray", "trace_scratch", "unit_rays", "LEAF_WIDTH", "WIDTH", "CHILD", "COUNT_BITS", "COUNT_MASK",
           "MAX_LEAF_SIZE", "BOX_PAD_REL", "BOX_PAD_REL32", "INV_MAX", "TAME_MAX", "UNIT_TOL", "RAY_BATCH",
           "SORT_MIN_RAYS", "RAY_CHUNK", "REC_WORDS", "MAX_REF", "aligned_rows", "aligned_records", "_inv",
           "_box_lanes", "_box_lanes32", "_box_lanes_scalar", "_box_push", "_box_push32"]
