"""Per-view and across-view output files: what each holds and how it is encoded; safe names; atomic writes.

The per-view files are chosen by name (``OUTPUTS``, the CLI's ``--outputs``); ``encode_view`` turns one
view's hits into the bytes of each, ``write_files`` writes them. Conventions of the encodings:

- ``depth.png``: 16-bit, ``value = round(depth * depth_scale)`` (``DEPTH_SCALE_DEFAULT`` = 1000: millimetres
  for a mesh in metres), 0 where nothing is hit. A hit whose value falls outside [1, 65535] (nearer than
  0.5 / scale, or farther than 65535.5 / scale) is written as 0 as well, so that 0 always means "no valid
  depth" and no stored value is ever wrong; the sidecar counts those pixels (``out_of_range_pixels``).
- ``face_id.png``: lossless RGB, ``value = face_id + 1`` (0 where nothing is hit), ``value = (R * base + G)
  * base + B`` with ``base = 256`` (8 bits a channel) for meshes of fewer than 2^24 - 1 faces, else 65536
  (16 bits a channel); ``decode_face_id_rgb`` inverts it.
- depth as float32 (``depth.tiff``, ``depth.exr``, ``depth.npy``): the engine's depth map as it is. Its kind
  (``Hits.stats["depth_kind"]``: ``"z"`` along the optical axis, or ``"ray_distance"`` for cameras that see
  past 90 degrees) is written in ``camera.json`` and in ``hits.npz``.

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
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .overlay import IMAGE_EXTENSIONS, OVERLAY_ALPHA_PHOTO, OVERLAY_ALPHA_SHADED, overlay_image, shaded_render

#: The per-view outputs by name (``--outputs``), each with its file.
OUTPUTS = {
    "mask": "mask.png",
    "depth": "depth.png",
    "depth_tiff": "depth.tiff",
    "depth_exr": "depth.exr",
    "depth_npy": "depth.npy",
    "face_id": "face_id.png",
    "face_id_tiff": "face_id.tiff",
    "visible_faces": "visible_faces.txt",
    "overlay": "overlay.jpg",
    "bary": "bary.npz",
    "hits": "hits.npz",
    "camera": "camera.json",
}
#: What a run writes unless told otherwise (``overlay`` joins them when photos are given).
DEFAULT_OUTPUTS = ("mask", "depth", "face_id", "visible_faces", "camera")
#: Written whatever ``--outputs`` says: the across-view files and resume read the face counts of
#: ``visible_faces.txt``, and ``camera.json`` makes each folder describe itself.
ALWAYS_OUTPUTS = ("visible_faces", "camera")
#: Written with ``faces_between_pixels``: the faces seen only between pixel centres and their certificates.
FACES_BETWEEN_NAME = "faces_between.csv"
#: Written last in a view's folder, and only then; lists every other file of the view with its size.
DONE_NAME = "done.json"

#: 16-bit depth: stored value per unit of depth (1000: millimetres for a mesh in metres).
DEPTH_SCALE_DEFAULT = 1000.0
#: The largest value a 16-bit PNG holds.
UINT16_MAX = 65535
#: Face-id PNGs hold ``face_id + 1`` in three channels: 8 bits each below this many faces, else 16 bits.
FACE_ID_RGB8_LIMIT = 2**24 - 1
#: PNG parameters: OpenCV's defaults. On a 1080x1920 fox frame (opencv-python 5.1) they encode the
#: face-id image in 29 ms (0.31 MB) and the depth in 20 ms (0.22 MB), against 87 ms and 54 ms at an
#: explicit zlib level 1 for the same sizes, and 67 ms / 47 ms for 6.2 / 4.2 MB uncompressed.
PNG_PARAMS = ()
#: JPEG quality of ``overlay.jpg``: a picture to look at, a tenth of the PNG of the same photo.
OVERLAY_JPEG_QUALITY = 90

#: Zip entry time of every archive written here (the earliest a zip can store): fixed so bytes repeat.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)

_TMP_RE = re.compile(r"^\..+\.tmp-\d+$")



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


def compact_json(obj) -> str:
    """JSON with sorted keys, one key a line, and every list of numbers on one line (matrix rows)."""
    text = json.dumps(obj, indent=1, sort_keys=True, allow_nan=False)
    return re.sub(r"\[\s*([-+0-9.eE,\s]*?)\s*\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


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


# ------------------------------------------------------------------------------------------ per view
class OutputError(ValueError):
    """An output that cannot be written as asked (an unknown name, a codec this OpenCV build lacks)."""


def parse_outputs(text: str | None, photos: bool = False) -> tuple[str, ...]:
    """The outputs a comma list names, ``ALWAYS_OUTPUTS`` added, in ``OUTPUTS`` order.

    ``None`` gives ``DEFAULT_OUTPUTS``, with ``overlay`` when ``photos``; ``all`` every output; the
    list may start with ``default,`` to add to the default set.

    Raises
    ------
    OutputError
        An unknown name (the message lists the known ones), or ``depth_exr`` without an EXR codec.
    """
    names: set[str] = set()
    items = ["default"] if text is None else [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise OutputError("--outputs names no output")
    for item in items:
        if item == "default":
            names.update(DEFAULT_OUTPUTS + (("overlay",) if photos else ()))
        elif item == "all":
            names.update(n for n in OUTPUTS if n != "depth_exr" or exr_available())
        elif item in OUTPUTS:
            names.add(item)
        else:
            raise OutputError(f"unknown output {item!r} (outputs: default, all, {', '.join(OUTPUTS)})")
    if "depth_exr" in names and not exr_available():
        raise OutputError(f"depth_exr: this OpenCV build ({cv2.__version__}) has no OpenEXR codec; "
                          "use depth_tiff or depth_npy for float32 depth")
    names.update(ALWAYS_OUTPUTS)
    return tuple(n for n in OUTPUTS if n in names)


def exr_available() -> bool:
    """Whether OpenCV can write EXR here. OpenCV keeps its OpenEXR codec off unless the environment has
    ``OPENCV_IO_ENABLE_OPENEXR`` (read when the codec is first used), so it is set for this process first;
    some builds (the opencv-python 5.x wheels) have no codec at all."""
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    return bool(cv2.haveImageWriter("depth.exr"))


def _encode(ext: str, image: np.ndarray, params=()) -> bytes:
    ok, buf = cv2.imencode(ext, image, list(params))
    if not ok:
        raise RuntimeError(f"{ext} encoding failed")
    return buf.tobytes()


def png_bytes(image: np.ndarray) -> bytes:
    return _encode(".png", image, PNG_PARAMS)


def depth_kind(hits) -> str:
    """What the depth map holds: ``"z"`` (along the optical axis) or ``"ray_distance"``; a missing key
    means ``"z"``."""
    return str(hits.stats.get("depth_kind", "z"))


def depth_png_values(depth: np.ndarray, scale: float) -> tuple[np.ndarray, int]:
    """(H, W) uint16 of ``round(depth * scale)``, 0 where nothing is hit or the value is outside [1, 65535].

    Returns
    -------
    values : (H, W) uint16
    out_of_range : int
        Hit pixels (depth > 0) written as 0 because their value is outside [1, 65535].
    """
    scaled = np.rint(depth.astype(np.float64) * scale)
    hit = depth > 0
    ok = hit & (scaled >= 1) & (scaled <= UINT16_MAX)
    return np.where(ok, scaled, 0).astype(np.uint16), int(np.count_nonzero(hit & ~ok))


def face_id_rgb(face_id: np.ndarray, n_faces: int) -> np.ndarray:
    """(H, W, 3) BGR image (OpenCV's channel order) of ``face_id + 1``: uint8 channels when ``n_faces`` is
    below ``FACE_ID_RGB8_LIMIT``, else uint16. ``decode_face_id_rgb`` inverts it."""
    if n_faces < FACE_ID_RGB8_LIMIT:
        # the three low bytes of the little-endian uint32 are B, G, R already
        value = (face_id.astype(np.int64) + 1).astype("<u4")
        return np.ascontiguousarray(value.view(np.uint8).reshape(*face_id.shape, 4)[..., :3])
    bits = 16
    value = face_id.astype(np.int64) + 1
    mask = (1 << bits) - 1
    return np.stack([value & mask, (value >> bits) & mask, (value >> (2 * bits)) & mask], axis=-1).astype(np.uint16)


def decode_face_id_rgb(image_rgb: np.ndarray) -> np.ndarray:
    """(H, W) int64 face ids (-1: no hit) of a ``face_id.png`` read as **RGB** (PIL, imageio; OpenCV's
    ``imread`` gives BGR: reverse its last axis first). ``face_id = (R * base + G) * base + B - 1``,
    ``base = 256`` for 8-bit images, 65536 for 16-bit ones."""
    base = 256 if image_rgb.dtype == np.uint8 else 65536
    c = image_rgb.astype(np.int64)
    return (c[..., 0] * base + c[..., 1]) * base + c[..., 2] - 1


def int_rows_ascii(columns) -> bytes:
    """Rows of non-negative integers as ASCII, one row a line, columns apart by a space (what
    ``"".join(f"{a} {b}\\n" ...)`` gives, made with array operations: ~20x faster on 10^5 rows).

    Parameters
    ----------
    columns : sequence of (N,) int
        Non-negative values, the same length each.
    """
    columns = [np.asarray(c, dtype=np.int64) for c in columns]
    n = len(columns[0]) if columns else 0
    if n == 0:
        return b""
    pieces = []
    for k, col in enumerate(columns):
        if col.min() < 0:
            raise ValueError("int_rows_ascii writes non-negative integers only")
        width = len(str(int(col.max())))
        powers = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
        chars = ((col[:, None] // powers) % 10 + ord("0")).astype(np.uint8)
        leading = col[:, None] < powers
        leading[:, -1] = False  # 0 is written "0"
        chars[leading] = 0      # dropped below
        pieces += [chars, np.full((n, 1), ord("\n") if k == len(columns) - 1 else ord(" "), np.uint8)]
    flat = np.concatenate(pieces, axis=1).ravel()
    return flat[flat != 0].tobytes()


def visible_faces_text(faces: np.ndarray, counts: np.ndarray, between=None) -> str:
    """``visible_faces.txt``: one ``face_id pixels`` line per visible face, ascending; a face seen only
    between pixel centres (``between``, a ``FacesBetween``) has 0 pixels."""
    faces = np.asarray(faces, np.int64)
    counts = np.asarray(counts, np.int64)
    if between is not None and len(between.face_id):
        faces = np.concatenate([faces, between.face_id])
        counts = np.concatenate([counts, np.zeros(len(between.face_id), np.int64)])
        order = np.argsort(faces, kind="stable")
        faces, counts = faces[order], counts[order]
    return int_rows_ascii([faces, counts]).decode("ascii")


def read_visible_faces(path) -> tuple[np.ndarray, np.ndarray]:
    """(faces (k,) int64, pixels (k,) int64) of a ``visible_faces.txt``."""
    numbers = np.array(Path(path).read_text().split(), dtype=np.int64)
    if numbers.size % 2:
        raise ValueError(f"{path}: expected 'face_id pixels' lines")
    return numbers[0::2].copy(), numbers[1::2].copy()


def faces_between_text(between) -> str:
    """``faces_between.csv``: per face seen only between pixel centres, its certificate (the world point
    where a ray from the camera centre first hits it) and where that point lands in the image."""
    lines = ["face_id,x,y,z,u,v\n"]
    for f, p, uv in zip(between.face_id.tolist(), between.point.tolist(), between.pixel.tolist()):
        lines.append(f"{f},{p[0]!r},{p[1]!r},{p[2]!r},{uv[0]!r},{uv[1]!r}\n")
    return "".join(lines)


def camera_sidecar(camera, hits, view_name: str | None, outputs: tuple, depth_scale: float,
                   n_faces: int, depth_out_of_range: int | None) -> dict:
    """``camera.json``: the view's camera exactly (floats through ``repr``) and how its files encode."""
    K = camera.K
    doc = {
        "name": view_name, "source_name": camera.name, "model": camera.model,
        "width": camera.width, "height": camera.height,
        "K": K.tolist(), "dist": camera.dist.tolist(), "R": camera.R.tolist(), "t": camera.t.tolist(),
        "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
        "center": camera.center.tolist(),
        "conventions": "OpenCV camera axes (x right, y down, z forward); X_cam = R @ X_world + t; pixel (0, 0) "
                       "is the centre of the top-left pixel",
        "depth": {"kind": depth_kind(hits), "no_hit": 0.0},
        "pixels_hit": int(np.count_nonzero(hits.face_id >= 0)),
    }
    if "depth" in outputs:
        doc["depth"]["png"] = {"file": OUTPUTS["depth"], "scale": depth_scale, "decode": "depth = value / scale",
                               "zero": "no hit, or a depth outside [1, 65535] / scale",
                               "out_of_range_pixels": depth_out_of_range}
    if "face_id" in outputs:
        bits = 8 if n_faces < FACE_ID_RGB8_LIMIT else 16
        doc["face_id"] = {"png": {"file": OUTPUTS["face_id"], "bits_per_channel": bits,
                                  "decode": f"face_id = (R * {1 << bits} + G) * {1 << bits} + B - 1",
                                  "no_hit": -1}}
    return doc


@dataclass(frozen=True)
class OutputOptions:
    """Which per-view files to write and how (see ``OUTPUTS``).

    Attributes
    ----------
    outputs : tuple of str
        Names of ``OUTPUTS`` (``parse_outputs``).
    depth_scale : float
        Stored value per unit of depth in ``depth.png``.
    compress : bool
        Deflate ``hits.npz`` and ``bary.npz``.
    """

    outputs: tuple = tuple(n for n in OUTPUTS if n in DEFAULT_OUTPUTS)
    depth_scale: float = DEPTH_SCALE_DEFAULT
    compress: bool = False

    def record(self) -> dict:
        return {"outputs": list(self.outputs), "depth_scale": self.depth_scale, "compress": self.compress}


def encode_view(hits, camera, vertices, faces, options: OutputOptions = OutputOptions(), photo=None,
                between=None, view_name: str | None = None) -> dict:
    """The bytes of each per-view file ``options`` asks for (file name to bytes, in ``OUTPUTS`` order).

    Parameters
    ----------
    hits : Hits
    camera : calib.Camera
    vertices : (V, 3) float64
    faces : (F, 3) int32
    options : OutputOptions
    photo : (H, W, 3) uint8, optional
        The view's photo, for the overlay (a shaded render of the hits otherwise).
    between : FacesBetween, optional
        Faces seen only between pixel centres (``visibility.between``): listed in ``visible_faces.txt``
        with 0 pixels, their certificates in ``faces_between.csv``.
    view_name : str, optional
        Recorded in ``camera.json``.
    """
    wanted = set(options.outputs)
    out: dict = {}
    depth_out_of_range = None
    for name in OUTPUTS:
        if name not in wanted:
            continue
        file = OUTPUTS[name]
        if name == "mask":
            out[file] = png_bytes((hits.face_id >= 0).view(np.uint8) * np.uint8(255))
        elif name == "depth":
            values, depth_out_of_range = depth_png_values(hits.depth, options.depth_scale)
            out[file] = png_bytes(values)
        elif name == "depth_tiff":
            out[file] = _encode(".tiff", np.ascontiguousarray(hits.depth, np.float32))
        elif name == "depth_exr":
            exr_available()
            out[file] = _encode(".exr", np.ascontiguousarray(hits.depth, np.float32),
                                (cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT))
        elif name == "depth_npy":
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(hits.depth, np.float32), allow_pickle=False)
            out[file] = buf.getvalue()
        elif name == "face_id":
            out[file] = png_bytes(face_id_rgb(hits.face_id, len(faces)))
        elif name == "face_id_tiff":
            out[file] = _encode(".tiff", np.ascontiguousarray(hits.face_id, np.int32))
        elif name == "visible_faces":
            out[file] = visible_faces_text(hits.visible_faces, hits.pixel_count, between).encode("ascii")
            if between is not None:
                out[FACES_BETWEEN_NAME] = faces_between_text(between).encode("ascii")
        elif name == "overlay":
            if photo is not None:
                image = overlay_image(hits, photo, OVERLAY_ALPHA_PHOTO, photo=True)
            else:
                image = overlay_image(hits, shaded_render(hits, camera, vertices, faces), OVERLAY_ALPHA_SHADED)
            out[file] = _encode(".jpg", image, (cv2.IMWRITE_JPEG_QUALITY, OVERLAY_JPEG_QUALITY))
        elif name == "bary":
            out[file] = npz_bytes({"bary": hits.bary}, compress=options.compress)
        elif name == "hits":
            out[file] = npz_bytes({"face_id": hits.face_id, "depth": hits.depth, "bary": hits.bary,
                                   "depth_kind": np.array(depth_kind(hits))}, compress=options.compress)
        elif name == "camera":
            pass  # last: it records what the depth encoding left out of range
    if "camera" in wanted:
        doc = camera_sidecar(camera, hits, view_name, options.outputs, options.depth_scale, len(faces),
                             depth_out_of_range)
        out[OUTPUTS["camera"]] = compact_json(doc).encode()
    return out


def write_files(view_dir, payload: dict) -> dict:
    """Write each file of ``payload`` (name to bytes) into ``view_dir`` atomically; return name to size."""
    view_dir = Path(view_dir)
    for name, data in payload.items():
        write_bytes_atomic(view_dir / name, data)
    return {name: len(data) for name, data in payload.items()}


def write_view(view_dir, hits, camera, vertices, faces, photo: np.ndarray | None = None,
               options: OutputOptions = OutputOptions(), between=None, view_name: str | None = None) -> dict:
    """Encode and write the per-view files of ``hits`` into ``view_dir`` (which must exist), each
    atomically (``encode_view``, ``write_files``).

    Returns
    -------
    dict
        File name to size in bytes, for the done-marker.
    """
    return write_files(view_dir, encode_view(hits, camera, vertices, faces, options, photo, between, view_name))


#: Every file name a view may hold (its done-marker aside), for clearing a view before it is recomputed.
VIEW_FILE_NAMES = tuple(OUTPUTS.values()) + (FACES_BETWEEN_NAME,)


def clear_view(view_dir) -> None:
    """Remove a view's done-marker, its files and stray temporaries, before the view is (re)computed."""
    view_dir = Path(view_dir)
    (view_dir / DONE_NAME).unlink(missing_ok=True)
    for name in VIEW_FILE_NAMES:
        (view_dir / name).unlink(missing_ok=True)
    remove_stale_temporaries(view_dir)


def read_done(view_dir) -> dict | None:
    """The done-marker of a view when it is there, parses, and every file it lists has its recorded size."""
    view_dir = Path(view_dir)
    try:
        done = json.loads((view_dir / DONE_NAME).read_text())
        files = done["files"]
        if not isinstance(files, dict) or OUTPUTS["visible_faces"] not in files:
            return None
        for name, size in files.items():
            if (view_dir / name).stat().st_size != size:
                return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return done
