"""The equidistant projection and the Kannala-Brandt theta polynomial on its plane, over the whole sphere.

The equidistant projection maps a direction at angle ``theta = atan2(r, z)`` from the optical axis
(``r = hypot(x, y)``) to the point ``theta * (x, y) / r`` of its plane: the plane's radius *is* the angle, so
it holds every direction except straight backwards (theta = pi, where the azimuth is lost). Registered alone
as ``"equidistant"`` (no parameters; COLMAP's SIMPLE_FISHEYE and FISHEYE).

On that plane, ``KB_THETA`` scales each point by the Kannala-Brandt polynomial,

    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),

which is OpenCV's fisheye model (``cv::fisheye``, Basalt's ``kb4``, Kalibr's ``equidistant``) over its whole
range: ``FISHEYE_WHOLE_RANGE``, the ``whole_range`` of the registered ``"fisheye"`` model. The inverse is the
shared Newton inverse on the plane.

Valid region: theta < pi, and theta before the first fold of theta_d, where ``d theta_d / d theta`` first
crosses zero (``fold_angle``); with no fold before pi, the limit is pi itself.
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel, DistortionModel
from .direction import always, as_params, as_points, compose, no_problem, radially_scaled

#: A root of the derivative polynomial (in theta^2) counts as real when its imaginary part is below this
#: fraction of its size: simple real roots come out of ``numpy.roots`` with imaginary parts at rounding level.
REAL_ROOT_TOLERANCE = 1e-9
#: Relative offset either side of a root at which the sign change of the derivative is confirmed (a root
#: where the derivative only touches zero does not fold the map).
ROOT_SIGN_PROBE = 1e-6
#: A term of the derivative polynomial whose largest value over the search range is below this fraction of
#: the sum of all terms' largest values is below float64 rounding of the derivative there: it cannot move a
#: sign change, so it is left out of the root finding.
NEGLIGIBLE_TERM = np.finfo(np.float64).eps


def fold_angle(k: np.ndarray, theta_max: float) -> float:
    """First fold of ``theta (1 + k[0] theta^2 + k[1] theta^4 + ...)`` in ``(0, theta_max)``.

    Parameters
    ----------
    k : (n,) float64
        Coefficients of theta^2, theta^4, ... in the polynomial factor.
    theta_max : float
        End of the search (pi on the equidistant plane).

    Returns
    -------
    float
        The smallest theta in ``(0, theta_max)`` where the derivative
        ``1 + 3 k[0] theta^2 + 5 k[1] theta^4 + ...`` crosses from positive to non-positive (a polynomial in
        theta^2, solved by ``numpy.roots``), else ``theta_max``.

    Notes
    -----
    ``calib.models.fisheye.max_radius`` is the same search on (0, pi/2), kept as it was for the plane z = 1.
    """
    k = np.asarray(k, dtype=np.float64).ravel()
    ascending = np.concatenate([[1.0], (2.0 * np.arange(1, k.size + 1) + 1.0) * k])
    s_max = theta_max * theta_max
    # Leading terms that cannot reach rounding level of the derivative anywhere in the range are dropped:
    # numpy.roots divides by the leading coefficient, and a negligible one (1e-70) spoils every root.
    reach = np.abs(ascending) * s_max ** np.arange(ascending.size)
    kept = np.flatnonzero(reach > NEGLIGIBLE_TERM * reach.sum())
    coeffs = ascending[:kept[-1] + 1][::-1]
    if coeffs.size == 1:
        return float(theta_max)
    roots = np.roots(coeffs)
    candidates = sorted(float(s.real) for s in roots
                        if abs(s.imag) <= REAL_ROOT_TOLERANCE * max(abs(s), 1.0) and 0.0 < s.real < s_max)
    for s in candidates:
        before, after = np.polyval(coeffs, [s * (1 - ROOT_SIGN_PROBE), s * (1 + ROOT_SIGN_PROBE)])
        if before > 0.0 >= after:
            return float(np.sqrt(s))
    return float(theta_max)


# -------------------------------------------------------------------------------- the projection itself
def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> ``theta * (x, y) / r``, with the Jacobian; valid unless straight backwards (or zero).

    Arguments and results as ``DirectionModel.project``; no parameters. Valid: ``theta < pi`` (r > 0, or
    z > 0 on the axis).
    """
    p = as_points(points_cam)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    r = np.hypot(x, y)
    valid = (r > 0.0) | (z > 0.0)
    theta = np.arctan2(r, z)
    rr = r * r + z * z
    rr_safe = np.where(rr > 0.0, rr, 1.0)
    on_axis = r == 0.0
    g = np.where(on_axis, 1.0 / np.where(z > 0.0, z, 1.0), theta / np.where(on_axis, 1.0, r))
    xy_d, jac = radially_scaled(p, g, z / rr_safe, -r / rr_safe)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """``theta = |xy_d|`` -> the unit direction ``(sin theta * xy_d / theta, cos theta)``; valid for theta < pi.

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused).
    """
    q = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    theta = np.hypot(q[:, 0], q[:, 1])
    with np.errstate(invalid="ignore"):
        valid = theta < np.pi
    pos = theta > 0.0
    sinc = np.where(pos, np.sin(theta) / np.where(pos, theta, 1.0), 1.0)
    dirs = np.stack([q[:, 0] * sinc, q[:, 1] * sinc, np.cos(theta)], axis=1)
    return dirs, valid


PROJECTION = DirectionModel(name="equidistant", param_counts=(0,), param_names=(), project=project,
                            unproject=unproject, max_angle=lambda params: float(np.pi), radial=always,
                            check_params=no_problem)
#: Registered as is: the ideal fisheye, ``r = f theta``.
MODEL = PROJECTION


# ------------------------------------------------------------------ the theta polynomial on the plane
def kb_distort(q: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Equidistant-plane point ``q = theta u`` -> ``theta_d u``, with the Jacobian.

    Parameters
    ----------
    q : (N, 2) float64
    params : (4,) float64
        ``k1 k2 k3 k4``.

    Returns
    -------
    xy_d : (N, 2) float64
    jac : (N, 2, 2) float64
        With ``s = |q|^2`` and ``P(s) = 1 + k1 s + k2 s^2 + k3 s^3 + k4 s^4``: ``xy_d = P q`` and
        ``d xy_d / d q = P I + 2 P'(s) q q^T``.
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    k1, k2, k3, k4 = as_params(params)
    s = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]
    poly = 1.0 + s * (k1 + s * (k2 + s * (k3 + s * k4)))
    dpoly = k1 + s * (2.0 * k2 + s * (3.0 * k3 + s * 4.0 * k4))
    xy_d = q * poly[:, None]
    jac = 2.0 * dpoly[:, None, None] * (q[:, :, None] * q[:, None, :])
    jac[:, 0, 0] += poly
    jac[:, 1, 1] += poly
    return xy_d, jac


def identity_start(xy_d: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The distorted point itself as the Newton start (no closed-form estimate on the equidistant plane)."""
    return np.asarray(xy_d, dtype=np.float64).reshape(-1, 2).copy()


#: The Kannala-Brandt polynomial as a distortion of the equidistant plane; its radius limit is the fold
#: angle, or pi (straight backwards) without a fold.
KB_THETA = DistortionModel(name="kannala_brandt_theta", param_counts=(4,), param_names=("k1", "k2", "k3", "k4"),
                           distort=kb_distort, initial_undistort=identity_start,
                           max_radius=lambda params: fold_angle(as_params(params), np.pi), radial=always)

#: OpenCV's fisheye model over every direction it represents, past 90 degrees.
FISHEYE_WHOLE_RANGE = compose("fisheye", PROJECTION, KB_THETA, 0, (4,), KB_THETA.param_names)


def theta_d_at(params: np.ndarray, theta: float) -> float:
    """``theta_d(theta)`` of the Kannala-Brandt polynomial (the distorted radius of a ray at ``theta``)."""
    return float(kb_distort(np.array([[theta, 0.0]]), params)[0][0, 0])


