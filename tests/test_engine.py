"""The engine against its float64 reference, under offsets, at shared edges and vertices, and on bad geometry."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from calib import Camera
from visibility import Scene
from visibility.accel import tiles
from visibility.accel.binning import SUB_MAX, SUB_PIXELS, sub_index
from visibility.accel.views import scattered_pixels
from visibility.kernels import cases, mt
from visibility.kernels.reference import closest_hits, mt_all_pairs
from helpers import TIE_REL, pinhole, plain_barycentrics, unit_mesh


CLOSED_MESHES = ["cow.obj", "fandisk.obj", "homer.obj", "nefertiti.obj", "rocker-arm.obj"]
GEO_OFFSET = np.array([5e5, 5e6, 100.0])


def toy_scene():
    sphere = trimesh.creation.icosphere(3)
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    box.apply_translation((0.3, 0.2, -0.9))
    m = trimesh.util.concatenate([sphere, box])
    return np.asarray(m.vertices), np.asarray(m.faces)


def assert_matches_reference(scene, camera, backface="count"):
    """Engine vs brute force on every pixel: >= 99.99% same face id; every difference a tie or an edge ray."""
    hits = scene.cast(camera, backface=backface)
    origins, dirs, valid = camera.pixel_rays()
    v, f = scene.mesh.vertices, scene.mesh.faces
    ref = closest_hits(origins[valid], dirs[valid], v, f, cull_back=(backface == "cull"))
    ours = hits.face_id.ravel()[valid]
    same = ours == ref.face_id
    assert same.mean() >= 0.9999, f"face-id agreement {same.mean():.6f}"
    both = same & (ours >= 0)
    np.testing.assert_allclose(hits.t.ravel()[valid][both], ref.t[both], rtol=1e-12)
    for k in np.nonzero(~same)[0]:
        fo, fr = ours[k], ref.face_id[k]
        o, d = origins[valid][k:k + 1], dirs[valid][k:k + 1]
        if fo >= 0 and fr >= 0:
            assert abs(hits.t.ravel()[valid][k] - ref.t[k]) <= TIE_REL * ref.t[k]
        else:
            # one side missed: the ray must run within the watertight band of the face the other reported
            face = fo if fo >= 0 else fr
            _, u, w = plain_barycentrics(o[0], d[0], v[f[face]])
            assert min(u, w, 1 - u - w) <= 10 * mt.EDGE_BAND
    assert np.all(hits.face_id.ravel()[~valid] == -1)
    return hits


# ----------------------------------------------------------------------------- reference agreement
def test_toy_scene_matches_reference():
    v, f = toy_scene()
    cam = pinhole(160, 120).look_at((0.4, -3.5, 0.6), (0, 0, -0.2))
    hits = assert_matches_reference(Scene((v, f)), cam)
    assert 0.2 < hits.mask.mean() < 0.8


@pytest.mark.parametrize("name", ["suzanne.obj", "cow.obj", "teapot.obj"])
@pytest.mark.parametrize("backface", ["count", "cull"])
def test_real_meshes_match_reference(mesh_dir, name, backface):
    v, f = unit_mesh(mesh_dir / name)
    cam = pinhole(64, 48).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    assert_matches_reference(Scene((v, f)), cam, backface)


def test_distorted_camera_matches_reference(mesh_dir):
    v, f = unit_mesh(mesh_dir / "cow.obj")
    # OpenCV's own sample calibration (../shared/data/calib/opencv_sample_out_camera_data.yml), scaled by 0.15
    s = 0.15
    K = [[657.46697810243404 * s, 0, 319.5 * s], [0, 657.46697810243404 * s, 239.5 * s], [0, 0, 1]]
    dist = [-0.41802327018241026, 0.50715243805833121, 0, 0, -0.57843596847939704]
    cam = Camera(K, dist, "opencv", 96, 72).look_at((0.3, -1.3, 0.3), (0, 0, 0))
    hits = assert_matches_reference(Scene((v, f)), cam)
    assert hits.stats["path"] == "tiles/distorted"


def test_hits_fields_are_consistent():
    v, f = toy_scene()
    cam = pinhole(80, 60).look_at((0.4, -3.5, 0.6), (0, 0, -0.2))
    hits = Scene((v, f)).cast(cam)
    assert hits.face_id.dtype == np.int32 and hits.face_id.shape == (60, 80)
    assert hits.depth.dtype == np.float32 and hits.bary.dtype == np.float32 and hits.bary.shape == (60, 80, 2)
    miss = ~hits.mask
    assert np.all(hits.depth[miss] == 0) and np.all(hits.bary[miss] == 0) and np.all(np.isinf(hits.t[miss]))
    # the hit point rebuilt from (u, v) on its face projects back to the pixel, at the reported z-depth
    jj, ii = np.nonzero(hits.mask)
    fid = hits.face_id[jj, ii]
    tri = v[f[fid]]
    u, w = hits.bary[jj, ii, 0].astype(float), hits.bary[jj, ii, 1].astype(float)
    P = (1 - u - w)[:, None] * tri[:, 0] + u[:, None] * tri[:, 1] + w[:, None] * tri[:, 2]
    px, front = cam.project(P)
    assert front.all()
    assert np.abs(px - np.stack([ii, jj], 1)).max() < 1e-3
    z = (P @ cam.R.T + cam.t)[:, 2]
    np.testing.assert_allclose(hits.depth[jj, ii], z, rtol=1e-5)
    counts = np.bincount(fid, minlength=len(f))
    np.testing.assert_array_equal(hits.visible_faces, np.nonzero(counts)[0])
    np.testing.assert_array_equal(hits.pixel_count, counts[counts > 0])


# ------------------------------------------------------------------------------------- offsets
def test_georeferenced_offset_gives_same_face_ids(mesh_dir):
    v, f = unit_mesh(mesh_dir / "stanford-bunny.obj", size=50.0)
    cam = pinhole(320, 240).look_at((20.0, -80.0, 15.0), (0, 0, 0))
    near = Scene((v, f)).cast(cam)
    far_cam = cam.look_at(np.array([20.0, -80.0, 15.0]) + GEO_OFFSET, GEO_OFFSET)
    far = Scene((v + GEO_OFFSET, f)).cast(far_cam)
    assert near.mask.mean() > 0.2
    same = near.face_id == far.face_id
    assert same.mean() >= 0.9999, f"{same.mean():.6f}"
    both = near.mask & far.mask
    np.testing.assert_allclose(near.depth[both], far.depth[both], rtol=1e-6)


# ---------------------------------------------------------------------------------- watertight
def edge_and_vertex_targets(v, f, origin, points_per_edge, rng):
    """Edge points and vertices a ray from ``origin`` must cross (``visibility.kernels.cases``)."""
    return cases.edge_and_vertex_targets(v, f, origin, points_per_edge, rng)[0]


@pytest.mark.parametrize("offset", [np.zeros(3), GEO_OFFSET], ids=["origin", "georeferenced"])
def test_watertight_at_shared_edges_and_vertices(mesh_dir, offset):
    rng = np.random.default_rng(7)
    total = 0
    for name in CLOSED_MESHES:
        v, f = unit_mesh(mesh_dir / name)
        v = v + offset
        scene = Scene((v, f))
        for view in range(3):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            centre = offset + 2.5 * direction
            targets = edge_and_vertex_targets(v, f, centre, 4, rng)
            # (1) one centre of projection: the tile path, rays through the targets
            cam = pinhole(64, 64).look_at(centre, offset)
            p_cam = (targets - cam.center) @ cam.R.T
            xy = p_cam[:, :2] / p_cam[:, 2:3]
            n = len(xy)
            face_id, t, _, _, _ = tiles.cast_camera(scene.mesh.relative_to(cam.center), scene.mesh.faces,
                                                    scene.face_ok, cam.R, cam.K, n, 1, xy, np.ones(n, bool))
            dist = np.linalg.norm(targets - cam.center, axis=1)
            # targets are rounded to their coordinates' float64 grid (1e-9 at 5e6), and a grazing ray turns
            # that sideways error into up to ~1e-7 of depth: the hit may lie that far beyond the target
            slack = 1e-6 * dist
            assert np.all(face_id >= 0), f"{name}: {np.sum(face_id < 0)} of {n} edge/vertex rays leak (tiles)"
            assert np.all(t <= dist + slack), f"{name}: hit beyond the crossing point"
            # (2) arbitrary origins: the BVH path, each ray from its own point outside
            o = targets + (centre - targets) * rng.uniform(0.5, 1.0, size=(n, 1))
            hits = scene.cast_rays(o, targets - o)
            dist_o = np.linalg.norm(targets - o, axis=1)
            assert np.all(hits.face_id >= 0), f"{name}: {np.sum(hits.face_id < 0)} of {n} rays leak (bvh)"
            assert np.all(hits.t <= dist_o + slack)
            # most rays are not occluded before the crossing: their hit is at the crossing itself
            at_target = np.abs(t - dist) <= slack
            assert at_target.mean() > 0.5
            total += n
    assert total >= 1_000_000, total


def test_no_two_faces_report_different_depths_at_an_edge(mesh_dir):
    """A ray through a shared edge point hits both incident faces at the same depth (within TIE_REL)."""
    rng = np.random.default_rng(3)
    v, f = unit_mesh(mesh_dir / "cow.obj")
    v = v + GEO_OFFSET
    centre = GEO_OFFSET + np.array([0.4, -2.2, 0.7])
    targets = edge_and_vertex_targets(v, f, centre, 1, rng)[:3000]
    d = targets - centre
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_all, _, _ = mt_all_pairs(np.broadcast_to(centre, d.shape).copy(), d, v[f])
    dist = np.linalg.norm(targets - centre, axis=1)
    near = np.abs(t_all - dist[:, None]) <= 1e-6 * dist[:, None]
    depths = np.where(near, t_all, np.nan)
    spread = np.nanmax(depths, axis=1) - np.nanmin(depths, axis=1)
    ok = np.isfinite(spread)
    assert np.all(spread[ok] <= TIE_REL * dist[ok])


# ------------------------------------------------------------------------ back faces and bad geometry
def test_backface_modes_on_open_and_closed_surfaces():
    sphere = trimesh.creation.icosphere(3)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    outside = pinhole(64, 48).look_at((0, -4, 0), (0, 0, 0))
    s = Scene((v, f))
    a, b = s.cast(outside, "count"), s.cast(outside, "cull")
    np.testing.assert_array_equal(a.face_id, b.face_id)  # from outside the nearest faces are front faces
    inside = pinhole(64, 48, 0.4).look_at((0, 0, 0), (0, 1, 0))
    seen = s.cast(inside, "count")
    assert seen.mask.all(), "a camera inside a closed mesh sees its inside everywhere"
    np.testing.assert_allclose(seen.t[seen.mask], 1.0, atol=0.02)
    assert not s.cast(inside, "cull").mask.any()


def test_mesh_behind_or_outside_camera_gives_empty_result():
    v, f = toy_scene()
    cam = pinhole(64, 48).look_at((0, -4, 0), (0, -8, 0))  # looking away
    hits = Scene((v, f)).cast(cam)
    assert not hits.mask.any() and hits.visible_faces.size == 0 and hits.pixel_count.size == 0
    cam = pinhole(64, 48).look_at((0, -4, 0), (0, -4, 5))  # looking up, mesh outside the image
    assert not Scene((v, f)).cast(cam).mask.any()


def test_faces_crossing_the_camera_plane():
    """A vertex behind the camera: the part in front is still seen exactly (reference agreement)."""
    v, f = cases.faces_around_origin(np.random.default_rng(1))
    cam = pinhole(64, 48, 0.5).look_at((0, 0, 0), (0, 1, 0))
    s = Scene((v, f))
    hits = assert_matches_reference(s, cam)
    assert hits.mask.any()


def test_degenerate_faces_are_skipped_and_counted():
    v, f = toy_scene()
    extra_v = np.array([[0, -1.5, 0], [0, -1.5, 0], [0.2, -1.5, 0.2], [0.1, -1.5, 0.1]], float)
    v2 = np.concatenate([v, extra_v])
    n = len(v)
    f2 = np.concatenate([f, [[n, n + 1, n + 2], [n, n + 2, n + 3], [n, n, n]]])  # repeated, collinear, point
    s = Scene((v2, f2))
    assert s.mesh.n_degenerate == 3
    cam = pinhole(64, 48).look_at((0.4, -3.5, 0.6), (0, 0, -0.2))
    hits = s.cast(cam)
    assert hits.stats["degenerate_faces"] == 3
    assert not np.isin(hits.visible_faces, [len(f), len(f) + 1, len(f) + 2]).any()
    np.testing.assert_array_equal(hits.face_id, Scene((v, f)).cast(cam).face_id)


def test_invalid_rays_never_hit():
    v, f = toy_scene()
    scene = Scene((v, f))
    o = np.array([[0, -4.0, 0], [0, -4.0, 0], [np.nan, 0, 0]])
    d = np.array([[0, 1.0, 0], [0, 0, 0], [0, 1.0, 0]])
    hits = scene.cast_rays(o, d)
    assert hits.face_id[0] >= 0 and hits.face_id[1] == -1 and hits.face_id[2] == -1


def test_directions_of_any_finite_length_give_the_unit_ray_hits():
    """Lengths from 1e-300 to 1e300 (squares that underflow or overflow) hit as the unit ray does; a
    direction within 1e-12 of unit length is used as given (the same bits as ``Scene.cast``)."""
    v, f = toy_scene()
    scene = Scene((v, f))
    rng = np.random.default_rng(4)
    o = np.tile([[0.05, -4.0, 0.02]], (200, 1))
    d = np.column_stack([rng.normal(0, 0.05, 200), np.ones(200), rng.normal(0, 0.05, 200)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    want = scene.cast_rays(o, d)
    assert (want.face_id >= 0).mean() > 0.5
    for scale in (1e-300, 1e-160, 1e-3, 7.0, 1e160, 1e300):
        got = scene.cast_rays(o, d * scale)
        np.testing.assert_array_equal(got.face_id, want.face_id)
        np.testing.assert_allclose(got.t[got.face_id >= 0], want.t[want.face_id >= 0], rtol=1e-14)
    from visibility.accel.bvh import unit_rays

    nearly = d * (1 + 5e-13)
    unit, ok = unit_rays(o, nearly)
    assert ok.all() and np.array_equal(unit, nearly)
    unit, ok = unit_rays(o, d * 1e300)
    assert ok.all() and np.abs(np.linalg.norm(unit, axis=1) - 1).max() < 1e-15


# ----------------------------------------------------- the watertight rule itself, where plain M-T leaks
@njit(cache=True)
def _engine_hits(a, b, c, d):
    """The engine's kernel on (N,) independent (ray from the origin, triangle) pairs: hit or not."""
    out = np.zeros(len(a), np.bool_)
    for k in range(len(a)):
        t, _, _ = mt.intersect(a[k, 0], a[k, 1], a[k, 2], b[k, 0], b[k, 1], b[k, 2], c[k, 0], c[k, 1], c[k, 2],
                               d[k, 0], d[k, 1], d[k, 2], False)
        out[k] = t < np.inf
    return out


def _plain_mt_hits(a, b, c, d):
    """Plain float64 Möller–Trumbore, inclusive, no fallback (what the engine would be without its rule)."""
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("ij,ij->i", -a, p) / det
        q = np.cross(-a, e1)
        v = np.einsum("ij,ij->i", d, q) / det
        t = np.einsum("ij,ij->i", e2, q) / det
    return (det != 0) & (t > 0) & (u >= 0) & (v >= 0) & (u + v <= 1)


def test_watertight_rule_closes_shared_edges_where_plain_mt_leaks():
    rng = np.random.default_rng(2026)
    a, b, c, dd, d = cases.shared_edges(rng, 200_000)
    plain = _plain_mt_hits(a, b, c, d) | _plain_mt_hits(b, a, dd, d)
    engine = _engine_hits(a, b, c, d) | _engine_hits(b, a, dd, d)
    assert (~plain).sum() > 100, "the case must be hard: plain M-T leaks on some of these rays"
    assert engine.all(), f"{(~engine).sum()} of {len(d)} rays leak through shared edges"


def test_watertight_rule_closes_vertex_fans():
    """Rays exactly through the centre vertex of a random fan of 3..9 faces seen from one side
    (``cases.vertex_fans``); a ray leaks when no face of its fan hits."""
    rng = np.random.default_rng(11)
    a, b, c, d, fan = cases.vertex_fans(rng, 4000)
    _, fan = np.unique(fan, return_inverse=True)  # a fan that found no valid shape is left out
    total = int(fan.max()) + 1
    hit_plain = np.zeros(total, bool)
    hit_engine = np.zeros(total, bool)
    np.logical_or.at(hit_plain, fan, _plain_mt_hits(a, b, c, d))
    np.logical_or.at(hit_engine, fan, _engine_hits(a, b, c, d))
    leaks_plain = int((~hit_plain).sum())
    leaks_engine = int((~hit_engine).sum())
    assert total > 1000
    assert leaks_plain > 0, "the case must be hard: plain M-T leaks at some of these vertices"
    assert leaks_engine == 0, f"{leaks_engine} of {total} rays through fan vertices leak"


# ------------------------------------------------------------------ a scattered view's cells and sub-cells
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 3000), crowd=st.floats(0.0, 1.0),
       box=st.tuples(st.floats(-0.2, 1.2), st.floats(-0.2, 1.2), st.floats(-0.2, 1.2), st.floats(-0.2, 1.2)))
def test_subcells_hold_their_pixels_and_every_box_finds_its_pixels(seed, n, crowd, box):
    """Every pixel lies in its cell and sub-cell, a cell's sub-cells are row-major runs of its pixels,
    and the sub-cell rows a box's range selects (as the scattered loop takes it) hold every pixel inside
    the box, for evenly spread pixels and for pixels crowded into a corner (a fisheye's rim)."""
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    k = int(crowd * n)
    xy[:k] = 0.3 + 1e-3 * rng.random((k, 2))  # crowded: many pixels in one cell
    valid = rng.random(n) > 0.1
    sp = scattered_pixels(xy, valid, np.array([[200.0, 0.0, 10.0], [0.0, 200.0, 20.0], [0.0, 0.0, 1.0]]))
    if not valid.any():
        return
    uv = sp.pix_uv
    assert sorted(sp.pix_list.tolist()) == np.flatnonzero(sp.good).tolist()
    u0, u1 = sorted((10.0 + 200.0 * box[0], 10.0 + 200.0 * box[1]))
    v0, v1 = sorted((20.0 + 200.0 * box[2], 20.0 + 200.0 * box[3]))
    for c in range(sp.nx * sp.ny):
        s = int(sp.cell_sub[c])
        assert s == 1 or (s <= SUB_MAX and sp.pix_start[c + 1] - sp.pix_start[c] > SUB_PIXELS * (s // 2) ** 2)
        ci, cj = c % sp.nx, c // sp.nx
        sub = sp.cell / s
        for sj in range(s):
            for si in range(s):
                k0 = sp.sub_base[c] + sj * s + si
                for p in sp.pix_list[sp.sub_start[k0]:sp.sub_start[k0 + 1]]:
                    assert min(int(np.floor((uv[p, 0] - sp.x0) / sp.cell)), sp.nx - 1) == ci
                    assert min(int(np.floor((uv[p, 1] - sp.y0) / sp.cell)), sp.ny - 1) == cj
                    assert sub_index(uv[p, 0], sp.x0, sub, ci * s, s) == si
                    assert sub_index(uv[p, 1], sp.y0, sub, cj * s, s) == sj
        # the pixels the loop visits for the box, against those inside it
        i0, i1 = sub_index(u0, sp.x0, sub, ci * s, s), sub_index(u1, sp.x0, sub, ci * s, s)
        j0, j1 = sub_index(v0, sp.y0, sub, cj * s, s), sub_index(v1, sp.y0, sub, cj * s, s)
        seen = set()
        for sj in range(j0, j1 + 1):
            row = sp.sub_base[c] + sj * s
            seen.update(sp.pix_list[sp.sub_start[row + i0]:sp.sub_start[row + i1 + 1]].tolist())
        mine = sp.pix_list[sp.pix_start[c]:sp.pix_start[c + 1]]
        inside = {int(p) for p in mine if u0 <= uv[p, 0] <= u1 and v0 <= uv[p, 1] <= v1}
        assert inside <= seen


def _shuffled_cell(zmin, seed):
    """A cell's face list for depth bounds ``zmin``: the faces shuffled, between foreign entries (-7) that a
    sort must not touch; and an output list one longer than the cell."""
    zmin = np.asarray(zmin, dtype=np.float64)
    n = len(zmin)
    rng = np.random.default_rng(seed)
    cell_faces = np.concatenate([np.full(3, -7), rng.permutation(n), np.full(2, -7)]).astype(np.int32)
    return zmin, n, cell_faces, np.full(n + 1, -1, np.int32)


@settings(max_examples=80, deadline=None)
@given(zmin=st.lists(st.sampled_from([0.0, 0.5, 1.0, 2.0, 1e-300, 3.0]) | st.floats(0.0, 1e6), min_size=0,
                     max_size=2 * tiles.TILE_INSERTION_MAX),
       seed=st.integers(0, 2**31 - 1))
def test_tile_sort_is_nearest_first_on_both_sides_of_the_insertion_limit(zmin, seed):
    """``_sort_tile`` lists a tile's faces as a permutation, by ascending depth bound, with those bounds
    beside them (the tile's early out reads them), whether it takes the insertion sort or the merge sort."""
    zmin, n, cell_faces, lst = _shuffled_cell(zmin, seed)
    lst_zmin = np.full(n + 1, np.nan)
    got = tiles._sort_tile(cell_faces, 3, 3 + n, zmin, lst, lst_zmin)
    assert got == n
    assert sorted(lst[:n].tolist()) == list(range(n))
    assert np.all(np.diff(zmin[lst[:n]]) >= 0.0)
    assert np.array_equal(lst_zmin[:n], zmin[lst[:n]])


@settings(max_examples=80, deadline=None)
@given(zmin=st.lists(st.sampled_from([0.0, 0.5, 0.75, 1.0, 1.4999999999999998, 1.5, 2.0, 1e-300, 3.0])
                     | st.floats(0.0, 1e6), min_size=0, max_size=3 * tiles.SORT_INSERTION_MAX),
       seed=st.integers(0, 2**31 - 1))
def test_scattered_cell_sort_is_by_depth_bucket_and_stable_on_both_sides_of_the_insertion_limit(zmin, seed):
    """``_sort_by_bucket`` lists a cell's faces as a permutation, by ascending ``depth_bucket``, and in their
    listed order within a bucket, whether it takes the insertion sort or the merge sort; ``depth_bucket`` is
    non-decreasing in the depth and splits each octave into ``DEPTH_BUCKETS_PER_OCTAVE`` equal steps."""
    zmin, n, cell_faces, lst = _shuffled_cell(zmin, seed)
    keys = np.empty(n + 1, np.int64)
    got = tiles._sort_by_bucket(cell_faces, 3, 3 + n, zmin, lst, keys)
    assert got == n
    assert sorted(lst[:n].tolist()) == list(range(n))
    bucket = np.array([tiles.depth_bucket(z) for z in zmin], dtype=np.int64)
    b = bucket[lst[:n]]
    assert np.all(np.diff(b) >= 0)
    listed_at = np.argsort(cell_faces[3:3 + n])  # position of each face in the cell's list
    for k in range(n - 1):
        if b[k] == b[k + 1]:
            assert listed_at[lst[k]] < listed_at[lst[k + 1]]
    z = np.sort(zmin)
    assert np.all(np.diff([tiles.depth_bucket(x) for x in z]) >= 0)


@settings(max_examples=60, deadline=None)
@given(keys=st.lists(st.integers(-3, 40), min_size=0, max_size=1500), insertion_max=st.sampled_from([0, 5, 48, 256]),
       as_float=st.booleans())
def test_listed_sort_is_numpys_stable_argsort(keys, insertion_max, as_float):
    """``_sort_listed`` puts a list and its keys in the order of numpy's stable argsort of the keys, through
    insertion alone or through the merges of any number of runs (odd and even pass counts)."""
    keys = np.array(keys, dtype=np.float64 if as_float else np.int64)
    n = len(keys)
    lst = np.arange(100, 100 + n + 2, dtype=np.int32)
    work_keys = np.concatenate([keys, np.zeros(2, keys.dtype)])
    expect = np.argsort(keys, kind="stable")
    tiles._sort_listed(lst, work_keys, n, insertion_max)
    assert np.array_equal(lst[:n], 100 + expect)
    assert np.array_equal(work_keys[:n], keys[expect])
    assert lst[n:].tolist() == [100 + n, 101 + n]  # beyond n untouched


def test_depth_bucket_steps():
    """Buckets of 2^(e-1) <= z < 2^e: DEPTH_BUCKETS_PER_OCTAVE equal steps, exact at their edges."""
    q = tiles.DEPTH_BUCKETS_PER_OCTAVE
    assert q == 2
    assert tiles.depth_bucket(1.0) == tiles.depth_bucket(1.4999999999999998)
    assert tiles.depth_bucket(1.5) == tiles.depth_bucket(1.0) + 1
    assert tiles.depth_bucket(2.0) == tiles.depth_bucket(1.0) + 2
    assert tiles.depth_bucket(0.75) == tiles.depth_bucket(1.0) - 1
    lowest = tiles.depth_bucket(0.0)
    assert lowest == tiles.depth_bucket(-1.0) == tiles.depth_bucket(np.nan) < tiles.depth_bucket(1e-300)


# ------------------------------------------- the kernel's accept test without branches, against its steps
@njit(cache=True)
def _intersect_step_by_step(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz, cull_back):
    """``mt.intersect`` as it was written before its accept test became one expression: each test its own
    branch, in the order of the numeric policy. The kernel must give these bits for every input."""
    det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz = mt.mt_det(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
    if not (det > 0.0 or det < 0.0):
        return np.inf, 0.0, 0.0
    if cull_back and det < 0.0:
        return np.inf, 0.0, 0.0
    t, u, v = mt.mt_solve(ax, ay, az, dx, dy, dz, 1.0 / det, e1x, e1y, e1z, e2x, e2y, e2z, px, py, pz)
    if not (t > 0.0):
        return np.inf, 0.0, 0.0
    w = 1.0 - u - v
    if u < -mt.EDGE_BAND or v < -mt.EDGE_BAND or w < -mt.EDGE_BAND:
        return np.inf, 0.0, 0.0
    if u < mt.EDGE_BAND or v < mt.EDGE_BAND or w < mt.EDGE_BAND:
        inside, wa, wb, wc, s = mt.watertight_inside(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz)
        if not inside:
            return np.inf, 0.0, 0.0
        if cull_back and s < 0.0:
            return np.inf, 0.0, 0.0
        u = wb / s
        v = wc / s
    return t, u, v


@njit(cache=True)
def _both_kernels(p, cull_back):
    out = np.empty((p.shape[0], 6))
    for k in range(p.shape[0]):
        q = p[k]
        out[k, 0:3] = mt.intersect(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11],
                                   cull_back)
        out[k, 3:6] = _intersect_step_by_step(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10],
                                              q[11], cull_back)
    return out


_special = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, np.inf, -np.inf, np.nan, 1e-8, 0.5])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(st.one_of(st.floats(-10, 10), _special), min_size=12, max_size=12), min_size=1,
                max_size=40), st.booleans(), st.integers(0, 3))
def test_kernel_accept_test_is_the_step_by_step_rule_bit_for_bit(rows, cull_back, shape):
    """Random, degenerate and non-finite inputs, and near-edge rays (the ray aimed at a point on an edge,
    nudged): the same (t, u, v) bits, misses included."""
    p = np.array(rows, dtype=np.float64)
    if shape:  # aim each ray at a point of an edge, so that the watertight branch runs
        s = np.linspace(0.0, 1.0, len(p))
        a, b, c = p[:, 0:3], p[:, 3:6], p[:, 6:9]
        edge = (a, b, c)[shape - 1]
        with np.errstate(all="ignore"):
            target = edge + s[:, None] * ((b, c, a)[shape - 1] - edge) + 1e-9 * np.nan_to_num(p[:, 9:12])
            p[:, 9:12] = target / np.linalg.norm(target, axis=1, keepdims=True)
    out = _both_kernels(p, cull_back)
    assert np.array_equal(out[:, 0:3], out[:, 3:6], equal_nan=True)
