"""RealityCapture / RealityScan XMP sidecars (Alignment > Export > Metadata (XMP)): one ``.xmp`` per image.

The reader takes one sidecar or a folder of them. One camera per sidecar that holds a pose, named after
its image (the file beside it with the same stem, as RealityCapture binds a sidecar to its image);
calibration-only sidecars are skipped with a warning. No real export could be found for this project:
the reader is tested against the examples of the documentation below only.

Conventions at this border (RealityCapture knowledge base, "RealityCapture XMP Camera Math" and
"Registration export and camera orientations"):

- ``xcr:Rotation``: 9 numbers, the world-to-camera rotation row by row; ``xcr:Position``: the camera
  centre, so ``t = -R Position``. Camera axes are OpenCV's (x right, y down, z forward). Both may be child
  elements or attributes. Only ``xcr:Coordinates="absolute"`` is read.
- Image coordinates: the projection lands in [-0.5, 0.5] across the longer side, origin at the image
  centre: the focal length is ``FocalLength35mm / 36`` of the longer side
  (``calib.conventions.focal_pixels_from_35mm``) and the principal point is ``(PrincipalPointU,
  PrincipalPointV)`` longer sides from the centre.
- ``xcr:DistortionCoeficients`` (RealityCapture's spelling): ``k1 k2 k3 k4 t1 t2``; the radial terms are
  OpenCV's and t1, t2 are OpenCV's p2, p1 (``calib.conventions.opencv_tangential_from_swapped``). A nonzero
  k4 (brown4's r^8 term) is refused: no registered model of the plane z = 1 has an r^8 term (OpenCV's
  k4..k6 divide, COLMAP has none), and the fisheye models that do act on the angle, not on X/Z.
  ``DistortionModel`` ``perspective`` (none), ``brown3``, ``brown4``, ``brown3t2``, ``brown4t2`` are read;
  ``division`` (``UNMAPPED_MODELS``) is refused with the reason.
- A ``Skew`` other than 0 or an ``AspectRatio`` other than 1 is refused: the documentation does not define
  how they enter the camera matrix.
- Image sizes: from the image beside each sidecar (or in the ``images`` folder), or the ``image_size``
  option when the photos are absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import conventions
from ..camera import Camera
from ._common import (Probe, camera_in, fail, float_array, local_name, one_line, option_image_size, parse_xml,
                      photo_size, radial_tangential, rotation, warn)

NAME = "realitycapture"
DESCRIPTION = "RealityCapture / RealityScan XMP"
OPTIONS = ("images", "image_size")

XCR_NAMESPACE = "http://www.capturingreality.com/ns/xcr/"

#: DistortionModel -> whether its tangential terms are used (the radial ones always are).
MODELS = {"perspective": None, "brown3": False, "brown4": False, "brown3t2": True, "brown4t2": True}

#: RealityCapture distortion models refused, with the reason.
UNMAPPED_MODELS = {"division": "RealityCapture publishes no formula for its division model (the XMP camera math "
                               "covers the Brown models only), so which division it is, and in which image units, "
                               "cannot be checked against this project's division model"}

#: Image file endings looked for beside a sidecar (the first one found is its image).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".exr", ".webp", ".dng", ".heic", ".jxl")


def sniff(probe: Probe) -> bool:
    """A sidecar with the ``xcr`` namespace, or a folder of them."""
    if probe.is_dir:
        return any(_is_sidecar(p) for p in sorted(probe.path.glob("*.xmp"))[:20])
    return probe.text is not None and XCR_NAMESPACE in probe.text[:8192]


def _is_sidecar(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return XCR_NAMESPACE.encode() in f.read(8192)
    except OSError:
        return False


def _xcr(description) -> dict[str, str]:
    """The ``xcr:`` attributes and child elements of an ``rdf:Description``, by local name."""
    values = {local_name(k): v for k, v in description.attrib.items() if XCR_NAMESPACE in k}
    for child in description:
        if XCR_NAMESPACE in child.tag:
            values[local_name(child.tag)] = child.text or ""
    return values


def _numbers(values: dict, key: str, source: str, size: int | None = None, default=None) -> np.ndarray:
    if key not in values:
        if default is not None:
            return np.asarray(default, dtype=np.float64)
        raise fail(f"missing key 'xcr:{key}'", source)
    text = values[key].split()
    try:
        numbers = [float(x) for x in text]
    except ValueError:
        raise fail(f"xcr:{key} must be numbers, got {one_line(values[key])[:60]!r}", source) from None
    return float_array(numbers, f"xcr:{key}", source, size)


def find_image(stem: str, folder: Path) -> Path | None:
    """The image file called ``stem`` plus an image suffix (any case) in ``folder``."""
    if not folder.is_dir():
        return None
    for p in sorted(folder.iterdir()):
        if p.stem == stem and p.suffix.lower() in IMAGE_SUFFIXES and p.is_file():
            return p
    return None


def camera_from_rc(name: str, width: int, height: int, focal_35mm: float, ppu: float, ppv: float,
                   coefficients, model_name: str, R: np.ndarray, centre: np.ndarray, source: str) -> Camera:
    """A camera from RealityCapture's numbers (shared by the XMP and the CSV reader).

    Parameters
    ----------
    coefficients : (6,) float
        ``k1 k2 k3 k4 t1 t2``.
    model_name : str
        A key of ``MODELS``.
    R : (3, 3) float64
        World-to-camera rotation; ``centre`` (3,) the camera centre.
    """
    k1, k2, k3, k4, t1, t2 = coefficients
    if model_name in UNMAPPED_MODELS:
        raise fail(f"{name}: RealityCapture distortion model {model_name!r} is refused: {UNMAPPED_MODELS[model_name]}",
                   source)
    if model_name not in MODELS:
        raise fail(f"{name}: unknown RealityCapture distortion model {model_name!r} (known: "
                   f"{', '.join([*MODELS, *UNMAPPED_MODELS])})", source)
    tangential = MODELS[model_name]
    if tangential is None and any(coefficients):
        raise fail(f"{name}: distortion model 'perspective' with nonzero coefficients {list(coefficients)}", source)
    if k4:
        raise fail(f"{name}: k4={k4:g} (RealityCapture's r^8 term) has no counterpart in any camera model of the "
                   f"plane z = 1 here (OpenCV's has no r^8 term)", source)
    p1, p2 = conventions.opencv_tangential_from_swapped(t1, t2) if tangential else (0.0, 0.0)
    if not tangential and (t1 or t2):
        raise fail(f"{name}: distortion model {model_name!r} has no tangential terms, but t1={t1:g}, t2={t2:g}",
                   source)
    f = conventions.focal_pixels_from_35mm(focal_35mm, width, height)
    cx, cy = conventions.principal_point_from_centre_offset(
        conventions.pixels_from_longer_side_units(ppu, width, height),
        conventions.pixels_from_longer_side_units(ppv, width, height), width, height)
    dist, model = radial_tangential(k1, k2, p1, p2, k3)
    R = rotation(R, name, source)
    return camera_in(name, source, [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]], dist, model, width, height, R,
                     -R @ centre, name, source)


def _sidecar_camera(path: Path, text: str, images, fixed) -> Camera | None:
    source = str(path)
    root = parse_xml(text, source)
    descriptions = [e for e in root.iter() if local_name(e.tag) == "Description" and _xcr(e)]
    if len(descriptions) != 1:
        raise fail(f"expected one rdf:Description with xcr values, found {len(descriptions)}", source)
    values = _xcr(descriptions[0])
    if "Rotation" not in values and "Position" not in values:
        return None
    coordinates = values.get("Coordinates", "absolute")
    if coordinates != "absolute":
        raise fail(f"xcr:Coordinates {coordinates!r}: only 'absolute' poses are read", source)
    for key, neutral in (("Skew", 0.0), ("AspectRatio", 1.0)):
        value = float(_numbers(values, key, source, 1, [neutral])[0])
        if value != neutral:
            raise fail(f"xcr:{key}={value:g}: only {neutral:g} is read (its place in the camera matrix is not "
                       f"documented)", source)
    image = find_image(path.stem, Path(images) if images is not None else path.parent)
    if fixed is not None:
        width, height = fixed
    elif image is not None:
        width, height = photo_size(image, source)
    else:
        raise fail(f"no image called {path.stem!r} beside the sidecar (its size is needed; give the folder of the "
                   f"photos, or image_size)", source)
    return camera_from_rc(image.name if image is not None else path.stem, width, height,
                          float(_numbers(values, "FocalLength35mm", source, 1)[0]),
                          float(_numbers(values, "PrincipalPointU", source, 1, [0.0])[0]),
                          float(_numbers(values, "PrincipalPointV", source, 1, [0.0])[0]),
                          _numbers(values, "DistortionCoeficients", source, 6, [0.0] * 6),
                          values.get("DistortionModel", "perspective"),
                          _numbers(values, "Rotation", source, 9).reshape(3, 3),
                          _numbers(values, "Position", source, 3), source)


def read(probe: Probe, source: str, images=None, image_size=None) -> list[Camera]:
    """One camera per posed sidecar (the file, or every ``.xmp`` of the folder, sorted by name)."""
    fixed = option_image_size(image_size, source)
    paths = sorted(p for p in probe.path.glob("*.xmp") if _is_sidecar(p)) if probe.is_dir else [probe.path]
    cameras, unposed = [], 0
    for path in paths:
        if probe.is_dir:
            try:
                text = path.read_text(encoding="utf-8-sig")
            except (OSError, UnicodeDecodeError) as exc:
                raise fail(f"cannot read sidecar: {one_line(exc)}", str(path)) from None
        else:
            if probe.text is None:
                raise fail("not a RealityCapture XMP sidecar (not a text file)", source)
            text = probe.text
        camera = _sidecar_camera(path, text, images, fixed)
        if camera is None:
            unposed += 1
        else:
            cameras.append(camera)
    if unposed:
        warn(f"{unposed} sidecar(s) without xcr:Rotation and xcr:Position (no pose) skipped", source)
    return cameras
