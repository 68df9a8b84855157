"""Scene: the mesh made ready once; ``cast(camera)`` for images, ``cast_rays(o, d)`` for arbitrary rays.

``cast`` culls the faces to the camera's frustum and takes the per-camera tile path, or, for views with
many faces per pixel, traces the pixel rays through the BVH (``visibility.accel.central``); ``cast_rays``
uses the BVH, built on first use and kept. Every path runs the same Möller–Trumbore kernel (the BVH as a
vector copy with the same bits) on vertices made relative to the ray origin in float64, so the same rays
give the same hits on any of them.
"""

from __future__ import annotations

import time
from functools import cached_property

import numpy as np

from .accel import central
from .accel.views import scattered_pixels
from .accel.bvh import BVH
from .accel.frustum import FaceGroups
from .hits import Hits, RayHits, face_pixel_counts
from .kernels import methods
from .mesh import Mesh, load_mesh

BACKFACE_MODES = methods.BACKFACE_MODES

#: When camera views may build the BVH (``Scene(bvh=...)``): "auto", once the views that wanted it have
#: cost as much beyond its estimate as its build (ski rental: never more than twice the better of building
#: at once and never building); "when_wanted", at the first view that wants it; "never" (camera views then
#: take the tile path unless one is forced onto the BVH, whatever ``cast_rays`` built).
BVH_MODES = ("auto", "when_wanted", "never")
#: The estimates behind "auto" and ``plan_bvh``, CPU nanoseconds measured on the scene zoo
#: (``scripts/bench_scenes.py``): the BVH build per face, the tile path per face left after culling
#: (regions and binning) and the per-camera BVH path per pixel ray.
BVH_BUILD_NS_PER_FACE = 1100.0
TILES_NS_PER_FACE = 150.0
BVH_NS_PER_RAY = 200.0

#: Undistorted pixel grids a Scene keeps (one per set of intrinsics; ~90 MB each at 1920x1080 with the
#: cells its pixels are sorted into).
GRID_CACHE_ENTRIES = 4


def _cull(backface: str) -> bool:
    if backface not in BACKFACE_MODES:
        raise ValueError(f"backface must be one of {BACKFACE_MODES}, got {backface!r}")
    return backface == "cull"


class Scene:
    """A triangle mesh ready for visibility queries.

    Parameters
    ----------
    mesh : trimesh.Trimesh, Mesh, (vertices, faces) or path
        Anything ``visibility.mesh.load_mesh`` takes; a multi-mesh file is concatenated in file order.
    backface : {"count", "cull"}
        Default for queries: back faces are hit ("count": a camera does see the inside of an open surface)
        or ignored ("cull").
    bvh : {"auto", "when_wanted", "never"}
        When camera views that the path rule sends to the BVH may build it (``BVH_MODES``).
    """

    def __init__(self, mesh, backface: str = "count", bvh: str = "auto"):
        self.mesh: Mesh = load_mesh(mesh)
        self.backface = backface
        _cull(backface)
        if bvh not in BVH_MODES:
            raise ValueError(f"bvh must be one of {BVH_MODES}, got {bvh!r}")
        self.bvh_mode = bvh
        self.face_ok = ~self.mesh.degenerate
        # the engine's copy: the same faces, vertices renumbered for locality where their order is scattered
        self._vertices, self._faces = self.mesh.engine_arrays()
        self._bvh = None
        self._bvh_debt_s = 0.0
        self._grids: dict = {}

    @property
    def n_faces(self) -> int:
        return self.mesh.n_faces

    @property
    def bvh(self):
        """The BVH over the faces (binned SAH), built on first use and kept."""
        if self._bvh is None:
            self._bvh = BVH(self._vertices, self._faces, self.face_ok)
        return self._bvh

    @cached_property
    def face_groups(self):
        """The mesh's faces in groups with one box each (``frustum.FaceGroups``), for culling the views of a
        big mesh; None where they would not pay. Made on first use and kept."""
        return FaceGroups.for_mesh(self._vertices, self._faces, self.face_ok)

    def _bvh_build_cpu_s(self) -> float:
        """An estimate of the BVH's build, CPU seconds."""
        return BVH_BUILD_NS_PER_FACE * 1e-9 * self.n_faces

    @staticmethod
    def _bvh_saving_cpu_s(faces_after_cull: int, rays: int) -> float:
        """An estimate of what a view's tile path costs beyond its BVH path, CPU seconds (>= 0)."""
        return max(0.0, 1e-9 * (TILES_NS_PER_FACE * faces_after_cull - BVH_NS_PER_RAY * rays))

    def _bvh_for_views(self, path):
        """(bvh, build_bvh) for ``central.cast_camera``, as ``bvh_mode`` and the debt so far allow."""
        if path == "bvh":
            return self._bvh, (lambda: self.bvh)
        if self.bvh_mode == "never":
            return None, None
        if self.bvh_mode == "when_wanted" or self._bvh_debt_s >= self._bvh_build_cpu_s():
            return self._bvh, (lambda: self.bvh)
        return self._bvh, None

    def plan_bvh(self, cameras, probes: int = 3) -> str:
        """Set ``bvh_mode`` for a batch of views (deterministic, whatever their order or split): "when_wanted"
        when up to ``probes`` of them (first, middle, last) want the BVH path and the estimated saving over
        all of them pays for the build, else "never". The probes cull to the image rectangle (a distorted
        camera's undistorted extent is close to it); nothing is cast. Returns the mode."""
        cameras = list(cameras)
        if not cameras:
            return self.bvh_mode
        picks = sorted({0, len(cameras) // 2, len(cameras) - 1})[:probes]
        saving = 0.0
        for k in picks:
            cam = cameras[k]
            n_cull = central.faces_after_cull(self._vertices, self._faces, self.face_ok, cam.R, cam.K,
                                              cam.width, cam.height, cam.center, groups=self.face_groups)
            rays = cam.width * cam.height
            if central.choose_path(n_cull, rays) == "bvh":
                saving += self._bvh_saving_cpu_s(n_cull, rays)
        saving *= len(cameras) / len(picks)
        self.bvh_mode = "when_wanted" if saving >= self._bvh_build_cpu_s() else "never"
        return self.bvh_mode

    def cast(self, camera, backface: str | None = None, method: str | None = None,
             precision: str | None = None, path: str | None = None) -> Hits:
        """What ``camera`` sees at every pixel centre.

        Parameters
        ----------
        camera : calib.Camera
        backface : {"count", "cull"}, optional
            Overrides the scene's default.
        method : str, optional
            Ray/triangle method (``visibility.kernels.methods.METHODS``); the engine's own,
            ``moller_trumbore_watertight``, by default.
        precision : {"float64", "float32"}, optional
            The method's arithmetic; by default ``methods.DEFAULT_PRECISION`` (see README, "Ray/triangle methods").
        path : {"tiles", "bvh"}, optional
            Force the engine's path for this view; by default ``visibility.accel.central.choose_path`` picks
            the faster one from the faces left after culling per pixel ray (the same bits either way). When
            a view that wants the BVH path may build the BVH is up to ``bvh_mode`` (``BVH_MODES``); forcing
            the BVH path builds it.

        Returns
        -------
        Hits
            ``face_id`` (H, W) int32, ``depth`` (H, W) float32 z-depth, ``bary`` (H, W, 2) float32,
            ``visible_faces`` and ``pixel_count``.
        """
        cull_back = _cull(backface or self.backface)
        t0 = time.perf_counter()
        method = method or methods.DEFAULT_METHOD
        bvh, build = self._bvh_for_views(path)
        if not camera.rays_on_plane:  # unit directions: one planar view, or the faces of a cube
            if method != methods.DEFAULT_METHOD or precision not in (None, "float64"):
                raise ValueError(f"method {method!r} in {precision or 'float64'} runs on pinhole and OpenCV "
                                 f"cameras only; a {camera.model!r} camera takes the engine's own kernel")
            views, distance, invalid = self._direction_views(camera)
            t1 = time.perf_counter()
            face_id, t, depth, bary, stats = central.cast_directions(
                self._vertices, self._faces, self.face_ok, camera.R, camera.width, camera.height,
                camera.center, views, cull_back, bvh=bvh, build_bvh=build, path=path, distance=distance,
                groups=self.face_groups)
        else:
            if camera.has_distortion:
                xy, valid, scattered = self._undistorted_grid(camera)
            else:  # rays are made on the fly from K, bit for bit as Camera.pixel_rays makes them
                xy = valid = scattered = None
            invalid = 0 if valid is None else int((~valid).sum())
            t1 = time.perf_counter()
            precision = precision or methods.DEFAULT_PRECISION
            face_id, t, depth, bary, stats = central.cast_camera(
                self._vertices, self._faces, self.face_ok, camera.R, camera.K, camera.width,
                camera.height, camera.center, xy, valid, cull_back, method, precision, bvh=bvh, build_bvh=build,
                path=path, scattered=scattered, groups=self.face_groups)
        visible, counts = face_pixel_counts(face_id, self.n_faces)
        t2 = time.perf_counter()
        if stats["path_wanted"] == "bvh" and stats["path"].startswith("tiles") and self.bvh_mode == "auto":
            # ski rental: add this view's estimated saving, until the views that wanted it pay for a build
            self._bvh_debt_s += self._bvh_saving_cpu_s(stats["faces_after_cull"], stats["rays"])
            stats["bvh_debt_cpu_s"] = self._bvh_debt_s
        stats.update(undistort_s=t1 - t0, cast_s=t2 - t1, degenerate_faces=self.mesh.n_degenerate,
                     invalid_pixels=invalid)
        h, w = camera.height, camera.width
        return Hits(face_id.reshape(h, w), depth.reshape(h, w), bary.reshape(h, w, 2), t.reshape(h, w),
                    visible, counts, stats)

    def _undistorted_grid(self, camera):
        """The full-image undistorted grid of a distorted camera, kept per intrinsics: (xy, valid, its
        pixels sorted into cells on the undistorted plane).

        Newton's inverse per pixel is most of a distorted view's cost (0.6 s of 1 s for a 1080x1920 fox
        frame) and, like the cells, depends on the intrinsics only, which the views of one capture share.
        The kernels only read the arrays, so handing out the cached ones gives the same bits as
        recomputing them.
        """
        key = (camera.model, camera.width, camera.height, camera.K.tobytes(), camera.dist.tobytes())
        grid = self._grids.get(key)
        if grid is None:
            xy, valid = camera.undistorted_normalized()
            grid = xy, valid, scattered_pixels(xy, valid, camera.K)
            if len(self._grids) >= GRID_CACHE_ENTRIES:
                self._grids.pop(next(iter(self._grids)))
            self._grids[key] = grid
        return grid

    def _direction_views(self, camera):
        """The planar views of a camera whose rays are unit directions, kept per intrinsics: (views, whether
        its depth is the ray distance, invalid pixels). See ``central.direction_views``."""
        key = ("directions", camera.model, camera.width, camera.height, camera.K.tobytes(), camera.dist.tobytes())
        entry = self._grids.get(key)
        if entry is None:
            dirs_cam, valid = camera.rays_cam()
            max_angle = camera.max_angle
            # a view pixel about a camera pixel: the angle between the rays of two neighbouring pixels
            # near the principal point
            c = np.array([[camera.cx, camera.cy], [camera.cx + 1.0, camera.cy]])
            pair, ok = camera.rays_cam(c)
            step = float(np.arccos(np.clip(pair[0] @ pair[1], -1.0, 1.0))) if ok.all() else 0.0
            focal = 1.0 / step if step > 0.0 else max(camera.fx, camera.fy)
            distance = central.depth_is_distance(max_angle)
            entry = (central.direction_views(dirs_cam, valid, max_angle, focal, distance), distance,
                     int((~valid).sum()))
            if len(self._grids) >= GRID_CACHE_ENTRIES:
                self._grids.pop(next(iter(self._grids)))
            self._grids[key] = entry
        return entry

    def visible_points(self, points, camera, tolerance=None, backface=None):
        """Which 3D points ``camera`` sees: in the image, in front, not occluded by the mesh beyond
        ``tolerance`` (world units; default 1e-5 of each point's distance). See ``visibility.points``."""
        from .points import visible_points

        return visible_points(self, points, camera, tolerance, backface)

    def cast_rays(self, origins, directions, backface: str | None = None) -> RayHits:
        """Closest hits of arbitrary rays (BVH path).

        Parameters
        ----------
        origins : (N, 3) float
        directions : (N, 3) float
            Any non-zero finite length; normalised while the BVH sorts them (as
            ``visibility.accel.bvh.unit_rays`` does), so ``t`` is a distance.
        """
        cull_back = _cull(backface or self.backface)
        origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
        if origins.shape != directions.shape:
            raise ValueError(f"origins {origins.shape} and directions {directions.shape} differ in shape")
        face_id, t, u, v = self.bvh.cast(origins, directions, cull_back=cull_back, normalise=True)
        return RayHits(face_id, t, u, v)
