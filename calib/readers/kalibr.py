"""Kalibr camchain YAML (``camchain.yaml``, ``camchain-imucam.yaml``).

One entry ``cam0``, ``cam1``, ... per camera with ``camera_model``, ``intrinsics`` (laid out per model, as
Kalibr's ``kalibr_common/ConfigReader.py`` checks them), ``distortion_model``, ``distortion_coeffs`` and
``resolution: [width, height]``. Kalibr writes an OpenCV-style ``%YAML:1.0`` directive that PyYAML rejects;
it is stripped before parsing.

===============  =============================  ===================  ====================================
camera_model     intrinsics                     distortion_model     here
===============  =============================  ===================  ====================================
pinhole          fu fv pu pv                    radtan (k1 k2 p1 p2)  opencv [k1, k2, p1, p2]
                                                equidistant (k1..k4)  fisheye [k1..k4]
                                                fov (w)               fov [w]
                                                none                  pinhole
omni             xi fu fv pu pv                 none                  mei [xi]
                                                radtan                mei [xi, k1, k2, p1, p2]
                                                equidistant           mei_equidistant [xi, k1..k4]
eucm             alpha beta fu fv pu pv         none                  eucm [alpha, beta]
ds               xi alpha fu fv pu pv           none                  double_sphere [xi, alpha]
===============  =============================  ===================  ====================================

These are the combinations Kalibr's C++ cameras implement (``aslam_cameras``: ``DistortedOmniProjection``,
``EquidistantOmniProjection``, ...); its Python front end still refuses omni-equidistant. Any other name or
combination is a one-line error that names it.

Pixel convention: OpenCV's (Kalibr detects its targets with OpenCV), nothing to convert.

Poses: the world frame is cam0's. ``T_cn_cnm1`` of ``cam<n>`` maps cam<n-1> coordinates to cam<n>
coordinates, so ``cam<n>_from_cam0 = T_cn_cnm1 @ cam<n-1>_from_cam0``. Each link's rotation is projected to
the nearest rotation (within ``calib.camera.ROTATION_TOLERANCE``) before chaining. ``T_cam_imu`` is not used.
"""

from __future__ import annotations

import re

import numpy as np

from ..camera import Camera, nearest_rotation
from ..errors import CalibrationError
from ._common import Probe, camera_in, fail, float_array, image_size, load_mapping, require

NAME = "kalibr"

#: Kalibr distortion_model -> number of coefficients.
DISTORTION_MODELS = {"radtan": 4, "equidistant": 4, "fov": 1, "none": 0}

#: Kalibr camera_model -> (intrinsics layout, the projection's own parameters (names in the layout), and
#: distortion_model -> registry model).
CAMERA_MODELS = {
    "pinhole": (("fu", "fv", "pu", "pv"), (),
                {"radtan": "opencv", "equidistant": "fisheye", "fov": "fov", "none": "pinhole"}),
    "omni": (("xi", "fu", "fv", "pu", "pv"), ("xi",),
             {"none": "mei", "radtan": "mei", "equidistant": "mei_equidistant"}),
    "eucm": (("alpha", "beta", "fu", "fv", "pu", "pv"), ("alpha", "beta"), {"none": "eucm"}),
    "ds": (("xi", "alpha", "fu", "fv", "pu", "pv"), ("xi", "alpha"), {"none": "double_sphere"}),
}

_CAM_KEY = re.compile(r"^cam(\d+)$")


def sniff(probe: Probe) -> bool:
    doc = probe.yaml_doc
    if not isinstance(doc, dict):
        return False
    return any(_CAM_KEY.match(str(k)) and isinstance(v, dict) and ("intrinsics" in v or "camera_model" in v)
               for k, v in doc.items())


def _transform(value, what: str, source: str) -> np.ndarray:
    """A rigid 4x4 from Kalibr's nested list, its rotation projected to the nearest rotation."""
    T = float_array(value, what, source)
    if T.size != 16:
        raise fail(f"{what} must be a 4x4 matrix, got {T.size} numbers", source)
    T = T.reshape(4, 4)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        raise fail(f"{what} last row must be [0, 0, 0, 1], got {T[3].tolist()}", source)
    try:
        T[:3, :3] = nearest_rotation(T[:3, :3], source)
    except CalibrationError as exc:
        raise fail(f"{what}: {exc.problem}", source) from None
    return T


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per ``cam<n>`` entry, posed relative to cam0."""
    doc = load_mapping(probe, source, "a Kalibr camchain file", yaml_text=True)
    indices = sorted(int(m.group(1)) for m in (_CAM_KEY.match(str(k)) for k in doc) if m)
    if not indices:
        raise fail("missing key 'cam0' (no camN entries)", source)
    if indices != list(range(len(indices))):
        missing = sorted(set(range(indices[-1] + 1)) - set(indices))
        raise fail(f"missing key 'cam{missing[0]}' (camera entries must be cam0..cam{indices[-1]})", source)

    cameras = []
    cam_from_cam0 = np.eye(4)
    for n in indices:
        key = f"cam{n}"
        entry = require(doc, key, source)
        if not isinstance(entry, dict):
            raise fail(f"{key} must be a mapping", source)
        camera_model = require(entry, "camera_model", source, where=key)
        if not isinstance(camera_model, str) or camera_model not in CAMERA_MODELS:
            raise fail(f"{key}: unsupported camera_model {camera_model!r} (known: {', '.join(CAMERA_MODELS)})",
                       source)
        layout, own, models = CAMERA_MODELS[camera_model]
        kalibr_model = require(entry, "distortion_model", source, where=key)
        if not isinstance(kalibr_model, str) or kalibr_model not in DISTORTION_MODELS:
            raise fail(f"{key}: unknown distortion model {kalibr_model!r} "
                       f"(known: {', '.join(DISTORTION_MODELS)})", source)
        if kalibr_model not in models:
            raise fail(f"{key}: camera_model {camera_model!r} does not take distortion model {kalibr_model!r} "
                       f"(it takes: {', '.join(models)})", source)
        intrinsics = dict(zip(layout, float_array(require(entry, "intrinsics", source, where=key),
                                                  f"{key}.intrinsics", source, size=len(layout))))
        resolution = require(entry, "resolution", source, where=key)
        if not isinstance(resolution, list) or len(resolution) != 2:
            raise fail(f"{key}.resolution must be [width, height], got {resolution!r}", source)
        width = image_size(resolution[0], "width", source)
        height = image_size(resolution[1], "height", source)

        count = DISTORTION_MODELS[kalibr_model]
        coeffs = entry.get("distortion_coeffs")
        if coeffs is None and count:
            raise fail(f"missing key 'distortion_coeffs' in {key}", source)
        dist = float_array([] if coeffs is None else coeffs, f"{key}.distortion_coeffs", source)
        if dist.size != count:
            raise fail(f"{key}: distortion model {kalibr_model!r} takes {count} coefficients, got {dist.size}",
                       source)

        if n > 0:
            link = _transform(require(entry, "T_cn_cnm1", source, where=key), f"{key}.T_cn_cnm1", source)
            cam_from_cam0 = link @ cam_from_cam0
        K = np.array([[intrinsics["fu"], 0.0, intrinsics["pu"]], [0.0, intrinsics["fv"], intrinsics["pv"]],
                      [0.0, 0.0, 1.0]])
        params = np.concatenate([[intrinsics[name] for name in own], dist])
        cameras.append(camera_in(key, source, K, params, models[kalibr_model], width, height, cam_from_cam0[:3, :3],
                                 cam_from_cam0[:3, 3], key, source))
    return cameras
