"""Per-view output files: safe names, atomic and deterministic writes, the files' contents, overlays."""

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
    col = outputs.face_colors_bgr(ids)
    assert col.shape == (2000, 3) and col.dtype == np.uint8
    assert len({tuple(c) for c in col}) >= 1990
    assert np.array_equal(outputs.face_colors_bgr(ids[::-1])[::-1], col)
    assert np.all(outputs.face_colors_bgr(np.array([-1])) == 0)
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


def test_write_view_files(tmp_path, plane_view):
    scene, cam, hits = plane_view
    sizes = outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces)
    assert set(sizes) == set(outputs.VIEW_FILES)
    assert sorted(os.listdir(tmp_path)) == sorted(outputs.VIEW_FILES)
    mask = cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and mask.shape == (48, 64)
    assert set(np.unique(mask)) <= {0, 255}
    assert np.array_equal(mask == 255, hits.face_id >= 0)
    with np.load(tmp_path / "hits.npz") as z:
        assert sorted(z.keys()) == ["bary", "depth", "face_id"]
        assert np.array_equal(z["face_id"], hits.face_id) and z["face_id"].dtype == np.int32
        assert np.array_equal(z["depth"], hits.depth) and z["depth"].dtype == np.float32
        assert np.array_equal(z["bary"], hits.bary) and z["bary"].shape == (48, 64, 2)
    lines = (tmp_path / "visible_faces.txt").read_text().splitlines()
    assert [int(x) for x in lines] == sorted(int(x) for x in lines) == hits.visible_faces.tolist() == [0, 1]
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    assert overlay.shape == (48, 64, 3)
    assert np.all(overlay[hits.face_id < 0] == outputs.BACKGROUND_BGR)
    # writing again gives the same bytes
    before = {n: (tmp_path / n).read_bytes() for n in outputs.VIEW_FILES}
    outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces)
    assert before == {n: (tmp_path / n).read_bytes() for n in outputs.VIEW_FILES}


def test_shaded_render_matches_direct_cosine(plane_view):
    scene, cam, hits = plane_view
    img = outputs.shaded_render(hits, cam, scene.mesh.vertices, scene.mesh.faces)
    hit = hits.face_id >= 0
    _, d, _ = cam.pixel_rays()
    cos = np.abs(d[:, 2]).reshape(48, 64)  # plane normal is +z
    expect = (60 + 190 * cos).astype(np.uint8)
    assert np.abs(img[..., 0].astype(int) - expect.astype(int))[hit].max() <= 1


def test_overlay_over_photo(tmp_path, plane_view):
    scene, cam, hits = plane_view
    photo = np.full((48, 64, 3), (10, 200, 30), np.uint8)
    outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces, photo)
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    miss = hits.face_id < 0
    assert np.all(overlay[miss] == photo[miss])
    col = outputs.face_colors_bgr(hits.face_id[~miss]).astype(float)
    a = outputs.OVERLAY_ALPHA_PHOTO
    assert np.abs(overlay[~miss] - ((1 - a) * photo[~miss] + a * col)).max() <= 1


def test_find_and_load_photo(tmp_path):
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), np.zeros((24, 32, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "b.jpg"), np.zeros((48, 64, 3), np.uint8))
    assert outputs.find_photo(tmp_path, "images/a.png") == tmp_path / "images" / "a.png"
    assert outputs.find_photo(tmp_path, "elsewhere/b.jpg") == tmp_path / "b.jpg"
    assert outputs.find_photo(tmp_path, "b") == tmp_path / "b.jpg"
    assert outputs.find_photo(tmp_path, "c.png") is None
    assert outputs.find_photo(None, "a.png") is None
    img, problem = outputs.load_photo(tmp_path / "images" / "a.png", 64, 48)  # half size: scaled up
    assert problem is None and img.shape == (48, 64, 3)
    img, problem = outputs.load_photo(tmp_path / "images" / "a.png", 48, 48)
    assert img is None and "32x24" in problem
    (tmp_path / "bad.png").write_bytes(b"not a png")
    assert outputs.load_photo(tmp_path / "bad.png", 64, 48) == (None, "cannot read image")


def test_done_marker_checks_sizes(tmp_path, plane_view):
    scene, cam, hits = plane_view
    sizes = outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces)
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
    outputs.write_view(tmp_path, hits, cam, scene.mesh.vertices, scene.mesh.faces)
    assert (tmp_path / "visible_faces.txt").read_text() == ""
    assert not cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED).any()
