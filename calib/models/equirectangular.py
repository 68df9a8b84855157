"""The spherical (equirectangular) camera: pixels along longitude and latitude, over the whole sphere or a
window of it (COLMAP ``EQUIRECTANGULAR``).

Normalised coordinates are angles in radians, in the OpenCV camera frame (x right, y down, z forward):

    longitude  lon = atan2(x, z)               0 straight ahead (+z), +pi/2 at +x (right), +-pi behind;
    latitude   lat = atan2(-y, hypot(x, z))    +pi/2 up (-y), -pi/2 down (+y);
    xy_d = (lon, -lat),

so that image x grows with longitude (to the right) and image y grows downwards, as the camera's own axes
do. This is COLMAP's EQUIRECTANGULAR convention (its azimuth ``theta = atan2(u, w)`` and elevation
``phi = atan2(-v, hypot(u, w))``). K maps the angles to pixels: the full 360 x 180 degree panorama of
``W x H`` pixels has ``fx = W / (2 pi)``, ``cx = W / 2 - 0.5``, ``fy = H / pi``, ``cy = H / 2 - 0.5``
(COLMAP's pixel ``x = (theta / (2 pi) + 0.5) W`` in its corner convention, moved to OpenCV's centres);
a cropped window is the same model with the K of its longitude and latitude ranges (``window_K``).

Every nonzero direction is valid, back ones included; the inverse is valid for ``|lon| <= pi`` and
``|lat| <= pi/2``. Two places need care downstream: the seam at ``lon = +-pi`` (the back half-plane
x = 0, z < 0), where the image wraps around from its right edge to its left one, and the poles
(x = z = 0), where the longitude is undefined (``atan2(0, 0) = 0`` here) and the Jacobian is infinite.
A window across the seam is not representable as such: turn the camera about y (its pose) instead.
"""

from __future__ import annotations

import numpy as np

from .base import DirectionModel
from .direction import as_points, never, no_problem, unit_rows

HALF_PI = 0.5 * np.pi


def project(points_cam: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points -> ``(lon, -lat)``, with the Jacobian (infinite at the poles); valid for every nonzero point.

    Arguments and results as ``DirectionModel.project``; no parameters.
    """
    p = as_points(points_cam)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    h2 = x * x + z * z
    h = np.sqrt(h2)
    valid = (h > 0.0) | (y != 0.0)
    xy_d = np.stack([np.arctan2(x, z), np.arctan2(y, h)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = h2 + y * y
        jac = np.zeros((len(p), 2, 3))
        jac[:, 0, 0] = z / h2
        jac[:, 0, 2] = -x / h2
        jac[:, 1, 0] = -y * x / (h * d2)
        jac[:, 1, 1] = h / d2
        jac[:, 1, 2] = -y * z / (h * d2)
    return xy_d, jac, valid


def unproject(xy_d: np.ndarray, params: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lon, -lat)`` -> ``(cos lat sin lon, -sin lat, cos lat cos lon)``.

    Arguments and results as ``DirectionModel.unproject``; closed form (``tol`` unused). Valid: ``|lon| <= pi``
    and ``|lat| <= pi/2``.
    """
    m = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    lon, lat_down = m[:, 0], m[:, 1]
    with np.errstate(invalid="ignore"):
        valid = (np.abs(lon) <= np.pi) & (np.abs(lat_down) <= HALF_PI)
    cos_lat = np.cos(lat_down)
    dirs = np.stack([cos_lat * np.sin(lon), np.sin(lat_down), cos_lat * np.cos(lon)], axis=1)
    return unit_rows(dirs), valid


def max_angle_in(params: np.ndarray, corners_xy_d: np.ndarray) -> float | None:
    """The largest angle from +z over a longitude/latitude rectangle (None when the corners do not form an
    axis-aligned rectangle, i.e. a skewed K).

    ``cos(angle) = cos(lat) cos(lon)``; over ``[lon0, lon1] x [lat0, lat1]`` (clipped to the sphere) its
    minimum takes the largest ``|lon|``, and the largest ``|lat|`` when that cosine is >= 0, else the
    smallest ``|lat|``.

    Parameters
    ----------
    params : (0,) float64
    corners_xy_d : (4, 2) float64
        The normalised coordinates of the image's corners.

    Returns
    -------
    float or None
    """
    c = np.asarray(corners_xy_d, dtype=np.float64)
    xs, ys = np.unique(c[:, 0]), np.unique(c[:, 1])
    if xs.size > 2 or ys.size > 2:
        return None
    lon0, lon1 = max(xs[0], -np.pi), min(xs[-1], np.pi)
    lat0, lat1 = max(ys[0], -HALF_PI), min(ys[-1], HALF_PI)
    if lon0 > lon1 or lat0 > lat1:
        return 0.0
    cos_lon = np.cos(max(abs(lon0), abs(lon1)))
    if cos_lon >= 0.0:
        cos_lat = np.cos(max(abs(lat0), abs(lat1)))
    else:
        cos_lat = 1.0 if lat0 <= 0.0 <= lat1 else np.cos(min(abs(lat0), abs(lat1)))
    return float(np.arccos(np.clip(cos_lon * cos_lat, -1.0, 1.0)))


MODEL = DirectionModel(name="equirectangular", param_counts=(0,), param_names=(), project=project,
                       unproject=unproject, max_angle=lambda params: float(np.pi), radial=never,
                       check_params=no_problem, max_angle_in=max_angle_in)


def window_K(width: int, height: int, lon_range=(-np.pi, np.pi), lat_range=(-HALF_PI, HALF_PI)) -> np.ndarray:
    """The camera matrix of a ``width x height`` equirectangular image covering the given window.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    lon_range : (2,) float
        ``(lon_min, lon_max)`` in radians at the image's left and right edges, within ``[-pi, pi]``.
    lat_range : (2,) float
        ``(lat_min, lat_max)`` in radians (latitude up positive) at the image's bottom and top edges,
        within ``[-pi/2, pi/2]``.

    Returns
    -------
    (3, 3) float64
        ``fx = W / (lon_max - lon_min)``, ``cx = (W - 1) / 2 - fx (lon_min + lon_max) / 2`` and likewise for y,
        so the outer edges of the edge pixels lie on the window's edges (the full sphere gives COLMAP's
        ``W / (2 pi)``, ``W / 2 - 0.5``, ``H / pi``, ``H / 2 - 0.5`` exactly).

    Examples
    --------
    >>> window_K(3600, 1800).round(6).tolist()
    [[572.957795, 0.0, 1799.5], [0.0, 572.957795, 899.5], [0.0, 0.0, 1.0]]
    """
    lon0, lon1 = (float(v) for v in lon_range)
    lat0, lat1 = (float(v) for v in lat_range)
    if not (-np.pi <= lon0 < lon1 <= np.pi and -HALF_PI <= lat0 < lat1 <= HALF_PI):
        raise ValueError(f"equirectangular window must satisfy -pi <= lon_min < lon_max <= pi and "
                         f"-pi/2 <= lat_min < lat_max <= pi/2, got lon {lon_range}, lat {lat_range}")
    fx = width / (lon1 - lon0)
    fy = height / (lat1 - lat0)
    cx = 0.5 * (width - 1) - fx * 0.5 * (lon0 + lon1)
    cy = 0.5 * (height - 1) + fy * 0.5 * (lat0 + lat1)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def window_of(K: np.ndarray, width: int, height: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """The ``(lon_min, lon_max), (lat_min, lat_max)`` an equirectangular camera's image covers (the inverse
    of ``window_K``; radians, latitude up positive)."""
    fx, cx, fy, cy = K[0, 0], K[0, 2], K[1, 1], K[1, 2]
    lon = ((-0.5 - cx) / fx, (width - 0.5 - cx) / fx)
    lat = (-(height - 0.5 - cy) / fy, -(-0.5 - cy) / fy)
    return lon, lat
