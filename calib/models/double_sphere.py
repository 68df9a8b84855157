"""The double sphere model (V. Usenko, N. Demmel, D. Cremers, "The Double Sphere Camera Model", 3DV 2018;
Basalt ``ds``, Kalibr ``ds``).

Parameters ``xi alpha``. A point ``p`` is projected through two unit spheres, the second shifted by ``xi``:

    d1 = |p|,   k = xi d1 + z,   d2 = sqrt(x^2 + y^2 + k^2),
    xy_d = (x, y) / (alpha d2 + (1 - alpha) k),

The closed-form inverse (the paper's eq. 47-51), with ``r^2 = |xy_d|^2``:

    m_z = (1 - alpha^2 r^2) / (alpha sqrt(1 - (2 alpha - 1) r^2) + 1 - alpha),
    direction = (m_z xi + sqrt(m_z^2 + (1 - xi^2) r^2)) / (m_z^2 + r^2) (x_d, y_d, m_z) - (0, 0, xi),

valid everywhere for ``alpha <= 0.5`` and for ``r^2 < 1 / (2 alpha - 1)`` otherwise (Basalt's rule).
Domain (the paper's): ``-1 <= xi <= 1``, ``0 <= alpha <= 1``.

Valid region
------------
The second step is Mei's unified projection with ``xi2 = alpha / (1 - alpha)`` of the point
``(x, y, k) / d2``; the map is one-to-one exactly where that point lies in its valid cone:

    k > -w1 d2,     w1 = alpha / (1 - alpha) for alpha <= 0.5, (1 - alpha) / alpha otherwise,

which is the cone ``z > u d1``, ``u = -xi (1 - w1^2) - w1 sqrt(1 - xi^2 (1 - w1^2))`` (solving
``(c + xi)^2 (1 - w1^2) = w1^2 (1 - c^2)`` for the cosine c); its image is the inverse's disc above, so the
two directions agree. The paper (eq. 43-45), Basalt and Kalibr state ``z > -w2 d1`` with
``w2 = (w1 + xi) / sqrt(2 w1 xi + xi^2 + 1)`` instead: the same cone for xi = 0 only. For the TUM-VI lenses
(xi = -0.172, alpha = 0.593) it stops at 125.2 degrees where the map folds at 126.1; with xi = -0.5,
alpha = 0.9 it reaches 68.6 degrees, past the fold at 66.6, where points land on pixels that belong to
other rays. This module uses the exact cone (``tests/test_models.py`` pins both facts).
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import always, as_params, as_points, as_xy_r2, divided, unit_rows

PARAM_NAMES = ("xi", "alpha")


def _w1(alpha: float) -> float:
    return alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha


def limit_cosine(xi: float, alpha: float) -> float:
    """Cosine of the largest angle: ``-xi (1 - w1^2) - w1 sqrt(1 - xi^2 (1 - w1^2))``."""
    w1 = _w1(alpha)
    return float(-xi * (1.0 - w1 * w1) - w1 * np.sqrt(1.0 - xi * xi * (1.0 - w1 * w1)))


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> normalised coordinates, with the Jacobian and validity ``k > -w1 d2`` (the exact cone).

    Arguments and results as ``DirectionModel.project``; ``params``: ``xi alpha``.
    """
    p = as_points(points_cam)
    xi, alpha = as_params(params)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    d1 = np.sqrt(np.einsum("ij,ij->i", p, p))
    d1_safe = np.where(d1 > 0.0, d1, 1.0)
    k = xi * d1 + z
    d2 = np.sqrt(x * x + y * y + k * k)
    valid = (k > -_w1(alpha) * d2) & (d2 > 0.0)
    d2_safe = np.where(d2 > 0.0, d2, 1.0)
    den = np.where(valid, alpha * d2 + (1.0 - alpha) * k, 1.0)
    grad_k = xi * p / d1_safe[:, None]
    grad_k[:, 2] += 1.0
    grad_d2 = (k[:, None] * grad_k) / d2_safe[:, None]
    grad_d2[:, 0] += x / d2_safe
    grad_d2[:, 1] += y / d2_safe
    xy_d, jac = divided(p, den, alpha * grad_d2 + (1.0 - alpha) * grad_k)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates -> unit direction in closed form (the module docstring); arguments and
    results as ``DirectionModel.unproject`` (``tol`` unused), ``params``: ``xi alpha``."""
    m, r2 = as_xy_r2(xy_d)
    xi, alpha = as_params(params)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r2) & ((alpha <= 0.5) | ((2.0 * alpha - 1.0) * r2 < 1.0))
    r2 = np.where(valid, r2, 0.0)
    mz = (1.0 - alpha * alpha * r2) / (alpha * np.sqrt(1.0 - (2.0 * alpha - 1.0) * r2) + 1.0 - alpha)
    scale = (mz * xi + np.sqrt(mz * mz + (1.0 - xi * xi) * r2)) / (mz * mz + r2)
    dirs = np.stack([scale * m[:, 0], scale * m[:, 1], scale * mz - xi], axis=1)
    return unit_rows(dirs), valid


def max_angle(params: np.ndarray) -> float:
    """``arccos(u)``: the edge of the valid cone (see the module docstring)."""
    xi, alpha = as_params(params)
    return float(np.arccos(np.clip(limit_cosine(xi, alpha), -1.0, 1.0)))


def check_params(params: np.ndarray) -> str | None:
    xi, alpha = as_params(params)
    if not -1.0 <= xi <= 1.0 or not 0.0 <= alpha <= 1.0:
        return f"double sphere needs -1 <= xi <= 1 and 0 <= alpha <= 1, got xi = {xi:g}, alpha = {alpha:g}"
    return None


MODEL = DirectionModel(name="double_sphere", param_counts=(2,), param_names=PARAM_NAMES, project=project,
                       unproject=unproject, max_angle=max_angle, radial=always, check_params=check_params)
