"""OpenMVS interface files (``scene.mvs``, the binary ``MVSI`` stream), versions 0 to 7.

One camera per calibrated image (an image with no pose, ``poseID`` = NO_ID, is skipped with a warning),
named after the image's file name as stored (relative to the folder of the ``.mvs``). ``read_points``
also returns the sparse point cloud with the images that see each point.

Layout (cdcseacave/openMVS, ``libs/MVS/Interface.h``, ``MVSI_PROJECT_VER`` 7; all little-endian, a
``std::vector`` or ``std::string`` is a uint64 count then its items):

- Header: ``"MVSI"``, uint32 version, uint32 reserved (version 0 files have no header).
- ``platforms``: name; ``cameras`` (name, bandName from version 4, uint32 width and height from version 1,
  K, R 3x3 and C 3 as float64, row-major); ``poses`` (R, C).
- ``images``: name, maskName from version 5, uint32 platformID, cameraID, poseID, ID from version 3, and
  from version 7 float32 minDepth, avgDepth, maxDepth and the view scores (6 x 4 bytes each).
- ``vertices``: float32 X and the views (uint32 imageID, float32 confidence); then ``verticesNormal``
  (3 x float32), ``verticesColor`` (3 x uint8); from version 1 the lines, their normals and colours; from
  version 2 a 4x4 float64 transform; from version 6 an oriented box (rotation 3x3, two corners).

Every count is checked against the bytes left before anything is allocated for it.

Conventions at this border:

- Poses: the platform pose's R maps world to camera and C is its centre; a camera's R, C are relative to
  its platform, so the image's pose is ``R = R_cam R_pose``, ``C = R_pose^T C_cam + C_pose`` (as
  ``Platform::GetPose``), and ``t = -R C``.
- K uses integer coordinates for pixel centres (OpenCV's convention): used as stored when the camera has a
  resolution. Without one K is normalised by max(width, height) and the size comes from the image file
  (option ``images``, default the folder of the ``.mvs``) or the ``image_size`` option; it is scaled back
  as OpenMVS's own ``Camera::GetK`` does: ``c = (c_n + 0.5) s - 0.5``, or the image centre when both
  c_n are 0. K carries no distortion (OpenMVS works on undistorted images): ``"pinhole"``.
- The stored ``transform`` (absolute from relative coordinates) is not applied: cameras and points are in
  the file's frame, the frame of the meshes OpenMVS writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import Camera
from ._common import ByteReader, Probe, camera_in, fail, float_array, option_image_size, photo_size, rotation, warn
from .sparse import SparsePoints

NAME = "openmvs"
DESCRIPTION = "OpenMVS .mvs interface file"
OPTIONS = ("images", "image_size")

MAGIC = b"MVSI"
NEWEST_VERSION = 7
#: ``NO_ID`` of Interface.h: an image with this poseID is not calibrated.
NO_ID = 0xFFFFFFFF

#: Smallest sizes in bytes of the serialised records, for checking counts against the bytes left.
_MIN_CAMERA = 8 + 2 * 72 + 24
_MIN_POSE = 72 + 24
_MIN_IMAGE = 8 + 12
_MIN_VERTEX = 12 + 8
_VIEW = np.dtype([("image", "<u4"), ("confidence", "<f4")])
_VIEW_SCORE = 24
_MIN_LINE = 24 + 8


def sniff(probe: Probe) -> bool:
    """A file that starts with ``MVSI``, or a binary ``.mvs`` file (version 0 had no header)."""
    if probe.is_dir:
        return False
    return probe.data[:4] == MAGIC or (probe.path.suffix.lower() == ".mvs" and probe.text is None)


class _Scene:
    def __init__(self):
        self.platforms: list[tuple[list, list]] = []
        self.images: list[tuple[str, int, int, int]] = []
        self.xyz = np.zeros((0, 3))
        self.view_ptr = np.zeros(1, dtype=np.int64)
        self.view_image = np.zeros(0, dtype=np.int64)


def _parse(data: bytes, source: str) -> tuple[_Scene, int]:
    buf = ByteReader(data, source, "OpenMVS interface file")
    version = 0
    if data[:4] == MAGIC:
        buf.read("4s")
        (version,) = buf.read("I")
        buf.read("I")
        if version > NEWEST_VERSION:
            raise fail(f"OpenMVS interface version {version} is newer than the newest known ({NEWEST_VERSION})",
                       source)
    scene = _Scene()
    for p in range(buf.count(8 + 16, "platforms")):
        buf.string(f"platform {p} name")
        cameras = []
        for c in range(buf.count(_MIN_CAMERA, f"cameras of platform {p}")):
            buf.string(f"camera {c} name")
            if version > 3:
                buf.string(f"camera {c} band name")
            width, height = buf.read("II") if version > 0 else (0, 0)
            K = buf.array("f8", 9).reshape(3, 3)
            R = buf.array("f8", 9).reshape(3, 3)
            C = buf.array("f8", 3)
            cameras.append((width, height, K, R, C))
        poses = []
        for _ in range(buf.count(_MIN_POSE, f"poses of platform {p}")):
            poses.append((buf.array("f8", 9).reshape(3, 3), buf.array("f8", 3)))
        scene.platforms.append((cameras, poses))
    for i in range(buf.count(_MIN_IMAGE, "images")):
        name = buf.string(f"image {i} name")
        if version > 4:
            buf.string(f"image {i} mask name")
        platform, camera, pose = buf.read("III")
        if version > 2:
            buf.read("I")
        if version > 6:
            buf.read("fff")
            scores = buf.count(_VIEW_SCORE, f"view scores of image {i}")
            buf.array("u1", scores * _VIEW_SCORE)
        scene.images.append((name, platform, camera, pose))
    n_vertices = buf.count(_MIN_VERTEX, "vertices")
    xyz = np.empty((n_vertices, 3))
    view_ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    views = []
    for v in range(n_vertices):
        xyz[v] = buf.array("f4", 3)
        n = buf.count(_VIEW.itemsize, f"views of vertex {v}")
        views.append(buf.array(_VIEW, n)["image"])
        view_ptr[v + 1] = view_ptr[v] + n
    scene.xyz, scene.view_ptr = xyz, view_ptr
    scene.view_image = np.concatenate(views).astype(np.int64) if views else np.zeros(0, dtype=np.int64)
    buf.array("u1", 12 * buf.count(12, "vertex normals"))
    buf.array("u1", 3 * buf.count(3, "vertex colours"))
    if version > 0:
        for k in range(buf.count(_MIN_LINE, "lines")):
            buf.array("f4", 6)
            buf.array(_VIEW, buf.count(_VIEW.itemsize, f"views of line {k}"))
        buf.array("u1", 12 * buf.count(12, "line normals"))
        buf.array("u1", 3 * buf.count(3, "line colours"))
        if version > 1:
            buf.array("f8", 16)
            if version > 5:
                buf.array("f8", 9 + 6)
    if buf.left:
        raise fail(f"not an OpenMVS interface file of version {version} ({buf.left} bytes after the last "
                   f"record)", source)
    return scene, version


def _full_K(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """A K normalised by max(width, height) scaled to pixels, as OpenMVS's ``Camera::GetK``."""
    s = float(max(width, height))
    full = np.eye(3)
    full[0, 0], full[0, 1], full[1, 1] = K[0, 0] * s, K[0, 1] * s, K[1, 1] * s
    if K[0, 2] != 0 or K[1, 2] != 0:
        full[0, 2], full[1, 2] = (K[0, 2] + 0.5) * s - 0.5, (K[1, 2] + 0.5) * s - 0.5
    else:
        full[0, 2], full[1, 2] = 0.5 * (width - 1), 0.5 * (height - 1)
    return full


def _cameras(scene: _Scene, probe: Probe, source: str, images, image_size):
    fixed = option_image_size(image_size, source)
    root = Path(images) if images is not None else probe.path.parent
    cameras: list[Camera] = []
    index_of: dict[int, int] = {}
    uncalibrated = 0
    for i, (name, platform_id, camera_id, pose_id) in enumerate(scene.images):
        where = f"image {i} ({name!r})"
        if pose_id == NO_ID:
            uncalibrated += 1
            continue
        if platform_id >= len(scene.platforms):
            raise fail(f"{where} refers to platform {platform_id}, the file has {len(scene.platforms)}", source)
        platform_cameras, poses = scene.platforms[platform_id]
        if camera_id >= len(platform_cameras) or pose_id >= len(poses):
            raise fail(f"{where} refers to camera {camera_id} and pose {pose_id} of platform {platform_id}, which has "
                       f"{len(platform_cameras)} cameras and {len(poses)} poses", source)
        width, height, K, R_cam, C_cam = platform_cameras[camera_id]
        R_pose, C_pose = poses[pose_id]
        if width > 0 and height > 0:
            K_pixels = K
        else:
            if fixed is None:
                photo = next((p for p in (root / name, root / Path(name).name) if p.is_file()), None)
                if photo is None:
                    raise fail(f"{where}: the camera's K is normalised and the image is not in {root} (give the "
                               f"folder of the images, or image_size)", source)
                width, height = photo_size(photo, source)
            else:
                width, height = fixed
            K_pixels = _full_K(K, width, height)
        float_array(np.concatenate([K_pixels.ravel(), R_cam.ravel(), C_cam, R_pose.ravel(), C_pose]), where, source)
        R_cam = rotation(R_cam, f"{where}, platform camera", source)
        R_pose = rotation(R_pose, f"{where}, platform pose", source)
        R = R_cam @ R_pose
        C = R_pose.T @ C_cam + C_pose
        cameras.append(camera_in(where, source, K_pixels, None, "pinhole", width, height, R, -R @ C, name, source))
        index_of[i] = len(cameras) - 1
    if uncalibrated:
        warn(f"{uncalibrated} image(s) without a pose (not calibrated) skipped", source)
    return cameras, index_of


def read(probe: Probe, source: str, images=None, image_size=None) -> list[Camera]:
    """One camera per calibrated image of an OpenMVS interface file (see the module docstring)."""
    scene, _ = _parse(probe.data, source)
    return _cameras(scene, probe, source, images, image_size)[0]


def read_points(probe: Probe, source: str, images=None, image_size=None) -> tuple[list[Camera], SparsePoints]:
    """The cameras and the sparse points, with the calibrated images that see each point (no keypoint
    positions: the interface stores none)."""
    scene, _ = _parse(probe.data, source)
    cameras, index_of = _cameras(scene, probe, source, images, image_size)
    if len(scene.view_image) and scene.view_image.max() >= len(scene.images):
        raise fail(f"a vertex lists image {int(scene.view_image.max())}, the file has {len(scene.images)}", source)
    lookup = np.full(len(scene.images), -1, dtype=np.int64)
    for image, view in index_of.items():
        lookup[image] = view
    view_index = lookup[scene.view_image]
    keep = view_index >= 0
    point_of_view = np.repeat(np.arange(len(scene.xyz)), np.diff(scene.view_ptr))
    counts = np.bincount(point_of_view[keep], minlength=len(scene.xyz))
    view_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return cameras, SparsePoints(scene.xyz, view_ptr, view_index[keep])
