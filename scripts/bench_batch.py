"""Batch benchmark: the 67-frame fox transforms.json at full 1080x1920 against a real mesh at the scene centre.

Runs ``visibility.batch.run_batch`` (every per-view and across-view output written, as the CLI does) once
per configuration, each in a fresh subprocess with an empty output directory:

- ``cast``: the views cast one after the other by ``Scene.cast``, nothing written (the rate to match);
- ``default``: ``run_batch`` with the default outputs (mask, 16-bit depth, face-id PNG, visible faces,
  camera sidecar), in one process, writing on a background thread while the next view casts;
- ``all``: ``run_batch`` with every output (``--outputs all``);
- ``local2``, ``dask2``: the default outputs with 2 worker processes, and on ``--dask local:2``.

Reports views/s over the views (scene set-up and numba cache loading included, as a user sees it), the
ratio to ``cast`` measured in the same run, the per-view split into cast and write, the disk bytes per
view (per-view files only), and peak memory: the largest summed RSS of the process tree (sampled every
50 ms with psutil) and ``ru_maxrss`` of the process and of its waited-for children. With ``--repeat N``
the configurations run N times round robin, and each reports its best run, so that load from other
processes falls on all of them alike.

    python scripts/bench_batch.py [--mesh M] [--configs cast default all local2 dask2] [--views N]
                                  [--scale S] [--repeat N] [--json PATH]

A benchmark, never a test: it prints a table and writes JSON (default bench_out/bench_batch.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VISIBILITY_DATA", ROOT.parent / "shared" / "data"))
FOX = DATA / "calib" / "nerf_transforms_instant_ngp_fox.json"
MESH = DATA / "meshes" / "nefertiti.obj"

#: Bounding-box diagonal of the placed mesh as a fraction of the median camera distance to the scene centre.
FRACTION = 1.0

CONFIGS = {"cast": None, "default": {"workers": 1, "dask": None, "outputs": None},
           "all": {"workers": 1, "dask": None, "outputs": "all"},
           "local2": {"workers": 2, "dask": None, "outputs": None},
           "dask2": {"workers": 1, "dask": "local:2", "outputs": None}}


def _placed_mesh(mesh_path: Path, out: Path) -> Path:
    """The mesh centred where the fox cameras look, scaled to FRACTION of the median camera distance (PLY)."""
    import trimesh

    from calib import load_cameras
    from visibility import demo

    cams = load_cameras(FOX)
    placed = demo.place_mesh(trimesh.load(mesh_path, process=False, force="mesh"), cams, fraction=FRACTION)
    path = out / "mesh.ply"
    placed.export(path)
    return path


def cast_only(mesh: str, cams) -> dict:
    """The views cast one after the other, nothing written: what ``run_one`` reports, for ``cast``."""
    from visibility import Scene
    from visibility.mesh import load_mesh

    t0 = time.perf_counter()
    scene = Scene(load_mesh(mesh))
    scene.plan_bvh(cams)
    cast_s, hit = 0.0, 0
    for cam in cams:
        t1 = time.perf_counter()
        hits = scene.cast(cam)
        cast_s += time.perf_counter() - t1
        hit += int((hits.face_id >= 0).sum())
    wall = time.perf_counter() - t0
    return {"config": "cast", "views": len(cams), "width": cams[0].width, "height": cams[0].height,
            "faces": scene.n_faces, "wall_s": wall, "views_s": wall, "views_per_s": len(cams) / wall,
            "across_views_s": 0.0, "cast_s_per_view": cast_s / len(cams), "write_s_per_view": 0.0,
            "pixels_hit_per_view": hit / len(cams),
            "maxrss_self_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "maxrss_children_mb": 0.0}


def run_one(config: str, mesh: str, out_dir: str, scale: float, n_views: int | None = None) -> dict:
    """One batch in this process (the child side); returns what the parent reports."""
    from calib import load_cameras
    from visibility.batch import BatchOptions, run_batch

    cams = load_cameras(FOX)[:n_views]
    if scale != 1.0:
        cams = [c.scaled(scale) for c in cams]
    cfg = CONFIGS[config]
    if cfg is None:
        return cast_only(mesh, cams)
    t0 = time.perf_counter()
    summary = run_batch(mesh, cams, out_dir, BatchOptions(workers=cfg["workers"], dask=cfg["dask"], progress=False,
                                                          outputs=cfg["outputs"]))
    wall = time.perf_counter() - t0
    views = summary["views"]
    ru_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    ru_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {
        "config": config, "views": len(views), "width": views[0]["width"], "height": views[0]["height"],
        "faces": summary["mesh"]["faces"], "wall_s": wall, "views_s": summary["run"]["views_s"],
        "views_per_s": len(views) / summary["run"]["views_s"],
        "across_views_s": summary["run"]["across_views_s"],
        "cast_s_per_view": sum(v["timings"]["cast_s"] for v in views) / len(views),
        "write_s_per_view": sum(v["timings"]["write_s"] for v in views) / len(views),
        "pixels_hit_per_view": sum(v["pixels_hit"] for v in views) / len(views),
        "maxrss_self_mb": ru_self, "maxrss_children_mb": ru_children,
    }


def _tree_rss(proc) -> int:
    import psutil

    total = 0
    try:
        procs = [proc] + proc.children(recursive=True)
    except psutil.Error:
        return 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def measure(config: str, mesh: Path, scale: float, work: Path, n_views: int) -> dict:
    """Run one configuration in a fresh subprocess, sampling the memory of its process tree."""
    out_dir = work / f"out_{config}"
    shutil.rmtree(out_dir, ignore_errors=True)
    result_file = work / f"{config}.json"
    cmd = [sys.executable, __file__, "--child", config, "--mesh", str(mesh), "--out", str(out_dir),
           "--scale", str(scale), "--result", str(result_file), "--views", str(n_views)]
    proc = subprocess.Popen(cmd)
    peak = [0]
    try:
        import psutil

        ps = psutil.Process(proc.pid)

        def sample():
            while proc.poll() is None:
                peak[0] = max(peak[0], _tree_rss(ps))
                time.sleep(0.05)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
    except ImportError:
        sampler = None
    code = proc.wait()
    if sampler is not None:
        sampler.join()
    if code != 0:
        raise SystemExit(f"{config}: child exited with status {code}")
    res = json.loads(result_file.read_text())
    res["peak_tree_rss_mb"] = peak[0] / 2**20 if peak[0] else None
    files = [p for p in out_dir.rglob("*") if p.is_file()] if out_dir.is_dir() else []
    res["output_mb"] = sum(p.stat().st_size for p in files) / 2**20
    per_view = sum(p.stat().st_size for p in files if p.parent != out_dir)
    res["bytes_per_view"] = per_view / res["views"]
    shutil.rmtree(out_dir, ignore_errors=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=str(MESH))
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of the 1080x1920 resolution (default 1)")
    ap.add_argument("--views", type=int, default=67, help="the first N fox frames (default all 67)")
    ap.add_argument("--repeat", type=int, default=1, help="run the configurations N times, round robin; best of N")
    ap.add_argument("--json", default=str(ROOT / "bench_out" / "bench_batch.json"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        Path(args.result).write_text(json.dumps(run_one(args.child, args.mesh, args.out, args.scale, args.views)))
        return

    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        work = Path(tmp)
        mesh = _placed_mesh(Path(args.mesh), work)
        # Warm the numba cache (compiles once per machine), so no configuration pays for compiling.
        subprocess.run([sys.executable, __file__, "--child", "all", "--mesh", str(mesh), "--out",
                        str(work / "warm"), "--scale", "0.05", "--result", str(work / "warm.json"), "--views", "3"],
                       check=True)
        shutil.rmtree(work / "warm", ignore_errors=True)
        best: dict = {}
        for _ in range(max(1, args.repeat)):
            for c in args.configs:
                r = measure(c, mesh, args.scale, work, args.views)
                if c not in best or r["views_per_s"] > best[c]["views_per_s"]:
                    best[c] = r
        rows = [best[c] for c in args.configs]
    cast_rate = best["cast"]["views_per_s"] if "cast" in best else None
    for r in rows:
        r["ratio_to_cast"] = r["views_per_s"] / cast_rate if cast_rate else None

    header = (f"{'config':<8} {'views':>5} {'size':>10} {'views/s':>8} {'x cast':>6} {'wall s':>7} {'cast s/v':>9} "
              f"{'write s/v':>9} {'MB/view':>7} {'peak tree MB':>12} {'maxrss self/child MB':>21} {'out MB':>7}")
    print(f"\nfox transforms.json, {Path(args.mesh).name} ({rows[0]['faces']} faces), "
          f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}")
    print(header)
    print("-" * len(header))
    for r in rows:
        peak = f"{r['peak_tree_rss_mb']:.0f}" if r["peak_tree_rss_mb"] else "n/a"
        ratio = f"{r['ratio_to_cast']:.2f}" if r["ratio_to_cast"] else "-"
        print(f"{r['config']:<8} {r['views']:>5} {r['width']}x{r['height']:<5} {r['views_per_s']:>8.2f} {ratio:>6} "
              f"{r['wall_s']:>7.1f} {r['cast_s_per_view']:>9.3f} {r['write_s_per_view']:>9.3f} "
              f"{r['bytes_per_view'] / 1e6:>7.2f} {peak:>12} "
              f"{r['maxrss_self_mb']:>10.0f}/{r['maxrss_children_mb']:<10.0f} {r['output_mb']:>7.0f}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"mesh": args.mesh, "calibration": str(FOX), "scale": args.scale, "views": args.views,
                               "repeat": args.repeat, "cores": os.cpu_count(), "rows": rows}, indent=1) + "\n")
    print(f"\nJSON: {out}")


if __name__ == "__main__":
    main()
