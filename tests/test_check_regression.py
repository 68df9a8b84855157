"""Regression tests of the ray caster against the rasterizer on the real meshes and calibrations (issue 4).

Every real mesh (normalised to unit size, centred at the origin) is checked with every real calibration
(the numbers of ../shared/data/calib, distortion included; large images downscaled for CI time, the
distortion kept), from two poses per pair: ``whole`` (the mesh at about 40 % of the image, off centre
where the lens distorts most) and ``close`` (one metre from the centre: the surface fills the view, so
dense meshes have pixels outside the edge band). The OpenCV sample camera also runs without its
distortion, where both methods sample the very same rays and must agree per pixel up to ties.

Asserted for every scene (``visibility.check``): coverage and face-id agreement of at least
``MIN_AGREEMENT_OUTSIDE_BAND`` outside the 1-pixel edge band, every disagreement explained (resampling,
sub-pixel edge or tie), every same-face depth residual within its precision tolerance, visible-face IoU of
at least ``MIN_IOU_LARGE`` over the faces larger than a pixel, every face id one of the mesh. The figures of
each scene are kept in ``tests/raster_baseline.json``; a change that makes any of them worse by more than
the slack fails. A change that improves them updates the file on purpose::

    VISIBILITY_UPDATE_BASELINE=1 python -m pytest tests/test_check_regression.py
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from calib import Camera
from visibility.check import check_view
from visibility.mesh import load_mesh
from visibility.scene import Scene

BASELINE = Path(__file__).with_name("raster_baseline.json")
UPDATE = os.environ.get("VISIBILITY_UPDATE_BASELINE", "") not in ("", "0")

#: The thresholds of issue 4.
MIN_AGREEMENT_OUTSIDE_BAND = 0.999
MIN_IOU_LARGE = 0.99
#: A baseline fraction may drop by this much (another Mesa version may round an edge pixel differently).
FRACTION_SLACK = 1e-3
#: A baseline depth ratio (residual over bound or tolerance) may grow by this factor: another GL driver
#: rounds its float32 depth differently (OSMesa against EGL: up to 1.7x); the hard limit is the tolerance.
RATIO_SLACK = 2.0

MESHES = {
    "bunny": "stanford-bunny.obj", "nefertiti": "nefertiti.obj", "cow": "cow.obj", "fandisk": "fandisk.obj",
    "homer": "homer.obj", "rocker-arm": "rocker-arm.obj", "spot": "spot.obj", "teapot": "teapot.obj",
    "suzanne": "suzanne.obj", "beast": "beast.obj", "ogre": "ogre.obj",
}


def _K(fx, fy, cx, cy):
    return [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


# The real calibrations, numbers as in ../shared/data/calib (constructed directly, not through the readers).
_OPENCV_SAMPLE = Camera(_K(657.46697810243404, 657.46697810243404, 319.5, 239.5),
                        [-0.41802327018241026, 0.50715243805833121, 0.0, 0.0, -0.57843596847939704], "opencv",
                        640, 480)  # opencv_sample_out_camera_data.yml
CAMERAS = {
    "opencv_sample": _OPENCV_SAMPLE,
    "opencv_sample_pinhole": Camera(_OPENCV_SAMPLE.K, None, "pinhole", 640, 480),
    # ros_camera_info_kodak_sp360.yaml, 1440x1440 at half resolution
    "kodak_sp360": Camera(_K(559.7772332675477, 537.9001480261843, 654.6891822497959, 757.5374958985061),
                                  [-0.1710342568253523, 0.01562344385534763, -0.006842079559350427,
                                   0.005880933792022186, 0.0], "opencv", 1440, 1440).scaled(0.5),
    # kalibr_imucam_chain_equidistant.yaml cam0, 816x960 at 3/4
    "kalibr_cam0": Camera(_K(497.81111262347383, 497.8055103598601, 396.48820025924294, 463.4451903675188),
                                  [-0.029225109913193572, 0.02082403492287568, -0.03194158971070967,
                                   0.0165934134408496], "fisheye", 816, 960).scaled(0.75),
    # nerf_transforms_instant_ngp_fox.json, 1080x1920 at half resolution
    "fox": Camera(_K(1375.52, 1374.49, 554.058, 964.768), [0.0578421, -0.0805099, -0.000980296, 0.00015575],
                          "opencv", 1080, 1920).scaled(0.5),
}

#: Viewing directions (from the mesh centre to the camera) and where the mesh centre is put in the image
#: (fractions of width and height), cycled over the scenes so that every mesh is seen from several sides.
DIRECTIONS = [(1.0, 0.35, 0.5), (-0.6, 1.0, 0.25), (0.3, -1.0, -0.5), (-1.0, -0.4, 0.7), (0.5, 0.8, -1.0),
              (0.15, 0.25, 1.0)]
SPOTS = [(0.5, 0.5), (0.3, 0.32), (0.7, 0.36), (0.34, 0.68), (0.66, 0.7)]
POSES = ("whole", "close")


def _aim(camera: Camera, eye, target, pixel) -> Camera:
    """``camera`` at ``eye``, turned so that ``target`` is seen at ``pixel`` (through the lens's own ray)."""
    c0 = camera.look_at(eye, target)
    xy, ok = camera.undistorted_normalized(np.array([pixel], dtype=np.float64))
    assert ok[0]
    d = np.array([xy[0, 0], xy[0, 1], 1.0])
    d /= np.linalg.norm(d)
    v = np.cross([0.0, 0.0, 1.0], d)
    s, c = np.linalg.norm(v), d[2]
    Q = np.eye(3)
    if s > 1e-12:  # the rotation taking the optical axis to d (Rodrigues)
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        Q = np.eye(3) + vx + vx @ vx * ((1 - c) / s ** 2)
    R = Q @ c0.R
    return camera.with_pose(R, -R @ np.asarray(eye, dtype=np.float64))


def posed_camera(cam_name: str, mesh_index: int, pose: str) -> Camera:
    camera = CAMERAS[cam_name]
    j = list(CAMERAS).index(cam_name)
    k = POSES.index(pose)
    d = np.asarray(DIRECTIONS[(mesh_index + 2 * j + 3 * k) % len(DIRECTIONS)], dtype=np.float64)
    d /= np.linalg.norm(d)
    if pose == "whole":  # half the unit mesh at 20 % of the smaller image side
        dist = 0.5 * max(camera.fx, camera.fy) / (0.2 * min(camera.width, camera.height))
        u, v = SPOTS[(mesh_index + j) % len(SPOTS)]
    else:
        dist, u, v = 1.0, 0.5, 0.5
    return _aim(camera, d * dist, np.zeros(3), (u * (camera.width - 1), v * (camera.height - 1)))


SCENES = [(m, c, p) for m in MESHES for c in CAMERAS for p in POSES]


def _key(mesh: str, cam: str, pose: str) -> str:
    return f"{mesh}/{cam}/{pose}"


@pytest.fixture(scope="module")
def scenes(mesh_dir):
    """Scene per mesh, loaded once and normalised: centred on its bounding box, largest side 1."""
    cache = {}

    def get(name):
        if name not in cache:
            mesh = load_mesh(mesh_dir / MESHES[name])
            lo, hi = mesh.bounds
            v = (mesh.vertices - (lo + hi) / 2) / (hi - lo).max()
            cache[name] = Scene((v, mesh.faces))
        return cache[name]

    return get


@pytest.fixture(scope="module")
def baseline():
    """The stored figures; with VISIBILITY_UPDATE_BASELINE=1 the new ones are written back at the end."""
    stored = json.loads(BASELINE.read_text()) if BASELINE.exists() else {}
    new = {}
    yield stored, new
    if UPDATE and new:
        merged = {**stored.get("scenes", {}), **new}
        doc = {"about": "Per-scene agreement of Scene.cast and visibility.rasterize (tests/test_check_regression.py"
                        "). Rewrite with VISIBILITY_UPDATE_BASELINE=1 python -m pytest tests/test_check_regression.py",
               "scenes": {k: merged[k] for k in sorted(merged)}}
        tmp = BASELINE.with_name(BASELINE.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
        os.replace(tmp, BASELINE)


def figures(report: dict) -> dict:
    """The per-scene figures kept in the baseline (None where a quantity is undefined for the scene)."""
    r = lambda x: None if x is None else round(float(x), 6)  # noqa: E731
    depth = report["depth"]["same_face"]
    bound = report["depth"]["bound"]
    return {
        "coverage": r(report["coverage"]["agreement"]),
        "coverage_outside_band": r(report["coverage"]["outside_band"]["agreement"]),
        "face_id": r(report["face_id"]["agreement"]),
        "face_id_outside_band": r(report["face_id"]["outside_band"]["agreement"]),
        "pixels_outside_band_both_hit": report["face_id"]["outside_band"]["both_hit"],
        "iou": r(report["faces"]["iou"]),
        "iou_larger_than_pixel": r(report["faces"]["larger_than_pixel"]["iou"]),
        "iou_seen_at_2_or_more_pixels": r(report["faces"]["seen_at_2_or_more_pixels"]["iou"]),
        "depth_median_over_bound": r(depth["median"] / bound) if depth["median"] is not None else None,
        "depth_p99_over_bound": r(depth["p99"] / bound) if depth["p99"] is not None else None,
        "depth_max_over_tolerance": r(depth["max_over_tolerance"]),
        "unexplained": report["disagreements"]["unexplained"],
    }


HIGHER_IS_BETTER = ("coverage", "coverage_outside_band", "face_id", "face_id_outside_band", "iou",
                    "iou_larger_than_pixel", "iou_seen_at_2_or_more_pixels")
LOWER_IS_BETTER = ("depth_median_over_bound", "depth_p99_over_bound", "depth_max_over_tolerance")


@pytest.mark.parametrize("mesh_name,cam_name,pose", SCENES, ids=[_key(*s) for s in SCENES])
def test_engine_agrees_with_rasterizer(scenes, baseline, mesh_name, cam_name, pose):
    scene = scenes(mesh_name)
    camera = posed_camera(cam_name, list(MESHES).index(mesh_name), pose)
    result = check_view(camera, scene.mesh, scene=scene)
    rep = result.report
    key = _key(mesh_name, cam_name, pose)
    got = figures(rep)

    # every id the rasterizer returns is a face of the mesh
    ids = result.raster.face_id
    assert ids.min() >= -1 and ids.max() < scene.n_faces
    assert not scene.mesh.degenerate[ids[ids >= 0]].any()

    # the thresholds of issue 4
    assert rep["coverage"]["engine_pixels"] > 1000, "the mesh should fill part of the view"
    assert rep["coverage"]["outside_band"]["agreement"] >= MIN_AGREEMENT_OUTSIDE_BAND, rep["coverage"]
    if rep["face_id"]["outside_band"]["both_hit"]:
        assert rep["face_id"]["outside_band"]["agreement"] >= MIN_AGREEMENT_OUTSIDE_BAND, rep["face_id"]
    assert rep["disagreements"]["unexplained"] == 0, rep["disagreements"]
    same = rep["depth"]["same_face"]
    assert same["pixels"] > 0 and same["max_over_tolerance"] <= 1.0, same
    if rep["faces"]["larger_than_pixel"]["faces"]:
        assert rep["faces"]["larger_than_pixel"]["iou"] >= MIN_IOU_LARGE, rep["faces"]["larger_than_pixel"]
    if not CAMERAS[cam_name].has_distortion:  # the same rays: per pixel, up to sub-pixel edges and ties
        assert rep["face_id"]["agreement"] >= 0.995 and rep["coverage"]["agreement"] >= 0.9995, got

    stored, new = baseline
    new[key] = got
    if UPDATE:
        return
    base = stored.get("scenes", {}).get(key)
    assert base is not None, f"no baseline for {key}: run VISIBILITY_UPDATE_BASELINE=1 python -m pytest {__file__}"
    worse, better = [], []
    for name in HIGHER_IS_BETTER:
        b, g = base.get(name), got[name]
        if b is None or g is None:
            assert (b is None) == (g is None), f"{name}: baseline {b}, now {g}"
            continue
        if g < b - FRACTION_SLACK:
            worse.append(f"{name} {g} < baseline {b}")
        elif g > b + FRACTION_SLACK:
            better.append(name)
    for name in LOWER_IS_BETTER:
        b, g = base.get(name), got[name]
        if b is None or g is None:
            continue
        if g > b * RATIO_SLACK + 0.1:
            worse.append(f"{name} {g} > baseline {b}")
        elif g < b / RATIO_SLACK - 0.1:
            better.append(name)
    if got["unexplained"] > base["unexplained"]:
        worse.append(f"unexplained {got['unexplained']} > baseline {base['unexplained']}")
    assert not worse, f"{key} got worse than tests/raster_baseline.json: " + "; ".join(worse)
    if better:
        warnings.warn(f"{key} improved on the baseline ({', '.join(better)}): update it with "
                      f"VISIBILITY_UPDATE_BASELINE=1", stacklevel=1)
