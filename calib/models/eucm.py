"""The enhanced unified camera model, EUCM (B. Khomutenko, G. Garcia, P. Martinet, "An Enhanced Unified
Camera Model", IEEE RA-L 2016; Basalt ``eucm``, Kalibr ``eucm``, COLMAP ``EUCM``).

Parameters ``alpha beta``. A point ``p`` is projected through an ellipsoid:

    rho = sqrt(beta (x^2 + y^2) + z^2),    xy_d = (x, y) / (alpha rho + (1 - alpha) z),

valid where ``z > -w rho`` with ``w = alpha / (1 - alpha)`` for ``alpha <= 0.5``, ``(1 - alpha) / alpha``
otherwise (Basalt's and Kalibr's rule), so the largest angle is ``atan2(sqrt(1 - w^2), -w sqrt(beta))``
(90 degrees at alpha = 0, the pinhole; 180 at alpha = 0.5). The closed-form inverse, with
``r^2 = |xy_d|^2``:

    m_z = (1 - alpha^2 beta r^2) / (alpha sqrt(1 - (2 alpha - 1) beta r^2) + 1 - alpha),
    direction = (x_d, y_d, m_z) / |(x_d, y_d, m_z)|,

valid everywhere for ``alpha <= 0.5`` and for ``r^2 < 1 / ((2 alpha - 1) beta)`` otherwise.
Domain: ``0 <= alpha <= 1``, ``beta > 0`` (COLMAP's rule).
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import always, as_params, as_points, as_xy_r2, divided, unit_rows

PARAM_NAMES = ("alpha", "beta")


def _w(alpha: float) -> float:
    return alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> normalised coordinates, with the Jacobian and validity ``z > -w rho``.

    Arguments and results as ``DirectionModel.project``; ``params``: ``alpha beta``.
    """
    p = as_points(points_cam)
    alpha, beta = as_params(params)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    rho = np.sqrt(beta * (x * x + y * y) + z * z)
    valid = (z > -_w(alpha) * rho) & (rho > 0.0)
    rho_safe = np.where(rho > 0.0, rho, 1.0)
    den = np.where(valid, alpha * rho + (1.0 - alpha) * z, 1.0)
    grad = np.stack([beta * x, beta * y, z], axis=1) * (alpha / rho_safe)[:, None]
    grad[:, 2] += 1.0 - alpha
    xy_d, jac = divided(p, den, grad)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates -> unit direction in closed form (the module docstring); arguments and
    results as ``DirectionModel.unproject`` (``tol`` unused), ``params``: ``alpha beta``."""
    m, r2 = as_xy_r2(xy_d)
    alpha, beta = as_params(params)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r2) & ((alpha <= 0.5) | ((2.0 * alpha - 1.0) * beta * r2 < 1.0))
    r2 = np.where(valid, r2, 0.0)
    mz = (1.0 - alpha * alpha * beta * r2) / (alpha * np.sqrt(1.0 - (2.0 * alpha - 1.0) * beta * r2) + 1.0 - alpha)
    return unit_rows(np.stack([m[:, 0], m[:, 1], mz], axis=1)), valid


def max_angle(params: np.ndarray) -> float:
    """The edge of the valid region, ``z = -w rho``."""
    alpha, beta = as_params(params)
    w = _w(alpha)
    return float(np.arctan2(np.sqrt(1.0 - w * w), -w * np.sqrt(beta)))


def check_params(params: np.ndarray) -> str | None:
    alpha, beta = as_params(params)
    if not 0.0 <= alpha <= 1.0 or not beta > 0.0:
        return f"EUCM needs 0 <= alpha <= 1 and beta > 0, got alpha = {alpha:g}, beta = {beta:g}"
    return None


MODEL = DirectionModel(name="eucm", param_counts=(2,), param_names=PARAM_NAMES, project=project,
                       unproject=unproject, max_angle=max_angle, radial=always, check_params=check_params)
