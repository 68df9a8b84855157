"""The equisolid-angle fisheye projection, alone or with COLMAP's thin-prism distortion on its plane
(Agisoft Metashape 2.3's ``equisolid_fisheye`` sensors).

A direction at angle ``theta = atan2(r, z)`` from the optical axis (``r = hypot(x, y)``, ``d = |p|``) maps
to the point of radius ``2 sin(theta / 2)`` of its plane, along ``(x, y) / r``:

    q = (x, y) g,        g = 2 sin(theta / 2) / r = sqrt(2 / (d (d + z))),

(``sin(theta) = r / d`` and ``2 cos^2(theta / 2) = 1 + z / d``); ``d + z`` is evaluated as ``r^2 / (d - z)``
behind the camera, where it would cancel. The radius grows with the angle up to 2 at 180 degrees, so every
direction but straight backwards is valid (the image of a lens of focal length f is a disc of radius
``2 f``). The inverse is algebraic: with ``rho = |q| < 2``, ``cos(theta) = 1 - rho^2 / 2`` and
``sin(theta) / rho = cos(theta / 2) = sqrt(1 - rho^2 / 4)``, so the unit direction is
``(q sqrt((1 - rho / 2)(1 + rho / 2)), 1 - rho^2 / 2)``.

Registered as ``"equisolid"`` with no parameters (the ideal lens, ``r = 2 f sin(theta / 2)``) or with the 8
of COLMAP's THIN_PRISM_FISHEYE distortion (``calib.models.thin_prism_fisheye.THIN_PRISM``: ``k1 k2 p1 p2 k3
k4 sx1 sy1``) acting on ``q``. That distortion, with ``sx1 = sy1 = 0``, is the one Agisoft's Appendix C
applies to the projected point of every fisheye sensor: ``x' = x (1 + K1 r^2 + K2 r^4 + K3 r^6 + K4 r^8) +
P1 (r^2 + 2 x^2) + 2 P2 x y`` with ``r^2 = x^2 + y^2`` of that point, Metashape's P1, P2 being COLMAP's (and
OpenCV's) p2, p1. Its inverse is the shared Newton inverse on the plane, then the lift above.
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import always, as_points, compose, no_problem, radially_scaled
from .thin_prism_fisheye import THIN_PRISM, THIN_PRISM_NAMES

#: The radius of the equisolid plane at 180 degrees (``2 sin(pi / 2)``): the image of straight backwards.
BACKWARD_RADIUS = 2.0


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> ``2 sin(theta / 2) (x, y) / r``, with the Jacobian; valid unless straight backwards (or zero).

    Arguments and results as ``DirectionModel.project``; no parameters. The Jacobian from
    ``h = 2 sin(theta / 2)``: ``dh / dr = cos(theta / 2) z / d^2``, ``dh / dz = -cos(theta / 2) r / d^2``.
    Valid: ``theta < pi`` (r > 0, or z > 0 on the axis).
    """
    p = as_points(points_cam)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    r2 = x * x + y * y
    d2 = r2 + z * z
    d = np.sqrt(d2)
    valid = (r2 > 0.0) | (z > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_plus_z = np.where(z >= 0.0, d + z, r2 / (d - z))
        ok = valid & (d_plus_z > 0.0)
        g = np.sqrt(2.0 / np.where(ok, d * d_plus_z, 1.0))
        half_cos = np.sqrt(0.5 * np.where(ok, d_plus_z / d, 1.0))  # cos(theta / 2)
        d2_safe = np.where(ok, d2, 1.0)
    xy_d, jac = radially_scaled(p, g, half_cos * z / d2_safe, -half_cos * np.sqrt(r2) / d2_safe)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """``rho = |xy_d|`` -> the unit direction ``(xy_d sqrt(1 - rho^2 / 4), 1 - rho^2 / 2)``; valid for rho < 2.

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused).
    """
    q = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    rho2 = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]
    rho = np.sqrt(rho2)
    with np.errstate(invalid="ignore"):
        valid = rho < BACKWARD_RADIUS
    half = 0.5 * np.where(valid, rho, 0.0)
    half_cos = np.sqrt((1.0 - half) * (1.0 + half))
    dirs = np.stack([q[:, 0] * half_cos, q[:, 1] * half_cos, 1.0 - 0.5 * rho2], axis=1)
    return dirs, valid


PROJECTION = DirectionModel(name="equisolid", param_counts=(0,), param_names=(), project=project,
                            unproject=unproject, max_angle=lambda params: float(np.pi), radial=always,
                            check_params=no_problem)

#: Registered: the equisolid lens alone (no parameters) or with COLMAP's thin-prism distortion on its plane.
MODEL = compose("equisolid", PROJECTION, THIN_PRISM, 0, (0, 8), THIN_PRISM_NAMES)

