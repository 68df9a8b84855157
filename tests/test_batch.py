"""Batches of views: across-view outputs, best views and thresholds, resume (also after kill -9), a process
pool and a Dask LocalCluster writing the same bytes as the local run, point visibility.

The fox set (67 frames of a real phone capture) runs at 1/8 of its 1080x1920 resolution against the cow
mesh placed where the capture looks, so every test here stays small.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from calib import Camera, load_cameras
from visibility import Scene, demo, outputs
from visibility.across import across_views, viewing_angles_deg, visible_mesh_ply
from visibility.batch import BatchOptions, CastOptions, View, make_views, run_batch, view_hash
from visibility.mesh import load_mesh
from visibility.points import visible_points

SCALE = 0.125


@pytest.fixture(scope="module")
def fox_path(calib_dir):
    return calib_dir / "nerf_transforms_instant_ngp_fox.json"


@pytest.fixture(scope="module")
def fox_cams(fox_path):
    return [c.scaled(SCALE) for c in load_cameras(fox_path)]


@pytest.fixture(scope="module")
def cow_path(tmp_path_factory, mesh_dir, fox_path):
    cams = load_cameras(fox_path)
    cow = trimesh.load(mesh_dir / "cow.obj", process=False, force="mesh")
    path = tmp_path_factory.mktemp("mesh") / "cow_fox.ply"
    demo.place_mesh(cow, cams, fraction=0.8).export(path)
    return path


@pytest.fixture(scope="module")
def fox_local(tmp_path_factory, cow_path, fox_cams):
    out = tmp_path_factory.mktemp("fox_local")
    summary = run_batch(cow_path, fox_cams, out, BatchOptions(progress=False))
    return out, summary


def comparable_tree(root: Path) -> dict:
    """Every file under ``root``, as bytes; ``done.json`` parsed without its timings; ``summary.json`` left
    out (its timings and run counts differ by design)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name == "summary.json":
            continue
        rel = p.relative_to(root).as_posix()
        if p.name == outputs.DONE_NAME:
            done = json.loads(p.read_text())
            done.pop("timings")
            out[rel] = done
        else:
            out[rel] = p.read_bytes()
    return out


def summary_without_timings(summary: dict) -> dict:
    s = json.loads(json.dumps(summary))
    s.pop("run")
    s.pop("options")
    for v in s["views"]:
        v.pop("timings")
        v.pop("resumed")
    return s


# ------------------------------------------------------------------------------------ across views
def test_across_view_outputs(fox_local, cow_path, fox_cams):
    out, summary = fox_local
    mesh = load_mesh(cow_path)
    names = json.loads((out / "views.json").read_text())
    assert names == [v["name"] for v in summary["views"]] == outputs.safe_view_names(c.name for c in fox_cams)
    assert len(names) == 67 and names[0] == "0001"
    m = sp.load_npz(out / "visibility.npz")
    assert m.format == "csr" and m.shape == (mesh.n_faces, 67)
    for j in (0, 33, 66):
        name = names[j]
        fid = outputs.decode_face_id_rgb(cv2.imread(str(out / name / "face_id.png"), cv2.IMREAD_UNCHANGED)[..., ::-1])
        counts = np.bincount(fid[fid >= 0], minlength=mesh.n_faces)
        assert np.array_equal(m[:, j].toarray().ravel(), counts)
        assert summary["views"][j]["pixels_hit"] == int((fid >= 0).sum()) > 0
        listed, pixels = outputs.read_visible_faces(out / name / "visible_faces.txt")
        assert listed.tolist() == np.flatnonzero(counts).tolist() and pixels.tolist() == counts[listed].tolist()
    assert np.array_equal(np.asarray(m.sum(axis=0)).ravel(), [v["pixels_hit"] for v in summary["views"]])

    best = np.load(out / "best_view.npz")
    seen = best["view"] >= 0
    unseen = [int(x) for x in (out / "unseen_faces.txt").read_text().split()]
    assert unseen == np.flatnonzero(~seen).tolist()
    assert summary["across_views"]["faces_unseen"] == len(unseen) > 0
    assert summary["across_views"]["faces_seen"] == int(seen.sum()) > 0
    # best view by brute force for some faces: most pixels, then smallest angle
    centers = np.array([c.center for c in fox_cams])
    dense = m.toarray()
    for f in np.flatnonzero(seen)[:: max(1, int(seen.sum()) // 200)]:
        cols = np.flatnonzero(dense[f])
        ang = viewing_angles_deg(mesh.vertices, mesh.faces, np.full(len(cols), f), centers[cols])
        top = cols[dense[f, cols] == dense[f, cols].max()]
        want = top[np.argmin(ang[np.isin(cols, top)])]
        assert best["view"][f] == want and best["pixels"][f] == dense[f].max()
        assert best["angle_deg"][f] == pytest.approx(ang[cols == want][0], abs=1e-4)
    ply = trimesh.load(out / "visible_mesh.ply", process=False)
    assert len(ply.faces) == int(seen.sum())
    ply_raw = trimesh.exchange.ply.load_ply(open(out / "visible_mesh.ply", "rb"))
    face_ids = ply_raw["metadata"]["_ply_raw"]["face"]["data"]["face_id"]
    assert np.array_equal(face_ids, np.flatnonzero(seen))
    assert np.array_equal(ply.vertices[ply.faces], mesh.vertices[mesh.faces[face_ids]])


def test_visible_mesh_ply_keeps_georeferenced_coordinates_exactly(cow_path):
    """Doubles in the PLY: a mesh at UTM-sized coordinates comes back bit for bit (float32 would move
    its vertices by up to 0.25 m at a northing of 5e6)."""

    mesh = load_mesh(cow_path)
    geo = load_mesh((mesh.vertices + [512345.678901, 5012345.678901, 123.456789], mesh.faces))
    seen = np.zeros(len(geo.faces), bool)
    seen[::3] = True
    ply = trimesh.load(trimesh.util.wrap_as_stream(visible_mesh_ply(geo, seen)), file_type="ply", process=False)
    raw = trimesh.exchange.ply.load_ply(trimesh.util.wrap_as_stream(visible_mesh_ply(geo, seen)))
    face_ids = raw["metadata"]["_ply_raw"]["face"]["data"]["face_id"]
    assert np.array_equal(face_ids, np.flatnonzero(seen))
    assert np.array_equal(ply.vertices[ply.faces], geo.vertices[geo.faces[face_ids]])
    assert len(ply.vertices) == len(np.unique(geo.faces[seen]))


def test_thresholds(fox_local, cow_path, fox_cams):
    out, _ = fox_local
    mesh = load_mesh(cow_path)
    m = sp.load_npz(out / "visibility.npz")
    views = make_views(fox_cams)
    csc = m.tocsc()
    csc.sort_indices()
    columns = [(csc.indices[a:b].astype(np.int64), csc.data[a:b].astype(np.int64))
               for a, b in zip(csc.indptr[:-1], csc.indptr[1:])]
    base = across_views(mesh, views, columns)
    strict_px = across_views(mesh, views, columns, min_pixels=3)
    strict_ang = across_views(mesh, views, columns, max_angle_deg=45.0)
    assert strict_px["seen"].sum() < base["seen"].sum() and strict_ang["seen"].sum() < base["seen"].sum()
    assert not (strict_px["seen"] & ~base["seen"]).any() and not (strict_ang["seen"] & ~base["seen"]).any()
    s = strict_px["seen"]
    assert np.all(strict_px["best_pixels"][s] >= 3)
    assert np.all(strict_ang["best_angle_deg"][strict_ang["seen"]] <= 45.0)
    assert not across_views(mesh, views, columns, max_angle_deg=0.0)["seen"].any()
    # the matrix keeps every count whatever the thresholds
    assert (strict_px["matrix"] != base["matrix"]).nnz == 0


def test_best_view_ties_go_to_the_most_frontal_view():
    """One triangle in z = 0 (normal +z), seen with equal pixel counts by an oblique and a frontal view."""
    mesh = load_mesh((np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]])))
    K = [[10, 0, 4.5], [0, 10, 4.5], [0, 0, 1]]
    oblique = Camera(K, width=10, height=10, t=-np.array([3.0, 0.0, 3.0]))
    frontal = Camera(K, width=10, height=10, t=-np.array([0.3, 0.3, 5.0]))
    more = Camera(K, width=10, height=10, t=-np.array([5.0, 0.0, 1.0]))
    views = [View(0, "oblique", None, oblique), View(1, "frontal", None, frontal), View(2, "more", None, more)]
    col = (np.array([0]), np.array([7]))
    res = across_views(mesh, views, [col, col, (np.array([0]), np.array([5]))])
    assert res["best_view"][0] == 1 and res["best_pixels"][0] == 7
    assert res["best_angle_deg"][0] == pytest.approx(np.degrees(np.arccos(5 / np.linalg.norm([0.3 - 1 / 3, 0.3 - 1 / 3, 5]))), abs=1e-4)
    res = across_views(mesh, views, [col, col, (np.array([0]), np.array([9]))])
    assert res["best_view"][0] == 2  # more pixels wins over a smaller angle
    res = across_views(mesh, views[:1], [col], max_angle_deg=30.0)
    assert res["best_view"][0] == -1 and np.isnan(res["best_angle_deg"][0])


# -------------------------------------------------------------------------------- parallel paths
def test_process_pool_matches_local(tmp_path, fox_local, cow_path, fox_cams):
    out, summary = fox_local
    pooled = run_batch(cow_path, fox_cams, tmp_path, BatchOptions(workers=2, progress=False))
    assert comparable_tree(tmp_path) == comparable_tree(out)
    assert summary_without_timings(pooled) == summary_without_timings(summary)


def test_dask_local_cluster_matches_local(tmp_path, fox_local, cow_path, fox_cams):
    pytest.importorskip("dask.distributed")
    out, summary = fox_local
    dasked = run_batch(cow_path, fox_cams, tmp_path, BatchOptions(dask="local:2", progress=False))
    assert dasked["run"]["dask"] == "local:2" and dasked["run"]["views_computed"] == 67
    assert comparable_tree(tmp_path) == comparable_tree(out)
    assert summary_without_timings(dasked) == summary_without_timings(summary)


def test_dask_scheduler_address_from_the_cli(tmp_path, fox_local, cow_path, fox_path):
    distributed = pytest.importorskip("dask.distributed")
    out, _ = fox_local
    names = json.loads((out / "views.json").read_text())[:4]
    from visibility.cli import main

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        code = main(["run", "--mesh", str(cow_path), "--calib", str(fox_path), "--scale", str(SCALE), "--out",
                     str(tmp_path), "--quiet", "--dask", cluster.scheduler_address, "--views", *names])
    assert code == 0
    ref = comparable_tree(out)
    got = comparable_tree(tmp_path)
    default_files = [outputs.OUTPUTS[n] for n in outputs.parse_outputs(None)]
    for name in names:
        for f in default_files + [outputs.DONE_NAME]:
            assert got[f"{name}/{f}"] == ref[f"{name}/{f}"]


# ------------------------------------------------------------------------------------------ resume
def test_rerun_skips_finished_views(tmp_path, fox_local, cow_path, fox_cams):
    out, summary = fox_local
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    again = run_batch(cow_path, fox_cams, copy, BatchOptions(progress=False))
    assert again["run"]["views_computed"] == 0 and again["run"]["views_resumed"] == 67
    assert comparable_tree(copy) == comparable_tree(out)
    assert summary_without_timings(again) == summary_without_timings(summary)


def test_rerun_redoes_broken_and_changed_views(tmp_path, fox_local, cow_path, fox_cams):
    out, _ = fox_local
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    names = json.loads((copy / "views.json").read_text())
    (copy / names[0] / outputs.DONE_NAME).unlink()                      # killed before its marker
    with open(copy / names[1] / "depth.png", "r+b") as f:                # file damaged after the run
        f.truncate(10)
    (copy / names[2] / "mask.png").unlink()                              # file missing
    (copy / names[3] / ".face_id.png.tmp-999").write_bytes(b"half")      # stray temporary
    (copy / ".visibility.npz.tmp-999").write_bytes(b"half")
    done = json.loads((copy / names[4] / outputs.DONE_NAME).read_text())
    done["hash"] = "0" * 64                                              # written with other inputs
    outputs.write_json_atomic(copy / names[4] / outputs.DONE_NAME, done)
    again = run_batch(cow_path, fox_cams, copy, BatchOptions(progress=False))
    assert again["run"]["views_computed"] == 4
    assert {v["name"] for v in again["views"] if not v["resumed"]} == {names[0], names[1], names[2], names[4]}
    assert comparable_tree(copy) == comparable_tree(out)


def test_changed_options_change_every_hash(fox_cams, cow_path):
    mesh = load_mesh(cow_path)
    from visibility.batch import mesh_hash

    views = make_views(fox_cams[:3])
    sha = mesh_hash(mesh)
    count = [view_hash(sha, v, CastOptions("count")) for v in views]
    assert len(set(count)) == 3
    assert not set(count) & {view_hash(sha, v, CastOptions("cull")) for v in views}
    assert not set(count) & {view_hash(sha, v, CastOptions("count", "watertight")) for v in views}
    assert not set(count) & {view_hash(sha, v, CastOptions("count", None, "float32")) for v in views}
    moved = mesh.vertices.copy()
    moved[0, 0] += 1e-9
    sha2 = mesh_hash(load_mesh((moved, mesh.faces)))
    assert not set(count) & {view_hash(sha2, v, CastOptions("count")) for v in views}
    assert [view_hash(sha, v, CastOptions("count")) for v in make_views(fox_cams[:3])] == count


def test_kill_9_mid_run_then_resume_matches_uninterrupted(tmp_path, fox_local, cow_path, fox_path):
    out, _ = fox_local
    target = tmp_path / "killed"
    cmd = [sys.executable, "-m", "visibility", "run", "--mesh", str(cow_path), "--calib", str(fox_path),
           "--scale", str(SCALE), "--out", str(target), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 900  # a cold numba cache compiles first
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list(target.glob(f"*/{outputs.DONE_NAME}"))) >= 5:
                break
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    n_done = len(list(target.glob(f"*/{outputs.DONE_NAME}")))
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    assert 5 <= n_done < 67
    assert not (target / "summary.json").exists()
    from visibility.cli import main

    assert main(cmd[3:]) == 0
    summary = json.loads((target / "summary.json").read_text())
    assert summary["run"]["views_resumed"] == n_done  # a marker is there only when its view is complete
    assert comparable_tree(target) == comparable_tree(out)


def test_ctrl_c_stops_with_status_130_and_resumes(tmp_path, fox_local, cow_path, fox_path):
    out, _ = fox_local
    target = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "visibility", "run", "--mesh", str(cow_path), "--calib", str(fox_path),
           "--scale", str(SCALE), "--out", str(target), "--quiet"]
    # SIGINT back to its default in the child: a runner started in the background (a non-interactive
    # shell's `&`) ignores it, and Python then installs no KeyboardInterrupt handler
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Interrupted as soon as the run has made its output folder (inside main: the one-line message is
    # due), not at the first finished view: 67 small views finish within a few polls of each other.
    deadline = time.monotonic() + 900  # a cold numba cache compiles first
    while time.monotonic() < deadline and proc.poll() is None and not target.exists():
        time.sleep(0.002)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["visibility: interrupted; rerun the same command to resume"]
    from visibility.cli import main

    assert main(cmd[3:]) == 0
    assert comparable_tree(target) == comparable_tree(out)


# ---------------------------------------------------------------------------------- point visibility
@pytest.fixture(scope="module")
def point_scene(cow_path, fox_cams):
    scene = Scene(cow_path)
    cam = fox_cams[40]
    return scene, cam, scene.cast(cam)


def _points_at_depth(cam, hits, scale):
    """Points on every hit pixel's ray at ``scale`` times the engine's z-depth there."""
    _, dirs, _ = cam.pixel_rays()
    dirs_cam, _ = cam.rays_cam()
    hit = (hits.face_id >= 0).ravel()
    z = hits.depth.ravel()[hit].astype(np.float64) * scale
    return cam.center + dirs[hit] * (z / dirs_cam[hit, 2])[:, None]


def test_points_on_the_surface_are_visible(point_scene):
    scene, cam, hits = point_scene
    _, dirs, _ = cam.pixel_rays()
    hit = (hits.face_id >= 0).ravel()
    on_surface = cam.center + dirs[hit] * hits.t.ravel()[hit][:, None]
    assert hit.sum() > 500
    assert visible_points(scene, on_surface, cam).all()


def test_points_against_depth_maps(point_scene):
    scene, cam, hits = point_scene
    assert visible_points(scene, _points_at_depth(cam, hits, 0.99), cam).all()        # in front of the surface
    assert not visible_points(scene, _points_at_depth(cam, hits, 1.01), cam).any()    # behind it
    # a tolerance larger than the gap lets the points behind through
    behind = _points_at_depth(cam, hits, 1.001)
    dist = np.linalg.norm(behind - cam.center, axis=1)
    assert visible_points(scene, behind, cam, tolerance=float(0.01 * dist.max())).all()
    # rays that hit nothing: points anywhere along them are visible
    _, dirs, _ = cam.pixel_rays()
    miss = (hits.face_id < 0).ravel()
    far = cam.center + dirs[miss][::37] * 3.0
    assert visible_points(scene, far, cam).all()


def test_points_outside_the_image_or_behind_are_not_visible(point_scene):
    scene, cam, hits = point_scene
    behind = cam.center - 2.0 * cam.R[2]                  # on the optical axis, behind the camera
    beside = cam.center + 2.0 * cam.R[2] + 50.0 * cam.R[0]  # far outside the image to the right
    nan = np.array([np.nan, 0.0, 0.0])
    res = visible_points(scene, np.stack([behind, beside, nan, cam.center]), cam)
    assert not res.any()
    assert visible_points(scene, np.zeros((0, 3)), cam).shape == (0,)


# ------------------------------------------------------------------------------------- odd meshes
def test_degenerate_faces_are_counted_and_never_seen(tmp_path):
    mesh = demo.demo_mesh()
    faces = np.vstack([mesh.faces, [[0, 0, 1], [5, 6, 5]]])  # two zero-area faces appended
    cams = [c.scaled(0.25) for c in demo.demo_cameras()[:2]]
    summary = run_batch((mesh.vertices, faces), cams, tmp_path, BatchOptions(progress=False))
    assert summary["mesh"]["degenerate_faces"] == 2
    assert all(v["degenerate_faces_skipped"] == 2 for v in summary["views"])
    unseen = np.loadtxt(tmp_path / "unseen_faces.txt", dtype=int)
    assert {len(faces) - 2, len(faces) - 1} <= set(unseen.tolist())


def test_mesh_outside_every_view_gives_empty_valid_outputs(tmp_path):
    cams = [c.scaled(0.1) for c in demo.demo_cameras()[:2]]
    far = trimesh.creation.box().apply_translation([0, 0, -1000.0])  # far below the ground, out of view
    summary = run_batch(far, cams, tmp_path, BatchOptions(progress=False))
    assert all(v["pixels_hit"] == 0 and v["visible_faces"] == 0 for v in summary["views"])
    assert summary["across_views"]["faces_seen"] == 0
    assert sp.load_npz(tmp_path / "visibility.npz").nnz == 0
    assert len(trimesh.load(tmp_path / "visible_mesh.ply", process=False, force="mesh").faces) == 0
    assert len((tmp_path / "unseen_faces.txt").read_text().split()) == 12


# -------------------------------------------------------------------------------------------- pictures
def test_coverage_ply_and_summary_png(fox_local, cow_path):
    """coverage.ply: every face, its vertices exactly, its view count equal to the columns of
    visibility.npz that see it (an independent count), its colour that count's; summary.png a real PNG."""
    from PIL import Image

    from visibility.pictures import COVERAGE_UNSEEN_RGB, coverage_colors

    out, summary = fox_local
    mesh = load_mesh(cow_path)
    raw = trimesh.exchange.ply.load_ply(open(out / "coverage.ply", "rb"))
    face = raw["metadata"]["_ply_raw"]["face"]["data"]
    vertex = raw["metadata"]["_ply_raw"]["vertex"]["data"]
    assert np.array_equal(face["face_id"], np.arange(mesh.n_faces))
    m = sp.load_npz(out / "visibility.npz")
    counts = np.diff(m.indptr)  # views with at least one pixel (min_pixels=1, max_angle=180)
    assert np.array_equal(face["views"], counts)
    xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    assert np.array_equal(xyz.reshape(-1, 3, 3), mesh.vertices[mesh.faces])
    rgb = np.stack([vertex["red"], vertex["green"], vertex["blue"]], axis=1).reshape(-1, 3, 3)
    assert np.all(rgb == rgb[:, :1]) and np.array_equal(rgb[:, 0], coverage_colors(counts))
    unseen = np.loadtxt(out / "unseen_faces.txt", dtype=int)
    assert np.all(rgb[unseen, 0] == COVERAGE_UNSEEN_RGB) and not np.any(np.all(rgb[counts > 0, 0] ==
                                                                               COVERAGE_UNSEEN_RGB, axis=1))
    img = Image.open(out / "summary.png")
    assert img.format == "PNG" and img.size[0] > 500


# ------------------------------------------------------------------------------ faces between pixels
def test_faces_between_pixels_in_a_batch(tmp_path, fox_local, cow_path, fox_cams):
    """At 1/8 of the fox's resolution many cow faces fall between pixel centres: a run with the option
    lists them with 0 pixels, each with a certificate the float64 brute force confirms, and counts them as
    seen; its pixel counts are those of the plain run."""
    from visibility.kernels.reference import closest_hits

    out, _ = fox_local
    cams = fox_cams[::16]
    views = make_views(fox_cams)[::16]
    names = [v.name for v in views]
    res = run_batch(cow_path, fox_cams, tmp_path, BatchOptions(progress=False, faces_between_pixels=True),
                    select=names)
    mesh = load_mesh(cow_path)
    added_total, seen_by_pixels, seen_any = 0, set(), set()
    for name, cam in zip(names, cams):
        faces, pixels = outputs.read_visible_faces(tmp_path / name / "visible_faces.txt")
        ref_faces, ref_pixels = outputs.read_visible_faces(out / name / "visible_faces.txt")
        assert np.array_equal(faces[pixels > 0], ref_faces) and np.array_equal(pixels[pixels > 0], ref_pixels)
        seen_by_pixels.update(ref_faces.tolist())
        seen_any.update(faces.tolist())
        rows = (tmp_path / name / outputs.FACES_BETWEEN_NAME).read_text().splitlines()
        assert rows[0] == "face_id,x,y,z,u,v"
        table = np.array([r.split(",") for r in rows[1:]], dtype=np.float64).reshape(-1, 6)
        assert np.array_equal(table[:, 0].astype(np.int64), faces[pixels == 0])
        added_total += len(table)
        if len(table):
            dirs = table[:, 1:4] - cam.center
            ref = closest_hits(np.broadcast_to(cam.center, dirs.shape), dirs, mesh.vertices, mesh.faces)
            assert np.mean(ref.face_id == table[:, 0]) > 0.99
    assert added_total > 0
    # seen = listed by some view, pixels or not (min_pixels 1, any angle): more than the pixel centres see
    assert res["across_views"]["faces_seen"] == len(seen_any) > len(seen_by_pixels)
    assert res["across_views"]["faces_seen_only_between_pixels"] == len(seen_any - seen_by_pixels)
    assert sum(v["faces_between_pixels"] for v in res["views"]) == added_total
