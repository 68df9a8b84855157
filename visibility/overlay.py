"""The overlay picture: face colours over the photo (or over a shaded render of the mesh), face boundaries
darkened; and finding and loading the photo of a view.

Face colours are a hash of the face id (``face_colors_bgr``), so neighbouring faces differ and a face keeps
its colour in every view. Over a photo, hit pixels show the photo's luma beneath the colours; without one,
the mesh shaded by the cosine between its normals and the rays.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np

#: Image extensions of photos, and the ones dropped from the last component of a view name.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".exr", ".webp", ".ppm", ".pgm", ".jxl")

#: Opacity of the face colours in the overlay, over a photo and over the shaded render.
OVERLAY_ALPHA_PHOTO = 0.6
OVERLAY_ALPHA_SHADED = 0.55
#: Over a photo, hit pixels show the photo's luma dimmed to this share beneath the colours: a grey base
#: adds no hue, so the colours read as the faces' whatever the photo's own colours are.
OVERLAY_PHOTO_LUMA = 0.7
#: Pixels on a boundary between two faces (or a face and the background) are darkened to this share.
OVERLAY_EDGE_SHADE = 0.35

#: Grey of the shaded render where nothing is hit (BGR).
BACKGROUND_BGR = (40, 40, 40)


def face_colors_bgr(face_id: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 BGR colour per face id: an integer hash, so neighbouring ids differ; -1 gives 0.

    The hash (a 32-bit multiply-xorshift) is fixed: the same face has the same colour in every view.
    """
    x = np.asarray(face_id).astype(np.uint32)
    x = (x ^ (x >> np.uint32(16))) * np.uint32(0x7FEB352D)
    x = (x ^ (x >> np.uint32(15))) * np.uint32(0x846CA68B)
    x = x ^ (x >> np.uint32(16))
    rgb = np.stack([(x >> np.uint32(s)) & np.uint32(0xFF) for s in (0, 8, 16)], axis=-1).astype(np.uint8)
    # Keep colours away from black and white so they read over both a photo and the grey render.
    rgb = (40 + (rgb.astype(np.uint16) * 190) // 255).astype(np.uint8)
    return np.where((np.asarray(face_id) >= 0)[..., None], rgb, 0).astype(np.uint8)


def shaded_render(hits, camera, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR grey render: brightness from |cos| of the face normal against the viewing ray.

    With n the unit normal of the face hit, A its first vertex, C the camera centre and P the hit point,
    n . (P - C) = n . (A - C) for every P on the face, and |P - C| is the hit distance ``hits.t``: so
    cos = |n . (A - C)| / t, one dot product per visible face and one division per pixel, no ray traced
    again and nothing that depends on the camera model beyond its centre.
    """
    h, w = hits.face_id.shape
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BACKGROUND_BGR
    hit = hits.face_id >= 0
    if not hit.any():
        return img
    vis = np.asarray(hits.visible_faces, dtype=np.int64)
    tri = vertices[faces[vis]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    offset = np.abs(np.einsum("ij,ij->i", normal, tri[:, 0] - camera.center)) / np.where(length > 0, length, 1.0)
    lut = np.zeros(int(vis.max()) + 1 if len(vis) else 1, np.float64)
    lut[vis] = offset
    fid = hits.face_id[hit]
    t = np.asarray(hits.t)[hit]
    cos = np.clip(lut[fid] / np.where(t > 0, t, 1.0), 0.0, 1.0)
    grey = (60 + 190 * cos).astype(np.uint8)
    img[hit] = grey[:, None]
    return img


def face_boundaries(face_id: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose right or lower neighbour shows another face (or the background)."""
    edge = np.zeros(face_id.shape, bool)
    edge[:, :-1] |= face_id[:, :-1] != face_id[:, 1:]
    edge[:-1, :] |= face_id[:-1, :] != face_id[1:, :]
    return edge


def overlay_image(hits, base_bgr: np.ndarray, alpha: float, photo: bool = False) -> np.ndarray:
    """Face colours blended over ``base_bgr`` (H, W, 3) uint8 where a face is hit; elsewhere the base as it is.

    Over a photo (``photo=True``) the colours go over the photo's luma dimmed to ``OVERLAY_PHOTO_LUMA``:
    the base then adds grey only, so every hit pixel's hue is its face's (its chroma is ``alpha`` times
    the face colour's). Face boundaries are darkened to ``OVERLAY_EDGE_SHADE`` in both cases, so that
    neighbouring faces of similar colours stay apart.
    """
    out = base_bgr.copy()
    hit = hits.face_id >= 0
    if not hit.any():
        return out
    base = base_bgr[hit].astype(np.float32)
    if photo:
        luma = base @ np.array([0.114, 0.587, 0.299], np.float32)  # BGR weights of ITU-R BT.601
        base = np.repeat((OVERLAY_PHOTO_LUMA * luma)[:, None], 3, axis=1)
    col = face_colors_bgr(hits.face_id[hit]).astype(np.float32)
    blend = (1 - alpha) * base + alpha * col
    edge = face_boundaries(hits.face_id)[hit]
    blend[edge] *= OVERLAY_EDGE_SHADE
    out[hit] = np.clip(blend + 0.5, 0, 255).astype(np.uint8)
    return out


def load_photo(path, width: int, height: int) -> tuple[np.ndarray | None, str | None]:
    """The photo at ``path`` as (H, W, 3) BGR, resized when it is a uniformly scaled copy; else a reason.

    Returns
    -------
    image : (H, W, 3) uint8 or None
    problem : str or None
        Why the photo is not used (unreadable, other aspect ratio), for a warning.
    """
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None, "cannot read image"
    ih, iw = img.shape[:2]
    if (iw, ih) != (width, height):
        if abs(iw * height - ih * width) > max(iw, ih):  # not the same aspect ratio to a pixel
            return None, f"image is {iw}x{ih}, camera is {width}x{height}"
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    return img, None


def find_photo(images_dir, view_name: str | None) -> Path | None:
    """The file in ``images_dir`` for a view: its name as a relative path, then its last part, then the
    last part with any image extension. ``None`` when there is none."""
    if images_dir is None or not view_name:
        return None
    root = Path(images_dir)
    rel = [p for p in re.split(r"[/\\]+", view_name) if p not in ("", ".", "..")]
    if not rel:
        return None
    candidates = [root.joinpath(*rel), root / rel[-1]]
    stem = os.path.splitext(rel[-1])[0]
    candidates += [root / (stem + ext) for ext in IMAGE_EXTENSIONS + tuple(e.upper() for e in IMAGE_EXTENSIONS)]
    for c in candidates:
        if c.is_file():
            return c
    return None
