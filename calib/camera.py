"""Camera: intrinsics, a registered camera model, image size and pose; pixels to rays and back.

Conventions (stated once, in ``calib.conventions``): OpenCV camera axes (x right, y down, z forward),
``X_cam = R @ X_world + t``, pixel (0, 0) is the centre of the top-left pixel.

Two paths, one interface (``rays_cam``, ``pixel_rays``, ``project_cam``, ``project``, ``max_angle``):

- the models of the plane z = 1 (``pinhole``, ``opencv``) go through ``undistorted_normalized``, exactly as
  they always have, bit for bit;
- every other model goes through its ``DirectionModel`` (``calib.models``), whose rays may point
  backwards. OpenCV's ``fisheye`` keeps the plane's arithmetic, bit for bit, for every ray the plane z = 1
  holds (where that inverse converges), and its ``whole_range`` for the rest.
"""

from __future__ import annotations

import numpy as np

from . import conventions, field_of_view, rays
from .errors import CalibrationError
from .models import REGISTRY, DirectionModel, DistortionModel, direction_model, get_model
from .models.equidistant import fold_angle, theta_d_at
from .models.inverse import undistort

#: A stored rotation may deviate from orthonormal by this much (max |R^T R - I|) and is then projected to
#: the nearest rotation (SVD). Real files store rotations to ~1e-6 (instant-ngp's fox frames); 1e-4 leaves
#: two orders of margin and still rejects anything that is not meant to be a rotation.
ROTATION_TOLERANCE = 1e-4

#: Newton refinement of the inverse stops when the forward model reproduces the pixel to this many pixels.
#: Far below the 1e-6 px round-trip bound, and still ~1e4 ulps above float64 resolution at 4k pixels.
INVERSE_PIXEL_TOLERANCE = 1e-9


def nearest_rotation(R: np.ndarray, source: str | None = None) -> np.ndarray:
    """Project an almost-orthonormal 3x3 matrix to the nearest rotation; reject one that is far from it."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise CalibrationError(f"rotation must be 3x3, got shape {R.shape}", source)
    if not np.all(np.isfinite(R)):
        raise CalibrationError("rotation has NaN or inf entries", source)
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise CalibrationError(
            f"rotation is not orthonormal (max |R^T R - I| = {err:.2g}, det = {np.linalg.det(R):.3g}; "
            f"tolerance {ROTATION_TOLERANCE:g})",
            source,
        )
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def look_at_pose(eye, target, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``R, t`` (OpenCV axes) of a camera at ``eye`` looking at ``target``, with ``up`` up in
    the image (image y points along -``up`` projected). Looking along ``up`` picks any perpendicular.

    Examples
    --------
    >>> R, t = look_at_pose([0, -10, 0], [0, 0, 0])
    >>> R.round(12).tolist()   # x right = +X, y down = -Z, z forward = +Y
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if not np.isfinite(n) or n == 0:
        raise ValueError("look-at eye and target must differ")
    z /= n
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-12:
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z]) + 0.0  # no negative zeros
    return R, -R @ eye


def _k_entry(row: int, col: int, doc: str) -> property:
    """A read-only property holding ``K[row, col]`` as a float."""
    return property(lambda self: float(self.K[row, col]), doc=doc)


class Camera:
    """A calibrated camera.

    Parameters
    ----------
    K : (3, 3) array_like
        ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``, OpenCV pixel convention.
    dist : (P,) array_like, optional
        The model's parameters besides K, in its order (distortion coefficients in OpenCV's order for the
        OpenCV models); ``None`` means none.
    model : str
        Registry name (``calib.models.REGISTRY``): ``"pinhole"``, ``"opencv"`` (k1 k2 p1 p2 [k3 [k4 k5 k6
        [s1 s2 s3 s4 [tx ty]]]]), ``"fisheye"`` (OpenCV / Kannala-Brandt k1..k4, past 90 degrees),
        ``"equidistant"``, ``"fov"`` (omega), ``"division"`` (k), ``"mei"`` (xi [k1 k2 p1 p2]),
        ``"mei_equidistant"`` (xi k1..k4), ``"double_sphere"`` (xi alpha), ``"eucm"`` (alpha beta),
        ``"thin_prism_fisheye"``, ``"rad_tan_thin_prism_fisheye"`` (COLMAP's), ``"equirectangular"`` (K maps
        longitude and latitude to pixels; see ``Camera.equirectangular``), ``"equisolid"`` ([k1 k2 p1 p2 k3 k4
        sx1 sy1], Metashape's equisolid fisheye), ``"dual"`` (transition k1 k2, OpenSfM's).
    width, height : int
        Image size in pixels.
    R : (3, 3) array_like, optional
        World-to-camera rotation; identity by default. Re-orthonormalised within ``ROTATION_TOLERANCE``.
    t : (3,) array_like, optional
        World-to-camera translation; zero by default.
    name : str, optional
        View name (image name where the file has one).
    source : str, optional
        The file this camera was read from, named in error messages.

    Examples
    --------
    >>> cam = Camera([[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], width=640, height=480)
    >>> o, d, valid = cam.pixel_rays(np.array([[319.5, 239.5]]))
    >>> d.round(12).tolist(), bool(valid[0])
    ([[0.0, 0.0, 1.0]], True)
    """

    def __init__(self, K, dist=None, model="pinhole", width=None, height=None, R=None, t=None, name=None,
                 source=None):
        self.source = source
        self.name = name
        K = np.array(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera matrix K must be 3x3, got shape {K.shape}", source)
        if not np.all(np.isfinite(K)):
            raise CalibrationError("camera matrix K has NaN or inf entries", source)
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError(f"focal length must be positive (fx={K[0, 0]:g}, fy={K[1, 1]:g})", source)
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise CalibrationError("camera matrix K must have the form [[fx,s,cx],[0,fy,cy],[0,0,1]]", source)
        self.K = K

        if model not in REGISTRY:
            raise CalibrationError(f"unknown distortion model {model!r} (known: {', '.join(REGISTRY)})", source)
        self.model = model
        dist = np.zeros(0) if dist is None else np.array(dist, dtype=np.float64).ravel()
        if not np.all(np.isfinite(dist)):
            raise CalibrationError("distortion coefficients have NaN or inf entries", source)
        m = get_model(model)
        if dist.size not in m.param_counts:
            raise CalibrationError(
                f"distortion model {model!r} takes {' or '.join(map(str, m.param_counts))} coefficients, "
                f"got {dist.size}", source)
        problem = direction_model(model).check_params(dist)
        if problem is not None:
            raise CalibrationError(problem, source)
        self.dist = dist

        for label, value in (("width", width), ("height", height)):
            if (isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating))
                    or not np.isfinite(value) or int(value) != value or value <= 0):
                raise CalibrationError(f"image {label} must be a positive integer, got {value!r}", source)
        self.width = int(width)
        self.height = int(height)

        self.R = np.eye(3) if R is None else nearest_rotation(R, source)
        t = np.zeros(3) if t is None else np.array(t, dtype=np.float64).ravel()
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise CalibrationError(f"translation must be 3 finite numbers, got {t.tolist()}", source)
        self.t = t

    # ------------------------------------------------------------------ pose
    fx = _k_entry(0, 0, "Focal length along x, pixels.")
    fy = _k_entry(1, 1, "Focal length along y, pixels.")
    cx = _k_entry(0, 2, "Principal point x, pixels (OpenCV's pixel centres).")
    cy = _k_entry(1, 2, "Principal point y, pixels (OpenCV's pixel centres).")
    skew = _k_entry(0, 1, "K[0, 1], pixels.")

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def cam_from_world(self) -> np.ndarray:
        """4x4 world-to-camera transform."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @property
    def world_from_cam(self) -> np.ndarray:
        """4x4 camera-to-world transform (OpenCV camera axes)."""
        T = np.eye(4)
        T[:3, :3] = self.R.T
        T[:3, 3] = self.center
        return T

    def to_opengl_c2w(self) -> np.ndarray:
        """4x4 camera-to-world in the OpenGL / NeRF convention (camera looks down -z, y up)."""
        return conventions.opengl_c2w_from_cam_from_world(self.R, self.t)

    @classmethod
    def equirectangular(cls, width, height, lon_range=(-np.pi, np.pi), lat_range=(-0.5 * np.pi, 0.5 * np.pi),
                        R=None, t=None, name=None, source=None) -> "Camera":
        """A spherical camera of ``width x height`` pixels over a longitude/latitude window (radians; the
        whole sphere by default). Longitude 0 looks along +z and grows towards +x; latitude grows upwards
        (towards -y); see ``calib.models.equirectangular``."""
        from .models.equirectangular import window_K

        try:
            K = window_K(width, height, lon_range, lat_range)
        except ValueError as exc:
            raise CalibrationError(str(exc), source) from None
        return cls(K, None, "equirectangular", width, height, R, t, name, source)

    @classmethod
    def from_opengl_c2w(cls, c2w, K, dist=None, model="pinhole", width=None, height=None, name=None,
                        source=None) -> "Camera":
        """A camera whose pose is given as an OpenGL / NeRF camera-to-world 4x4."""
        c2w = np.asarray(c2w, dtype=np.float64)
        if c2w.shape not in ((4, 4), (3, 4)) or not np.all(np.isfinite(c2w)):
            raise CalibrationError("camera-to-world transform must be a finite 3x4 or 4x4 matrix", source)
        if c2w.shape == (4, 4) and np.abs(c2w[3] - [0, 0, 0, 1]).max() > ROTATION_TOLERANCE:
            raise CalibrationError(f"camera-to-world bottom row must be [0, 0, 0, 1], got {c2w[3].tolist()}", source)
        R_gl = nearest_rotation(c2w[:3, :3], source)
        c2w = c2w.copy()
        c2w[:3, :3] = R_gl
        R, t = conventions.cam_from_world_from_opengl_c2w(c2w)
        return cls(K, dist, model, width, height, R, t, name, source)

    def with_pose(self, R, t, name=None) -> "Camera":
        """The same intrinsics at another pose."""
        return Camera(self.K, self.dist, self.model, self.width, self.height, R, t,
                      self.name if name is None else name, self.source)

    def look_at(self, eye, target, up=(0.0, 0.0, 1.0), name=None) -> "Camera":
        """The same intrinsics placed at ``eye`` looking at ``target``, ``up`` up in the image."""
        R, t = look_at_pose(eye, target, up)
        return self.with_pose(R, t, name)

    def scaled(self, scale: float) -> "Camera":
        """The camera at ``scale`` times its resolution: size rounded (at least 1), K scaled by the exact
        size ratio about the image corner (OpenCV pixel centres: ``c' = (c + 0.5) s - 0.5``), distortion and
        pose unchanged."""
        w = max(1, int(round(self.width * scale)))
        h = max(1, int(round(self.height * scale)))
        sx, sy = w / self.width, h / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(K, self.dist, self.model, w, h, self.R, self.t, self.name, self.source)

    # ------------------------------------------------------------- intrinsics
    @property
    def distortion(self):
        """The registered model (a ``DistortionModel`` of the plane z = 1, or a ``DirectionModel``)."""
        return get_model(self.model)

    @property
    def direction_model(self) -> DirectionModel:
        """The model as a ``DirectionModel`` (``calib.models.direction_model``)."""
        return direction_model(self.model)

    @property
    def _on_plane_only(self) -> bool:
        """A model of the plane z = 1 with nothing beyond it (pinhole, opencv): the original path."""
        m = self.distortion
        return isinstance(m, DistortionModel) and m.whole_range is None

    @property
    def rays_on_plane(self) -> bool:
        """True for the models of the plane z = 1 (pinhole, opencv), whose pixel rays are made from undistorted
        normalised coordinates (``undistorted_normalized``), as the engine's planar paths make them on the fly;
        the other models give unit directions (``rays_cam``)."""
        return self._on_plane_only

    @property
    def has_distortion(self) -> bool:
        """False when there is nothing to undistort: a pinhole, or OpenCV's radial-tangential model with every
        coefficient zero. Every other model differs from a pinhole even with zero parameters (a fisheye with
        k1..k4 = 0 is the equidistant lens, not a pinhole)."""
        if self.model == "pinhole":
            return False
        return bool(np.any(self.dist != 0)) if self._on_plane_only else True

    @property
    def is_planar(self) -> bool:
        """True when the model is defined on the plane z = 1 and every valid ray has z > 0, so that
        ``undistorted_normalized`` holds every ray: always for ``pinhole`` and ``opencv``, and for any other
        model whose ``max_angle`` is below 90 degrees."""
        return self._on_plane_only or self.max_angle < 0.5 * np.pi

    @property
    def max_angle(self) -> float:
        """The largest angle (radians) from the optical axis +z of any valid ray through the image (its outer
        edges included); ``calib.field_of_view.max_angle`` says how it is bounded."""
        return field_of_view.max_angle(self)

    def normalized_from_pixel(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) distorted normalised coordinates, inverting K (skew included)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        y = (pixels[:, 1] - self.cy) / self.fy
        x = (pixels[:, 0] - self.cx - self.skew * y) / self.fx
        return np.stack([x, y], axis=1)

    def pixel_from_normalized(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) distorted normalised coordinates -> (N, 2) pixels, applying K."""
        xy = np.asarray(xy, dtype=np.float64)
        u = self.fx * xy[:, 0] + self.skew * xy[:, 1] + self.cx
        v = self.fy * xy[:, 1] + self.cy
        return np.stack([u, v], axis=1)

    def pixel_grid(self) -> np.ndarray:
        """(H*W, 2) float64 pixel centres, row-major (index = v * width + u)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        return np.stack([u.ravel(), v.ravel()], axis=1)

    def max_radius(self) -> float:
        """Undistorted radius on z = 1 beyond which the distortion folds over (inf when it never does). For a
        ``DirectionModel``, ``tan(max angle of the model)`` when that is below 90 degrees, else inf."""
        m = self.distortion
        if isinstance(m, DistortionModel):
            return m.max_radius(self.dist) if self.has_distortion else float("inf")
        limit = m.max_angle(self.dist)
        return float(np.tan(limit)) if limit < 0.5 * np.pi else float("inf")

    def _tolerance(self) -> float:
        """The inverse's residual tolerance in normalised units, from the pixel tolerance through the largest
        focal length."""
        return INVERSE_PIXEL_TOLERANCE / max(self.fx, self.fy)

    # -------------------------------------------------------- back-projection
    def _distorted_normalized(self, pixels: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) distorted normalised coordinates of ``pixels`` (every pixel centre when None) and (N,) which
        pixels are finite."""
        if pixels is None:
            xy_d = rays.grid_normalized(self.width, self.height, self.fx, self.skew, self.cx, self.fy, self.cy)
            return xy_d, np.ones(len(xy_d), dtype=bool)
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return self.normalized_from_pixel(pixels), np.all(np.isfinite(pixels), axis=1)

    def _undistort_on_plane(self, xy_d: np.ndarray, finite: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plane z = 1's inverse of a ``DistortionModel``: the original arithmetic, unchanged."""
        if not self.has_distortion:
            if finite.all():
                return xy_d, finite
            return np.where(finite[:, None], xy_d, 0.0), finite
        xy, valid = undistort(self.distortion, np.where(finite[:, None], xy_d, 0.0), self.dist, self._tolerance())
        valid &= finite & (np.hypot(xy[:, 0], xy[:, 1]) < self.max_radius())
        return np.where(valid[:, None], xy, 0.0), valid

    def _back_project(self, pixels: np.ndarray | None):
        """Rays of the models that are not ``_on_plane_only``.

        Returns
        -------
        dirs_cam : (N, 3) float64
            Unit directions; (0, 0, 1) where not valid.
        valid : (N,) bool
        xy_plane : (N, 2) float64
            Where ``on_plane``: the plane z = 1's own undistorted coordinates (fisheye), else 0.
        on_plane : (N,) bool
            Rays made by the plane's arithmetic (``dirs_cam`` from ``xy_plane`` exactly as the plane models
            make them).
        """
        xy_d, finite = self._distorted_normalized(pixels)
        n = len(xy_d)
        dirs = np.zeros((n, 3))
        valid = np.zeros(n, dtype=bool)
        xy_plane = np.zeros((n, 2))
        on_plane = np.zeros(n, dtype=bool)
        model = self.distortion
        if isinstance(model, DistortionModel):
            # Only a distorted radius below theta_d(90 degrees) (or the fold, if nearer) can have its ray on
            # the plane z = 1; the whole-range inverse takes every other pixel and every one the plane missed.
            theta_plane = min(0.5 * np.pi, fold_angle(self.dist, np.pi))
            inner = np.flatnonzero(finite & (np.hypot(xy_d[:, 0], xy_d[:, 1]) < theta_d_at(self.dist, theta_plane)))
            xy_in, ok_in = self._undistort_on_plane(xy_d[inner], finite[inner])
            hit = inner[ok_in]
            xy_plane[hit] = xy_in[ok_in]
            on_plane[hit] = True
            dirs[hit], _ = rays.rays_from_normalized(np.ascontiguousarray(xy_in[ok_in]), self.R)
            valid[hit] = True
            model = model.whole_range
        rest = np.flatnonzero(finite & ~on_plane)
        if rest.size:
            d, ok = model.unproject(xy_d[rest], self.dist, self._tolerance())
            dirs[rest[ok]] = d[ok]
            valid[rest[ok]] = True
        dirs[~valid] = (0.0, 0.0, 1.0)
        return dirs, valid, xy_plane, on_plane

    def undistorted_normalized(self, pixels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalised coordinates (x/z, y/z) of the rays through pixels, and which are valid.

        Parameters
        ----------
        pixels : (N, 2) float, optional
            Pixel coordinates (OpenCV convention); every pixel centre, row-major, when omitted.

        Returns
        -------
        xy : (N, 2) float64
            Points on the z = 1 plane; 0 where invalid.
        valid : (N,) bool
            False where the inverse did not converge or the ray lies beyond the fold-over radius, and for a
            model whose rays may point backwards, where the ray has z <= 0 (the plane cannot hold it; use
            ``rays_cam``).
        """
        if self._on_plane_only:
            return self._undistort_on_plane(*self._distorted_normalized(pixels))
        dirs, valid, xy_plane, on_plane = self._back_project(pixels)
        front = valid & ~on_plane & (dirs[:, 2] > 0.0)
        xy = xy_plane.copy()
        xy[front] = dirs[front, :2] / dirs[front, 2:]
        return xy, on_plane | front

    def rays_cam(self, pixels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Unit ray directions in the camera frame for ``pixels`` (as in ``undistorted_normalized``), and which
        are valid.

        Returns
        -------
        dirs_cam : (N, 3) float64
            Unit directions; z <= 0 (past 90 degrees) where the model represents such rays; (0, 0, 1) where
            not valid.
        valid : (N,) bool
            False where the inverse did not converge or the ray lies outside the model's valid region
            (beyond its fold-over or its largest angle).
        """
        if self._on_plane_only:
            xy, valid = self.undistorted_normalized(pixels)
            dirs_cam, _ = rays.rays_from_normalized(xy, self.R)
            return dirs_cam, valid
        dirs_cam, valid, _, _ = self._back_project(pixels)
        return dirs_cam, valid

    def pixel_rays(self, pixels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame rays through pixels.

        Parameters
        ----------
        pixels : (N, 2) float, optional
            Pixel coordinates; every pixel centre, row-major (index = v * width + u), when omitted.

        Returns
        -------
        origins : (N, 3) float64
            The camera centre, repeated.
        directions : (N, 3) float64
            Unit directions in the world frame (``R^T dirs_cam``).
        valid : (N,) bool
            Rays that exist: the inverse converged inside the model's valid region.
        """
        if self._on_plane_only:
            xy, valid = self.undistorted_normalized(pixels)
            _, dirs = rays.rays_from_normalized(xy, self.R)
        else:
            dirs_cam, valid, _, _ = self._back_project(pixels)
            dirs = rays.world_from_cam(dirs_cam, self.R)
        origins = np.broadcast_to(self.center, dirs.shape).copy()
        return origins, dirs, valid

    # ------------------------------------------------------------- projection
    def project_cam(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) camera-frame points -> (N, 2) pixels and (N,) valid.

        ``valid`` follows the model's own rule: for the plane models, in front (z > 0) and inside the
        fold-over radius, where the distortion is one-to-one; for the others, inside the model's valid
        region (its largest angle, before its fold). A point beyond the fold lands on a pixel that belongs to
        another ray, so it is not valid there. Pixels are meaningless (possibly NaN) where not valid.
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        model = self.distortion
        if isinstance(model, DirectionModel):
            xy, _, valid = model.project(p, self.dist)
            return self.pixel_from_normalized(xy), valid
        valid = p[:, 2] > 0
        z = np.where(valid, p[:, 2], 1.0)
        xy = p[:, :2] / z[:, None]
        if self.has_distortion:
            valid &= np.hypot(xy[:, 0], xy[:, 1]) < self.max_radius()
            xy, _ = self.distortion.distort(xy, self.dist)
        pixels = self.pixel_from_normalized(xy)
        if model.whole_range is not None:
            behind = np.flatnonzero(p[:, 2] <= 0)
            if behind.size:
                xy_b, _, valid[behind] = model.whole_range.project(p[behind], self.dist)
                pixels[behind] = self.pixel_from_normalized(xy_b)
        return pixels, valid

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> (N, 2) pixels and (N,) valid (the model's own rule, as ``project_cam``)."""
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        return self.project_cam(p @ self.R.T + self.t)

    def roundtrip_error(self, step: int = 1) -> float:
        """Largest |project(pixel_rays(p)) - p| in pixels over valid pixels (every ``step``-th row/column).
        Rays the plane z = 1 holds are reprojected with OpenCV's own forward model for the plane models
        (pinhole, opencv, fisheye); the others with the model's own ``project`` (which the tests hold to
        OpenCV or to formulas re-derived there)."""
        u, v = np.meshgrid(np.arange(0, self.width, step, dtype=np.float64),
                           np.arange(0, self.height, step, dtype=np.float64))
        pixels = np.stack([u.ravel(), v.ravel()], axis=1)
        dirs, valid = self.rays_cam(pixels)
        if not valid.any():
            return float("nan")
        model = self.distortion
        back = np.full((len(pixels), 2), np.nan)
        by_opencv = valid & (dirs[:, 2] > 0) if isinstance(model, DistortionModel) else np.zeros_like(valid)
        if by_opencv.any():
            oracle = model.project_opencv if self.has_distortion else get_model("pinhole").project_opencv
            back[by_opencv] = oracle(dirs[by_opencv], self.K, self.dist)
        by_model = valid & ~by_opencv
        if by_model.any():
            back[by_model] = self.project_cam(dirs[by_model])[0]
        return float(np.abs(back[valid] - pixels[valid]).max())

    def __repr__(self) -> str:
        return (f"Camera(name={self.name!r}, {self.width}x{self.height}, model={self.model!r}, "
                f"fx={self.fx:.6g}, fy={self.fy:.6g}, cx={self.cx:.6g}, cy={self.cy:.6g})")
