"""Speed against accuracy: every ray/triangle method x precision in the same engine, and the peers.

For real meshes x cameras from ../shared/data (unit-normalised meshes; a pinhole camera with f = 1.2 W, and
OpenCV's sample calibration, 640x480 with its strong radial distortion, read by ``calib.load_cameras``),
each configuration of ``visibility.kernels.methods`` casts every pixel through the same tiles, rays and
early outs (``Scene.cast(camera, method=..., precision=...)``), and is measured for

- speed: Mrays/s, best of 3 after a warm-up, round robin over the configurations so that the load of a
  shared machine falls on all of them alike (process CPU time is recorded too);
- face-id disagreement with the float64 ``watertight`` reference (raw, and ties aside);
- edge leaks: rays from outside through shared edges and vertices of the closed meshes (cow, fandisk,
  homer, nefertiti, rocker-arm) that hit nothing;
- depth error: median and max relative error of ``t`` against the reference where both see one face.

Peers (Open3D ``RaycastingScene``, Embree via embreex, Mitsuba 3 ``llvm_ad_rgb``), where installed, cast the
same rays (``camera.pixel_rays()``); pyrender draws the same camera through ``visibility.raster.rasterize``
(face ids and 24-bit depth; a distorted camera resampled from a pinhole canvas).
Writes ``speed_accuracy.csv``, ``speed_accuracy.json`` and ``speed_accuracy.png`` to ``--out``.

    python scripts/speed_accuracy.py [--quick] [--out bench_out/speed_accuracy]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import calib  # noqa: E402
from bench_common import RAY_PEERS, data_dir, unit_mesh  # noqa: E402
from calib import Camera  # noqa: E402
from visibility import Scene  # noqa: E402
from visibility.accel import tiles  # noqa: E402
from visibility.kernels import cases, methods  # noqa: E402
from visibility.kernels.methods import METHODS, PRECISIONS, REFERENCE  # noqa: E402

CONFIGS = [(m, p) for m in METHODS for p in PRECISIONS]
CLOSED_MESHES = ["cow.obj", "fandisk.obj", "homer.obj", "nefertiti.obj", "rocker-arm.obj"]
PEERS = ("open3d", "embree", "mitsuba", "pyrender")
#: The engine label of the default configuration run in the engine's own (default) kernels.
DEFAULT_KERNELS = "visibility default kernels"
#: Ties: two faces hit within this relative distance (an edge or a vertex) are the same answer.
TIE_REL = 1e-5


def cameras(width, height):
    """(name, camera) pairs: the pinhole of bench_engine and OpenCV's sample calibration, 1.6 units away."""
    f = 1.2 * width
    eye = 1.6 * np.array([0.3, -1.0, 0.25]) / np.linalg.norm([0.3, -1.0, 0.25])
    pin = Camera([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], width=width, height=height)
    sample = calib.load_cameras(data_dir() / "calib" / "opencv_sample_out_camera_data.yml")[0]
    out = [(f"pinhole {width}x{height}", pin.look_at(eye, (0, 0, 0))),
           ("opencv sample 640x480", sample.look_at(eye * 1.1, (0, 0, 0)))]
    return out


# --------------------------------------------------------------------------------------- measuring
def make_caster(scene, camera):
    """cast(config, default_kernels) -> (face_id, t) of every pixel; the camera's rays (undistortion) made
    once, outside. Every configuration runs in the method kernels (one loop for all), unless
    ``default_kernels`` lets the default configuration take the engine's own kernels."""
    if camera.has_distortion:
        xy, valid = camera.undistorted_normalized()
    else:
        xy = valid = None
    faces, ok = scene.mesh.faces, scene.face_ok

    def cast(config, default_kernels=False):
        rel = scene.mesh.relative_to(camera.center)
        fid, t, _, _, _ = tiles.cast_camera(rel, faces, ok, camera.R, camera.K, camera.width, camera.height,
                                            xy, valid, False, *config, default_kernels=default_kernels)
        return fid, t

    return cast


def timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def compare(fid, t, ref_f, ref_t):
    """Disagreement (raw, ties aside) and relative depth error where both see the same face."""
    both = (fid >= 0) | (ref_f >= 0)
    n = max(int(both.sum()), 1)
    diff = fid != ref_f
    with np.errstate(invalid="ignore"):
        tie = (fid >= 0) & (ref_f >= 0) & (np.abs(t - ref_t) <= TIE_REL * ref_t)
        same = (fid == ref_f) & (fid >= 0)
        err = np.abs(t[same] - ref_t[same]) / ref_t[same]
    return {"rays_compared": n, "disagree": int(diff.sum()), "disagree_non_tie": int((diff & ~tie).sum()),
            "depth_err_median": float(np.median(err)) if err.size else float("nan"),
            "depth_err_max": float(err.max()) if err.size else float("nan")}


def bench_scene(mesh_name, v, f, cam_name, camera, repeat, peers):
    scene = Scene((v, f))
    cast = make_caster(scene, camera)
    n = camera.width * camera.height
    default = (methods.DEFAULT_METHOD, "float64")
    runs = [(c, False) for c in CONFIGS] + [(default, True)]  # the last: the default in the engine's kernels
    results = {r: cast(*r) for r in runs}  # also the warm-up
    wall = {r: np.inf for r in runs}
    cpu = {r: np.inf for r in runs}
    for _ in range(repeat):
        for r in runs:
            _, w, p = timed(lambda r=r: cast(*r))
            wall[r], cpu[r] = min(wall[r], w), min(cpu[r], p)
    ref_f, ref_t = results[(REFERENCE, False)]
    rows = []
    for r in runs:
        (method, precision), own = r
        row = {"mesh": mesh_name, "camera": cam_name, "engine": DEFAULT_KERNELS if own else "visibility",
               "method": method, "precision": precision, "rays": n, "wall_s": wall[r], "cpu_s": cpu[r],
               "mrays_s": n / wall[r] / 1e6}
        row.update(compare(*results[r], ref_f, ref_t))
        rows.append(row)
    origins, dirs, valid = camera.pixel_rays()
    for peer in peers:
        if peer == "pyrender":
            row = bench_rasterizer(mesh_name, v, f, cam_name, camera, repeat, dirs, ref_f, ref_t)
            if row is not None:
                rows.append(row)
            continue
        make = RAY_PEERS[peer]
        run, label = make(v, f)
        if run is None:
            continue
        o, d = origins[valid], dirs[valid]
        run(o, d)
        w = min(timed(lambda run=run, o=o, d=d: run(o, d))[1] for _ in range(repeat))
        fid_v, t_v = run(o, d)
        fid = np.full(n, -1, np.int64)
        t = np.full(n, np.inf)
        hit = (fid_v >= 0) & (fid_v < len(f)) & np.isfinite(t_v)
        fid[np.flatnonzero(valid)[hit]] = fid_v[hit]
        t[np.flatnonzero(valid)[hit]] = t_v[hit]
        rows.append({"mesh": mesh_name, "camera": cam_name, "engine": label, "method": peer, "precision": "float32",
                     "rays": int(valid.sum()), "wall_s": w, "cpu_s": np.nan, "mrays_s": valid.sum() / w / 1e6,
                     **compare(fid, t, ref_f, ref_t)})
    return rows


def bench_rasterizer(mesh_name, v, f, cam_name, camera, repeat, dirs, ref_f, ref_t):
    """pyrender through ``visibility.raster.rasterize`` (single-sample face ids, 24-bit depth; a distorted
    camera is resampled from a pinhole canvas), its time per image as rays/s."""
    try:
        from visibility.raster import RasterUnavailable, rasterize
        rasterize(camera, (v, f))
    except (ImportError, RasterUnavailable):
        return None
    w = min(timed(lambda: rasterize(camera, (v, f)))[1] for _ in range(repeat))
    r = rasterize(camera, (v, f))
    cz = (dirs @ camera.R.T)[:, 2]
    fid = np.where(r.rendered, r.face_id, -1).ravel().astype(np.int64)
    t = np.where(fid >= 0, r.depth_f64.ravel() / cz, np.inf)
    n = camera.width * camera.height
    import pyrender
    return {"mesh": mesh_name, "camera": cam_name, "engine": "pyrender " + pyrender.__version__, "method": "pyrender",
            "precision": "float32", "rays": n, "wall_s": w, "cpu_s": np.nan, "mrays_s": n / w / 1e6,
            **compare(fid, t, ref_f, ref_t)}


def edge_leaks(mesh_dir, views, points_per_edge, peers, seed=7):
    """Rays from outside through shared edges and vertices of the closed meshes: misses per configuration
    (our tile path on the exact rays; the ray-casting peers on the same origins and directions)."""
    rng = np.random.default_rng(seed)
    leaks = {c: 0 for c in CONFIGS}
    peer_leaks = {}
    total = 0
    for name in CLOSED_MESHES:
        v, f = unit_mesh(mesh_dir / name)
        scene = Scene((v, f))
        peer_runs = {}
        for peer in peers:
            make = RAY_PEERS.get(peer)
            if make is not None:
                run, _ = make(v, f)
                if run is not None:
                    peer_runs[peer] = run
        for _ in range(views):
            direction = rng.normal(size=3)
            centre = 2.5 * direction / np.linalg.norm(direction)
            cam = Camera([[64, 0, 31.5], [0, 64, 31.5], [0, 0, 1]], width=64, height=64).look_at(centre, (0, 0, 0))
            targets, _ = cases.edge_and_vertex_targets(v, f, centre, points_per_edge, rng)
            p = (targets - cam.center) @ cam.R.T
            xy = p[:, :2] / p[:, 2:3]
            n = len(xy)
            rel = scene.mesh.relative_to(cam.center)
            for c in CONFIGS:
                fid, _, _, _, _ = tiles.cast_camera(rel, scene.mesh.faces, scene.face_ok, cam.R, cam.K, n, 1, xy,
                                                    np.ones(n, bool), False, *c)
                leaks[c] += int(np.sum(fid < 0))
            d = targets - cam.center
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            o = np.broadcast_to(cam.center, d.shape).copy()
            for peer, run in peer_runs.items():
                fid, t = run(o, d)
                miss = (fid < 0) | (fid >= len(f)) | ~np.isfinite(t)
                peer_leaks[peer] = peer_leaks.get(peer, 0) + int(miss.sum())
            total += n
    return leaks, peer_leaks, total


def kernel_throughput(n=400_000, repeat=5, seed=3):
    """Single-thread ray/triangle pairs per second of each kernel alone (random pairs, about half hit),
    best of ``repeat`` rounds over all configurations."""
    rng = np.random.default_rng(seed)
    s = 1.0
    centre = rng.normal(size=(n, 3)) * 30
    a, b, c = (centre + rng.normal(size=(n, 3)) * s for _ in range(3))
    d = (a + b + c) / 3 + rng.normal(size=(n, 3)) * 0.4
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    inputs = cases.pair_inputs(a, b, c, d, cases.camera_frames(d, rng))
    args = {cfg: [np.ascontiguousarray(x, dtype=methods.dtype_of(cfg[1])) for x in inputs] for cfg in CONFIGS}
    best = {cfg: np.inf for cfg in CONFIGS}
    for cfg in CONFIGS:
        methods.method_pairs(METHODS[cfg[0]], *args[cfg], False)
    for _ in range(repeat):
        for cfg in CONFIGS:
            call = lambda cfg=cfg: methods.method_pairs(METHODS[cfg[0]], *args[cfg], False)  # noqa: E731
            best[cfg] = min(best[cfg], timed(call)[1])
    return {cfg: n / best[cfg] / 1e6 for cfg in CONFIGS}


# ---------------------------------------------------------------------------------------- summary
def summarise(rows, leaks, peer_leaks, total_edge, kernel):
    """One entry per engine configuration over all scenes: total rays / total best time, rates."""
    keys = []
    for r in rows:
        k = (r["method"], r["precision"], r["engine"])
        if k not in keys:
            keys.append(k)
    out = []
    for k3 in keys:
        rs = [r for r in rows if (r["method"], r["precision"], r["engine"]) == k3]
        k = k3[:2]
        rays = sum(r["rays"] for r in rs)
        entry = {"method": k[0], "precision": k[1], "engine": rs[0]["engine"], "scenes": len(rs),
                 "mrays_s": rays / sum(r["wall_s"] for r in rs) / 1e6,
                 "disagree_rate": sum(r["disagree"] for r in rs) / sum(r["rays_compared"] for r in rs),
                 "disagree_non_tie_rate": sum(r["disagree_non_tie"] for r in rs) / sum(r["rays_compared"] for r in rs),
                 "rays_compared": sum(r["rays_compared"] for r in rs),
                 "depth_err_median": float(np.nanmedian([r["depth_err_median"] for r in rs])),
                 "depth_err_max": float(np.nanmax([r["depth_err_max"] for r in rs]))}
        if k in leaks:  # the default kernels give the method kernels' bits (tests/test_methods.py)
            entry["edge_leak_rate"] = leaks[k] / total_edge
        elif k[0] in peer_leaks:
            entry["edge_leak_rate"] = peer_leaks[k[0]] / total_edge
        if k in kernel and k3[2] == "visibility":
            entry["kernel_mpairs_s_1thread"] = kernel[k]
        if not all(np.isfinite([r["cpu_s"] for r in rs])):
            entry["mrays_per_cpu_s"] = None
        else:
            entry["mrays_per_cpu_s"] = rays / sum(r["cpu_s"] for r in rs) / 1e6
        entry["edge_rays"] = total_edge
        out.append(entry)
    return out


def label_of(e):
    if e["engine"] == "visibility":
        return f"{e['method']} {e['precision'][5:]}"
    if e["engine"] == DEFAULT_KERNELS:
        return f"{e['method']} {e['precision'][5:]}, engine's own kernels"
    return e["method"]


def pareto(points):
    """Indices of the points no other point beats in both speed (higher) and error (lower)."""
    idx = []
    for i, (x, y) in enumerate(points):
        if not any((x2 >= x and y2 <= y) and (x2 > x or y2 < y) for j, (x2, y2) in enumerate(points) if j != i):
            idx.append(i)
    return sorted(idx, key=lambda i: points[i][0])


def _clusters(pts, dy=0.3):
    """Groups of points whose errors lie within ``dy`` decades of the group's first (lowest) point."""
    groups = []
    for i in sorted(range(len(pts)), key=lambda i: pts[i][1]):
        if groups and np.log10(pts[i][1]) - np.log10(pts[groups[-1][0]][1]) < dy:
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def _place_labels(ax, pts, groups, names, colours, bold, line=0.027):
    """One block of labels per group (one line per point, fastest first) right of the group's fastest point,
    moved down as little as needed so that no two blocks overlap; a leader line where a block moved."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()

    def frac(x, y):
        return ((np.log10(x) - np.log10(x0)) / (np.log10(x1) - np.log10(x0)),
                (np.log10(y) - np.log10(y0)) / (np.log10(y1) - np.log10(y0)))

    blocks = []
    for g in groups:
        g = sorted(g, key=lambda i: -pts[i][0])
        fx, fy = frac(max(pts[i][0] for i in g), np.exp(np.mean([np.log(pts[i][1]) for i in g])))
        blocks.append((fy + line * len(g) / 2, fx, fy, g))
    blocks.sort(key=lambda b: -b[0])
    tops, bottom = [], 1.0
    for top, _, _, g in blocks:  # top down: below the block above
        tops.append(min(top, bottom - 0.5 * line))
        bottom = tops[-1] - line * len(g)
    floor = 0.01
    for k in range(len(blocks) - 1, -1, -1):  # bottom up: inside the axes, above the block below
        tops[k] = max(tops[k], floor + line * len(blocks[k][3]))
        floor = tops[k] + 0.5 * line
    for top, (_, fx, fy, g) in zip(tops, blocks):
        bottom = top - line * len(g)
        tx = fx + 0.025
        for k, i in enumerate(g):
            ax.text(tx, top - line * (k + 0.5), names[i], transform=ax.transAxes, fontsize=7.5, color=colours[i],
                    va="center", weight="bold" if bold[i] else None)
        mid = (top + bottom) / 2
        if abs(mid - fy) > line:
            ax.plot([fx + 0.005, tx - 0.005], [fy, mid], transform=ax.transAxes, color="0.6", lw=0.7)


def chart(summary, path, default):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("disagree_rate", "face-id disagreement with watertight float64", "rays_compared"),
              ("edge_leak_rate", "edge leaks: rays through edges/vertices that hit nothing", "edge_rays"),
              ("depth_err_max", "depth error: max relative, against watertight float64", None)]
    colours = {m: plt.cm.tab10(i) for i, m in enumerate(METHODS)}
    fig, axes = plt.subplots(1, 3, figsize=(20, 8.5))
    for ax, (key, title, trials_key) in zip(axes, panels):
        es = [e for e in summary if e.get(key) is not None and np.isfinite(e.get(key, np.nan))
              and not (key.startswith("depth") and (e["method"], e["precision"]) == REFERENCE)]
        trials = max((e[trials_key] for e in es), default=1) if trials_key else None
        floor = 0.3 / trials if trials else None  # zeros (none in N rays) sit on a band below 1/N
        pts = [(e["mrays_s"], max(e[key], floor) if floor else e[key]) for e in es]
        is_default = [e["engine"] == DEFAULT_KERNELS for e in es]
        cols = [colours[e["method"]] if e["engine"] in ("visibility", DEFAULT_KERNELS) else "0.3" for e in es]
        for i in sorted(range(len(es)), key=lambda i: is_default[i]):
            e, (x, y) = es[i], pts[i]
            ours = e["engine"] == "visibility"
            if is_default[i]:
                ax.scatter([x], [y], s=320, marker="*", facecolors="gold", edgecolors="k", linewidths=1.2, zorder=5)
                continue
            marker = ("o" if e["precision"] == "float64" else "s") if ours else "^"
            face = cols[i] if (not ours or e["precision"] == "float64") else "white"
            ax.scatter([x], [y], s=60, marker=marker, facecolors=face, edgecolors=cols[i], linewidths=1.5, zorder=3)
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(min(xs) / 1.3, max(xs) * 3.0)
        plain = matplotlib.ticker.FuncFormatter(lambda x, _: f"{x:g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
        ax.tick_params(axis="x", which="minor", labelsize=7)
        ax.set_ylim(min(ys) / 4, max(ys) * 4)
        # the Pareto front as a staircase: every point above and left of it is beaten by a point on it
        front = pareto(pts)
        (xa, xb), (ya, yb) = ax.get_xlim(), ax.get_ylim()
        sx, sy = [xa], [pts[front[0]][1]]
        for k, i in enumerate(front):
            sx += [pts[i][0], pts[i][0]]
            sy += [pts[i][1], pts[front[k + 1]][1] if k + 1 < len(front) else yb]
        ax.plot(sx, sy, color="0.45", lw=1.2, ls="--", zorder=2)
        ax.fill_between(sx, sy, yb, color="0.5", alpha=0.06, zorder=0, step=None)
        ax.set_xlim(xa, xb)
        ax.set_ylim(ya, yb)
        if trials:
            ax.axhspan(floor / 2.5, 1.0 / trials, color="0.92", zorder=0)
            ax.text(0.01, 1.0 / trials, f"grey band: none in {trials:,} rays", transform=ax.get_yaxis_transform(),
                    fontsize=8, color="0.4", va="bottom")
        names = [label_of(e).replace(", engine's own kernels", " (default)") for e in es]
        _place_labels(ax, pts, _clusters(pts), names, cols, is_default)
        ax.set_xlabel("speed, Mrays/s (best of 3, all scenes; higher is better)")
        ax.set_ylabel("rate (lower is better)" if trials else "relative error (lower is better)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
    handles = [plt.Line2D([], [], marker="o", ls="", color="k", label="float64"),
               plt.Line2D([], [], marker="s", ls="", mfc="white", color="k", label="float32"),
               plt.Line2D([], [], marker="^", ls="", color="0.3", label="peer (float32)"),
               plt.Line2D([], [], marker="*", ls="", mfc="gold", color="k", ms=14,
                          label="engine default (its own kernels)"),
               plt.Line2D([], [], color="0.45", lw=1.2, ls="--", label="Pareto front (shaded: beaten)")]
    handles += [plt.Line2D([], [], marker="o", ls="", color=colours[m], label=m) for m in METHODS]
    fig.legend(handles=handles, loc="lower center", ncol=11, fontsize=8.5, frameon=False)
    fig.suptitle("Ray/triangle methods in one engine (same tiles, same rays), float32 and float64, and peers: "
                 "lower right is better", fontsize=12)
    fig.text(0.5, 0.935, "In the engine every method costs about the same (the kernel is a small share of a cast): "
             "what separates them is accuracy, by orders of magnitude. Speeds on a shared 2-core machine, best of 3.",
             ha="center", fontsize=9, color="0.3")
    fig.tight_layout(rect=(0, 0.04, 1, 0.93))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def replot(out):
    """Redraw the chart from an existing speed_accuracy.json."""
    doc = json.loads((Path(out) / "speed_accuracy.json").read_text())
    chart(doc["summary"], Path(out) / "speed_accuracy.png", tuple(doc["default"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 meshes, one edge view per closed mesh")
    ap.add_argument("--out", default=str(ROOT / "bench_out" / "speed_accuracy"))
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--replot", action="store_true", help="redraw the chart from --out's JSON, measure nothing")
    args = ap.parse_args(argv)
    if args.replot:
        replot(args.out)
        return
    mesh_dir = data_dir() / "meshes"
    if args.quick:
        mesh_names, size, views, per_edge = ["cow.obj", "stanford-bunny.obj", "nefertiti.obj"], (1280, 960), 1, 1
    else:
        mesh_names = sorted(p.name for p in mesh_dir.glob("*.obj"))
        size, views, per_edge = (1280, 960), 3, 2
    peers = () if args.no_peers else PEERS
    repeat = 3
    t_start = time.perf_counter()
    rows = []
    for name in mesh_names:
        v, f = unit_mesh(mesh_dir / name)
        for cam_name, cam in cameras(*size):
            t0 = time.perf_counter()
            rows.extend(bench_scene(name, v, f, cam_name, cam, repeat, peers))
            print(f"{name:20s} {cam_name:24s} {time.perf_counter() - t0:6.1f} s", flush=True)
    leaks, peer_leaks, total_edge = edge_leaks(mesh_dir, views, per_edge, peers)
    print(f"edge leaks: {total_edge} rays", flush=True)
    kernel = kernel_throughput()
    summary = summarise(rows, leaks, peer_leaks, total_edge, kernel)
    default = (methods.DEFAULT_METHOD, "float64")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "speed_accuracy.csv.tmp", "w", newline="") as fh:
        fields = []
        for e in summary:
            fields += [k for k in e if k not in fields]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for e in summary:
            w.writerow(e)
    os.replace(out / "speed_accuracy.csv.tmp", out / "speed_accuracy.csv")
    doc = {"quick": args.quick, "machine": {"cpus": os.cpu_count()}, "default": list(default),
           "reference": list(REFERENCE), "tie_rel": TIE_REL, "summary": summary, "scenes": rows,
           "seconds": time.perf_counter() - t_start}
    (out / "speed_accuracy.json.tmp").write_text(json.dumps(doc, indent=2, default=float))
    os.replace(out / "speed_accuracy.json.tmp", out / "speed_accuracy.json")
    chart(summary, out / "speed_accuracy.tmp.png", default)
    os.replace(out / "speed_accuracy.tmp.png", out / "speed_accuracy.png")

    print(f"\n{'configuration':34s} {'Mrays/s':>8s} {'Mr/cpu-s':>8s} {'kernel':>7s} {'disagree':>9s} "
          f"{'non-tie':>9s} {'edge leak':>9s} {'depth med':>9s} {'depth max':>9s}")
    for e in summary:
        cpu = f"{e['mrays_per_cpu_s']:8.1f}" if e.get("mrays_per_cpu_s") else f"{'-':>8s}"
        kern = f"{e['kernel_mpairs_s_1thread']:7.0f}" if "kernel_mpairs_s_1thread" in e else f"{'-':>7s}"
        leak = f"{e['edge_leak_rate']:9.1e}" if "edge_leak_rate" in e else f"{'-':>9s}"
        print(f"{label_of(e):34s} {e['mrays_s']:8.1f} {cpu} {kern} {e['disagree_rate']:9.1e} "
              f"{e['disagree_non_tie_rate']:9.1e} {leak} {e['depth_err_median']:9.1e} {e['depth_err_max']:9.1e}")
    print(f"\nwrote {out}/speed_accuracy.{{csv,json,png}} in {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
