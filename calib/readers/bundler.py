"""Bundler ``bundle.out`` (v0.3) with its image list ``list.txt``.

One camera per reconstructed camera of the bundle file, in the order of ``list.txt``, named after its line
there. Cameras with f = 0 were not reconstructed: they are skipped with a warning. ``read_points`` also
returns the points with the views and keypoints that list them.

Conventions at this border (Bundler's README, "Output format"; snavely/bundler_sfm):

- Each camera is ``f k1 k2``, a 3x3 R and t with ``P = R X + t``; the camera looks down -z with x right and
  y up (OpenGL's axes), converted with ``calib.conventions.cam_from_world_from_y_up``.
- ``p = -P / P.z``, ``p' = f (1 + k1 |p|^2 + k2 |p|^4) p`` in pixels with the origin at the image centre,
  x right, y up. So fx = fy = f, k1 and k2 are OpenCV's radial terms (``"opencv"`` [k1, k2, 0, 0]), and the
  principal point is the image centre, ((W - 1) / 2, (H - 1) / 2) in OpenCV pixels, as Bundler's own
  ``Bundle2PMVS`` writes it (``K = [-f, 0, 0.5 w - 0.5; 0, f, 0.5 h - 0.5]``). Keypoints are in the same
  centred, y-up frame (``calib.conventions.pixels_from_centred_y_up``). (Bundler's feature code shifts
  keypoints by W / 2 and H / 2 after flipping y about H - 1; the half-pixel difference to Bundle2PMVS is
  Bundler's own.)
- Image sizes come from the photos named in ``list.txt`` (looked up relative to the folder of
  ``list.txt``, or to the ``images`` option, by their listed path, then by their file name); the
  ``image_size`` option gives one size to every view when the photos are absent.
- ``list.txt`` is looked up beside ``bundle.out``, then in its parent folder (Bundler's ``bundle/`` layout).
  Without it the views are named ``view_0``, ``view_1``, ... and need ``image_size``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import conventions
from ..camera import Camera
from ._common import Probe, camera_in, fail, float_array, option_image_size, photo_size, radial_tangential, warn
from .sparse import SparsePoints

NAME = "bundler"
DESCRIPTION = "Bundler bundle.out"
OPTIONS = ("images", "image_size")

HEADER = "# Bundle file v0.3"

#: Numbers per camera (f k1 k2, R, t) and per point before its view list (position, colour).
CAMERA_NUMBERS = 15
POINT_NUMBERS = 6


def sniff(probe: Probe) -> bool:
    return probe.text is not None and probe.text.lstrip().startswith("# Bundle file")


def _list_file(bundle: Path) -> Path | None:
    for folder in (bundle.parent, bundle.parent.parent):
        if (folder / "list.txt").is_file():
            return folder / "list.txt"
    return None


def _image_list(path: Path) -> list[str]:
    source = str(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise fail(f"cannot read the image list: {exc.strerror or exc}", source) from None
    except UnicodeDecodeError:
        raise fail("the image list is not UTF-8 text", source) from None
    names = [line.split()[0] for line in lines if line.strip()]
    return [name[2:] if name.startswith("./") else name for name in names]


def _size(name: str, roots: list[Path], fixed, source: str) -> tuple[int, int]:
    if fixed is not None:
        return fixed
    for root in roots:
        for candidate in (root / name, root / Path(name).name):
            if candidate.is_file():
                return photo_size(candidate, source)
    raise fail(f"image {name!r} not found in {', '.join(str(r) for r in roots)} (its size is needed; give the "
               f"folder of the photos, or image_size when they are absent)", source)


class _Tokens:
    """The numbers of a bundle file after its header, read in order."""

    def __init__(self, text: str, source: str):
        self.tokens, self.pos, self.source = text.split(), 0, source

    @property
    def left(self) -> int:
        return len(self.tokens) - self.pos

    def take(self, n: int, what: str) -> np.ndarray:
        if n > self.left:
            raise fail(f"truncated bundle file: {what} needs {n} numbers, {self.left} left", self.source)
        chunk = self.tokens[self.pos:self.pos + n]
        self.pos += n
        try:
            values = [float(x) for x in chunk]
        except ValueError:
            raise fail(f"{what} must be numbers, got {' '.join(chunk)[:60]!r}", self.source) from None
        return float_array(values, what, self.source)

    def integer(self, what: str) -> int:
        (value,) = self.take(1, what)
        if value != int(value) or value < 0:
            raise fail(f"{what} must be a non-negative integer, got {value:g}", self.source)
        return int(value)


def _parse(probe: Probe, source: str, images, image_size):
    if probe.text is None:
        raise fail("not a Bundler bundle file (not a text file)", source)
    first, _, body = probe.text.lstrip().partition("\n")
    if first.strip() != HEADER:
        raise fail(f"unsupported bundle file version {first.strip()[:40]!r} (only {HEADER!r} is read)", source)
    tokens = _Tokens(body, source)
    num_cameras = tokens.integer("the camera count")
    num_points = tokens.integer("the point count")
    needed = num_cameras * CAMERA_NUMBERS + num_points * (POINT_NUMBERS + 1)
    if needed > tokens.left:
        raise fail(f"truncated bundle file: {num_cameras} cameras and {num_points} points need at least {needed} "
                   f"numbers, {tokens.left} left", source)

    list_path = _list_file(probe.path)
    names = _image_list(list_path) if list_path is not None else [f"view_{i}" for i in range(num_cameras)]
    if len(names) < num_cameras:
        raise fail(f"the image list {list_path} names {len(names)} images for {num_cameras} cameras", source)
    fixed = option_image_size(image_size, source)
    if list_path is None and fixed is None:
        raise fail("no list.txt beside the bundle file or in its parent: give image_size", source)
    roots = [Path(images)] if images is not None else [list_path.parent] if list_path is not None else []

    cameras: list[Camera] = []
    sizes: list[tuple[int, int]] = []
    index_of: dict[int, int] = {}
    skipped = 0
    for i in range(num_cameras):
        where = f"camera {i} ({names[i]!r})"
        values = tokens.take(CAMERA_NUMBERS, where)
        f, k1, k2 = values[:3]
        if f == 0.0:
            skipped += 1
            continue
        width, height = _size(names[i], roots, fixed, source)
        cx, cy = conventions.principal_point_from_centre_offset(0.0, 0.0, width, height)
        dist, model = radial_tangential(k1, k2, 0.0, 0.0)
        R, t = conventions.cam_from_world_from_y_up(values[3:12].reshape(3, 3), values[12:15])
        cameras.append(camera_in(where, source, [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]], dist, model, width,
                                 height, R, t, names[i], source))
        index_of[i] = len(cameras) - 1
        sizes.append((width, height))
    if skipped:
        warn(f"{skipped} camera(s) with f = 0 (not reconstructed) skipped", source)
    return tokens, num_cameras, num_points, cameras, sizes, index_of


def read(probe: Probe, source: str, images=None, image_size=None) -> list[Camera]:
    """The reconstructed cameras of a bundle file (see the module docstring)."""
    return _parse(probe, source, images, image_size)[3]


def read_points(probe: Probe, source: str, images=None, image_size=None) -> tuple[list[Camera], SparsePoints]:
    """The cameras and the points of a bundle file, with the views that list each point and where (keypoints
    in OpenCV pixels). Observations in cameras that were not reconstructed are dropped."""
    tokens, num_cameras, num_points, cameras, sizes, index_of = _parse(probe, source, images, image_size)
    xyz = np.empty((num_points, 3))
    view_ptr = np.zeros(num_points + 1, dtype=np.int64)
    views: list[int] = []
    keypoints: list[np.ndarray] = []
    for p in range(num_points):
        where = f"point {p}"
        xyz[p] = tokens.take(POINT_NUMBERS, where)[:3]
        n = tokens.integer(f"the view count of {where}")
        entries = tokens.take(4 * n, f"the view list of {where}").reshape(n, 4)
        for camera, _key, x, y in entries:
            if camera != int(camera) or not 0 <= camera < num_cameras:
                raise fail(f"{where} lists camera {camera:g}, not one of the {num_cameras}", source)
            if int(camera) not in index_of:
                continue
            view = index_of[int(camera)]
            views.append(view)
            keypoints.append(conventions.pixels_from_centred_y_up([[x, y]], *sizes[view])[0])
        view_ptr[p + 1] = len(views)
    points = SparsePoints(xyz, view_ptr, np.array(views, dtype=np.int64),
                          np.array(keypoints, dtype=np.float64).reshape(-1, 2))
    return cameras, points
