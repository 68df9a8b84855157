"""Rasterizing the cameras whose rays are unit directions: fisheyes past 90 degrees, double sphere, EUCM, Mei,
FOV, COLMAP's fisheyes, equirectangular panoramas (every camera with ``rays_on_plane`` False;
``visibility.raster.rasterize`` sends them here).

No pinhole view holds such a camera, so it is drawn on several, and each pixel is answered by one of them
through the engine's own ray (``camera.rays_cam()``, the directions ``Scene.cast`` casts):

- **Views.** As the engine's (``visibility.accel.central.direction_views``): one, the camera's own plane
  z = 1, when ``camera.max_angle`` <= ``ONE_VIEW_MAX_ANGLE``; else the faces of a cube around the camera
  centre (``CUBE_FACES``), each pixel on the face of its ray's largest component, so that its position there
  lies within [-1, 1]. Each face that holds pixels is one pinhole render; its canvas covers the box of its
  pixels' positions and ``raster.CANVAS_PAD`` canvas pixels more on every side, a frustum of 90 degrees and
  a little more, so a pixel exactly on a face border (a ray along a cube diagonal) lies inside the canvas
  with its whole 2x2 interpolation neighbourhood. When every face in front of a view has all its vertices in
  front, rays outside the box of their projections cannot hit and are left off the canvas.
- **Drawing.** Each view is drawn as the plane models' canvas is (single sample, 24-bit window depth,
  camera-relative float32 vertices, several passes for large meshes, tiles of ``raster_canvas.TILE``); the cube
  face's rotation goes into the projection matrix, where, as a signed permutation, it rounds nothing.
- **Resolution.** A view's focal length (canvas pixels per unit of its plane) is the largest over its pixels
  of the inverse of ``raster_canvas.smallest_stretch``, the plane distance between neighbouring pixels' rays in the
  direction they are closest, so that a canvas pixel is no larger than an image pixel anywhere on it, and
  the nearest canvas sample lies within 0.71 image pixels of the ray. It is capped at
  ``MAX_VIEW_FOCAL_REL`` times the median of that need over all the camera's pixels: an equirectangular
  image's rows near a pole are ever narrower in angle, without bound, and get canvases coarser than
  themselves there. All views together are scaled down to ``raster.MAX_CANVAS_PIXELS`` (and
  ``raster.MAX_CANVAS_SIDE`` a side). ``Raster.stats["views"]`` holds each view's focal, its need, whether it
  was capped, and its canvas size.
- **Depth range.** Per view, along its axis: ``zfar`` the largest vertex depth of the faces in front of its
  plane; ``znear`` a lower bound of the depth of anything drawn inside its frustum: the smallest vertex
  depth when every face in front lies wholly in front, else the smallest distance from the centre to a face
  in front (``face_distances``) times the cosine of the frustum's widest ray; both widened by
  ``raster.NEAR_FAR_MARGIN``, and at least ``raster.NEAR_FLOOR_REL * zfar`` (geometry nearer than that is
  clipped, ``near_clipped``). A camera inside a room or a closed mesh, whose every view has faces behind its
  plane, keeps the depth precision of its nearest surface instead of falling to that floor. A view whose
  bound lies beyond its ``zfar`` sees nothing and is not drawn.
- **Resampling.** Face ids nearest neighbour (``raster_canvas.nearest_sample``, float64); window depth ``w``
  interpolated on the pixel's face, as for the plane models (exact where the 2x2 canvas pixels around the
  ray, or three of them, show that face). The view's depth ``z_view`` is made the kind ``Scene.cast``
  writes (``depth_kind_for``): the ray distance ``z_view / cos`` or z along the optical axis
  ``z_view * d_z / cos``, with ``cos`` the view z of the pixel's unit ray and ``d_z`` its camera z;
  ``Raster.depth_factor`` holds that factor per pixel, and ``Raster.depth_bound`` the largest depth step at
  a view's ``zfar`` times the largest factor on it.
"""

from __future__ import annotations

import time

import numpy as np

from calib import conventions

from . import raster_canvas as _c
from . import raster_gl as _g
from .accel.central import assign_views, depth_is_distance

DEPTH_KINDS = ("z", "ray_distance")
#: Cap of a view's focal, relative to the median need over the camera's pixels. The fisheyes need at most
#: 2.7x their median (the T265 Kannala-Brandt's side faces); an equirectangular image's polar rows need
#: without bound (108x at 1024x512), which would cost the square of it in canvas pixels.
MAX_VIEW_FOCAL_REL = 4.0
#: A neighbour's ray is placed on a view's plane, to measure the stretch there, only when its view z is at
#: least this (positions grow as 1 / z; a face's own rays have z >= 1/sqrt(3), their neighbours a pixel less).
MIN_VIEW_Z = 0.1
#: Faces per chunk when their distances from the camera centre are computed (about 400 bytes a face).
DISTANCE_CHUNK = 2 ** 18


def depth_kind_for(camera) -> str:
    """The kind of depth ``Scene.cast`` writes for ``camera`` (``central.depth_is_distance``)."""
    return "ray_distance" if depth_is_distance(camera.max_angle) else "z"


def face_distances(points_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 distance from the camera centre (the origin of ``points_cam`` (V, 3)) to each triangle of
    ``faces`` (F, 3): to its plane where the centre projects inside it, else to its nearest edge."""
    out = np.empty(len(faces))
    for s in range(0, len(faces), DISTANCE_CHUNK):
        tri = points_cam[faces[s:s + DISTANCE_CHUNK]]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        n = np.cross(b - a, c - a)
        nn = np.einsum("ij,ij->i", n, n)
        na = np.einsum("ij,ij->i", n, a)
        foot = n * (na / np.where(nn > 0, nn, 1.0))[:, None]  # the centre projected on the plane
        inside = np.ones(len(tri), bool)
        edges = np.full(len(tri), np.inf)
        for p, q in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("ij,ij->i", n, np.cross(q - p, foot - p)) >= 0.0
            pq = q - p
            L = np.einsum("ij,ij->i", pq, pq)
            s_ = np.clip(np.einsum("ij,ij->i", -p, pq) / np.where(L > 0, L, 1.0), 0.0, 1.0)
            edges = np.minimum(edges, np.linalg.norm(p + s_[:, None] * pq, axis=1))
        plane = np.abs(na) / np.sqrt(np.where(nn > 0, nn, 1.0))
        out[s:s + DISTANCE_CHUNK] = np.where(inside & (nn > 0), plane, edges)
    return out


def _view_gl(R_view: np.ndarray) -> np.ndarray:
    """(4, 4) OpenGL view coordinates from OpenGL camera coordinates for the camera-to-view rotation
    ``R_view`` (OpenCV axes): ``F R F`` with F the axis flip, exact for a signed permutation."""
    F = conventions.OPENGL_FROM_OPENCV
    M = np.eye(4)
    M[:3, :3] = F @ R_view @ F
    return M


def _stretch_needs(dirs_cam, valid, H, W, views):
    """Per view, the focals its pixels need (1 / ``raster_canvas.smallest_stretch`` on its plane), (M_v,) float64."""
    needs = []
    for _, R_view, pixels in views:
        d_view = dirs_cam @ R_view.T
        ok = valid & (d_view[:, 2] >= MIN_VIEW_Z)
        z = np.where(ok, d_view[:, 2], 1.0)
        A = np.where(ok, d_view[:, 0] / z, 0.0).reshape(H, W)
        B = np.where(ok, d_view[:, 1] / z, 0.0).reshape(H, W)
        own = np.zeros(H * W, bool)
        own[pixels] = True
        st = _c.smallest_stretch(A, B, ok.reshape(H, W), own.reshape(H, W))
        needs.append(1.0 / st[st > 0])
    return needs


def rasterize_directions(camera, mesh, backface: str, oversample: float, rays, depth_kind, t0) -> "_c.Raster":
    """``visibility.raster.rasterize`` for a camera whose rays are unit directions (see the module docstring);
    ``mesh`` is a loaded ``Mesh``, ``t0`` the caller's start time."""
    if depth_kind is None:
        depth_kind = depth_kind_for(camera)
    if depth_kind not in DEPTH_KINDS:
        raise ValueError(f"depth_kind must be one of {DEPTH_KINDS}, got {depth_kind!r}")
    if depth_kind == "z" and depth_is_distance(camera.max_angle):
        raise ValueError(f"a camera that sees {np.rad2deg(camera.max_angle):.1f} degrees off its axis has no "
                         f"z-depth there; its depth is the ray distance")
    H, W = camera.height, camera.width
    n_pix = H * W
    dirs_cam, valid = camera.rays_cam() if rays is None else rays
    dirs_cam = np.asarray(dirs_cam, dtype=np.float64).reshape(n_pix, 3)
    valid = np.asarray(valid, bool).reshape(n_pix)
    views = assign_views(dirs_cam, valid, camera.max_angle)
    rendered = np.zeros(n_pix, bool)
    for _, _, pixels in views:
        rendered[pixels] = True

    # camera-relative, in float64, before anything is rounded to float32
    points_cam = mesh.relative_to(camera.center) @ camera.R.T
    draw = np.flatnonzero(~mesh.degenerate)
    faces = mesh.faces[draw]

    # -- each view's pixels on its plane, and which of them can reach the mesh
    plans = []
    for name, R_view, pixels in views:
        d_view = dirs_cam[pixels] @ R_view.T
        cos = d_view[:, 2]
        xy = d_view[:, :2] / cos[:, None]
        z_vert = points_cam @ R_view[2]
        tri_z = z_vert[faces]
        front = tri_z.max(axis=1) > 0.0
        reach = np.ones(len(pixels), bool)
        if front.any() and tri_z[front].min() > 0.0:  # all in front: rays outside the vertices' box miss
            used = np.unique(faces[front])
            proj = (points_cam[used] @ R_view[:2].T) / z_vert[used, None]
            lo, hi = proj.min(axis=0), proj.max(axis=0)
            pad = _c.BOUNDS_PAD_REL * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
            reach = np.all((xy >= lo - pad) & (xy <= hi + pad), axis=1)
        elif not front.any():
            reach[:] = False
        plans.append(dict(name=name, R=R_view, pixels=pixels, xy=xy, cos=cos, reach=reach, front=front,
                          tri_z=tri_z))

    # -- resolution: a canvas pixel no larger than an image pixel anywhere on the view, capped
    needs = _stretch_needs(dirs_cam, valid, H, W, views)
    every = np.concatenate(needs) if needs else np.zeros(0)
    median = float(np.median(every)) if every.size else max(camera.fx, camera.fy)
    for plan, need in zip(plans, needs):
        plan["need"] = float(need.max()) if need.size else median
        plan["capped"] = plan["need"] > MAX_VIEW_FOCAL_REL * median
        plan["focal"] = min(plan["need"], MAX_VIEW_FOCAL_REL * median) * float(oversample)
    drawn = [p for p in plans if p["reach"].any()]
    for p in drawn:
        p["lo"], p["hi"] = p["xy"][p["reach"]].min(axis=0), p["xy"][p["reach"]].max(axis=0)

    def size(p, f):
        return np.ceil(f * (p["hi"] - p["lo"])).astype(int) + 2 * _c.CANVAS_PAD + 1

    shrink = 1.0
    while drawn and (sum(float(np.prod(size(p, p["focal"] * shrink).astype(float))) for p in drawn)
                     > _c.MAX_CANVAS_PIXELS or max(size(p, p["focal"] * shrink).max() for p in drawn)
                     > _c.MAX_CANVAS_SIDE):
        shrink *= 0.9
    for p in drawn:
        f = p["focal"] * shrink
        p["focal"] = f
        Wc, Hc = (int(n) for n in size(p, f))
        p["size"] = (Wc, Hc)
        p["K"] = np.array([[f, 0.0, _c.CANVAS_PAD - f * p["lo"][0]], [0.0, f, _c.CANVAS_PAD - f * p["lo"][1]],
                           [0.0, 0.0, 1.0]])

    # -- each view's depth range along its axis
    distances = face_distances(points_cam, faces) if drawn and any(
        p["tri_z"][p["front"]].min() <= 0.0 for p in drawn) else None
    for p in drawn:
        tz = p["tri_z"][p["front"]]
        zfar = float(tz.max()) * (1.0 + _c.NEAR_FAR_MARGIN)
        zmin = float(tz.min())
        bound = zmin if zmin > 0.0 else 0.0
        if zmin <= 0.0:
            K, (Wc, Hc) = p["K"], p["size"]
            corners = (np.array([[-0.5, -0.5], [Wc - 0.5, -0.5], [-0.5, Hc - 0.5], [Wc - 0.5, Hc - 0.5]])
                       - K[:2, 2]) / K[0, 0]
            cos_min = 1.0 / np.sqrt(1.0 + float((corners ** 2).sum(axis=1).max()))
            bound = float(distances[p["front"]].min()) * cos_min
        znear = bound * (1.0 - _c.NEAR_FAR_MARGIN)
        floor = _c.NEAR_FLOOR_REL * zfar
        p["near_clipped"] = bool(znear < floor)
        p["znear"], p["zfar"] = max(znear, floor), zfar
        # nothing in front is nearer than the bound, and nothing is farther than zfar: the frustum is empty
        p["empty"] = p["znear"] >= zfar
    drawn = [p for p in drawn if not p["empty"]]

    # -- draw and resample, view by view
    face_idx = np.full(n_pix, -1, np.int64)
    depth = np.zeros(n_pix)
    exact = np.zeros(n_pix, bool)
    view_index = np.full(n_pix, -1, np.int8)
    ray_uv = np.full((n_pix, 2), -1.0)
    factor = np.ones(n_pix)
    points_gl = points_cam @ conventions.OPENGL_FROM_OPENCV
    raster_views, view_stats = [], []
    stats = dict(faces_drawn=len(faces), focal_median_need=median, tiles=0)
    render_s = 0.0
    for p in drawn:
        vstats = {}
        with _g.LOCK:
            t1 = time.perf_counter()
            index, wdepth = _c.render_canvas(points_gl, faces, p["K"], p["size"], p["znear"], p["zfar"],
                                              backface == "cull", vstats, view_gl=_view_gl(p["R"]))
            render_s += time.perf_counter() - t1
        k = len(raster_views)
        pix = p["pixels"][p["reach"]]
        xy, cos = p["xy"][p["reach"]], p["cos"][p["reach"]]
        K = p["K"]
        uv = np.stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)
        q = _c.nearest_sample(uv, True)
        idx = index[q[:, 1].astype(np.int64), q[:, 0].astype(np.int64)]
        hit = idx >= 0
        w, ex = _c.sample_depth(index, wdepth, uv[hit], idx[hit], nearest=q[hit])
        del index, wdepth
        n, f = p["znear"], p["zfar"]
        fac = 1.0 / cos if depth_kind == "ray_distance" else dirs_cam[pix, 2] / cos
        face_idx[pix[hit]] = idx[hit]
        depth[pix[hit]] = n * f / (f - w * (f - n)) * fac[hit]
        exact[pix[hit]] = ex
        view_index[pix] = k
        ray_uv[pix] = uv
        factor[pix] = fac
        raster_views.append(_c.RasterView(p["name"], p["R"], K, p["size"], n, f))
        view_stats.append(dict(view=p["name"], pixels=int(len(p["pixels"])), canvas_size=list(p["size"]),
                               focal=p["focal"], focal_needed=p["need"], focal_capped=bool(p["capped"]),
                               znear=n, zfar=f, near_clipped=p["near_clipped"],
                               depth_bound=float(_c.depth_step(f, n, f) * np.abs(fac).max()),
                               tiles=vstats.get("tiles", 0), passes=vstats.get("passes", 1)))
        stats["tiles"] += vstats.get("tiles", 0)
        stats["passes"] = vstats.get("passes", 1)
    stats.update(views=view_stats, canvas_pixels=int(sum(p["size"][0] * p["size"][1] for p in drawn)),
                 canvas_shrink=shrink, near_clipped=any(p["near_clipped"] for p in drawn),
                 subpixel_bits=_g.subpixel_bits(), render_s=render_s)
    if drawn:
        stats["platform"] = _g.load_gl().platform

    hit = face_idx >= 0
    face_id = np.where(hit, draw[np.where(hit, face_idx, 0)], -1).astype(np.int32).reshape(H, W)
    depth = np.where(hit, depth, 0.0).reshape(H, W)
    znear = min((v.znear for v in raster_views), default=0.0)
    zfar = max((v.zfar for v in raster_views), default=0.0)
    bound = max((v["depth_bound"] for v in view_stats), default=0.0)
    one = raster_views[0] if len(raster_views) == 1 else None
    stats["total_s"] = time.perf_counter() - t0
    return _c.Raster(face_id, depth.astype(np.float32), depth, znear, zfar, bound, rendered.reshape(H, W),
                     exact.reshape(H, W), None if one is None else one.K, None if one is None else one.size, stats,
                     depth_kind=depth_kind, views=raster_views, view_index=view_index.reshape(H, W), ray_uv=ray_uv,
                     depth_factor=factor.reshape(H, W), directions=True)
