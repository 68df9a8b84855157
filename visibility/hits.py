"""The result types: per-image ``Hits`` and per-ray ``RayHits``; ``face_pixel_counts``, the visible faces
of a face-id image."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit


@dataclass
class RayHits:
    """Closest hits of arbitrary rays.

    Attributes
    ----------
    face_id : (N,) int32
        Index of the face hit, -1 on a miss.
    t : (N,) float64
        Distance along the unit direction to the hit, ``inf`` on a miss.
    u, v : (N,) float64
        Barycentric coordinates of the hit, P = (1-u-v) A + u B + v C; 0 on a miss.
    """

    face_id: np.ndarray
    t: np.ndarray
    u: np.ndarray
    v: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.face_id >= 0


@dataclass
class Hits:
    """What one camera sees, per pixel.

    Attributes
    ----------
    face_id : (H, W) int32
        Face seen at each pixel centre, -1 where nothing is hit.
    depth : (H, W) float32
        z along the optical axis (camera frame), 0 where nothing is hit; for a camera that sees past 90
        degrees (where z is no depth), the ray distance instead, at every pixel (``depth_kind``).
    bary : (H, W, 2) float32
        (u, v) of the hit on its face, P = (1-u-v) A + u B + v C; 0 where nothing is hit.
    t : (H, W) float64
        Distance from the camera centre along the ray, ``inf`` where nothing is hit.
    visible_faces : (F,) int64
        Sorted unique indices of the faces seen by at least one pixel.
    pixel_count : (F,) int64
        Pixels per face of ``visible_faces``.
    stats : dict
        Engine path, timings and counts of this cast.
    """

    face_id: np.ndarray
    depth: np.ndarray
    bary: np.ndarray
    t: np.ndarray
    visible_faces: np.ndarray
    pixel_count: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool, True where a face is hit."""
        return self.face_id >= 0

    @property
    def depth_kind(self) -> str:
        """What ``depth`` holds: ``"z"`` (along the optical axis) or ``"ray_distance"``."""
        return self.stats.get("depth_kind", "z")


# ------------------------------------------------------------------------------ visible faces
@njit(cache=True)
def _count_by_face(face_id, n_faces):
    counts = np.zeros(n_faces, np.int64)
    for p in range(face_id.shape[0]):
        f = face_id[p]
        if f >= 0:
            counts[f] += 1
    faces = np.nonzero(counts)[0]
    return faces.astype(np.int64), counts[faces]


#: Above this many faces per pixel, visible faces are counted by sorting the pixels' face ids rather than
#: by a count per face (which would cost more to clear and scan than the image has pixels).
COUNT_BY_SORT_FACES_PER_PIXEL = 4


def face_pixel_counts(face_id, n_faces):
    """Sorted visible face ids (int64) and their pixel counts from a flat face-id image."""
    if n_faces <= COUNT_BY_SORT_FACES_PER_PIXEL * face_id.shape[0]:
        return _count_by_face(face_id, n_faces)
    faces, counts = np.unique(face_id[face_id >= 0], return_counts=True)
    return faces.astype(np.int64), counts.astype(np.int64)
