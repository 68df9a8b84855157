"""Every central camera: fisheyes past 90 degrees, omnidirectional models and equirectangular panoramas,
cast through planar views (one, or the faces of a cube) and held to the same rules as the planar cameras:
bit for bit against ``Scene.cast_rays`` on the same rays and between the engine's paths, and against the
float64 brute force."""

from __future__ import annotations

import numpy as np
import pytest

import calib
from calib import Camera
from helpers import assert_matches_reference, assert_paths_agree, unit_mesh
from visibility import Scene, zoo
from visibility.accel import central

BASALT = ["tumvi_512_ds_calib.json", "tumvi_512_eucm_calib.json", "t265_kb4_calib.json", "euroc_ds_calib.json"]


def _real(calib_dir, name, size=64):
    cam = calib.load_cameras(calib_dir / "basalt" / name)[0]
    return cam.scaled(size / cam.width)


def _inside(mesh_dir):
    """homer (closed), the camera at an inside point: every ray from there hits."""
    v, f = unit_mesh(mesh_dir / "homer.obj")
    return Scene((v, f)), np.array([0.0, 0.0, 0.05])


@pytest.mark.parametrize("name", BASALT)
def test_real_fisheyes_inside_a_closed_mesh(name, calib_dir, mesh_dir):
    """Every valid pixel of the Basalt cameras hits, those past 90 degrees included, on every path."""
    scene, eye = _inside(mesh_dir)
    model = _real(calib_dir, name)
    cam = zoo.with_intrinsics(zoo.pinhole(64, 64, eye, eye + np.array([0.3, -1.0, 0.1])), model)
    dirs, valid = cam.rays_cam()
    hits = assert_paths_agree(scene, cam)
    assert_matches_reference(scene, cam, sample=800)
    assert hits.mask.ravel()[valid].all()
    assert not hits.mask.ravel()[~valid].any()
    past_90 = valid & (dirs[:, 2] < 0)
    if cam.max_angle > 0.5 * np.pi:
        assert hits.depth_kind == "ray_distance"
        assert past_90.any(), f"{name}: no valid ray past 90 degrees"
        np.testing.assert_array_equal(hits.depth[hits.mask], hits.t[hits.mask].astype(np.float32))
    else:
        assert hits.depth_kind == "z" and len(hits.stats["views"]) == 1
        z = (hits.t.ravel() * dirs[:, 2]).astype(np.float32)
        np.testing.assert_array_equal(hits.depth.ravel()[valid], z[valid])


def test_tumvi_double_sphere_needs_the_cube(calib_dir, mesh_dir):
    """The TUM-VI lens sees about 195 degrees: its rays need the cube's front and side faces, and the pixels
    past 90 degrees (which no planar view holds) are hit like the others."""
    scene, eye = _inside(mesh_dir)
    model = _real(calib_dir, "tumvi_512_ds_calib.json", 96)
    cam = zoo.with_intrinsics(zoo.pinhole(96, 96, eye, eye + np.array([1.0, 0.2, 0.0])), model)
    hits = scene.cast(cam)
    names = {v["view"] for v in hits.stats["views"]}
    assert "+z" in names and len(names) >= 3
    dirs, valid = cam.rays_cam()
    assert np.rad2deg(np.arccos(dirs[valid, 2]).max()) > 95.0
    assert sum(v["rays"] for v in hits.stats["views"]) == valid.sum()


@pytest.mark.parametrize("window", [None, ((-1.0, 2.0), (-0.4, 0.9))], ids=["sphere", "window"])
def test_equirectangular_inside_a_room(window, mesh_dir):
    """A full or cropped panorama inside a furnished room: every pixel hits, the depth is the ray distance,
    and the paths agree with each other and with the brute force."""
    sc = zoo.room([unit_mesh(mesh_dir / "cow.obj")], cells=6)
    scene = Scene((sc.vertices, sc.faces))
    kw = {} if window is None else {"lon_range": window[0], "lat_range": window[1]}
    pano = Camera.equirectangular(96, 48, **kw)
    cam = Camera(pano.K, pano.dist, pano.model, pano.width, pano.height).look_at((5.0, 4.0, 1.5), (8.0, 6.0, 1.2))
    hits = assert_paths_agree(scene, cam)
    assert_matches_reference(scene, cam, sample=1000)
    assert hits.mask.all()
    full = window is None
    assert hits.depth_kind == ("ray_distance" if full or cam.max_angle >= 0.5 * np.pi else "z")
    if full:
        assert {v["view"] for v in hits.stats["views"]} == {"+z", "-z", "+x", "-x", "+y", "-y"}


def test_every_valid_pixel_is_in_exactly_one_cube_face(calib_dir):
    cam = _real(calib_dir, "t265_kb4_calib.json", 80)
    dirs, valid = cam.rays_cam()
    views = central.direction_views(dirs, valid, cam.max_angle, 100.0, True)
    seen = np.zeros(len(dirs), int)
    for name, R_face, sp in views:
        seen[sp.pix_list] += 1
        d_view = dirs[sp.pix_list] @ R_face.T
        assert np.all(d_view[:, 2] > 0)
        xy = d_view[:, :2] / d_view[:, 2:]
        assert np.abs(xy).max() <= 1.0 + 1e-12, name
        np.testing.assert_array_equal(sp.cell_dcam, dirs[sp.pix_list])
        np.testing.assert_array_equal(sp.cell_dfac, 1.0)
    np.testing.assert_array_equal(seen, valid.astype(int))
    for _, R_face, _ in views:
        np.testing.assert_allclose(R_face @ R_face.T, np.eye(3), atol=0)
        assert np.linalg.det(R_face) == 1.0


def test_a_narrow_direction_camera_takes_one_view(calib_dir):
    cam = _real(calib_dir, "euroc_ds_calib.json", 64)
    assert cam.max_angle <= central.ONE_VIEW_MAX_ANGLE
    dirs, valid = cam.rays_cam()
    views = central.direction_views(dirs, valid, cam.max_angle, 50.0, False)
    assert [v[0] for v in views] == ["camera"]


def test_methods_other_than_the_engines_refuse_direction_cameras(calib_dir, mesh_dir):
    scene, eye = _inside(mesh_dir)
    cam = zoo.with_intrinsics(zoo.pinhole(32, 32, eye, eye + np.array([0.0, -1.0, 0.0])),
                              _real(calib_dir, "tumvi_512_ds_calib.json", 32))
    with pytest.raises(ValueError, match="pinhole and OpenCV cameras only"):
        scene.cast(cam, method="plane")


def test_wide_camera_views_cull_separately(calib_dir, mesh_dir):
    """Each view of the cube is culled to its own frustum: no view keeps every face of a mesh around it."""
    sc = zoo.room([unit_mesh(mesh_dir / "cow.obj")], cells=8)
    scene = Scene((sc.vertices, sc.faces))
    pano = Camera.equirectangular(64, 32)
    cam = Camera(pano.K, pano.dist, pano.model, 64, 32).look_at((5.0, 4.0, 1.5), (8.0, 6.0, 1.2))
    hits = scene.cast(cam)
    assert all(v["faces_after_cull"] < scene.n_faces for v in hits.stats["views"])


def test_points_behind_a_wide_camera_are_seen(mesh_dir):
    """``visible_points`` follows each model's valid region: a panorama sees the surface points behind it
    (past 90 degrees), which a plane model could not; points hidden behind the furniture are not seen."""
    sc = zoo.room([unit_mesh(mesh_dir / "cow.obj")], cells=6)
    scene = Scene((sc.vertices, sc.faces))
    pano = Camera.equirectangular(64, 32)
    cam = Camera(pano.K, pano.dist, pano.model, 64, 32).look_at((5.0, 4.0, 1.5), (8.0, 6.0, 1.2))
    hits = scene.cast(cam)
    o, d, valid = cam.pixel_rays()
    surface = o + d * hits.t.ravel()[:, None]  # the hit points: all of them visible
    seen = scene.visible_points(surface, cam)
    assert seen.all()
    behind = (surface - cam.center) @ cam.R.T
    assert (behind[:, 2] < 0).sum() > 0.3 * len(behind)
    # the same points pushed 1 cm beyond the surface along their rays are hidden by it
    hidden = surface + 0.01 * d
    assert not scene.visible_points(hidden, cam).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cube_views_culled_in_one_pass_equal_each_view_culled_alone(seed):
    """``cull_faces_views`` gives every cube view the candidates ``cull_faces`` gives it alone (the same
    outcodes, bit for bit), on triangles all around a camera, large ones crossing its planes and tiny ones,
    at a georeferenced offset; and a panorama cast with it hits as ``cast_rays`` does."""
    from visibility.accel import central, frustum

    rng = np.random.default_rng(seed)
    offset = np.array([4.5e5, 5.2e6, 120.0])
    n = 3000
    centres = rng.normal(size=(n, 3)) * rng.choice([0.3, 3.0, 30.0], size=(n, 1))
    size = rng.choice([1e-3, 0.1, 1.0, 50.0], size=(n, 1, 1))
    tri = centres[:, None, :] + rng.normal(size=(n, 3, 3)) * size
    vertices = tri.reshape(-1, 3) + offset
    faces = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    face_ok = np.ones(n, bool)
    face_ok[::17] = False
    pano = Camera.equirectangular(96, 48)
    cam = Camera(pano.K, pano.dist, pano.model, 96, 48).look_at(offset + [0.1, -0.2, 0.05],
                                                                offset + [3.0, 1.0, 0.5])
    dirs, valid = cam.rays_cam()
    views = central.direction_views(dirs, valid, cam.max_angle, 96 / (2 * np.pi), True)
    assert len(views) == 6
    together = frustum.cull_faces_views(vertices, cam.center, faces, face_ok, cam.R,
                                        [(R_face, sp.K, sp.rect) for _, R_face, sp in views])
    for (name, R_face, sp), cand in zip(views, together):
        K = sp.K
        alone = frustum.cull_faces(vertices, cam.center, faces, face_ok, np.ascontiguousarray(R_face @ cam.R),
                                   K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2], sp.rect)
        assert np.array_equal(cand, alone), name
        assert 0 < len(cand) < face_ok.sum()
    scene = Scene((vertices, faces))
    hits = scene.cast(cam)
    assert hits.stats["culled_by"] == "outcodes"
    o, d, ok = cam.pixel_rays()
    ref = scene.cast_rays(o[ok], d[ok])
    assert np.array_equal(hits.face_id.ravel()[ok], ref.face_id)
    assert np.array_equal(hits.t.ravel()[ok], ref.t)
    with pytest.raises(ValueError, match="signed permutations"):
        frustum.cull_faces_views(vertices, cam.center, faces, face_ok, cam.R,
                                 [(cam.R, views[0][2].K, views[0][2].rect)])
