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


class Probe:
    """What format detection looks at: the path, its text (None for a folder or a binary file), and the
    YAML / JSON parse of that text, each computed on first use and ``None`` when it does not parse."""

    def __init__(self, path: Path, text: str | None):
        self.path = path
        self.text = text
        #: Why the text did not parse, once ``yaml_doc`` / ``json_doc`` has been asked for (for the message
        #: when no format matches).
        self.parse_error: str | None = None

    @property
    def is_dir(self) -> bool:
        return self.path.is_dir()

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
