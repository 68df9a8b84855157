"""Per-view and across-view output files: masks, npz, face lists, overlays; safe names; atomic writes.

Every file is written to a temporary name in its own directory (``.<name>.tmp-<pid>``) and renamed over
the final name with ``os.replace``, so an interrupted run leaves either the old file, the new file, or a
stray temporary that the next run removes; never a half-written output under a final name.

Every file is a function of its inputs alone (no timestamps, no absolute paths), so a rerun, a resumed
run and a Dask run write the same bytes. ``.npz`` archives are written here rather than with
``np.savez``, whose zip entries carry the current time.
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from pathlib import Path

import cv2
import numpy as np

#: Files of one view, in the order they are written; ``DONE_NAME`` is written last and only then.
VIEW_FILES = ("mask.png", "hits.npz", "visible_faces.txt", "overlay.png")
DONE_NAME = "done.json"

#: Zip entry time of every archive written here (the earliest a zip can store): fixed so bytes repeat.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)

_TMP_RE = re.compile(r"^\..+\.tmp-\d+$")

#: Image extensions dropped from the last component of a view name.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".exr", ".webp", ".ppm", ".pgm", ".jxl")

#: Opacity of the face colours in ``overlay.png``, over a photo and over the shaded render.
OVERLAY_ALPHA_PHOTO = 0.45
OVERLAY_ALPHA_SHADED = 0.55

#: Grey of the shaded render where nothing is hit (BGR).
BACKGROUND_BGR = (40, 40, 40)


# ----------------------------------------------------------------------------------------- atomic writes
def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and ``os.replace``."""
    path = Path(path)
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path, obj) -> None:
    """JSON with sorted keys and a final newline, atomically."""
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True, allow_nan=False) + "\n")


def remove_stale_temporaries(directory) -> int:
    """Delete temporaries left in ``directory`` by an interrupted run; return how many."""
    n = 0
    directory = Path(directory)
    if not directory.is_dir():
        return 0
    for p in directory.iterdir():
        if _TMP_RE.match(p.name) and p.is_file():
            p.unlink(missing_ok=True)
            n += 1
    return n


# ------------------------------------------------------------------------------------------------ npz
def npz_bytes(arrays: dict, compress: bool = False) -> bytes:
    """A ``.npz`` archive (what ``np.load`` reads) with fixed entry times, so equal arrays give equal bytes.

    Parameters
    ----------
    arrays : dict of str to array_like
        Entry names (without ``.npy``) to arrays, written in the order given.
    compress : bool
        Deflate the entries (like ``np.savez_compressed``); stored otherwise (like ``np.savez``).
    """
    out = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(out, "w", compression=method, allowZip64=True) as zf:
        for name, value in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_TIME)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
    return out.getvalue()


def sparse_npz_bytes(matrix) -> bytes:
    """A CSR matrix as ``scipy.sparse.save_npz`` writes it (``load_npz`` reads it back), with fixed times."""
    import scipy.sparse as sp

    matrix = sp.csr_matrix(matrix) if not sp.issparse(matrix) or matrix.format != "csr" else matrix
    arrays = {"indices": matrix.indices, "indptr": matrix.indptr, "format": matrix.format.encode("ascii"),
              "shape": np.array(matrix.shape), "data": matrix.data}
    if isinstance(matrix, sp.sparray):
        arrays["_is_array"] = np.array(True)
    return npz_bytes(arrays, compress=True)


# ------------------------------------------------------------------------------------------ view names
def _clean_component(text: str) -> str:
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", text)
    return text.strip("._-")


def safe_view_names(names) -> list[str]:
    """Directory names for views, safe as one path component and unique.

    The rule, applied to each name (``None`` counts as empty):

    1. Split on ``/`` and ``\\``; drop empty, ``.`` and ``..`` parts and a drive (``C:``).
    2. Drop the leading directories that every view shares (``images/0001.jpg`` ... -> ``0001.jpg`` ...).
    3. Drop an image extension (``IMAGE_EXTENSIONS``, any case) from the last part.
    4. Join the parts with ``_``; every run of characters outside ``[A-Za-z0-9._-]`` becomes ``_``; leading
       and trailing ``.``, ``_``, ``-`` are stripped (so no name is ``..`` or hidden).
    5. An empty result becomes ``view_<index>``. A name already taken (case-insensitively) gets ``_2``,
       ``_3``, ... in view order.

    Examples
    --------
    >>> safe_view_names(["images/0001.jpg", "images/0002.jpg"])
    ['0001', '0002']
    >>> safe_view_names(["../../etc/passwd", "/abs/x.png", "a b\\\\c.JPG", None, "x", "X"])
    ['etc_passwd', 'abs_x', 'a_b_c', 'view_3', 'x', 'X_2']
    """
    names = list(names)
    split = []
    for name in names:
        parts = [p for p in re.split(r"[/\\]+", str(name) if name is not None else "") if p not in ("", ".", "..")]
        if parts and re.fullmatch(r"[A-Za-z]:", parts[0]):
            parts = parts[1:]
        split.append(parts)
    # Leading directories common to every name (never the last part of any name).
    common = 0
    if len(split) > 1 and all(len(p) > 1 for p in split):
        shortest = min(len(p) for p in split)
        while common < shortest - 1 and len({p[common] for p in split}) == 1:
            common += 1
    out, taken = [], set()
    for i, parts in enumerate(split):
        parts = parts[common:]
        if parts:
            last = parts[-1]
            stem, ext = os.path.splitext(last)
            if ext.lower() in IMAGE_EXTENSIONS and stem:
                parts = parts[:-1] + [stem]
        base = _clean_component("_".join(parts)) or f"view_{i}"
        name, k = base, 1
        while name.lower() in taken:
            k += 1
            name = f"{base}_{k}"
        taken.add(name.lower())
        out.append(name)
    return out


# --------------------------------------------------------------------------------------------- colours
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


def overlay_image(hits, base_bgr: np.ndarray, alpha: float) -> np.ndarray:
    """Face colours blended over ``base_bgr`` (H, W, 3) uint8 where a face is hit."""
    out = base_bgr.copy()
    hit = hits.face_id >= 0
    if hit.any():
        col = face_colors_bgr(hits.face_id[hit]).astype(np.float32)
        out[hit] = np.clip((1 - alpha) * base_bgr[hit].astype(np.float32) + alpha * col + 0.5, 0, 255
                           ).astype(np.uint8)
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


# ------------------------------------------------------------------------------------------ per view
def png_bytes(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_view(view_dir, hits, camera, vertices, faces, photo: np.ndarray | None = None) -> dict:
    """Write the per-view files of ``hits`` into ``view_dir`` (which must exist), each atomically.

    Files: ``mask.png`` (uint8, 255 where a face is hit), ``hits.npz`` (``face_id`` (H, W) int32,
    ``depth`` (H, W) float32, ``bary`` (H, W, 2) float32), ``visible_faces.txt`` (one face index per
    line, ascending), ``overlay.png`` (face colours over ``photo`` when given, else over a shaded render).

    Returns
    -------
    dict
        File name to size in bytes, for the done-marker.
    """
    view_dir = Path(view_dir)
    mask = np.where(hits.face_id >= 0, 255, 0).astype(np.uint8)
    if photo is not None:
        overlay = overlay_image(hits, photo, OVERLAY_ALPHA_PHOTO)
    else:
        overlay = overlay_image(hits, shaded_render(hits, camera, vertices, faces), OVERLAY_ALPHA_SHADED)
    payload = {
        "mask.png": png_bytes(mask),
        "hits.npz": npz_bytes({"face_id": hits.face_id, "depth": hits.depth, "bary": hits.bary}),
        "visible_faces.txt": "".join(f"{int(f)}\n" for f in hits.visible_faces).encode("ascii"),
        "overlay.png": png_bytes(overlay),
    }
    for name in VIEW_FILES:
        write_bytes_atomic(view_dir / name, payload[name])
    return {name: len(payload[name]) for name in VIEW_FILES}


def clear_view(view_dir) -> None:
    """Remove a view's done-marker, its files and stray temporaries, before the view is (re)computed."""
    view_dir = Path(view_dir)
    (view_dir / DONE_NAME).unlink(missing_ok=True)
    for name in VIEW_FILES:
        (view_dir / name).unlink(missing_ok=True)
    remove_stale_temporaries(view_dir)


def read_done(view_dir) -> dict | None:
    """The done-marker of a view when it is there, parses, and every file it lists has its recorded size."""
    view_dir = Path(view_dir)
    try:
        done = json.loads((view_dir / DONE_NAME).read_text())
        files = done["files"]
        for name in VIEW_FILES:
            if (view_dir / name).stat().st_size != files[name]:
                return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return done
