"""What the benchmark scripts share: where the data is, timing, and the peers run on the same rays.

Peers: Open3D ``RaycastingScene``, Embree through embreex, Mitsuba 3 (``llvm_ad_rgb``,
``ray_intersect_preliminary``) on rays, and pyrender's depth on a camera. Each ``peer_*`` returns
``(run, label)``, or ``(None, why)`` when the peer is not installed; ``run(origins, dirs)`` returns
(face ids, t) with -1 (or a face count and over) for a miss.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from visibility.mesh import load_mesh  # noqa: E402

def data_dir() -> Path:
    return Path(os.environ.get("VISIBILITY_DATA", ROOT.parent / "shared" / "data"))


def best_of(fn, repeat=3):
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def unit_mesh(path):
    mesh = load_mesh(path)
    lo, hi = mesh.bounds
    v = (mesh.vertices - (lo + hi) / 2) / (hi - lo).max()
    return v, mesh.faces


def write_json(out, result: dict, indent: int = 1) -> Path:
    """``result`` as JSON at ``out`` (a temporary file renamed over it), folders made; the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=indent))
    os.replace(tmp, out)
    return out


def peer_open3d(vertices, faces):
    try:
        import open3d as o3d
    except Exception as exc:  # missing, or its libusb dependency absent
        return None, f"open3d unavailable ({type(exc).__name__})"
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))

    def run(origins, dirs):
        rays = o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32))
        ans = scene.cast_rays(rays)
        return ans["primitive_ids"].numpy().astype(np.int64), ans["t_hit"].numpy()

    return run, "open3d " + o3d.__version__


def peer_embree(vertices, faces):
    try:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh
    except Exception as exc:
        return None, f"embreex unavailable ({type(exc).__name__})"
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, vertices.astype(np.float32)[faces])

    def run(origins, dirs):
        res = scene.run(origins.astype(np.float32), dirs.astype(np.float32), output=1)
        return np.asarray(res["primID"]).astype(np.int64), np.asarray(res["tfar"])

    return run, "embreex"


def peer_mitsuba(vertices, faces):
    try:
        import drjit as dr
        import mitsuba as mi
        mi.set_variant("llvm_ad_rgb")
    except Exception as exc:
        return None, f"mitsuba unavailable ({type(exc).__name__})"
    mesh = mi.Mesh("m", len(vertices), len(faces))
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(vertices.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    params.update()
    scene = mi.load_dict({"type": "scene", "m": mesh})

    def run(origins, dirs):
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(origins[:, k].astype(np.float32)) for k in range(3)]),
                       mi.Vector3f(*[mi.Float(dirs[:, k].astype(np.float32)) for k in range(3)]))
        pi = scene.ray_intersect_preliminary(ray)
        t = np.asarray(pi.t)
        prim = np.asarray(pi.prim_index).astype(np.int64)
        dr.eval()
        return np.where(np.isfinite(t), prim, -1), t

    return run, "mitsuba " + mi.__version__


def peer_pyrender_depth(vertices, faces, camera):
    try:
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        import pyrender
        import trimesh
    except Exception as exc:
        return None, f"pyrender unavailable ({type(exc).__name__})"
    try:
        c = camera.center
        tm = trimesh.Trimesh(vertices - c, faces, process=False)
        scene = pyrender.Scene()
        scene.add(pyrender.Mesh.from_trimesh(tm, smooth=False))
        cam = pyrender.IntrinsicsCamera(camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5, znear=0.05, zfar=10)
        pose = np.eye(4)
        pose[:3, :3] = camera.R.T @ np.diag([1, -1, -1])
        scene.add(cam, pose=pose)
        r = pyrender.OffscreenRenderer(camera.width, camera.height)
    except Exception as exc:
        return None, f"pyrender unavailable ({type(exc).__name__}: {exc})"

    def run():
        return r.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)

    return run, "pyrender " + pyrender.__version__


def face_agreement(ours, theirs):
    both = (ours >= 0) | (theirs >= 0)
    return float((ours[both] == theirs[both]).mean()) if both.any() else 1.0


#: The peers that cast rays, by name.
RAY_PEERS = {"open3d": peer_open3d, "embree": peer_embree, "mitsuba": peer_mitsuba}


def time_ray_peers(vertices, faces, origins, dirs, our_face_id, t_ours, repeat, names=tuple(RAY_PEERS)) -> dict:
    """Per ray peer of ``names``: its label, best time of ``repeat``, Mrays/s, ratio to ``t_ours`` and face
    agreement with ``our_face_id`` on the same rays (only the label when it is not installed)."""
    n = len(origins)
    rows = {}
    for peer in names:
        run, label = RAY_PEERS[peer](vertices, faces)
        if run is None:
            rows[peer] = {"label": label}
            continue
        tp = best_of(lambda: run(origins, dirs), repeat)
        fid, _ = run(origins, dirs)
        fid = np.where(fid >= len(faces), -1, fid)
        rows[peer] = {"label": label, "s": tp, "mrays": n / tp / 1e6, "ratio": tp / t_ours,
                      "face_agreement": face_agreement(np.asarray(our_face_id).ravel().astype(np.int64), fid)}
    return rows
