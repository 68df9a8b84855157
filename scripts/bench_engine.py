"""Engine benchmark: ``Scene.cast(camera)`` and ``Scene.cast_rays`` against peers on the same rays.

Prints a table and writes JSON. Peers (Open3D RaycastingScene, Embree via embreex, Mitsuba 3
``llvm_ad_rgb`` ``ray_intersect_preliminary``, pyrender depth) are measured in the same run, best of 3
after a warm-up, and reported as ratios: absolute times on these shared 2-core machines are not stable.

    python scripts/bench_engine.py [--quick] [--out bench_out/engine.json] [--skip-big] [--skip-cold]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib import Camera  # noqa: E402
from visibility import Scene  # noqa: E402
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


def camera_for(width, height, distance, f_factor=1.2, direction=(0.3, -1.0, 0.25)):
    f = f_factor * width
    K = [[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]]
    d = np.asarray(direction, float)
    eye = distance * d / np.linalg.norm(d)
    return Camera(K, width=width, height=height).look_at(eye, (0, 0, 0), up=(0, 0, 1))


# ------------------------------------------------------------------------------------------ peers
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


# ------------------------------------------------------------------------------------------ cases
def bench_camera_case(name, vertices, faces, camera, repeat, peers=("open3d", "embree", "mitsuba", "pyrender")):
    scene = Scene((vertices, faces))
    n = camera.width * camera.height
    t_ours = best_of(lambda: scene.cast(camera), repeat)
    hits = scene.cast(camera)
    row = {"case": name, "faces": int(len(faces)), "pixels": n, "ours_s": t_ours,
           "ours_mrays": n / t_ours / 1e6, "path": hits.stats["path"], "peers": {}}
    origins, dirs, valid = camera.pixel_rays()
    for peer in peers:
        if peer == "pyrender":
            run, label = peer_pyrender_depth(vertices, faces, camera)
            if run is None:
                row["peers"][peer] = {"label": label}
                continue
            tp = best_of(run, repeat)
            row["peers"][peer] = {"label": label, "s": tp, "mrays": n / tp / 1e6, "ratio": tp / t_ours}
            continue
        make = {"open3d": peer_open3d, "embree": peer_embree, "mitsuba": peer_mitsuba}[peer]
        run, label = make(vertices, faces)
        if run is None:
            row["peers"][peer] = {"label": label}
            continue
        tp = best_of(lambda: run(origins, dirs), repeat)
        fid, _ = run(origins, dirs)
        fid = np.where(fid >= len(faces), -1, fid)
        row["peers"][peer] = {"label": label, "s": tp, "mrays": n / tp / 1e6, "ratio": tp / t_ours,
                              "face_agreement": face_agreement(hits.face_id.ravel().astype(np.int64), fid)}
    return row


def bench_random_rays(name, vertices, faces, n_rays, repeat, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = vertices.min(0), vertices.max(0)
    centre = (lo + hi) / 2
    o = rng.normal(size=(n_rays, 3))
    o = centre + 2.0 * np.linalg.norm(hi - lo) / 2 * o / np.linalg.norm(o, axis=1, keepdims=True)
    target = lo + rng.random((n_rays, 3)) * (hi - lo)
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scene = Scene((vertices, faces))
    t_build = time.perf_counter()
    _ = scene.bvh
    t_build = time.perf_counter() - t_build
    t_ours = best_of(lambda: scene.cast_rays(o, d), repeat)
    ours = scene.cast_rays(o, d)
    row = {"case": name, "faces": int(len(faces)), "rays": n_rays, "bvh_build_s": t_build, "ours_s": t_ours,
           "ours_mrays": n_rays / t_ours / 1e6, "peers": {}}
    for peer, make in (("open3d", peer_open3d), ("embree", peer_embree), ("mitsuba", peer_mitsuba)):
        run, label = make(vertices, faces)
        if run is None:
            row["peers"][peer] = {"label": label}
            continue
        tp = best_of(lambda: run(o, d), repeat)
        fid, _ = run(o, d)
        fid = np.where(fid >= len(faces), -1, fid)
        row["peers"][peer] = {"label": label, "s": tp, "mrays": n_rays / tp / 1e6, "ratio": tp / t_ours,
                              "face_agreement": face_agreement(ours.face_id.astype(np.int64), fid)}
    return row


def bench_growth(vertices, faces, base_w, base_h, repeat):
    """Cost growth: time as faces double (fixed pixels) and as pixels double (fixed faces)."""
    import trimesh
    rows = []
    tm = trimesh.Trimesh(vertices, faces, process=False)
    meshes = [(tm.vertices, tm.faces)]
    for _ in range(2):
        tm = tm.subdivide()
        meshes.append((tm.vertices, tm.faces))
    for v, f in meshes:
        cam = camera_for(base_w, base_h, 1.6)
        scene = Scene((np.asarray(v), np.asarray(f)))
        t = best_of(lambda: scene.cast(cam), repeat)
        rows.append({"faces": int(len(f)), "pixels": base_w * base_h, "s": t})
    v, f = meshes[-1]
    scene = Scene((np.asarray(v), np.asarray(f)))
    for s in (0.5, 0.71, 1.0):
        w, h = int(base_w * s) // 2 * 2, int(base_h * s) // 2 * 2
        cam = camera_for(w, h, 1.6)
        t = best_of(lambda: scene.cast(cam), repeat)
        rows.append({"faces": int(len(f)), "pixels": w * h, "s": t})
    return rows


def bench_big(vertices, faces, repeat):
    import trimesh
    tm = trimesh.Trimesh(vertices, faces, process=False)
    while len(tm.faces) < 2_000_000:
        tm = tm.subdivide()
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    cam = camera_for(3840, 2160, 1.6, f_factor=1.0)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    scene = Scene((v, f))
    t_scene = time.perf_counter() - t0
    t = best_of(lambda: scene.cast(cam), repeat)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"case": "nefertiti subdivided @3840x2160", "faces": int(len(f)), "pixels": 3840 * 2160,
            "scene_s": t_scene, "cast_s": t, "mrays": 3840 * 2160 / t / 1e6,
            "peak_rss_mib": rss1 / 1024, "rss_growth_mib": (rss1 - rss0) / 1024,
            "s_per_mface": t / (len(f) / 1e6), "s_per_mpixel": t / (3840 * 2160 / 1e6)}


COLD = """
import time; t0 = time.perf_counter()
import numpy as np
from calib import Camera
from visibility import Scene
import trimesh
m = trimesh.creation.icosphere(4)
cam = Camera([[600, 0, 319.5], [0, 600, 239.5], [0, 0, 1]], width=640, height=480).look_at((0, -4, 0), (0, 0, 0))
h = Scene(m).cast(cam)
print(time.perf_counter() - t0)
"""


def bench_cold():
    out = {}
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        env_empty = dict(env, NUMBA_CACHE_DIR=tmp)
        for label, e in (("empty_cache", env_empty), ("warm_cache", env_empty)):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", COLD], env=e, capture_output=True, text=True, cwd=ROOT)
            wall = time.perf_counter() - t0
            out[label] = {"process_s": wall, "in_script_s": float(res.stdout.strip().splitlines()[-1])
                          if res.returncode == 0 else None, "error": res.stderr[-300:] if res.returncode else None}
    return out


def print_table(rows):
    print(f"{'case':42s} {'faces':>9s} {'rays':>9s} {'ours Mr/s':>10s}  peers (Mrays/s, speed ratio ours/peer, face agreement)")
    for r in rows:
        peers = []
        for k, p in r["peers"].items():
            if "mrays" in p:
                agree = f" {100 * p['face_agreement']:.2f}%" if "face_agreement" in p else ""
                peers.append(f"{k} {p['mrays']:.1f} ({p['ratio']:.2f}x{agree})")
            else:
                peers.append(f"{k}: {p['label']}")
        n = r.get("pixels", r.get("rays"))
        print(f"{r['case']:42s} {r['faces']:9d} {n:9d} {r['ours_mrays']:10.1f}  " + "; ".join(peers))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no big mesh, no cold start")
    ap.add_argument("--out", default=str(ROOT / "bench_out" / "engine.json"))
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--skip-rays", action="store_true")
    args = ap.parse_args(argv)
    repeat = 2 if args.quick else 3
    meshes = data_dir() / "meshes"
    result = {"machine": {"cpus": os.cpu_count()}, "cases": []}

    bunny_v, bunny_f = unit_mesh(meshes / "stanford-bunny.obj")
    cam = camera_for(1280, 960, 1.6)
    result["cases"].append(bench_camera_case("bunny cast(camera) 1280x960", bunny_v, bunny_f, cam, repeat))
    if not args.skip_rays:
        result["cases"].append(bench_random_rays("bunny cast_rays 1e6 random", bunny_v, bunny_f, 10**6, repeat))
    nef_v, nef_f = unit_mesh(meshes / "nefertiti.obj")
    cam = camera_for(1920, 1080, 1.6, f_factor=1.0)
    result["cases"].append(bench_camera_case("nefertiti cast(camera) 1920x1080", nef_v, nef_f, cam, repeat))
    print_table(result["cases"])
    if not args.quick:
        result["growth"] = bench_growth(nef_v, nef_f, 1920, 1080, repeat)
        print("\ncost growth (nefertiti):")
        for g in result["growth"]:
            print(f"  faces {g['faces']:9d} pixels {g['pixels']:9d}  {g['s'] * 1e3:8.1f} ms")
    if not (args.quick or args.skip_big):
        big = bench_big(nef_v, nef_f, repeat)
        result["big"] = big
        print(f"\n{big['case']}: {big['faces']} faces, cast {big['cast_s']:.3f} s ({big['mrays']:.1f} Mrays/s), "
              f"scene {big['scene_s']:.3f} s, peak RSS {big['peak_rss_mib']:.0f} MiB")
    if not (args.quick or args.skip_cold):
        result["cold_start"] = bench_cold()
        print("\ncold start:", json.dumps(result["cold_start"]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
