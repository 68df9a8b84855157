"""3D Gaussian Splatting ``cameras.json`` (graphdeco-inria/gaussian-splatting, written beside a trained model).

A JSON list, one entry per training or test camera: ``id``, ``img_name`` (the image file name without its
extension), ``width``, ``height``, ``position``, ``rotation``, ``fx``, ``fy``. One camera per entry, named
after ``img_name``.

Conventions at this border (``utils/camera_utils.py``, ``camera_to_JSON``; ``scene/dataset_readers.py``):

- ``rotation`` is the camera-to-world rotation (3 rows) and ``position`` the camera centre, both in the
  COLMAP world the model was trained in; the camera axes are COLMAP's, so OpenCV's. Hence ``R =
  rotation^T``, ``t = -R position``.
- ``fx``, ``fy`` are in pixels of the ``width`` x ``height`` image (``fov2focal`` of the training FoV). The
  principal point is the image centre: the rasterizer maps NDC to pixels with ``((v + 1) S - 1) / 2``
  (``ndc2Pix``), so integer coordinates are pixel centres and the axis meets the image at ((W - 1) / 2,
  (H - 1) / 2) in OpenCV pixels. 3DGS trains on undistorted images: no distortion (``"pinhole"``).
"""

from __future__ import annotations

from .. import conventions
from ..camera import Camera
from ._common import Probe, camera_in, fail, float_array, float_value, image_size, load_json, require, rotation

NAME = "3dgs"
DESCRIPTION = "3D Gaussian Splatting cameras.json"

_KEYS = ("img_name", "position", "rotation", "fx", "fy")


def sniff(probe: Probe) -> bool:
    doc = probe.json_doc
    return isinstance(doc, list) and bool(doc) and isinstance(doc[0], dict) and all(k in doc[0] for k in _KEYS)


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per entry of a 3DGS cameras.json (see the module docstring)."""
    if probe.text is None:
        raise fail("not a 3DGS cameras.json (not a text file)", source)
    doc = load_json(probe.text, source)
    if not isinstance(doc, list) or not doc:
        raise fail("not a 3DGS cameras.json (top level is not a non-empty list)", source)
    cameras = []
    for i, entry in enumerate(doc):
        where = f"entry {i}"
        if not isinstance(entry, dict):
            raise fail(f"{where} must be an object", source)
        width = image_size(require(entry, "width", source, where), "width", source)
        height = image_size(require(entry, "height", source, where), "height", source)
        fx = float_value(require(entry, "fx", source, where), f"fx ({where})", source)
        fy = float_value(require(entry, "fy", source, where), f"fy ({where})", source)
        entry_rotation = float_array(require(entry, "rotation", source, where), f"rotation ({where})", source, 9)
        position = float_array(require(entry, "position", source, where), f"position ({where})", source, 3)
        cx, cy = conventions.principal_point_from_centre_offset(0.0, 0.0, width, height)
        name = require(entry, "img_name", source, where)
        R = rotation(entry_rotation.reshape(3, 3), where, source).T
        cameras.append(camera_in(where, source, [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], None, "pinhole", width,
                                 height, R, -R @ position, str(name), source))
    return cameras
