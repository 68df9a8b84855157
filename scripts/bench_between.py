"""Faces seen between pixel centres, on the shared meshes: how many ``faces_between_pixels`` adds, and what
it costs against the cast.

Every mesh of ``../shared/data/meshes`` is made unit-sized and seen whole from 1.6 units
(``visibility.zoo.object_in_front``) by a 640x480 pinhole (f = 1.2 W). Per mesh: the faces, the faces the
pixel centres see, the faces added between them, the candidates tested and rays cast, the cast's seconds,
and the seconds of ``faces_between_pixels`` with the BVH's build apart (it is built once per scene and
kept for every later view). Best of ``--repeat`` runs of each.

    python scripts/bench_between.py [--width W] [--height H] [--repeat N] [--json PATH]

A benchmark, never a test.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VISIBILITY_DATA", ROOT.parent / "shared" / "data"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", default=str(ROOT / "bench_out" / "bench_between.json"))
    args = ap.parse_args()

    from visibility import Scene, zoo
    from visibility.between import faces_between_pixels
    from visibility.mesh import load_mesh

    rows = []
    for path in sorted((DATA / "meshes").glob("*.obj")):
        m = load_mesh(path)
        zs = zoo.object_in_front(path.stem, m.vertices, m.faces, width=args.width, height=args.height)
        cam = zs.cameras[0]
        scene = Scene((zs.vertices, zs.faces))
        t0 = time.perf_counter()
        scene.bvh  # noqa: B018 (built here, so that it is timed apart)
        bvh_s = time.perf_counter() - t0
        cast_s = between_s = float("inf")
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            hits = scene.cast(cam)
            t1 = time.perf_counter()
            between = faces_between_pixels(scene, cam, hits)
            t2 = time.perf_counter()
            cast_s, between_s = min(cast_s, t1 - t0), min(between_s, t2 - t1)
        rows.append({"mesh": path.stem, "faces": zs.n_faces, "seen_at_centres": int(len(hits.visible_faces)),
                     "added_between": int(len(between.face_id)), "candidates": between.stats["candidates"],
                     "rays": between.stats["rays"], "cast_s": cast_s, "between_s": between_s, "bvh_build_s": bvh_s})
    print(f"\n{args.width}x{args.height}, each mesh unit-sized, seen whole from 1.6")
    header = (f"{'mesh':<15} {'faces':>8} {'at centres':>10} {'added':>7} {'+%':>6} {'candidates':>10} {'rays':>8} "
              f"{'cast s':>7} {'between s':>9} {'x cast':>6} {'BVH build s':>11}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['mesh']:<15} {r['faces']:>8} {r['seen_at_centres']:>10} {r['added_between']:>7} "
              f"{100 * r['added_between'] / max(r['seen_at_centres'], 1):>6.1f} {r['candidates']:>10} {r['rays']:>8} "
              f"{r['cast_s']:>7.3f} {r['between_s']:>9.3f} {r['between_s'] / r['cast_s']:>6.1f} {r['bvh_build_s']:>11.3f}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"width": args.width, "height": args.height, "rows": rows}, indent=1) + "\n")
    print(f"\nJSON: {out}")


if __name__ == "__main__":
    main()
