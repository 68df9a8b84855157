"""Pixel-centre and camera-axis conventions, converted at the border by one function each.

Inside this project:
- camera frame: OpenCV's, x right, y down, z forward;
- pose: ``X_cam = R @ X_world + t`` (R, t map world to camera);
- pixels: OpenCV's, (0, 0) is the *centre* of the top-left pixel.

COLMAP, OpenGL and the NeRF tools put the centre of the top-left pixel at (0.5, 0.5), and OpenGL / NeRF
cameras look down -z with y up. Readers and writers convert with the functions below and nothing else.
"""

from __future__ import annotations

import numpy as np

#: Offset from a corner-origin pixel convention (COLMAP, OpenGL, NeRF: top-left centre at (0.5, 0.5))
#: to OpenCV's (top-left centre at (0, 0)).
CORNER_TO_CENTER = -0.5

#: Flips the y and z axes: OpenCV camera axes <-> OpenGL camera axes (its own inverse).
OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])


def principal_point_from_corner_origin(cx: float, cy: float) -> tuple[float, float]:
    """Principal point in a (0.5, 0.5)-centred convention -> OpenCV's (0, 0)-centred one."""
    return cx + CORNER_TO_CENTER, cy + CORNER_TO_CENTER


def principal_point_to_corner_origin(cx: float, cy: float) -> tuple[float, float]:
    """Principal point in OpenCV's convention -> the (0.5, 0.5)-centred one (COLMAP, OpenGL)."""
    return cx - CORNER_TO_CENTER, cy - CORNER_TO_CENTER


def cam_from_world_from_opengl_c2w(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An OpenGL/NeRF camera-to-world 4x4 (camera looks down -z, y up) -> OpenCV (R, t), world to camera.

    >>> R, t = cam_from_world_from_opengl_c2w(np.eye(4))
    >>> R.tolist()
    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    c2w = np.asarray(c2w, dtype=np.float64)
    world_from_cam_cv = c2w[:3, :3] @ OPENGL_FROM_OPENCV
    R = world_from_cam_cv.T
    t = -R @ c2w[:3, 3]
    return R, t


def opengl_c2w_from_cam_from_world(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OpenCV (R, t), world to camera -> OpenGL/NeRF camera-to-world 4x4. Inverse of the function above."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    c2w = np.eye(4)
    c2w[:3, :3] = R.T @ OPENGL_FROM_OPENCV
    c2w[:3, 3] = -R.T @ t
    return c2w
