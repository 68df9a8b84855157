"""The BVH's traversal: one ray at a time, an explicit stack of child keys, the vector box tests of ``simd``
and the four-lane M-T of ``kernels.mt_lanes`` at the leaves.

- **Per ray** (``_trace``): an explicit stack of child keys, ``bits(t_near) << 32 | child word``
  (``t_near >= +0`` in float32, so keys order as distances). A record's box test (``_box_push32``)
  sorts the keys of its hit children with an 8-lane bitonic network onto the stack, farthest deepest,
  and takes the nearest by a min reduction, off the network's path, to enter at once. There is no
  branch on how many children were hit (one child against several was the least predictable branch of
  the insertion it replaced, docs/bvh.md). A popped key is skipped when its entry distance
  exceeds the current hit by more than ``PRUNE_REL`` (relative, as ``tiles.EARLY_OUT_REL``; compared
  as float32 bits against the limit rounded up). Rays the float32 test does not take run an inlined
  copy of the same loop with the float64 test (``_box_push``).
- **The box test, float32** (``_box_lanes32``, the usual case): per axis ``t = fma(plane, J, N)`` on
  eight lanes, with ``J`` the inverse direction in float32 (clamped to ``+-INV_MAX``, so a zero
  component is a tiny one) and ``N = -(shifted origin) * J`` per ray; the near plane is picked per ray
  by address (``lo`` block when ``J >= 0``), not by a select. ``t_near = max(near.., 0)``,
  ``t_far = min(far.., t_lim32)`` with ``t_lim32`` the pruning limit rounded up to float32; hit when
  ``t_near <= t_far``. *Why it is conservative:* rounding ``J`` and ``N`` and the fma move each slab
  endpoint by at most ``~3 eps32 D_ray |J|`` in ``t`` (``D_ray``: below), while the boxes are grown by
  ``pad32 = BOX_PAD_REL32 D_ray`` in space, i.e. ``pad32 |J|`` in ``t``: ``BOX_PAD_REL32 = 1e-5`` is
  about 50 times the rounding, so every ray that meets the exact box meets the computed one, and
  ``t_near`` stays below the exact entry distance (pruning stays safe). Clamping ``J`` treats a
  component below ``1/INV_MAX`` as ``1/INV_MAX``: over any distance that matters (``<= 2 D_ray``) the
  ray then moves less than the pad. No NaN can arise (``J`` finite and non-zero, ``N`` finite, empty
  lanes ``+-inf``). All of this assumes a unit direction and a scale float32 resolves, so the test is
  used only while ``TAME_MIN <= D_ray <= TAME_MAX`` (products stay far inside float32's range, and
  ``pad32 |J|`` far above its subnormals) and ``|d|^2`` is within ``UNIT_TOL`` of 1; other rays take the
  float64 test below on the same records, which holds for any length.
- **The box test, float64** (``_box_lanes``, for rays from beyond ``TAME_MAX``; exactly the scalar
  formula of ``_box_lanes_scalar`` per lane). Per axis ``t = (plane - origin) * inv`` with
  ``inv = 1/d`` and ``1/(+-0) = +-inf``; the near plane is ``lo`` when ``inv >= 0`` (``hi`` otherwise),
  so a zero component gives ``-inf .. +inf`` inside its slab and a miss outside. A ray lying exactly on
  a slab plane gives ``0 * inf = NaN``, which fails the comparisons of the running max/min
  (``x if x > acc else acc``), so that plane does not cut: conservative. Inclusive ``t_near <= t_far``;
  ``t_near`` starts at 0 and ``t_far`` at the pruning limit.
- **Conservative padding** (instead of Ize's ``1 + 2 gamma(3)`` scaling of ``t_far``, which covers
  only the slab test's own rounding). The kernel accepts rays slightly outside a triangle: its
  watertight edge test rounds origin-relative coordinates, an error of a few ``eps * D`` (``D``: the
  distance from the origin). So every box is grown by ``pad = BOX_PAD_REL * D_ray``, with
  ``D_ray = |origin - centre| + half diagonal`` bounding the distance to anything in the scene.
  ``BOX_PAD_REL = 1e-12`` is ~1e3 times that slack plus the slab test's rounding (``origin - centre``,
  ``plane - shifted origin`` and ``* inv``, each within ``eps D_ray``); ``pad32`` is far larger still.
  The float32 outward rounding adds nothing where a bound is 0 relative to the centre, so the pad is
  needed: a shared edge on the centre plane seen from afar loses a third of its rays without it
  (pinned in the tests). The pad is free per box: it is folded into two shifted copies of the origin
  per axis, ``e + pad`` for the ``lo`` planes and ``e - pad`` for the ``hi`` planes.

"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...kernels.mt_lanes import intersect_lanes, lane_hit
from .. import threads
from .layout import COUNT_BITS, COUNT_MASK, INF, LEAF_WIDTH, LOWEST_BIT, REF_MASK, WIDTH
from .simd import _box_push, _box_push32, _f32_bits


#: Box padding relative to the distance bound ``D_ray`` (see module doc).
BOX_PAD_REL = 1e-12


#: Box padding of the float32 box test, relative to ``D_ray``: ~50 times its rounding (module doc).
BOX_PAD_REL32 = 1e-5


#: The float32 box test is used for unit directions with ``TAME_MIN <= D_ray <= TAME_MAX``: above, its
#: products near float32's overflow; below, the pad nears its subnormals (it fails at D_ray ~ 1e-42).
TAME_MAX = 1e15


TAME_MIN = 1e-30


#: Largest ``| |d|^2 - 1 |`` of a direction the float32 box test takes (its clamp argument needs |d| ~ 1).
UNIT_TOL = 1e-6


#: Largest inverse-direction component of the float32 box test (module doc).
INV_MAX = 1e20


#: A stacked node is skipped only when its entry distance exceeds the current hit by this relative share.
PRUNE_REL = 1e-12


#: Rays per parallel work item in ``cast`` (smaller items balanced no better and cost more: docs/bvh.md).
RAY_CHUNK = 1024


@njit(cache=True, inline="always")
def _trace(use32, recf, tri, face, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back, p32, p64):
    """Closest hit of one ray: (face id, t, u, v), (-1, inf, 0, 0) on a miss. ``use32`` (a constant
    where it is inlined) picks the float32 box test with its set-up ``p32`` = (near offsets, far
    offsets, N, F, J) or the float64 one with ``p64`` = (cl, ch, inv, sign flags).

    The stack holds child keys (``_push_ir``); the current child is a key too. A record's nearest hit
    child is entered at once, the others wait on the stack in order; a popped key is skipped when its
    entry distance exceeds the current hit (``key t > t_lim32``, all in float32 bits)."""
    best_t = INF
    best_f = -1
    best_u = 0.0
    best_v = 0.0
    t_lim = INF
    t_lim32 = np.float32(INF)
    lim_bits = _f32_bits(t_lim32)
    cur = 0
    sp = 0
    while True:
        count = cur & COUNT_MASK
        ref = (cur >> COUNT_BITS) & REF_MASK
        if count == 0:
            if use32:
                nearest, k = _box_push32(recf, ref, p32[0], p32[1], p32[2], p32[3], p32[4], p32[5], p32[6],
                                         p32[7], p32[8], p32[9], p32[10], p32[11], p32[12], p32[13], p32[14],
                                         t_lim32, stack, sp)
            else:
                nearest, k = _box_push(recf, ref, p64[0], p64[1], p64[2], p64[3], p64[4], p64[5], p64[6],
                                       p64[7], p64[8], p64[9], p64[10], p64[11], t_lim, stack, sp)
            if k != 0:
                sp += k - 1
                cur = nearest
                continue
        else:
            lanes = intersect_lanes(tri, ref, ox, oy, oz, dx, dy, dz, cull_back, tuv)
            ok = lanes & ((1 << LEAF_WIDTH) - 1)
            while ok != 0:
                q = LOWEST_BIT[ok]
                ok &= ok - 1
                t, u, v = lane_hit(tri, ref, q, lanes, tuv, ox, oy, oz, dx, dy, dz, cull_back)
                if t < best_t or (t == best_t and t < INF and face[ref, q] < best_f):
                    best_t = t
                    best_f = face[ref, q]
                    best_u = u
                    best_v = v
                    t_lim = best_t * (1.0 + PRUNE_REL)
                    t_lim32 = np.nextafter(np.float32(t_lim), np.float32(INF))
                    lim_bits = _f32_bits(t_lim32)
        found = False
        while sp > 0:
            sp -= 1
            if (stack[sp] >> 32) <= lim_bits:
                cur = stack[sp]
                found = True
                break
        if not found:
            return best_f, best_t, best_u, best_v


@njit(cache=True, inline="always", error_model="numpy")
def _setup32(ex, ey, ez, dx, dy, dz, half_diag):
    """The float32 box test's set-up of one ray (module doc), its origin ``e`` relative to the scene centre:
    (tame, N (3), F (3), J (3), octant), with J the clamped inverse direction and N and F the near and far
    plane offsets -(e -+ pad32) J; the near plane is lo where J >= 0."""
    d_ray = math.sqrt(ex * ex + ey * ey + ez * ez) + half_diag
    tame = (d_ray >= TAME_MIN) & (d_ray <= TAME_MAX) & (abs(dx * dx + dy * dy + dz * dz - 1.0) <= UNIT_TOL)
    ix = 1.0 / dx
    iy = 1.0 / dy
    iz = 1.0 / dz
    jx = np.float32(min(max(ix, -INV_MAX), INV_MAX))
    jy = np.float32(min(max(iy, -INV_MAX), INV_MAX))
    jz = np.float32(min(max(iz, -INV_MAX), INV_MAX))
    pad32 = BOX_PAD_REL32 * d_ray
    px = pad32 if ix >= 0.0 else -pad32
    py = pad32 if iy >= 0.0 else -pad32
    pz = pad32 if iz >= 0.0 else -pad32
    octant = (0 if ix >= 0.0 else 1) | (0 if iy >= 0.0 else 2) | (0 if iz >= 0.0 else 4)
    return (tame, np.float32(-(ex + px) * np.float64(jx)), np.float32(-(ey + py) * np.float64(jy)),
            np.float32(-(ez + pz) * np.float64(jz)), np.float32(-(ex - px) * np.float64(jx)),
            np.float32(-(ey - py) * np.float64(jy)), np.float32(-(ez - pz) * np.float64(jz)), jx, jy, jz, octant)


@njit(cache=True)
def trace_scratch(stack_size):
    """One thread's scratch for ``trace_ray``: the stack of child keys (``stack_size`` + WIDTH,) int64, room
    for a record's pushes beyond the deepest level, and the leaf test's (t, u, v) lanes (3 LEAF_WIDTH,)."""
    return np.empty(stack_size + WIDTH, np.int64), np.empty(3 * LEAF_WIDTH)


# A loop kernel, not a ``prange`` loop: its speed from numba's cache (the ``threads`` module doc). Its
# error_model="numpy" makes 1 / +-0 +-inf (as ``_inv``), so the set-up loop has no branch and vectorises.
@threads.loop_kernel
def _cast(counter, recf, tri, face, centre, half_diag, stack_size, rays, cull_back, hits):
    """Closest hits of the packed ``rays`` (M, 8: origin, direction, unused) into ``hits`` (M, 4): face
    id (as a float, -1 on a miss), t, u, v. In chunks of RAY_CHUNK rays, one at a time from ``counter``;
    each chunk first sets up the float32 box tests of its rays in one vector loop."""
    n = rays.shape[0]
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    c0 = centre[0]
    c1 = centre[1]
    c2 = centre[2]
    flat = rays.reshape(-1)
    stack, tuv = trace_scratch(stack_size)
    while True:
        ch = threads.claim(counter)
        if ch >= n_chunks:
            return
        i0 = ch * RAY_CHUNK
        m = min(n, i0 + RAY_CHUNK) - i0
        # float32 box test set-up (module doc): J, and N and F, -(origin shifted by -+pad32) * J for
        # the near and far planes; the near plane is lo where J >= 0
        par = np.empty((9, m), np.float32)
        octant = np.empty(m, np.int64)
        tame = np.empty(m, np.bool_)
        # flat, indexed from 0: LLVM vectorises this loop then (with 2D indexing it did not: 28 against
        # 15 ns a ray)
        chunk = flat[8 * i0:8 * (i0 + m)]
        for i in range(m):
            ex = chunk[8 * i] - c0
            ey = chunk[8 * i + 1] - c1
            ez = chunk[8 * i + 2] - c2
            dx = chunk[8 * i + 3]
            dy = chunk[8 * i + 4]
            dz = chunk[8 * i + 5]
            (tame[i], par[0, i], par[1, i], par[2, i], par[3, i], par[4, i], par[5, i], par[6, i], par[7, i],
             par[8, i], octant[i]) = _setup32(ex, ey, ez, dx, dy, dz, half_diag)
        for i in range(m):
            ox = rays[i0 + i, 0]
            oy = rays[i0 + i, 1]
            oz = rays[i0 + i, 2]
            dx = rays[i0 + i, 3]
            dy = rays[i0 + i, 4]
            dz = rays[i0 + i, 5]
            if tame[i]:
                o = octant[i]
                onx = 3 * WIDTH * (o & 1)
                ony = WIDTH + 3 * WIDTH * ((o >> 1) & 1)
                onz = 2 * WIDTH + 3 * WIDTH * (o >> 2)
                p32 = (onx, ony, onz, 3 * WIDTH - onx, 5 * WIDTH - ony, 7 * WIDTH - onz,
                       par[0, i], par[1, i], par[2, i], par[3, i], par[4, i], par[5, i],
                       par[6, i], par[7, i], par[8, i])
                f, t, u, v = _trace(True, recf, tri, face, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back,
                                    p32, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False, False))
            else:
                f, t, u, v = _trace_far(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz, dx, dy, dz,
                                        cull_back)
            hits[i0 + i, 0] = f
            hits[i0 + i, 1] = t
            hits[i0 + i, 2] = u
            hits[i0 + i, 3] = v


# Not inlined: the float64 traversal is a second copy of ``_trace``; inlined beside the float32 one into the
# loops of ``_cast`` and ``camera_bvh`` it slowed them (the 6.4M-face whole view through the camera BVH path:
# 99 against 78 ms), a call for the rare far ray costs nothing.
@njit(cache=True, error_model="numpy")
def _trace_far(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back):
    """``trace_ray`` with the float64 box test, for the rays the float32 one does not take (beyond
    ``TAME_MAX``, or not of unit length): the padded box is [lo - pad, hi + pad], its planes crossed at
    (lo - (e + pad)) / d and (hi - (e - pad)) / d; which one is near depends on the sign of 1/d.
    |e| <= D_ray, so e +- pad is rounded by at most eps D_ray, far below the pad."""
    ex = ox - centre[0]
    ey = oy - centre[1]
    ez = oz - centre[2]
    pad = BOX_PAD_REL * (math.sqrt(ex * ex + ey * ey + ez * ez) + half_diag)
    ix = 1.0 / dx
    iy = 1.0 / dy
    iz = 1.0 / dz
    return _trace(False, recf, tri, face, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back,
                  (0, 0, 0, 0, 0, 0, np.float32(0.0), np.float32(0.0), np.float32(0.0), np.float32(0.0),
                   np.float32(0.0), np.float32(0.0), np.float32(0.0), np.float32(0.0), np.float32(0.0)),
                  (ex + pad, ey + pad, ez + pad, ex - pad, ey - pad, ez - pad, ix, iy, iz,
                   ix >= 0.0, iy >= 0.0, iz >= 0.0))


@njit(cache=True, inline="always", error_model="numpy")
def trace_ray(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back):
    """Closest hit (face id, t, u, v) of one ray: ``_cast``'s work for a single ray, with its set-up
    done here (scalar), into the scratch of ``trace_scratch(bvh.stack_size)``. The same hits as ``_cast`` for
    the same ray: the box tests only decide which leaves are tested."""
    ex = ox - centre[0]
    ey = oy - centre[1]
    ez = oz - centre[2]
    tame, n0, n1, n2, f0, f1, f2, j0, j1, j2, o = _setup32(ex, ey, ez, dx, dy, dz, half_diag)
    if not tame:
        return _trace_far(recf, tri, face, centre, half_diag, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back)
    onx = 3 * WIDTH * (o & 1)
    ony = WIDTH + 3 * WIDTH * ((o >> 1) & 1)
    onz = 2 * WIDTH + 3 * WIDTH * (o >> 2)
    return _trace(True, recf, tri, face, stack, tuv, ox, oy, oz, dx, dy, dz, cull_back,
                  (onx, ony, onz, 3 * WIDTH - onx, 5 * WIDTH - ony, 7 * WIDTH - onz,
                   n0, n1, n2, f0, f1, f2, j0, j1, j2),
                  (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False, False))
