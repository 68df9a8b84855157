"""One centre of projection: cull the faces to the camera's viewing frustum, then take the path that
suits the view.

- ``tiles``: every face left after culling gets its region of the image (``frustum``), faces are binned
  to cells (``binning``), and each pixel runs M-T against its cell's faces (``tiles``). Its cost grows
  with the faces in view and with the pixels.
- ``bvh``: each pixel's ray is traced through the scene's BVH (``camera_bvh``). Its cost grows with the
  pixels that meet the scene and only with the log of the faces, so it wins where faces outnumber pixels
  (a dense mesh seen whole, or seen small).

Both run the engine's kernel on the same vertex-minus-centre values with the same closest-hit rule, so a
pixel gets the same bits on either path; only the time differs. The choice is made from a count that
culling gives for free: the faces left after culling per valid pixel ray (``faces_per_ray``), against
``BVH_FACES_PER_RAY``. Culling is by the BVH's records when the scene has a BVH (``bvh_cull``, work that
follows what is in view), else by the boxes of the mesh's face groups when it is big and its faces come
in a spatial order (``frustum.FaceGroups``, work that mostly follows what is in view), else by the
vertices' outcodes (``frustum.cull_faces``, work that follows the mesh; the views of a cube around the
centre in one pass, ``frustum.cull_faces_views``). With both a BVH and face groups, the BVH counts the
faces for the rule and the groups list them for the tile path, in the mesh's order. Methods other than
the engine's own run in the tile loops only.
"""

from __future__ import annotations

import time

import numpy as np

from ..kernels.methods import DEFAULT_METHOD
from . import bvh_cull, camera_bvh, tiles
from .views import pinhole_rect, scattered_directions, scattered_pixels
from .frustum import cull_faces, cull_faces_views

PATHS = ("tiles", "bvh")
#: The BVH path is taken when the faces left after culling exceed this many per pixel ray: the tile path
#: then pays more to set up and bin faces than the BVH path pays to trace rays (scripts/bench_scenes.py
#: measures both paths on every scene; see README, "Scene zoo").
BVH_FACES_PER_RAY = 2.0


def choose_path(faces_after_cull: int, rays: int) -> str:
    """The path for a view with ``faces_after_cull`` faces left by culling and ``rays`` valid pixel rays."""
    return "bvh" if faces_after_cull > BVH_FACES_PER_RAY * max(rays, 1) else "tiles"


def faces_after_cull(vertices, faces, face_ok, R, K, width, height, origin, groups=None) -> int:
    """How many faces culling to the image rectangle leaves (the count the path rule takes), for a
    cheap look at a view without casting it (by the mesh's face ``groups`` when given)."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    fx, skew, cx, fy, cy = (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]))
    return int(len(cull_faces(vertices, np.ascontiguousarray(origin, dtype=np.float64), faces, face_ok, R, fx, skew,
                              cx, fy, cy, pinhole_rect(width, height), groups=groups)))


def cast_camera(vertices, faces, face_ok, R, K, width, height, origin, xy=None, valid=None, cull_back=False,
                method=DEFAULT_METHOD, precision="float64", bvh=None, build_bvh=None, path=None, scattered=None,
                groups=None):
    """Closest hits of every pixel ray of one camera whose rays come from its z = 1 plane (pinhole, or
    OpenCV's distortion): one planar view.

    Parameters
    ----------
    vertices : (V, 3) float64
        World coordinates.
    faces : (F, 3) int32
    face_ok : (F,) bool
    R, K : (3, 3) float64
        World-to-camera rotation and intrinsics.
    width, height : int
    origin : (3,) float64
        The camera centre, world frame.
    xy, valid : optional
        Undistorted normalised coordinates of each pixel's ray and which exist (distorted cameras); None
        for a pinhole camera, whose rays are made on the fly.
    cull_back : bool
    method, precision : str
        As ``tiles.cast_camera``; only the engine's own pair can take the BVH path.
    bvh : visibility.accel.bvh.BVH, optional
        The scene's BVH, if it has one.
    build_bvh : callable, optional
        Builds (and keeps) the scene's BVH, for a view that takes the BVH path without one. Without
        either, views the rule would send to the BVH take the tile path (``stats["path_wanted"]`` says so).
    path : {"tiles", "bvh"}, optional
        Force a path; by default ``choose_path`` decides.
    groups : frustum.FaceGroups, optional
        The mesh's face groups: they cull the view when there is no BVH, and list the tile path's faces
        when there is one (``frustum.cull_faces``).
    scattered : views.ScatteredPixels, optional
        ``views.scattered_pixels(xy, valid, K)``, when the caller keeps it (it depends on the intrinsics
        only).

    Returns
    -------
    face_id (N,) int32, t (N,) float64, depth_z (N,) float32, bary (N, 2) float32, stats dict
        ``stats["path"]`` names the path taken, ``stats["faces_per_ray"]`` the count it was chosen by.
    """
    if path is not None and path not in PATHS:
        raise ValueError(f"path must be one of {PATHS}, got {path!r}")
    if xy is not None and scattered is None:
        scattered = scattered_pixels(xy, valid, K)
    n = width * height
    outs = None if xy is None else tiles.miss_outputs(n)
    out, stats = _cast_view(vertices, faces, face_ok, R, K, R, width, height, origin, scattered, cull_back, method,
                            precision, bvh, build_bvh, path, outs, groups=groups)
    stats["depth_kind"] = "z"
    return (*out, stats)


#: A camera whose rays are unit directions is cast as one planar view (its own z = 1 plane) when its rays
#: stay within this angle of the axis (the plane's coordinates then stay within tan 60 = 1.7 and its cells
#: evenly filled); beyond, as the faces of a cube around its centre, each a 90 degree view.
ONE_VIEW_MAX_ANGLE = np.deg2rad(60.0)
#: The cube's faces as camera-to-view rotations (rows: the view's x, y, z axes in the camera frame):
#: front (+z), back (-z), right (+x), left (-x), down (+y), up (-y), each right-handed.
CUBE_FACES = (
    ("+z", ((1, 0, 0), (0, 1, 0), (0, 0, 1))),
    ("-z", ((-1, 0, 0), (0, 1, 0), (0, 0, -1))),
    ("+x", ((0, 0, -1), (0, 1, 0), (1, 0, 0))),
    ("-x", ((0, 0, 1), (0, 1, 0), (-1, 0, 0))),
    ("+y", ((1, 0, 0), (0, 0, -1), (0, 1, 0))),
    ("-y", ((1, 0, 0), (0, 0, 1), (0, -1, 0))),
)


def depth_is_distance(max_angle: float) -> bool:
    """Whether a camera's depth map holds the ray distance rather than z: when it sees past 90 degrees
    (``max_angle`` in radians), where z is no depth."""
    return max_angle >= 0.5 * np.pi


def assign_views(dirs_cam: np.ndarray, valid: np.ndarray, max_angle: float) -> list:
    """The planar views a direction camera is drawn on, and their pixels.

    Parameters
    ----------
    dirs_cam : (N, 3) float64
        Unit ray directions, camera frame (``Camera.rays_cam``).
    valid : (N,) bool
    max_angle : float
        ``Camera.max_angle``, radians.

    Returns
    -------
    list of (name, (3, 3) float64 camera-to-view rotation, (M,) int64 flat pixel indices)
        One view, the camera's own plane ("camera"), when ``max_angle`` <= ``ONE_VIEW_MAX_ANGLE``; else the
        faces of ``CUBE_FACES`` that hold pixels, each valid pixel on the face of its ray's largest component
        (ties to x, then y, then z), so that it has view z > 0 and its position there lies within [-1, 1].
        The engine (``direction_views``) and the rasterizer (``visibility.raster_wide``) both take these.
    """
    dirs_cam = np.asarray(dirs_cam, dtype=np.float64)
    valid = np.asarray(valid, bool)
    if max_angle <= ONE_VIEW_MAX_ANGLE:
        return [("camera", np.eye(3), np.flatnonzero(valid & (dirs_cam[:, 2] > 0.0)))]
    axis = np.argmax(np.abs(dirs_cam), axis=1)
    positive = np.take_along_axis(dirs_cam, axis[:, None], axis=1)[:, 0] >= 0.0
    views = []
    for name, rows in CUBE_FACES:
        mine = np.flatnonzero(valid & (axis == "xyz".index(name[1])) & (positive == (name[0] == "+")))
        if mine.size:
            views.append((name, np.array(rows, dtype=np.float64), mine))
    return views


def direction_views(dirs_cam, valid, max_angle, focal, distance):
    """The planar views a camera whose rays are unit directions is cast through: [(name, camera-to-view
    rotation (3, 3), views.ScatteredPixels)], every valid pixel in exactly one of them (``assign_views``).
    ``focal`` (pixels per unit of the view planes) makes a view pixel about a camera pixel; ``distance``
    makes the depth written the ray distance."""
    dirs_cam = np.ascontiguousarray(dirs_cam, dtype=np.float64)
    views = []
    for name, R_face, pixels in assign_views(dirs_cam, valid, max_angle):
        mine = np.zeros(len(dirs_cam), bool)
        mine[pixels] = True
        views.append((name, R_face, scattered_directions(dirs_cam, mine, R_face, focal, distance)))
    return views


def cast_directions(vertices, faces, face_ok, R, width, height, origin, views, cull_back=False, bvh=None,
                    build_bvh=None, path=None, distance=False, groups=None):
    """Closest hits of every pixel ray of a camera whose rays are unit directions (``Camera.rays_cam``), cast
    through its planar ``views`` (``direction_views``), each culled, and its path chosen, on its own. Each
    pixel gets the bits ``Scene.cast_rays`` gives its ray. Returns (face_id, t, depth, bary, stats), the
    depth the ray distance when ``distance`` else z; ``stats["views"]`` holds each view's stats. Without a
    BVH the views are culled by the mesh's face ``groups`` when it has them, each view on its own, else
    all at once by the vertices' outcodes."""
    if path is not None and path not in PATHS:
        raise ValueError(f"path must be one of {PATHS}, got {path!r}")
    outs = tiles.miss_outputs(width * height)
    per_view = []
    R = np.ascontiguousarray(R, dtype=np.float64)
    t0 = time.perf_counter()
    # without a BVH or face groups, every view culls by the vertices' outcodes: all in one pass over the mesh
    if bvh is None and groups is None and len(views) > 1:
        culled = cull_faces_views(vertices, origin, faces, face_ok, R, [(Rf, sp.K, sp.rect) for _, Rf, sp in views])
    else:
        culled = [None] * len(views)
    cull_s = (time.perf_counter() - t0) / max(len(views), 1)
    for (name, R_face, sp), cand in zip(views, culled):
        R_view = np.ascontiguousarray(R_face @ R)
        _, st = _cast_view(vertices, faces, face_ok, R_view, sp.K, R, width, height, origin, sp, cull_back,
                           DEFAULT_METHOD, "float64", bvh, build_bvh, path, outs,
                           candidates=cand, cull_s=cull_s if cand is not None else 0.0, groups=groups)
        st["view"] = name
        per_view.append(st)
        if bvh is None and st["path"].startswith("bvh"):
            bvh = build_bvh()
    stats = {"path": "/".join(sorted({v["path"] for v in per_view})) or "none", "method": DEFAULT_METHOD,
             "precision": "float64", "views": per_view, "depth_kind": "ray_distance" if distance else "z"}
    for key in ("faces_after_cull", "rays", "faces_in_view", "candidate_pairs"):
        stats[key] = int(sum(v.get(key, 0) for v in per_view))
    stats["faces_per_ray"] = stats["faces_after_cull"] / max(stats["rays"], 1)
    stats["path_wanted"] = "bvh" if any(v["path_wanted"] == "bvh" for v in per_view) else "tiles"
    stats["culled_by"] = "/".join(sorted({v["culled_by"] for v in per_view})) or "none"
    stats["phase_times"] = {}
    for v in per_view:
        for k, sec in v["phase_times"].items():
            stats["phase_times"][k] = stats["phase_times"].get(k, 0.0) + sec
    return (*outs, stats)


def _cast_view(vertices, faces, face_ok, R, K, camera_R, width, height, origin, scattered, cull_back, method,
               precision, bvh, build_bvh, path, outs, candidates=None, cull_s=0.0, groups=None):
    """One planar view: cull, choose the path, cast. ``R`` and ``K`` are the view's (its frustum and the
    plane its faces are binned on), ``camera_R`` the camera's (its rays); ``scattered`` None for a pinhole
    view of ``width`` x ``height``. ``candidates``: the view's outcode culling when the caller did it
    (``cull_faces_views``, ``cull_s`` its share of that time); ``groups`` the mesh's face groups, if it has
    them. Writes into ``outs`` (or new arrays) and returns (outs, stats)."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    fx, skew, cx, fy, cy = (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]), float(K[1, 1]), float(K[1, 2]))
    if scattered is None:
        rect = pinhole_rect(width, height)
        rays = width * height
    else:
        rect = scattered.rect
        rays = scattered.n_good
    clock = tiles._Clock()
    # culling: counted by the BVH's records when there is a BVH, else by the face groups' boxes when the
    # mesh has them (both: work that follows what is in view), else by the vertices' outcodes (work that
    # follows the mesh)
    if not rays:
        n_cull, cand, culled_by = 0, np.zeros(0, np.int32), "none"
    elif candidates is not None:
        cand = candidates
        n_cull, culled_by = len(cand), "outcodes"
    elif bvh is not None:
        n_cull, cand, culled_by = bvh_cull.count_in_view(bvh, origin, R, K, rect), None, "bvh"
    else:
        cand = cull_faces(vertices, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, groups=groups)
        n_cull, culled_by = len(cand), "outcodes" if groups is None else "groups"
    default = method == DEFAULT_METHOD and precision == "float64"
    wanted = choose_path(n_cull, rays) if default else "tiles"
    chosen = path or ("tiles" if wanted == "bvh" and bvh is None and build_bvh is None else wanted)
    if chosen == "bvh" and not default:
        raise ValueError(f"the bvh path runs the engine's own kernel only, not {method!r} in {precision}")
    if chosen == "tiles" and cand is None:
        # the tile path's list: by the face groups when the mesh has them, for their ascending order (the
        # BVH lists faces leaf after leaf, and the set-up and loops read the vertices less coherently so:
        # the oblique terrain 67 against 60 ms, its regions 14.6 against 11.2; the dense close-up and the
        # object on the ground within 2 %)
        if groups is not None:
            cand = cull_faces(vertices, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect, groups=groups)
            culled_by = "bvh+groups"
        else:
            cand = bvh_cull.faces_in_view(bvh, origin, R, K, rect)
    clock.lap("cull")
    clock.laps["cull"] += cull_s
    info = {"faces_after_cull": int(n_cull), "culled_by": culled_by, "rays": rays,
            "faces_per_ray": n_cull / max(rays, 1), "path_wanted": wanted,
            "path_rule": "forced" if path else f"bvh when faces_per_ray > {BVH_FACES_PER_RAY:g}"}
    if chosen == "tiles":
        xy = None if scattered is None else scattered.xy
        res = tiles.cast_camera(vertices, faces, face_ok, R, K, width, height, xy, None, cull_back, method,
                                precision, origin=origin, candidates=cand, scattered=scattered,
                                camera_R=camera_R, outputs=outs)
        stats = res[4]
        stats.update(info)
        stats["phase_times"] = {**stats["phase_times"], **clock.laps}  # the culling was done here
        return res[:4], stats
    tree = bvh if bvh is not None else build_bvh()
    clock.lap("bvh")
    if scattered is None:
        n = width * height
        outs = outs or (np.empty(n, np.int32), np.empty(n), np.empty(n, np.float32), np.empty((n, 2), np.float32))
        camera_bvh.cast_pinhole(tree, origin, R, fx, skew, cx, fy, cy, width, height, cull_back, *outs)
        kind = "bvh/pinhole"
    else:
        sp = scattered
        outs = outs or tiles.miss_outputs(width * height)
        if rays:
            camera_bvh.cast_scattered(tree, origin, R, fx, skew, cx, fy, cy, sp, camera_R, cull_back, *outs)
        kind = "bvh/distorted" if sp.cell_dcam is None else "bvh/directions"
    clock.lap("loop")
    stats = {"path": kind, "method": method, "precision": precision, "phase_times": clock.laps, **info}
    return outs, stats
