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
sys.path.insert(0, str(ROOT / "scripts"))

from calib import Camera  # noqa: E402
from visibility import Scene  # noqa: E402
from bench_common import best_of, data_dir, peer_pyrender_depth, time_ray_peers, unit_mesh, write_json  # noqa: E402


def camera_for(width, height, distance, f_factor=1.2, direction=(0.3, -1.0, 0.25)):
    f = f_factor * width
    K = [[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]]
    d = np.asarray(direction, float)
    eye = distance * d / np.linalg.norm(d)
    return Camera(K, width=width, height=height).look_at(eye, (0, 0, 0), up=(0, 0, 1))


# ------------------------------------------------------------------------------------------ cases
def bench_camera_case(name, vertices, faces, camera, repeat, peers=("open3d", "embree", "mitsuba", "pyrender")):
    scene = Scene((vertices, faces))
    n = camera.width * camera.height
    t_ours = best_of(lambda: scene.cast(camera), repeat)
    hits = scene.cast(camera)
    row = {"case": name, "faces": int(len(faces)), "pixels": n, "ours_s": t_ours,
           "ours_mrays": n / t_ours / 1e6, "path": hits.stats["path"], "peers": {}}
    origins, dirs, valid = camera.pixel_rays()
    if "pyrender" in peers:
        run, label = peer_pyrender_depth(vertices, faces, camera)
        if run is None:
            row["peers"]["pyrender"] = {"label": label}
        else:
            tp = best_of(run, repeat)
            row["peers"]["pyrender"] = {"label": label, "s": tp, "mrays": n / tp / 1e6, "ratio": tp / t_ours}
    row["peers"].update(time_ray_peers(vertices, faces, origins, dirs, hits.face_id, t_ours, repeat,
                                       [p for p in peers if p != "pyrender"]))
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
    row["peers"] = time_ray_peers(vertices, faces, o, d, ours.face_id, t_ours, repeat)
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
    print(f"\nwrote {write_json(args.out, result, indent=2)}")


if __name__ == "__main__":
    main()
