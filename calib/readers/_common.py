"""Shared helpers of the readers: one-line errors, checked conversion of parsed values, lazy parsing for
format detection.

Every reader turns what a parser or a file can throw at it into ``CalibrationError("<file>: <problem>")``,
one line, so that nothing traceback-like reaches the user. The helpers below do the checking that is the
same for every format (a key that must be there, numbers that must be finite, a size that must be a
positive integer); ``calib.camera.Camera`` then checks what a camera must satisfy (K's form, positive focal
lengths, the coefficient count of the model, an orthonormal rotation).
"""

from __future__ import annotations

import json
import math
import re
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from ..camera import Camera
from ..errors import CalibrationError

#: A YAML directive line at the top of a file. OpenCV writes ``%YAML:1.0`` (with a colon, which PyYAML
#: rejects) and, since 5.x, ``%YAML 1.2``; Kalibr copies OpenCV's form. The document is plain YAML below.
_YAML_DIRECTIVE = re.compile(r"^\s*%YAML[:\s][^\n]*\n?")


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(str(text).split())


def fail(problem: str, source: str) -> "CalibrationError":
    """The error to raise: ``raise fail("missing key 'x'", source)``."""
    return CalibrationError(one_line(problem), source)


def require(mapping: dict, key: str, source: str, where: str = "") -> object:
    """``mapping[key]``, or a CalibrationError naming the missing key (and where it was looked for)."""
    if not isinstance(mapping, dict):
        raise fail(f"expected a mapping{' for ' + where if where else ''}, got {type(mapping).__name__}", source)
    if key not in mapping or mapping[key] is None:
        raise fail(f"missing key {key!r}{' in ' + where if where else ''}", source)
    return mapping[key]


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def float_array(value: object, what: str, source: str, size: int | None = None) -> np.ndarray:
    """A flat float64 array from a parsed list of numbers; every entry finite, ``size`` entries if given.

    Parameters
    ----------
    value : list of numbers or array_like
        What the parser returned.
    what : str
        How the error message names the value (``"camera_matrix.data"``).
    """
    if isinstance(value, np.ndarray):
        arr = value.astype(np.float64).ravel()
    else:
        flat: list = []

        def collect(x: object) -> None:
            if isinstance(x, (list, tuple)):
                for item in x:
                    collect(item)
            elif _is_number(x):
                flat.append(x)
            else:
                raise fail(f"{what} must be numbers, got {one_line(repr(x))[:60]}", source)

        collect(value)
        arr = np.array(flat, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise fail(f"{what} has NaN or inf entries", source)
    if size is not None and arr.size != size:
        raise fail(f"{what} must have {size} numbers, got {arr.size}", source)
    return arr


def float_value(value: object, what: str, source: str) -> float:
    """A finite float from a parsed scalar."""
    if not _is_number(value):
        raise fail(f"{what} must be a number, got {one_line(repr(value))[:60]}", source)
    x = float(value)
    if not math.isfinite(x):
        raise fail(f"{what} is NaN or inf", source)
    return x


def camera_matrix(value: object, what: str, source: str) -> np.ndarray:
    """A 3x3 float64 K from 9 parsed numbers (flat or nested); 'K not 3x3' otherwise."""
    arr = float_array(value, what, source)
    shape = np.shape(value) if isinstance(value, np.ndarray) else None
    if arr.size != 9 or (shape is not None and shape != (3, 3)):
        got = f"shape {shape}" if shape is not None else f"{arr.size} numbers"
        raise fail(f"camera matrix ({what}) must be 3x3, got {got}", source)
    return arr.reshape(3, 3)


def image_size(value: object, what: str, source: str) -> int:
    """A positive integer image dimension (an integral float such as ``1080.0`` is accepted)."""
    if not _is_number(value) or not math.isfinite(float(value)) or float(value) != int(value) or value <= 0:
        raise fail(f"image {what} must be a positive integer, got {one_line(repr(value))[:60]}", source)
    return int(value)


def strip_yaml_directive(text: str) -> str:
    """``text`` without a leading ``%YAML:1.0`` / ``%YAML 1.2`` line (and OpenCV's ``---`` after it)."""
    m = _YAML_DIRECTIVE.match(text)
    return text[m.end():] if m else text


def load_yaml(text: str, source: str) -> object:
    """PyYAML ``safe_load`` of ``text`` (directive stripped); YAML errors become one-line CalibrationErrors."""
    try:
        return yaml.safe_load(strip_yaml_directive(text))
    except RecursionError:
        raise fail("invalid YAML: nested too deeply", source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or exc
        raise fail(f"invalid YAML{where}: {problem}", source) from None


def load_json(text: str, source: str) -> object:
    """``json.loads`` of ``text``; JSON errors become one-line CalibrationErrors."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise fail(f"invalid JSON at line {exc.lineno}: {exc.msg}", source) from None
    except RecursionError:
        raise fail("invalid JSON: nested too deeply", source) from None


def camera_in(where: str, source: str, *args) -> Camera:
    """``Camera(*args)``; its one-line error, if it has one, names the entry of the file (``where``)."""
    try:
        return Camera(*args)
    except CalibrationError as exc:
        raise fail(f"{where}: {exc.problem}", source) from None


def load_mapping(probe: Probe, source: str, what: str, yaml_text: bool = False) -> dict:
    """The top-level mapping of a YAML (``yaml_text``) or JSON calibration file, or the one-line error that
    says why the file is not ``what`` (for example ``"a Kalibr camchain file"``): not text, does not
    parse, or its top level is not a mapping."""
    if probe.text is None:
        raise fail(f"not {what} (not a text file)", source)
    doc = load_yaml(probe.text, source) if yaml_text else load_json(probe.text, source)
    if not isinstance(doc, dict):
        raise fail(f"not {what} (top level is not {'a mapping' if yaml_text else 'an object'})", source)
    return doc


class Probe:
    """What format detection looks at: the path, its text (None for a folder or a binary file), and the
    YAML / JSON parse of that text, each computed on first use and ``None`` when it does not parse."""

    def __init__(self, path: Path, text: str | None, data: bytes | None = None):
        self.path = path
        self.text = text
        self._data = data
        #: Why the text did not parse, once ``yaml_doc`` / ``json_doc`` has been asked for (for the message
        #: when no format matches).
        self.parse_error: str | None = None

    @property
    def is_dir(self) -> bool:
        return self.path.is_dir()

    @property
    def data(self) -> bytes:
        """The file's bytes (for binary formats); read on first use when the probe was made without them."""
        if self._data is None:
            self._data = self.path.read_bytes()
        return self._data

    @cached_property
    def yaml_doc(self) -> object:
        if self.text is None:
            return None
        try:
            return load_yaml(self.text, "")
        except CalibrationError as exc:
            self.parse_error = self.parse_error or exc.problem
            return None

    @cached_property
    def json_doc(self) -> object:
        if self.text is None or not self.text.lstrip().startswith(("{", "[")):
            return None
        try:
            return load_json(self.text, "")
        except CalibrationError as exc:
            self.parse_error = exc.problem
            return None


# ------------------------------------------------------------------------------------ untrusted XML
def parse_xml(text: str, source: str):
    """The root element of ``text``, parsed with ``defusedxml``: a DTD, entity declarations and external
    references are refused (so no entity expansion, no external entities), each as a one-line error."""
    from xml.etree.ElementTree import ParseError

    import defusedxml.ElementTree as safe_et
    from defusedxml import DefusedXmlException

    try:
        return safe_et.fromstring(text, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        raise fail(f"refused XML: {type(exc).__name__} (DTDs, entities and external references are not "
                   f"read)", source) from None
    except ParseError as exc:
        raise fail(f"invalid XML: {exc}", source) from None


def local_name(tag: str) -> str:
    """An XML tag without its ``{namespace}``."""
    return tag.rsplit("}", 1)[-1]


def xml_floats(element, what: str, source: str, size: int | None = None) -> np.ndarray:
    """The whitespace-separated numbers of an element's text, finite, ``size`` of them if given."""
    text = (element.text or "").split() if element is not None else []
    try:
        values = [float(x) for x in text]
    except ValueError:
        raise fail(f"{what} must be numbers, got {one_line(' '.join(text))[:60]!r}", source) from None
    return float_array(values, what, source, size)


# ------------------------------------------------------------------------------------ untrusted binary
class ByteReader:
    """Little-endian reads from a binary file. Every read, and every count of records before anything is
    allocated for them, is checked against the bytes left, so a corrupt count is a one-line error and never
    a huge allocation."""

    def __init__(self, data: bytes, source: str, what: str):
        self.data, self.pos, self.source, self.what = data, 0, source, what

    @property
    def left(self) -> int:
        return len(self.data) - self.pos

    def truncated(self, needed: int) -> CalibrationError:
        return fail(f"truncated {self.what} (needs {needed} more bytes at offset {self.pos}, has {self.left})",
                    self.source)

    def read(self, fmt: str) -> tuple:
        import struct

        size = struct.calcsize("<" + fmt)
        if size > self.left:
            raise self.truncated(size)
        values = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return values

    def array(self, dtype, count: int) -> np.ndarray:
        """``count`` items of ``dtype`` (little-endian), as a new array."""
        dtype = np.dtype(dtype).newbyteorder("<")
        size = dtype.itemsize * count
        if size > self.left:
            raise self.truncated(size)
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos).copy()
        self.pos += size
        return out

    def count(self, min_record_size: int, what: str) -> int:
        """A uint64 count of records of at least ``min_record_size`` bytes each, checked against the bytes
        left."""
        (n,) = self.read("Q")
        if n * max(min_record_size, 1) > self.left:
            raise fail(f"corrupt {self.what}: {n} {what} need at least {n * max(min_record_size, 1)} bytes, "
                       f"{self.left} left", self.source)
        return n

    def string(self, what: str) -> str:
        """A uint64 length and that many bytes of UTF-8."""
        n = self.count(1, f"bytes of {what}")
        raw = self.data[self.pos:self.pos + n]
        self.pos += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise fail(f"{what} is not UTF-8: {raw[:40]!r}", self.source) from None


# ------------------------------------------------------------------------------------ image sizes
def photo_size(path: Path, source: str) -> tuple[int, int]:
    """(width, height) of an image file as stored (the EXIF orientation is not applied, as the
    photogrammetry tools measure the stored pixels), read from its header only."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            width, height = image.size
    except (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError) as exc:
        raise fail(f"cannot read the size of image {str(path)!r}: {one_line(exc)}", source) from None
    return int(width), int(height)


def option_image_size(value, source: str) -> tuple[int, int] | None:
    """The ``image_size`` reader option, ``(width, height)`` positive integers, or None."""
    if value is None:
        return None
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise fail(f"image_size must be (width, height), got {value!r}", source)
    return image_size(value[0], "width", source), image_size(value[1], "height", source)


# ------------------------------------------------------------------------------------ poses and warnings
def cam_from_new_world(R: np.ndarray, t: np.ndarray, world_from_old: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A camera posed in an old frame, posed in the world a similarity maps that frame to.

    Parameters
    ----------
    R, t : (3, 3), (3,) float64
        World-to-camera pose in the old frame, ``X_cam = R X_old + t``.
    world_from_old : (4, 4) float64
        ``[[s Q, T], [0, 1]]``: ``X_world = s Q X_old + T`` with Q a rotation and s > 0.

    Returns
    -------
    R, t : (3, 3), (3,) float64
        ``X_cam' = R' X_world + t'``, where the camera frame is scaled by s with the world (rays and
        projections are the same as before).
    """
    sQ = world_from_old[:3, :3]
    s = np.cbrt(np.linalg.det(sQ))
    R_new = R @ (sQ / s).T
    return R_new, s * np.asarray(t, dtype=np.float64) - R_new @ world_from_old[:3, 3]


def warn(problem: str, source: str) -> None:
    """Tell the user (``calib.CalibrationWarning``, one line) about input read but left out."""
    import warnings

    from ..errors import CalibrationWarning

    warnings.warn(CalibrationWarning(one_line(f"{source}: {problem}")), stacklevel=3)


def radial_tangential(k1: float, k2: float, p1: float, p2: float, k3: float = 0.0) -> tuple[list, str]:
    """(coefficients, registry model) of a radial-tangential camera: ``"pinhole"`` when every coefficient is
    zero, else ``"opencv"`` with k1 k2 p1 p2, and k3 when it is nonzero."""
    if k3:
        return [k1, k2, p1, p2, k3], "opencv"
    if k1 or k2 or p1 or p2:
        return [k1, k2, p1, p2], "opencv"
    return [], "pinhole"


def rotation(R, what: str, source: str) -> np.ndarray:
    """A stored rotation made exactly orthonormal (``calib.camera.nearest_rotation``), after checking that its
    entries lie within [-1, 1] (up to the tolerance), so that absurd values fail here rather than overflow."""
    from ..camera import ROTATION_TOLERANCE, nearest_rotation

    R = np.asarray(R, dtype=np.float64)
    if R.shape == (3, 3) and np.all(np.isfinite(R)) and np.abs(R).max() > 1.0 + ROTATION_TOLERANCE:
        raise fail(f"{what}: rotation is not orthonormal (an entry is {np.abs(R).max():.3g} in size)", source)
    try:
        return nearest_rotation(R, source)
    except CalibrationError as exc:
        raise fail(f"{what}: {exc.problem}", source) from None
