"""Meshroom / AliceVision SfM data as JSON (``cameras.sfm``, ``sfm.json``), file versions up to 1.2.11.

One camera per view whose ``poseId`` has a pose (views without one were not reconstructed and are skipped
with a warning), named after the view's ``path``. AliceVision writes its JSON through boost's property
tree, so every number may be a string; both are read.

Conventions at this border (alicevision/AliceVision at ca8300f, ``sfmDataIO/jsonIO.cpp`` ``loadIntrinsic``,
``loadPose3``; ``camera/IntrinsicScaleOffset``; ``geometry/Pose3.hpp``):

- Poses: ``rotation`` is the world-to-camera rotation written coefficient by coefficient in Eigen's
  column-major order (so its 9 numbers are the camera-to-world rotation's rows) and ``center`` is the
  camera centre. Camera axes are OpenCV's.
- Pixels: AliceVision samples pixel (x, y) at integer coordinates (``cameraUndistortImage.hpp``), OpenCV's
  convention. From file version 1.2.1 ``principalPoint`` is an offset from ``(w / 2, h / 2)``
  (``getPrincipalPoint``), before it the principal point itself: ``cx = w / 2 + principalPoint[0]``.
- Focal length: before 1.2.0 a scalar ``pxFocalLength``; 1.2.0-1.2.1 ``pxFocalLength`` [fx, fy]; from 1.2.2
  ``focalLength`` in mm on a ``sensorWidth`` (default 36 mm) wide sensor spanning the width, with
  ``pixelRatio``: fy = fx / pixelRatio before 1.2.5, fy = fx * pixelRatio before 1.2.11, and from 1.2.11
  fx = f / pixelRatio, fy = f (``setFocalLength``).
- Models (``DISTORTIONS``): pinhole with no distortion -> ``"pinhole"``; ``radialk1``, ``radialk3``
  (radial terms as OpenCV's) and ``brown`` (k1 k2 k3 t1 t2; ``t1`` multiplies ``2 x y`` in x, so t1, t2 are
  OpenCV's p1, p2) -> ``"opencv"``; ``fisheye`` (``fisheye4`` before 1.2.8; k1..k4 on theta) ->
  ``"fisheye"``; ``fisheye1`` (``DistortionFisheye1``: ``atan(2 r tan(k1 / 2)) / k1`` of the pinhole radius
  r, Devernay and Faugeras' FOV model) -> ``"fov"`` with omega = k1 for k1 > 0, and ``"pinhole"`` for
  k1 <= 0, where AliceVision's own guard (``k1 * r < 1e-8``) leaves every point undistorted.
- The ``equidistant`` camera (``Equidistant::project``, ``cam2ima``): the angle theta off the axis scaled to
  ``rho = theta / (fov / 2)`` with ``fov = min(sensorWidth, sensorHeight) / fmm`` and ``fmm = fx sensorWidth
  / max(w, h)``, distorted, then ``fisheyeCircleRadius * p`` plus the principal point (``fx`` only: the
  pixels are square). So with ``a = 2 fmm / min(sensorWidth, sensorHeight)``: no distortion ->
  ``"equidistant"`` with focal ``R a``; ``radialk3pt`` (``equidistant_r3`` before 1.2.8:
  ``p (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k1 + k2 + k3)``, r = rho) -> OpenCV's fisheye with focal
  ``R a / (1 + k1 + k2 + k3)`` and ``k1 a^2, k2 a^4, k3 a^6, 0``, the same polynomial in theta. The circle
  centre and radius limit which pixels AliceVision uses (a mask), not where rays go; ``sensorHeight`` is 24
  mm and the radius 1 px when absent, as AliceVision reads them.
- The others (``UNMAPPED``) are refused with the reason: the 3DEqualizer models and ``radialk3`` as an
  undistortion type are written in the undistortion direction (distorted -> undistorted, with
  AliceVision's diagonal normalisation, pixel aspect and squeeze), which no registered model is.
- Views in a rig (``rigId``) would need the rig's sub-poses composed with the pose; they are refused with a
  one-line error.
"""

from __future__ import annotations

import numpy as np

from .. import conventions
from ..camera import Camera
from ._common import (Probe, camera_in, fail, float_array, image_size, load_mapping, one_line, radial_tangential,
                      require, rotation, warn)

NAME = "meshroom"
DESCRIPTION = "Meshroom / AliceVision cameras.sfm"

#: The newest file version whose layout is read here (ALICEVISION_SFMDATAIO_VERSION at ca8300f).
NEWEST_VERSION = (1, 2, 11)

#: Intrinsic ``type`` strings of files before 1.2.8 -> (camera type, distortion type, undistortion type).
LEGACY_TYPES = {
    "pinhole": ("pinhole", "none", "none"),
    "radial1": ("pinhole", "radialk1", "none"),
    "radial3": ("pinhole", "radialk3", "none"),
    "brown": ("pinhole", "brown", "none"),
    "fisheye4": ("pinhole", "fisheye", "none"),
    "fisheye1": ("pinhole", "fisheye1", "none"),
    "3deanamorphic4": ("pinhole", "none", "3deanamorphic4"),
    "equidistant": ("equidistant", "none", "none"),
    "equidistant_r3": ("equidistant", "radialk3pt", "none"),
}


def _radialk1(k):
    return radial_tangential(k[0], 0.0, 0.0, 0.0)


def _radialk3(k):
    return radial_tangential(k[0], k[1], 0.0, 0.0, k[2])


def _brown(k):
    return radial_tangential(k[0], k[1], k[3], k[4], k[2])


def _fisheye1(k):
    return ([k[0]], "fov") if k[0] > 0.0 else ([], "pinhole")


#: Pinhole distortion type -> (number of parameters, params -> (coefficients, registry model)).
DISTORTIONS = {
    "none": (0, lambda k: ([], "pinhole")),
    "radialk1": (1, _radialk1),
    "radialk3": (3, _radialk3),
    "brown": (5, _brown),
    "fisheye": (4, lambda k: (list(k), "fisheye")),
    "fisheye1": (1, _fisheye1),
}

#: Equidistant-camera distortion type -> number of parameters (mapped in ``_equidistant``).
EQUIDISTANT_DISTORTIONS = {"none": 0, "radialk3pt": 3}

#: What AliceVision reads when an equidistant intrinsic lacks these keys (``jsonIO.cpp``, ``loadIntrinsic``).
DEFAULT_SENSOR_HEIGHT_MM = 24.0
DEFAULT_CIRCLE_RADIUS_PX = 1.0

#: AliceVision models refused here, with the reason (camera, distortion or undistortion type).
_UNDISTORTION_DIRECTION = "written in the undistortion direction (distorted -> undistorted), which no registered model is"
UNMAPPED = {
    "3deanamorphic4": f"3DEqualizer anamorphic undistortion, {_UNDISTORTION_DIRECTION}",
    "3declassicld": f"3DEqualizer classic undistortion, {_UNDISTORTION_DIRECTION}",
    "3deradial4": f"3DEqualizer radial undistortion, {_UNDISTORTION_DIRECTION}",
    "radialk3": f"radial undistortion, {_UNDISTORTION_DIRECTION}",
}


def sniff(probe: Probe) -> bool:
    doc = probe.json_doc
    return isinstance(doc, dict) and "views" in doc and ("intrinsics" in doc or "poses" in doc)


def _number(value, what: str, source: str) -> float:
    """A finite number from a JSON number or the string boost writes for it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise fail(f"{what} must be a number, got {one_line(repr(value))[:60]}", source)
    try:
        number = float(value)
    except ValueError:
        raise fail(f"{what} must be a number, got {one_line(repr(value))[:60]}", source) from None
    if not np.isfinite(number):
        raise fail(f"{what} is NaN or inf", source)
    return number


def _numbers(value, what: str, source: str, size: int) -> np.ndarray:
    if not isinstance(value, list):
        raise fail(f"{what} must be a list of {size} numbers", source)
    return float_array([_number(v, what, source) for v in value], what, source, size)


def _version(doc: dict, source: str) -> tuple[int, int, int]:
    raw = doc.get("version", ["0", "0", "0"])
    if not isinstance(raw, list) or len(raw) != 3:
        raise fail(f"version must be [major, minor, revision], got {one_line(repr(raw))[:60]}", source)
    version = tuple(int(_number(v, "version", source)) for v in raw)
    if version > NEWEST_VERSION:
        raise fail(f"AliceVision SfM file version {'.'.join(map(str, version))} is newer than the newest known "
                   f"({'.'.join(map(str, NEWEST_VERSION))})", source)
    return version


def _focal(entry: dict, version, width: int, where: str, source: str) -> tuple[float, float]:
    def number(key, default=None):
        value = entry.get(key, default)
        if value is None:
            raise fail(f"missing key {key!r} in {where}", source)
        return _number(value, f"{key} ({where})", source)

    if version < (1, 2, 0):
        f = number("pxFocalLength")
        return f, f
    if version < (1, 2, 2):
        fx, fy = _numbers(require(entry, "pxFocalLength", source, where), f"pxFocalLength ({where})", source, 2)
        return fx, fy
    f_mm, ratio, sensor_width = number("focalLength"), number("pixelRatio", 1.0), number("sensorWidth", 36.0)
    if ratio <= 0 or sensor_width <= 0:
        raise fail(f"{where}: pixelRatio and sensorWidth must be positive", source)
    pixels_per_mm = width / sensor_width
    if version < (1, 2, 5):
        fx = f_mm * pixels_per_mm
        return fx, fx / ratio
    if version < (1, 2, 11):
        return f_mm * pixels_per_mm, f_mm * ratio * pixels_per_mm
    return f_mm / ratio * pixels_per_mm, f_mm * pixels_per_mm


def _intrinsics(entry: dict, version, source: str):
    where = f"intrinsic {entry.get('intrinsicId')}"
    if version < (1, 2, 8):
        legacy = require(entry, "type", source, where)
        if legacy not in LEGACY_TYPES:
            raise fail(f"{where}: unknown AliceVision intrinsic type {legacy!r} (known: {', '.join(LEGACY_TYPES)})",
                       source)
        kinds = LEGACY_TYPES[legacy]
    else:
        kinds = (require(entry, "type", source, where), entry.get("distortionType", "none"),
                 entry.get("undistortionType", "none"))
    camera_type, distortion, undistortion = kinds
    if undistortion in UNMAPPED:
        raise fail(f"{where}: AliceVision {undistortion!r} is refused: {UNMAPPED[undistortion]}", source)
    known = DISTORTIONS if camera_type == "pinhole" else EQUIDISTANT_DISTORTIONS
    if camera_type not in ("pinhole", "equidistant") or distortion not in known or undistortion != "none":
        raise fail(f"{where}: unknown AliceVision model {'/'.join(kinds)!r}", source)
    width = image_size(_number(require(entry, "width", source, where), "width", source), "width", source)
    height = image_size(_number(require(entry, "height", source, where), "height", source), "height", source)
    fx, fy = _focal(entry, version, width, where, source)
    pp = _numbers(require(entry, "principalPoint", source, where), f"principalPoint ({where})", source, 2)
    if version >= (1, 2, 1):
        pp = conventions.principal_point_from_half_size_offset(pp[0], pp[1], width, height)
    count = DISTORTIONS[distortion][0] if camera_type == "pinhole" else EQUIDISTANT_DISTORTIONS[distortion]
    params = entry.get("distortionParams", [])
    params = _numbers(params if params != "" else [], f"distortionParams ({where})", source, count)
    if camera_type == "equidistant":
        f, dist, model = _equidistant(entry, fx, params, width, height, where, source)
        fx = fy = f
    else:
        dist, model = DISTORTIONS[distortion][1](params)
    K = np.array([[fx, 0.0, pp[0]], [0.0, fy, pp[1]], [0.0, 0.0, 1.0]])
    return K, dist, model, width, height


def _equidistant(entry: dict, fx: float, params: np.ndarray, width: int, height: int, where: str,
                 source: str) -> tuple[float, list, str]:
    """(focal in pixels, coefficients, registry model) of AliceVision's equidistant camera (module docstring)."""
    def number(key, default):
        return _number(entry.get(key, default), f"{key} ({where})", source)

    sensor_width, sensor_height = number("sensorWidth", 36.0), number("sensorHeight", DEFAULT_SENSOR_HEIGHT_MM)
    radius = number("fisheyeCircleRadius", DEFAULT_CIRCLE_RADIUS_PX)
    if sensor_width <= 0 or sensor_height <= 0 or radius <= 0:
        raise fail(f"{where}: sensorWidth, sensorHeight and fisheyeCircleRadius must be positive", source)
    fmm = fx * sensor_width / max(width, height)
    a = 2.0 * fmm / min(sensor_width, sensor_height)  # AliceVision's radius per radian of theta
    if params.size == 0:
        return radius * a, [], "equidistant"
    k1, k2, k3 = (float(v) for v in params)
    norm = 1.0 + k1 + k2 + k3
    if norm == 0.0:
        raise fail(f"{where}: radialk3pt with 1 + k1 + k2 + k3 = 0 (AliceVision divides by it)", source)
    a2 = a * a
    return radius * a / norm, [k1 * a2, k2 * a2 * a2, k3 * a2 * a2 * a2, 0.0], "fisheye"


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per reconstructed view of a Meshroom / AliceVision SfM JSON file (see the module docstring)."""
    doc = load_mapping(probe, source, "an AliceVision SfM JSON file")
    version = _version(doc, source)

    def entries(key: str, id_key: str) -> dict:
        out = {}
        items = doc.get(key, [])
        if not isinstance(items, list):
            raise fail(f"{key!r} must be a list", source)
        for item in items:
            if not isinstance(item, dict):
                raise fail(f"every entry of {key!r} must be an object", source)
            out[str(require(item, id_key, source, key))] = item
        return out

    intrinsics = entries("intrinsics", "intrinsicId")
    poses = entries("poses", "poseId")
    views = doc.get("views")
    if not isinstance(views, list) or not views:
        raise fail("'views' must be a non-empty list", source)
    parsed: dict = {}
    cameras, unposed = [], 0
    for view in views:
        if not isinstance(view, dict):
            raise fail("every entry of 'views' must be an object", source)
        where = f"view {view.get('viewId')}"
        if "rigId" in view:
            raise fail(f"{where} is part of rig {view['rigId']}: rig sub-poses are not read", source)
        pose_id = str(view.get("poseId", ""))
        if pose_id not in poses:
            unposed += 1
            continue
        intrinsic_id = str(require(view, "intrinsicId", source, where))
        if intrinsic_id not in intrinsics:
            raise fail(f"{where} refers to intrinsic {intrinsic_id}, which is not in 'intrinsics'", source)
        if intrinsic_id not in parsed:
            parsed[intrinsic_id] = _intrinsics(intrinsics[intrinsic_id], version, source)
        K, dist, model, width, height = parsed[intrinsic_id]
        pose_where = f"pose {pose_id}"
        transform = require(require(poses[pose_id], "pose", source, pose_where), "transform", source, pose_where)
        values_rotation = _numbers(require(transform, "rotation", source, pose_where), f"rotation ({pose_where})",
                                   source, 9)
        center = _numbers(require(transform, "center", source, pose_where), f"center ({pose_where})", source, 3)
        R = rotation(values_rotation.reshape(3, 3, order="F"), where, source)
        cameras.append(camera_in(where, source, K, dist, model, width, height, R, -R @ center,
                                 str(require(view, "path", source, where)), source))
    if not cameras:
        raise fail("no reconstructed views (no view's poseId is in 'poses')", source)
    if unposed:
        warn(f"{unposed} view(s) without a pose (not reconstructed) skipped", source)
    return cameras
