"""Benchmark the BVH path (``visibility.accel.bvh``) against Open3D and Embree (embreex) on random rays.

The scene: the Stanford bunny (../shared/data/meshes/stanford-bunny.obj, or $VISIBILITY_DATA/meshes),
centred and scaled to a maximum extent of 1. The rays: origins uniform on a sphere of radius 2 around
it, directions towards points uniform in its bounding box (so most rays cross the box and ~60 % hit).
Every engine casts the same rays; the rounds are interleaved (ours, Open3D, embreex, ours, ...) so that
a busy machine slows all of them alike, and the best of ``--repeat`` rounds after one warm-up counts.

Open3D's ``RaycastingScene.cast_rays`` works in float32 (vertices and rays converted once, outside
the timing); embreex's ``EmbreeScene.run`` too. Agreement is the share of rays with the same face id
(misses included) as our float64 engine.

Build times are also measured (best of ``--repeat``, wall and CPU) for the bunny, nefertiti
(100k faces), nefertiti subdivided twice by trimesh (1.6M) and 20 side-by-side copies of it (2M);
``--no-big`` skips the large ones.

Usage: python scripts/bench_bvh.py [--rays N] [--repeat K] [--no-big] [--out bench_out/bvh.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(ROOT / "scripts"))

from bench_common import data_dir  # noqa: E402
from visibility.accel.bvh import BVH  # noqa: E402


def load_bunny():
    import trimesh

    path = data_dir() / "meshes" / "stanford-bunny.obj"
    mesh = trimesh.load(path, process=False)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int32)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - 0.5 * (lo + hi)) / (hi - lo).max()
    return v, f, str(path)


def build_meshes(big=True):
    """(name, vertices, faces) for the build-time table."""
    import trimesh

    v, f, _ = load_bunny()
    out = [("stanford-bunny", v, f)]
    m = trimesh.load(data_dir() / "meshes" / "nefertiti.obj", process=False)
    v = np.asarray(m.vertices, dtype=np.float64)
    f = np.asarray(m.faces, dtype=np.int32)
    out.append(("nefertiti", v, f))
    if big:
        v2, f2 = trimesh.remesh.subdivide(v, f)
        v2, f2 = trimesh.remesh.subdivide(v2, f2)
        out.append(("nefertiti subdivided x2", v2, f2.astype(np.int32)))
        size = float((v.max(axis=0) - v.min(axis=0)).max())
        vc = np.concatenate([v + [1.1 * size * (k % 5), 1.1 * size * (k // 5), 0.0] for k in range(20)])
        fc = np.concatenate([f + k * len(v) for k in range(20)]).astype(np.int32)
        out.append(("nefertiti x20 copies", vc, fc))
    return out


def build_times(repeat, big=True):
    rows = []
    for name, v, f in build_meshes(big):
        ok = np.ones(len(f), bool)
        walls, cpus, phases = [], [], []
        for _ in range(repeat):
            c0 = time.process_time()
            b = BVH(v, f, ok)
            cpus.append(time.process_time() - c0)
            walls.append(b.build_s)
            phases.append(b.build_phases_s)
        k = int(np.argmin(walls))
        rows.append({"mesh": name, "faces": int(len(f)), "build_s_best": walls[k], "build_s_all": walls,
                     "cpu_s_best": min(cpus), "phases_s": phases[k], "records": int(len(b.records)),
                     "depth": b.depth})
        del b
    return rows


def random_rays(vertices, n, seed=0):
    """Origins uniform on the sphere of radius 2, unit directions to uniform points of the bbox."""
    rng = np.random.default_rng(seed)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    o = rng.normal(size=(n, 3))
    o = 2.0 * o / np.linalg.norm(o, axis=1, keepdims=True)
    target = lo + rng.random((n, 3)) * (hi - lo)
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


class Ours:
    name = "visibility BVH (float64)"

    def __init__(self, v, f):
        t0 = time.perf_counter()
        self.bvh = BVH(v, f, np.ones(len(f), bool))
        self.build_s = time.perf_counter() - t0

    def prepare(self, o, d):
        self.o, self.d, self.ok = o, d, np.ones(len(o), bool)

    def cast(self):
        return self.bvh.cast(self.o, self.d, self.ok, False)[0]


class Open3D:
    name = "Open3D RaycastingScene (float32)"

    def __init__(self, v, f):
        import open3d as o3d

        self.o3d = o3d
        t0 = time.perf_counter()
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
        self.build_s = time.perf_counter() - t0  # Embree builds lazily: the first cast includes it

    def prepare(self, o, d):
        self.rays = self.o3d.core.Tensor(np.hstack([o, d]).astype(np.float32))

    def cast(self):
        ids = self.scene.cast_rays(self.rays)["primitive_ids"].numpy().astype(np.int64)
        ids[ids == self.o3d.t.geometry.RaycastingScene.INVALID_ID] = -1
        return ids


class Embreex:
    name = "embreex EmbreeScene.run (float32)"

    def __init__(self, v, f):
        from embreex import mesh_construction, rtcore_scene

        t0 = time.perf_counter()
        self.scene = rtcore_scene.EmbreeScene()
        self.mesh = mesh_construction.TriangleMesh(self.scene, v[f].astype(np.float32))
        self.build_s = time.perf_counter() - t0

    def prepare(self, o, d):
        self.o, self.d = o.astype(np.float32), d.astype(np.float32)

    def cast(self):
        return np.asarray(self.scene.run(self.o, self.d), dtype=np.int64)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=10**6)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="bench_out/bvh.json")
    ap.add_argument("--no-big", action="store_true", help="skip the 1.6M and 2M face builds")
    args = ap.parse_args(argv)

    import numba

    v, f, path = load_bunny()
    o, d = random_rays(v, args.rays)
    engines = [Ours(v, f)]
    # second build: the first one may include loading the numba cache
    engines[0] = Ours(v, f)
    for cls in (Open3D, Embreex):
        try:
            engines.append(cls(v, f))
        except ImportError as exc:
            print(f"skipping {cls.name}: {exc}")
    for e in engines:
        e.prepare(o, d)
        e.ids = e.cast()  # warm-up (and Embree's lazy build)
    times = {e.name: [] for e in engines}
    cpu = {e.name: [] for e in engines}
    for _ in range(args.repeat):
        for e in engines:
            t0, c0 = time.perf_counter(), time.process_time()
            e.cast()
            times[e.name].append(time.perf_counter() - t0)
            cpu[e.name].append(time.process_time() - c0)

    ours = engines[0]
    rows = []
    for e in engines:
        best = min(times[e.name])
        rows.append({
            "engine": e.name,
            "build_s": e.build_s,
            "cast_s_best": best,
            "cast_s_all": times[e.name],
            "mrays_per_s": args.rays / best / 1e6,
            "cpu_s_best": min(cpu[e.name]),
            "mrays_per_cpu_s": args.rays / min(cpu[e.name]) / 1e6,
            "hit_fraction": float((e.ids >= 0).mean()),
            "same_face_as_ours": float((e.ids == ours.ids).mean()),
        })
    for r in rows:
        r["ours_over_this"] = rows[0]["mrays_per_s"] / r["mrays_per_s"]
        r["ours_over_this_cpu"] = rows[0]["mrays_per_cpu_s"] / r["mrays_per_cpu_s"]

    print(f"mesh {path}: {len(f)} faces, {args.rays} rays, best of {args.repeat}, "
          f"{numba.get_num_threads()} numba threads, {os.cpu_count()} CPUs")
    print(f"BVH: {ours.bvh.n_nodes} nodes, {len(ours.bvh.records)} records, depth {ours.bvh.depth}")
    print("Mrays/s: wall clock; Mrays/cpu-s: per CPU second of all threads (less sensitive to a busy machine)")
    print(f"{'engine':36s} {'build s':>8s} {'Mrays/s':>8s} {'ours/this':>9s} {'Mrays/cpu-s':>11s} "
          f"{'ours/this':>9s} {'hit':>6s} {'same id':>8s}")
    for r in rows:
        print(f"{r['engine']:36s} {r['build_s']:8.3f} {r['mrays_per_s']:8.2f} {r['ours_over_this']:9.2f} "
              f"{r['mrays_per_cpu_s']:11.2f} {r['ours_over_this_cpu']:9.2f} {r['hit_fraction']:6.3f} "
              f"{r['same_face_as_ours']:8.5f}")
    builds = build_times(args.repeat, big=not args.no_big)
    print(f"\nBVH build, best of {args.repeat} (wall; CPU of all threads)")
    print(f"{'mesh':26s} {'faces':>9s} {'build s':>8s} {'cpu s':>7s}  phases (s)")
    for r in builds:
        ph = ", ".join(f"{k} {v:.3f}" for k, v in r["phases_s"].items())
        print(f"{r['mesh']:26s} {r['faces']:9d} {r['build_s_best']:8.3f} {r['cpu_s_best']:7.3f}  {ph}")
    try:
        load = os.getloadavg()[0]
        print(f"load average (1 min) at the end: {load:.2f}")
    except OSError:
        load = None
    out = Path(args.out)
    if not out.is_absolute():
        out = ROOT / out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "mesh": path, "faces": int(len(f)), "rays": args.rays, "repeat": args.repeat,
        "numba_threads": numba.get_num_threads(), "cpus": os.cpu_count(), "machine": platform.processor(),
        "load_average_1min": load,
        "bvh": {"nodes": ours.bvh.n_nodes, "records": int(len(ours.bvh.records)), "depth": ours.bvh.depth},
        "results": rows,
        "builds": builds,
    }, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
