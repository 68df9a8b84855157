"""The ``visibility`` command: the built-in default, ``cameras``, placing intrinsics-only calibrations with
``--poses`` / ``--look-at``, photos for overlays, and one-line errors with exit status 2 for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib import Camera, load_cameras
from visibility import demo, outputs
from visibility import overlay as ov
from visibility.cli import ROUNDTRIP_STEP, main
from visibility.poses import PosesError, look_at_pose, place_cameras, read_poses


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("visibility: error: ") and "Traceback" not in err
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.fixture(scope="module")
def demo_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "demo.ply"
    demo.demo_mesh().export(path)
    return path


# --------------------------------------------------------------------------------- built-in default
def test_default_run_from_a_fresh_directory(tmp_path):
    """`visibility run` with no arguments: the console script, the shipped calibration, the demo scene."""
    exe = Path(sys.executable).with_name("visibility")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "visibility"]
    res = subprocess.run(cmd + ["run"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "visibility_out"
    summary = json.loads((out / "summary.json").read_text())
    names = json.loads((out / "views.json").read_text())
    assert len(names) == 7 and "front_wide" in names
    assert summary["mesh"]["source"] == demo.DEMO_MESH_NAME and summary["mesh"]["faces"] > 40000
    paths = {v["name"]: v["engine_path"] for v in summary["views"]}
    assert paths["front_wide"] != paths["front"]  # the distorted view takes the distorted path
    for v in summary["views"]:
        assert v["pixels_hit"] > 10000 and v["visible_faces"] > 1000
        files = sorted(p.name for p in (out / v["name"]).iterdir())
        assert files == sorted(["camera.json", "depth.png", "face_id.png", "mask.png", "visible_faces.txt",
                                outputs.DONE_NAME])
    for f in ("visibility.npz", "views.json", "best_view.npz", "visible_mesh.ply", "unseen_faces.txt",
              "coverage.ply", "summary.png"):
        assert (out / f).is_file()
    assert "views" in res.stderr  # the progress bar
    assert "7 views" in res.stdout


def test_demo_occludes(tmp_path, capsys):
    """The torus stands between the front camera and the sphere: the front view sees fewer sphere faces
    than the top view, and some sphere faces (its underside) no view sees."""
    code, _, _ = run_cli(capsys, "run", "--out", tmp_path, "--quiet", "--views", "front", "top", "--scale", 0.5)
    assert code == 0
    sphere = np.arange(7200, 7200 + 20480)  # ground grid first, then the icosphere
    seen = {n: outputs.read_visible_faces(tmp_path / n / "visible_faces.txt")[0] for n in ("front", "top")}
    assert 0 < np.isin(sphere, seen["front"]).sum() < np.isin(sphere, seen["top"]).sum()
    unseen = np.loadtxt(tmp_path / "unseen_faces.txt", dtype=int)
    assert np.isin(sphere, unseen).sum() > 0


def test_shipped_calibration_is_what_demo_writes():
    assert demo.DEMO_CALIBRATION.read_text() == demo.demo_calibration_text()
    cams = demo.demo_cameras()
    assert len(cams) == 7 and sum(c.model == "opencv" for c in cams) == 1
    # upright images: the world up (z) points up in every side view
    for c in cams:
        if c.name != "images/top.png":
            (u, v), = c.project(c.center + 5 * c.R[2] + [0, 0, 0])[0]
            (u2, v2), = c.project(c.center + 5 * c.R[2] + [0, 0, 1])[0]
            assert v2 < v


def test_look_at_pose_is_upright():
    R, t = look_at_pose([0, -10, 0], [0, 0, 0])
    cam = Camera([[100, 0, 49.5], [0, 100, 49.5], [0, 0, 1]], width=100, height=100, R=R, t=t)
    (pix, front) = cam.project(np.array([[0, 0, 1.0], [1, 0, 0.0]]))
    assert front.all()
    assert pix[0, 1] < 49.5 and pix[1, 0] > 49.5  # up is up, +x is right


# ------------------------------------------------------------------------------------------ cameras
def test_cameras_lists_every_camera(calib_dir, capsys):
    for path in sorted(calib_dir.iterdir()):
        if path.suffix not in (".json", ".yml", ".yaml"):
            continue
        cams = load_cameras(path)
        code, out, err = run_cli(capsys, "cameras", path)
        assert code == 0, err
        lines = out.strip().splitlines()
        assert len(lines) == len(cams)
        for cam, line in zip(cams, lines):
            assert line.startswith(cam.name) and f"{cam.width}x{cam.height}" in line and cam.model in line
            assert f"step {ROUNDTRIP_STEP}" in line
            err_px = float(line.split("roundtrip_max=")[1].split("px")[0])
            assert err_px < 1e-6


# ------------------------------------------------------------------------------- placing cameras
def test_look_at_with_intrinsics_only_calibration(tmp_path, capsys, calib_dir, demo_ply):
    ros = calib_dir / "ros_camera_info_kodak_sp360.yaml"
    code, out, err = run_cli(capsys, "run", "--mesh", demo_ply, "--calib", ros, "--out", tmp_path, "--quiet",
                             "--look-at", 0, -9, 3, 0, 0, 1, "--look-at", 9, 0, 3, 0, 0, 1, "--scale", 0.15)
    assert code == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [v["name"] for v in summary["views"]] == ["look_at_0", "look_at_1"]
    assert all(v["pixels_hit"] > 1000 for v in summary["views"])
    assert all(v["width"] == 216 for v in summary["views"])


def test_poses_file_places_a_rig(tmp_path, capsys, calib_dir, demo_ply):
    kalibr = calib_dir / "kalibr_imucam_chain_equidistant.yaml"
    rig = load_cameras(kalibr)
    R1, t1 = look_at_pose([0, -9, 3], [0, 0, 1])
    R2, t2 = look_at_pose([-9, 0, 3], [0, 0, 1])
    poses = tmp_path / "poses.txt"
    poses.write_text("# cam_from_world, row-major\n" + "\n".join(
        " ".join(repr(float(x)) for x in np.vstack([np.c_[R, t], [0, 0, 0, 1]]).ravel()) for R, t in ((R1, t1), (R2, t2))))
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", "--mesh", demo_ply, "--calib", kalibr, "--poses", poses,
                           "--out", out, "--quiet", "--scale", 0.15)
    assert code == 0, err
    names = json.loads((out / "views.json").read_text())
    assert names == ["pose_000_cam0", "pose_000_cam1", "pose_001_cam0", "pose_001_cam1"]
    placed = place_cameras(rig, read_poses(poses))
    np.testing.assert_allclose(placed[0].center, [0, -9, 3], atol=1e-12)
    # cam1 keeps its offset from cam0 in the rig
    off_rig = rig[1].center - rig[0].center
    off_placed = placed[1].center - placed[0].center
    np.testing.assert_allclose(np.linalg.norm(off_placed), np.linalg.norm(off_rig), rtol=1e-12)
    np.testing.assert_allclose(placed[1].R @ placed[0].R.T, rig[1].R @ rig[0].R.T, atol=1e-12)


def test_poses_formats_and_conventions(tmp_path):
    R, t = look_at_pose([1, 2, 3], [0, 0, 0])
    T = np.vstack([np.c_[R, t], [0, 0, 0, 1]])
    Tinv = np.linalg.inv(T)
    (tmp_path / "a.txt").write_text(",".join(repr(float(x)) for x in T.ravel()) + "\n\n")
    (tmp_path / "b.json").write_text(json.dumps([T.tolist(), T.tolist()]))
    (tmp_path / "c.json").write_text(json.dumps({"left": Tinv.tolist()}))
    (tmp_path / "d.json").write_text(json.dumps({"poses": [T.tolist()]}))
    np.save(tmp_path / "e.npy", np.stack([T, T, T]))
    np.save(tmp_path / "f.npy", T)
    for name, conv, n in (("a.txt", "cam_from_world", 1), ("b.json", "cam_from_world", 2),
                          ("c.json", "world_from_cam", 1), ("d.json", "cam_from_world", 1),
                          ("e.npy", "cam_from_world", 3), ("f.npy", "cam_from_world", 1)):
        poses = read_poses(tmp_path / name, conv)
        assert len(poses) == n
        for _, Rp, tp in poses:
            np.testing.assert_allclose(Rp, R, atol=1e-12)
            np.testing.assert_allclose(tp, t, atol=1e-12)
    assert read_poses(tmp_path / "c.json", "world_from_cam")[0][0] == "left"


BAD_POSES = {
    "short.txt": ("1 2 3", "line 1: a pose needs 16 numbers"),
    "words.txt": ("a b c", "line 1: not numbers"),
    "nan.txt": (" ".join(["nan"] * 16), "NaN or inf"),
    "lastrow.txt": ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 2", "last row must be 0 0 0 1"),
    "skew.txt": ("1 0.5 0 0 0 1 0 0 0 0 1 0 0 0 0 1", "rotation is not orthonormal"),
    "empty.txt": ("# nothing\n", "holds no poses"),
    "bad.json": ("[[1, 2]", "invalid JSON"),
    "shape.json": ("[[[1, 2], [3, 4]]]", "expected a 4x4"),
}


@pytest.mark.parametrize("name", sorted(BAD_POSES))
def test_bad_poses_files(tmp_path, capsys, name, calib_dir, demo_ply):
    text, problem = BAD_POSES[name]
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(PosesError, match=problem.replace("(", r"\(")):
        read_poses(path)
    code, _, err = run_cli(capsys, "run", "--mesh", demo_ply, "--calib", calib_dir / "ros_camera_info_kodak_sp360.yaml",
                           "--poses", path, "--out", tmp_path / "out", "--quiet")
    assert_one_line_error(code, err, str(path), problem)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------- photos
def test_overlay_over_photos(tmp_path, capsys):
    images = tmp_path / "photos"
    (images / "images").mkdir(parents=True)
    photo = np.zeros((240, 320, 3), np.uint8)
    photo[:, :, 1] = 200
    cv2.imwrite(str(images / "images" / "front.png"), photo)     # the calibration's relative name
    cv2.imwrite(str(images / "left.jpg"), photo)                  # another extension, flat folder
    cv2.imwrite(str(images / "top.png"), photo[:100])             # wrong aspect: warned, not used
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", "--out", out, "--quiet", "--images", images, "--scale", 0.5,
                           "--views", "front", "left", "top", "back")
    assert code == 0, err
    assert "warning" in err and "top.png" in err and err.count("\n") == 1
    summary = json.loads((out / "summary.json").read_text())
    assert {v["name"]: v["photo"] for v in summary["views"]} == {
        "front": "front.png", "left": "left.jpg", "top": None, "back": None}
    def face_ids(view):
        return outputs.decode_face_id_rgb(cv2.imread(str(out / view / "face_id.png"), cv2.IMREAD_UNCHANGED)[..., ::-1])

    miss = face_ids("front") < 0
    overlay = cv2.imread(str(out / "front" / "overlay.jpg"))
    # the photo shows where nothing is hit (JPEG: to within its rounding, away from the faces' edges)
    inner_miss = cv2.erode(miss.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.abs(overlay[inner_miss].astype(int) - [0, 200, 0]).mean() <= 2
    shaded = cv2.imread(str(out / "back" / "overlay.jpg"))
    inner_miss = cv2.erode((face_ids("back") < 0).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.abs(shaded[inner_miss].astype(int) - ov.BACKGROUND_BGR).mean() <= 2


# ------------------------------------------------------------------------------------- bad input
def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.fixture
def bad_meshes(tmp_path):
    return {
        "empty.obj": ("", "mesh"),
        "nan.obj": ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN or inf"),
        "range.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                      "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "face indices out of range"),
        "range.off": ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "range"),
        "garbage.ply": ("this is not a ply file\n\x00\x01", "cannot read mesh"),
        "missing.obj": (None, "mesh file not found"),
    }


def test_bad_meshes_give_one_line_errors(tmp_path, capsys, bad_meshes):
    calib = demo.DEMO_CALIBRATION
    for name, (text, problem) in bad_meshes.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        code, _, err = run_cli(capsys, "run", "--mesh", path, "--calib", calib, "--out", tmp_path / "out", "--quiet")
        assert_one_line_error(code, err, str(path), problem)


def test_bad_calibrations_give_one_line_errors(tmp_path, capsys, demo_ply):
    bad = {"missing.json": None, "empty.json": "", "garbage.json": "{not json", "nan.json":
           json.dumps({"w": 10, "h": 10, "fl_x": float("nan"), "frames": [{"transform_matrix": np.eye(4).tolist()}]})}
    for name, text in bad.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        code, _, err = run_cli(capsys, "run", "--mesh", demo_ply, "--calib", path, "--out", tmp_path / "o", "--quiet")
        assert_one_line_error(code, err, str(path))
        code, _, err = run_cli(capsys, "cameras", path)
        assert_one_line_error(code, err, str(path))


@pytest.mark.parametrize("argv, fragment", [
    (["run", "--workers", "0"], "--workers"),
    (["run", "--max-angle", "200"], "--max-angle"),
    (["run", "--min-pixels", "-1"], "--min-pixels"),
    (["run", "--scale", "0"], "--scale"),
    (["run", "--backface", "both"], "--backface"),
    (["run", "--look-at", "1", "2", "3"], "--look-at"),
    (["run", "--look-at", "1", "1", "1", "1", "1", "1"], "eye and target must differ"),
    (["run", "--mesh", "m.ply"], "both --mesh and --calib"),
    (["run", "--format", "nerf"], "--format"),
    (["run", "--dask", "local:2", "--workers", "2"], "exclusive"),
    (["run", "--dask", "local:0"], "local:N"),
    (["run", "--views", "nope"], "no view named 'nope'"),
    (["run", "--images", "/no/such/dir"], "/no/such/dir: images directory not found"),
    (["run", "--poses-convention", "sideways"], "--poses-convention"),
    (["run", "--outputs", "mask,dpeth"], "unknown output 'dpeth'"),
    (["run", "--outputs", ","], "names no output"),
    (["run", "--depth-scale", "0"], "--depth-scale"),
    (["run", "--depth-scale", "nan"], "--depth-scale"),
    (["frobnicate"], "invalid choice"),
    ([], "required"),
    (["cameras"], "required"),
    (["cameras", "x.json", "--format", "nope"], "unknown format 'nope'"),
])
def test_bad_arguments_give_one_line_errors(tmp_path, capsys, argv, fragment, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, *argv, *(["--quiet"] if argv[:1] == ["run"] else []))
    assert_one_line_error(code, err, fragment)


def test_unwritable_output_is_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli(capsys, "run", "--out", blocker / "sub", "--quiet")
    assert_one_line_error(code, err, str(blocker))


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "cameras", "check"):
        assert cmd in out
    assert "unavailable" not in out  # visibility.cli.check is wired, not the stub


def test_python_dash_m(tmp_path):
    res = subprocess.run([sys.executable, "-m", "visibility", "cameras", str(demo.DEMO_CALIBRATION)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert res.returncode == 0, res.stderr
    assert len(res.stdout.splitlines()) == 7


def test_run_with_another_method_and_precision(tmp_path):
    """--method/--precision reach the engine: the demo's first view at 1/8 scale, watertight float32 vs the
    default, same visible faces up to ties on shared edges; an unknown method is a usage error (status 2)."""
    def run(*extra):
        out = tmp_path / ("_".join(extra) or "default")
        res = subprocess.run([sys.executable, "-m", "visibility", "run", "--out", str(out), "--scale", "0.125",
                              "--quiet", *extra], capture_output=True, text=True)
        return res, out

    res, out_default = run()
    assert res.returncode == 0, res.stderr
    res, out_wt = run("--method", "watertight", "--precision", "float32")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out_wt / "summary.json").read_text())
    assert summary["options"]["method"] == "watertight" and summary["options"]["precision"] == "float32"
    view = sorted(p.name for p in out_default.iterdir() if p.is_dir())[0]
    a = outputs.read_visible_faces(out_default / view / "visible_faces.txt")[0]
    b = outputs.read_visible_faces(out_wt / view / "visible_faces.txt")[0]
    assert len(set(a) ^ set(b)) <= 0.01 * len(a)
    res, _ = run("--method", "nonsense")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_outputs_option_writes_what_it_names(tmp_path, capsys):
    """--outputs picks the files; --depth-scale reaches depth.png and camera.json; a rerun with other outputs
    recomputes (the outputs are part of the hash), one with the same ones resumes."""
    out = tmp_path / "out"
    args = ["run", "--out", out, "--quiet", "--views", "front", "--scale", 0.25]
    code, _, err = run_cli(capsys, *args, "--outputs", "depth_npy,face_id_tiff,depth", "--depth-scale", 100)
    assert code == 0, err
    files = sorted(p.name for p in (out / "front").iterdir())
    assert files == ["camera.json", "depth.npy", "depth.png", "done.json", "face_id.tiff", "visible_faces.txt"]
    doc = json.loads((out / "front" / "camera.json").read_text())
    assert doc["depth"]["png"]["scale"] == 100.0
    depth = np.load(out / "front" / "depth.npy")
    png = cv2.imread(str(out / "front" / "depth.png"), cv2.IMREAD_UNCHANGED)
    hit = depth > 0
    assert np.abs(png[hit] / 100.0 - depth[hit]).max() <= 0.005 + 1e-6 and not png[~hit].any()
    ids = cv2.imread(str(out / "front" / "face_id.tiff"), cv2.IMREAD_UNCHANGED)
    faces, pixels = outputs.read_visible_faces(out / "front" / "visible_faces.txt")
    assert np.array_equal(np.flatnonzero(np.bincount(ids[ids >= 0])), faces)
    code, _, _ = run_cli(capsys, *args, "--outputs", "depth_npy,face_id_tiff,depth", "--depth-scale", 100)
    assert code == 0 and json.loads((out / "summary.json").read_text())["run"]["views_resumed"] == 1
    code, _, _ = run_cli(capsys, *args)
    assert code == 0 and json.loads((out / "summary.json").read_text())["run"]["views_computed"] == 1
    files = sorted(p.name for p in (out / "front").iterdir())
    assert files == ["camera.json", "depth.png", "done.json", "face_id.png", "mask.png", "visible_faces.txt"]
