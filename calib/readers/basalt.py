"""Basalt ``calibration.json`` (``basalt_calibrate`` / ``basalt_calibrate_imu`` output; the ``data/*_calib.json``
files of VladyslavUsenko/basalt), a cereal JSON archive::

    {"value0": {"T_imu_cam": [{"px": .., "py": .., "pz": .., "qx": .., "qy": .., "qz": .., "qw": ..}, ...],
                "intrinsics": [{"camera_type": "ds", "intrinsics": {"fx": .., "fy": .., "cx": .., "cy": ..,
                                                                   "xi": .., "alpha": ..}}, ...],
                "resolution": [[width, height], ...], ...}}

One camera per entry of ``intrinsics``, named ``cam0``, ``cam1``, ... Camera types (basalt-headers
``include/basalt/camera``, keys as its ``headers_serialization.h`` writes them):

==========  ==============================  ============================================================
camera_type  intrinsics                     here
==========  ==============================  ============================================================
pinhole      fx fy cx cy                    pinhole
kb4          fx fy cx cy k1 k2 k3 k4        fisheye [k1, k2, k3, k4] (Kannala-Brandt = OpenCV's fisheye)
ds           fx fy cx cy xi alpha           double_sphere [xi, alpha]
eucm         fx fy cx cy alpha beta         eucm [alpha, beta]
fov          fx fy cx cy w                  fov [w]
ucm          fx fy cx cy alpha              mei [alpha / (1 - alpha)] with f / (1 - alpha): the same map
                                            (``x / (alpha d + (1 - alpha) z)``), to rounding of f
==========  ==============================  ============================================================

Any other type (``bal``, and whatever later versions add) is a one-line error naming it.

Pixels: OpenCV's convention (Basalt samples images with integer coordinates at pixel centres,
``basalt::Image::interp``); nothing to convert. Poses: ``T_imu_cam`` maps camera coordinates to IMU
coordinates (``p_imu = R p_cam + p``, the quaternion in Eigen's ``qx qy qz qw`` order); the world frame here
is the IMU's, so each camera has ``R = R_imu_cam^T``, ``t = -R p``. A quaternion whose norm is off 1 by more
than ``calib.camera.ROTATION_TOLERANCE`` is rejected.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..camera import ROTATION_TOLERANCE, Camera
from ._common import Probe, camera_in, fail, float_value, image_size, load_json, require

NAME = "basalt"

#: camera_type -> (intrinsics keys after fx fy cx cy, registry model).
CAMERA_TYPES = {
    "pinhole": ((), "pinhole"),
    "kb4": (("k1", "k2", "k3", "k4"), "fisheye"),
    "ds": (("xi", "alpha"), "double_sphere"),
    "eucm": (("alpha", "beta"), "eucm"),
    "fov": (("w",), "fov"),
    "ucm": (("alpha",), "mei"),
}

_POSE_KEYS = ("px", "py", "pz", "qx", "qy", "qz", "qw")


def sniff(probe: Probe) -> bool:
    doc = probe.json_doc
    if not isinstance(doc, dict) or not isinstance(doc.get("value0"), dict):
        return False
    return "intrinsics" in doc["value0"] and ("T_imu_cam" in doc["value0"] or "resolution" in doc["value0"])


def _pose(entry: object, where: str, source: str) -> tuple[np.ndarray, np.ndarray]:
    """World (IMU) to camera ``R, t`` from one ``T_imu_cam`` entry."""
    if not isinstance(entry, dict):
        raise fail(f"{where} must be a mapping with {', '.join(_POSE_KEYS)}", source)
    px, py, pz, qx, qy, qz, qw = (float_value(require(entry, k, source, where=where), f"{where}.{k}", source)
                                  for k in _POSE_KEYS)
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > ROTATION_TOLERANCE:
        raise fail(f"{where}: rotation quaternion is not a unit quaternion (norm {norm:.6g}; tolerance "
                   f"{ROTATION_TOLERANCE:g})", source)
    R_imu_cam = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
    R = R_imu_cam.T
    return R, -R @ np.array([px, py, pz])


def _intrinsics(entry: object, where: str, source: str) -> tuple[np.ndarray, list[float], str]:
    """(K, parameters, registry model) of one ``intrinsics`` entry."""
    if not isinstance(entry, dict):
        raise fail(f"{where} must be a mapping with camera_type and intrinsics", source)
    camera_type = require(entry, "camera_type", source, where=where)
    if not isinstance(camera_type, str) or camera_type not in CAMERA_TYPES:
        raise fail(f"{where}: unsupported Basalt camera_type {camera_type!r} (supported: {', '.join(CAMERA_TYPES)})",
                   source)
    keys, model = CAMERA_TYPES[camera_type]
    values = require(entry, "intrinsics", source, where=where)
    fx, fy, cx, cy, *params = (float_value(require(values, k, source, where=f"{where}.intrinsics"),
                                           f"{where}.intrinsics.{k}", source)
                               for k in ("fx", "fy", "cx", "cy", *keys))
    if camera_type == "ucm":
        (alpha,) = params
        if not 0.0 <= alpha < 1.0:
            raise fail(f"{where}: Basalt ucm needs 0 <= alpha < 1, got alpha = {alpha:g}", source)
        fx, fy, params = fx / (1.0 - alpha), fy / (1.0 - alpha), [alpha / (1.0 - alpha)]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), params, model


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per ``intrinsics`` entry, posed in the IMU frame by its ``T_imu_cam``."""
    if probe.text is None:
        raise fail("not a Basalt calibration file (not a text file)", source)
    doc = load_json(probe.text, source)
    calib = require(doc, "value0", source)
    intrinsics = require(calib, "intrinsics", source, where="value0")
    resolution = require(calib, "resolution", source, where="value0")
    poses = calib.get("T_imu_cam")
    for key, value in (("intrinsics", intrinsics), ("resolution", resolution), ("T_imu_cam", poses)):
        if value is not None and not isinstance(value, list):
            raise fail(f"value0.{key} must be a list, got {type(value).__name__}", source)
    n = len(intrinsics)
    if n == 0:
        raise fail("value0.intrinsics holds no cameras", source)
    if len(resolution) != n or (poses is not None and len(poses) != n):
        counts = f"{n} intrinsics, {len(resolution)} resolutions" + (f", {len(poses)} poses" if poses else "")
        raise fail(f"value0 lists {counts}: one each per camera", source)

    cameras = []
    for i in range(n):
        K, params, model = _intrinsics(intrinsics[i], f"intrinsics[{i}]", source)
        size = resolution[i]
        if not isinstance(size, list) or len(size) != 2:
            raise fail(f"resolution[{i}] must be [width, height], got {size!r}", source)
        R, t = _pose(poses[i], f"T_imu_cam[{i}]", source) if poses is not None else (None, None)
        cameras.append(camera_in(f"cam{i}", source, K, params, model, image_size(size[0], "width", source),
                                 image_size(size[1], "height", source), R, t, f"cam{i}", source))
    return cameras
