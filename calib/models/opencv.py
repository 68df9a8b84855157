"""OpenCV's radial-tangential model ("plumb_bob" and its extensions), with its analytic Jacobian.

Coefficients, in OpenCV's order, 4, 5, 8, 12 or 14 of them (missing trailing ones are zero)::

    k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]

On the plane z = 1 an undistorted point ``(x, y)`` with ``r2 = x^2 + y^2`` maps to

    radial  = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x'      = x radial + 2 p1 x y + p2 (r2 + 2 x^2) + s1 r2 + s2 r2^2
    y'      = y radial + p1 (r2 + 2 y^2) + 2 p2 x y + s3 r2 + s4 r2^2
    [X Y W] = T(tx, ty) @ [x' y' 1]
    xy_d    = (X / W, Y / W)

where ``T`` is the tilted-sensor projective map of OpenCV's ``computeTiltProjectionMatrix`` (identity
when ``tx = ty = 0``). This is the same arithmetic as ``cv::projectPoints``, so the two agree to rounding.

Fold-over radius
----------------
``max_radius`` looks at the radial part only: ``h(r) = r * radial(r)`` along any ray from the centre. The
tangential, thin-prism and tilt terms are ignored there (they are small in real calibrations, and the shared
inverse rejects any solution where the full 2x2 Jacobian has ``det <= 0``, which catches a fold they cause).
With ``s = r^2``, ``num(s)`` and ``den(s)`` the numerator and denominator of ``radial``,

    h'(r) = [(num + 2 s num') den - 2 s num den'] / den^2,

so ``h`` folds where the bracket first reaches zero, or where ``den`` first reaches zero (a pole). Both are
sampled on a dense grid of radii (geometric from ``FOLD_SEARCH_MIN_RADIUS``, merged with a linear grid, out to
``FOLD_SEARCH_MAX_RADIUS``); the first sample where either is ``<= 0`` is bracketed with the sample before
it and refined by bisection to float64 resolution. A dip below zero narrower than the grid spacing would be
missed; the grid is fine enough (spacing < 0.1 % of the radius) that this needs contrived coefficients, and
the ``det(J) > 0`` test of the inverse still rejects points there. No fold out to
``FOLD_SEARCH_MAX_RADIUS`` (about 87 degrees off axis) returns ``inf``.
"""

from __future__ import annotations

import cv2
import numpy as np

from .base import DistortionModel

PARAM_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty")
PARAM_COUNTS = (4, 5, 8, 12, 14)

#: Fold-over search range on z = 1. 20 is 87 degrees off axis: beyond any lens this model is fitted to.
FOLD_SEARCH_MAX_RADIUS = 20.0
#: Start of the geometric part of the fold search grid; below it ``h'(r) = 1 + O(r^2)`` cannot vanish for
#: coefficients of any sensible size.
FOLD_SEARCH_MIN_RADIUS = 1e-4
#: Samples in each of the geometric and linear grids: spacing below 0.1 % of the radius (geometric part).
FOLD_SEARCH_SAMPLES = 20000
#: Bisection steps: halving a grid cell 60 times reaches float64 resolution of the radius.
FOLD_BISECTION_STEPS = 60


def _full(params: np.ndarray) -> np.ndarray:
    """The coefficients padded with zeros to all 14."""
    p = np.zeros(14)
    params = np.asarray(params, dtype=np.float64).ravel()
    p[: params.size] = params
    return p


def tilt_matrix(tx: float, ty: float) -> np.ndarray:
    """OpenCV's ``computeTiltProjectionMatrix(tauX, tauY)``: the (3, 3) float64 tilted-sensor map."""
    ctx, stx = np.cos(tx), np.sin(tx)
    cty, sty = np.cos(ty), np.sin(ty)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, ctx, stx], [0.0, -stx, ctx]])
    rot_y = np.array([[cty, 0.0, -sty], [0.0, 1.0, 0.0], [sty, 0.0, cty]])
    rot_xy = rot_y @ rot_x
    proj_z = np.array([[rot_xy[2, 2], 0.0, -rot_xy[0, 2]], [0.0, rot_xy[2, 2], -rot_xy[1, 2]], [0.0, 0.0, 1.0]])
    return proj_z @ rot_xy


def distort(xy: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted -> distorted normalised coordinates, with the analytic Jacobian.

    Parameters
    ----------
    xy : (N, 2) float64
        Undistorted points on the plane z = 1.
    params : (P,) float64
        4, 5, 8, 12 or 14 coefficients in OpenCV's order.

    Returns
    -------
    xy_d : (N, 2) float64
        Distorted normalised coordinates.
    jac : (N, 2, 2) float64
        ``jac[i, a, b] = d xy_d[i, a] / d xy[i, b]``.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tx, ty = _full(params)
    x, y = xy[:, 0], xy[:, 1]
    xx, yy, xy2 = x * x, y * y, 2.0 * x * y
    r2 = xx + yy
    # Terms whose coefficients are all zero are skipped: most files have 4 or 5 coefficients.
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r2
    if k4 != 0.0 or k5 != 0.0 or k6 != 0.0:
        inv_den = 1.0 / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        dden = k4 + r2 * (2.0 * k5 + 3.0 * r2 * k6)
        radial *= inv_den
        dradial = (dradial - radial * dden) * inv_den
    xd0 = x * radial
    yd0 = y * radial
    cross = xy2 * dradial
    j00 = radial + 2.0 * xx * dradial
    j01 = cross
    j10 = cross.copy()
    j11 = radial + 2.0 * yy * dradial
    if p1 != 0.0 or p2 != 0.0:
        xd0 += p1 * xy2 + p2 * (r2 + 2.0 * xx)
        yd0 += p1 * (r2 + 2.0 * yy) + p2 * xy2
        tangential_cross = 2.0 * (p1 * x + p2 * y)
        j00 += 2.0 * p1 * y + 6.0 * p2 * x
        j01 += tangential_cross
        j10 += tangential_cross
        j11 += 6.0 * p1 * y + 2.0 * p2 * x
    if s1 != 0.0 or s2 != 0.0 or s3 != 0.0 or s4 != 0.0:
        xd0 += r2 * (s1 + s2 * r2)
        yd0 += r2 * (s3 + s4 * r2)
        prism_x = 2.0 * (s1 + 2.0 * s2 * r2)
        prism_y = 2.0 * (s3 + 2.0 * s4 * r2)
        j00 += x * prism_x
        j01 += y * prism_x
        j10 += x * prism_y
        j11 += y * prism_y

    out = np.empty((len(xy), 2))
    jac = np.empty((len(xy), 2, 2))
    if tx == 0.0 and ty == 0.0:
        out[:, 0], out[:, 1] = xd0, yd0
        jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1] = j00, j01, j10, j11
        return out, jac

    T = tilt_matrix(tx, ty)
    X = T[0, 0] * xd0 + T[0, 1] * yd0 + T[0, 2]
    Y = T[1, 0] * xd0 + T[1, 1] * yd0 + T[1, 2]
    W = T[2, 0] * xd0 + T[2, 1] * yd0 + T[2, 2]
    inv_w = np.where(W != 0.0, 1.0 / np.where(W != 0.0, W, 1.0), 1.0)  # OpenCV: W == 0 -> no division
    xd, yd = X * inv_w, Y * inv_w
    # d(X/W, Y/W) / d(x', y'): rows (T[a] - xd_a T[2]) / W
    t00 = (T[0, 0] - xd * T[2, 0]) * inv_w
    t01 = (T[0, 1] - xd * T[2, 1]) * inv_w
    t10 = (T[1, 0] - yd * T[2, 0]) * inv_w
    t11 = (T[1, 1] - yd * T[2, 1]) * inv_w
    out[:, 0], out[:, 1] = xd, yd
    jac[:, 0, 0] = t00 * j00 + t01 * j10
    jac[:, 0, 1] = t00 * j01 + t01 * j11
    jac[:, 1, 0] = t10 * j00 + t11 * j10
    jac[:, 1, 1] = t10 * j01 + t11 * j11
    return out, jac


def initial_undistort(xy_d: np.ndarray, params: np.ndarray) -> np.ndarray:
    """OpenCV's ``undistortPoints`` (default criteria, ``P=None``) on normalised coordinates: this model's
    ``DistortionModel.initial_undistort`` (``params`` in OpenCV's order), after five fixed-point iterations
    not converged in general (``calib.models.inverse.undistort`` refines it)."""
    pts = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(pts, np.eye(3), np.asarray(params, dtype=np.float64).ravel())
    return out.reshape(-1, 2)


def project_opencv(points_cam: np.ndarray, K: np.ndarray, params: np.ndarray) -> np.ndarray:
    """``cv2.projectPoints`` with zero rotation and translation.

    Parameters
    ----------
    points_cam : (N, 3) float64
        Points in the camera frame, z > 0.
    K : (3, 3) float64
        Camera matrix; its skew ``K[0, 1]``, which ``cv2.projectPoints`` ignores, is applied afterwards as
        ``u += skew * y_d`` with ``y_d = (v - cy) / fy`` recovered from OpenCV's own output.
    params : (P,) float64
        Coefficients in OpenCV's order.

    Returns
    -------
    (N, 2) float64
        Pixels.
    """
    pts = np.ascontiguousarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
    K = np.asarray(K, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros((0, 2))
    K0 = K.copy()
    K0[0, 1] = 0.0
    img, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K0, np.asarray(params, dtype=np.float64).ravel())
    img = img.reshape(-1, 2)
    if K[0, 1] != 0.0:
        img[:, 0] += K[0, 1] * (img[:, 1] - K[1, 2]) / K[1, 1]
    return img


def _radial_fold_indicator(r: np.ndarray, k: np.ndarray) -> np.ndarray:
    """min(bracket of h'(r), den(r)) for radii ``r``: the radial map folds or has a pole where it is <= 0."""
    k1, k2, k3, k4, k5, k6 = k
    s = r * r
    num = 1.0 + s * (k1 + s * (k2 + s * k3))
    den = 1.0 + s * (k4 + s * (k5 + s * k6))
    dnum = k1 + s * (2.0 * k2 + 3.0 * s * k3)
    dden = k4 + s * (2.0 * k5 + 3.0 * s * k6)
    bracket = (num + 2.0 * s * dnum) * den - 2.0 * s * num * dden
    return np.minimum(bracket, den)


def max_radius(params: np.ndarray) -> float:
    """Undistorted radius on z = 1 where the radial part first folds over (see the module docstring).

    Parameters
    ----------
    params : (P,) float64
        Coefficients in OpenCV's order.

    Returns
    -------
    float
        The smallest ``r`` in ``(0, FOLD_SEARCH_MAX_RADIUS]`` where ``d(r radial(r))/dr`` reaches 0 or the
        denominator of ``radial`` does; ``inf`` when neither happens in that range.
    """
    p = _full(params)
    k = np.array([p[0], p[1], p[4], p[5], p[6], p[7]])
    if not np.any(k):
        return float("inf")
    grid = np.union1d(
        np.geomspace(FOLD_SEARCH_MIN_RADIUS, FOLD_SEARCH_MAX_RADIUS, FOLD_SEARCH_SAMPLES),
        np.linspace(0.0, FOLD_SEARCH_MAX_RADIUS, FOLD_SEARCH_SAMPLES),
    )
    bad = _radial_fold_indicator(grid, k) <= 0.0
    if not bad.any():
        return float("inf")
    i = int(np.argmax(bad))
    if i == 0:
        return 0.0
    lo, hi = grid[i - 1], grid[i]
    for _ in range(FOLD_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if _radial_fold_indicator(np.array([mid]), k)[0] <= 0.0:
            hi = mid
        else:
            lo = mid
    return float(hi)


def is_radial(params: np.ndarray) -> bool:
    """No tangential, thin-prism or tilt terms: the map only scales each point along its radius."""
    p = _full(params)
    return not np.any(p[2:4]) and not np.any(p[8:])


MODEL = DistortionModel(
    name="opencv",
    param_counts=PARAM_COUNTS,
    param_names=PARAM_NAMES,
    distort=distort,
    initial_undistort=initial_undistort,
    max_radius=max_radius,
    project_opencv=project_opencv,
    radial=is_radial,
)
