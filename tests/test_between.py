"""Faces seen between pixel centres: every face smaller than a pixel placed between the centres is found,
nothing behind a wall ever is, and on the zoo's scenes every added face is certified by a float64 brute-force
ray through its certificate point."""

from __future__ import annotations

import numpy as np
import pytest

from calib import Camera
from visibility import Scene, zoo
from visibility.between import SAMPLE_MIN_WEIGHT, SAMPLE_WEIGHTS, faces_between_pixels
from visibility.kernels.reference import closest_hits, mt_all_pairs

W, H, F_PX, DEPTH = 32, 24, 40.0, 5.0


def _camera():
    return Camera([[F_PX, 0, (W - 1) / 2], [0, F_PX, (H - 1) / 2], [0, 0, 1]], width=W, height=H)


def _tiny_faces_between_centres(camera, size_px=0.3, depth=DEPTH):
    """One small triangle in every pixel square, centred on the square's corner point (u + 0.5, v + 0.5)
    between four pixel centres, ``size_px`` across, on the plane z = ``depth``: no pixel ray meets one."""
    u, v = np.meshgrid(np.arange(W - 1) + 0.5, np.arange(H - 1) + 0.5)
    centres = np.stack([u.ravel(), v.ravel()], axis=1)
    offsets = size_px * np.array([[-0.5, -0.4], [0.5, -0.4], [0.0, 0.45]])
    pix = (centres[:, None, :] + offsets[None]).reshape(-1, 2)
    xy = camera.normalized_from_pixel(pix)
    verts = np.concatenate([xy * depth, np.full((len(xy), 1), depth)], axis=1)
    faces = np.arange(len(verts)).reshape(-1, 3)
    return verts, faces


def test_sample_weights_lie_strictly_inside():
    assert np.allclose(SAMPLE_WEIGHTS.sum(axis=1), 1.0)
    assert SAMPLE_WEIGHTS.min() >= SAMPLE_MIN_WEIGHT > 0
    assert len({tuple(w) for w in SAMPLE_WEIGHTS.round(12)}) == len(SAMPLE_WEIGHTS)


def test_faces_smaller_than_a_pixel_between_centres_are_found_in_full():
    cam = _camera()
    verts, faces = _tiny_faces_between_centres(cam)
    scene = Scene((verts, faces))
    hits = scene.cast(cam)
    assert len(hits.visible_faces) == 0  # no pixel centre sees any of them
    between = faces_between_pixels(scene, cam, hits)
    assert between.face_id.tolist() == list(range(len(faces)))
    # each certificate lies on its face, in front, inside the image, and projects within its pixel square
    tri = verts[faces[between.face_id]]
    assert np.allclose(between.point[:, 2], DEPTH, rtol=1e-12)
    assert np.all(between.t > 0)
    pix, ok = cam.project(between.point)
    assert ok.all() and np.allclose(pix, between.pixel)
    centres = cam.project(tri.mean(axis=1))[0]
    assert np.abs(pix - centres).max() < 0.3
    ref = closest_hits(np.broadcast_to(cam.center, between.point.shape), between.point - cam.center, verts, faces)
    assert np.array_equal(ref.face_id, between.face_id)


def test_faces_behind_a_wall_are_never_found():
    """The same tiny faces, with a wall in front of the left half of the image: the hidden ones are never
    added, the others all are."""
    cam = _camera()
    verts, faces = _tiny_faces_between_centres(cam)
    # a wall at z = DEPTH / 2 covering u < W / 2 - 0.5 (and well beyond the image up and down)
    x1 = (W / 2 - 0.5 - cam.cx) / cam.fx * (DEPTH / 2)
    wall_v = np.array([[-10.0, -10.0, DEPTH / 2], [x1, -10.0, DEPTH / 2], [x1, 10.0, DEPTH / 2], [-10.0, 10.0, DEPTH / 2]])
    wall_f = np.array([[0, 1, 2], [0, 2, 3]]) + len(verts)
    scene = Scene((np.vstack([verts, wall_v]), np.vstack([faces, wall_f])))
    hits = scene.cast(cam)
    between = faces_between_pixels(scene, cam, hits)
    tiny = between.face_id[between.face_id < len(faces)]
    centre_u = cam.project(verts[faces].mean(axis=1))[0][:, 0]
    hidden = np.flatnonzero(np.all(cam.project(verts[faces].reshape(-1, 3))[0][:, 0].reshape(-1, 3) < W / 2 - 0.5,
                                   axis=1))
    open_ = np.flatnonzero(centre_u > W / 2 - 0.5 + 0.3)
    assert len(hidden) > 100 and len(open_) > 100
    assert not np.isin(hidden, tiny).any()
    assert np.isin(open_, tiny).all()
    assert set(hits.visible_faces.tolist()) <= {len(faces), len(faces) + 1} and len(hits.visible_faces)


def test_backface_culling_is_respected():
    cam = _camera()
    verts, away = _tiny_faces_between_centres(cam)  # normals +z (right-hand rule): facing away
    scene = Scene((verts, away))
    assert len(faces_between_pixels(scene, cam, scene.cast(cam, backface="cull"), backface="cull").face_id) == 0
    assert len(faces_between_pixels(scene, cam, scene.cast(cam), backface="count").face_id) == len(away)
    toward = Scene((verts, away[:, ::-1]))
    found = faces_between_pixels(toward, cam, toward.cast(cam, backface="cull"), backface="cull")
    assert len(found.face_id) == len(away)


#: Two faces tie for a certificate ray when the brute force hits them within this relative distance:
#: coplanar overlapping faces (z-fighting, README "Coplanar surfaces"), where either answer is the surface.
TIE_REL = 1e-9


def _small_zoo():
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=2)
    obj = (np.asarray(ball.vertices), np.asarray(ball.faces))
    return [
        zoo.room([obj, obj], cells=12, width=96, height=72),
        zoo.street(n_blocks=2, cells=6, width=96, height=72),
        zoo.terrain(cells=40, extent=2000.0, width=96, height=72),
        zoo.object_on_ground(*obj, cells=16, width=96, height=72),
    ]


def mt_all_pairs_one(origin, dirs, tri):
    """Brute-force (t, u, v) of ray k against triangle k only (float64)."""
    d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    t = np.array([mt_all_pairs(origin[None], d[k:k + 1], tri[k:k + 1])[0][0, 0] for k in range(len(d))])
    return t, None, None


@pytest.mark.parametrize("scene_index", range(4))
def test_zoo_faces_added_are_certified_by_float64_rays(scene_index):
    """Every face added on a zoo scene (at a low resolution, so many faces fall between pixel centres) is
    the closest hit of the brute-force float64 ray from the camera centre through its certificate point."""
    zs = _small_zoo()[scene_index]
    scene = Scene((zs.vertices, zs.faces))
    added = 0
    for cam in zs.cameras:
        hits = scene.cast(cam)
        between = faces_between_pixels(scene, cam, hits)
        assert not np.isin(between.face_id, hits.visible_faces).any()
        if not len(between.face_id):
            continue
        added += len(between.face_id)
        dirs = between.point - cam.center
        ref = closest_hits(np.broadcast_to(cam.center, dirs.shape), dirs, scene.mesh.vertices, scene.mesh.faces)
        assert np.all(ref.face_id >= 0)
        assert np.all(np.abs(ref.t - between.t) <= TIE_REL * between.t), zs.name
        same = ref.face_id == between.face_id
        # any other answer is a tie: the added face is hit at the brute force's distance too
        other = np.flatnonzero(~same)
        if len(other):
            tri = scene.mesh.vertices[scene.mesh.faces[between.face_id[other]]]
            t, _, _ = mt_all_pairs_one(cam.center, dirs[other], tri)
            assert np.all(np.abs(t - ref.t[other]) <= TIE_REL * ref.t[other]), zs.name
        assert same.mean() > 0.99, zs.name
        pix, ok = cam.project(between.point)
        assert ok.all()
        assert np.all((pix >= -0.5) & (pix < [cam.width - 0.5, cam.height - 0.5]))
    assert added > 0, zs.name


def test_a_big_mesh_culled_by_face_groups_adds_the_same_faces():
    """On a 204,800-face terrain seen from far (most faces smaller than a pixel), the candidates culled by
    the scene's face groups add exactly the faces, certificates and pixels that face-by-face culling adds."""
    sc = zoo.terrain(cells=320, width=64, height=48)
    grouped = Scene((sc.vertices, sc.faces), bvh="never")
    assert grouped.face_groups is not None
    plain = Scene((sc.vertices, sc.faces), bvh="never")
    plain.face_groups = None
    for cam in sc.cameras:
        hits = plain.cast(cam)
        a = faces_between_pixels(grouped, cam, hits)
        b = faces_between_pixels(plain, cam, hits)
        assert len(b.face_id) > 0
        np.testing.assert_array_equal(a.face_id, b.face_id)
        np.testing.assert_array_equal(a.point, b.point)
        np.testing.assert_array_equal(a.pixel, b.pixel)
        assert a.stats["candidates"] <= b.stats["candidates"] + 64  # groups keep about the same faces
