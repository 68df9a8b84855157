"""Scene-zoo benchmark: ``Scene.cast(camera)`` on every kind of scene users cast, against peers on the same rays.

The scenes (``visibility.zoo``): objects in front, a camera inside a closed mesh, a furnished room, an object on a
large ground seen from eye height, a street canyon, nadir and oblique views over a 1M-face terrain, a 6.4M-face
mesh seen whole and in close-up, and the room and inside-mesh views again through the OpenCV sample and the fox
distortions. Each scene runs in its own process (so that its peak memory is its own); in it, our cast and the
peers' (Open3D ``RaycastingScene``, Embree through embreex, Mitsuba 3 ``llvm_ad_rgb``) on the same rays are timed
round robin, best of ``--repeat`` after a warm-up, so that load from other processes falls on all of them alike.
Ratios are peer time / our time (> 1: we are faster). Both of our paths are timed as well (forced), to check the
path rule: the chosen one must be within 10 % of the faster.

Also measured: the close-up against the same view of only the faces it sees, the per-pixel cost of each view of
the built-in demo, the fox frames with nefertiti around the cameras against the same frames with it in front,
and the growth of the cost with the faces in view and with the pixels.

    python scripts/bench_scenes.py [--quick] [--repeat 3] [--out bench_out/scenes.json] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench_common import data_dir, write_json  # noqa: E402

PEERS = ("open3d", "embree", "mitsuba")


def _mesh(name):
    from visibility.mesh import load_mesh

    m = load_mesh(data_dir() / "meshes" / name)
    return m.vertices, m.faces


def _calib(name):
    import calib

    return calib.load_cameras(data_dir() / "calib" / name)


# ---------------------------------------------------------------------------------------- the scenes
def build(name, quick=False):
    """The ZooScene called ``name`` (see ``SCENES``)."""
    from visibility import zoo

    if name == "bunny":
        return zoo.object_in_front("bunny", *_mesh("stanford-bunny.obj"))
    if name == "nefertiti":
        return zoo.object_in_front("nefertiti", *_mesh("nefertiti.obj"))
    if name == "inside":
        return zoo.inside_mesh("inside nefertiti", *_mesh("nefertiti.obj"))
    if name in ("room", "room ocv", "room fox"):
        furniture = [_mesh(m) for m in ("stanford-bunny.obj", "cow.obj", "teapot.obj", "homer.obj",
                                         "rocker-arm.obj", "spot.obj")]
        sc = zoo.room(furniture)
    elif name in ("inside ocv", "inside fox"):
        sc = zoo.inside_mesh("inside nefertiti", *_mesh("nefertiti.obj"))
    elif name == "ground":
        return zoo.object_on_ground(*_mesh("stanford-bunny.obj"), cells=256)
    elif name == "street":
        return zoo.street()
    elif name == "terrain":
        return zoo.terrain(cells=400 if quick else 708)
    elif name in ("dense whole", "dense closeup"):
        d = zoo.dense_whole(*_mesh("nefertiti.obj"), n_faces=1_500_000 if quick else 6_000_000)
        return d if name == "dense whole" else zoo.dense_closeup(d)
    elif name == "pano room":
        from calib import Camera

        furniture = [_mesh(m) for m in ("stanford-bunny.obj", "cow.obj", "teapot.obj", "homer.obj",
                                         "rocker-arm.obj", "spot.obj")]
        sc = zoo.room(furniture)
        pano = Camera.equirectangular(2048, 1024)
        sc.cameras = [Camera(pano.K, pano.dist, pano.model, pano.width, pano.height).look_at(
            c.center, c.center + c.R[2], name=c.name) for c in sc.cameras[:2]]
        sc.name = name
        sc.note += ", seen by a 2048x1024 equirectangular camera (the whole sphere)"
        return sc
    elif name == "fisheye inside":
        sc = zoo.inside_mesh("fisheye inside", *_mesh("nefertiti.obj"))
        model = calib_fisheye = _calib("basalt/tumvi_512_ds_calib.json")[0]
        sc.cameras = [zoo.with_intrinsics(c, calib_fisheye, c.name) for c in sc.cameras]
        sc.note += f", through the TUM-VI double-sphere fisheye ({np.rad2deg(2 * model.max_angle):.0f} degrees)"
        return sc
    else:
        raise KeyError(name)
    # the distorted variants: the same poses through a real calibration's intrinsics
    if name.endswith("ocv"):
        model = _calib("opencv_sample_out_camera_data.yml")[0].scaled(2.0)  # 1280x960
        label = "OpenCV sample distortion"
    elif name.endswith("fox"):
        model = _calib("nerf_transforms_instant_ngp_fox.json")[0]  # 1080x1920
        label = "fox distortion"
    else:
        return sc
    sc.cameras = [zoo.with_intrinsics(c, model, c.name) for c in sc.cameras]
    sc.name = name
    sc.note += f", through the {label}"
    return sc


SCENES = ("bunny", "nefertiti", "inside", "room", "ground", "street", "terrain", "dense whole",
          "dense closeup", "room ocv", "room fox", "inside ocv", "inside fox", "pano room", "fisheye inside")


# ------------------------------------------------------------------------------------------- timing
def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


#: Pause before each timed call: the peers' thread pools (TBB, Dr.Jit) spin for a while after their work,
#: and would take cores from whatever runs next.
SETTLE_S = 0.25


def round_robin(fns, repeat):
    """Best wall and CPU seconds of each callable, after a warm-up, taking them in turn (each round in
    another order, each call after a pause of SETTLE_S)."""
    for fn in fns.values():
        fn()
    best = {k: (np.inf, np.inf) for k in fns}
    keys = list(fns)
    for r in range(repeat):
        for k in keys[r % len(keys):] + keys[:r % len(keys)]:
            time.sleep(SETTLE_S)
            wall, cpu, _ = _timed(fns[k])
            if wall < best[k][0]:
                best[k] = (wall, cpu)
    return best


def box_pairs_per_pixel(scene, camera):
    """(face, pixel) pairs that pass the box test, per pixel: the work the tile path's pixel loop faces
    before its pretests and early outs (from the same culling and regions as the cast)."""
    from visibility.accel import frustum, views

    K = camera.K
    fx, skew, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    if camera.has_distortion:
        xy, valid, sp = scene._undistorted_grid(camera)
        rect = sp.rect
    else:
        rect = views.pinhole_rect(camera.width, camera.height)
    cand = frustum.cull_faces(scene.mesh.vertices, camera.center, scene.mesh.faces, scene.face_ok, camera.R,
                              fx, skew, cx, fy, cy, rect)
    box, _, keep, _ = frustum.face_regions(scene.mesh.vertices, camera.center, scene.mesh.faces, cand,
                                           scene.face_ok, camera.R, fx, skew, cx, fy, cy, rect, False, True)
    b = box[keep]
    # pixel centres at integers inside each box (undistorted pixels; for a distorted view, an estimate)
    nu = np.maximum(np.floor(b[:, 1]) - np.ceil(b[:, 0]) + 1, 0)
    nv = np.maximum(np.floor(b[:, 3]) - np.ceil(b[:, 2]) + 1, 0)
    return float((nu * nv).sum() / (camera.width * camera.height)), int(len(cand))


def run_scene(name, repeat, quick):
    """Everything measured on one scene (in this process)."""
    from bench_common import RAY_PEERS, face_agreement

    from visibility import Scene

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    sc = build(name, quick)
    t_build = time.perf_counter() - t0
    scene = Scene((sc.vertices, sc.faces))
    out = {"scene": sc.name, "kind": sc.kind, "note": sc.note, "faces": int(sc.n_faces), "build_s": t_build,
           "views": []}
    # our casts first, alone, for the peak memory of our engine
    for cam in sc.cameras:
        scene.cast(cam)
    out["bvh_built"] = scene._bvh is not None
    if out["bvh_built"]:
        out["bvh_build_s"] = scene._bvh.build_s
    rss_ours = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out["peak_rss_ours_mib"] = rss_ours / 1024
    peers = {}
    for peer, make in RAY_PEERS.items():
        run, label = make(sc.vertices, sc.faces)
        peers[peer] = (run, label)
    for cam in sc.cameras:
        origins, dirs, valid = cam.pixel_rays()
        o, d = origins[valid], dirs[valid]
        fns = {"ours": lambda: scene.cast(cam),
               "tiles": lambda: scene.cast(cam, path="tiles"),
               "bvh": lambda: scene.cast(cam, path="bvh")}
        for peer, (run, _) in peers.items():
            if run is not None:
                fns[peer] = (lambda r=run: r(o, d))
        best = round_robin(fns, repeat)
        # the path the timed default casts took (the label and the rule's check): the warm-up forced the BVH
        # path, which builds the scene's BVH, so a view the rule sends there takes it from then on
        hits = scene.cast(cam)
        ours = hits.face_id.ravel()[valid].astype(np.int64)
        if cam.rays_on_plane:
            pairs, after_cull = box_pairs_per_pixel(scene, cam)
        else:  # views of a direction camera: the pixels lie on no grid
            pairs, after_cull = float("nan"), hits.stats["faces_after_cull"]
        n = cam.width * cam.height
        view = {"view": cam.name, "size": f"{cam.width}x{cam.height}", "model": cam.model, "pixels": n,
                "depth_kind": hits.depth_kind, "cube_views": [v["view"] for v in hits.stats.get("views", [])],
                "rays": int(valid.sum()), "hit_fraction": float(hits.mask.mean()), "path": hits.stats["path"],
                "faces_after_cull": after_cull, "faces_in_view": int(hits.stats.get("faces_in_view", after_cull)),
                "faces_per_ray": hits.stats["faces_per_ray"], "box_pairs_per_pixel": pairs,
                "visible_faces": int(len(hits.visible_faces)),
                "ours_s": best["ours"][0], "ours_cpu_s": best["ours"][1], "ours_mrays": n / best["ours"][0] / 1e6,
                "ns_per_pixel": best["ours"][0] / n * 1e9,
                "tiles_s": best["tiles"][0], "bvh_s": best["bvh"][0],
                "rule_vs_best": min(best["ours"][0], best[hits.stats["path"].split("/")[0]][0])
                / min(best["tiles"][0], best["bvh"][0]), "peers": {}}
        # the two paths agree bit for bit (face ids and t), and with the BVH's cast_rays
        for p in ("tiles", "bvh"):
            h = scene.cast(cam, path=p)
            view[f"{p}_bits_equal"] = bool(np.array_equal(h.face_id, hits.face_id) and np.array_equal(h.t, hits.t))
        for peer, (run, label) in peers.items():
            if run is None:
                view["peers"][peer] = {"label": label}
                continue
            fid, _ = run(o, d)
            fid = np.where(fid >= sc.n_faces, -1, fid)
            w, c = best[peer]
            view["peers"][peer] = {"label": label, "s": w, "cpu_s": c, "ratio": w / best["ours"][0],
                                   "cpu_ratio": c / best["ours"][1], "face_agreement": face_agreement(ours, fid)}
        out["views"].append(view)
        print_view(sc.name, view, flush=True)
    if sc.kind == "closeup":
        out["closeup_vs_subset"] = closeup_vs_subset(sc, scene, repeat)
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["rss_start_mib"] = rss0 / 1024
    return out


def closeup_vs_subset(sc, scene, repeat):
    """The close-up against the same view of only the faces it sees (the faces left after culling)."""
    from visibility import Scene
    from visibility.accel import frustum, views

    cam = sc.cameras[0]
    K = cam.K
    cand = frustum.cull_faces(scene.mesh.vertices, cam.center, scene.mesh.faces, scene.face_ok, cam.R,
                              K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2], views.pinhole_rect(cam.width, cam.height))
    sub = Scene((sc.vertices, sc.faces[cand]))
    best = round_robin({"full": lambda: scene.cast(cam), "subset": lambda: sub.cast(cam)}, repeat)
    same = np.array_equal(np.where(sub.cast(cam).face_id >= 0, cand[np.maximum(sub.cast(cam).face_id, 0)], -1),
                          scene.cast(cam).face_id)
    res = {"faces": int(sc.n_faces), "faces_in_view": int(len(cand)), "fraction": len(cand) / sc.n_faces,
           "full_s": best["full"][0], "subset_s": best["subset"][0], "ratio": best["full"][0] / best["subset"][0],
           "same_faces": bool(same)}
    print(f"  close-up: {res['faces_in_view']} of {res['faces']} faces in view ({100 * res['fraction']:.1f} %): "
          f"{1e3 * res['full_s']:.1f} ms against {1e3 * res['subset_s']:.1f} ms for only those faces "
          f"({res['ratio']:.2f}x), same faces {same}", flush=True)
    return res


def print_view(scene_name, v, flush=False):
    peers = "  ".join(f"{k} {p['ratio']:.2f}x" if "ratio" in p else f"{k} -" for k, p in v["peers"].items())
    print(f"{scene_name:16s} {v['view']:8s} {v['size']:>9s} {v['model']:7s} {v['path']:13s} "
          f"{1e3 * v['ours_s']:7.1f} ms ({v['ns_per_pixel']:5.1f} ns/px)  tiles {1e3 * v['tiles_s']:7.1f} "
          f"bvh {1e3 * v['bvh_s']:7.1f} rule {v['rule_vs_best']:.2f}  in view {v['faces_after_cull']:8d} "
          f"pairs/px {v['box_pairs_per_pixel']:6.2f}  {peers}", flush=flush)


# ------------------------------------------------------------------------------- the other measures
def demo_per_pixel(repeat):
    """Per-pixel cost of each view of the built-in demo."""
    from visibility import Scene
    from visibility.demo import demo_cameras, demo_mesh

    scene = Scene(demo_mesh())
    cams = demo_cameras()
    best = round_robin({c.name: (lambda c=c: scene.cast(c)) for c in cams}, repeat)
    rows = {c.name: {"s": best[c.name][0], "ns_per_pixel": best[c.name][0] / (c.width * c.height) * 1e9,
                     "path": scene.cast(c).stats["path"]} for c in cams}
    per_px = [r["ns_per_pixel"] for r in rows.values()]
    res = {"views": rows, "max_over_min": max(per_px) / min(per_px)}
    print("demo views, ns per pixel: " + ", ".join(f"{k} {r['ns_per_pixel']:.0f}" for k, r in rows.items())
          + f"  (max/min {res['max_over_min']:.2f})", flush=True)
    return res


def fox_batch(repeat, n_views=None):
    """The fox frames through nefertiti: in its own coordinates (every camera inside the closed statue),
    against the same frames with the statue placed in front of them (``demo.place_mesh``)."""
    from visibility import Scene
    from visibility.demo import place_mesh

    import trimesh

    cams = _calib("nerf_transforms_instant_ngp_fox.json")
    if n_views:
        cams = cams[:n_views]
    v, f = _mesh("nefertiti.obj")
    around = Scene((v, f))
    placed = place_mesh(trimesh.Trimesh(v, f, process=False), cams)
    front = Scene(placed)
    res = {}
    for label, scene in (("around", around), ("in_front", front)):
        scene.cast(cams[0])
        t0 = time.perf_counter()
        hit = 0.0
        for c in cams:
            hit += scene.cast(c).mask.mean()
        dt = time.perf_counter() - t0
        res[label] = {"views": len(cams), "s_per_view": dt / len(cams), "hit_fraction": hit / len(cams)}
    res["ratio"] = res["around"]["s_per_view"] / res["in_front"]["s_per_view"]
    print(f"fox frames ({len(cams)} views, 1080x1920): {1e3 * res['around']['s_per_view']:.0f} ms per view with "
          f"nefertiti around the cameras (hit {res['around']['hit_fraction']:.2f}), "
          f"{1e3 * res['in_front']['s_per_view']:.0f} ms with it in front (hit {res['in_front']['hit_fraction']:.2f})"
          f": {res['ratio']:.2f}x", flush=True)
    return res


def growth(repeat):
    """Cost growth: the room with its walls subdivided ever finer (faces in view), and the same view at
    several resolutions (pixels)."""
    from visibility import Scene, zoo

    rows = []
    for cells in (16, 32, 64, 128, 256):
        sc = zoo.room((), cells=cells)
        scene = Scene((sc.vertices, sc.faces))
        cam = sc.cameras[0]
        h = scene.cast(cam)
        b = round_robin({"c": lambda: scene.cast(cam)}, repeat)["c"]
        rows.append({"axis": "faces", "faces_after_cull": h.stats["faces_after_cull"], "pixels": cam.width * cam.height,
                     "s": b[0], "path": h.stats["path"]})
    sc = zoo.room((), cells=64)
    scene = Scene((sc.vertices, sc.faces))
    for scale in (0.25, 0.5, 1.0, 2.0):
        cam = sc.cameras[0].scaled(scale)
        h = scene.cast(cam)
        b = round_robin({"c": lambda: scene.cast(cam)}, repeat)["c"]
        rows.append({"axis": "pixels", "faces_after_cull": h.stats["faces_after_cull"],
                     "pixels": cam.width * cam.height, "s": b[0], "path": h.stats["path"]})
    for axis in ("faces", "pixels"):
        sel = [r for r in rows if r["axis"] == axis]
        x = np.log([r["faces_after_cull" if axis == "faces" else "pixels"] for r in sel])
        y = np.log([r["s"] for r in sel])
        slope = float(np.polyfit(x, y, 1)[0])
        print(f"growth with {axis}: " + ", ".join(
            f"{r['faces_after_cull' if axis == 'faces' else 'pixels']} -> {1e3 * r['s']:.1f} ms" for r in sel)
            + f"  (log-log slope {slope:.2f})", flush=True)
        rows.append({"axis": axis, "slope": slope})
    return rows


# ------------------------------------------------------------------------------------------- driver
def _child(args):
    kind, name = args.child
    if kind == "scene":
        res = run_scene(name, args.repeat, args.quick)
    elif kind == "demo":
        res = demo_per_pixel(args.repeat)
    elif kind == "fox":
        res = fox_batch(args.repeat, 12 if args.quick else None)
    else:
        res = growth(args.repeat)
    print("RESULT " + json.dumps(res), flush=True)


def _spawn(kind, name, args):
    cmd = [sys.executable, __file__, "--child", kind, name, "--repeat", str(args.repeat)]
    if args.quick:
        cmd.append("--quick")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    result = None
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            result = json.loads(line[len("RESULT "):])
        else:
            print(line, flush=True)
    if proc.returncode != 0 or result is None:
        print(f"{kind} {name}: failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}", flush=True)
        return {"error": proc.stderr[-2000:]}
    return result


def summary(result):
    """The targets of the scene-zoo issue, checked on this run."""
    views = [(s["scene"], v) for s in result["scenes"] if "views" in s for v in s["views"]]
    worst = {}
    for peer, need in (("open3d", 2.0), ("mitsuba", 1.25)):
        ratios = [(v["peers"][peer]["ratio"], s, v["view"]) for s, v in views if "ratio" in v["peers"].get(peer, {})]
        if ratios:
            r = min(ratios)
            worst[peer] = {"min_ratio": r[0], "scene": r[1], "view": r[2], "target": need, "met": r[0] >= need}
    rule = max((v["rule_vs_best"], s, v["view"]) for s, v in views) if views else None
    bits = all(v["tiles_bits_equal"] and v["bvh_bits_equal"] for _, v in views)
    out = {"worst_peer_ratio": worst, "bits_equal_every_view": bits}
    if rule:
        out["worst_rule_vs_best"] = {"ratio": rule[0], "scene": rule[1], "view": rule[2], "met": rule[0] <= 1.10}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller terrain and dense mesh, fewer fox frames")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench_out" / "scenes.json"))
    ap.add_argument("--only", nargs="*", help="scene names (default: all), or demo, fox, growth")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args)
    names = args.only or list(SCENES) + ["demo", "fox", "growth"]
    result = {"machine": {"cpus": os.cpu_count()}, "quick": args.quick, "repeat": args.repeat, "scenes": []}
    print("ratios: peer time / our time on the same rays (> 1: we are faster); rule: chosen path / faster path")
    for name in names:
        if name == "demo":
            result["demo"] = _spawn("demo", "-", args)
        elif name == "fox":
            result["fox_batch"] = _spawn("fox", "-", args)
        elif name == "growth":
            result["growth"] = _spawn("growth", "-", args)
        else:
            result["scenes"].append(_spawn("scene", name, args))
    result["summary"] = summary(result)
    print("\nsummary:", json.dumps(result["summary"], indent=1))
    print(f"wrote {write_json(args.out, result)}")


if __name__ == "__main__":
    main()
