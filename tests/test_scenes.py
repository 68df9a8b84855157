"""Every kind of scene, small: the per-camera paths (tiles, BVH) against each other, bit for bit, and
against the float64 brute force; the cases a frustum clip can get wrong; the rule that picks the path.

The scenes are the zoo's (``visibility.zoo``) at sizes CI can afford: an object in front, the camera inside a
closed mesh, a furnished room, an object on a large ground, a street canyon, a terrain seen nadir and
obliquely, a dense mesh seen whole and in close-up, and the room and the inside view through real
distortions (the OpenCV sample calibration and the fox frames').
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import calib
from calib import Camera
from helpers import assert_matches_reference, assert_paths_agree, pinhole, unit_mesh
from visibility import Scene, zoo
from visibility.accel import central, frustum, views


def _scaled_distortion(calib_dir, name, width):
    """A real calibration's intrinsics and distortion, scaled to ``width`` pixels across."""
    cam = calib.load_cameras(calib_dir / name)[0]
    return cam.scaled(width / cam.width)


@pytest.fixture(scope="module")
def furniture(mesh_dir):
    return [unit_mesh(mesh_dir / "cow.obj"), unit_mesh(mesh_dir / "teapot.obj")]


def _small(camera, width=72):
    return camera.scaled(width / camera.width)


# ---------------------------------------------------------------------------------------- the zoo
def _zoo_scene(kind, mesh_dir, furniture):
    cow = unit_mesh(mesh_dir / "cow.obj")
    if kind == "object":
        return zoo.object_in_front("cow", *cow)
    if kind == "inside":
        return zoo.inside_mesh("inside homer", *unit_mesh(mesh_dir / "homer.obj"), eye=(0.0, 0.0, 0.05))
    if kind == "room":
        return zoo.room(furniture, cells=8)
    if kind == "ground":
        return zoo.object_on_ground(*cow, cells=24)
    if kind == "street":
        return zoo.street(n_blocks=3, cells=3)
    if kind == "terrain":
        return zoo.terrain(cells=48)
    if kind == "dense":
        return zoo.dense_whole(*cow, n_faces=90_000)
    if kind == "closeup":
        return zoo.dense_closeup(zoo.dense_whole(*cow, n_faces=90_000), fraction=0.2)
    raise KeyError(kind)


KINDS = ("object", "inside", "room", "ground", "street", "terrain", "dense", "closeup")


@pytest.mark.parametrize("kind", KINDS)
def test_zoo_scene_paths_agree_and_match_reference(kind, mesh_dir, furniture):
    sc = _zoo_scene(kind, mesh_dir, furniture)
    scene = Scene((sc.vertices, sc.faces))
    rng = np.random.default_rng(1)
    for cam in sc.cameras:
        cam = _small(cam)
        hits = assert_paths_agree(scene, cam)
        assert_matches_reference(scene, cam, sample=600, rng=rng)
        assert hits.mask.any()
        if kind in ("inside", "room"):
            assert hits.mask.all(), f"{kind}: every ray from inside a closed surface hits"


@pytest.mark.parametrize("calibration", ["opencv_sample_out_camera_data.yml", "nerf_transforms_instant_ngp_fox.json"])
@pytest.mark.parametrize("kind", ["room", "inside"])
def test_distorted_zoo_views_agree_and_match_reference(kind, calibration, mesh_dir, calib_dir, furniture):
    sc = _zoo_scene(kind, mesh_dir, furniture)
    scene = Scene((sc.vertices, sc.faces))
    model = _scaled_distortion(calib_dir, calibration, 64)
    assert model.has_distortion
    for cam in sc.cameras[:2]:
        cam = zoo.with_intrinsics(cam, model)
        hits = assert_paths_agree(scene, cam)
        assert hits.stats["path"].endswith("distorted")
        assert_matches_reference(scene, cam, sample=500)
        o, d, valid = cam.pixel_rays()
        assert hits.mask.ravel()[valid].all()


def test_fox_frames_inside_nefertiti(mesh_dir, calib_dir):
    """The case of the issue: nefertiti in its own coordinates, every fox camera inside the statue."""
    from visibility.mesh import load_mesh

    m = load_mesh(mesh_dir / "nefertiti.obj")
    scene = Scene(m)
    cams = calib.load_cameras(calib_dir / "nerf_transforms_instant_ngp_fox.json")
    for cam in cams[::22]:
        cam = cam.scaled(0.05)
        hits = assert_paths_agree(scene, cam)
        assert_matches_reference(scene, cam, sample=400)
        assert hits.stats["faces_after_cull"] < m.n_faces


# --------------------------------------------------------------------------- what a clip can get wrong
def _camera_at_origin(width=64, height=48, f=50.0):
    """A pinhole at the origin looking down +z (R = I): camera frame = world frame."""
    return Camera([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], width=width, height=height)


def _with_wall(tris, z=5.0, size=50.0):
    """The triangles (T, 3, 3) and a wall far behind them facing the camera, so that every pixel hits."""
    wall = np.array([[[-size, -size, z], [size, -size, z], [size, size, z]],
                     [[-size, -size, z], [size, size, z], [-size, size, z]]])
    tri = np.concatenate([np.asarray(tris, float).reshape(-1, 3, 3), wall])
    return tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3)


CLIP_CASES = {
    # vertices behind the camera (z < 0): the face crosses the camera plane and fills part of the view
    "one behind": [[[-1.0, -1.0, 2.0], [1.0, -0.8, 2.0], [0.1, 0.6, -1.0]]],
    "two behind": [[[-1.0, -1.0, -2.0], [1.0, -0.8, -2.0], [0.1, 0.4, 1.5]]],
    "three behind": [[[-1.0, -1.0, -2.0], [1.0, -0.8, -2.0], [0.1, 0.4, -0.5]]],
    "two behind, crossing the view": [[[-3.0, -0.2, -1.0], [3.0, -0.3, -1.0], [0.2, 0.5, 4.0]]],
    # the face's plane through the centre, the centre inside the face and on its edge
    "through the centre": [[[-1.0, -1.0, -1.0], [1.0, 0.0, 1.0], [-1.0, 1.0, -1.0]]],
    "edge through the centre": [[[-1.0, 0.0, -1.0], [1.0, 0.0, 1.0], [0.3, 1.0, 2.0]]],
    "vertex at the centre": [[[0.0, 0.0, 0.0], [1.0, -0.5, 2.0], [-0.5, 1.0, 2.0]]],
    # larger than the whole frustum, partly behind
    "larger than the frustum": [[[-100.0, -100.0, 3.0], [100.0, -100.0, 3.0], [0.0, 300.0, -1.0]]],
    # tiny, right beside the centre, crossing the camera plane
    "tiny beside the centre": [[[1e-3, 0.0, -1e-3], [1.2e-3, 1e-4, 1e-3], [1.1e-3, -1e-4, 0.0]]],
}


@pytest.mark.parametrize("case", list(CLIP_CASES))
@pytest.mark.parametrize("backface", ["count", "cull"])
def test_faces_crossing_the_camera_plane(case, backface):
    v, f = _with_wall(CLIP_CASES[case])
    scene = Scene((v, f))
    cam = _camera_at_origin()
    assert_paths_agree(scene, cam, backface)
    hits = assert_matches_reference(scene, cam, backface)
    if backface == "count":
        assert hits.mask.all()
    if case == "three behind":
        assert not np.isin(0, hits.visible_faces)


def _pixel_plane_point(cam, u, v, z):
    """The camera-frame point at depth z on the ray through pixel (u, v) of a pinhole at the origin."""
    x = (u - cam.cx) / cam.fx
    y = (v - cam.cy) / cam.fy
    return np.array([x * z, y * z, z])


@pytest.mark.parametrize("border", ["left", "right", "top", "bottom"])
def test_face_edge_on_to_an_image_border(border):
    """Two faces sharing an edge that lies in the plane through the centre and a border row or column of
    pixel centres: those pixels lie exactly on the edge, and one of the two faces must take each."""
    cam = _camera_at_origin()
    W, H = cam.width, cam.height
    if border in ("left", "right"):
        u = 0.0 if border == "left" else W - 1.0
        a, b = _pixel_plane_point(cam, u, -20.0, 2.0), _pixel_plane_point(cam, u, H + 20.0, 3.0)
        out = _pixel_plane_point(cam, -30.0 if border == "left" else W + 30.0, H / 2, 2.5)
        inn = _pixel_plane_point(cam, W / 2, H / 2, 2.5)
    else:
        v = 0.0 if border == "top" else H - 1.0
        a, b = _pixel_plane_point(cam, -20.0, v, 2.0), _pixel_plane_point(cam, W + 20.0, v, 3.0)
        out = _pixel_plane_point(cam, W / 2, -30.0 if border == "top" else H + 30.0, 2.5)
        inn = _pixel_plane_point(cam, W / 2, H / 2, 2.5)
    verts, faces = _with_wall([[a, b, inn], [b, a, out]])
    scene = Scene((verts, faces))
    hits = assert_paths_agree(scene, cam)
    assert_matches_reference(scene, cam)
    edge = hits.face_id[:, 0] if border == "left" else hits.face_id[:, -1] if border == "right" else \
        hits.face_id[0] if border == "top" else hits.face_id[-1]
    assert np.all(np.isin(edge, [0, 1])), "a pixel on the shared edge leaked through to the wall"


@pytest.mark.parametrize("height", [0.0, 1e-12, -1e-12])
def test_camera_on_a_faces_plane(height):
    """A subdivided floor through (or within rounding of) the camera centre, seen edge-on, and a wall
    beyond: every pixel sees the wall or the floor, the same on every path and as the reference."""
    fv, ff = zoo.grid(16, 16, -8.0, 8.0, -8.0, 8.0)
    fv[:, 2] = height
    wv, wf = zoo.grid(4, 4, -10.0, 10.0, -2.0, 6.0)
    wall = np.stack([wv[:, 0], np.full(len(wv), 6.0), wv[:, 1]], axis=1)
    v, f = zoo.concat([(fv, ff), (wall, wf)])
    scene = Scene((v, f))
    cam = pinhole(48, 36).look_at((0.3, -3.0, 0.0), (0.5, 6.0, 0.0))
    hits = assert_paths_agree(scene, cam)
    assert_matches_reference(scene, cam)
    assert hits.mask.mean() > 0.5


@st.composite
def _triangles_around_the_camera(draw):
    n = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**31 - 1))
    scale = 10.0 ** draw(st.floats(-3, 3))
    rng = np.random.default_rng(seed)
    tri = rng.normal(size=(n, 3, 3)) * scale
    # some faces pass within a hair of the centre, or cross the camera plane near it
    k = rng.random(n) < 0.3
    tri[k] -= tri[k].mean(axis=1, keepdims=True) * rng.uniform(0.999, 1.001)
    return tri, seed


@settings(max_examples=60, deadline=None)
@given(_triangles_around_the_camera())
def test_random_triangles_around_the_camera(case):
    tri, seed = case
    scale = np.abs(tri).max()
    v, f = _with_wall(tri, z=50 * scale, size=5e3 * scale)
    scene = Scene((v, f))
    cam = Camera([[40.0, 0, 23.5], [0, 40.0, 17.5], [0, 0, 1]], width=48, height=36)  # at 0, towards the wall
    assert_paths_agree(scene, cam)
    assert_matches_reference(scene, cam)


def test_face_regions_contain_every_pixel_that_hits(mesh_dir):
    """The conservative claim itself: wherever the kernel hits a face, the face was left by culling,
    kept, its box holds the pixel and its lines pass it (on the inside view, where faces cross the
    camera plane all around)."""
    v, f = unit_mesh(mesh_dir / "homer.obj")
    scene = Scene((v, f))
    cam = pinhole(96, 72).look_at((0.0, 0.0, 0.05), (0.3, -1.0, 0.1))
    o, d, valid = cam.pixel_rays()
    rays = scene.cast_rays(o, d)
    assert rays.hit.all()
    K = cam.K
    rect = views.pinhole_rect(cam.width, cam.height)
    args = (cam.K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2], rect)
    cand = frustum.cull_faces(scene.mesh.vertices, cam.center, scene.mesh.faces, scene.face_ok, cam.R, *args)
    box, zmin, keep, lines = frustum.face_regions(scene.mesh.vertices, cam.center, scene.mesh.faces, cand,
                                                  scene.face_ok, cam.R, *args, False, True)
    where = {int(fc): m for m, fc in enumerate(cand)}
    jj, ii = np.divmod(np.arange(cam.width * cam.height), cam.width)
    for p in range(len(rays.face_id)):
        m = where[int(rays.face_id[p])]
        u, w = float(ii[p]), float(jj[p])
        assert keep[m]
        assert box[m, 0] <= u <= box[m, 1] and box[m, 2] <= w <= box[m, 3]
        if lines[m, 3] >= 0:
            for k in range(3):
                assert lines[m, 4 * k] * u + lines[m, 4 * k + 1] * w + lines[m, 4 * k + 2] >= -lines[m, 4 * k + 3]
        z = rays.t[p] * (cam.R @ d[p])[2]
        assert zmin[m] <= z
    assert len(cand) < len(f) / 2


# -------------------------------------------------------------------------------------- the path rule
def test_path_rule_on_both_sides_of_its_threshold():
    rays = 1000
    at = int(central.BVH_FACES_PER_RAY * rays)
    assert central.choose_path(at, rays) == "tiles"
    assert central.choose_path(at + 1, rays) == "bvh"
    assert central.choose_path(0, 0) == "tiles"


def test_path_rule_picks_each_path_in_a_scene(mesh_dir):
    """A dense mesh seen small (many faces per ray) takes the BVH path, the same mesh filling a larger
    image the tile path, with the count the rule used in the stats; the pixels agree either way."""
    sc = zoo.dense_whole(*unit_mesh(mesh_dir / "cow.obj"), n_faces=90_000)
    scene = Scene((sc.vertices, sc.faces))
    scene.bvh  # built: the rule alone decides
    small = sc.cameras[0].scaled(48 / sc.cameras[0].width)
    large = sc.cameras[0].scaled(640 / sc.cameras[0].width)
    h_small = scene.cast(small)
    h_large = scene.cast(large)
    assert h_small.stats["faces_per_ray"] > central.BVH_FACES_PER_RAY
    assert h_small.stats["path"] == "bvh/pinhole"
    assert h_large.stats["faces_per_ray"] <= central.BVH_FACES_PER_RAY
    assert h_large.stats["path"] == "tiles/pinhole"
    assert_paths_agree(scene, small)


def test_a_scene_builds_its_bvh_once_the_views_that_want_it_have_paid_for_it(mesh_dir, monkeypatch):
    """Ski rental: views the rule sends to the BVH take the tile path while there is none, adding what they
    cost beyond the BVH path's estimate, until that reaches the build's estimate; then it is built."""
    import visibility.scene as scene_mod

    sc = zoo.dense_whole(*unit_mesh(mesh_dir / "cow.obj"), n_faces=90_000)
    cam = sc.cameras[0].scaled(48 / sc.cameras[0].width)
    scene = Scene((sc.vertices, sc.faces))
    first = scene.cast(cam)
    assert first.stats["path_wanted"] == "bvh" and first.stats["path"] == "tiles/pinhole"
    assert scene._bvh is None and first.stats["bvh_debt_cpu_s"] > 0
    # a build estimated at the debt so far: the next view builds and takes the BVH path
    monkeypatch.setattr(scene_mod, "BVH_BUILD_NS_PER_FACE", scene._bvh_debt_s * 1e9 / scene.n_faces)
    second = scene.cast(cam)
    assert second.stats["path"] == "bvh/pinhole" and scene._bvh is not None
    np.testing.assert_array_equal(first.face_id, second.face_id)
    np.testing.assert_array_equal(first.t, second.t)


def test_a_batch_plans_the_bvh_once_and_every_view_follows_the_rule(mesh_dir):
    """``plan_bvh``: many views that want the BVH build it at the first of them; a few, where the build
    would not pay, never do (and take the tile path, saying the rule wanted the BVH)."""
    sc = zoo.dense_whole(*unit_mesh(mesh_dir / "cow.obj"), n_faces=90_000)
    cam = sc.cameras[0].scaled(48 / sc.cameras[0].width)
    many = Scene((sc.vertices, sc.faces))
    assert many.plan_bvh([cam] * 400) == "when_wanted"
    h = many.cast(cam)
    assert h.stats["path"] == "bvh/pinhole"
    few = Scene((sc.vertices, sc.faces))
    assert few.plan_bvh([cam]) == "never"
    h1 = few.cast(cam)
    assert h1.stats["path"] == "tiles/pinhole" and h1.stats["path_wanted"] == "bvh" and few._bvh is None
    np.testing.assert_array_equal(h.face_id, h1.face_id)
    front = Scene(unit_mesh(mesh_dir / "cow.obj"))
    assert front.plan_bvh([pinhole(64, 48).look_at((0.5, -1.6, 0.4), (0, 0, 0))] * 1000) == "never"
    with pytest.raises(ValueError, match="bvh must be one of"):
        Scene(unit_mesh(mesh_dir / "cow.obj"), bvh="sometimes")


def test_one_object_in_front_needs_no_bvh(mesh_dir):
    """A view the tile path suits does not build the BVH (model no more than the scene needs)."""
    scene = Scene(unit_mesh(mesh_dir / "cow.obj"))
    scene.cast(pinhole(64, 48).look_at((0.5, -1.6, 0.4), (0, 0, 0)))
    assert scene._bvh is None


def test_methods_other_than_the_engines_take_the_tile_path(mesh_dir):
    sc = zoo.dense_whole(*unit_mesh(mesh_dir / "cow.obj"), n_faces=90_000)
    scene = Scene((sc.vertices, sc.faces))
    scene.bvh
    cam = sc.cameras[0].scaled(48 / sc.cameras[0].width)
    assert scene.cast(cam).stats["path"] == "bvh/pinhole"
    h = scene.cast(cam, method="plane")
    assert h.stats["path"] == "tiles/pinhole"
    with pytest.raises(ValueError, match="bvh path"):
        scene.cast(cam, method="plane", path="bvh")
    with pytest.raises(ValueError, match="path must be one of"):
        scene.cast(cam, path="raster")


def test_demo_views_agree_on_both_paths():
    from visibility.demo import demo_cameras, demo_mesh

    scene = Scene(demo_mesh())
    for cam in demo_cameras():
        assert_paths_agree(scene, cam.scaled(0.15))


# ---------------------------------------------------------------------------------------- culling by face groups
def test_face_group_boxes_are_the_boxes_of_their_hittable_faces():
    """Each group's box is the float64 box of its faces that can be hit (others ignored; none: empty), and a
    group holding a non-finite vertex of such a face is flagged (it is then always tested face by face)."""
    rng = np.random.default_rng(3)
    n_faces = 5 * frustum.GROUP_FACES + 7  # a last, short group
    vertices = rng.normal(size=(400, 3)) * 1e3 + 5e6
    faces = rng.integers(0, 400, size=(n_faces, 3)).astype(np.int32)
    face_ok = rng.random(n_faces) > 0.2
    face_ok[frustum.GROUP_FACES:2 * frustum.GROUP_FACES] = False  # an empty group
    vertices[faces[3 * frustum.GROUP_FACES + 5, 1], 2] = np.nan
    face_ok[3 * frustum.GROUP_FACES + 5] = True
    groups = frustum.FaceGroups(vertices, faces, face_ok)
    assert groups.boxes.shape == (6, 6)
    for g in range(6):
        f = np.arange(g * frustum.GROUP_FACES, min(n_faces, (g + 1) * frustum.GROUP_FACES))
        f = f[face_ok[f]]
        corners = vertices[faces[f]].reshape(-1, 3)
        if len(f) == 0:
            assert np.all(groups.boxes[g, :3] == np.inf) and np.all(groups.boxes[g, 3:] == -np.inf)
            assert groups.finite[g]
            continue
        assert groups.finite[g] == np.isfinite(corners).all()
        if groups.finite[g]:
            np.testing.assert_array_equal(groups.boxes[g, :3], corners.min(axis=0))
            np.testing.assert_array_equal(groups.boxes[g, 3:], corners.max(axis=0))
    assert not groups.finite[3]


@settings(max_examples=200, deadline=None)
@given(lo=st.tuples(*[st.floats(-10, 10)] * 3), size=st.tuples(*[st.floats(0, 5)] * 3),
       normals=st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=1, max_size=5),
       shift=st.tuples(*[st.sampled_from([0.0, 1e6, -3.5])] * 3))
def test_box_class_is_conservative(lo, size, normals, shift):
    """``box_class``: a box called outside has every corner strictly outside one plane, a box called inside
    has every corner inside every plane (corners on a plane are never called outside)."""
    lo = np.array(lo)
    hi = lo + np.array(size)
    e = -np.array(shift)  # boxes in world coordinates, planes through the point ``shift``
    lo, hi = lo + np.array(shift), hi + np.array(shift)
    planes = np.array(normals, dtype=np.float64).reshape(-1, 3)
    c = frustum.box_class(lo[0], lo[1], lo[2], hi[0], hi[1], hi[2], e[0], e[1], e[2], planes)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) + e
    values = corners @ planes.T  # (8, planes)
    if c == frustum.BOX_OUT:
        assert np.any(np.all(values < 0.0, axis=0))
    elif c == frustum.BOX_IN:
        assert np.all(values >= 0.0)


def test_group_culling_is_used_on_a_big_mesh_in_order_only():
    """The rule: a mesh of at least GROUP_MIN_FACES faces in a spatial order (a terrain grid) is culled by
    groups; the same mesh with its faces shuffled, or a small one, face by face."""
    sc = zoo.terrain(cells=320, width=64, height=48)  # 204,800 faces
    assert len(sc.faces) >= frustum.GROUP_MIN_FACES
    face_ok = np.ones(len(sc.faces), bool)
    groups = frustum.FaceGroups.for_mesh(sc.vertices, sc.faces, face_ok)
    assert groups is not None and groups.spread <= frustum.GROUP_SPREAD_MAX
    shuffled = sc.faces[np.random.default_rng(0).permutation(len(sc.faces))]
    assert frustum.FaceGroups.for_mesh(sc.vertices, shuffled, face_ok) is None
    small = zoo.terrain(cells=48)
    assert frustum.FaceGroups.for_mesh(small.vertices, small.faces, np.ones(len(small.faces), bool)) is None


@pytest.mark.parametrize("offset", [0.0, 5e6])
def test_a_big_terrain_culled_by_groups_gives_the_bits_of_face_by_face_culling(offset):
    """A 204,800-face terrain, georeferenced or not: a scene without a BVH culls by groups, keeps far fewer
    faces than the mesh has in the nadir view, and every pixel gets the bits of face-by-face culling (and of
    every other path, ``assert_paths_agree``); with a BVH, its tile path lists the faces by the groups."""
    sc = zoo.terrain(cells=320, width=96, height=72)
    shift = np.array([offset, -offset, 0.5 * offset])
    scene = Scene((sc.vertices + shift, sc.faces), bvh="never")  # a small image: the rule would want the BVH
    with_bvh = Scene(scene.mesh)
    for cam in sc.cameras:
        cam = Camera(cam.K, cam.dist, cam.model, cam.width, cam.height, R=cam.R, t=cam.t - cam.R @ shift,
                     name=cam.name)
        hits = scene.cast(cam)
        assert hits.stats["culled_by"] == "groups"
        if cam.name == "nadir":
            assert hits.stats["faces_after_cull"] < 0.05 * len(sc.faces)
        assert_paths_agree(scene, cam)
        # with a BVH too: the BVH counts for the rule, the groups list the tile path's faces
        with_bvh.bvh
        h = with_bvh.cast(cam, path="tiles")
        assert h.stats["culled_by"] == "bvh+groups"
        for a, b in ((h.face_id, hits.face_id), (h.t, hits.t), (h.depth, hits.depth), (h.bary, hits.bary)):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(3, 30), st.integers(0, 2**32 - 1))
def test_vertex_fetch_order_renumbers_by_first_use_and_keeps_every_face(n_faces, n_vertices, seed):
    """``vertex_fetch_order``: every face keeps its corners' coordinates in order, the kept vertices are
    exactly the used ones, each once, numbered in order of first use (face by face, corner by corner)."""
    from visibility.mesh import vertex_fetch_order

    rng = np.random.default_rng(seed)
    faces = rng.integers(0, n_vertices, (n_faces, 3)).astype(np.int32)
    vertices = rng.normal(size=(n_vertices, 3))
    order, new_faces = vertex_fetch_order(faces, n_vertices)
    assert new_faces.dtype == np.int32 and new_faces.shape == faces.shape
    np.testing.assert_array_equal(vertices[order][new_faces], vertices[faces])
    assert sorted(order.tolist()) == sorted(set(faces.ravel().tolist()))
    first_use = {}
    for v in faces.ravel().tolist():
        first_use.setdefault(v, len(first_use))
    assert order.tolist() == sorted(first_use, key=first_use.get)


def test_a_big_mesh_with_scattered_vertex_ids_is_renumbered_for_the_engine_with_the_same_bits():
    """A 204,800-face terrain whose vertex ids are shuffled (the same faces in the same order, their
    vertices stored in random order) has its vertices renumbered for the engine (``Mesh.engine_arrays``),
    and every view gets the bits of the terrain stored in order, on every path; the terrain in order, and
    a small mesh, are used as they are."""
    from visibility.mesh import scattered_vertex_order

    sc = zoo.terrain(cells=320, width=96, height=72)
    assert not scattered_vertex_order(sc.faces)
    in_order = Scene((sc.vertices, sc.faces))
    assert in_order._vertices is in_order.mesh.vertices and in_order._faces is in_order.mesh.faces
    perm = np.random.default_rng(1).permutation(len(sc.vertices))   # new id of each old vertex
    vertices = np.empty_like(sc.vertices)
    vertices[perm] = sc.vertices
    faces = perm[sc.faces].astype(np.int32)
    assert scattered_vertex_order(faces)
    scattered = Scene((vertices, faces))
    assert scattered._vertices is not scattered.mesh.vertices
    np.testing.assert_array_equal(scattered.mesh.faces, faces)  # the user's mesh is kept as given
    np.testing.assert_array_equal(scattered._vertices[scattered._faces], vertices[faces])
    for cam in sc.cameras:
        a, b = in_order.cast(cam), scattered.cast(cam)
        for x, y in ((a.face_id, b.face_id), (a.t, b.t), (a.depth, b.depth), (a.bary, b.bary)):
            np.testing.assert_array_equal(x, y)
        assert_paths_agree(scattered, cam)
    small = zoo.terrain(cells=48)
    perm = np.random.default_rng(2).permutation(len(small.vertices))
    assert not scattered_vertex_order(perm[small.faces])
