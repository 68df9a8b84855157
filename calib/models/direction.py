"""Pieces shared by the direction models (``base.DirectionModel``).

- ``compose``: a closed-form projection followed by a distortion on that projection's plane (a
  ``DistortionModel`` unit): Mei's unified model with Kalibr's radtan or equidistant distortion,
  Kannala-Brandt as the equidistant projection with its theta polynomial, COLMAP's thin-prism fisheye models.
  Its inverse is the shared Newton inverse of the distortion (``calib.models.inverse``), then the
  projection's closed form.
- ``planar``: a ``DistortionModel`` of the plane z = 1 as a direction model, through ``PERSPECTIVE``.
- The Jacobians of the two forms most models take: ``xy_d = (x, y) / den(p)`` (``divided``) and
  ``xy_d = (x, y) g(r, z)`` with ``r = hypot(x, y)`` (``radially_scaled``).
"""

from __future__ import annotations

import numpy as np

from .. import rays
from . import inverse
from .base import DirectionModel, DistortionModel


def as_points(points: np.ndarray) -> np.ndarray:
    """``points`` as an (N, 3) contiguous float64 array (a view when it already is one)."""
    return np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)


def as_xy_r2(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``xy`` as an (N, 2) contiguous float64 array, and its squared radii ``x^2 + y^2`` (N,)."""
    m = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    return m, m[:, 0] * m[:, 0] + m[:, 1] * m[:, 1]


def as_params(params: np.ndarray) -> np.ndarray:
    """(P,) float64 parameters."""
    return np.asarray(params, dtype=np.float64).ravel()


def no_problem(params: np.ndarray) -> None:
    """``check_params`` of a model whose every parameter value is in its domain."""
    return None


def always(params: np.ndarray) -> bool:
    return True


def never(params: np.ndarray) -> bool:
    return False


def angle_from_axis(dirs: np.ndarray) -> np.ndarray:
    """(N,) angle in radians between each (N, 3) direction and +z, accurate near 0 and near pi."""
    return np.arctan2(np.hypot(dirs[:, 0], dirs[:, 1]), dirs[:, 2])


def unit_rows(v: np.ndarray) -> np.ndarray:
    """(N, 3) rows of ``v`` scaled to unit length (a zero row stays zero)."""
    n = np.sqrt(np.einsum("ij,ij->i", v, v))
    return v / np.where(n > 0.0, n, 1.0)[:, None]


def divided(points: np.ndarray, den: np.ndarray, grad_den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``xy_d = (x, y) / den`` and its Jacobian.

    Parameters
    ----------
    points : (N, 3) float64
    den : (N,) float64
        The denominator at each point (nonzero where the result is used).
    grad_den : (N, 3) float64
        ``d den / d points``.

    Returns
    -------
    xy_d : (N, 2) float64
    jac : (N, 2, 3) float64
        ``d xy_d / d points = ([I_2 | 0] - xy_d grad_den^T) / den``.
    """
    inv = 1.0 / den
    xy_d = points[:, :2] * inv[:, None]
    jac = -(xy_d[:, :, None] * grad_den[:, None, :]) * inv[:, None, None]
    jac[:, 0, 0] += inv
    jac[:, 1, 1] += inv
    return xy_d, jac


def radially_scaled(points: np.ndarray, g: np.ndarray, dh_dr: np.ndarray,
                    dh_dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``xy_d = (x, y) g`` for a radial model, and its Jacobian.

    Parameters
    ----------
    points : (N, 3) float64
    g : (N,) float64
        ``h / r``, where ``h(r, z)`` is the distorted radius and ``r = hypot(x, y)`` (its limit at r = 0).
    dh_dr, dh_dz : (N,) float64
        Partial derivatives of ``h``.

    Returns
    -------
    xy_d : (N, 2) float64
    jac : (N, 2, 3) float64
        With ``u = (x, y) / r``: ``d xy_d / d(x, y) = g I + (dh_dr - g) u u^T`` and ``d xy_d / dz = u dh_dz``.
        Both terms stay bounded as r -> 0, where ``dh_dr - g`` and ``dh_dz`` vanish.
    """
    x, y = points[:, 0], points[:, 1]
    r = np.hypot(x, y)
    pos = r > 0.0
    r_safe = np.where(pos, r, 1.0)
    ux = np.where(pos, x / r_safe, 0.0)
    uy = np.where(pos, y / r_safe, 0.0)
    c = dh_dr - g
    xy_d = np.stack([x * g, y * g], axis=1)
    jac = np.empty((len(points), 2, 3))
    jac[:, 0, 0] = g + c * ux * ux
    jac[:, 0, 1] = c * ux * uy
    jac[:, 1, 0] = jac[:, 0, 1]
    jac[:, 1, 1] = g + c * uy * uy
    jac[:, 0, 2] = ux * dh_dz
    jac[:, 1, 2] = uy * dh_dz
    return xy_d, jac


# ------------------------------------------------------------------------------------------ composition
def compose(name: str, projection: DirectionModel, distortion: DistortionModel, n_projection: int,
            param_counts: tuple[int, ...], param_names: tuple[str, ...]) -> DirectionModel:
    """A closed-form ``projection`` followed by ``distortion`` acting on the projection's plane.

    Parameters
    ----------
    name : str
        Registry name of the composite.
    projection : DirectionModel
        Radially symmetric, with a closed-form ``unproject``; takes the first ``n_projection`` parameters.
    distortion : DistortionModel
        Acts on the projection's normalised coordinates; takes the remaining parameters. With none of them
        (a parameter count of ``n_projection``), the composite is the projection alone.
    n_projection : int
    param_counts, param_names : tuple
        Of the composite.

    Returns
    -------
    DirectionModel
        ``project``: the projection's rule, and the plane radius inside ``distortion.max_radius``.
        ``unproject``: ``calib.models.inverse.undistort`` on the plane (convergence reported), then the
        projection's closed form. ``max_angle``: the smaller of the projection's and the angle at the
        distortion's fold radius.
    """

    def split(params):
        p = as_params(params)
        return p[:n_projection], p[n_projection:]

    def project(points_cam, params):
        pp, dp = split(params)
        q, jac_q, valid = projection.project(points_cam, pp)
        if dp.size == 0:
            return q, jac_q, valid
        q = np.where(np.isfinite(q), q, 0.0)
        with np.errstate(invalid="ignore"):
            valid = valid & (np.hypot(q[:, 0], q[:, 1]) < distortion.max_radius(dp))
        xy_d, jac_d = distortion.distort(q, dp)
        return xy_d, np.einsum("nab,nbc->nac", jac_d, jac_q), valid

    def unproject(xy_d, params, tol):
        pp, dp = split(params)
        if dp.size == 0:
            return projection.unproject(xy_d, pp, tol)
        xy_d = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
        todo = np.isfinite(xy_d[:, 0]) & np.isfinite(xy_d[:, 1])
        r_fold = distortion.max_radius(dp)
        if distortion.radial is not None and distortion.radial(dp) and np.isfinite(r_fold):
            # A radial map is increasing up to its fold: beyond the fold's image nothing has a preimage, and
            # the Newton inverse would only spend its every start failing there.
            edge = np.hypot(*distortion.distort(np.array([[r_fold, 0.0]]), dp)[0][0])
            with np.errstate(invalid="ignore"):
                todo &= np.hypot(xy_d[:, 0], xy_d[:, 1]) < edge
        q = np.zeros_like(xy_d)
        converged = np.zeros(len(xy_d), dtype=bool)
        q[todo], converged[todo] = inverse.undistort(distortion, xy_d[todo], dp, tol)
        dirs, valid = projection.unproject(np.where(converged[:, None], q, 0.0), pp, tol)
        return dirs, valid & converged

    def max_angle(params):
        pp, dp = split(params)
        limit = projection.max_angle(pp)
        if dp.size:
            r_fold = distortion.max_radius(dp)
            if np.isfinite(r_fold):
                d, ok = projection.unproject(np.array([[r_fold, 0.0]]), pp, 0.0)
                if ok[0]:
                    limit = min(limit, float(angle_from_axis(d)[0]))
        return limit

    def radial(params):
        pp, dp = split(params)
        return projection.radial(pp) and (dp.size == 0 or (distortion.radial is not None and distortion.radial(dp)))

    def check_params(params):
        return projection.check_params(split(params)[0])

    return DirectionModel(name=name, param_counts=param_counts, param_names=param_names, project=project,
                          unproject=unproject, max_angle=max_angle, radial=radial, check_params=check_params)


# ------------------------------------------------------------------------------------------ perspective
def _perspective_project(points_cam, params):
    p = as_points(points_cam)
    valid = p[:, 2] > 0
    z = np.where(valid, p[:, 2], 1.0)
    xy = p[:, :2] / z[:, None]
    inv_z = 1.0 / z
    jac = np.zeros((len(p), 2, 3))
    jac[:, 0, 0] = inv_z
    jac[:, 1, 1] = inv_z
    jac[:, 0, 2] = -xy[:, 0] * inv_z
    jac[:, 1, 2] = -xy[:, 1] * inv_z
    return xy, jac, valid


def _perspective_unproject(xy, params, tol):
    xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    dirs, _ = rays.rays_from_normalized(xy, np.eye(3))
    return dirs, np.isfinite(xy[:, 0]) & np.isfinite(xy[:, 1])


#: The pinhole projection ``(x / z, y / z)``, valid for z > 0: the plane the ``DistortionModel`` units act on.
PERSPECTIVE = DirectionModel(name="perspective", param_counts=(0,), param_names=(), project=_perspective_project,
                             unproject=_perspective_unproject, max_angle=lambda params: 0.5 * np.pi,
                             radial=always, check_params=no_problem)

_PLANAR: dict[str, DirectionModel] = {}


def planar(distortion: DistortionModel) -> DirectionModel:
    """A ``DistortionModel`` of the plane z = 1 as a direction model: ``PERSPECTIVE``, then ``distortion``.

    Only rays with z > 0 are valid; ``calib.Camera`` keeps the plane's own arithmetic for these models, and
    the tests use this form to hold every registered model to one template.
    """
    if distortion.name not in _PLANAR:
        counts = tuple(sorted(set(distortion.param_counts)))
        _PLANAR[distortion.name] = compose(distortion.name, PERSPECTIVE, distortion, 0, counts,
                                           distortion.param_names)
    return _PLANAR[distortion.name]
