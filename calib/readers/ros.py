"""ROS camera_info YAML: the calibration file of ``camera_calibration`` / ``camera_info_manager``
(``image_width``, ``image_height``, ``camera_name``, ``camera_matrix.data``, ``distortion_model``,
``distortion_coefficients.data``), or a dumped ``sensor_msgs/CameraInfo`` message (``width``, ``height``,
``distortion_model``, ``K``/``k``, ``D``/``d``).

Pixel convention: OpenCV's (ROS calibrates with OpenCV), nothing to convert. The camera matrix K and D
describe the raw image; the rectification and projection matrices are not used. No pose: one camera at the
world origin, named ``camera_name`` when the file has one.
"""

from __future__ import annotations

from ..camera import Camera
from ._common import Probe, camera_matrix, fail, float_array, image_size, load_mapping, require

NAME = "ros"

#: ROS distortion_model -> (registry model, number of coefficients).
DISTORTION_MODELS = {
    "plumb_bob": ("opencv", 5),
    "rational_polynomial": ("opencv", 8),
    "equidistant": ("fisheye", 4),
}


def _message_keys(doc: dict) -> tuple[str, str] | None:
    """The (K, D) key names of a dumped CameraInfo message (ROS 1 capitalises them, ROS 2 does not)."""
    for k, d in (("K", "D"), ("k", "d")):
        if k in doc and d in doc:
            return k, d
    return None


def sniff(probe: Probe) -> bool:
    doc = probe.yaml_doc
    if not isinstance(doc, dict):
        return False
    cm = doc.get("camera_matrix")
    if isinstance(cm, dict) and "data" in cm:
        return True
    return "distortion_model" in doc and _message_keys(doc) is not None and "width" in doc


def _data(doc: dict, key: str, source: str, rows_cols: tuple[int, int] | None = None):
    """``doc[key].data`` of a ROS matrix entry, checking ``rows`` x ``cols`` when both are given."""
    entry = require(doc, key, source)
    data = require(entry, "data", source, where=key)
    if rows_cols is not None and "rows" in entry and "cols" in entry:
        if (entry["rows"], entry["cols"]) != rows_cols:
            raise fail(f"camera matrix ({key}) must be 3x3, got {entry['rows']}x{entry['cols']}", source)
    return data


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera at the world origin from a ROS camera_info YAML file."""
    doc = load_mapping(probe, source, "a ROS camera_info file", yaml_text=True)
    msg_keys = None if "camera_matrix" in doc else _message_keys(doc)
    if msg_keys is None:
        K = camera_matrix(_data(doc, "camera_matrix", source, (3, 3)), "camera_matrix.data", source)
        coeffs = _data(doc, "distortion_coefficients", source)
        what = "distortion_coefficients.data"
        width_key, height_key = "image_width", "image_height"
    else:
        K = camera_matrix(require(doc, msg_keys[0], source), msg_keys[0], source)
        coeffs, what = require(doc, msg_keys[1], source), msg_keys[1]
        width_key, height_key = "width", "height"
    dist = float_array(coeffs, what, source)
    width = image_size(require(doc, width_key, source), "width", source)
    height = image_size(require(doc, height_key, source), "height", source)

    ros_model = require(doc, "distortion_model", source)
    if not isinstance(ros_model, str) or ros_model not in DISTORTION_MODELS:
        raise fail(f"unknown distortion model {ros_model!r} (known: {', '.join(DISTORTION_MODELS)})", source)
    model, count = DISTORTION_MODELS[ros_model]
    if dist.size != count:
        raise fail(f"distortion model {ros_model!r} takes {count} coefficients, got {dist.size}", source)

    name = doc.get("camera_name")
    return [Camera(K, dist, model, width, height, name=None if name is None else str(name), source=source)]
