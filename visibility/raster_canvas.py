"""Drawing one pinhole canvas with pyrender and reading it back: face ids from colour codes, window depth
converted to z, depth sampled on a pixel's own face; and the result types of the rasterizer.

``visibility.raster`` (its module docstring states how the picture is made) and ``visibility.raster_wide``
draw with these; the OpenGL platform and renderers are ``visibility.raster_gl``'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib import conventions

from .raster_gl import load_gl, renderer

#: Bits of the depth buffer (pyrender's framebuffer, and the one here, use GL_DEPTH_COMPONENT24).
DEPTH_BITS = 24
#: Face ids per colour pass: 24-bit codes, 0 reserved for "background or a face of another pass".
IDS_PER_PASS = 2 ** 24 - 1
#: Relative widening of [zmin, zmax]: float32 clip-space rounding (~1e-7 relative) must not clip the
#: nearest or farthest vertex; 1e-3 costs 0.2 % of the depth precision.
NEAR_FAR_MARGIN = 1e-3
#: znear as a share of zfar when the mesh reaches behind the camera plane (z <= 0).
NEAR_FLOOR_REL = 1e-3
#: Largest canvas side per render; larger canvases are drawn in tiles of this size.
TILE = 2048
#: Empty canvas pixels around the rays, so every 2x2 interpolation neighbourhood lies on the canvas.
CANVAS_PAD = 2
#: Relative widening of the box of projected vertices outside which rays are not drawn (rounding only).
BOUNDS_PAD_REL = 1e-9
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
def render_canvas(points_gl, faces, Kc, canvas_size, znear, zfar, cull_back, stats, view_gl=None):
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


def sample_depth(index, wdepth, uv, face_near, nearest=None):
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
