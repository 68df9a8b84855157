"""Faces seen between pixel centres: visible in the image, missed by every pixel ray.

A face smaller than a pixel, or a thin one, may lie between the pixel centres of a view with nothing in
front of it; ``Scene.cast`` reports only the faces some pixel centre sees. ``faces_between_pixels`` finds
the others with a test that does not depend on the resolution: for each face in the view's frustum that
no pixel centre sees, rays from the camera centre through sample points on the face, each accepted only
when

1. its closest hit (``Scene.cast_rays``: the BVH, exact, float64) is that face;
2. the hit point projects inside the image, ``-0.5 <= u < width - 0.5`` and the same for v (the pixel
   squares the image covers), and inside the camera's valid region (``Camera.project``'s own rule).

The accepted hit point is the face's certificate: the world point where a ray from the camera centre
first meets the face. Anyone can check it with one float64 ray (the tests do, against the brute force).

Samples. ``SAMPLE_WEIGHTS`` holds barycentric weights, every one of them at least ``SAMPLE_MIN_WEIGHT``:
the centroid, a point near each corner and a point near the middle of each edge. Being weights, they are
relative to the face's own size and shape, and they lie strictly inside the face (never on an edge, where
the closest-hit rule would be a tie with the neighbour). Tie rule: equal distances go to the smaller face
id, as everywhere in the engine; so of two coplanar copies of a face only the smaller id is ever added.

Conservative in the right direction: a face is added only with a certificate, so every added face is truly
visible (up to the kernel's float64 rounding at its sample point, a 1e-16 relative effect far inside the
face); a visible face whose visible part misses all seven samples is not added. Faces are taken from
``frustum.cull_faces`` (conservative) for cameras on the plane z = 1, and all faces for wider ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

#: Barycentric weights (w_A, w_B, w_C) of the sample points on each face, in the order they are tried.
SAMPLE_MIN_WEIGHT = 0.1
SAMPLE_WEIGHTS = np.array([
    [1 / 3, 1 / 3, 1 / 3],
    [1 - 2 * SAMPLE_MIN_WEIGHT, SAMPLE_MIN_WEIGHT, SAMPLE_MIN_WEIGHT],
    [SAMPLE_MIN_WEIGHT, 1 - 2 * SAMPLE_MIN_WEIGHT, SAMPLE_MIN_WEIGHT],
    [SAMPLE_MIN_WEIGHT, SAMPLE_MIN_WEIGHT, 1 - 2 * SAMPLE_MIN_WEIGHT],
    [(1 - SAMPLE_MIN_WEIGHT) / 2, (1 - SAMPLE_MIN_WEIGHT) / 2, SAMPLE_MIN_WEIGHT],
    [SAMPLE_MIN_WEIGHT, (1 - SAMPLE_MIN_WEIGHT) / 2, (1 - SAMPLE_MIN_WEIGHT) / 2],
    [(1 - SAMPLE_MIN_WEIGHT) / 2, SAMPLE_MIN_WEIGHT, (1 - SAMPLE_MIN_WEIGHT) / 2],
])

#: The image's border for culling a distorted view: its undistorted extent, from every border pixel.
_BORDER_PAD_PX = 1.0


@dataclass
class FacesBetween:
    """Faces of one view seen only between pixel centres.

    Attributes
    ----------
    face_id : (M,) int64
        Ascending; none of them is in ``Hits.visible_faces``.
    point : (M, 3) float64
        Certificate: the world point where the ray from the camera centre first hits the face.
    pixel : (M, 2) float64
        Where ``point`` projects (OpenCV pixel convention).
    t : (M,) float64
        Distance from the camera centre to ``point``.
    stats : dict
        ``candidates`` (faces tested), ``rays``, ``seconds``.
    """

    face_id: np.ndarray
    point: np.ndarray
    pixel: np.ndarray
    t: np.ndarray
    stats: dict = field(default_factory=dict)


def _in_image(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    u, v = pixels[:, 0], pixels[:, 1]
    return (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def _view_candidates(scene, camera) -> np.ndarray:
    """(M,) int64 faces that may lie in the view: ``cull_faces`` for planar cameras (by the scene's face
    groups when it has them), all faces otherwise."""
    from .accel.frustum import cull_faces
    from .accel.views import pinhole_rect

    mesh = scene.mesh
    if not camera.is_planar:
        return np.flatnonzero(scene.face_ok)
    if camera.has_distortion:
        w, h = camera.width, camera.height
        u = np.arange(-0.5, w, 1.0)
        v = np.arange(-0.5, h, 1.0)
        border = np.concatenate([np.stack([u, np.full_like(u, -0.5)], 1), np.stack([u, np.full_like(u, h - 0.5)], 1),
                                 np.stack([np.full_like(v, -0.5), v], 1), np.stack([np.full_like(v, w - 0.5), v], 1)])
        xy, ok = camera.undistorted_normalized(border)
        if not ok.any():
            return np.flatnonzero(scene.face_ok)
        uv = camera.pixel_from_normalized(xy[ok])
        lo, hi = uv.min(axis=0) - _BORDER_PAD_PX, uv.max(axis=0) + _BORDER_PAD_PX
        rect = np.array([min(lo[0], -0.5), max(hi[0], w - 0.5), min(lo[1], -0.5), max(hi[1], h - 0.5)])
    else:
        rect = pinhole_rect(camera.width, camera.height)
        rect = rect + np.array([-0.5, 0.5, -0.5, 0.5])  # the pixel squares, not only their centres
    cand = cull_faces(mesh.vertices, np.ascontiguousarray(camera.center, dtype=np.float64), mesh.faces,
                      np.ascontiguousarray(scene.face_ok), np.ascontiguousarray(camera.R, dtype=np.float64),
                      camera.fx, camera.skew, camera.cx, camera.fy, camera.cy, np.ascontiguousarray(rect),
                      groups=scene.face_groups)
    return np.asarray(cand, dtype=np.int64)


def faces_between_pixels(scene, camera, hits, backface: str | None = None) -> FacesBetween:
    """The faces of ``camera``'s view that no pixel centre of ``hits`` sees but a ray from the camera
    centre does, inside the image; each with its certificate.

    Parameters
    ----------
    scene : visibility.Scene
    camera : calib.Camera
    hits : Hits
        ``scene.cast(camera, backface)``.
    backface : {"count", "cull"}, optional
        As for the cast; the scene's default when omitted.

    Returns
    -------
    FacesBetween
    """
    t0 = time.perf_counter()
    mesh = scene.mesh
    cand = _view_candidates(scene, camera)
    seen = np.zeros(mesh.n_faces, bool)
    seen[np.asarray(hits.visible_faces, dtype=np.int64)] = True
    cand = cand[~seen[cand]]
    n_cand = len(cand)
    center = np.asarray(camera.center, dtype=np.float64)
    tri = mesh.vertices[mesh.faces[cand]]                                  # (M, 3, 3)
    # sample points relative to the camera centre, in float64: (M, S, 3)
    rel = tri - center
    points = np.einsum("sk,mkj->msj", SAMPLE_WEIGHTS, rel)
    flat = points.reshape(-1, 3)
    pix, ok = camera.project(flat + center)
    ok &= _in_image(np.where(np.isfinite(pix), pix, -1.0), camera.width, camera.height)
    rows = np.flatnonzero(ok)
    n_rays = len(rows)
    face_of_row = np.repeat(cand, len(SAMPLE_WEIGHTS))[rows]
    found = np.zeros(0, np.int64)
    point = np.zeros((0, 3))
    pixel = np.zeros((0, 2))
    dist = np.zeros(0)
    if n_rays:
        rays = scene.cast_rays(np.broadcast_to(center, (n_rays, 3)), flat[rows], backface=backface)
        hit_point = center + (flat[rows] / np.linalg.norm(flat[rows], axis=1)[:, None]) * np.where(
            np.isfinite(rays.t), rays.t, 0.0)[:, None]
        accept = rays.face_id == face_of_row
        if accept.any():
            hp_pix, hp_ok = camera.project(hit_point[accept])
            good = hp_ok & _in_image(np.where(np.isfinite(hp_pix), hp_pix, -1.0), camera.width, camera.height)
            idx = np.flatnonzero(accept)[good]
            # the first accepted sample of each face (rows are in face, then sample order)
            faces_acc = face_of_row[idx]
            first = np.ones(len(idx), bool)
            first[1:] = faces_acc[1:] != faces_acc[:-1]
            idx = idx[first]
            order = np.argsort(face_of_row[idx], kind="stable")
            idx = idx[order]
            found = face_of_row[idx].astype(np.int64)
            point = hit_point[idx]
            pixel = camera.project(point)[0]
            dist = rays.t[idx]
    stats = {"candidates": int(n_cand), "rays": int(n_rays), "faces_added": int(len(found)),
             "seconds": time.perf_counter() - t0}
    return FacesBetween(found, point, pixel, dist, stats)
