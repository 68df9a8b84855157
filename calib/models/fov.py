"""The FOV model of Devernay and Faugeras ("Straight lines have to be straight", MVA 2001; Basalt ``fov``,
Kalibr ``pinhole-fov``, COLMAP ``FOV``).

Parameter ``omega``, the field of view of the ideal lens. With ``r = hypot(x, y)`` and
``t = 2 tan(omega / 2)`` the distorted radius is

    r_d = atan2(t r, z) / omega,        xy_d = (x, y) / r * r_d,

which is the paper's ``atan(t r_u) / omega`` of the undistorted radius ``r_u = r / z`` for rays in front,
continued past 90 degrees as Basalt's ``FovCamera`` continues it (``atan2``). ``r_d`` increases with the
angle up to 180 degrees for any ``0 < |omega| < pi``, so every direction but straight backwards is valid.
The inverse is closed form: ``a = r_d omega``, direction ``(xy_d sin(a) / (r_d t), cos a)``, valid for
``|a| < pi``. The map is even in omega (COLMAP can return a negative one). ``omega = 0`` is the pinhole
(valid for z > 0); evaluated as written, neither direction loses precision for small omega or small radii,
so no series is needed. (COLMAP switches to a series for ``omega^2 < 1e-4``; its distortion-side series,
``1 + omega^2 r^2 / 3 - omega^2 / 12``, is the one of the inverse, whose terms have the opposite signs.)
Domain: ``|omega| < pi``.
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import always, as_params, as_points, radially_scaled, unit_rows


def _t_and_ratio(omega: float) -> tuple[float, float]:
    """``t = 2 tan(omega / 2)`` and ``t / omega`` (1 at omega = 0)."""
    t = 2.0 * np.tan(0.5 * omega)
    return t, (t / omega if omega != 0.0 else 1.0)


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> normalised coordinates, with the Jacobian; valid unless straight backwards (or z <= 0 at
    omega = 0).

    Arguments and results as ``DirectionModel.project``; ``params``: ``omega``.
    """
    p = as_points(points_cam)
    (omega,) = as_params(params)
    t, ratio = _t_and_ratio(omega)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    r = np.hypot(x, y)
    on_axis = r == 0.0
    r_safe = np.where(on_axis, 1.0, r)
    z_front = np.where(z > 0.0, z, 1.0)
    if omega == 0.0:
        valid = z > 0.0
        h_over_r = 1.0 / z_front
    else:
        valid = (r > 0.0) | (z > 0.0)
        h_over_r = np.where(on_axis, ratio / z_front, np.arctan2(t * r, z) / (omega * r_safe))
    den = z * z + t * t * r * r
    den = np.where(den > 0.0, den, 1.0)
    xy_d, jac = radially_scaled(p, h_over_r, ratio * z / den, -ratio * r / den)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates -> unit direction, closed form; valid for ``|r_d omega| < pi``.

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused). ``params``: ``omega``.
    """
    m = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    (omega,) = as_params(params)
    _, ratio = _t_and_ratio(omega)
    a = np.hypot(m[:, 0], m[:, 1]) * abs(omega)
    with np.errstate(invalid="ignore"):
        valid = a < np.pi
    pos = a > 0.0
    sinc = np.where(pos, np.sin(a) / np.where(pos, a, 1.0), 1.0)
    scale = sinc / ratio
    return unit_rows(np.stack([m[:, 0] * scale, m[:, 1] * scale, np.cos(a)], axis=1)), valid


def max_angle(params: np.ndarray) -> float:
    (omega,) = as_params(params)
    return float(np.pi if omega != 0.0 else 0.5 * np.pi)


def check_params(params: np.ndarray) -> str | None:
    (omega,) = as_params(params)
    return None if abs(omega) < np.pi else f"FOV needs |omega| < pi, got omega = {omega:g}"


MODEL = DirectionModel(name="fov", param_counts=(1,), param_names=("omega",), project=project,
                       unproject=unproject, max_angle=max_angle, radial=always, check_params=check_params)
