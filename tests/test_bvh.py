"""The BVH path (``visibility.accel.bvh``) against its oracles.

Three oracles, from strictest to loosest:

1. ``brute_kernel`` (below): every ray against every face with the engine's own kernel
   (``mt.intersect``, same ``vertex - origin`` inputs) and the same closest-hit rule. The BVH only
   chooses which faces to test, so it must agree **bit for bit**: face id, t, u, v.
2. The tile path (``tiles.cast_camera``) for rays from one camera centre: bit for bit as well.
3. ``reference.closest_hits`` (float64 plain Möller–Trumbore, no watertight fallback): the face id is
   the same except at ties, where both t agree to ``TIE_REL``; t agrees to ``T_REL``. Where a ray
   passes exactly through a shared edge or vertex the plain test may leak (miss both faces) while the
   engine's watertight test hits: those rays are allowed to differ from the reference only if the
   engine's hit is confirmed by oracle 1 and lies within ``EDGE_BAND_CHECK`` of the face's boundary.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit, prange

from visibility.accel import bvh as bvh_mod
from visibility.kernels import mt_lanes
from visibility.accel import tiles
from visibility.accel.bvh import BVH
from visibility.kernels.mt import intersect
from visibility.kernels.reference import closest_hits

ROOT = Path(__file__).resolve().parents[1]

# the reference's float64 NaN for rays parallel to a face (0/0) is expected and masked by its own test
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")

#: t of two paths computing the same hit with different (but valid) roundings: relative agreement.
T_REL = 1e-12
#: Equal-distance hits on different faces (a ray through a shared edge or vertex).
TIE_REL = 1e-12
#: A hit the reference misses must lie this close (barycentric) to the face's boundary: the plain
#: M-T leak at shared edges, which the watertight fallback closes.
EDGE_BAND_CHECK = 1e-7
#: Georeferenced offset of the tests' "survey" scenes (easting, northing, height).
GEO_OFFSET = np.array([5e5, 5e6, 100.0])


# ---------------------------------------------------------------------------------------------------
# Oracles and helpers
# ---------------------------------------------------------------------------------------------------

@njit(cache=True, parallel=True)
def brute_kernel(vertices, faces, face_ok, origins, dirs, ok, cull_back):
    """Every ray against every face with ``mt.intersect`` and the engine's closest-hit rule."""
    n = origins.shape[0]
    out_f = np.full(n, -1, np.int32)
    out_t = np.full(n, np.inf)
    out_u = np.zeros(n)
    out_v = np.zeros(n)
    for r in prange(n):
        if not ok[r]:
            continue
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        best_t = np.inf
        best_f = -1
        bu = 0.0
        bv = 0.0
        for f in range(faces.shape[0]):
            if not face_ok[f]:
                continue
            a = faces[f, 0]
            b = faces[f, 1]
            c = faces[f, 2]
            t, u, v = intersect(vertices[a, 0] - ox, vertices[a, 1] - oy, vertices[a, 2] - oz,
                                vertices[b, 0] - ox, vertices[b, 1] - oy, vertices[b, 2] - oz,
                                vertices[c, 0] - ox, vertices[c, 1] - oy, vertices[c, 2] - oz,
                                dx, dy, dz, cull_back)
            if t < best_t or (t == best_t and t < np.inf and f < best_f):
                best_t = t
                best_f = f
                bu = u
                bv = v
        if best_f >= 0:
            out_f[r] = best_f
            out_t[r] = best_t
            out_u[r] = bu
            out_v[r] = bv
    return out_f, out_t, out_u, out_v


def unit(x):
    x = np.asarray(x, dtype=np.float64)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def cast(vertices, faces, origins, dirs, cull_back=False, face_ok=None, ok=None):
    face_ok = np.ones(len(faces), bool) if face_ok is None else face_ok
    ok = np.ones(len(origins), bool) if ok is None else ok
    return BVH(vertices, faces, face_ok).cast(origins, dirs, ok, cull_back)


def assert_same_as_kernel(vertices, faces, origins, dirs, cull_back=False, face_ok=None, ok=None):
    """Oracle 1: bit-for-bit agreement. Returns the BVH result."""
    face_ok = np.ones(len(faces), bool) if face_ok is None else face_ok
    ok = np.ones(len(origins), bool) if ok is None else ok
    got = cast(vertices, faces, origins, dirs, cull_back, face_ok, ok)
    want = brute_kernel(np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int32),
                        face_ok, np.ascontiguousarray(origins, np.float64), np.ascontiguousarray(dirs, np.float64),
                        ok, cull_back)
    for name, g, w in zip(("face_id", "t", "u", "v"), got, want):
        bad = ~((g == w) | (np.isnan(g) & np.isnan(w)))
        assert not bad.any(), (f"{name} differs from the brute-force kernel on {bad.sum()} of {len(g)} rays, "
                               f"first at ray {np.flatnonzero(bad)[0]}: {g[bad][:3]} vs {w[bad][:3]}")
    return got


def barycentric_distance_to_boundary(vertices, faces, face_id, origins, dirs, t):
    """For hit rays: the smallest barycentric coordinate of the hit point (negative: outside)."""
    tri = vertices[faces[face_id]]
    p = origins + dirs * t[:, None]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    e1, e2, ep = b - a, c - a, p - a
    d11 = np.einsum("ij,ij->i", e1, e1)
    d12 = np.einsum("ij,ij->i", e1, e2)
    d22 = np.einsum("ij,ij->i", e2, e2)
    dp1 = np.einsum("ij,ij->i", ep, e1)
    dp2 = np.einsum("ij,ij->i", ep, e2)
    den = d11 * d22 - d12 * d12
    u = (d22 * dp1 - d12 * dp2) / den
    v = (d11 * dp2 - d12 * dp1) / den
    return np.minimum(np.minimum(u, v), 1.0 - u - v)


def assert_agrees_with_reference(vertices, faces, origins, dirs, cull_back=False):
    """Oracle 3 (and 1) with the documented tolerances. Returns the counts of (ties, edge differences)."""
    got_f, got_t, _, _ = assert_same_as_kernel(vertices, faces, origins, dirs, cull_back)
    ref = closest_hits(origins, dirs, vertices, faces, cull_back)
    with np.errstate(invalid="ignore"):
        rel = np.abs(got_t - ref.t) / np.abs(ref.t)
    same = got_f == ref.face_id
    hit_same = same & (got_f >= 0)
    assert np.all(rel[hit_same] <= T_REL), f"t differs on the same face: max rel {rel[hit_same].max():.3g}"
    both = (got_f >= 0) & (ref.face_id >= 0)
    tie = ~same & both & (rel <= TIE_REL)
    # Any other difference is a ray through an edge or vertex decided differently by the plain test
    # (which may leak between two faces, or accept a ray on an open boundary the watertight test rejects):
    # the nearer of the two hits must lie on its face's boundary.
    edge = ~same & ~tie
    if edge.any():
        engine_nearer = edge & (got_f >= 0) & ((ref.face_id < 0) | (got_t < ref.t))
        ref_nearer = edge & ~engine_nearer
        for sel, f, t, who in ((engine_nearer, got_f, got_t, "BVH"), (ref_nearer, ref.face_id, ref.t, "reference")):
            if sel.any():
                w = barycentric_distance_to_boundary(vertices, faces, f[sel], origins[sel], dirs[sel], t[sel])
                assert np.all(np.abs(w) <= EDGE_BAND_CHECK), (
                    f"{sel.sum()} rays: the {who} hits nearer away from any edge (barycentric margin {w})")
    return int(tie.sum()), int(edge.sum())


def ico_and_boxes(offset=np.zeros(3), scale=1.0):
    """A unit icosphere and two boxes (one axis-aligned, one touching the sphere's bounding box)."""
    parts = [trimesh.creation.icosphere(2)]
    b = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    b.apply_translation((0.3, 0.2, -1.4))
    parts.append(b)
    b = trimesh.creation.box(extents=(0.25, 1.0, 0.25))
    b.apply_translation((1.125, 0.0, 0.0))  # its -x face lies in the sphere box's +x plane
    parts.append(b)
    m = trimesh.util.concatenate(parts)
    return np.asarray(m.vertices, np.float64) * scale + offset, np.asarray(m.faces, np.int32)


def box_mesh(lo, hi):
    b = trimesh.creation.box(bounds=np.array([lo, hi], dtype=np.float64))
    return np.asarray(b.vertices, np.float64), np.asarray(b.faces, np.int32)


def hard_rays(vertices, faces, rng, n_random=400):
    """Random rays from outside and inside, rays with zero and axis-aligned directions, rays aimed at
    vertices, edge midpoints and box faces exactly. Directions are unit."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre, size = 0.5 * (lo + hi), float((hi - lo).max())
    o, d = [], []
    # outside, towards random points of the box
    oo = centre + unit(rng.normal(size=(n_random, 3))) * 2.0 * size
    o.append(oo)
    d.append(unit(lo + rng.random((n_random, 3)) * (hi - lo) - oo))
    # from inside, random directions
    o.append(centre + (rng.random((n_random // 2, 3)) - 0.5) * 0.3 * size)
    d.append(unit(rng.normal(size=(n_random // 2, 3))))
    # axis-aligned rays (one or two zero components), both signs
    for axis in range(3):
        for sign in (-1.0, 1.0):
            k = 20
            oa = lo + rng.random((k, 3)) * (hi - lo)
            oa[:, axis] = centre[axis] - sign * 2.0 * size
            da = np.zeros((k, 3))
            da[:, axis] = sign
            o.append(oa)
            d.append(da)
    # one zero component
    dz = unit(rng.normal(size=(60, 3)))
    dz[np.arange(60), rng.integers(0, 3, 60)] = 0.0
    o.append(centre - unit(dz) * 2.0 * size + rng.normal(size=(60, 3)) * 0.05 * size)
    d.append(unit(dz))
    # aimed exactly at vertices and edge midpoints, from outside
    for targets in (vertices[rng.integers(0, len(vertices), 80)],
                    vertices[faces[rng.integers(0, len(faces), 80)]][:, :2].mean(axis=1)):
        ot = centre + unit(rng.normal(size=(len(targets), 3))) * 2.0 * size
        o.append(ot)
        d.append(unit(targets - ot))
    # axis-aligned rays exactly along the bounding-box faces and edges (origin on the plane, zero component)
    k = 20
    for axis in range(3):
        on = lo + rng.random((k, 3)) * (hi - lo)
        on[:, axis] = lo[axis] if axis != 1 else hi[axis]
        other = (axis + 1) % 3
        on[:, other] = centre[other] - 2.0 * size
        dd = np.zeros((k, 3))
        dd[:, other] = 1.0
        o.append(on)
        d.append(dd)
    return np.concatenate(o), np.concatenate(d)


def load_rays_module():
    """``calib.rays``; loaded from its file if the ``calib`` package does not import (it is being edited)."""
    try:
        from calib import rays
    except Exception:  # pragma: no cover - depends on the state of calib/
        spec = importlib.util.spec_from_file_location("_calib_rays_for_bvh_tests", ROOT / "calib" / "rays.py")
        rays = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(rays)
    return rays


def camera_rays(W, H, K, R):
    """Unit world rays of every pixel centre, the way the tile path makes them (``calib.rays``)."""
    rays = load_rays_module()
    try:
        xy = rays.grid_normalized(W, H, K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2])
        cam, world = rays.rays_from_normalized(xy, R)
    except Exception:  # a stale numba cache of a file loaded under another module name: compile afresh
        grid = njit(parallel=True)(rays.grid_normalized.py_func)
        to_rays = njit(parallel=True)(rays.rays_from_normalized.py_func)
        xy = grid(W, H, K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2])
        cam, world = to_rays(xy, R)
    return xy, cam, world


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World-to-camera rotation (rows x, y, z; z forward, y down) of a camera at ``eye`` facing ``target``."""
    z = unit(np.asarray(target, float) - np.asarray(eye, float))
    x = unit(np.cross(z, -np.asarray(up, float)))
    y = np.cross(z, x)
    return np.stack([x, y, z])


# ---------------------------------------------------------------------------------------------------
# Oracle 3 (with 1): small scenes, hard rays, georeferenced offsets
# ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("offset", [np.zeros(3), GEO_OFFSET], ids=["origin", "georeferenced"])
@pytest.mark.parametrize("cull_back", [False, True], ids=["count", "cull"])
def test_small_scene_agrees_with_reference(offset, cull_back):
    V, F = ico_and_boxes(offset)
    rng = np.random.default_rng(7)
    o, d = hard_rays(V, F, rng)
    assert_agrees_with_reference(V, F, o, d, cull_back)


@pytest.mark.parametrize("offset", [np.zeros(3), GEO_OFFSET], ids=["origin", "georeferenced"])
def test_rays_exactly_on_box_faces_hit(offset):
    """A unit cube hit at its faces, edges and corners by axis-aligned rays and rays lying in a face
    plane: a conservative box test must not lose any of them (the bounding box of the cube's faces is
    flat in one axis, and these rays meet it exactly at its boundary)."""
    V, F = box_mesh(offset - 0.5, offset + 0.5)
    c = offset
    o, d = [], []
    grid = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
    for axis in range(3):
        a1, a2 = (axis + 1) % 3, (axis + 2) % 3
        for s in grid:
            for t in grid:
                for sign in (-1.0, 1.0):
                    p = c.copy()
                    p[axis] -= sign * 3.0
                    p[a1] += s
                    p[a2] += t
                    dd = np.zeros(3)
                    dd[axis] = sign
                    o.append(p)
                    d.append(dd)
    o, d = np.array(o), np.array(d)
    f, t, _, _ = assert_same_as_kernel(V, F, o, d)
    # every ray meets the cube's near face (on its boundary too): the watertight kernel hits it
    assert np.all(f >= 0)
    np.testing.assert_allclose(t, 2.5, rtol=1e-12)
    assert_agrees_with_reference(V, F, o, d)


@pytest.mark.parametrize("name", ["cow.obj", "fandisk.obj", "suzanne.obj"])
def test_real_mesh_agrees_with_reference(mesh_dir, name):
    m = trimesh.load(mesh_dir / name, process=False)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    rng = np.random.default_rng(11)
    o, d = hard_rays(V, F, rng, n_random=300)
    assert_agrees_with_reference(V, F, o, d)
    assert_agrees_with_reference(V + GEO_OFFSET, F, o + GEO_OFFSET, d)


def test_bunny_matches_kernel_brute_force(mesh_dir):
    """70k faces, 3000 rays: every face id and t as the brute force with the same kernel."""
    m = trimesh.load(mesh_dir / "stanford-bunny.obj", process=False)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    o, d = hard_rays(V, F, np.random.default_rng(5), n_random=1500)
    f, _, _, _ = assert_same_as_kernel(V, F, o, d)
    assert (f >= 0).mean() > 0.3


# ---------------------------------------------------------------------------------------------------
# Property tests: log-uniform scales, large offsets
# ---------------------------------------------------------------------------------------------------

@st.composite
def scenes(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    log_scale = draw(st.floats(-3.0, 4.0))
    log_offset = draw(st.floats(-3.0, 6.0))
    rng = np.random.default_rng(seed)
    scale = 10.0 ** log_scale
    offset = unit(rng.normal(size=3)) * 10.0 ** log_offset
    n_tri = int(rng.integers(1, 60))
    # random triangles clustered around a few centres, plus a small icosphere sharing edges
    centres = rng.normal(size=(3, 3))
    tri = centres[rng.integers(0, 3, n_tri)][:, None, :] + rng.normal(size=(n_tri, 3, 3)) * 0.3
    ico = trimesh.creation.icosphere(1)
    V = np.concatenate([tri.reshape(-1, 3), np.asarray(ico.vertices) * 0.5]) * scale + offset
    F = np.concatenate([np.arange(3 * n_tri).reshape(-1, 3), np.asarray(ico.faces) + 3 * n_tri]).astype(np.int32)
    return V, F, rng


@settings(max_examples=40, deadline=None, derandomize=True)
@given(scenes(), st.booleans())
def test_property_matches_kernel_and_reference(scene, cull_back):
    V, F, rng = scene
    o, d = hard_rays(V, F, rng, n_random=100)
    assert_agrees_with_reference(V, F, o, d, cull_back)


# ---------------------------------------------------------------------------------------------------
# cull_back semantics
# ---------------------------------------------------------------------------------------------------

def test_cull_back_hits_only_front_faces_and_matches_reference():
    V, F = ico_and_boxes()
    rng = np.random.default_rng(3)
    o, d = hard_rays(V, F, rng)
    f_all, t_all, _, _ = cast(V, F, o, d, cull_back=False)
    f_cull, t_cull, _, _ = cast(V, F, o, d, cull_back=True)
    hit = f_cull >= 0
    n = np.cross(V[F[f_cull[hit], 1]] - V[F[f_cull[hit], 0]], V[F[f_cull[hit], 2]] - V[F[f_cull[hit], 0]])
    assert np.all(np.einsum("ij,ij->i", n, d[hit]) < 0)  # front faces only (normal towards the origin)
    # culling never brings a hit nearer
    assert np.all(t_cull >= t_all)
    # rays from inside the sphere see only its back faces: culled, they leave it
    inside = np.linalg.norm(o, axis=1) < 0.9
    assert inside.sum() > 50
    ref = closest_hits(o, d, V, F, cull_back=True)
    assert np.array_equal(f_cull[inside] >= 0, ref.face_id[inside] >= 0)
    assert_agrees_with_reference(V, F, o, d, cull_back=True)


# ---------------------------------------------------------------------------------------------------
# Oracle 2: rays from one camera centre, bit for bit as the tile path
# ---------------------------------------------------------------------------------------------------

def _tile_and_bvh(V, F, eye, target, W=160, H=120, f_px=150.0, cull_back=False):
    K = np.array([[f_px, 0.0, (W - 1) / 2], [0.0, f_px, (H - 1) / 2 + 0.25], [0.0, 0.0, 1.0]])
    R = look_at(eye, target)
    face_ok = np.ones(len(F), bool)
    xy, cam, world = camera_rays(W, H, K, R)
    n = W * H
    tile_f, tile_t, _, _, _ = tiles.cast_camera(V - eye, F, face_ok, R, K, W, H, cull_back=cull_back)
    scat_f, scat_t, _, _, _ = tiles.cast_camera(V - eye, F, face_ok, R, K, W, H, xy=xy, valid=np.ones(n, bool),
                                                cull_back=cull_back)
    f, t, _, _ = BVH(V, F, face_ok).cast(np.broadcast_to(eye, (n, 3)).copy(), world, np.ones(n, bool), cull_back)
    return (tile_f, tile_t), (scat_f, scat_t), (f, t)


@pytest.mark.parametrize("offset", [np.zeros(3), GEO_OFFSET], ids=["origin", "georeferenced"])
@pytest.mark.parametrize("cull_back", [False, True], ids=["count", "cull"])
def test_camera_rays_bitwise_equal_to_tile_path(offset, cull_back):
    V, F = ico_and_boxes(offset)
    eye = offset + np.array([0.3, -3.5, 0.4])
    (tf, tt), (sf, st_), (f, t) = _tile_and_bvh(V, F, eye, offset + np.array([0.1, 0.0, -0.3]), cull_back=cull_back)
    assert (f >= 0).mean() > 0.2
    assert np.array_equal(f, tf) and np.array_equal(t, tt)
    assert np.array_equal(f, sf) and np.array_equal(t, st_)


@pytest.mark.parametrize("name", ["cow.obj", "spot.obj", "stanford-bunny.obj"])
def test_real_mesh_camera_rays_bitwise_equal_to_tile_path(mesh_dir, name):
    m = trimesh.load(mesh_dir / name, process=False)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre, size = 0.5 * (lo + hi), float((hi - lo).max())
    for k, direction in enumerate(([0.3, -1.0, 0.4], [-1.0, 0.2, 0.1])):
        eye = centre + unit(direction) * 1.6 * size
        (tf, tt), _, (f, t) = _tile_and_bvh(V, F, eye, centre, W=200, H=150, f_px=180.0)
        assert (f >= 0).mean() > 0.05
        assert np.array_equal(f, tf), f"{name} view {k}: {np.sum(f != tf)} face ids differ"
        assert np.array_equal(t, tt), f"{name} view {k}: {np.sum(t != tt)} depths differ"


# ---------------------------------------------------------------------------------------------------
# Structure, edge cases, pinned cases
# ---------------------------------------------------------------------------------------------------

def test_structure_is_conservative_and_complete(mesh_dir):
    """Every usable face is in exactly one leaf; every record's lane box contains everything below it
    (float32 boxes rounded outward, compared in float64); degenerate and non-finite faces are left out."""
    m = trimesh.load(mesh_dir / "cow.obj", process=False)
    V, F = np.asarray(m.vertices, np.float64) + GEO_OFFSET, np.asarray(m.faces, np.int32).copy()
    face_ok = np.ones(len(F), bool)
    face_ok[::17] = False
    F[5] = [0, 0, 1]  # degenerate, but marked ok: still a valid (never hit) face for the tree
    b = BVH(V, F, face_ok)
    L = bvh_mod.LEAF_WIDTH
    used = b.leaf_face >= 0
    assert sorted(b.leaf_face[used].tolist()) == np.flatnonzero(face_ok).tolist()
    # blocks: used lanes first, holding the face's exact vertices as ax[L] ay[L] .. cz[L]; unused lanes NaN
    tri = b.leaf_tri.reshape(-1, 9, L).transpose(0, 2, 1)  # (B, L, 9)
    assert np.all(np.diff(used.astype(int), axis=1) <= 0)
    assert np.array_equal(tri[used], V[F[b.leaf_face[used]]].reshape(-1, 9))
    assert np.all(np.isnan(tri[~used]))
    W = bvh_mod.WIDTH
    rec = b.records.astype(np.float64)
    refs = b.record_refs
    # gather, for every record lane, the blocks below it
    seen = np.zeros(len(b.leaf_face), int)

    child = refs[:, bvh_mod.CHILD:bvh_mod.CHILD + W]
    assert np.all(child >= 0) and np.all(refs[:, bvh_mod.CHILD + W:] == 0)
    ref_of, count_of = child >> bvh_mod.COUNT_BITS, child & bvh_mod.COUNT_MASK
    assert np.all(count_of <= bvh_mod.LEAF_WIDTH)

    def below(r, q):
        ref, cnt = ref_of[r, q], count_of[r, q]
        if cnt > 0:
            assert cnt == used[ref].sum()
            return [ref]
        out = []
        for qq in range(W):
            if rec[ref, qq] != np.inf:
                out += below(ref, qq)
        return out

    for r in range(len(rec)):
        for q in range(W):
            if rec[r, q] == np.inf:  # empty lane
                assert child[r, q] == 0
                continue
            blocks = below(r, q)
            if count_of[r, q] > 0:
                seen[blocks] += 1
            pts = tri[blocks][used[blocks]].reshape(-1, 3) - b.centre
            lo = rec[r, [q, W + q, 2 * W + q]]
            hi = rec[r, [3 * W + q, 4 * W + q, 5 * W + q]]
            assert np.all(pts >= lo) and np.all(pts <= hi)
    assert np.all(seen == 1)
    assert b.depth >= int(math.log2(used.sum() / bvh_mod.MAX_LEAF_SIZE))


def test_record_bounds_are_never_subnormal():
    """An icosphere has many coordinates exactly on the centre planes; rounded outward they would be
    float32 subnormals (-1.4e-45), which cost the float32 box test a microcode assist each. Bounds stay
    0 or normal, and still contain their faces."""
    m = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    assert (V == 0).any()
    b = BVH(V, F, np.ones(len(F), bool))
    W = bvh_mod.WIDTH
    bounds = b.records[:, :6 * W]
    finite = np.isfinite(bounds)
    assert not ((np.abs(bounds[finite]) < np.finfo(np.float32).tiny) & (bounds[finite] != 0)).any()
    lo = b.records[0, :3 * W].reshape(3, W).astype(np.float64)
    hi = b.records[0, 3 * W:6 * W].reshape(3, W).astype(np.float64)
    pts = V - b.centre
    used = np.isfinite(lo[0])
    assert np.all(pts.min(axis=0) >= lo[:, used].min(axis=1)) and np.all(pts.max(axis=0) <= hi[:, used].max(axis=1))
    o, d = hard_rays(V, F, np.random.default_rng(7), n_random=500)
    assert_same_as_kernel(V, F, o, d)


def test_degenerate_and_not_ok_faces_never_hit():
    V, F = box_mesh(np.full(3, -0.5), np.full(3, 0.5))
    face_ok = np.ones(len(F), bool)
    face_ok[:4] = False
    o = np.array([[-3.0, 0.1, 0.2], [0.1, -3.0, 0.2], [0.1, 0.2, -3.0], [3.0, 0.1, 0.2]])
    d = np.where(np.abs(o) > 1, -np.sign(o), 0.0)
    f, _, _, _ = assert_same_as_kernel(V, F, o, d, face_ok=face_ok)
    assert not np.isin(f, np.flatnonzero(~face_ok)).any()


def test_empty_and_tiny_meshes():
    V, F = box_mesh(np.zeros(3), np.ones(3))
    o = np.array([[0.5, 0.5, -2.0]])
    d = np.array([[0.0, 0.0, 1.0]])
    f, t, u, v = BVH(V, F, np.zeros(len(F), bool)).cast(o, d, np.ones(1, bool), False)
    assert f[0] == -1 and t[0] == np.inf and u[0] == 0 and v[0] == 0
    V1 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    F1 = np.array([[0, 1, 2]], np.int32)
    f, t, u, v = assert_same_as_kernel(V1, F1, np.array([[0.25, 0.25, 1.0], [2.0, 2.0, 1.0]]),
                                       np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]]))
    assert f.tolist() == [0, -1] and t[0] == 1.0


def test_rays_not_ok_and_zero_directions_never_hit():
    V, F = ico_and_boxes()
    rng = np.random.default_rng(1)
    o, d = hard_rays(V, F, rng)
    ok = rng.random(len(o)) < 0.7
    d[::13] = 0.0
    f, t, _, _ = assert_same_as_kernel(V, F, o, d, ok=ok)
    assert np.all(f[~ok] == -1) and np.all(np.isinf(t[~ok]))
    assert np.all(f[::13] == -1)


def test_order_of_work_does_not_change_results():
    """Large batches are cast in a sorted order (``SORT_MIN_RAYS``): the same rays in small batches, in
    the given order, give the same bits."""
    V, F = ico_and_boxes(GEO_OFFSET)
    rng = np.random.default_rng(9)
    o, d = hard_rays(V, F, rng, n_random=3000)
    assert len(o) >= bvh_mod.SORT_MIN_RAYS
    b = BVH(V, F, np.ones(len(F), bool))
    whole = b.cast(o, d, np.ones(len(o), bool), False)
    step = bvh_mod.SORT_MIN_RAYS // 4
    parts = [b.cast(o[s:s + step], d[s:s + step], np.ones(len(o[s:s + step]), bool), False)
             for s in range(0, len(o), step)]
    for k in range(4):
        assert np.array_equal(whole[k], np.concatenate([p[k] for p in parts]))


def test_batches_and_kept_scratch_rows_do_not_change_results(monkeypatch):
    """Casts of more than ``RAY_BATCH`` rays run batch by batch, each sorted on its own, and reuse the
    packed rows a previous cast left (larger or smaller): every variant gives the same bits as a fresh
    BVH casting all rays at once, including rays not ok in the middle."""
    V, F = ico_and_boxes(GEO_OFFSET)
    rng = np.random.default_rng(10)
    o, d = hard_rays(V, F, rng, n_random=9000)
    ok = rng.random(len(o)) > 0.1
    want = BVH(V, F, np.ones(len(F), bool)).cast(o, d, ok)
    b = BVH(V, F, np.ones(len(F), bool))
    b.cast(o[:50], d[:50], ok[:50])  # small scratch rows first: grown below
    monkeypatch.setattr(bvh_mod, "RAY_BATCH", bvh_mod.SORT_MIN_RAYS + 123)
    assert len(o) > 2 * bvh_mod.RAY_BATCH
    for got in (b.cast(o, d, ok), b.cast(o, d, ok)):
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
    monkeypatch.setattr(bvh_mod, "RAY_BATCH", 1 << 20)
    got = b.cast(o[:777], d[:777], ok[:777])  # rows kept from a larger cast
    for g, w in zip(got, want):
        assert np.array_equal(g, w[:777])


def _random_records(rng, n_rec, empty_every):
    W = bvh_mod.WIDTH
    recf, reci = bvh_mod.aligned_records(n_rec)
    lo = rng.normal(size=(n_rec, 3, W)).astype(np.float32)
    hi = (lo + rng.random((n_rec, 3, W))).astype(np.float32)
    recf[:, :3 * W] = lo.reshape(n_rec, -1)
    recf[:, 3 * W:6 * W] = hi.reshape(n_rec, -1)
    reci[:, bvh_mod.CHILD:bvh_mod.CHILD + W] = rng.integers(0, 1 << 28, size=(n_rec, W)) << 3 | \
        rng.integers(0, bvh_mod.LEAF_WIDTH + 1, size=(n_rec, W))
    reci[:, bvh_mod.CHILD + W:] = 0
    recf[::empty_every, :3 * W] = np.inf
    recf[::empty_every, 3 * W:6 * W] = -np.inf
    return recf, reci


@njit
def _push_both(recf, ref, on, of, nn, ff, j, t32, e, pad64, inv, t_lim, stack, sp, out32, out64):
    """``_box_push32`` and ``_box_push`` next to the box tests they extend (``_box_lanes32`` and
    ``_box_lanes``), on the same ray."""
    m32 = bvh_mod._box_lanes32(recf, ref, on[0], on[1], on[2], of[0], of[1], of[2], nn[0], nn[1], nn[2],
                               ff[0], ff[1], ff[2], j[0], j[1], j[2], t32, out32)
    near32, k32 = bvh_mod._box_push32(recf, ref, on[0], on[1], on[2], of[0], of[1], of[2], nn[0], nn[1],
                                      nn[2], ff[0], ff[1], ff[2], j[0], j[1], j[2], t32, stack, sp)
    m64 = bvh_mod._box_lanes(recf, ref, e[0] + pad64, e[1] + pad64, e[2] + pad64, e[0] - pad64, e[1] - pad64,
                             e[2] - pad64, inv[0], inv[1], inv[2], inv[0] >= 0.0, inv[1] >= 0.0, inv[2] >= 0.0,
                             t_lim, out64)
    near64, k64 = bvh_mod._box_push(recf, ref, e[0] + pad64, e[1] + pad64, e[2] + pad64, e[0] - pad64,
                                    e[1] - pad64, e[2] - pad64, inv[0], inv[1], inv[2], inv[0] >= 0.0,
                                    inv[1] >= 0.0, inv[2] >= 0.0, t_lim, stack, sp + bvh_mod.WIDTH)
    return m32, near32, k32, m64, near64, k64


def _keys_want(recf, reci, ref, mask, t_near32):
    """The definition of the pushed keys: ``bits(t_near) << 32 | child word`` of the hit lanes."""
    W = bvh_mod.WIDTH
    child = reci[ref, bvh_mod.CHILD:bvh_mod.CHILD + W].astype(np.int64)
    bits = np.asarray(t_near32, np.float32).view(np.uint32).astype(np.int64)
    hit = [(mask >> q) & 1 for q in range(W)]
    return sorted((int(bits[q]) << 32 | int(child[q]) for q in range(W) if hit[q]), reverse=True)


def test_push_sorts_the_hit_childrens_keys_onto_the_stack():
    """``_box_push32`` and ``_box_push`` hit the lanes their box tests hit and put exactly those lanes'
    keys on the stack, descending (nearest on top), with the nearest returned as well; the float64 test's
    t_near is rounded to float32 for the key, and every key's distance is >= +0 (so keys order as
    distances). Random boxes, rays aimed at them, pruning limits, empty records."""
    rng = np.random.default_rng(12)
    W = bvh_mod.WIDTH
    recf, reci = _random_records(rng, 64, 7)
    stack = np.full(64, -7, np.int64)
    out32, out64 = np.empty(W), np.empty(W)
    counts = np.zeros(W + 1, int)
    for i in range(4000):
        r = i % 64
        e = rng.normal(size=3) * 3.0
        if r % 7:  # aim at a lane's box
            q = rng.integers(0, W)
            target = 0.5 * (recf[r, [q, W + q, 2 * W + q]] + recf[r, [3 * W + q, 4 * W + q, 5 * W + q]])
            d = unit(target - e + 0.3 * rng.normal(size=3))
        else:
            d = unit(rng.normal(size=3))
        inv = np.array([bvh_mod._inv(x) for x in d])
        j = np.clip(inv, -bvh_mod.INV_MAX, bvh_mod.INV_MAX).astype(np.float32)
        s = inv >= 0
        on = np.where(s, np.arange(3) * W, (3 + np.arange(3)) * W)
        of = np.where(s, (3 + np.arange(3)) * W, np.arange(3) * W)
        pad32 = bvh_mod.BOX_PAD_REL32 * (np.linalg.norm(e) + 3.0)
        nn = (-(e + np.where(s, pad32, -pad32)) * j.astype(np.float64)).astype(np.float32)
        ff = (-(e - np.where(s, pad32, -pad32)) * j.astype(np.float64)).astype(np.float32)
        t_lim = np.inf if i % 3 else float(rng.uniform(0.5, 6.0))
        t32 = np.nextafter(np.float32(t_lim), np.float32(np.inf))
        sp = int(rng.integers(0, 20))
        m32, near32, k32, m64, near64, k64 = _push_both(recf, r, on, of, nn, ff, j, t32, e, 1e-12, inv, t_lim,
                                                        stack, sp, out32, out64)
        for mask, near, k, t_near, base in ((m32, near32, k32, out32, sp), (m64, near64, k64, out64, sp + W)):
            want = _keys_want(recf, reci, r, mask, t_near.astype(np.float32))
            assert k == len(want) == bin(mask).count("1")
            assert stack[base:base + k].tolist() == want
            if k:
                assert near == want[-1]
                assert not np.signbit(t_near[[q for q in range(W) if (mask >> q) & 1]]).any()  # not even -0
        counts[k32] += 1
    assert counts[0] > 100 and counts[1] > 100 and counts[2:].sum() > 100


@njit
def _box_lanes_both(recf, ref, clx, cly, clz, chx, chy, chz, ix, iy, iz, sx, sy, sz, t_lim, out1, out2):
    m1 = bvh_mod._box_lanes(recf, ref, clx, cly, clz, chx, chy, chz, ix, iy, iz, sx, sy, sz, t_lim, out1)
    m2 = bvh_mod._box_lanes_scalar(recf, ref, clx, cly, clz, chx, chy, chz, ix, iy, iz, sx, sy, sz, t_lim, out2)
    return m1, m2


def test_vector_box_test_matches_scalar_reference():
    """``_box_lanes`` (LLVM vector code) against its lane-by-lane definition, with infinite inverse
    directions, rays on planes (NaN) and empty lanes."""
    rng = np.random.default_rng(0)
    n_rec, W = 64, bvh_mod.WIDTH
    recf, _ = bvh_mod.aligned_records(n_rec)
    lo = rng.normal(size=(n_rec, 3, W))
    hi = lo + rng.random((n_rec, 3, W))
    recf[:, :3 * W] = lo.reshape(n_rec, -1)
    recf[:, 3 * W:6 * W] = hi.reshape(n_rec, -1)
    recf[::5, :3 * W] = np.inf
    recf[::5, 3 * W:6 * W] = -np.inf
    out1, out2 = np.empty(W), np.empty(W)
    for i in range(5000):
        r = i % n_rec
        e = rng.normal(size=3)
        if i % 7 == 0 and r % 5 != 0:
            e[0] = float(recf[r, 0])  # origin on a plane
        d = unit(rng.normal(size=3))
        d[rng.integers(0, 3)] *= 0.0 if i % 3 == 0 else 1.0
        inv = [bvh_mod._inv(x) for x in d]
        pad = 1e-12 * (1 + np.linalg.norm(e))
        t_lim = np.inf if i % 2 else float(rng.random() * 3)
        args = (recf, r, e[0] + pad, e[1] + pad, e[2] + pad, e[0] - pad, e[1] - pad, e[2] - pad,
                inv[0], inv[1], inv[2], inv[0] >= 0, inv[1] >= 0, inv[2] >= 0, t_lim)
        m1, m2 = _box_lanes_both(*args, out1, out2)
        assert m1 == m2
        assert np.array_equal(out1, out2, equal_nan=True)


@njit
def _box_both_precisions(recf, ref, e, d, pad32, pad64, t_lim, out32, out64):
    """The float32 test set up as ``_cast`` does (pad ``pad32``), and the float64 test with pad ``pad64``."""
    W = bvh_mod.WIDTH
    ix, iy, iz = bvh_mod._inv(d[0]), bvh_mod._inv(d[1]), bvh_mod._inv(d[2])
    inv = (ix, iy, iz)
    j = np.empty(3, np.float32)
    on = np.empty(3, np.int64)
    of = np.empty(3, np.int64)
    nn = np.empty(3, np.float32)
    ff = np.empty(3, np.float32)
    for k in range(3):
        s = inv[k] >= 0.0
        j[k] = np.float32(min(max(inv[k], -bvh_mod.INV_MAX), bvh_mod.INV_MAX))
        on[k] = k * W if s else (3 + k) * W
        of[k] = (3 + k) * W if s else k * W
        nn[k] = np.float32(-(e[k] + pad32 if s else e[k] - pad32) * np.float64(j[k]))
        ff[k] = np.float32(-(e[k] - pad32 if s else e[k] + pad32) * np.float64(j[k]))
    t32 = np.nextafter(np.float32(t_lim), np.float32(np.inf))
    m32 = bvh_mod._box_lanes32(recf, ref, on[0], on[1], on[2], of[0], of[1], of[2], nn[0], nn[1], nn[2],
                               ff[0], ff[1], ff[2], j[0], j[1], j[2], t32, out32)
    m64 = bvh_mod._box_lanes(recf, ref, e[0] + pad64, e[1] + pad64, e[2] + pad64, e[0] - pad64, e[1] - pad64,
                             e[2] - pad64, ix, iy, iz, ix >= 0.0, iy >= 0.0, iz >= 0.0, t_lim, out64)
    return m32, m64


def test_float32_box_test_is_conservative():
    """``_box_lanes32`` hits every box the float64 test hits without padding (so every box the ray
    meets), with an entry distance no larger, and no box the float64 test misses with 10x its pad
    (the padding is as small as stated). Random boxes and rays, with zero direction components, rays on
    box planes and grazing boxes, origins near and far (up to ``TAME_MAX``), and empty lanes."""
    rng = np.random.default_rng(1)
    n_rec, W = 64, bvh_mod.WIDTH
    recf, _ = bvh_mod.aligned_records(n_rec)
    lo = rng.normal(size=(n_rec, 3, W)).astype(np.float32)
    hi = (lo + rng.random((n_rec, 3, W))).astype(np.float32)
    recf[:, :3 * W] = lo.reshape(n_rec, -1)
    recf[:, 3 * W:6 * W] = hi.reshape(n_rec, -1)
    recf[::9, :3 * W] = np.inf
    recf[::9, 3 * W:6 * W] = -np.inf
    out32, out64 = np.empty(W), np.empty(W)
    half_diag = 3.0
    hits = 0
    for i in range(20000):
        r = i % n_rec
        scale = 10.0 ** rng.uniform(0, 14) if i % 4 == 0 else 3.0
        target = rng.normal(size=3)
        if r % 9:  # aim at a corner, an edge or a face of one lane's box: grazing and on-plane rays
            q = rng.integers(0, W)
            box_lo = recf[r, [q, W + q, 2 * W + q]].astype(np.float64)
            box_hi = recf[r, [3 * W + q, 4 * W + q, 5 * W + q]].astype(np.float64)
            pick = rng.integers(0, 3, size=3)
            target = np.where(pick == 0, box_lo, np.where(pick == 1, box_hi, 0.5 * (box_lo + box_hi)))
        d = unit(rng.normal(size=3))
        if i % 3 == 0:
            d[rng.integers(0, 3)] = 0.0
            d = unit(d)
        e = target - scale * d
        if i % 5 == 0 and r % 9:  # origin exactly on a box plane, moving within it
            e[0] = float(recf[r, 0])
            d[0] = 0.0
            d = unit(d)
        d_ray = np.linalg.norm(e) + half_diag
        assert d_ray <= bvh_mod.TAME_MAX
        t_lim = np.inf if i % 2 else float(scale * rng.uniform(0.5, 2.0))
        pad32 = bvh_mod.BOX_PAD_REL32 * d_ray
        m32, m_exact = _box_both_precisions(recf, r, e, d, pad32, 0.0, t_lim, out32, out64)
        tn_exact = out64.copy()
        _, m_wide = _box_both_precisions(recf, r, e, d, pad32, 10 * pad32, t_lim, out32.copy(), out64)
        for q in range(W):
            if (m_exact >> q) & 1:
                hits += 1
                assert (m32 >> q) & 1, (i, q)
                assert out32[q] <= tn_exact[q]
            if (m32 >> q) & 1:
                assert (m_wide >> q) & 1, (i, q)
    assert hits > 10000


@njit
def _leaf_both(tri, blk, o, d, cull_back, tuv, got, want):
    """Per lane: ``intersect_lanes`` + ``lane_hit`` (got) and the scalar ``intersect`` (want), (t, u, v)."""
    L = bvh_mod.LEAF_WIDTH
    mask = mt_lanes.intersect_lanes(tri, blk, o[0], o[1], o[2], d[0], d[1], d[2], cull_back, tuv)
    for q in range(L):
        got[q] = mt_lanes.lane_hit(tri, blk, q, mask, tuv, o[0], o[1], o[2], d[0], d[1], d[2], cull_back)
        want[q] = intersect(tri[blk, q] - o[0], tri[blk, L + q] - o[1], tri[blk, 2 * L + q] - o[2],
                            tri[blk, 3 * L + q] - o[0], tri[blk, 4 * L + q] - o[1], tri[blk, 5 * L + q] - o[2],
                            tri[blk, 6 * L + q] - o[0], tri[blk, 7 * L + q] - o[1], tri[blk, 8 * L + q] - o[2],
                            d[0], d[1], d[2], cull_back)


@pytest.mark.parametrize("cull_back", [False, True], ids=["count", "cull"])
def test_vector_leaf_test_is_the_scalar_kernel_bit_for_bit(cull_back):
    """``intersect_lanes`` (four faces at once) with its edge-band fallback gives, lane by lane, exactly
    ``mt.intersect``'s (t, u, v): random faces at the origin and georeferenced, rays through their
    interiors, through shared edges and vertices (the watertight band), grazing and parallel rays,
    slivers, and unused (NaN) lanes."""
    rng = np.random.default_rng(2)
    L = bvh_mod.LEAF_WIDTH
    n_blk = 400
    tri = np.full((n_blk, 9 * L), np.nan)
    for k in range(n_blk):
        offset = GEO_OFFSET if k % 2 else np.zeros(3)
        a = rng.normal(size=3)
        ring = a + rng.normal(size=(L + 1, 3))  # fan blocks: faces (a, ring[q], ring[q + 1]) share edges
        for q in range(L - (k % 3 == 0)):  # every third block has an unused lane
            if k % 4 == 1:
                v = np.array([a, ring[q], ring[q + 1]])
            else:
                v = np.array([a, a + rng.normal(size=3), a + rng.normal(size=3) * (1e-7 if k % 7 == 0 else 1.0)])
            for c_ in range(3):
                for ax in range(3):
                    tri[k, (3 * c_ + ax) * L + q] = v[c_, ax] + offset[ax]
    tuv = np.empty(3 * L)
    got = np.empty((L, 3))
    want = np.empty((L, 3))
    n_hits = n_band = 0
    for i in range(40000):
        k = i % n_blk
        q = rng.integers(0, L - (k % 3 == 0))
        v = tri[k].reshape(9, L)[:, q].reshape(3, 3)
        w = rng.dirichlet(np.ones(3)) if i % 3 else np.array([0.5, 0.5, 0.0])[rng.permutation(3)]
        if i % 11 == 0:
            w = np.array([1.0, 0.0, 0.0])[rng.permutation(3)]  # through a vertex
        p = w @ v
        d = unit(rng.normal(size=3))
        if i % 13 == 0:  # parallel to the face
            n = np.cross(v[1] - v[0], v[2] - v[0])
            d = unit(np.cross(n, rng.normal(size=3)))
        o = p - rng.uniform(0.1, 100.0) * d
        _leaf_both(tri, k, o, d, cull_back, tuv, got, want)
        assert np.array_equal(got, want, equal_nan=True), (i, got, want)
        n_hits += int(np.isfinite(got[:, 0]).sum())
        n_band += int((np.isfinite(got[:, 0]) & (np.minimum(np.minimum(got[:, 1], got[:, 2]),
                                                            1 - got[:, 1] - got[:, 2]) < 1e-7)).sum())
    assert n_hits > 10000 and n_band > 1000


def test_rays_from_beyond_tame_max_take_the_float64_box_test():
    """Origins so far away that the float32 box test would overflow (``D_ray > TAME_MAX``) still get
    every hit, bit for bit as the brute-force kernel."""
    V, F = box_mesh(np.full(3, -0.5), np.full(3, 0.5))
    rng = np.random.default_rng(3)
    d = unit(rng.normal(size=(500, 3)))
    o = -d * 1e16 + rng.uniform(-0.4, 0.4, size=(500, 3))  # rounded to ~2 units at 1e16: some miss
    assert np.linalg.norm(o, axis=1).min() > bvh_mod.TAME_MAX
    f, _, _, _ = assert_same_as_kernel(V, F, o, d)
    assert (f >= 0).mean() > 0.5


def test_non_unit_directions_and_tiny_scenes_take_the_float64_box_test():
    """Directions far from unit length (the float32 test's clamp argument needs |d| ~ 1; at 1e46 its
    inverse would round to 0) and scenes too small for float32 (pad below its subnormals) still get every
    hit, bit for bit as the brute-force kernel."""
    rng = np.random.default_rng(5)
    V, F = box_mesh(np.full(3, -0.5), np.full(3, 0.5))
    d = unit(rng.normal(size=(400, 3)))
    o = -3.0 * d + rng.uniform(-0.3, 0.3, size=(400, 3))
    want, _, _, _ = assert_same_as_kernel(V, F, o, d)
    assert (want >= 0).mean() > 0.9
    for scale in (1e-100, 1e-25, 0.5, 3.0, 1e46):
        f, _, _, _ = assert_same_as_kernel(V, F, o, d * scale)
        assert np.array_equal(f, want)
    tiny = 1e-42
    f, _, _, _ = assert_same_as_kernel(V * tiny, F, o * tiny, d)
    assert np.array_equal(f, want)


def test_pickled_bvh_casts_the_same():
    """A BVH that has lost its records' alignment (pickled, copied) casts as before, with both box tests
    (near rays: float32; rays from beyond TAME_MAX: float64)."""
    import pickle

    V, F = box_mesh(np.full(3, -0.5), np.full(3, 0.5))
    b = BVH(V, F, np.ones(len(F), bool))
    rng = np.random.default_rng(6)
    d = unit(rng.normal(size=(300, 3)))
    o = np.array([-3.0, -1e16])[np.arange(300) % 2, None] * d + rng.uniform(-0.3, 0.3, size=(300, 3))
    ok = np.ones(len(o), bool)
    want = b.cast(o, d, ok)
    for shift in range(1, 8):  # records at every 4-byte offset modulo 32
        raw = np.empty(b.records.nbytes + 64, np.uint8)
        off = (-raw.ctypes.data) % 32 + 4 * shift
        buf = raw[off:off + b.records.nbytes]
        buf[:] = b.records.view(np.uint8).reshape(-1)
        c = pickle.loads(pickle.dumps(b))
        c.records = buf.view(np.float32).reshape(b.records.shape)
        c.record_refs = buf.view(np.int32).reshape(b.records.shape)
        got = c.cast(o, d, ok)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)


class TestPinnedCases:
    """Rays that once exposed a fault, or sit exactly where a box test must be conservative."""

    def test_ray_in_the_plane_of_a_flat_mesh_with_zero_component(self):
        # a flat quad at z = 0; the ray lies in z = 0 (dz = 0) and meets the quad edge-on: M-T's det is 0
        V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
        F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
        f, _, _, _ = assert_same_as_kernel(V, F, np.array([[-1.0, 0.5, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
        assert f[0] == -1

    def test_ray_along_the_top_face_plane_hits_the_side(self):
        # the ray's y equals the box's hi_y: the leaf box of the -x face is met exactly at its edge
        V, F = box_mesh(np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]))
        f, t, _, _ = assert_same_as_kernel(V, F, np.array([[-2.0, 1.0, 0.5]]), np.array([[1.0, 0.0, 0.0]]))
        assert f[0] >= 0 and t[0] == 2.0

    def test_ray_through_a_corner_of_a_georeferenced_box(self):
        lo = GEO_OFFSET
        V, F = box_mesh(lo, lo + 1.0)
        o = lo - 1.0
        f, t, _, _ = assert_same_as_kernel(V, F, o[None], unit(np.ones((1, 3))))
        assert f[0] >= 0
        np.testing.assert_allclose(t[0], math.sqrt(3.0), rtol=1e-9)

    def test_shared_edge_on_the_centre_plane_from_far_away(self):
        """Two quads meeting at x = 0, the scene centre's plane, where the float32 outward rounding of
        the stored boxes adds nothing (the coordinate relative to the centre is 0). Rays from 1e2 to 1e5
        away aimed at the shared edge cross it within ~eps D of x = 0 on either side, and the kernel may
        accept either face: only the per-ray pad (``BOX_PAD_REL``) keeps both leaves. Without it, 1/3
        of these rays came out different from the brute force (some missed entirely)."""
        V = np.array([[-1.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 1.0],
                      [1.0, 0.0, -1.0], [1.0, 0.0, 1.0]])
        F = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]], np.int32)
        rng = np.random.default_rng(0)
        for dist in (1e2, 1e3, 1e4, 1e5):
            n = 2000
            target = np.stack([np.zeros(n), np.zeros(n), rng.uniform(-0.9, 0.9, n)], axis=1)
            o = unit(rng.normal(size=(n, 3)) * [0.3, 1.0, 0.3]) * dist
            o[:, 1] = np.abs(o[:, 1]) + 0.1 * dist
            f, _, _, _ = assert_same_as_kernel(V, F, o, unit(target - o))
            assert np.all(f >= 0)

    def test_origin_on_a_box_face_looking_along_it(self):
        # origin exactly in the plane x = 0 of the box, direction along +y: (plane - origin) * inf = NaN
        V, F = box_mesh(np.zeros(3), np.ones(3))
        V2 = np.concatenate([V, V + [0.0, 3.0, 0.0]])
        F2 = np.concatenate([F, F + len(V)]).astype(np.int32)
        f, _, _, _ = assert_same_as_kernel(V2, F2, np.array([[0.0, -1.0, 0.5]]), np.array([[0.0, 1.0, 0.0]]))
        assert f[0] >= 0


def test_casts_from_several_python_threads_at_once_give_the_bits_of_casts_one_by_one():
    """The traversal kernel releases the GIL, so Python threads can cast through one BVH at the same time;
    each cast keeps its own scratch rows (the BVH's lock), and every cast gives the bits of the same cast
    made alone."""
    from concurrent.futures import ThreadPoolExecutor

    V, F = ico_and_boxes(GEO_OFFSET)
    rng = np.random.default_rng(12)
    sets = [hard_rays(V, F, rng, n_random=6000) for _ in range(4)]
    b = BVH(V, F, np.ones(len(F), bool))
    alone = [b.cast(o, d, None, False) for o, d in sets]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(3):
            together = list(pool.map(lambda od: b.cast(od[0], od[1], None, False), sets))
            for x, y in zip(alone, together):
                for k in range(4):
                    assert np.array_equal(x[k], y[k])
    import pickle
    assert np.array_equal(pickle.loads(pickle.dumps(b)).cast(*sets[0], None, False)[0], alone[0][0])
