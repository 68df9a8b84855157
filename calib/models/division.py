"""Fitzgibbon's one-parameter division model (A. Fitzgibbon, "Simultaneous linear estimation of multiple
view geometry and lens distortion", CVPR 2001; COLMAP ``SIMPLE_DIVISION`` and ``DIVISION``).

Parameter ``k``. A pixel's normalised coordinates ``xy_d`` see the direction ``(x_d, y_d, 1 + k |xy_d|^2)``
(closed form, COLMAP's ``CamFromImg``), so for ``k < 0`` the rays beyond ``|xy_d| = 1 / sqrt(-k)`` point
backwards. The projection solves ``k rho^2 s^2 - z s + 1 = 0`` (``rho = hypot(x, y)``) for the smaller root,
``xy_d = s (x, y)`` with ``s = 2 / (z + sqrt(z^2 - 4 k rho^2))`` (COLMAP's ``ImgFromCam``; for z < 0 it is
evaluated as ``(sqrt(...) - z) / (-2 k rho^2)``, the same number without cancellation).

Valid region: the angle ``atan2(r_d, 1 + k r_d^2)`` increases with ``r_d`` for ``k <= 0`` (up to 180
degrees for k < 0, 90 degrees for the pinhole k = 0); for ``k > 0`` it folds at ``r_d = 1 / sqrt(k)``, an
angle of ``atan(1 / (2 sqrt(k)))``, where the projection's discriminant reaches zero.
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import always, as_params, as_points, as_xy_r2, no_problem, radially_scaled, unit_rows


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> normalised coordinates, with the Jacobian and the model's validity (see the module).

    Arguments and results as ``DirectionModel.project``; ``params``: ``k``.
    """
    p = as_points(points_cam)
    (k,) = as_params(params)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    rho2 = x * x + y * y
    disc = z * z - 4.0 * k * rho2
    sqrt_disc = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        den = np.where(z >= 0.0, z + sqrt_disc, -4.0 * k * rho2 / (sqrt_disc - z))  # z + sqrt(disc)
    valid = (disc > 0.0) & (den > 0.0)
    s = 2.0 / np.where(valid, den, 1.0)
    sqrt_safe = np.where(valid, sqrt_disc, 1.0)
    # With h = rho s: dh/drho = s + 2 k s^2 rho^2 / sqrt(disc), dh/dz = -rho s / sqrt(disc) (as s den = 2).
    rho = np.sqrt(rho2)
    xy_d, jac = radially_scaled(p, s, s + 2.0 * k * s * s * rho2 / sqrt_safe, -rho * s / sqrt_safe)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates -> the unit direction of ``(x_d, y_d, 1 + k r_d^2)``.

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused). ``params``: ``k``.
    Valid: ``k <= 0``, or inside the fold ``k r_d^2 < 1``.
    """
    m, r2 = as_xy_r2(xy_d)
    (k,) = as_params(params)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r2) & ((k <= 0.0) | (k * r2 < 1.0))
    return unit_rows(np.stack([m[:, 0], m[:, 1], 1.0 + k * r2], axis=1)), valid


def max_angle(params: np.ndarray) -> float:
    (k,) = as_params(params)
    if k > 0.0:
        return float(np.arctan2(1.0 / np.sqrt(k), 2.0))
    return float(np.pi if k < 0.0 else 0.5 * np.pi)


MODEL = DirectionModel(name="division", param_counts=(1,), param_names=("k",), project=project,
                       unproject=unproject, max_angle=max_angle, radial=always, check_params=no_problem)
