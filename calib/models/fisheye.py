"""OpenCV's fisheye (equidistant, Kannala-Brandt) model, ``cv::fisheye``, with its analytic Jacobian.

Coefficients ``k1 k2 k3 k4``. On the plane z = 1 an undistorted point ``(x, y)`` with ``r = hypot(x, y)``
and ``theta = atan(r)`` (the angle off the optical axis) maps to

    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    xy_d    = xy * theta_d / r                (xy_d = xy at r = 0)

This module is the model on the plane z = 1, for rays in front of the camera (z > 0), exactly as OpenCV
computes it. The family goes on past 90 degrees (``theta = atan2(r, z)`` up to pi or to its fold):
``MODEL.whole_range`` is the same polynomial on the equidistant plane
(``calib.models.equidistant.FISHEYE_WHOLE_RANGE``), which ``calib.Camera`` uses for the rays the plane
cannot hold.

Fold-over radius
----------------
The map folds where ``d theta_d / d theta = 1 + 3 k1 theta^2 + 5 k2 theta^4 + 7 k3 theta^6 + 9 k4 theta^8``
first reaches zero for ``theta`` in ``(0, pi/2)``. That is a quartic in ``theta^2``; its real roots are found
with ``numpy.roots`` and the smallest one inside the range whose sign change is confirmed by evaluating the
polynomial either side is kept. ``max_radius`` returns it as the undistorted radius ``tan(theta)``, or
``inf`` when the derivative stays positive up to ``pi/2``. (A root where the derivative only touches zero
does not make the map fold, so it is not reported.)
"""

from __future__ import annotations

import cv2
import numpy as np

from .base import DistortionModel
from .direction import always
from .equidistant import FISHEYE_WHOLE_RANGE

PARAM_NAMES = ("k1", "k2", "k3", "k4")
PARAM_COUNTS = (4,)

#: A root of the quartic in theta^2 counts as real when its imaginary part is below this fraction of its
#: size: simple real roots come out of ``numpy.roots`` with imaginary parts at rounding level (~1e-16).
REAL_ROOT_TOLERANCE = 1e-9
#: What ``cv2.fisheye.undistortPoints`` writes (to both coordinates) for a point it did not converge on.
OPENCV_NOT_CONVERGED = -1e6
#: Relative offset either side of a root at which the sign change of d theta_d / d theta is confirmed.
ROOT_SIGN_PROBE = 1e-6


def _dtheta_d(t2: np.ndarray, k) -> np.ndarray:
    """d theta_d / d theta as a function of theta^2."""
    k1, k2, k3, k4 = k
    return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))


def distort(xy: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted -> distorted normalised coordinates, with the analytic Jacobian.

    Parameters
    ----------
    xy : (N, 2) float64
        Undistorted points on the plane z = 1.
    params : (4,) float64
        ``k1 k2 k3 k4``.

    Returns
    -------
    xy_d : (N, 2) float64
        Distorted normalised coordinates.
    jac : (N, 2, 2) float64
        ``jac[i, a, b] = d xy_d[i, a] / d xy[i, b]``.

    Notes
    -----
    With ``g(r) = theta_d / r`` the Jacobian is ``g I + (d theta_d / dr - g) u u^T`` with ``u = xy / r``.
    Both terms are bounded and well conditioned as ``r -> 0`` (``g -> 1``, ``d theta_d / dr -> 1``, so the
    second term vanishes), which avoids the ``g'(r) / r`` cancellation of the textbook form.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    k1, k2, k3, k4 = np.asarray(params, dtype=np.float64).ravel()
    x, y = xy[:, 0], xy[:, 1]
    r = np.hypot(x, y)
    pos = r > 0.0
    r_safe = np.where(pos, r, 1.0)
    theta = np.arctan(r)
    t2 = theta * theta
    poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
    dpoly = _dtheta_d(t2, (k1, k2, k3, k4))
    theta_over_r = np.where(pos, theta / r_safe, 1.0)
    g = theta_over_r * poly
    dtheta_d_dr = dpoly / (1.0 + r * r)
    ux = np.where(pos, x / r_safe, 0.0)
    uy = np.where(pos, y / r_safe, 0.0)
    c = dtheta_d_dr - g

    out = np.empty((len(xy), 2))
    out[:, 0] = x * g
    out[:, 1] = y * g
    jac = np.empty((len(xy), 2, 2))
    jac[:, 0, 0] = g + c * ux * ux
    jac[:, 0, 1] = c * ux * uy
    jac[:, 1, 0] = jac[:, 0, 1]
    jac[:, 1, 1] = g + c * uy * uy
    return out, jac


def initial_undistort(xy_d: np.ndarray, params: np.ndarray) -> np.ndarray:
    """OpenCV's ``cv2.fisheye.undistortPoints`` (default criteria, ``P=None``) on normalised coordinates: this
    model's ``DistortionModel.initial_undistort`` (``params``: ``k1 k2 k3 k4``), NaN where OpenCV reports
    that it did not converge."""
    pts = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    out = cv2.fisheye.undistortPoints(pts, np.eye(3), np.asarray(params, dtype=np.float64).ravel()).reshape(-1, 2)
    out[np.all(out == OPENCV_NOT_CONVERGED, axis=1)] = np.nan
    return out


def project_opencv(points_cam: np.ndarray, K: np.ndarray, params: np.ndarray) -> np.ndarray:
    """``cv2.fisheye.projectPoints`` with zero rotation and translation.

    Parameters
    ----------
    points_cam : (N, 3) float64
        Points in the camera frame, z > 0.
    K : (3, 3) float64
        Camera matrix; its skew is passed as OpenCV's ``alpha = K[0, 1] / K[0, 0]`` (``cv::fisheye`` reads
        only fx, fy, cx, cy from ``K``).
    params : (4,) float64
        ``k1 k2 k3 k4``.

    Returns
    -------
    (N, 2) float64
        Pixels.
    """
    pts = np.ascontiguousarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
    K = np.asarray(K, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros((0, 2))
    img, _ = cv2.fisheye.projectPoints(pts, np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), K,
                                       np.asarray(params, dtype=np.float64).ravel(), alpha=K[0, 1] / K[0, 0])
    return img.reshape(-1, 2)


def max_radius(params: np.ndarray) -> float:
    """Undistorted radius on z = 1 where the map first folds over (see the module docstring).

    Parameters
    ----------
    params : (4,) float64
        ``k1 k2 k3 k4``.

    Returns
    -------
    float
        ``tan(theta)`` at the first ``theta`` in ``(0, pi/2)`` where ``d theta_d / d theta`` crosses zero,
        ``inf`` when there is none.
    """
    k = np.asarray(params, dtype=np.float64).ravel()
    coeffs = np.array([9.0 * k[3], 7.0 * k[2], 5.0 * k[1], 3.0 * k[0], 1.0])  # highest power of theta^2 first
    nz = np.flatnonzero(coeffs)
    roots = np.roots(coeffs[nz[0]:]) if nz[0] < 4 else np.zeros(0)
    s_max = (np.pi / 2) ** 2
    candidates = sorted(
        float(s.real) for s in roots
        if abs(s.imag) <= REAL_ROOT_TOLERANCE * max(abs(s), 1.0) and 0.0 < s.real < s_max
    )
    for s in candidates:
        before, after = _dtheta_d(np.array([s * (1 - ROOT_SIGN_PROBE), s * (1 + ROOT_SIGN_PROBE)]), k)
        if before > 0.0 >= after:
            return float(np.tan(np.sqrt(s)))
    return float("inf")


MODEL = DistortionModel(
    name="fisheye",
    param_counts=PARAM_COUNTS,
    param_names=PARAM_NAMES,
    distort=distort,
    initial_undistort=initial_undistort,
    max_radius=max_radius,
    project_opencv=project_opencv,
    whole_range=FISHEYE_WHOLE_RANGE,
    radial=always,
)
