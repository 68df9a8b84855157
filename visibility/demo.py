"""The built-in default: a procedural scene and the calibration shipped beside it; placing meshes and
scaling cameras for demos, tests and benchmarks.

``visibility run`` with no ``--mesh`` and ``--calib`` casts ``demo_mesh()`` (made here, nothing is
downloaded) through the cameras of ``visibility/data/demo_cameras.json``, an instant-ngp / nerfstudio
``transforms.json`` read by ``calib.load_cameras`` like any user file. ``write_demo_calibration`` wrote that
file; a test checks the shipped copy is what it writes.

The scene, z up, ground at z = 0: a ground grid 12 x 12 units, an icosphere (r = 1) resting on it, a torus
standing upright in front of the sphere (so it occludes it from the front cameras), a box and a capsule
behind. About 50k triangles.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import trimesh

#: The shipped calibration, as package data.
DEMO_CALIBRATION = Path(__file__).resolve().parent / "data" / "demo_cameras.json"

#: Name under which the demo mesh is reported in summaries and messages.
DEMO_MESH_NAME = "builtin:demo"


def _ground(size: float = 12.0, cells: int = 60) -> trimesh.Trimesh:
    """A square grid of ``cells`` x ``cells`` quads (two triangles each) at z = 0, normals up."""
    g = np.linspace(-size / 2, size / 2, cells + 1)
    x, y = np.meshgrid(g, g)
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    i, j = np.meshgrid(np.arange(cells), np.arange(cells))
    a = (j * (cells + 1) + i).ravel()
    b, c, d = a + 1, a + cells + 2, a + cells + 1
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return trimesh.Trimesh(verts, faces, process=False)


def demo_mesh() -> trimesh.Trimesh:
    """The demo scene as one mesh (parts concatenated in a fixed order: ground, sphere, torus, box, capsule)."""
    parts = [_ground()]
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    sphere.apply_translation([0.0, 0.0, 1.0])
    parts.append(sphere)
    torus = trimesh.creation.torus(major_radius=0.9, minor_radius=0.25, major_sections=128, minor_sections=64)
    torus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    torus.apply_translation([0.3, -2.0, 1.15])
    parts.append(torus)
    box = trimesh.creation.box(extents=[1.2, 1.2, 1.6])
    box.apply_transform(trimesh.transformations.rotation_matrix(0.5, [0, 0, 1]))
    box.apply_translation([-2.2, 1.4, 0.8])
    parts.append(box)
    capsule = trimesh.creation.capsule(height=1.6, radius=0.4, count=[48, 48])
    capsule.apply_translation([2.0, 1.8, -capsule.bounds[0, 2]])  # resting on the ground
    parts.append(capsule)
    verts, faces, offset = [], [], 0
    for p in parts:
        verts.append(np.asarray(p.vertices, dtype=np.float64))
        faces.append(np.asarray(p.faces, dtype=np.int64) + offset)
        offset += len(p.vertices)
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


# ------------------------------------------------------------------------------------------- cameras
#: The demo views: name, eye, target. Six around the scene, one high, one low behind the torus.
_DEMO_VIEWS = (
    ("front", (0.5, -8.0, 2.2), (0.0, 0.0, 0.9)),
    ("front_left", (-6.0, -5.5, 3.0), (0.0, 0.0, 0.9)),
    ("left", (-8.0, 0.5, 2.5), (0.0, 0.5, 0.8)),
    ("back", (1.0, 8.0, 3.5), (0.0, 0.5, 0.8)),
    ("right", (8.0, -1.0, 2.0), (0.0, 0.0, 0.9)),
    ("top", (0.5, -1.5, 11.0), (0.0, 0.0, 0.0)),
)
#: The view with OpenCV radial-tangential distortion (k1 k2 p1 p2), like a real phone capture.
_DISTORTED = ("front_wide", (2.5, -6.5, 1.6), (0.0, 0.0, 1.0), (-0.12, 0.03, 0.0008, -0.0005))

_WIDTH, _HEIGHT, _FOCAL = 640, 480, 560.0


def demo_calibration() -> dict:
    """The transforms.json document of the demo views (what ``write_demo_calibration`` writes)."""
    from calib import Camera

    base = Camera([[_FOCAL, 0, (_WIDTH - 1) / 2], [0, _FOCAL, (_HEIGHT - 1) / 2], [0, 0, 1]],
                  width=_WIDTH, height=_HEIGHT)

    from .poses import look_at_pose

    def c2w(eye, target):
        R, t = look_at_pose(eye, target)
        return base.with_pose(R, t).to_opengl_c2w().round(12).tolist()

    # instant-ngp's pixel convention: the centre of the top-left pixel is (0.5, 0.5).
    frames = [{"file_path": f"images/{name}.png", "transform_matrix": c2w(eye, target)}
              for name, eye, target in _DEMO_VIEWS]
    name, eye, target, (k1, k2, p1, p2) = _DISTORTED
    frames.insert(1, {"file_path": f"images/{name}.png", "fl_x": 430.0, "fl_y": 430.0,
                      "k1": k1, "k2": k2, "p1": p1, "p2": p2, "transform_matrix": c2w(eye, target)})
    return {"camera_model": "OPENCV", "w": _WIDTH, "h": _HEIGHT, "fl_x": _FOCAL, "fl_y": _FOCAL,
            "cx": _WIDTH / 2, "cy": _HEIGHT / 2, "frames": frames}


def demo_calibration_text() -> str:
    """``demo_calibration()`` as JSON text, one matrix row per line."""
    doc = demo_calibration()
    text = json.dumps(doc, indent=1)
    # Put each 4-number matrix row on one line.
    return re.sub(r"\[\s*([^\[\]]*?)\s*\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def write_demo_calibration(path=DEMO_CALIBRATION) -> None:
    """Write the demo transforms.json (how ``visibility/data/demo_cameras.json`` was made)."""
    Path(path).write_text(demo_calibration_text())


def demo_cameras():
    """The cameras of the shipped calibration, read by ``calib.load_cameras``."""
    from calib import load_cameras

    return load_cameras(DEMO_CALIBRATION)


# ------------------------------------------------------------------------- placing, scaling (for tests)
def cameras_focus(cameras) -> np.ndarray:
    """(3,) the point nearest, in least squares, to every camera's optical axis: where a capture looks."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.R[2]  # optical axis (camera z) in the world frame
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.center
    return np.linalg.lstsq(A, b, rcond=None)[0]


def place_mesh(mesh, cameras, fraction: float = 0.5) -> trimesh.Trimesh:
    """A copy of ``mesh`` centred on ``cameras_focus(cameras)``, scaled so its bounding-box diagonal is
    ``fraction`` of the median camera distance to that point (it then fills a good part of each view)."""
    tm = mesh.copy() if isinstance(mesh, trimesh.Trimesh) else trimesh.load(mesh, process=False, force="mesh")
    focus = cameras_focus(cameras)
    dist = float(np.median([np.linalg.norm(c.center - focus) for c in cameras]))
    lo, hi = tm.bounds
    scale = fraction * dist / float(np.linalg.norm(hi - lo))
    verts = (np.asarray(tm.vertices, dtype=np.float64) - (lo + hi) / 2) * scale + focus
    return trimesh.Trimesh(verts, tm.faces, process=False)


