"""OpenSfM and OpenDroneMap ``reconstruction.json``.

The file is a list of reconstructions, each with ``cameras`` (id -> model) and ``shots`` (image name ->
pose). One camera per shot of every reconstruction, named after the shot (its image file name); a shot
name that appears in two reconstructions is read from the first. The shots of different reconstructions
share a frame only when OpenSfM aligned them to GPS: more than one reconstruction gives a warning.

Conventions at this border (OpenSfM ``doc/source/geometry.rst`` and ``opensfm/io.py``,
``camera_from_json``; the distortion functions of ``opensfm/src/geometry``):

- Camera frame: x right, y down, z forward (OpenCV's). ``rotation`` is an angle-axis vector and
  ``translation`` the translation of the world-to-camera pose.
- Normalised image coordinates: origin at the image centre, the longer side is 1. So focal lengths and
  ``c_x``, ``c_y`` are multiplied by max(width, height) (``calib.conventions.pixels_from_longer_side_units``)
  and the principal point is that offset from the centre ((w - 1) / 2 in OpenCV pixels, OpenSfM's own
  ``H`` matrix; ``calib.conventions.principal_point_from_centre_offset``).
- Models (``PROJECTIONS``): ``perspective`` (focal, k1, k2, centred), ``simple_radial``, ``radial``,
  ``brown`` (k1 k2 k3 p1 p2, tangential terms as OpenCV's) -> ``"opencv"``; ``fisheye`` (focal, k1, k2 in
  theta) and ``fisheye_opencv`` (k1..k4) -> ``"fisheye"``. OpenSfM's fisheye projection takes
  ``theta = atan2(r, z)`` and its bearings reach 180 degrees, as this project's fisheye models do.
- ``fisheye62`` / ``fisheye624`` (``Disto62`` / ``Disto624``): ``u (1 + k1 t + ... + k6 t^6)`` plus the
  tangential terms ``2 p1 x y + p2 (t + 2 x^2)`` (and ``p1`` likewise in y) plus the thin-prism terms
  ``s0 t + s1 t^2`` in x, ``s2 t + s3 t^2`` in y, all on the *undistorted* equidistant point ``u`` with
  ``t = |u|^2 = theta^2``. Exact here: ``"fisheye"`` when only k1..k4 are nonzero; COLMAP's
  RAD_TAN_THIN_PRISM_FISHEYE (``"rad_tan_thin_prism_fisheye"``, k0..k5 = k1..k6) when no p or s is nonzero;
  COLMAP's THIN_PRISM_FISHEYE (``"thin_prism_fisheye"``: k1 k2 p1 p2 k3 k4 sx1 sy1 = k1 k2 p1 p2 k3 k4 s0
  s2, the same terms on the same point) when k5 = k6 = s1 = s3 = 0. The rest is refused: COLMAP's and
  Aria's Fisheye624 apply p and s to the *radially distorted* point (with its radius), which OpenSfM's
  does not, and THIN_PRISM_FISHEYE stops at theta^8.
- ``spherical`` / ``equirectangular`` (``SphericalProjection``): normalised coordinates ``(lon, -lat) /
  (2 pi)`` with ``lon = atan2(x, z)`` (0 along +z, growing towards +x) and ``lat = atan2(-y, hypot(x, z))``
  (positive up, -y), the same angles as ``"equirectangular"``; so ``fx = fy = max(w, h) / (2 pi)`` at the
  image centre: a 2:1 image spans longitude [-pi, pi] and latitude [-pi/2, pi/2], any other shape the
  window ``pi w / max(w, h)``, ``pi h / max(w, h)`` either side of the centre.
- ``dual`` (``DualProjection``, ``Disto24``, ``UniformScale``; transition 0.5 when absent): the perspective
  and fisheye points blended, then k1, k2 -> ``"dual"``, centred.

World frame (option ``world``):

- ``"file"`` (default): the frame the file is in. OpenSfM's is topocentric (x east, y north, z up) around
  ``reference_lla.json`` when it had GPS; OpenDroneMap replaces ``reconstruction.json`` by its UTM copy
  minus the offset of ``odm_georeferencing/coords.txt`` (keeping ``reconstruction.topocentric.json``
  beside it), which is the frame of ODM's ``*_geo.obj`` meshes.
- ``"utm"``: an ODM reconstruction (a ``reconstruction.topocentric.json`` beside it, or named
  ``reconstruction.geocoords.json``) plus the easting / northing offset of
  ``../odm_georeferencing/coords.txt``: full UTM coordinates, the frame of ODM's georeferenced point cloud.
- ``"ecef"``: a topocentric reconstruction moved to Earth-centred, Earth-fixed WGS84 coordinates with
  ``reference_lla.json`` beside it (OpenSfM's ``EcefFromTopocentricTransform``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import conventions
from ..camera import Camera
from ._common import (Probe, cam_from_new_world, camera_in, fail, float_array, float_value, image_size, load_json,
                      one_line, radial_tangential, require, warn)

NAME = "opensfm"
DESCRIPTION = "OpenSfM / OpenDroneMap reconstruction.json"
OPTIONS = ("world",)

WORLDS = ("file", "utm", "ecef")

#: WGS84 ellipsoid semi-axes in metres (the values of OpenSfM's ``geo.h``).
WGS84_A = 6378137.0
WGS84_B = 6356752.314245


def _coefficients(obj: dict, names, where: str, source: str) -> list[float]:
    return [float_value(obj.get(k, 0.0), f"{k} ({where})", source) for k in names]


def _focal(obj: dict, key: str, where: str, source: str) -> float:
    return float_value(require(obj, key, source, where), f"{key} ({where})", source)


def _perspective(obj, where, source):
    f = _focal(obj, "focal", where, source)
    k1, k2 = _coefficients(obj, ("k1", "k2"), where, source)
    return f, f, 0.0, 0.0, *radial_tangential(k1, k2, 0.0, 0.0)


def _with_centre(obj, where, source):
    fx, fy = _focal(obj, "focal_x", where, source), _focal(obj, "focal_y", where, source)
    c_x, c_y = _coefficients(obj, ("c_x", "c_y"), where, source)
    return fx, fy, c_x, c_y


def _simple_radial(obj, where, source):
    (k1,) = _coefficients(obj, ("k1",), where, source)
    return *_with_centre(obj, where, source), *radial_tangential(k1, 0.0, 0.0, 0.0)


def _radial(obj, where, source):
    k1, k2 = _coefficients(obj, ("k1", "k2"), where, source)
    return *_with_centre(obj, where, source), *radial_tangential(k1, k2, 0.0, 0.0)


def _brown(obj, where, source):
    k1, k2, k3, p1, p2 = _coefficients(obj, ("k1", "k2", "k3", "p1", "p2"), where, source)
    return *_with_centre(obj, where, source), *radial_tangential(k1, k2, p1, p2, k3)


def _fisheye(obj, where, source):
    f = _focal(obj, "focal", where, source)
    return f, f, 0.0, 0.0, _coefficients(obj, ("k1", "k2"), where, source) + [0.0, 0.0], "fisheye"


def _fisheye_opencv(obj, where, source):
    return *_with_centre(obj, where, source), _coefficients(obj, ("k1", "k2", "k3", "k4"), where, source), "fisheye"


_FISHEYE624_TERMS = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2", "s0", "s1", "s2", "s3")


def _fisheye_with_extra(extra: tuple[str, ...], projection: str):
    """fisheye62 / fisheye624 onto the registry model that holds their nonzero terms exactly (see the module
    docstring), or a one-line error naming the terms that no model holds together."""

    def mapping(obj, where, source):
        names = _FISHEYE624_TERMS[:4] + extra
        read = dict(zip(names, _coefficients(obj, names, where, source)))
        t = {k: read.get(k, 0.0) for k in _FISHEYE624_TERMS}
        head = _with_centre(obj, where, source)
        beyond_theta8 = t["k5"] or t["k6"]
        off_radius = t["p1"] or t["p2"] or t["s0"] or t["s1"] or t["s2"] or t["s3"]
        if not beyond_theta8 and not off_radius:
            return *head, [t["k1"], t["k2"], t["k3"], t["k4"]], "fisheye"
        if not off_radius:
            return *head, [t[k] for k in _FISHEYE624_TERMS[:6]] + [0.0] * 6, "rad_tan_thin_prism_fisheye"
        if not beyond_theta8 and not t["s1"] and not t["s3"]:
            return *head, [t[k] for k in ("k1", "k2", "p1", "p2", "k3", "k4", "s0", "s2")], "thin_prism_fisheye"
        nonzero = ", ".join(f"{k}={v:g}" for k, v in t.items() if v and k not in ("k1", "k2", "k3", "k4"))
        raise fail(f"{where}: OpenSfM {projection} with {nonzero} has no exact camera model here: OpenSfM applies "
                   f"p and s to the undistorted fisheye point, COLMAP's RAD_TAN_THIN_PRISM_FISHEYE to the "
                   f"distorted one, and THIN_PRISM_FISHEYE holds neither k5, k6 nor s1, s3", source)

    return mapping


def _spherical(obj, where, source):
    """SphericalProjection: (lon, -lat) / (2 pi), no parameters; the reader scales it by max(w, h)."""
    return 1.0 / (2.0 * math.pi), 1.0 / (2.0 * math.pi), 0.0, 0.0, [], "equirectangular"


def _dual(obj, where, source):
    f = _focal(obj, "focal", where, source)
    transition = float_value(obj.get("transition", DUAL_DEFAULT_TRANSITION), f"transition ({where})", source)
    k1, k2 = _coefficients(obj, ("k1", "k2"), where, source)
    return f, f, 0.0, 0.0, [transition, k1, k2], "dual"


#: OpenSfM's transition of a dual camera whose file has none (``io.camera_from_json``).
DUAL_DEFAULT_TRANSITION = 0.5

#: OpenSfM projection_type -> params -> (fx, fy, c_x, c_y in longer-side units, coefficients, model).
PROJECTIONS = {
    "perspective": _perspective,
    "simple_radial": _simple_radial,
    "radial": _radial,
    "brown": _brown,
    "fisheye": _fisheye,
    "fisheye_opencv": _fisheye_opencv,
    "fisheye62": _fisheye_with_extra(("k5", "k6", "p1", "p2"), "fisheye62"),
    "fisheye624": _fisheye_with_extra(("k5", "k6", "p1", "p2", "s0", "s1", "s2", "s3"), "fisheye624"),
    "spherical": _spherical,
    "equirectangular": _spherical,
    "dual": _dual,
}

#: OpenSfM projection types refused here, with the reason (none: every projection of OpenSfM's
#: ``camera_from_json`` maps; only some fisheye62 / fisheye624 coefficient sets are refused).
UNMAPPED_PROJECTIONS: dict[str, str] = {}


def _intrinsics(key: str, obj: dict, source: str):
    where = f"camera {key!r}"
    if not isinstance(obj, dict):
        raise fail(f"{where} must be an object", source)
    projection = obj.get("projection_type", "perspective")
    if projection in UNMAPPED_PROJECTIONS:
        raise fail(f"{where}: OpenSfM projection {projection!r} is refused: {UNMAPPED_PROJECTIONS[projection]}",
                   source)
    if projection not in PROJECTIONS:
        raise fail(f"{where}: unknown OpenSfM projection_type {projection!r} (known: "
                   f"{', '.join([*PROJECTIONS, *UNMAPPED_PROJECTIONS])})", source)
    width = image_size(require(obj, "width", source, where), "width", source)
    height = image_size(require(obj, "height", source, where), "height", source)
    fx, fy, c_x, c_y, dist, model = PROJECTIONS[projection](obj, where, source)
    cx, cy = conventions.principal_point_from_centre_offset(
        conventions.pixels_from_longer_side_units(c_x, width, height),
        conventions.pixels_from_longer_side_units(c_y, width, height), width, height)
    K = np.array([[conventions.pixels_from_longer_side_units(fx, width, height), 0.0, cx],
                  [0.0, conventions.pixels_from_longer_side_units(fy, width, height), cy], [0.0, 0.0, 1.0]])
    return K, dist, model, width, height


def sniff(probe: Probe) -> bool:
    """A JSON list whose first element has ``cameras`` and ``shots``."""
    doc = probe.json_doc
    return (isinstance(doc, list) and bool(doc) and isinstance(doc[0], dict) and "shots" in doc[0]
            and "cameras" in doc[0])


def read(probe: Probe, source: str, world: str = "file") -> list[Camera]:
    """One camera per shot of every reconstruction in the file (see the module docstring)."""
    if world not in WORLDS:
        raise fail(f"world must be one of {', '.join(WORLDS)}, got {world!r}", source)
    if probe.text is None:
        raise fail("not an OpenSfM reconstruction.json (not a text file)", source)
    doc = load_json(probe.text, source)
    if not isinstance(doc, list) or not doc:
        raise fail("not an OpenSfM reconstruction.json (top level is not a non-empty list of reconstructions)",
                   source)
    world_from_file = _world_from_file(probe.path, world, source)
    cameras: list[Camera] = []
    seen: set[str] = set()
    for index, reconstruction in enumerate(doc):
        where = f"reconstruction {index}"
        if not isinstance(reconstruction, dict):
            raise fail(f"{where} must be an object", source)
        models = require(reconstruction, "cameras", source, where)
        shots = require(reconstruction, "shots", source, where)
        if not isinstance(models, dict) or not isinstance(shots, dict):
            raise fail(f"{where}: 'cameras' and 'shots' must be objects", source)
        intrinsics: dict = {}
        for name, shot in shots.items():
            if name in seen:
                continue
            seen.add(name)
            shot_where = f"shot {name!r}"
            if not isinstance(shot, dict):
                raise fail(f"{shot_where} must be an object", source)
            key = require(shot, "camera", source, shot_where)
            if not isinstance(key, str) or key not in models:
                raise fail(f"{shot_where} refers to camera {key!r}, which is not in 'cameras' of {where}", source)
            if key not in intrinsics:
                intrinsics[key] = _intrinsics(key, models[key], source)
            K, dist, model, width, height = intrinsics[key]
            rotvec = float_array(require(shot, "rotation", source, shot_where), f"rotation ({shot_where})", source, 3)
            t = float_array(shot.get("translation", [0.0, 0.0, 0.0]), f"translation ({shot_where})", source, 3)
            R = Rotation.from_rotvec(rotvec).as_matrix()
            if world_from_file is not None:
                R, t = cam_from_new_world(R, t, world_from_file)
            cameras.append(camera_in(shot_where, source, K, dist, model, width, height, R, t, name, source))
    if len(doc) > 1:
        warn(f"{len(doc)} reconstructions read together: they share a frame only when OpenSfM aligned them to "
             f"GPS", source)
    return cameras


# ------------------------------------------------------------------------------------------ world frames
def _is_odm_geocoords(path: Path) -> bool:
    return path.name == "reconstruction.geocoords.json" or (path.parent / "reconstruction.topocentric.json").is_file()


def _world_from_file(path: Path, world: str, source: str) -> np.ndarray | None:
    if world == "file":
        return None
    if world == "utm":
        if not _is_odm_geocoords(path):
            raise fail("world 'utm' needs OpenDroneMap's UTM reconstruction (with reconstruction.topocentric.json "
                       "beside it); this one is topocentric, and a map projection is not applied here (use world "
                       "'ecef')", source)
        east, north = read_odm_offset(path.parent.parent / "odm_georeferencing" / "coords.txt")
        world_from_file = np.eye(4)
        world_from_file[:2, 3] = east, north
        return world_from_file
    if _is_odm_geocoords(path):
        raise fail("world 'ecef' needs a topocentric reconstruction; this is OpenDroneMap's UTM one (read "
                   "reconstruction.topocentric.json instead)", source)
    latitude, longitude, altitude = read_reference_lla(path.parent / "reference_lla.json")
    return ecef_from_topocentric(latitude, longitude, altitude)


def read_odm_offset(path: Path) -> tuple[float, float]:
    """(easting, northing) offset of OpenDroneMap's ``odm_georeferencing/coords.txt``: its first line names
    the UTM zone (``WGS84 UTM 32N``), its second holds the offset."""
    source = str(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise fail(f"cannot read ODM coords.txt: {one_line(exc.strerror or exc)}", source) from None
    except UnicodeDecodeError:
        raise fail("ODM coords.txt is not UTF-8 text", source) from None
    if len(lines) < 2:
        raise fail("ODM coords.txt must hold the UTM zone on line 1 and 'easting northing' on line 2", source)
    parts = lines[1].split()
    try:
        east, north = (float(x) for x in parts)
    except ValueError:
        raise fail(f"line 2 of ODM coords.txt must be 'easting northing', got {lines[1][:60]!r}", source) from None
    return float_value(east, "easting", source), float_value(north, "northing", source)


def read_reference_lla(path: Path) -> tuple[float, float, float]:
    """(latitude, longitude, altitude) of OpenSfM's ``reference_lla.json`` (degrees, metres)."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise fail(f"cannot read reference_lla.json: {one_line(exc.strerror or exc)}", source) from None
    doc = load_json(text, source)
    values = [float_value(require(doc, k, source), k, source) for k in ("latitude", "longitude", "altitude")]
    if not -90.0 <= values[0] <= 90.0:
        raise fail(f"latitude must be within [-90, 90] degrees, got {values[0]:g}", source)
    return values[0], values[1], values[2]


def ecef_from_topocentric(latitude: float, longitude: float, altitude: float) -> np.ndarray:
    """The rigid 4x4 from the topocentric frame at (latitude, longitude, altitude) (x east, y north, z up,
    metres) to WGS84 ECEF, as OpenSfM's ``EcefFromTopocentricTransform``.

    >>> T = ecef_from_topocentric(0.0, 0.0, 0.0)
    >>> T[:3, 3].tolist(), (T[:3, :3] + 0.0).tolist()   # east = +Y, north = +Z, up = +X
    ([6378137.0, 0.0, 0.0], [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    """
    lat, lon = math.radians(latitude), math.radians(longitude)
    sa, ca, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    a2, b2 = WGS84_A ** 2, WGS84_B ** 2
    L = 1.0 / math.sqrt(a2 * ca * ca + b2 * sa * sa)
    origin = [(a2 * L + altitude) * ca * co, (a2 * L + altitude) * ca * so, (b2 * L + altitude) * sa]
    T = np.eye(4)
    T[:3, :3] = [[-so, -sa * co, ca * co], [co, -sa * so, ca * so], [0.0, ca, sa]]
    T[:3, 3] = origin
    return T
