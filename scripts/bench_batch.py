"""Batch benchmark: the 67-frame fox transforms.json at full 1080x1920 against a real mesh at the scene centre.

Runs ``visibility.batch.run_batch`` (every per-view and across-view output written, as the CLI does) once
per configuration, each in a fresh subprocess with an empty output directory: local with 1 and 2 worker
processes, and with ``--dask local:2``. Reports views/s over the whole batch (scene set-up, worker start-up
and numba cache loading included, as a user sees it), the per-view split into cast and write, and peak
memory: the largest summed RSS of the process tree (sampled every 50 ms with psutil) and ``ru_maxrss``
of the process and of its waited-for children.

    python scripts/bench_batch.py [--mesh M] [--configs local1 local2 dask2] [--scale S] [--json PATH]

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

CONFIGS = {"local1": {"workers": 1, "dask": None}, "local2": {"workers": 2, "dask": None},
           "dask2": {"workers": 1, "dask": "local:2"}}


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


def run_one(config: str, mesh: str, out_dir: str, scale: float) -> dict:
    """One batch in this process (the child side); returns what the parent reports."""
    from calib import load_cameras
    from visibility.batch import BatchOptions, run_batch

    cams = load_cameras(FOX)
    if scale != 1.0:
        cams = [c.scaled(scale) for c in cams]
    cfg = CONFIGS[config]
    t0 = time.perf_counter()
    summary = run_batch(mesh, cams, out_dir, BatchOptions(workers=cfg["workers"], dask=cfg["dask"], progress=False))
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
        "engine_path": sorted({v["engine_path"] for v in views}),
        "pixels_hit_per_view": sum(v["pixels_hit"] for v in views) / len(views),
        "faces_seen": summary["across_views"]["faces_seen"],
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


def measure(config: str, mesh: Path, scale: float, work: Path) -> dict:
    """Run one configuration in a fresh subprocess, sampling the memory of its process tree."""
    out_dir = work / f"out_{config}"
    shutil.rmtree(out_dir, ignore_errors=True)
    result_file = work / f"{config}.json"
    cmd = [sys.executable, __file__, "--child", config, "--mesh", str(mesh), "--out", str(out_dir),
           "--scale", str(scale), "--result", str(result_file)]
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
    res["output_mb"] = sum(p.stat().st_size for p in out_dir.rglob("*") if p.is_file()) / 2**20
    shutil.rmtree(out_dir, ignore_errors=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=str(MESH))
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of the 1080x1920 resolution (default 1)")
    ap.add_argument("--json", default=str(ROOT / "bench_out" / "bench_batch.json"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        Path(args.result).write_text(json.dumps(run_one(args.child, args.mesh, args.out, args.scale)))
        return

    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        work = Path(tmp)
        mesh = _placed_mesh(Path(args.mesh), work)
        # Warm the numba cache (compiles once per machine), so no configuration pays for compiling.
        subprocess.run([sys.executable, __file__, "--child", "local1", "--mesh", str(mesh), "--out",
                        str(work / "warm"), "--scale", "0.05", "--result", str(work / "warm.json")], check=True)
        shutil.rmtree(work / "warm", ignore_errors=True)
        rows = [measure(c, mesh, args.scale, work) for c in args.configs]

    header = (f"{'config':<8} {'views':>5} {'size':>10} {'views/s':>8} {'wall s':>7} {'cast s/v':>9} "
              f"{'write s/v':>9} {'peak tree MB':>12} {'maxrss self/child MB':>21} {'out MB':>7}")
    print(f"\nfox transforms.json, {Path(args.mesh).name} ({rows[0]['faces']} faces), "
          f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}")
    print(header)
    print("-" * len(header))
    for r in rows:
        peak = f"{r['peak_tree_rss_mb']:.0f}" if r["peak_tree_rss_mb"] else "n/a"
        print(f"{r['config']:<8} {r['views']:>5} {r['width']}x{r['height']:<5} {r['views_per_s']:>8.2f} "
              f"{r['wall_s']:>7.1f} {r['cast_s_per_view']:>9.3f} {r['write_s_per_view']:>9.3f} {peak:>12} "
              f"{r['maxrss_self_mb']:>10.0f}/{r['maxrss_children_mb']:<10.0f} {r['output_mb']:>7.0f}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"mesh": args.mesh, "calibration": str(FOX), "scale": args.scale,
                               "cores": os.cpu_count(), "rows": rows}, indent=1) + "\n")
    print(f"\nJSON: {out}")


if __name__ == "__main__":
    main()
