"""Agisoft Metashape ``cameras.xml`` (File > Export > Export Cameras, Agisoft XML; PhotoScan 1.4 and later).

One camera per aligned ``<camera>`` of the file's one ``<chunk>``, named after its ``label`` (Metashape's
photo name, usually the file name without its extension). Cameras without a ``<transform>`` were not
aligned: they are skipped with a ``calib.CalibrationWarning``.

Conventions at this border (Agisoft Metashape User Manual, Professional Edition 2.x, Appendix C "Camera
models"; the same appendix in every version since PhotoScan 1.4):

- Camera frame: x right, y down, z along the viewing direction (OpenCV's).
- ``<camera><transform>``: 16 numbers, a row-major 4x4 camera-to-chunk transform. The chunk's own
  ``<transform>`` (``<rotation>`` 9 numbers row-major, ``<translation>``, ``<scale>``), or in Metashape 2
  the camera's ``<component>`` ``<transform>``, maps chunk coordinates to the world:
  ``X_world = scale * rotation @ X_chunk + translation``. A camera whose component has a transform takes
  that one, otherwise the chunk's; with neither the world is the chunk frame.
- Pixels: the manual puts the centre of the top-left pixel at (0.5, 0.5) and measures ``cx``, ``cy`` from
  the image centre, so the OpenCV principal point is ``((w - 1) / 2 + cx, (h - 1) / 2 + cy)``
  (``calib.conventions.principal_point_from_centre_offset``), with w, h the calibration's resolution.
- Frame cameras: ``x' = x (1 + K1 r^2 + K2 r^4 + K3 r^6 + K4 r^8) + (P1 (r^2 + 2 x^2) + 2 P2 x y)(1 + P3 r^2 +
  P4 r^4)``, ``y'`` likewise with P1 and P2 exchanged, ``u = w / 2 + cx + x' (f + B1) + y' B2``,
  ``v = h / 2 + cy + y' f``. So fx = f + B1, fy = f, skew = B2, and Metashape's P1, P2 are OpenCV's p2, p1
  (``calib.conventions.opencv_tangential_from_swapped``); K1 K2 K3 map onto OpenCV's k1 k2 k3. OpenCV's
  model has no r^8 term and no P3, P4: a nonzero K4, P3 or P4 is a one-line error.
- Fisheye cameras (``type="fisheye"``, Metashape 2.3's ``equidistant_fisheye``): the same distortion applied
  to the equidistant point ``(x, y) = (X/Z, Y/Z) atan(r0) / r0``, whose radius r is the angle off the axis.
  Without P1, P2 that is OpenCV's fisheye model, k1..k4 = K1..K4 (``"fisheye"``); with them it is COLMAP's
  THIN_PRISM_FISHEYE, whose tangential terms act on the same undistorted equidistant point with the same
  swap as OpenCV's (``"thin_prism_fisheye"`` with k1 k2 p1 p2 k3 k4 = K1 K2 P2 P1 K3 K4, sx1 = sy1 = 0). The
  manual writes the angle as ``atan(r0)``, which holds rays in front only; Metashape's own fisheye reaches
  past 90 degrees (Agisoft's ``render_model.py`` renders a whole-sphere ``Fisheye`` calibration, f = h / pi
  over 2h x h pixels), so the angle is ``atan2(r, Z)`` there, as both models here take it. B1, B2 enter K.
- Equisolid fisheye cameras (Metashape 2.3's ``equisolid_fisheye``): the same distortion on the point of
  radius ``2 sin(theta / 2)`` along the azimuth -> ``"equisolid"``, with the thin-prism coefficients as
  above when any is nonzero.
- Spherical cameras: ``u = w / 2 + f lon``, ``v = h / 2 + f atan2(Y, sqrt(X^2 + Z^2))`` with ``f = w / (2 pi)``
  and no other term -> ``"equirectangular"`` with ``fx = fy = f`` and the principal point at the image
  centre; the calibration's f when it has one (a spherical sensor often has none), any other nonzero
  coefficient an error.
- P3, P4 (which scale the tangential terms by ``1 + P3 r^2 + P4 r^4``) have no counterpart in any model here,
  nor does K4 on frame cameras (OpenCV's model has no r^8 term): a nonzero one is a one-line error.
- ``cylindrical`` and ``rpc`` sensors (``UNMAPPED_SENSOR_TYPES``) are refused with the reason.

Calibrations written with ``fx``, ``fy`` and ``skew`` (PhotoScan before 1.4) are refused with a one-line
error: their principal-point convention could not be checked against a document. The XML is parsed with
``defusedxml`` (no DTD, no entity expansion, no external references).
"""

from __future__ import annotations

import re

import numpy as np

from .. import conventions
from ..camera import Camera
from ._common import (Probe, cam_from_new_world, camera_in, fail, float_value, image_size, parse_xml, radial_tangential,
                      rotation, warn, xml_floats)

NAME = "metashape"
DESCRIPTION = "Agisoft Metashape cameras.xml"

#: Metashape sensor type -> registry model family, for the types that map exactly (the family's tangential
#: variant is chosen from the coefficients in ``_intrinsics``).
SENSOR_MODELS = {"frame": "opencv", "fisheye": "fisheye", "equidistant_fisheye": "fisheye",
                 "equisolid_fisheye": "equisolid", "spherical": "equirectangular"}

#: Metashape sensor types refused, with the reason named in the error.
UNMAPPED_SENSOR_TYPES = {
    "cylindrical": "a cylindrical projection, which no registered camera model holds",
    "rpc": "a rational polynomial (satellite) model: pixels are ratios of polynomials in geographic "
           "coordinates, with no single centre of projection for the rays to start from",
}

#: Calibration coefficients of the Appendix C model, all 0 when absent except f.
_COEFFICIENTS = ("cx", "cy", "b1", "b2", "k1", "k2", "k3", "k4", "p1", "p2", "p3", "p4")

#: Coefficients with no counterpart in the registry models of each family: they must be absent or zero.
_NO_COUNTERPART = {"opencv": ("k4", "p3", "p4"), "fisheye": ("p3", "p4"), "equisolid": ("p3", "p4"),
                   "equirectangular": ("cx", "cy", "b1", "b2", "k1", "k2", "k3", "k4", "p1", "p2", "p3", "p4")}

#: Why those coefficients have no counterpart, per family (the error's explanation).
_WHY_NOT = {"opencv": "OpenCV's camera model (only K1-K3, P1, P2 map exactly)",
            "fisheye": "the fisheye models here (COLMAP's thin-prism distortion has no P3, P4)",
            "equisolid": "the fisheye models here (COLMAP's thin-prism distortion has no P3, P4)",
            "equirectangular": "Agisoft's spherical camera model, whose only parameter is f"}

_SNIFF = re.compile(r"^\s*(<\?xml[^>]*\?>\s*)?(<!--.*?-->\s*)*(<!DOCTYPE\b[^\[>]*(\[.*?\])?\s*>\s*)?<document\b", re.S)

#: How many skipped camera labels a warning names.
_LABELS_NAMED = 5


def sniff(probe: Probe) -> bool:
    """An XML file whose root is ``<document>`` with a ``<chunk>`` (a DTD before it is let through, for
    ``read`` to refuse it)."""
    text = probe.text
    return text is not None and _SNIFF.match(text[:4096]) is not None and "<chunk" in text


def _number(calibration, name: str, where: str, source: str) -> float:
    element = calibration.find(name)
    if element is None:
        return 0.0
    try:
        value = float((element.text or "").strip())
    except ValueError:
        raise fail(f"{where}: <{name}> must be a number, got {(element.text or '').strip()[:40]!r}",
                   source) from None
    return float_value(value, f"<{name}> ({where})", source)


def _resolution(element, where: str, source: str) -> tuple[int, int]:
    res = element.find("resolution")
    if res is None:
        raise fail(f"missing key 'resolution' in {where}", source)
    values = []
    for axis in ("width", "height"):
        text = res.get(axis)
        if text is None:
            raise fail(f"missing key {axis!r} in the resolution of {where}", source)
        try:
            value = float(text)
        except ValueError:
            raise fail(f"image {axis} of {where} must be a positive integer, got {text[:40]!r}", source) from None
        values.append(image_size(value, axis, source))
    return values[0], values[1]


def _calibration(sensor, where: str, source: str):
    """The sensor's adjusted calibration, else its only one, else None."""
    calibrations = sensor.findall("calibration")
    adjusted = [c for c in calibrations if c.get("class") == "adjusted"]
    if adjusted:
        return adjusted[-1]
    if len(calibrations) > 1:
        raise fail(f"{where} has {len(calibrations)} calibrations and none is class 'adjusted'", source)
    return calibrations[0] if calibrations else None


def _intrinsics(sensor, source: str) -> tuple | None:
    """(K, dist, registry model, width, height) of a ``<sensor>``, or None when it has no calibration."""
    where = f"sensor {sensor.get('id')}"
    sensor_type = sensor.get("type", "frame")
    if sensor_type in UNMAPPED_SENSOR_TYPES:
        raise fail(f"{where}: Metashape sensor type {sensor_type!r} is refused: it is "
                   f"{UNMAPPED_SENSOR_TYPES[sensor_type]}", source)
    if sensor_type not in SENSOR_MODELS:
        raise fail(f"{where}: unknown Metashape sensor type {sensor_type!r} (known: "
                   f"{', '.join([*SENSOR_MODELS, *UNMAPPED_SENSOR_TYPES])})", source)
    family = SENSOR_MODELS[sensor_type]
    calibration = _calibration(sensor, where, source)
    if calibration is None:
        if family != "equirectangular":
            return None
        width, height = _resolution(sensor, where, source)
        return _spherical(width / (2.0 * np.pi), width, height)
    if calibration.find("f") is None:
        if calibration.find("fx") is not None:
            raise fail(f"{where}: calibration written with fx, fy (PhotoScan before 1.4) is not read; its "
                       f"principal-point convention is not documented (re-export from Metashape)", source)
        if family != "equirectangular":
            raise fail(f"missing key 'f' in the calibration of {where}", source)
    width, height = _resolution(calibration if calibration.find("resolution") is not None else sensor, where,
                                source)
    c = {name: _number(calibration, name, where, source) for name in _COEFFICIENTS}
    for name in _NO_COUNTERPART[family]:
        if c[name]:
            raise fail(f"{where}: Metashape {sensor_type} sensor: {name.upper()}={c[name]:g} has no counterpart in "
                       f"{_WHY_NOT[family]}", source)
    if family == "equirectangular":
        f = _number(calibration, "f", where, source) if calibration.find("f") is not None else width / (2.0 * np.pi)
        return _spherical(f, width, height)
    f = _number(calibration, "f", where, source)
    cx, cy = conventions.principal_point_from_centre_offset(c["cx"], c["cy"], width, height)
    K = np.array([[f + c["b1"], c["b2"], cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    # Metashape's P1 multiplies r^2 + 2 x^2 in x: OpenCV's (and COLMAP's) p2.
    p1, p2 = conventions.opencv_tangential_from_swapped(c["p1"], c["p2"])
    if family == "opencv":
        dist, model = radial_tangential(c["k1"], c["k2"], p1, p2, c["k3"])
        return K, dist, model, width, height
    thin_prism = [c["k1"], c["k2"], p1, p2, c["k3"], c["k4"], 0.0, 0.0]
    if family == "equisolid":
        return K, (thin_prism if any(thin_prism) else []), "equisolid", width, height
    if p1 or p2:
        return K, thin_prism, "thin_prism_fisheye", width, height
    return K, [c["k1"], c["k2"], c["k3"], c["k4"]], "fisheye", width, height


def _spherical(f: float, width: int, height: int) -> tuple:
    """Agisoft's spherical camera: longitude and latitude times f from the image centre (0.5-centred pixels)."""
    cx, cy = conventions.principal_point_from_centre_offset(0.0, 0.0, width, height)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    return K, [], "equirectangular", width, height


def _world_from_chunk(element, where: str, source: str) -> np.ndarray | None:
    """The similarity of a ``<transform>`` (rotation, translation, scale) as a 4x4, or None without one."""
    transform = element.find("transform") if element is not None else None
    if transform is None:
        return None
    q_element, t_element, s_element = (transform.find(k) for k in ("rotation", "translation", "scale"))
    Q = np.eye(3) if q_element is None else xml_floats(q_element, f"{where} rotation", source, 9).reshape(3, 3)
    Q = rotation(Q, f"{where} rotation", source)
    T = np.zeros(3) if t_element is None else xml_floats(t_element, f"{where} translation", source, 3)
    s = 1.0 if s_element is None else float(xml_floats(s_element, f"{where} scale", source, 1)[0])
    if not s > 0:
        raise fail(f"{where} scale must be positive, got {s:g}", source)
    world_from_chunk = np.eye(4)
    world_from_chunk[:3, :3] = s * Q
    world_from_chunk[:3, 3] = T
    return world_from_chunk


def _chunk(root, source: str):
    if root.tag != "document":
        raise fail(f"not a Metashape cameras.xml (root element <{root.tag}>, expected <document>)", source)
    chunks = root.findall("chunk")
    if len(chunks) != 1:
        raise fail(f"expected one <chunk>, found {len(chunks)} (export the cameras of one chunk)", source)
    return chunks[0]


def read(probe: Probe, source: str) -> list[Camera]:
    """One camera per aligned camera of a Metashape cameras.xml (see the module docstring)."""
    if probe.text is None:
        raise fail("not a Metashape cameras.xml (not a text file)", source)
    chunk = _chunk(parse_xml(probe.text, source), source)

    sensors_element = chunk.find("sensors")
    sensors = {}
    for sensor in ([] if sensors_element is None else sensors_element.findall("sensor")):
        sensor_id = sensor.get("id")
        if sensor_id in sensors:
            raise fail(f"duplicate sensor id {sensor_id!r}", source)
        sensors[sensor_id] = sensor

    chunk_world = _world_from_chunk(chunk, "chunk transform", source)
    component_world = {}
    components = chunk.find("components")
    for component in ([] if components is None else components.findall("component")):
        world = _world_from_chunk(component, f"component {component.get('id')} transform", source)
        if world is not None:
            component_world[component.get("id")] = world

    cameras_element = chunk.find("cameras")
    if cameras_element is None:
        raise fail("missing key 'cameras' (no <cameras> in the chunk)", source)
    intrinsics: dict = {}
    cameras, skipped = [], []
    for element in cameras_element.iter("camera"):
        label = element.get("label")
        where = f"camera {element.get('id')} ({label!r})"
        transform = element.find("transform")
        if transform is None:
            skipped.append(label)
            continue
        sensor_id = element.get("sensor_id")
        if sensor_id not in sensors:
            raise fail(f"{where} refers to sensor {sensor_id!r}, which is not in <sensors>", source)
        if sensor_id not in intrinsics:
            intrinsics[sensor_id] = _intrinsics(sensors[sensor_id], source)
        if intrinsics[sensor_id] is None:
            raise fail(f"{where}: sensor {sensor_id} has no calibration", source)
        K, dist, model, width, height = intrinsics[sensor_id]

        chunk_from_cam = xml_floats(transform, f"{where} transform", source, 16).reshape(4, 4)
        if not np.allclose(chunk_from_cam[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
            raise fail(f"{where} transform last row must be [0, 0, 0, 1], got {chunk_from_cam[3].tolist()}", source)
        R_chunk = rotation(chunk_from_cam[:3, :3], f"{where} transform", source).T
        R, t = R_chunk, -R_chunk @ chunk_from_cam[:3, 3]
        world = component_world.get(element.get("component_id"), chunk_world)
        if world is not None:
            R, t = cam_from_new_world(R, t, world)
        cameras.append(camera_in(where, source, K, dist, model, width, height, R, t, label, source))
    if not cameras:
        raise fail(f"no aligned cameras (none of the {len(skipped)} cameras has a <transform>)", source)
    if skipped:
        named = ", ".join(repr(s) for s in skipped[:_LABELS_NAMED]) + (", ..." if len(skipped) > _LABELS_NAMED else "")
        warn(f"{len(skipped)} camera(s) without a transform (not aligned) skipped: {named}", source)
    return cameras
