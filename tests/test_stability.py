"""Stability suite: where each ray/triangle method fails, in float32 and float64 (issue 5).

Every case is seeded geometry from ``visibility.kernels.cases`` or a small engine scene; each is measured
once for every method x precision (module fixture ``table``) as failures / trials. The default
configuration must show zero failures in every case; the other configurations' rates are recorded in
README.md (section "Ray/triangle methods") and held only loosely here (watertight never leaks; the known-weak methods do fail where
they are known to), so the suite shows it can tell methods apart.

    python tests/test_stability.py          # prints the table as markdown (README.md (section "Ray/triangle methods"))
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from conftest import data_dir  # noqa: E402  (first: it sets the numba cache before numba loads)
from calib import Camera  # noqa: E402
from visibility import Scene  # noqa: E402
from visibility.accel import tiles  # noqa: E402
from visibility.kernels import cases  # noqa: E402
from visibility.kernels.methods import DEFAULT_METHOD, METHODS, PRECISIONS, dtype_of, method_pairs  # noqa: E402
from visibility.kernels.reference import closest_hits  # noqa: E402
from helpers import pinhole, unit_mesh  # noqa: E402

CONFIGS = [(m, p) for m in METHODS for p in PRECISIONS]
DEFAULT = (DEFAULT_METHOD, "float64")
CLOSED_MESHES = ["cow.obj", "fandisk.obj", "homer.obj", "nefertiti.obj", "rocker-arm.obj"]
OPENCV_SAMPLE_K = [[657.46697810243404, 0, 319.5], [0, 657.46697810243404, 239.5], [0, 0, 1]]
OPENCV_SAMPLE_DIST = [-0.41802327018241026, 0.50715243805833121, 0, 0, -0.57843596847939704]
#: The sample with k3 = -1: the distortion folds over at r = 0.729, inside the image's corners (r = 0.727
#: undistorted for the sample): 1.3 % of the pixels lie beyond the fold and are invalid.
FOLD_OVER_DIST = [-0.41802327018241026, 0.50715243805833121, 0, 0, -1.0]

#: Two hits of one ray on different faces are a tie (the same point, e.g. an edge) within this relative
#: distance; float32 resolves ~6e-8 of t, and rounding the vertices moves a hit by a few times that.
TIE_REL = {"float64": 1e-9, "float32": 1e-5}
#: A depth is wrong beyond this relative error: ten steps of the float32 depth map the engine writes.
DEPTH_REL = 1e-6
#: A hit's barycentric point must project back within this many pixels of its pixel.
REPROJECT_PX = 1e-3

#: Rows of the table, in order: (key, label, counted as a failure?).
CASES = [
    ("edge_miss", "edges/vertices of closed meshes: misses", True),
    ("edge_double", "edges of closed meshes: double hits at different depths", True),
    ("random_edges", "random shared edges and vertex fans, 1e-2..1e4: misses", True),
    ("grazing", "grazing rays, 1e-6..1e-1 rad: misses or depth off", True),
    ("slivers", "slivers and needles, aspect 1e-8..1e-2: misses", True),
    ("zero_area", "zero-area triangles in a mesh: any hit", True),
    ("zero_area_kernel", "zero-area triangles, kernel alone (the scene skips them first): any hit", False),
    ("georef", "georeferenced offsets 5e5, 5e6 (50-unit object): face ids change", True),
    ("tiny_far", "tiny far triangles, gap 1e-6..1e-3 of t: wrong or no winner", True),
    ("coplanar_dup", "coplanar duplicates: the smaller id does not win", True),
    ("coplanar_depth", "coplanar overlap: misses or depth off", True),
    ("coplanar_zfight", "coplanar overlap: the larger id wins (z-fighting, not a failure)", False),
    ("distortion", "OpenCV sample distortion: wrong pixels", True),
    ("fold_over", "fold-over inside the image: wrong pixels", True),
    ("on_plane", "camera on a triangle's plane: wrong pixels", True),
    ("inside", "camera inside a closed mesh: wrong pixels, edge leaks", True),
    ("crossing", "triangles crossing the camera plane: wrong pixels", True),
    ("depth_range", "huge depth range (0.1 .. 1e4, gap 1e-5): wrong pixels", True),
    ("wide_fisheye", "fisheye past 90 degrees (TUM-VI double sphere) inside a closed mesh: wrong pixels, misses",
     True),
    ("wide_pano", "equirectangular panorama inside a room: wrong pixels, misses", True),
]
#: Cases of cameras whose rays are unit directions: only the engine's own kernel runs on them (the other
#: methods run in the planar loops only), so only the default configuration is measured.
DEFAULT_ONLY = {"wide_fisheye", "wide_pano"}


def pairs(config, inputs, cull_back=False):
    """``method_pairs`` of a configuration on float64 ``cases.pair_inputs``, rounded to its precision."""
    method, precision = config
    dt = dtype_of(precision)
    args = [np.ascontiguousarray(x, dtype=dt) for x in inputs]
    return method_pairs(METHODS[method], *args, cull_back)


def closest_of(*results):
    """Closest hit over faces 0, 1, ... evaluated separately (equal t: the smaller index): (index, t)."""
    t = np.stack([r[0] for r in results])
    idx = np.argmin(t, axis=0)  # first minimum: the smaller index on ties
    best = t[idx, np.arange(t.shape[1])]
    return np.where(np.isfinite(best), idx, -1), best


def cast(scene, camera, config, backface="count"):
    return scene.cast(camera, backface=backface, method=config[0], precision=config[1])


def wrong_pixels(face_id, t, ref_face, ref_t, precision):
    """Rays whose face differs from the reference and is not a tie (both hit within TIE_REL); flat arrays."""
    f, t = np.ravel(face_id), np.ravel(t)
    with np.errstate(invalid="ignore"):  # inf - inf where both miss
        tie = (f >= 0) & (ref_face >= 0) & (np.abs(t - ref_t) <= TIE_REL[precision] * ref_t)
    return (f != ref_face) & ~tie


def _rays_through(cam, targets):
    """Undistorted normalised coordinates of the rays from ``cam``'s centre through world ``targets``."""
    p = (targets - cam.center) @ cam.R.T
    return p[:, :2] / p[:, 2:3]


# ------------------------------------------------------------------------------------------- cases
def case_edges(ctx, rates):
    """Rays through shared edges and vertices of the closed meshes, from outside, one view each."""
    rng = np.random.default_rng(7)
    miss = {c: 0 for c in CONFIGS}
    double = {c: 0 for c in CONFIGS}
    n_all = n_edge = 0
    for name in CLOSED_MESHES:
        v, f = ctx["meshes"][name]
        scene = Scene((v, f))
        direction = rng.normal(size=3)
        centre = 2.5 * direction / np.linalg.norm(direction)
        cam = pinhole(64, 64).look_at(centre, (0, 0, 0))
        targets, edge_faces = cases.edge_and_vertex_targets(v, f, centre, 1, rng)
        xy = _rays_through(cam, targets)
        n = len(xy)
        rel = scene.mesh.relative_to(cam.center)
        # the two incident faces of each edge point, one ray each, for double hits
        ne = len(edge_faces)
        d = targets[:ne] - cam.center
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        tri = [[rel[f[edge_faces[:, k], j]] for j in range(3)] for k in range(2)]
        for config in CONFIGS:
            face_id, _, _, _, _ = tiles.cast_camera(rel, scene.mesh.faces, scene.face_ok, cam.R, cam.K, n, 1, xy,
                                                    np.ones(n, bool), False, *config)
            miss[config] += int(np.sum(face_id < 0))
            t0 = pairs(config, cases.pair_inputs(*tri[0], d, cam.R))[0]
            t1 = pairs(config, cases.pair_inputs(*tri[1], d, cam.R))[0]
            both = np.isfinite(t0) & np.isfinite(t1)
            with np.errstate(invalid="ignore"):
                apart = np.abs(t0 - t1) > TIE_REL[config[1]] * np.minimum(t0, t1)
            double[config] += int(np.sum(both & apart))
        n_all += n
        n_edge += ne
    rates["edge_miss"] = {c: (miss[c], n_all) for c in CONFIGS}
    rates["edge_double"] = {c: (double[c], n_edge) for c in CONFIGS}


def case_random_edges(ctx, rates):
    rng = np.random.default_rng(2026)
    A, B, C, D, d = cases.shared_edges(rng, 40_000)
    R = cases.camera_frames(d, rng)
    e0, e1 = cases.pair_inputs(A, B, C, d, R), cases.pair_inputs(B, A, D, d, R)
    keep = cases.in_front(e0, e1)
    e0, e1 = cases.select(e0, keep), cases.select(e1, keep)
    fa, fb, fc, fd, fan = cases.vertex_fans(rng, 1500)
    fins = cases.pair_inputs(fa, fb, fc, fd, cases.camera_frames(fd, rng))
    whole = np.ones(int(fan.max()) + 1, bool)  # fans with every face in front
    np.logical_and.at(whole, fan, cases.in_front(fins))
    out = {}
    for config in CONFIGS:
        t0, t1 = pairs(config, e0)[0], pairs(config, e1)[0]
        leaks = int(np.sum(~(np.isfinite(t0) | np.isfinite(t1))))
        tf = pairs(config, fins)[0]
        hit_fan = np.zeros(len(whole), bool)
        np.logical_or.at(hit_fan, fan, np.isfinite(tf))
        out[config] = (leaks + int(np.sum(whole & ~hit_fan)), len(t0) + int(whole.sum()))
    rates["random_edges"] = out


def case_grazing(ctx, rates):
    rng = np.random.default_rng(5)
    a, b, c, d, t_true, _ = cases.grazing(rng, 20_000)
    inputs = cases.pair_inputs(a, b, c, d, cases.camera_frames(d, rng))
    keep = cases.in_front(inputs)
    inputs, t_true = cases.select(inputs, keep), t_true[keep]
    out = {}
    for config in CONFIGS:
        t = pairs(config, inputs)[0]
        bad = ~np.isfinite(t) | ~(np.abs(t - t_true) <= DEPTH_REL * t_true)
        out[config] = (int(bad.sum()), len(t))
    rates["grazing"] = out


def case_slivers(ctx, rates):
    rng = np.random.default_rng(6)
    a, b, c, d, _, _ = cases.slivers_and_needles(rng, 20_000)
    inputs = cases.pair_inputs(a, b, c, d, cases.camera_frames(d, rng))
    inputs = cases.select(inputs, cases.in_front(inputs))
    rng = np.random.default_rng(8)
    za, zb, zc, zd = cases.zero_area(rng, 10_000)
    zinputs = cases.pair_inputs(za, zb, zc, zd, cases.camera_frames(zd, rng))
    zinputs = cases.select(zinputs, cases.in_front(zinputs))
    out, zout = {}, {}
    for config in CONFIGS:
        t = pairs(config, inputs)[0]
        out[config] = (int(np.sum(~np.isfinite(t))), len(t))
        tz = pairs(config, zinputs)[0]
        zout[config] = (int(np.sum(~np.isinf(tz))), len(tz))
    rates["slivers"] = out
    rates["zero_area_kernel"] = zout


def case_zero_area_mesh(ctx, rates):
    """Zero-area faces (repeated vertices, exactly collinear points) in front of a wall, in a mesh: the
    scene marks them degenerate and no method ever sees them; every pixel shows the wall."""
    rng = np.random.default_rng(14)
    n = 400
    unit = 2.0 ** -7  # a dyadic grid: the degeneracy is exact
    A = rng.integers(-96, 96, size=(n, 3)) * unit + np.array([0.0, 0.0, 2.0])
    B = A + rng.integers(1, 32, size=(n, 3)) * unit
    C = np.where((rng.random(n) < 0.5)[:, None], B, A + 2 * (B - A))
    tri = np.stack([A, B, C], axis=1)
    wall = np.array([[-50, -50, 5.0], [50, -50, 5.0], [50, 50, 5.0], [-50, 50, 5.0]])
    v = np.concatenate([wall, tri.reshape(-1, 3)])
    f = np.concatenate([[[0, 1, 2], [0, 2, 3]], 4 + np.arange(3 * len(tri)).reshape(-1, 3)])
    scene = Scene((v, f))
    assert scene.mesh.n_degenerate == len(tri)
    cam = pinhole(48, 36, 1.0)
    out = {}
    for config in CONFIGS:
        fid = cast(scene, cam, config).face_id
        out[config] = (int(np.sum(fid >= 2) + np.sum(fid < 0)), fid.size)
    rates["zero_area"] = out


def case_georeferenced(ctx, rates):
    v, f = ctx["meshes"]["cow.obj"]
    v = v * 50.0
    cam = pinhole(160, 120).look_at((20.0, -80.0, 15.0), (0, 0, 0))
    near = Scene((v, f))
    out = {c: [0, 0] for c in CONFIGS}
    for offset in (np.array([5e5, 5e5, 100.0]), np.array([5e6, 5e6, 100.0])):
        far = Scene((v + offset, f))
        far_cam = cam.look_at(np.array([20.0, -80.0, 15.0]) + offset, offset)
        for config in CONFIGS:
            h0 = cast(near, cam, config)
            h1 = cast(far, far_cam, config)
            wrong = wrong_pixels(h1.face_id, h1.t, h0.face_id.ravel(), h0.t.ravel(), config[1])
            out[config][0] += int(wrong.sum())
            out[config][1] += int(np.sum(h0.mask | h1.mask))
    rates["georef"] = {c: tuple(x) for c, x in out.items()}


def case_tiny_far(ctx, rates):
    rng = np.random.default_rng(9)
    front, back, d, _ = cases.tiny_far_pairs(rng, 20_000)
    R = cases.camera_frames(d, rng)
    ib, if_ = cases.pair_inputs(*back, d, R), cases.pair_inputs(*front, d, R)
    keep = cases.in_front(ib, if_)
    ib, if_, d = cases.select(ib, keep), cases.select(if_, keep), d[keep]
    out = {}
    for config in CONFIGS:
        rb = pairs(config, ib)  # index 0: the back face has the smaller id
        rf = pairs(config, if_)
        idx, _ = closest_of(rb, rf)
        out[config] = (int(np.sum(idx != 1)), len(d))
    rates["tiny_far"] = out


def case_coplanar(ctx, rates):
    rng = np.random.default_rng(10)
    first, second, d = cases.coplanar_pairs(rng, 20_000)
    R = cases.camera_frames(d, rng)
    i0, i1 = cases.pair_inputs(*first, d, R), cases.pair_inputs(*second, d, R)
    keep = cases.in_front(i0, i1)
    i0, i1, d = cases.select(i0, keep), cases.select(i1, keep), d[keep]
    dup, depth, zfight = {}, {}, {}
    for config in CONFIGS:
        r0 = pairs(config, i0)
        idx, _ = closest_of(r0, r0)
        dup[config] = (int(np.sum(idx != 0)), len(d))
        r1 = pairs(config, i1)
        idx, t = closest_of(r0, r1)
        with np.errstate(invalid="ignore"):
            off = ~(np.abs(r0[0] - r1[0]) <= TIE_REL[config[1]] * t)
        depth[config] = (int(np.sum((idx < 0) | off)), len(d))
        zfight[config] = (int(np.sum(idx == 1)), len(d))
    rates["coplanar_dup"] = dup
    rates["coplanar_depth"] = depth
    rates["coplanar_zfight"] = zfight


def _distortion_rates(ctx, dist, seed):
    """Wrong pixels of a distorted camera: an invalid pixel that hits, a face that differs from the float64
    brute force (a random sample of pixels, ties aside), or a hit whose barycentric point projects back
    more than REPROJECT_PX from its pixel."""
    v, f = ctx["meshes"]["cow.obj"]
    scene = Scene((v, f))
    cam = Camera(OPENCV_SAMPLE_K, dist, "opencv", 640, 480).look_at((0.5, -1.0, 0.3), (0, 0, 0))
    xy, valid = cam.undistorted_normalized()  # once: the same rays for every configuration
    origins, dirs, _ = cam.pixel_rays()
    rng = np.random.default_rng(seed)
    sample = rng.choice(np.flatnonzero(valid), 600, replace=False)
    ref = closest_hits(origins[sample], dirs[sample], v, f)
    grid = cam.pixel_grid()
    rel = scene.mesh.relative_to(cam.center)
    out = {}
    for config in CONFIGS:
        fid, t, _, bary, _ = tiles.cast_camera(rel, scene.mesh.faces, scene.face_ok, cam.R, cam.K, cam.width,
                                               cam.height, xy, valid, False, *config)
        bad = np.zeros(len(fid), bool)
        bad[~valid] = fid[~valid] >= 0
        hit = np.flatnonzero(fid >= 0)
        tri = v[f[fid[hit]]]
        u, w = bary[hit].astype(float).T
        P = (1 - u - w)[:, None] * tri[:, 0] + u[:, None] * tri[:, 1] + w[:, None] * tri[:, 2]
        px, front = cam.project(P)
        bad[hit] |= ~front | ~(np.linalg.norm(px - grid[hit], axis=1) <= REPROJECT_PX)
        bad[sample] |= wrong_pixels(fid[sample], t[sample], ref.face_id, ref.t, config[1])
        out[config] = (int(bad.sum()), len(fid))
    return out, int((~valid).sum())


def case_distortion(ctx, rates):
    rates["distortion"], _ = _distortion_rates(ctx, OPENCV_SAMPLE_DIST, 11)
    rates["fold_over"], n_invalid = _distortion_rates(ctx, FOLD_OVER_DIST, 12)
    assert n_invalid > 0, "the fold-over camera must have pixels beyond the fold"


def case_on_plane(ctx, rates):
    """A triangle in a plane through the camera centre (edge-on: zero apparent area) in front of a wall.
    Every pixel must see the wall, or the edge-on triangle at a point that lies on it."""
    W, H = 64, 48
    cam = pinhole(W, H, 1.0, cy=24.0)  # row 24 is exactly the plane y = 0 of the camera
    frames = []
    # exactly coplanar (camera frame = world, the plane y = 0), and the same at a generic pose and offset
    frames.append((np.eye(3), np.zeros(3)))
    frames.append((cam.look_at((3.7, -1.2, 0.4), (4.0, 2.0, 0.9)).R, np.array([3.7, -1.2, 0.4])))
    tri_cam = np.array([[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 3.0]])
    wall_cam = np.array([[-50, -50, 5.0], [50, -50, 5.0], [50, 50, 5.0], [-50, 50, 5.0]])
    out = {c: [0, 0] for c in CONFIGS}
    for R, C in frames:
        v = np.concatenate([tri_cam, wall_cam]) @ R + C
        f = np.array([[0, 1, 2], [3, 4, 5], [3, 5, 6]])
        c = Camera(cam.K, width=W, height=H, R=R, t=-R @ C)
        scene = Scene((v, f))
        _, dirs, _ = c.pixel_rays()
        A, B, Cc = v[f[0]]
        n = np.cross(B - A, Cc - A)
        n /= np.linalg.norm(n)
        for config in CONFIGS:
            h = cast(scene, c, config)
            fid, t = h.face_id.ravel(), h.t.ravel()
            P = c.center + t[:, None] * dirs
            on_tri = np.abs((P - A) @ n) <= TIE_REL[config[1]] * np.maximum(t, 1.0)
            wall = (fid >= 1) & (np.abs((P - v[3]) @ (R.T @ [0, 0, 1.0])) <= TIE_REL[config[1]] * t)
            good = wall | ((fid == 0) & on_tri)
            out[config][0] += int(np.sum(~good))
            out[config][1] += len(fid)
    rates["on_plane"] = {c: tuple(x) for c, x in out.items()}


def case_inside(ctx, rates):
    """A camera inside a closed sphere: every pixel sees it (as the brute force), and rays through its edges
    and vertices from inside do not leak."""
    sphere = trimesh.creation.icosphere(3)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    scene = Scene((v, f))
    centre = np.array([0.1, -0.2, 0.05])
    cam = pinhole(48, 36, 0.4).look_at(centre, (0.3, 1.0, 0.2))
    origins, dirs, _ = cam.pixel_rays()
    ref = closest_hits(origins, dirs, v, f)
    rng = np.random.default_rng(13)
    targets, _ = cases.edge_and_vertex_targets(v, f[:, ::-1], centre, 2, rng)  # faces seen from inside
    p = (targets - centre) @ cam.R.T
    targets = targets[p[:, 2] > 0.2 * np.linalg.norm(p, axis=1)]  # in front of the camera
    xy = _rays_through(cam, targets)
    rel = scene.mesh.relative_to(cam.center)
    out = {}
    for config in CONFIGS:
        h = cast(scene, cam, config)
        bad = int(np.sum(wrong_pixels(h.face_id, h.t, ref.face_id, ref.t, config[1]) | ~h.mask.ravel()))
        fid, _, _, _, _ = tiles.cast_camera(rel, scene.mesh.faces, scene.face_ok, cam.R, cam.K, len(xy), 1, xy,
                                            np.ones(len(xy), bool), False, *config)
        out[config] = (bad + int(np.sum(fid < 0)), h.face_id.size + len(xy))
    rates["inside"] = out


def case_crossing(ctx, rates):
    """Random triangles around the camera, many with a vertex behind it, against the float64 brute force."""
    out = {c: [0, 0] for c in CONFIGS}
    for seed in range(6):
        v, f = cases.faces_around_origin(np.random.default_rng(100 + seed))
        cam = pinhole(48, 36, 0.5).look_at((0, 0, 0), (0, 1, 0))
        scene = Scene((v, f))
        origins, dirs, _ = cam.pixel_rays()
        ref = closest_hits(origins, dirs, v, f)
        for config in CONFIGS:
            h = cast(scene, cam, config)
            out[config][0] += int(np.sum(wrong_pixels(h.face_id, h.t, ref.face_id, ref.t, config[1])))
            out[config][1] += h.face_id.size
    rates["crossing"] = {c: tuple(x) for c, x in out.items()}


def depth_range_scene():
    """A small near quad at z = 0.1 over part of the image, and far away two parallel walls 1e-5 of their
    depth apart (z = 1e4 and 1.00001e4). The back wall has the smaller face ids: a tie shows it."""
    def quad(z, half, ox=0.0):
        return np.array([[ox - half, -half, z], [ox + half, -half, z], [ox + half, half, z], [ox - half, half, z]])
    v = np.concatenate([quad(1e4 * (1 + 1e-5), 5e3), quad(1e4, 5e3), quad(0.1, 0.02, -0.03)])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [8, 9, 10], [8, 10, 11]])
    expected = {"back": (0, 1), "front": (2, 3), "near": (4, 5)}
    return v, f, expected


def case_depth_range(ctx, rates):
    v, f, expected = depth_range_scene()
    cam = pinhole(64, 48, 1.0)
    scene = Scene((v, f))
    out = {}
    for config in CONFIGS:
        fid = cast(scene, cam, config).face_id
        out[config] = (int(np.sum(np.isin(fid, expected["back"]) | (fid < 0))), fid.size)
    rates["depth_range"] = out
    ctx["depth_range_scene"] = (v, f, cam, expected)


def raster_depth_range(ctx):
    """The same scene through the rasterizer (24-bit depth over [znear, zfar]): (failures, trials, step)."""
    try:
        from visibility.raster import RasterUnavailable, rasterize
    except ImportError:
        return None
    v, f, cam, expected = ctx["depth_range_scene"]
    try:
        r = rasterize(cam, (v, f))
    except RasterUnavailable:
        return None
    fid = r.face_id
    return int(np.sum(np.isin(fid, expected["back"]) | (fid < 0))), fid.size, r.depth_bound


def _wide_rate(scene, cam):
    """Wrong pixels of a direction camera against the brute force (ties aside), misses of valid rays
    inside a closed surface, and valid pixels that differ from ``cast_rays`` or between the two paths."""
    origins, dirs, valid = cam.pixel_rays()
    ref = closest_hits(origins[valid], dirs[valid], scene.mesh.vertices, scene.mesh.faces)
    bad = np.zeros(int(valid.sum()), bool)
    rays = scene.cast_rays(origins[valid], dirs[valid])
    for path in ("tiles", "bvh"):
        h = scene.cast(cam, path=path)
        fid, t = h.face_id.ravel()[valid], h.t.ravel()[valid]
        bad |= wrong_pixels(fid, t, ref.face_id, ref.t, "float64") | (fid < 0)
        bad |= (fid != rays.face_id) | (t != rays.t)
    return int(bad.sum()), len(bad)


def case_wide(ctx, rates):
    """Cameras that see past 90 degrees, cast through the faces of a cube: a TUM-VI fisheye (the real
    calibration file, scaled to 96 x 96) inside closed meshes, and a full panorama inside a box room."""
    import calib

    fish = calib.load_cameras(data_dir() / "calib" / "basalt" / "tumvi_512_ds_calib.json")[0].scaled(96 / 512)
    fails = trials = 0
    for name in CLOSED_MESHES[:3]:
        v, f = ctx["meshes"][name]
        scene = Scene((v, f))
        centre = np.zeros(3)  # the box centre of the unit mesh, inside each of these closed meshes
        for look in ((0.3, -1.0, 0.1), (1.0, 0.4, -0.2)):
            cam = Camera(fish.K, fish.dist, fish.model, fish.width, fish.height).look_at(centre, np.array(look))
            a, b = _wide_rate(scene, cam)
            fails, trials = fails + a, trials + b
    rates["wide_fisheye"] = {DEFAULT: (fails, trials)}
    room = trimesh.creation.box(extents=(10.0, 8.0, 3.0))
    for _ in range(3):
        room = room.subdivide()
    v, f = np.asarray(room.vertices), np.asarray(room.faces)[:, ::-1]
    scene = Scene((v, f))
    pano = Camera.equirectangular(128, 64)
    fails = trials = 0
    for eye in ((0.3, 0.2, 0.1), (-3.0, 2.5, -1.0)):
        cam = Camera(pano.K, pano.dist, pano.model, 128, 64).look_at(np.array(eye), np.array(eye) + (1.0, 0.3, 0.0))
        a, b = _wide_rate(scene, cam)
        fails, trials = fails + a, trials + b
    rates["wide_pano"] = {DEFAULT: (fails, trials)}


ALL_CASES = (case_edges, case_random_edges, case_grazing, case_slivers, case_zero_area_mesh, case_georeferenced,
             case_tiny_far,
             case_coplanar, case_distortion, case_on_plane, case_inside, case_crossing, case_depth_range, case_wide)


def measure(mesh_dir: Path):
    """Every case for every configuration: ({case: {config: (failures, trials)}}, seconds per case)."""
    ctx = {"meshes": {name: unit_mesh(mesh_dir / name) for name in CLOSED_MESHES}}
    rates, seconds = {}, {}
    for fn in ALL_CASES:
        t0 = time.perf_counter()
        fn(ctx, rates)
        seconds[fn.__name__] = time.perf_counter() - t0
    rates["raster_depth_range"] = raster_depth_range(ctx)
    return rates, seconds


def fmt_rate(fails, trials):
    if fails == 0:
        return "0"
    r = fails / trials
    return f"{100 * r:.2g}%" if r >= 1e-3 else f"{r:.1e}"


def markdown_table(rates):
    head = "| case | trials | " + " | ".join(f"{m} {p[5:]}" for m, p in CONFIGS) + " |"
    lines = [head, "|" + "---|" * (len(CONFIGS) + 2)]
    for key, label, _ in CASES:
        row = rates[key]
        trials = next(iter(row.values()))[1]
        lines.append(f"| {label} | {trials} | " + " | ".join(fmt_rate(*row[c]) if c in row else "-"
                                                              for c in CONFIGS) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def table(mesh_dir):
    rates, _ = measure(mesh_dir)
    return rates


@pytest.mark.parametrize("key", [k for k, _, counted in CASES if counted])
def test_default_has_zero_failures(table, key):
    fails, trials = table[key][DEFAULT]
    assert trials > 0
    assert fails == 0, f"default {DEFAULT}: {fails} of {trials} fail in {key!r}"


def test_every_case_covers_every_configuration(table):
    for key, _, _ in CASES:
        assert set(table[key]) == ({DEFAULT} if key in DEFAULT_ONLY else set(CONFIGS)), key


@pytest.mark.parametrize("precision", PRECISIONS)
def test_watertight_never_leaks(table, precision):
    for key in ("edge_miss", "random_edges", "inside"):
        assert table[key][("watertight", precision)][0] == 0, key


def test_the_suite_tells_methods_apart(table):
    """The known weaknesses show: plain float64 M-T leaks on random shared edges, the paper's threshold
    drops small and grazing triangles, the 2D method loses faces crossing the camera plane, and float32
    cannot separate tiny far triangles from what lies just behind them."""
    assert table["random_edges"][("moller_trumbore", "float64")][0] > 0
    assert table["grazing"][("moller_trumbore_eps", "float64")][0] > 0
    assert table["slivers"][("moller_trumbore_eps", "float64")][0] > 0
    assert table["crossing"][("barycentric_2d", "float64")][0] > 0
    for method in METHODS:
        assert table["tiny_far"][(method, "float32")][0] > 0, method
        # float64 resolves the gaps; only the paper's threshold still drops the tiny triangles
        assert (table["tiny_far"][(method, "float64")][0] == 0) == (method != "moller_trumbore_eps"), method


def test_rasterizer_depth_range_is_recorded(table):
    """The rasterizer's 24-bit depth cannot separate walls 1e-5 apart at 1e4 with znear at 0.1, the ray
    casters all can (test_default_has_zero_failures covers the default). Skipped without OpenGL."""
    r = table["raster_depth_range"]
    if r is None:
        pytest.skip("no headless OpenGL platform, or no visibility.raster")
    fails, _, step = r
    assert step > 1e-5 * 1e4, "one depth step is wider than the gap"
    assert fails > 0


# ----------------------------------------------------------------- model no more than the scene needs
def _unit_tri_mesh(height, r):
    """One triangle of base 1 and the given height, centred ``r`` in front of the camera centre (origin)."""
    v = np.array([[-0.5, 0.0, r], [0.5, 0.0, r], [0.0, height, r]])
    return v, np.array([[0, 1, 2]]), np.ones(1, bool)


def test_float32_rule_at_both_sides_of_each_threshold():
    from visibility.kernels import methods as M
    f_star = M.FLOAT32_PIXEL_TOL / (2 * np.sqrt(3) * M.EPS32)  # ~4.8e3 px
    v, f, ok = _unit_tri_mesh(0.5, 10.0)
    assert M.float32_suffices(v, f, ok, 0.8 * f_star)
    assert not M.float32_suffices(v, f, ok, 1.25 * f_star)
    # shape: sqrt(3) EPS32 r_max / h_min against the tolerance, at a focal length well inside the pixel rule
    h_star = np.sqrt(3) * M.EPS32 * 10.0 / M.FLOAT32_SHAPE_TOL
    for h, expected in ((1.25 * h_star, True), (0.8 * h_star, False)):
        v, f, ok = _unit_tri_mesh(h, 10.0)
        b = M.float32_error_bounds(v, f, ok, 1000.0)
        assert b["pixel_px"] <= M.FLOAT32_PIXEL_TOL
        assert M.float32_suffices(v, f, ok, 1000.0) is expected, (h, b)


def _float32_vs_float64(scene, cam):
    h64 = cast(scene, cam, (DEFAULT_METHOD, "float64"))
    h32 = cast(scene, cam, (DEFAULT_METHOD, "float32"))
    wrong = wrong_pixels(h32.face_id, h32.t, h64.face_id.ravel(), h64.t.ravel(), "float32")
    both = (h32.face_id == h64.face_id) & h64.mask
    depth = np.abs(h32.t[both] / h64.t[both] - 1).max() if both.any() else 0.0
    return wrong.sum() / max(int(h64.mask.sum()), 1), depth, h64


def test_float32_where_the_rule_allows_it_matches_float64(mesh_dir):
    from visibility.kernels import methods as M
    v, f = unit_mesh(mesh_dir / "stanford-bunny.obj")
    scene = Scene((v, f))
    cam = pinhole(160, 120).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    assert M.float32_suffices(scene.mesh.relative_to(cam.center), f, scene.face_ok, cam.fx)
    wrong, depth, h64 = _float32_vs_float64(scene, cam)
    assert h64.mask.mean() > 0.2
    assert wrong <= 1e-4 and depth <= 1e-5, (wrong, depth)


def test_float32_far_beyond_the_rule_is_wrong(mesh_dir):
    """A cow 1e-4 across, 1e3 away, filling the image: the rule says float64, and float32 is visibly wrong."""
    from visibility.kernels import methods as M
    v, f = unit_mesh(mesh_dir / "cow.obj", size=1e-4)
    scene = Scene((v, f))
    cam = pinhole(96, 72, 1.2e7).look_at(1e3 * np.array([0.6, -0.7, 0.39]), (0, 0, 0))  # oblique: all axes round
    b = M.float32_error_bounds(scene.mesh.relative_to(cam.center), f, scene.face_ok, cam.fx)
    assert b["pixel_px"] > M.FLOAT32_PIXEL_TOL and b["shape"] > M.FLOAT32_SHAPE_TOL
    wrong, _, h64 = _float32_vs_float64(scene, cam)
    assert h64.mask.mean() > 0.2
    assert wrong > 0.01, wrong


def test_default_precision_is_float64_on_both_sides_of_the_rule(mesh_dir):
    """float32 is not faster here (methods.DEFAULT_PRECISION, measured), so the default never takes it,
    even where float32_suffices."""
    from visibility.kernels import methods as M
    assert M.DEFAULT_PRECISION == "float64"
    for size, eye, f_factor in ((1.0, (0.5, -1.6, 0.4), 1.2), (1e-4, (0.0, -1e3, 0.0), 1.2e7)):
        v, f = unit_mesh(mesh_dir / "cow.obj", size=size)
        cam = pinhole(32, 24, f_factor).look_at(eye, (0, 0, 0))
        assert Scene((v, f)).cast(cam).stats["precision"] == "float64"


def test_zero_coefficients_take_the_pinhole_path(mesh_dir):
    v, f = unit_mesh(mesh_dir / "cow.obj")
    scene = Scene((v, f))
    K = [[90.0, 0, 39.5], [0, 90.0, 29.5], [0, 0, 1]]
    zero = Camera(K, [0, 0, 0, 0, 0], "opencv", 80, 60).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    tiny = Camera(K, [1e-9, 0, 0, 0, 0], "opencv", 80, 60).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    plain = Camera(K, width=80, height=60).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    a, b, c = scene.cast(zero), scene.cast(tiny), scene.cast(plain)
    assert a.stats["path"] == "tiles/pinhole" and c.stats["path"] == "tiles/pinhole"
    assert b.stats["path"] == "tiles/distorted"
    np.testing.assert_array_equal(a.face_id, c.face_id)
    assert (a.face_id == b.face_id).mean() > 0.999


def test_one_centre_needs_no_bvh(mesh_dir):
    v, f = unit_mesh(mesh_dir / "cow.obj")
    scene = Scene((v, f))
    cam = pinhole(32, 24).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    scene.cast(cam)
    assert scene._bvh is None, "a camera (one centre of projection) must not build the BVH"
    o, d, _ = cam.pixel_rays()
    scene.cast_rays(o, d)
    assert scene._bvh is not None


if __name__ == "__main__":
    rates, seconds = measure(data_dir() / "meshes")
    print(markdown_table(rates))
    r = rates["raster_depth_range"]
    if r is not None:
        print(f"\nrasterizer (pyrender, 24-bit depth) on the depth-range scene: {fmt_rate(r[0], r[1])} wrong "
              f"pixels, one depth step at zfar = {r[2]:.3g}")
    print("\nseconds per case:", {k: round(s, 2) for k, s in seconds.items()})
