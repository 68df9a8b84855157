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
  camera's fx, skew and fy times ``scale``, principal point moved so that every pixel's ray that can
  reach the mesh lands inside; when every vertex is in front, rays outside the box of the projected
  vertices cannot, and are left off the canvas) in tiles of at most ``TILE`` pixels, and resampled into the distorted image through the rays of
  ``camera.undistorted_normalized()`` — exactly the engine's rays. Face ids are taken nearest neighbour
  with ``cv2.remap``. Depth is interpolated in ``w``, which is affine in window coordinates over a planar
  face, from the 2x2 canvas pixels around the ray when all four (bilinear) or three (the plane through
  them) show the pixel's face, which is exact up to the depth buffer's own precision; otherwise the nearest
  sample's depth is used and ``depth_exact`` is False there. ``scale`` is chosen so that a canvas pixel is
  no larger than an image pixel anywhere on it (at most ``MAX_CANVAS_SCALE``), so the nearest sample
  lies within 0.71 image pixels of the ray; ``Raster.stats`` holds the canvas size and scale.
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
from dataclasses import dataclass, field

import cv2
import numpy as np

from calib import conventions

from .kernels.methods import BACKFACE_MODES
from .mesh import load_mesh
from .raster_gl import (PLATFORM_ENV, PLATFORMS, LOCK, RasterUnavailable, ensure_available,  # noqa: F401
                        gl_platform, load_gl, release_renderers, renderer, subpixel_bits)


#: Bits of the depth buffer (pyrender's framebuffer, and the one here, use GL_DEPTH_COMPONENT24).
DEPTH_BITS = 24
#: Face ids per colour pass: 24-bit codes, 0 reserved for "background or a face of another pass".
IDS_PER_PASS = 2 ** 24 - 1
#: Relative widening of [zmin, zmax]: float32 clip-space rounding (~1e-7 relative) must not clip the
#: nearest or farthest vertex; 1e-3 costs 0.2 % of the depth precision.
NEAR_FAR_MARGIN = 1e-3
#: znear as a share of zfar when the mesh reaches behind the camera plane (z <= 0).
NEAR_FLOOR_REL = 1e-3
#: Rays further off axis than this are not drawn (the pinhole canvas grows as tan of the angle).
MAX_RAY_ANGLE_DEG = 80.0
#: Largest canvas side per render; larger canvases are drawn in tiles of this size.
TILE = 2048
#: Empty canvas pixels around the rays, so every 2x2 interpolation neighbourhood lies on the canvas.
CANVAS_PAD = 2
#: Relative widening of the box of projected vertices outside which rays are not drawn (rounding only).
BOUNDS_PAD_REL = 1e-9
#: Upper bound of the canvas scale (canvas pixels per image pixel where the lens compresses the most).
MAX_CANVAS_SCALE = 2.0
#: Canvases are scaled down to at most this many pixels (memory: 8 bytes per canvas pixel) and this many
#: pixels a side (``cv2.remap`` takes images below 32767 pixels a side).
MAX_CANVAS_PIXELS = 2 ** 25
MAX_CANVAS_SIDE = 16384



@dataclass
class RasterView:
    """One pinhole canvas a camera is drawn on.

    Attributes
    ----------
    name : str
        ``"camera"`` (the camera's own plane z = 1) or a cube face of ``visibility.accel.central.CUBE_FACES``.
    R : (3, 3) float64
        Camera-to-view rotation (rows: the view's axes in the camera frame); the identity for ``"camera"``.
    K : (3, 3) float64
        The canvas's intrinsics on the view's plane z = 1 (OpenCV convention).
    size : (int, int)
        Canvas width and height in pixels.
    znear, zfar : float
        The depth range of its render, along the view's axis.
    """

    name: str
    R: np.ndarray
    K: np.ndarray
    size: tuple[int, int]
    znear: float
    zfar: float

    def rays(self, q: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame directions (view z = 1, not unit) through canvas positions ``q`` (N, 2)."""
        K = self.K
        y = (q[:, 1] - K[1, 2]) / K[1, 1]
        x = (q[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        d_view = np.stack([x, y, np.ones(len(q))], axis=1)
        return d_view if self.name == "camera" else d_view @ self.R


@dataclass
class Raster:
    """What one camera sees per pixel centre, by rasterization.

    Attributes
    ----------
    face_id, depth : (H, W) int32, (H, W) float32
        As in ``Hits``, drawn rather than cast: -1 and 0 where nothing is drawn, depth of the kind
        ``depth_kind``.
    depth_f64 : (H, W) float64
        The same before rounding to float32 (for comparisons finer than float32's own resolution).
    znear, zfar : float
        The depth range of the render (the mesh's vertex depth range in this camera, widened); for a camera
        drawn on several views, the smallest znear and the largest zfar of ``views``.
    depth_bound : float
        One step of the 24-bit depth buffer at ``zfar``, in depth units (``depth_step(zfar)``); for several
        views, the largest over the views, in the units of ``depth`` at the view's pixels.
    rendered : (H, W) bool
        Pixels whose ray exists and was drawn (see ``MAX_RAY_ANGLE_DEG``).
    depth_exact : (H, W) bool
        Depth interpolated on the pixel's own face (exact up to the depth step); False where the nearest
        canvas sample's depth was used (distorted cameras, next to edges) or nothing is drawn.
    canvas_K : (3, 3) float64 or None
        Intrinsics of the ideal pinhole canvas (OpenCV convention); the camera's K for pinhole cameras; None
        for a camera drawn on several views (see ``views``).
    canvas_size : (int, int) or None
        Canvas width and height in pixels (None with several views).
    stats : dict
        Platform, timings, tiles, passes, canvas scale (and per view, for cameras drawn on several).
    depth_kind : {"z", "ray_distance"}
        What ``depth`` holds: z along the optical axis, or the distance along the pixel's unit ray (the kind
        ``Scene.cast`` writes for the same camera, ``Hits.depth_kind``).
    views : list of RasterView
        The canvases drawn; one for pinhole, distorted and narrow direction cameras.
    view_index : (H, W) int8 or None
        Which of ``views`` answered each pixel (-1 where none did); None means ``views[0]`` for every
        rendered pixel.
    ray_uv : (H*W, 2) float64 or None
        Where each pixel's ray lands on its view's canvas (OpenCV pixel convention; -1 where no ray was
        drawn); None for a pinhole camera, whose canvas is the image.
    depth_factor : (H, W) float64 or None
        ``depth`` per unit of depth along the view's axis at each pixel (None: 1 everywhere).
    directions : bool
        Drawn as a camera whose rays are unit directions (``visibility.raster_wide``).
    """

    face_id: np.ndarray
    depth: np.ndarray
    depth_f64: np.ndarray
    znear: float
    zfar: float
    depth_bound: float
    rendered: np.ndarray
    depth_exact: np.ndarray
    canvas_K: np.ndarray | None
    canvas_size: tuple[int, int] | None
    stats: dict = field(default_factory=dict)
    depth_kind: str = "z"
    views: list = field(default_factory=list)
    view_index: np.ndarray | None = None
    ray_uv: np.ndarray | None = None
    depth_factor: np.ndarray | None = None
    directions: bool = False

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool, True where a face is drawn."""
        return self.face_id >= 0

    def depth_step(self, z, view: int = 0) -> np.ndarray:
        """One step of the depth buffer of ``views[view]`` at its depth ``z``, in depth units."""
        return depth_step(z, self.views[view].znear, self.views[view].zfar) if self.views else \
            depth_step(z, self.znear, self.zfar)

    def pixel_views(self, pixels: np.ndarray) -> np.ndarray:
        """(N,) int: the view that answered each of the flat ``pixels`` (N,) (-1 where none did)."""
        pixels = np.asarray(pixels, dtype=np.int64)
        if self.view_index is None:
            return np.where(self.rendered.reshape(-1)[pixels], 0, -1)
        return self.view_index.reshape(-1)[pixels].astype(np.int64)

    def pixel_depth_factors(self, pixels: np.ndarray) -> np.ndarray:
        """(N,) float64: ``depth`` per unit of view depth at the flat ``pixels`` (N,)."""
        if self.depth_factor is None:
            return np.ones(len(pixels))
        return self.depth_factor.reshape(-1)[np.asarray(pixels, dtype=np.int64)]

    def samples(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the rasterizer answered the flat ``pixels`` (N,): (N, 2) float64 canvas positions of their
        rays on their views' canvases, and (N, 2) float64 positions of the canvas pixel centres it sampled
        (the nearest, with the rounding the resampling used). For a pinhole camera both are the pixels."""
        pixels = np.asarray(pixels, dtype=np.int64)
        W = self.face_id.shape[1]
        if self.ray_uv is None:
            uv = np.stack([pixels % W, pixels // W], axis=1).astype(np.float64)
            return uv, uv.copy()
        uv = self.ray_uv[pixels]
        return uv, nearest_sample(uv, self.directions)


def nearest_sample(uv: np.ndarray, directions: bool) -> np.ndarray:
    """(N, 2) float64 centres of the canvas pixels nearest to positions ``uv`` (N, 2): on the canvas of a
    plane model as ``cv2.remap`` picks them from its float32 maps (half to even, as ``np.rint``); on the
    views of a direction camera (``directions``) rounded in float64."""
    return np.rint(uv if directions else uv.astype(np.float32)).astype(np.float64)


def depth_step(z, znear: float, zfar: float):
    """One step of a ``DEPTH_BITS`` depth buffer at depth ``z`` for the range [znear, zfar], depth units.

    From ``w = zfar (z - znear) / (z (zfar - znear))``: ``dz/dw = (zfar - znear) z^2 / (znear zfar)``.
    """
    z = np.asarray(z, dtype=np.float64)
    return 2.0 ** -DEPTH_BITS * (zfar - znear) * z * z / (znear * zfar)


# ------------------------------------------------------------------------------------------- projection
def projection_gl(K: np.ndarray, width: int, height: int, znear: float, zfar: float) -> np.ndarray:
    """(4, 4) float64 OpenGL projection for OpenCV intrinsics ``K`` (skew included) on a width x height
    viewport: OpenGL camera point (x, -y, -z) of OpenCV point (x, y, z) lands on the window position whose
    pixel is OpenCV pixel ``K @ (x/z, y/z, 1)``, pixel centres at +0.5 in OpenGL, rows flipped.
    """
    fx, s, cx = K[0, 0], K[0, 1], K[0, 2] - conventions.CORNER_TO_CENTER
    fy, cy = K[1, 1], K[1, 2] - conventions.CORNER_TO_CENTER
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 1] = -2.0 * s / width
    P[0, 2] = 1.0 - 2.0 * cx / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * cy / height - 1.0
    P[2, 2] = (zfar + znear) / (znear - zfar)
    P[2, 3] = 2.0 * zfar * znear / (znear - zfar)
    P[3, 2] = -1.0
    return P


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


def smallest_stretch(A: np.ndarray, B: np.ndarray, ok: np.ndarray, own: np.ndarray | None = None) -> np.ndarray:
    """How little the map from image pixels to positions (A, B) stretches, per pixel: the smallest singular
    value of its 2x2 Jacobian, from the pixel's right and lower neighbours.

    Parameters
    ----------
    A, B : (H, W) float64
        Each pixel's position on a plane (its ray's coordinates there).
    ok : (H, W) bool
        Pixels whose position exists.
    own : (H, W) bool, optional
        The pixels to measure (default: all); their neighbours need only ``ok``.

    Returns
    -------
    (M,) float64
        Plane units per image pixel in the direction the map compresses most, at each measured pixel whose
        two neighbours are ``ok`` (the last row and column have none).
    """
    ju = np.stack([A[:-1, 1:] - A[:-1, :-1], B[:-1, 1:] - B[:-1, :-1]], -1)
    jv = np.stack([A[1:, :-1] - A[:-1, :-1], B[1:, :-1] - B[:-1, :-1]], -1)
    both = ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, :-1]
    if own is not None:
        both &= own[:-1, :-1]
    if not both.any():
        return np.zeros(0)
    # smallest singular value of each 2x2 [d/du d/dv] in closed form: det / largest
    j00, j10, j01, j11 = ju[both][:, 0], ju[both][:, 1], jv[both][:, 0], jv[both][:, 1]
    S = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
    D = np.abs(j00 * j11 - j01 * j10)
    s_max = np.sqrt(0.5 * (S + np.sqrt(np.maximum(S * S - 4.0 * D * D, 0.0))))
    return D / np.where(s_max > 0, s_max, 1.0)


def _tiles(n: int) -> list[int]:
    """Offsets of tiles of size min(n, TILE) covering [0, n); the last one is moved back inside."""
    t = min(n, TILE)
    return sorted({min(k * t, n - t) for k in range(-(-n // t))})


# ---------------------------------------------------------------------------------------------- render
def _render_canvas(points_gl, faces, Kc, canvas_size, znear, zfar, cull_back, stats, view_gl=None):
    """Draw ``faces`` (F, 3) of ``points_gl`` (OpenGL camera frame) on the canvas: (Hc, Wc) int64 index
    into ``faces`` (-1 empty) and (Hc, Wc) float32 window depth (1 empty).

    ``view_gl`` (4, 4), optional, takes OpenGL camera coordinates to the canvas's view (a cube face's
    rotation, a signed permutation, so that multiplying it into the projection rounds nothing)."""
    gl = load_gl()
    pyrender = gl.pyrender
    Wc, Hc = canvas_size
    tw, th = min(Wc, TILE), min(Hc, TILE)
    positions = np.ascontiguousarray(points_gl[faces].reshape(-1, 3), dtype=np.float32)
    n = len(faces)
    index = np.full((Hc, Wc), -1, dtype=np.int64)
    wdepth = np.ones((Hc, Wc), dtype=np.float32)
    canvas_renderer = renderer(tw, th)
    material = pyrender.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0,
                                                  roughnessFactor=1.0, doubleSided=not cull_back)
    n_pass = max(1, -(-n // IDS_PER_PASS))
    offsets_x, offsets_y = _tiles(Wc), _tiles(Hc)
    bad = 0
    for p in range(n_pass):
        first = p * IDS_PER_PASS
        local = np.arange(n, dtype=np.int64) - first + 1
        code = np.where((local >= 1) & (local <= IDS_PER_PASS), local, 0)
        rgb = np.stack([code & 255, (code >> 8) & 255, (code >> 16) & 255], axis=1).astype(np.float32) / 255.0
        colors = np.repeat(np.concatenate([rgb, np.ones((n, 1), np.float32)], axis=1), 3, axis=0)
        prim = pyrender.Primitive(positions=positions, color_0=colors, mode=pyrender.constants.GLTF.TRIANGLES,
                                  material=material)
        scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[0.0, 0.0, 0.0])
        pmesh = pyrender.Mesh([prim])
        scene.add(pmesh, pose=np.eye(4))
        cam_node = scene.add(gl.Camera(np.eye(4), znear, zfar), pose=np.eye(4))
        for oy in offsets_y:
            for ox in offsets_x:
                K_tile = Kc.copy()
                K_tile[0, 2] -= ox
                K_tile[1, 2] -= oy
                P = projection_gl(K_tile, tw, th, znear, zfar)
                cam_node.camera.P = P if view_gl is None else P @ view_gl
                rgba, w = canvas_renderer.render(scene, flags=pyrender.RenderFlags.FLAT)
                got = (rgba[..., 0].astype(np.int64) | (rgba[..., 1].astype(np.int64) << 8)
                       | (rgba[..., 2].astype(np.int64) << 16))
                bad += int(np.count_nonzero(got > min(IDS_PER_PASS, n - first)))
                drawn = got > 0
                sub = index[oy:oy + th, ox:ox + tw]
                sub[drawn] = first + got[drawn] - 1
                if p == 0:
                    wdepth[oy:oy + th, ox:ox + tw] = w
                stats["tiles"] = stats.get("tiles", 0) + 1
        # Drop the scene's GPU buffers now rather than at the next render of this renderer.
        canvas_renderer._platform.make_current()
        prim.delete()
        canvas_renderer._renderer._meshes.discard(pmesh)
        canvas_renderer._platform.make_uncurrent()
    if bad:
        raise RuntimeError(f"rasterizer returned {bad} pixels whose colour is not a face code (colours were "
                           f"blended or converted: multisampling, gamma or lighting is on)")
    stats["passes"] = n_pass
    stats["tile_size"] = (tw, th)
    return index, wdepth


def _sample_depth(index, wdepth, uv, face_near, nearest=None):
    """Window depth at the canvas positions ``uv`` (N, 2) on the face ``face_near`` (N,) seen by the nearest
    sample: bilinear when the 2x2 neighbourhood is all that face, the plane through three corners when
    three are, else the nearest sample's (``nearest`` (N, 2), by default ``nearest_sample(uv, False)``).
    Returns (N,) float64 w and (N,) bool exact."""
    u, v = uv[:, 0], uv[:, 1]
    i0 = np.floor(u).astype(np.int64)
    j0 = np.floor(v).astype(np.int64)
    fu, fv = u - i0, v - j0
    corners = [(0, 0), (1, 0), (0, 1), (1, 1)]
    same = np.stack([index[j0 + dj, i0 + di] == face_near for di, dj in corners], axis=1)
    wc = np.stack([wdepth[j0 + dj, i0 + di].astype(np.float64) for di, dj in corners], axis=1)
    n_same = same.sum(axis=1)
    w = np.empty(len(u))
    exact = np.zeros(len(u), dtype=bool)

    # nearest sample (cv2.remap's rounding: half to even, as np.rint)
    q = nearest_sample(uv, False) if nearest is None else nearest
    ni, nj = q[:, 0].astype(np.int64), q[:, 1].astype(np.int64)
    w[:] = wdepth[nj, ni]

    four = n_same == 4
    w[four] = ((1 - fu) * (1 - fv) * wc[:, 0] + fu * (1 - fv) * wc[:, 1] + (1 - fu) * fv * wc[:, 2]
               + fu * fv * wc[:, 3])[four]
    exact |= four
    three = n_same == 3
    if three.any():
        k = np.flatnonzero(three)
        missing = np.argmin(same[k], axis=1)
        mi, mj = np.array(corners)[missing].T
        oi, oj = 1 - mi, 1 - mj  # the corner opposite the missing one, and the two beside it
        idx = lambda di, dj: di + 2 * dj  # noqa: E731
        w_o = wc[k, idx(oi, oj)]
        w_u = wc[k, idx(mi, oj)]  # differs from the opposite corner in u only
        w_v = wc[k, idx(oi, mj)]  # in v only
        w[k] = w_o + (fu[k] - oi) * (w_u - w_o) / (mi - oi) + (fv[k] - oj) * (w_v - w_o) / (mj - oj)
        exact[k] = True
    return w, exact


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
        from .raster_wide import rasterize_directions  # it draws with this module's canvases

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
        index, wdepth = _render_canvas(points_gl, faces, Kc, canvas_size, znear, zfar, backface == "cull", stats)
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
        w[hit], exact[hit] = _sample_depth(index, wdepth, uv[hit], idx[hit])
    hit = idx >= 0
    face_id = np.where(hit, draw[np.where(hit, idx, 0)], -1).astype(np.int32).reshape(H, W)
    z = znear * zfar / (zfar - w * (zfar - znear))
    depth = np.where(hit, z, 0.0).reshape(H, W)
    stats.update(render_s=t2 - t1, total_s=time.perf_counter() - t0)
    view = RasterView("camera", np.eye(3), Kc, canvas_size, znear, zfar)
    return Raster(face_id, depth.astype(np.float32), depth, znear, zfar, float(depth_step(zfar, znear, zfar)),
                  rendered.reshape(H, W), exact.reshape(H, W), Kc, canvas_size, stats, views=[view], ray_uv=uv)
