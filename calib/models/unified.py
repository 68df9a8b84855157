"""Mei's unified model (Kalibr ``omni``, OpenCV ``cv::omnidir``), alone or with a distortion on its plane.

A point ``p`` at distance ``d = |p|`` is projected from the centre of a unit sphere shifted by ``xi`` along
the axis (C. Mei and P. Rives, ICRA 2007):

    q = (x, y) / (z + xi d)

valid where ``z > -w d`` with ``w = xi`` for ``xi <= 1`` and ``w = 1 / xi`` otherwise (Kalibr's
``OmniProjection``), so the largest angle is ``arccos(-w)``: past 90 degrees for any ``xi > 0``. The
closed-form inverse lifts ``q`` back onto the sphere,

    lambda = (xi + sqrt(1 + (1 - xi^2) |q|^2)) / (1 + |q|^2),    direction = (lambda q, lambda - xi),

valid everywhere for ``xi <= 1`` and for ``|q|^2 < 1 / (xi^2 - 1)`` otherwise (beyond, the map folds).
``xi`` must be >= 0 (Kalibr's rule).

Registered:

- ``"mei"``: ``xi`` alone, or ``xi k1 k2 p1 p2`` with Kalibr's ``radtan`` (the same arithmetic as OpenCV's
  radial-tangential model, ``calib.models.opencv``) on the plane of ``q``, as ``cv::omnidir`` computes it.
- ``"mei_equidistant"``: ``xi k1 k2 k3 k4`` with Kalibr's ``equidistant`` distortion on that plane
  (``theta = atan(|q|)``, ``theta_d = theta (1 + k1 theta^2 + ...)``: ``calib.models.fisheye``'s map of the
  plane z = 1), Kalibr's ``EquidistantOmniProjection``.

With a distortion, the inverse is the shared Newton inverse on the plane, then the lift; the valid region
is also bounded by the distortion's fold radius on the plane (its radial part; ``opencv.max_radius`` looks
for it out to a plane radius of 20, which is 174 degrees off axis at xi = 1).
"""

from __future__ import annotations

import numpy as np

from . import fisheye, opencv
from .base import DirectionModel
from .direction import always, as_params, as_points, as_xy_r2, compose, divided, unit_rows


def _w(xi: float) -> float:
    return xi if xi <= 1.0 else 1.0 / xi


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> ``(x, y) / (z + xi d)``, with the Jacobian and validity ``z > -w d``.

    Arguments and results as ``DirectionModel.project``; ``params``: ``xi``.
    """
    p = as_points(points_cam)
    (xi,) = as_params(params)
    d = np.sqrt(np.einsum("ij,ij->i", p, p))
    valid = (p[:, 2] > -_w(xi) * d) & (d > 0.0)
    den = np.where(valid, p[:, 2] + xi * d, 1.0)
    d_safe = np.where(d > 0.0, d, 1.0)
    grad = xi * p / d_safe[:, None]
    grad[:, 2] += 1.0
    xy_d, jac = divided(p, den, grad)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Plane point -> unit direction (the lift onto the shifted sphere).

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused). ``params``: ``xi``.
    Valid: ``xi <= 1``, or ``|q|^2 < 1 / (xi^2 - 1)``.
    """
    q, rho2 = as_xy_r2(xy_d)
    (xi,) = as_params(params)
    with np.errstate(invalid="ignore", divide="ignore"):
        valid = np.isfinite(rho2) & ((xi <= 1.0) | (rho2 * (xi * xi - 1.0) < 1.0))
        lam = (xi + np.sqrt(np.where(valid, 1.0 + (1.0 - xi * xi) * rho2, 1.0))) / (1.0 + rho2)
    dirs = np.stack([lam * q[:, 0], lam * q[:, 1], lam - xi], axis=1)
    return unit_rows(dirs), valid


def max_angle(params: np.ndarray) -> float:
    """``arccos(-w)``: the edge of the valid cone."""
    (xi,) = as_params(params)
    return float(np.arccos(-_w(xi)))


def check_params(params: np.ndarray) -> str | None:
    (xi,) = as_params(params)[:1]
    return None if xi >= 0.0 else f"Mei's unified model needs xi >= 0, got xi = {xi:g}"


PROJECTION = DirectionModel(name="mei", param_counts=(1,), param_names=("xi",), project=project,
                            unproject=unproject, max_angle=max_angle, radial=always, check_params=check_params)

MODEL = compose("mei", PROJECTION, opencv.MODEL, 1, (1, 5), ("xi", "k1", "k2", "p1", "p2"))
EQUIDISTANT_MODEL = compose("mei_equidistant", PROJECTION, fisheye.MODEL, 1, (5,), ("xi", "k1", "k2", "k3", "k4"))
