"""Per-view output files: safe names, atomic and deterministic writes, each encoding decoded back (an
independent reader where there is one), the sidecar, overlays."""

from __future__ import annotations

import io
import os
import zipfile

import cv2
import numpy as np
import pytest
import scipy.sparse as sp

from calib import Camera
from visibility import Scene, outputs
from visibility import overlay as ov
from visibility.hits import Hits


# ------------------------------------------------------------------------------------------ names
NASTY = ["../../etc/passwd", "/abs/path/x.png", "C:\\Users\\me\\img.JPG", "..", ".", "", None, "a/../b.jpg",
         "images/0001.jpg", "images/0001.png", "IMAGES/0001.jpg", "x y\tz", ".hidden", "-dash", "view",
         "VIEW", "view", "ünïcødé.png", "a//b", "frame.0001", "images\\0002.tif"]


def test_safe_names_are_one_safe_component_and_unique():
    names = outputs.safe_view_names(NASTY)
    assert len(names) == len(NASTY)
    assert len({n.lower() for n in names}) == len(names)
    for n in names:
        assert n and n not in (".", "..")
        assert "/" not in n and "\\" not in n and not os.path.isabs(n)
        assert not n.startswith(".") and not n.startswith("-")
        assert all(c.isalnum() or c in "._-" for c in n) and n.isascii()


def test_safe_names_of_real_sets():
    fox = [f"images/{i:04d}.jpg" for i in (1, 2, 10)]
    assert outputs.safe_view_names(fox) == ["0001", "0002", "0010"]
    # one view keeps its folder (nothing is shared "by every view" but itself)
    assert outputs.safe_view_names(["images/0001.jpg"]) == ["images_0001"]
    assert outputs.safe_view_names(["view_0", "view_1"]) == ["view_0", "view_1"]
    assert outputs.safe_view_names(["cam0", "cam0", "cam0"]) == ["cam0", "cam0_2", "cam0_3"]
    # an extension that is not an image's stays
    assert outputs.safe_view_names(["frame.0001"]) == ["frame.0001"]


def test_view_selection_keeps_full_run_names(calib_dir):
    from calib import load_cameras
    from visibility.batch import BatchError, make_views

    cams = load_cameras(calib_dir / "nerf_transforms_instant_ngp_fox.json")
    views = make_views(cams, ["images/0002.jpg", "0001"])
    assert [v.name for v in views] == ["0002", "0001"]
    assert [v.index for v in views] == [0, 1]
    with pytest.raises(BatchError, match="no view named 'nope'"):
        make_views(cams, ["nope"])


# ------------------------------------------------------------------------------------ atomic, npz
def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "f.txt"
    outputs.write_text_atomic(p, "one")
    outputs.write_text_atomic(p, "two")
    assert p.read_text() == "two"
    assert sorted(os.listdir(tmp_path)) == ["f.txt"]


def test_atomic_write_interrupted_keeps_old_file(tmp_path, monkeypatch):
    p = tmp_path / "f.txt"
    outputs.write_text_atomic(p, "old")

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(outputs.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        outputs.write_text_atomic(p, "new")
    monkeypatch.undo()
    assert p.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["f.txt"]


def test_stale_temporaries_are_removed(tmp_path):
    (tmp_path / ".mask.png.tmp-12345").write_bytes(b"half")
    (tmp_path / "keep.txt").write_text("x")
    (tmp_path / ".not-ours").write_text("x")
    assert outputs.remove_stale_temporaries(tmp_path) == 1
    assert sorted(os.listdir(tmp_path)) == [".not-ours", "keep.txt"]


def test_npz_bytes_loads_and_is_deterministic():
    rng = np.random.default_rng(0)
    arrays = {"face_id": rng.integers(-1, 100, (7, 5)).astype(np.int32),
              "depth": rng.random((7, 5)).astype(np.float32), "bary": rng.random((7, 5, 2)).astype(np.float32)}
    a = outputs.npz_bytes(arrays)
    assert a == outputs.npz_bytes({k: v.copy() for k, v in arrays.items()})
    with np.load(io.BytesIO(a)) as z:
        assert list(z.keys()) == ["face_id", "depth", "bary"]
        for k, v in arrays.items():
            assert z[k].dtype == v.dtype and np.array_equal(z[k], v)
    for info in zipfile.ZipFile(io.BytesIO(a)).infolist():
        assert info.date_time == (1980, 1, 1, 0, 0, 0)


def test_sparse_npz_matches_scipy_save_npz():
    m = sp.random(50, 7, density=0.2, format="csr", random_state=1, dtype=np.float64)
    m.data = np.round(m.data * 100).astype(np.int32)
    m = sp.csr_matrix(m, dtype=np.int32)
    loaded = sp.load_npz(io.BytesIO(outputs.sparse_npz_bytes(m)))
    assert loaded.format == "csr" and loaded.dtype == np.int32 and loaded.shape == (50, 7)
    assert (loaded != m).nnz == 0
    ref = io.BytesIO()
    sp.save_npz(ref, m)
    ref.seek(0)
    with np.load(ref) as zr, np.load(io.BytesIO(outputs.sparse_npz_bytes(m))) as zo:
        assert sorted(zr.keys()) == sorted(zo.keys())


# ---------------------------------------------------------------------------------------- colours
def test_face_colours_distinct_and_stable():
    ids = np.arange(2000)
    col = ov.face_colors_bgr(ids)
    assert col.shape == (2000, 3) and col.dtype == np.uint8
    assert len({tuple(c) for c in col}) >= 1990
    assert np.array_equal(ov.face_colors_bgr(ids[::-1])[::-1], col)
    assert np.all(ov.face_colors_bgr(np.array([-1])) == 0)
    # neighbours differ clearly
    assert np.all(np.abs(col[1:].astype(int) - col[:-1].astype(int)).sum(axis=1) > 0)


# -------------------------------------------------------------------------------------- one view
@pytest.fixture(scope="module")
def plane_view():
    """A camera 2 units above a 2x2 square of two triangles, looking straight down."""
    verts = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    cam = Camera([[40, 0, 31.5], [0, 40, 23.5], [0, 0, 1]], width=64, height=48,
                 R=np.diag([1.0, -1.0, -1.0]), t=[0, 0, 2.0])
    scene = Scene((verts, faces))
    return scene, cam, scene.cast(cam)


ALL = outputs.parse_outputs("all")


def test_write_view_files(tmp_path, plane_view):
    scene, cam, hits = plane_view
    options = outputs.OutputOptions(ALL)
    sizes = outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces, options=options)
    expected = {outputs.OUTPUTS[n] for n in ALL}
    assert set(sizes) == expected and sorted(os.listdir(tmp_path)) == sorted(expected)
    assert all((tmp_path / n).stat().st_size == size for n, size in sizes.items())
    mask = cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and mask.shape == (48, 64)
    assert set(np.unique(mask)) <= {0, 255}
    assert np.array_equal(mask == 255, hits.face_id >= 0)
    with np.load(tmp_path / "hits.npz") as z:
        assert sorted(z.keys()) == ["bary", "depth", "depth_kind", "face_id"]
        assert np.array_equal(z["face_id"], hits.face_id) and z["face_id"].dtype == np.int32
        assert np.array_equal(z["depth"], hits.depth) and z["depth"].dtype == np.float32
        assert np.array_equal(z["bary"], hits.bary) and z["bary"].shape == (48, 64, 2)
        assert str(z["depth_kind"]) == "z"
    with np.load(tmp_path / "bary.npz") as z:
        assert np.array_equal(z["bary"], hits.bary)
    faces, pixels = outputs.read_visible_faces(tmp_path / "visible_faces.txt")
    assert faces.tolist() == hits.visible_faces.tolist() == [0, 1]
    assert pixels.tolist() == hits.pixel_count.tolist() and pixels.sum() == (hits.face_id >= 0).sum()
    # float32 depth, every encoding, bit for bit
    tiff = cv2.imread(str(tmp_path / "depth.tiff"), cv2.IMREAD_UNCHANGED)
    assert tiff.dtype == np.float32 and np.array_equal(tiff, hits.depth)
    assert np.array_equal(np.load(tmp_path / "depth.npy"), hits.depth)
    ids = cv2.imread(str(tmp_path / "face_id.tiff"), cv2.IMREAD_UNCHANGED)
    assert ids.dtype == np.int32 and np.array_equal(ids, hits.face_id)
    overlay = cv2.imread(str(tmp_path / "overlay.jpg"))
    assert overlay.shape == (48, 64, 3)
    # JPEG: the background is the shaded render's grey to within its rounding
    assert np.abs(overlay[hits.face_id < 0].astype(int) - ov.BACKGROUND_BGR).mean() < 2
    # writing again gives the same bytes
    before = {n: (tmp_path / n).read_bytes() for n in sizes}
    outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces, options=options)
    assert before == {n: (tmp_path / n).read_bytes() for n in sizes}
    compressed = outputs.encode_view(hits, cam, scene.mesh.vertices, scene.mesh.faces,
                                     outputs.OutputOptions(ALL, compress=True))
    assert len(compressed["hits.npz"]) < sizes["hits.npz"]
    with np.load(io.BytesIO(compressed["hits.npz"])) as z:
        assert np.array_equal(z["depth"], hits.depth) and np.array_equal(z["face_id"], hits.face_id)


def test_int_rows_ascii_matches_python_formatting():
    rng = np.random.default_rng(5)
    a = np.concatenate([[0, 9, 10, 99, 100, 2**31 - 1], rng.integers(0, 10**7, 500)])
    b = np.concatenate([[0, 1, 0, 10, 5, 7], rng.integers(0, 10**3, 500)])
    assert outputs.int_rows_ascii([a, b]) == "".join(f"{x} {y}\n" for x, y in zip(a.tolist(), b.tolist())).encode()
    assert outputs.int_rows_ascii([a]) == "".join(f"{x}\n" for x in a.tolist()).encode()
    assert outputs.int_rows_ascii([np.zeros(0, int), np.zeros(0, int)]) == b""
    with pytest.raises(ValueError):
        outputs.int_rows_ascii([np.array([-1])])


def test_default_outputs_and_parsing():
    assert outputs.parse_outputs(None) == ("mask", "depth", "face_id", "visible_faces", "camera")
    assert "overlay" in outputs.parse_outputs(None, photos=True)
    assert outputs.parse_outputs("depth_npy") == ("depth_npy", "visible_faces", "camera")
    assert outputs.parse_outputs("default,hits") == ("mask", "depth", "face_id", "visible_faces", "hits", "camera")
    with pytest.raises(outputs.OutputError, match="unknown output 'dpeth'"):
        outputs.parse_outputs("mask,dpeth")
    with pytest.raises(outputs.OutputError, match="names no output"):
        outputs.parse_outputs(" , ")


def test_depth_exr_needs_the_codec():
    if outputs.exr_available():
        f = np.linspace(0.5, 70.0, 12, dtype=np.float32).reshape(3, 4)
        hits = Hits(np.zeros((3, 4), np.int32), f, np.zeros((3, 4, 2), np.float32), f.astype(float),
                    np.array([0]), np.array([12]))
        data = outputs.encode_view(hits, None, np.zeros((3, 3)), np.zeros((1, 3), np.int32),
                                   outputs.OutputOptions(("depth_exr",)))["depth.exr"]
        assert np.array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), f)
    else:
        with pytest.raises(outputs.OutputError, match="depth_exr: this OpenCV build .* has no OpenEXR codec"):
            outputs.parse_outputs("depth_exr")


def test_depth_png_scale_and_overflow_rule():
    """value = round(depth * scale); no hit, and hits outside [1, 65535] after rounding, are 0."""
    scale = 1000.0
    depth = np.array([[0.0, 0.0004, 0.0005001, 1.2344, 1.2346], [65.535, 65.5354, 65.5356, 100.0, 3e-7]],
                     np.float32)
    values, out_of_range = outputs.depth_png_values(depth, scale)
    expect = [[0, 0, 1, 1234, 1235], [65535, 65535, 0, 0, 0]]
    assert values.dtype == np.uint16 and values.tolist() == expect
    assert out_of_range == 4
    # through the PNG: decoded depth within half a step of the truth wherever it is nonzero
    png = outputs.png_bytes(values)
    back = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16 and np.array_equal(back, values)
    nz = back > 0
    assert np.all(np.abs(back[nz] / scale - depth[nz].astype(np.float64)) <= 0.5 / scale + 1e-9)


def test_face_id_png_decodes_through_an_independent_reader(tmp_path):
    """Encoded by OpenCV (BGR), read back by PIL (RGB), decoded by the README's formula."""
    from PIL import Image

    rng = np.random.default_rng(3)
    for n_faces in (1000, outputs.FACE_ID_RGB8_LIMIT - 1, outputs.FACE_ID_RGB8_LIMIT, 2**31 - 1):
        ids = rng.integers(-1, n_faces, (9, 11)).astype(np.int32)
        ids[0, 0], ids[0, 1], ids[0, 2] = -1, 0, n_faces - 1
        path = tmp_path / f"face_id_{n_faces}.png"
        path.write_bytes(outputs.png_bytes(outputs.face_id_rgb(ids, n_faces)))
        img = Image.open(path)
        rgb = np.array(img)
        if n_faces < outputs.FACE_ID_RGB8_LIMIT:
            assert img.mode == "RGB" and rgb.dtype == np.uint8
            r, g, b = (rgb[..., k].astype(np.int64) for k in range(3))
            assert np.array_equal(r * 65536 + g * 256 + b - 1, ids)   # the README's formula, by hand
        else:
            # PIL reads 16-bit RGB only down to 8 bits: read with OpenCV and reverse to RGB
            rgb = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[..., ::-1]
            assert rgb.dtype == np.uint16
        assert np.array_equal(outputs.decode_face_id_rgb(rgb), ids)


def test_camera_sidecar_describes_the_view(tmp_path, plane_view):
    import json

    scene, cam, hits = plane_view
    files = outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces, view_name="v")
    doc = json.loads((tmp_path / "camera.json").read_text())
    assert set(files) == {"mask.png", "depth.png", "face_id.png", "visible_faces.txt", "camera.json"}
    back = Camera(doc["K"], doc["dist"], doc["model"], doc["width"], doc["height"], doc["R"], doc["t"])
    assert np.array_equal(back.K, cam.K) and np.array_equal(back.R, cam.R) and np.array_equal(back.t, cam.t)
    assert doc["name"] == "v" and doc["depth"]["kind"] == "z" and doc["pixels_hit"] == (hits.face_id >= 0).sum()
    png = doc["depth"]["png"]
    values = cv2.imread(str(tmp_path / png["file"]), cv2.IMREAD_UNCHANGED)
    hit = hits.face_id >= 0
    assert np.all(values[~hit] == 0) and np.all(values[hit] > 0) and png["out_of_range_pixels"] == 0
    assert np.abs(values[hit] / png["scale"] - hits.depth[hit]).max() <= 0.5 / png["scale"] + 1e-6
    assert doc["face_id"]["png"]["bits_per_channel"] == 8
    ids = outputs.decode_face_id_rgb(cv2.imread(str(tmp_path / "face_id.png"), cv2.IMREAD_UNCHANGED)[..., ::-1])
    assert np.array_equal(ids, hits.face_id)


def test_depth_kind_is_honoured(tmp_path, plane_view):
    """A cast whose depth map holds ray distances says so in the sidecar and in hits.npz."""
    import json

    scene, cam, hits = plane_view
    ray = Hits(hits.face_id, np.where(hits.face_id >= 0, hits.t, 0).astype(np.float32), hits.bary, hits.t,
               hits.visible_faces, hits.pixel_count, {"depth_kind": "ray_distance"})
    outputs.write_view(tmp_path, ray, cam, scene.mesh.vertices, scene.mesh.faces,
                       options=outputs.OutputOptions(("depth", "hits", "camera", "visible_faces")))
    assert json.loads((tmp_path / "camera.json").read_text())["depth"]["kind"] == "ray_distance"
    with np.load(tmp_path / "hits.npz") as z:
        assert str(z["depth_kind"]) == "ray_distance" and np.array_equal(z["depth"], ray.depth)
    values = cv2.imread(str(tmp_path / "depth.png"), cv2.IMREAD_UNCHANGED)
    hit = hits.face_id >= 0
    assert np.abs(values[hit] / 1000.0 - hits.t[hit]).max() <= 0.5e-3 + 1e-6


def test_shaded_render_matches_direct_cosine(plane_view):
    scene, cam, hits = plane_view
    img = ov.shaded_render(hits, cam, scene.mesh.vertices, scene.mesh.faces)
    hit = hits.face_id >= 0
    _, d, _ = cam.pixel_rays()
    cos = np.abs(d[:, 2]).reshape(48, 64)  # plane normal is +z
    expect = (60 + 190 * cos).astype(np.uint8)
    assert np.abs(img[..., 0].astype(int) - expect.astype(int))[hit].max() <= 1


def test_overlay_over_photo_shows_face_colours_whatever_the_photo(plane_view):
    """Over a photo, a hit pixel's chroma is the face colour's alone (the photo adds grey), so faces read in
    their own colours over any photo; misses show the photo unchanged; face boundaries are darkened."""
    scene, cam, hits = plane_view
    rng = np.random.default_rng(0)
    photo = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)   # a colourful, busy photo
    overlay = ov.overlay_image(hits, photo, ov.OVERLAY_ALPHA_PHOTO, photo=True).astype(float)
    miss = hits.face_id < 0
    assert np.array_equal(overlay[miss], photo[miss])
    edge = ov.face_boundaries(hits.face_id)
    inner = ~miss & ~edge
    col = ov.face_colors_bgr(hits.face_id[inner]).astype(float)
    a = ov.OVERLAY_ALPHA_PHOTO
    chroma = lambda c: c - c.mean(axis=-1, keepdims=True)  # noqa: E731
    assert np.abs(chroma(overlay[inner]) - a * chroma(col)).max() <= 1.0
    luma = photo[inner].astype(float) @ [0.114, 0.587, 0.299]
    expect = (1 - a) * ov.OVERLAY_PHOTO_LUMA * luma[:, None] + a * col
    assert np.abs(overlay[inner] - expect).max() <= 1.0
    assert edge[~miss].any() and (overlay[edge & ~miss].mean() < overlay[inner].mean())


def test_find_and_load_photo(tmp_path):
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), np.zeros((24, 32, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "b.jpg"), np.zeros((48, 64, 3), np.uint8))
    assert ov.find_photo(tmp_path, "images/a.png") == tmp_path / "images" / "a.png"
    assert ov.find_photo(tmp_path, "elsewhere/b.jpg") == tmp_path / "b.jpg"
    assert ov.find_photo(tmp_path, "b") == tmp_path / "b.jpg"
    assert ov.find_photo(tmp_path, "c.png") is None
    assert ov.find_photo(None, "a.png") is None
    img, problem = ov.load_photo(tmp_path / "images" / "a.png", 64, 48)  # half size: scaled up
    assert problem is None and img.shape == (48, 64, 3)
    img, problem = ov.load_photo(tmp_path / "images" / "a.png", 48, 48)
    assert img is None and "32x24" in problem
    (tmp_path / "bad.png").write_bytes(b"not a png")
    assert ov.load_photo(tmp_path / "bad.png", 64, 48) == (None, "cannot read image")


def test_done_marker_checks_sizes(tmp_path, plane_view):
    scene, cam, hits = plane_view
    sizes = outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces,
                               options=outputs.OutputOptions(ALL))
    assert outputs.read_done(tmp_path) is None  # no marker yet
    outputs.write_json_atomic(tmp_path / outputs.DONE_NAME, {"files": sizes})
    assert outputs.read_done(tmp_path) == {"files": sizes}
    with open(tmp_path / "hits.npz", "r+b") as f:
        f.truncate(100)
    assert outputs.read_done(tmp_path) is None
    outputs.clear_view(tmp_path)
    assert os.listdir(tmp_path) == []


def test_empty_view_writes_valid_files(tmp_path):
    """A mesh entirely behind the camera: every file is written and empty where it should be."""
    verts = np.array([[0, 0, -5], [1, 0, -5], [0, 1, -5]], float)
    scene = Scene((verts, np.array([[0, 1, 2]])))
    cam = Camera([[40, 0, 15.5], [0, 40, 11.5], [0, 0, 1]], width=32, height=24)
    hits = scene.cast(cam)
    assert isinstance(hits, Hits)
    outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces, options=outputs.OutputOptions(ALL))
    assert (tmp_path / "visible_faces.txt").read_text() == ""
    assert outputs.read_visible_faces(tmp_path / "visible_faces.txt")[0].shape == (0,)
    assert not cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED).any()
    assert not cv2.imread(str(tmp_path / "depth.png"), cv2.IMREAD_UNCHANGED).any()
    assert np.all(outputs.decode_face_id_rgb(cv2.imread(str(tmp_path / "face_id.png"))[..., ::-1]) == -1)
