"""Rasterization with pyrender: per-pixel face id and z-depth, the independent check of the ray caster.

``rasterize(camera, mesh)`` draws the mesh with ``pyrender.OffscreenRenderer`` and returns what each pixel
centre sees, in the same form as ``Scene.cast``: ``face_id`` (H, W) int32, -1 where empty, and ``depth``
(H, W) float32, 0 where empty, of the kind ``Scene.cast`` writes for the camera (``Raster.depth_kind``: z
along the optical axis, or the ray distance for a camera that sees past 90 degrees).

How the picture is made, stated once
------------------------------------
- **Face ids.** Every face gets its own three vertices (nothing shared) coloured with ``id + 1`` in 24
  bits (R low byte, G, B high byte; 0 is the background), drawn with pyrender's ``FLAT`` shader (no
  lighting, no gamma; the base colour factor is white). Colours are read back as bytes and decoded
  exactly. Meshes with more than ``IDS_PER_PASS`` faces take more passes, each colouring its own range of
  faces and drawing the others with code 0 so that they still occlude.
- **Single sample.** pyrender's offscreen renderer draws into a 4x multisampled framebuffer and resolves
  it with a blit, which blends the colours of neighbouring faces along every edge and so corrupts ids.
  The renderer here (``_SingleSampleRenderer``, a subclass of pyrender's) allocates a single-sample
  framebuffer instead and reads colour and raw window depth from it; every decoded code is checked to be
  a face of the mesh.
- **Intrinsics and axes.** The projection matrix is built from the camera's own K, skew included.
  OpenGL puts pixel centres at +0.5 (``calib.conventions.CORNER_TO_CENTER``), OpenCV at 0, so the
  principal point is shifted by +0.5 in both axes; OpenCV to OpenGL camera axes flip y and z
  (``calib.conventions.OPENGL_FROM_OPENCV``).
- **Camera-relative geometry.** Vertices are moved into the camera frame in float64 (minus the camera
  centre first, then rotated) and only then rounded to float32 for the GPU, with an identity view matrix,
  so georeferenced coordinates cost the rasterizer nothing.
- **Depth range.** ``znear`` and ``zfar`` are the smallest and largest vertex z of the mesh in this camera,
  widened by ``NEAR_FAR_MARGIN``. The depth buffer holds 24 bits of window depth ``w``; one step of it is
  ``depth_step(z) = 2^-24 (zfar - znear) z^2 / (znear zfar)`` in depth units, largest at ``zfar``:
  that is ``Raster.depth_bound``. Depth is converted from ``w`` in float64,
  ``z = znear zfar / (zfar - w (zfar - znear))``.
- **Distorted cameras.** The ideal pinhole image is rendered on an oversized canvas (``canvas_K``: the
  camera's fx, skew and fy times ``scale``, principal point moved so that every pixel's ray that can reach the
  mesh lands inside; when every vertex is in front, rays outside the box of the projected vertices cannot, and
  are left off the canvas) in tiles of at most ``raster_canvas.TILE`` pixels, and resampled into the distorted
  image through the rays of ``camera.undistorted_normalized()`` — exactly the engine's rays. Face ids are
  taken nearest neighbour with ``cv2.remap``. Depth is interpolated in ``w``, which is affine in window
  coordinates over a planar face, from the 2x2 canvas pixels around the ray when all four (bilinear) or three
  (the plane through them) show the pixel's face, which is exact up to the depth buffer's own precision;
  otherwise the nearest sample's depth is used and ``depth_exact`` is False there. ``scale`` is chosen so that
  a canvas pixel is no larger than an image pixel anywhere on it (at most ``MAX_CANVAS_SCALE``), so the
  nearest sample lies within 0.71 image pixels of the ray; ``Raster.stats`` holds the canvas size and scale.
- **Limits.** Rays of a plane model (pinhole, OpenCV) more than ``MAX_RAY_ANGLE_DEG`` off the optical axis
  cannot be drawn by one pinhole view; those pixels, and pixels whose ray does not exist (``valid`` False),
  have ``rendered`` False. Geometry closer than ``znear`` is clipped by OpenGL; ``znear`` is above every
  vertex unless the mesh reaches behind the camera plane, in which case it is ``NEAR_FLOOR_REL * zfar``.
- **Wide cameras.** A camera whose rays are unit directions (``camera.rays_on_plane`` False: fisheyes past
  90 degrees, double sphere, EUCM, Mei, FOV, COLMAP's fisheyes, equirectangular panoramas, full or
  cropped) is drawn by ``visibility.raster_wide`` on the views the engine casts it through: its own plane
  when it sees at most 60 degrees off its axis, else the faces of a cube around its centre that hold pixels,
  each a pinhole frustum of 90 degrees widened by ``CANVAS_PAD`` canvas pixels so that rays on a face
  border lie inside it. Each view is drawn exactly as the canvas above (same shader, passes, tiles, 24-bit
  depth, camera-relative vertices; the cube face's rotation, a signed permutation, in the projection
  matrix) and every valid pixel, past 90 degrees too, is resampled through ``camera.rays_cam()``, the
  engine's own rays: face ids nearest neighbour, window depth interpolated on the pixel's face, then made
  the ray distance or z as ``Scene.cast`` writes it. A view's focal is the largest its pixels need for a
  canvas pixel no larger than an image pixel, capped at ``raster_wide.MAX_VIEW_FOCAL_REL`` times the
  camera's median need (an equirectangular image's polar rows need without bound); its depth range runs
  from the nearest surface it can show (the distance to the nearest face times the cosine of its widest
  ray) to the farthest vertex in front of it. ``Raster.views`` holds the canvases, ``view_index``,
  ``ray_uv`` and ``depth_factor`` which view answered each pixel, where, and how its depth was converted.

The headless OpenGL platform, the single-sample renderer and the renderer pool are ``visibility.raster_gl``'s.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from calib import conventions

from .kernels.methods import BACKFACE_MODES
from .mesh import load_mesh
from .raster_canvas import (BOUNDS_PAD_REL, CANVAS_PAD, MAX_CANVAS_PIXELS, MAX_CANVAS_SIDE, NEAR_FAR_MARGIN,
                            NEAR_FLOOR_REL, Raster, RasterView, depth_step, render_canvas, sample_depth,
                            smallest_stretch)
# RasterUnavailable, ensure_available and release_renderers are this module's API as well (raster_gl's)
from .raster_gl import (LOCK, RasterUnavailable, ensure_available, load_gl, release_renderers,  # noqa: F401
                        subpixel_bits)
from .raster_wide import rasterize_directions


#: Rays further off axis than this are not drawn (the pinhole canvas grows as tan of the angle).
MAX_RAY_ANGLE_DEG = 80.0
#: Upper bound of the canvas scale (canvas pixels per image pixel where the lens compresses the most).
MAX_CANVAS_SCALE = 2.0


def _canvas(camera, rays=None, oversample=1.0, bounds=None):
    """The ideal pinhole canvas for ``camera`` and where each pixel's ray lands on it.

    ``bounds`` ((2,) lo, (2,) hi), optional, is a box on the plane z = 1 outside which no ray can hit the
    mesh (the box of its projected vertices when all are in front): the canvas covers only the rays inside.

    Returns ``(K_canvas, (Wc, Hc), scale, uv, rendered)`` with ``uv`` (H*W, 2) float64 canvas positions
    of the rays (OpenCV convention; -1 for rays that cannot hit anything or are not drawn) or None for a
    pinhole camera (the canvas is the image).
    """
    if not camera.has_distortion:
        return camera.K.copy(), (camera.width, camera.height), 1.0, None, np.ones(camera.width * camera.height,
                                                                                   bool)
    xy, valid = camera.undistorted_normalized() if rays is None else rays
    rendered = valid & (np.hypot(xy[:, 0], xy[:, 1]) <= np.tan(np.radians(MAX_RAY_ANGLE_DEG)))
    reach = rendered.copy()
    if bounds is not None:
        lo, hi = bounds
        reach &= np.all((xy >= lo) & (xy <= hi), axis=1)
    if not reach.any():
        return camera.K.copy(), (1, 1), 1.0, np.full((len(xy), 2), -1.0), rendered
    # Positions on the ideal image at scale 1, relative to the principal point.
    a = camera.fx * xy[:, 0] + camera.skew * xy[:, 1]
    b = camera.fy * xy[:, 1]
    # Smallest local magnification (ideal pixels per image pixel) from neighbouring pixels' rays.
    H, W = camera.height, camera.width
    stretch = smallest_stretch(a.reshape(H, W), b.reshape(H, W), reach.reshape(H, W))
    scale = 1.0
    if stretch.size:
        sigma_min = float(stretch.min())
        scale = float(np.clip(1.0 / sigma_min, 1.0, MAX_CANVAS_SCALE)) if sigma_min > 0 else MAX_CANVAS_SCALE
    scale *= float(oversample)
    lo = np.array([a[reach].min(), b[reach].min()])
    hi = np.array([a[reach].max(), b[reach].max()])
    size = lambda s: np.ceil(s * (hi - lo)).astype(int) + 2 * CANVAS_PAD + 1  # noqa: E731
    while np.prod(size(scale).astype(float)) > MAX_CANVAS_PIXELS or size(scale).max() > MAX_CANVAS_SIDE:
        scale *= 0.9
    Wc, Hc = (int(n) for n in size(scale))
    cx_c, cy_c = CANVAS_PAD - scale * lo[0], CANVAS_PAD - scale * lo[1]
    Kc = np.array([[scale * camera.fx, scale * camera.skew, cx_c], [0.0, scale * camera.fy, cy_c], [0, 0, 1.0]])
    uv = np.stack([scale * a + cx_c, scale * b + cy_c], axis=1)
    uv[~reach] = -1.0
    return Kc, (Wc, Hc), scale, uv, rendered


def rasterize(camera, mesh, backface: str = "count", oversample: float = 1.0, rays=None,
              depth_kind: str | None = None) -> Raster:
    """What ``camera`` sees at every pixel centre, drawn by pyrender (see the module docstring).

    Parameters
    ----------
    camera : calib.Camera
    mesh : trimesh.Trimesh, Mesh, (vertices, faces) or path
        Anything ``visibility.mesh.load_mesh`` takes. Degenerate faces are not drawn (the engine never
        hits them either).
    backface : {"count", "cull"}
        Draw back faces (as ``Scene.cast``'s default) or cull them (front = counter-clockwise on screen,
        outward normal ``(B-A) x (C-A)`` towards the camera, as the engine's ``det > 0``).
    oversample : float
        Distorted and direction cameras: canvas pixels per image pixel beyond the default scale (finer
        canvases, nearer samples, oversample^2 times the pixels to draw).
    rays : ((H*W, 2) float64, (H*W,) bool) or ((H*W, 3) float64, (H*W,) bool), optional
        The camera's rays when the caller has them already: ``camera.undistorted_normalized()`` for a
        distorted camera of the plane z = 1, ``camera.rays_cam()`` for a camera whose rays are unit
        directions (``camera.rays_on_plane`` False).
    depth_kind : {"z", "ray_distance"}, optional
        What ``depth`` holds; by default the kind ``Scene.cast`` writes for this camera
        (``visibility.raster_wide.depth_kind_for``). The plane models take "z" only.

    Returns
    -------
    Raster

    Raises
    ------
    RasterUnavailable
        No headless OpenGL platform works.
    """
    if backface not in BACKFACE_MODES:
        raise ValueError(f"backface must be one of {BACKFACE_MODES}, got {backface!r}")
    t0 = time.perf_counter()
    mesh = load_mesh(mesh)
    if not camera.rays_on_plane:
        return rasterize_directions(camera, mesh, backface, oversample, rays, depth_kind, t0)
    if depth_kind not in (None, "z"):
        raise ValueError(f"a {camera.model!r} camera has z-depth only, not {depth_kind!r}")
    H, W = camera.height, camera.width
    # camera-relative, in float64, before anything is rounded to float32
    points_cam = mesh.relative_to(camera.center) @ camera.R.T
    draw = np.flatnonzero(~mesh.degenerate)
    faces = mesh.faces[draw]
    tri_z = points_cam[faces][:, :, 2]
    front = tri_z.max(axis=1) > 0
    draw, faces, tri_z = draw[front], faces[front], tri_z[front]
    bounds = None
    if len(faces) and tri_z.min() > 0:  # every face in front: its rays lie inside the projected vertices' box
        tri = points_cam[faces]
        proj = tri[:, :, :2] / tri[:, :, 2:]
        lo, hi = proj.reshape(-1, 2).min(axis=0), proj.reshape(-1, 2).max(axis=0)
        pad = BOUNDS_PAD_REL * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
        bounds = (lo - pad, hi + pad)
    Kc, canvas_size, scale, uv, rendered = _canvas(camera, rays, oversample, bounds)
    stats = dict(canvas_size=canvas_size, canvas_scale=scale, faces_drawn=len(faces))
    empty = Raster(np.full((H, W), -1, np.int32), np.zeros((H, W), np.float32), np.zeros((H, W)), 0.0, 0.0, 0.0,
                   rendered.reshape(H, W), np.zeros((H, W), bool), Kc, canvas_size, stats)
    if len(faces) == 0 or not rendered.any() or (uv is not None and not np.any(uv[:, 0] >= 0)):
        stats["subpixel_bits"] = subpixel_bits()
        return empty

    zmax = float(tri_z.max())
    zmin = float(tri_z.min())
    zfar = zmax * (1.0 + NEAR_FAR_MARGIN)
    znear = zmin * (1.0 - NEAR_FAR_MARGIN) if zmin > 0 else NEAR_FLOOR_REL * zfar
    stats["near_clipped"] = bool(zmin <= znear)
    points_gl = points_cam @ conventions.OPENGL_FROM_OPENCV

    with LOCK:
        t1 = time.perf_counter()
        index, wdepth = render_canvas(points_gl, faces, Kc, canvas_size, znear, zfar, backface == "cull", stats)
        t2 = time.perf_counter()
        stats["platform"] = load_gl().platform
        stats["subpixel_bits"] = subpixel_bits()

    if uv is None:
        idx = index.reshape(-1)
        w = wdepth.reshape(-1).astype(np.float64)
        exact = idx >= 0
    else:
        # face ids: nearest neighbour through the engine's own rays, on the index as four bytes
        Hc, Wc = index.shape
        code = (index + 1).astype(np.uint32).view(np.uint8).reshape(Hc, Wc, 4)
        map_u = uv[:, 0].astype(np.float32).reshape(H, W)
        map_v = uv[:, 1].astype(np.float32).reshape(H, W)
        picked = cv2.remap(code, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        idx = np.ascontiguousarray(picked).view(np.uint32).reshape(-1).astype(np.int64) - 1
        idx[~rendered] = -1
        w = np.ones(H * W)
        exact = np.zeros(H * W, dtype=bool)
        hit = np.flatnonzero(idx >= 0)
        w[hit], exact[hit] = sample_depth(index, wdepth, uv[hit], idx[hit])
    hit = idx >= 0
    face_id = np.where(hit, draw[np.where(hit, idx, 0)], -1).astype(np.int32).reshape(H, W)
    z = znear * zfar / (zfar - w * (zfar - znear))
    depth = np.where(hit, z, 0.0).reshape(H, W)
    stats.update(render_s=t2 - t1, total_s=time.perf_counter() - t0)
    view = RasterView("camera", np.eye(3), Kc, canvas_size, znear, zfar)
    return Raster(face_id, depth.astype(np.float32), depth, znear, zfar, float(depth_step(zfar, znear, zfar)),
                  rendered.reshape(H, W), exact.reshape(H, W), Kc, canvas_size, stats, views=[view], ray_uv=uv)
