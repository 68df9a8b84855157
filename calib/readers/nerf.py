"""NeRF / instant-ngp / nerfstudio ``transforms.json``.

Intrinsics are read from each frame, falling back to the top level (shared intrinsics): ``w``, ``h``;
``fl_x``, ``fl_y`` or, without them, ``camera_angle_x`` / ``camera_angle_y`` (``fl = size / 2 / tan(angle /
2)``; a missing axis takes the other's focal length); ``cx``, ``cy`` (default ``w / 2``, ``h / 2``);
``k1``, ``k2``, ``p1``, ``p2`` and nerfstudio's ``k3``, ``k4``; nerfstudio's ``camera_model``. A true
``is_fisheye`` or a nonzero ``sk_x`` / ``sk_y`` (other tools' extensions) is rejected, not ignored.

Distortion (nerfstudio's ``cameras.py`` and ``camera_utils.py``; its ``distortion_params`` list, when given,
is ``k1 k2 k3 k4 p1 p2`` as ``get_distortion_params`` builds it, and replaces the separate keys):

- the perspective models (``OPENCV``, the default, and ``PINHOLE``, ``SIMPLE_PINHOLE``, ``SIMPLE_RADIAL``,
  ``RADIAL``): k1 k2 p1 p2 -> ``"opencv"`` with 4 coefficients, 5 when ``k3`` is nonzero, ``"pinhole"``
  when all are zero; a nonzero ``k4`` (nerfstudio's r^8 radial term) has no OpenCV counterpart and is
  rejected.
- ``OPENCV_FISHEYE``: nerfstudio undistorts with ``x (1 + k1 r2 + ... + k4 r2^4) + 2 p1 x y + p2 (r2 + 2 x^2)``
  and takes the undistorted radius as the angle, clipped at pi: OpenCV's fisheye over its whole range,
  past 90 degrees (``"fisheye"``, k1..k4), and with p1, p2 COLMAP's THIN_PRISM_FISHEYE, whose tangential
  terms act on the same undistorted point (``"thin_prism_fisheye"``, k1 k2 p1 p2 k3 k4 0 0).
- ``FISHEYE624``: ``distortion_params`` holds ``k0..k5 p0 p1 s0..s3``, Project Aria's model, term for term
  COLMAP's RAD_TAN_THIN_PRISM_FISHEYE -> ``"rad_tan_thin_prism_fisheye"``. nerfstudio's own projection
  holds rays in front only (its unprojection returns ``(tan(theta) u, 1)``): past 90 degrees the model here
  is COLMAP's continuation.
- ``EQUIRECTANGULAR``: nerfstudio's longitude ``-pi (x - cx) / fl_x`` and polar angle ``pi (1/2 + (y - cy)
  / fl_y)`` from +y up (it applies no distortion, so a nonzero coefficient is rejected) ->
  ``"equirectangular"`` with ``fx = fl_x / pi``, ``fy = fl_y / pi``: the whole sphere has ``fl_x = w / 2``,
  ``fl_y = h``.

Conventions at this border: instant-ngp and nerfstudio put the centre of the top-left pixel at (0.5, 0.5),
so cx, cy are converted with ``calib.conventions.principal_point_from_corner_origin`` (the default image
centre ``w / 2`` becomes ``w / 2 - 0.5``); ``transform_matrix`` is camera-to-world in OpenGL camera axes
and goes through ``Camera.from_opengl_c2w``. The world frame is the file's (instant-ngp's own ``scale`` and
``offset`` are viewer settings and are not applied). One camera per frame, named after ``file_path``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import conventions
from ..camera import Camera
from ._common import Probe, fail, float_array, float_value, image_size, load_mapping, require

NAME = "nerf"

_PERSPECTIVE = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
_FISHEYE = ("OPENCV_FISHEYE",)
_OTHERS = ("FISHEYE624", "EQUIRECTANGULAR")
#: nerfstudio's ``get_distortion_params`` order of ``distortion_params``.
_DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
#: How many numbers FISHEYE624's ``distortion_params`` holds: k0..k5 p0 p1 s0..s3.
FISHEYE624_PARAMS = 12
_INTRINSIC_KEYS = ("fl_x", "fl_y", "camera_angle_x", "camera_angle_y", "w", "h")


def sniff(probe: Probe) -> bool:
    doc = probe.json_doc
    return isinstance(doc, dict) and (isinstance(doc.get("frames"), list)
                                      or any(k in doc for k in _INTRINSIC_KEYS))


def _focal_from_angle(size: int, angle: float, key: str, source: str) -> float:
    if not 0.0 < angle < math.pi:
        raise fail(f"{key} must be a field of view in (0, pi) radians, got {angle:g}", source)
    return size / 2.0 / math.tan(angle / 2.0)


def _frame_camera(frame: dict, doc: dict, index: int, source: str) -> Camera:
    where = f"frame {index}"

    def get(key: str, default=None):
        value = frame.get(key, doc.get(key))
        return default if value is None else value

    def number(key: str, default=None):
        value = get(key)
        return default if value is None else float_value(value, f"{key} ({where})", source)

    for key in ("w", "h"):
        if get(key) is None:
            raise fail(f"missing key {key!r} ({where}, nor at the top level)", source)
    width = image_size(get("w"), "width", source)
    height = image_size(get("h"), "height", source)

    fl_x, fl_y = number("fl_x"), number("fl_y")
    if fl_x is None and get("camera_angle_x") is not None:
        fl_x = _focal_from_angle(width, number("camera_angle_x"), "camera_angle_x", source)
    if fl_y is None and get("camera_angle_y") is not None:
        fl_y = _focal_from_angle(height, number("camera_angle_y"), "camera_angle_y", source)
    if fl_x is None and fl_y is None:
        raise fail(f"missing key 'fl_x' (or 'camera_angle_x') ({where}, nor at the top level)", source)
    fl_x = fl_y if fl_x is None else fl_x
    fl_y = fl_x if fl_y is None else fl_y
    cx, cy = conventions.principal_point_from_corner_origin(number("cx", width / 2.0),
                                                            number("cy", height / 2.0))

    # Keys of other tools' variants whose meaning is not pinned down: rejected rather than ignored.
    if get("is_fisheye") not in (None, False):
        raise fail(f"is_fisheye ({where}): fisheye without a camera_model is not supported; use nerfstudio's "
                   f"camera_model 'OPENCV_FISHEYE'", source)
    for key in ("sk_x", "sk_y"):
        if number(key, 0.0):
            raise fail(f"{key}={number(key):g} ({where}): skew in transforms.json is not supported", source)

    camera_model = get("camera_model", "OPENCV")
    if camera_model not in _PERSPECTIVE + _FISHEYE + _OTHERS:
        raise fail(f"unknown distortion model: camera_model {camera_model!r} ({where}; known: "
                   f"{', '.join(_PERSPECTIVE + _FISHEYE + _OTHERS)})", source)
    listed = get("distortion_params")
    if listed is not None:
        given = [k for k in _DISTORTION_KEYS if get(k) is not None]
        if given:
            raise fail(f"distortion_params and {given[0]} ({where}): give the coefficients one way", source)
        size = FISHEYE624_PARAMS if camera_model == "FISHEYE624" else len(_DISTORTION_KEYS)
        listed = float_array(listed, f"distortion_params ({where})", source, size)
    elif camera_model == "FISHEYE624":
        raise fail(f"camera_model FISHEYE624 needs distortion_params, its {FISHEYE624_PARAMS} numbers k0..k5 p0 p1 "
                   f"s0..s3 ({where})", source)
    if camera_model == "FISHEYE624":
        dist, model = list(listed), "rad_tan_thin_prism_fisheye"
    else:
        coeffs = dict(zip(_DISTORTION_KEYS, listed)) if listed is not None else {
            k: number(k, 0.0) for k in _DISTORTION_KEYS}
        k1, k2, k3, k4, p1, p2 = (coeffs[k] for k in _DISTORTION_KEYS)
        if camera_model == "EQUIRECTANGULAR":
            if any(coeffs.values()):
                raise fail(f"camera_model EQUIRECTANGULAR with distortion coefficients ({where}): nerfstudio "
                           f"applies none to it", source)
            dist, model = [], "equirectangular"
        elif camera_model in _FISHEYE:
            if p1 or p2:
                dist, model = [k1, k2, p1, p2, k3, k4, 0.0, 0.0], "thin_prism_fisheye"
            else:
                dist, model = [k1, k2, k3, k4], "fisheye"
        else:
            if k4:
                raise fail(f"k4={k4:g} ({where}): nerfstudio's r^8 radial term has no OpenCV counterpart", source)
            if k3:
                dist, model = [k1, k2, p1, p2, k3], "opencv"
            elif k1 or k2 or p1 or p2:
                dist, model = [k1, k2, p1, p2], "opencv"
            else:
                dist, model = [], "pinhole"
    if model == "equirectangular":
        fl_x, fl_y = number("fl_x"), number("fl_y")
        if fl_x is None and fl_y is None:
            raise fail(f"camera_model EQUIRECTANGULAR needs fl_x or fl_y (w / 2 and h for the whole sphere; not "
                       f"a field of view) ({where})", source)
        fl_x = fl_y if fl_x is None else fl_x
        fl_y = fl_x if fl_y is None else fl_y
        fl_x, fl_y = fl_x / math.pi, fl_y / math.pi  # nerfstudio's focal is per pi radians
    K = np.array([[fl_x, 0.0, cx], [0.0, fl_y, cy], [0.0, 0.0, 1.0]])

    c2w = float_array(require(frame, "transform_matrix", source, where=where), f"transform_matrix ({where})",
                      source)
    if c2w.size not in (12, 16):
        raise fail(f"transform_matrix ({where}) must be 4x4 or 3x4, got {c2w.size} numbers", source)
    c2w = c2w.reshape(-1, 4)
    if c2w.shape[0] == 4 and not np.allclose(c2w[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        raise fail(f"transform_matrix ({where}) last row must be [0, 0, 0, 1], got {c2w[3].tolist()}", source)
    name = frame.get("file_path")
    name = f"frame_{index}" if name is None else str(name)
    return Camera.from_opengl_c2w(c2w, K, dist, model, width, height, name, source)


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per frame of a transforms.json."""
    doc = load_mapping(probe, source, "a transforms.json file")
    frames = require(doc, "frames", source)
    if not isinstance(frames, list) or not frames:
        raise fail("'frames' must be a non-empty list", source)
    cameras = []
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise fail(f"frame {i} must be an object", source)
        cameras.append(_frame_camera(frame, doc, i, source))
    return cameras
