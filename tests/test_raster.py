"""The rasterizer (``visibility.raster``), the check (``visibility.check``) and ``visibility check``.

Nothing here skips when OpenGL is missing: the rasterizer is part of the product, so a machine without a
headless platform fails these tests (CI installs Mesa's EGL, see the README of the CI script).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib import Camera
from visibility import raster as R
from visibility import raster_canvas as RC
from visibility import raster_gl as GL
from visibility.check import check, check_view, depth_tolerance, edge_band, write_check
from visibility.mesh import load_mesh
from visibility.raster import rasterize
from visibility.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
OPENCV_SAMPLE_DIST = [-0.41802327018241026, 0.50715243805833121, 0.0, 0.0, -0.57843596847939704]


def _camera(w=64, h=48, fx=61.0, fy=58.5, cx=31.3, cy=22.8, skew=0.0, dist=None, model="pinhole"):
    return Camera([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dist, model, w, h)


def _posed(camera, eye=(0.7, -2.9, 1.1), target=(0.05, 0.1, -0.05)):
    return camera.look_at(eye, target)


def _world(camera, points_cam):
    """Camera-frame points to world (the inverse of X_cam = R X + t)."""
    return np.asarray(points_cam, dtype=np.float64) @ camera.R + camera.center


def _pixels_to_cam(camera, uv, z):
    """Points at depth z on the rays of undistorted pixel positions uv (pinhole K of ``camera``)."""
    uv = np.asarray(uv, dtype=np.float64)
    xy = camera.normalized_from_pixel(uv)
    return np.concatenate([xy * z, np.full((len(uv), 1), z)], axis=1)


def _square(points4):
    """Two triangles over 4 corners given in order around the square."""
    return np.asarray(points4), np.array([[0, 1, 2], [0, 2, 3]])


def _merge(*meshes):
    verts, faces, n = [], [], 0
    for v, f in meshes:
        verts.append(np.asarray(v, dtype=np.float64))
        faces.append(np.asarray(f) + n)
        n += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def _unit(mesh_path):
    mesh = load_mesh(mesh_path)
    lo, hi = mesh.bounds
    return load_mesh(((mesh.vertices - (lo + hi) / 2) / (hi - lo).max(), mesh.faces))


def _shuffled_grid(n=12, seed=7):
    """A bumpy n x n grid of 2 n^2 triangles in z = 0, face order shuffled so that neighbours' colour codes
    differ in every byte (a blend of two codes is then never a neighbour's code)."""
    g = np.linspace(-0.8, 0.8, n + 1)
    x, y = np.meshgrid(g, g)
    rng = np.random.default_rng(seed)
    z = 0.05 * rng.standard_normal(x.shape)
    verts = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return verts, faces[rng.permutation(len(faces))]


@pytest.fixture(scope="module")
def suzanne(mesh_dir):
    return _unit(mesh_dir / "suzanne.obj")


# ------------------------------------------------------------------------------------------- platform
def test_headless_platform_works():
    platform = R.ensure_available()
    assert os.environ[GL.PLATFORM_ENV] == platform
    assert platform in GL.PLATFORMS or platform == os.environ.get(GL.PLATFORM_ENV)


def test_framebuffer_is_single_sample():
    """pyrender's own offscreen framebuffer is 4x multisampled, which blends ids along edges."""
    r = rasterize(_posed(_camera()), _shuffled_grid())
    assert r.mask.any()
    gl = GL.load_gl()
    renderer = GL.renderer(8, 8)
    renderer._platform.make_current()
    renderer._renderer._configure_main_framebuffer()
    gl.GL.glBindFramebuffer(gl.GL.GL_FRAMEBUFFER, renderer._renderer._main_fb)
    samples = int(gl.GL.glGetIntegerv(gl.GL.GL_SAMPLES))
    gl.GL.glBindFramebuffer(gl.GL.GL_FRAMEBUFFER, 0)
    assert samples == 0


# ------------------------------------------------------------------------------------------- face ids
def test_ids_are_exact_where_neighbours_codes_differ():
    """Shuffled face order: a colour blended across an edge would decode to a wrong or missing id."""
    mesh = _shuffled_grid()
    cam = _posed(_camera(96, 80, fx=70.0, fy=70.0, cx=47.5, cy=39.5), eye=(0.2, -0.3, 2.2), target=(0, 0, 0))
    res = check_view(cam, mesh)
    rep, r = res.report, res.raster
    assert r.face_id.max() < len(mesh[1]) and r.face_id.min() >= -1
    assert rep["disagreements"]["unexplained"] == 0, rep["disagreements"]
    assert rep["face_id"]["agreement"] >= 0.995
    assert rep["face_id"]["outside_band"]["agreement"] == 1.0


def test_every_id_is_a_face_of_the_mesh(suzanne):
    # degenerate faces appended: the engine never hits them, and the rasterizer must not return them either
    v, f = suzanne.vertices, suzanne.faces
    degenerate = np.array([[f[0, 0], f[0, 0], f[0, 1]], [f[5, 0], f[5, 1], f[5, 1]]])
    mesh = load_mesh((v, np.concatenate([degenerate, f])))
    cam = _posed(_camera(160, 120, fx=150.0, fy=150.0, cx=79.5, cy=59.5), eye=(0.4, -2.2, 0.5), target=(0, 0, 0))
    r = rasterize(cam, mesh)
    ids = r.face_id[r.face_id >= 0]
    assert ids.size > 1000
    assert ids.max() < mesh.n_faces and not mesh.degenerate[ids].any()
    hits = Scene(mesh).cast(cam)
    assert np.mean(hits.face_id == r.face_id) >= 0.995


def test_more_faces_than_one_pass_holds(monkeypatch, suzanne):
    cam = _posed(_camera(120, 90, fx=110.0, fy=110.0, cx=59.5, cy=44.5), eye=(0.3, -2.4, 0.4), target=(0, 0, 0))
    one = rasterize(cam, suzanne)
    monkeypatch.setattr(RC, "IDS_PER_PASS", 97)
    many = rasterize(cam, suzanne)
    assert many.stats["passes"] == -(-suzanne.n_faces // 97) > 1 and one.stats["passes"] == 1
    np.testing.assert_array_equal(many.face_id, one.face_id)
    np.testing.assert_array_equal(many.depth, one.depth)


# ------------------------------------------------------------------------------ intrinsics and axes
@pytest.mark.parametrize("skew", [0.0, 3.7])
@pytest.mark.parametrize("u0,v0", [(0, 0), (63, 47), (9, 33), (50, 6)])
def test_one_pixel_feature_lands_on_its_pixel(u0, v0, skew):
    """A 0.8-pixel square centred on pixel (u0, v0): both methods see it there and nowhere else. With the
    OpenGL half-pixel shift missing (or applied twice), the rasterizer would see it nowhere."""
    cam = _posed(_camera(skew=skew))
    corners = [(u0 - 0.4, v0 - 0.4), (u0 + 0.4, v0 - 0.4), (u0 + 0.4, v0 + 0.4), (u0 - 0.4, v0 + 0.4)]
    mesh = _square(_world(cam, _pixels_to_cam(cam, corners, 3.0)))
    for face_id in (rasterize(cam, mesh).face_id, Scene(mesh).cast(cam).face_id):
        assert list(zip(*np.nonzero(face_id >= 0))) == [(v0, u0)]
    # shifted by half a pixel: no pixel centre inside, in either method
    shifted = [(u + 0.5, v) for u, v in corners]
    mesh = _square(_world(cam, _pixels_to_cam(cam, shifted, 3.0)))
    assert not rasterize(cam, mesh).mask.any() and not Scene(mesh).cast(cam).mask.any()


def test_one_pixel_feature_lands_on_its_pixel_through_distortion():
    """Distorted camera: a square of 0.6 canvas pixels around the ray of a pixel whose ray lies within 0.05
    canvas pixels of a canvas sample. Four far anchors at the image corners fix the canvas."""
    cam = _posed(_camera(160, 120, fx=164.4, fy=164.4, cx=79.6, cy=59.4, dist=OPENCV_SAMPLE_DIST, model="opencv"))
    W, H = cam.width, cam.height
    anchors = []
    for u, v in ((0, 0), (W - 1, 0), (W - 1, H - 1), (0, H - 1)):
        xy, _ = cam.undistorted_normalized(np.array([[u, v]], dtype=np.float64))
        p = np.array([xy[0, 0], xy[0, 1], 1.0]) * 9.0
        anchors.append((_world(cam, [p, p + [1e-3, 0, 0], p + [0, 1e-3, 0]]), [[0, 1, 2]]))
    first = rasterize(cam, _merge(*anchors))
    Kc = first.canvas_K
    xy, valid = cam.undistorted_normalized()
    q = np.stack([Kc[0, 0] * xy[:, 0] + Kc[0, 1] * xy[:, 1] + Kc[0, 2], Kc[1, 1] * xy[:, 1] + Kc[1, 2]], 1)
    offset = np.abs(q - np.rint(q)).max(axis=1).reshape(H, W)
    offset[:4], offset[-4:], offset[:, :4], offset[:, -4:] = 1, 1, 1, 1
    picks = [np.unravel_index(np.argmin(np.where(region, offset, 1.0)), offset.shape)
             for region in (np.indices((H, W))[1] < W // 4, np.indices((H, W))[1] > 3 * W // 4)]
    for v0, u0 in picks:
        assert offset[v0, u0] < 0.05
        c = q[v0 * W + u0]
        square = np.array([c + [-0.3, -0.3], c + [0.3, -0.3], c + [0.3, 0.3], c + [-0.3, 0.3]])
        canvas_cam = Camera(Kc, width=first.canvas_size[0], height=first.canvas_size[1])
        feature = _square(_world(cam, _pixels_to_cam(canvas_cam, square, 4.0)))
        mesh = _merge(*anchors, feature)
        r, h = rasterize(cam, mesh), Scene(mesh).cast(cam)
        np.testing.assert_array_equal(r.canvas_K, Kc)
        for face_id in (r.face_id, h.face_id):
            seen = {(int(a), int(b)) for a, b in zip(*np.nonzero(face_id >= len(anchors)))}
            assert seen == {(v0, u0)}


def test_axes_up_is_up_and_left_is_left():
    cam = _posed(_camera(80, 60, fx=70.0, fy=70.0, cx=39.5, cy=29.5))
    # a triangle up and to the left of the optical axis in the OpenCV camera frame (x < 0, y < 0)
    mesh = (_world(cam, [[-0.9, -0.7, 2.0], [-0.3, -0.7, 2.0], [-0.6, -0.2, 2.0]]), [[0, 1, 2]])
    r = rasterize(cam, mesh)
    v, u = np.nonzero(r.mask)
    assert u.size > 20 and u.max() < cam.cx and v.max() < cam.cy


# ------------------------------------------------------------------------------------------- depth
def test_depth_range_and_bound_from_the_mesh():
    cam = _posed(_camera())
    pts = np.array([[-0.5, -0.4, 2.0], [0.6, -0.3, 3.5], [0.1, 0.5, 2.7]])
    r = rasterize(cam, (_world(cam, pts), [[0, 1, 2]]))
    m = R.NEAR_FAR_MARGIN
    assert r.znear == pytest.approx(2.0 * (1 - m), rel=1e-12)
    assert r.zfar == pytest.approx(3.5 * (1 + m), rel=1e-12)
    assert r.depth_bound == pytest.approx(2.0 ** -24 * (r.zfar - r.znear) * r.zfar / r.znear, rel=1e-12)


def test_depth_of_a_plane_is_exact_within_its_tolerance():
    cam = _posed(_camera(80, 60, fx=70.0, fy=70.0, cx=39.5, cy=29.5))
    z = 2.5
    quad = _square(_world(cam, [[-3, -3, z], [3, -3, z], [3, 3, z], [-3, 3, z]]))
    tilted = _square(_world(cam, [[-3, -3, 2.0], [3, -3, 2.0], [3, 3, 3.6], [-3, 3, 3.6]]))
    for mesh in (quad, tilted):
        r = rasterize(cam, mesh)
        h = Scene(mesh).cast(cam)
        assert r.mask.all() and h.mask.all()
        xy, _ = cam.undistorted_normalized()
        ze = h.t.reshape(-1) / np.sqrt(1 + (xy ** 2).sum(1))
        tri = np.asarray(mesh[0])[np.asarray(mesh[1])[h.face_id.ravel()]] - cam.center
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        d = np.concatenate([xy, np.ones((len(xy), 1))], 1) @ cam.R  # ray directions (x, y, 1), world axes
        cos = np.abs((n * d).sum(1)) / np.linalg.norm(n, axis=1) / np.linalg.norm(d, axis=1)
        tol = depth_tolerance(r, ze, cos, np.linalg.norm(tri, axis=2).max(1))
        assert np.all(np.abs(r.depth_f64.ravel() - ze) <= tol)


def test_georeferenced_scene_renders_camera_relative(suzanne):
    """At UTM-sized coordinates (1e6 m) float32 alone would move vertices by ~0.1 m."""
    offset = np.array([4.1e6, 5.2e5, 312.0])
    cam = _posed(_camera(160, 120, fx=150.0, fy=150.0, cx=79.5, cy=59.5), eye=(0.4, -2.2, 0.5), target=(0, 0, 0))
    geo_cam = cam.look_at(np.array([0.4, -2.2, 0.5]) + offset, offset)
    local = rasterize(cam, suzanne)
    far = rasterize(geo_cam, (suzanne.vertices + offset, suzanne.faces))
    assert np.mean(local.face_id == far.face_id) >= 0.999
    both = local.mask & far.mask & (local.face_id == far.face_id)
    assert np.abs(local.depth_f64[both] - far.depth_f64[both]).max() < 1e-5
    rep = check(geo_cam, (suzanne.vertices + offset, suzanne.faces))
    assert rep["disagreements"]["unexplained"] == 0 and rep["depth"]["same_face"]["max_over_tolerance"] <= 1.0


# ----------------------------------------------------------------------------------------- backfaces
@pytest.mark.parametrize("flip", [False, True])
def test_backface_modes_match_the_engine(flip):
    cam = _posed(_camera())
    tri = _world(cam, [[-0.5, -0.4, 2.0], [0.5, -0.3, 2.1], [0.0, 0.5, 2.2]])
    faces = [[0, 2, 1]] if not flip else [[0, 1, 2]]  # [0, 2, 1]: outward normal towards the camera
    for backface in ("count", "cull"):
        r = rasterize(cam, (tri, faces), backface=backface)
        h = Scene((tri, faces)).cast(cam, backface=backface)
        np.testing.assert_array_equal(r.mask, h.mask)
        assert r.mask.any() == (backface == "count" or not flip)


# ------------------------------------------------------------------------------------ edge cases
def test_nothing_in_front_gives_an_empty_raster():
    cam = _posed(_camera())
    behind = _world(cam, [[-0.5, -0.4, -2.0], [0.5, -0.3, -2.0], [0.0, 0.5, -2.0]])
    r = rasterize(cam, (behind, [[0, 1, 2]]))
    assert not r.mask.any() and not r.depth.any() and r.face_id.dtype == np.int32 and r.depth.dtype == np.float32


def test_mesh_reaching_behind_the_camera_plane():
    cam = _posed(_camera())
    quad = _square(_world(cam, [[-3, 0.2, -1.0], [3, 0.2, -1.0], [3, 0.2, 6.0], [-3, 0.2, 6.0]]))  # a floor
    r = rasterize(cam, quad)
    assert r.znear == pytest.approx(R.NEAR_FLOOR_REL * r.zfar) and r.stats["near_clipped"]
    rep = check(cam, quad)
    assert rep["disagreements"]["unexplained"] == 0
    assert rep["coverage"]["outside_band"]["agreement"] == 1.0


def test_tiles_give_the_same_picture(monkeypatch, suzanne):
    cam = _posed(_camera(150, 110, fx=140.0, fy=140.0, cx=74.5, cy=54.5, dist=OPENCV_SAMPLE_DIST, model="opencv"),
                 eye=(0.3, -2.0, 0.4), target=(0, 0, 0))
    whole = check_view(cam, suzanne)
    monkeypatch.setattr(RC, "TILE", 23)
    tiled = check_view(cam, suzanne)
    assert tiled.raster.stats["tiles"] > 4 and whole.raster.stats["tiles"] == 1
    np.testing.assert_array_equal(tiled.raster.face_id, whole.raster.face_id)
    # each tile has its own projection matrix, so the GPU rounds depth differently: within the tolerance
    assert tiled.report["depth"]["same_face"]["max_over_tolerance"] <= 1.0
    assert tiled.report["disagreements"]["unexplained"] == 0


def test_many_renders_in_one_process(suzanne):
    """Renderers are reused and released: sizes beyond the framebuffer cache, a release in the middle."""
    cams = [_posed(_camera(w, h, fx=0.9 * w, fy=0.9 * w, cx=w / 2 - 0.5, cy=h / 2 - 0.5), eye=(0.3, -2.2, 0.4),
                   target=(0, 0, 0)) for w, h in ((32, 24), (48, 40), (64, 48), (70, 30), (33, 77), (90, 60), (41, 41))]
    first = [rasterize(c, suzanne).face_id for c in cams]
    for k in range(5):
        if k == 2:
            R.release_renderers()
        for c, f in zip(cams, first):
            np.testing.assert_array_equal(rasterize(c, suzanne).face_id, f)
    if GL._SHARED is not None:  # EGL: one context, a bounded number of framebuffers
        assert len(GL._SHARED._renderer._framebuffers) <= GL.MAX_CACHED_FRAMEBUFFERS
    assert len(GL._RENDERERS) <= GL.MAX_CACHED_RENDERERS


# --------------------------------------------------------------------------------------------- check
def test_edge_band_is_the_3x3_neighbourhood_of_any_id_change():
    a = np.full((7, 9), -1)
    a[2:5, 3:7] = 4
    band = edge_band(a)
    expected = np.zeros_like(band)
    expected[1:6, 2:8] = True
    expected[3, 4:6] = False  # the two pixels whose 3x3 neighbourhood is all face 4
    np.testing.assert_array_equal(band, expected)


def test_check_report_and_files(tmp_path, suzanne):
    cam = _posed(_camera(160, 120, fx=164.4, fy=164.4, cx=79.6, cy=59.4, dist=OPENCV_SAMPLE_DIST, model="opencv"),
                 eye=(0.4, -2.0, 0.5), target=(0, 0, 0))
    result = check_view(cam, suzanne)
    rep = result.report
    for key in ("pixels", "coverage", "face_id", "depth", "faces", "disagreements"):
        assert key in rep
    assert rep["coverage"]["outside_band"]["agreement"] == 1.0
    assert rep["disagreements"]["unexplained"] == 0
    assert rep["disagreements"]["pixels"] == (rep["disagreements"]["resampling"] + rep["disagreements"]["tie"]
                                              + rep["disagreements"]["sub_pixel_edge"])
    folder = write_check(result, tmp_path, "view 1")
    assert sorted(p.name for p in folder.iterdir()) == ["check.json", "diff.png"]
    assert json.loads((folder / "check.json").read_text()) == json.loads(json.dumps(rep))
    import cv2

    png = cv2.imread(str(folder / "diff.png"))
    assert png.shape == (cam.height, cam.width, 3)


# ----------------------------------------------------------------------------------------------- CLI
def _obj(path: Path, mesh, shift) -> Path:
    with open(path, "w") as fh:
        for v in mesh.vertices + shift:
            fh.write(f"v {v[0]:.9f} {v[1]:.9f} {v[2]:.9f}\n")
        for f in mesh.faces + 1:
            fh.write(f"f {f[0]} {f[1]} {f[2]}\n")
    return path


def test_cli_check_writes_each_view(tmp_path, calib_dir, suzanne, capsys):
    from visibility.cli import main

    mesh = _obj(tmp_path / "suzanne.obj", suzanne, [0.1, -0.1, 1.4])  # in front of the camera at the origin
    out = tmp_path / "out"
    rc = main(["check", "--mesh", str(mesh), "--calib", str(calib_dir / "ros_camera_info_kodak_sp360.yaml"),
               "--out", str(out), "--scale", "0.25"])
    assert rc == 0, capsys.readouterr().err
    rep = json.loads((out / "kodak" / "check.json").read_text())
    assert rep["disagreements"]["unexplained"] == 0 and rep["coverage"]["engine_pixels"] > 100
    assert (out / "kodak" / "diff.png").is_file()
    assert "kodak: coverage" in capsys.readouterr().out

    rc = main(["check", "--mesh", str(tmp_path / "missing.obj"), "--calib",
               str(calib_dir / "ros_camera_info_kodak_sp360.yaml"), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("visibility: error:") and err.count("\n") == 1
    rc = main(["check", "--mesh", str(mesh), "--calib", str(calib_dir / "ros_camera_info_kodak_sp360.yaml"),
               "--out", str(out), "--views", "nope"])
    err = capsys.readouterr().err
    assert rc == 2 and "nope" in err and err.count("\n") == 1


def _run(code: str, env: dict, timeout=300) -> subprocess.CompletedProcess:
    path = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.run([sys.executable, "-c", code], env={**env, "PYTHONPATH": path}, capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def test_cli_check_without_opengl_is_one_line_and_status_2(tmp_path, calib_dir, suzanne):
    mesh = _obj(tmp_path / "suzanne.obj", suzanne, [0.1, -0.1, 1.4])
    env = {**os.environ, GL.PLATFORM_ENV: "no-such-platform"}
    proc = _run("import sys; from visibility.cli import main; sys.exit(main(sys.argv[1:]))".replace(
        "sys.argv[1:]", repr(["check", "--mesh", str(mesh), "--calib",
                              str(calib_dir / "ros_camera_info_kodak_sp360.yaml"), "--out", str(tmp_path / "o")])),
        env)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("visibility: error:") and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "o").exists()


def test_platform_is_chosen_when_the_user_has_not():
    env = {k: v for k, v in os.environ.items() if k != GL.PLATFORM_ENV}
    proc = _run("import os; from visibility.raster import ensure_available; p = ensure_available(); "
                "print(p, os.environ['PYOPENGL_PLATFORM'])", env)
    assert proc.returncode == 0, proc.stderr
    chosen, env_value = proc.stdout.split()
    assert chosen in GL.PLATFORMS and env_value == chosen


def _pyopengl_version() -> tuple:
    from importlib.metadata import version  # not ``import OpenGL``: the platform is chosen before that

    return tuple(int(x) for x in version("PyOpenGL").split(".")[:3] if x.isdigit())


@pytest.mark.xfail(_pyopengl_version() < (3, 1, 5), strict=True,
                   reason="pyrender's OSMesa platform needs OSMesaCreateContextAttribs, which PyOpenGL has "
                          "from 3.1.5 on (pyrender 0.1.45 pins 3.1.0); EGL is the default")
def test_osmesa_fallback_draws_the_same_picture(tmp_path, suzanne):
    np.savez(tmp_path / "m.npz", v=suzanne.vertices, f=suzanne.faces)
    code = ("import numpy as np; from calib import Camera; from visibility.raster import rasterize; "
            f"m = np.load({str(tmp_path / 'm.npz')!r}); "
            "c = Camera([[150., 0, 79.5], [0, 150., 59.5], [0, 0, 1]], width=160, height=120)"
            ".look_at((0.4, -2.2, 0.5), (0, 0, 0)); "
            f"np.save({str(tmp_path / 'ids.npy')!r}, rasterize(c, (m['v'], m['f'])).face_id)")
    proc = _run(code, {**os.environ, GL.PLATFORM_ENV: "osmesa"})
    assert proc.returncode == 0, proc.stderr
    cam = Camera([[150., 0, 79.5], [0, 150., 59.5], [0, 0, 1]], width=160, height=120).look_at((0.4, -2.2, 0.5),
                                                                                               (0, 0, 0))
    assert np.mean(np.load(tmp_path / "ids.npy") == rasterize(cam, suzanne).face_id) >= 0.999
