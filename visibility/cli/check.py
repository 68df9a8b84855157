"""``visibility check``: the ray caster against the rasterizer, per view (``visibility.check``).

``visibility check --mesh M --calib C --out DIR [--views ...]`` writes ``DIR/<view>/check.json`` and
``DIR/<view>/diff.png`` for each view (view names and selection as ``visibility run``) and prints one line
per view, naming the kind of depth compared (z, or the ray distance for cameras that see past 90 degrees).
Exit status 0 when every view was checked, 2 on bad input or when no headless OpenGL platform
works (raised, and mapped to the one line ``visibility: error: ...`` by ``visibility.cli.main``).
"""

from __future__ import annotations

import argparse

from ..kernels.methods import BACKFACE_MODES
from .args import scale


def add_check_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``check`` command to ``subparsers`` (from ``ArgumentParser.add_subparsers``); returns it."""
    p = subparsers.add_parser(
        "check", help="cross-check the ray caster against rasterization (pyrender, headless)",
        description="Cast every view of a calibration against a mesh with the engine and rasterize it with "
        "pyrender (EGL or OSMesa, no GPU needed; cameras past 90 degrees on the faces of a cube); write "
        "DIR/<view>/check.json (coverage and face-id agreement overall and outside a 1-pixel edge band, "
        "depth residuals, in the kind of depth the engine wrote, beside the depth-buffer bound, visible-face "
        "IoU, explained disagreements) and DIR/<view>/diff.png.")
    p.add_argument("--mesh", required=True, help="mesh file trimesh reads (PLY, OBJ, STL, OFF, GLB)")
    p.add_argument("--calib", required=True,
                   help="calibration file (any format 'visibility cameras' reads, see README)")
    p.add_argument("--format", help="calibration format (detected from the content when omitted)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--views", nargs="+", metavar="NAME", help="only these views (calibration or directory names)")
    p.add_argument("--backface", choices=BACKFACE_MODES, default="count",
                   help="back faces are hit (count, default) or ignored (cull), by both methods")
    p.add_argument("--scale", type=scale, default=1.0,
                   help="check at this fraction of each camera's resolution (K scaled; default 1)")
    p.add_argument("--oversample", type=scale, default=1.0,
                   help="distorted and wide cameras: finer rasterizer canvases, this many times the default "
                   "(default 1)")
    p.set_defaults(func=run_check)
    return p


#: How each kind of depth (``Hits.depth_kind``) is named on the command's one line per view.
DEPTH_KIND_WORDS = {"z": "z", "ray_distance": "ray distance"}


def run_check(args) -> int:
    """Run ``visibility check`` for parsed ``args``; 0 on success. Bad input and a missing headless OpenGL
    raise (``calib.InputError``, ``raster_gl.RasterUnavailable``), before any view is cast."""
    from calib import CalibrationError, load_cameras

    from ..batch import BatchError, make_views
    from ..check import check_view, write_check
    from ..mesh import load_mesh
    from ..raster_gl import ensure_available
    from ..scene import Scene

    cameras = load_cameras(args.calib, args.format)
    try:
        views = make_views(cameras, args.views)
    except BatchError as exc:
        raise CalibrationError(str(exc), args.calib) from None
    mesh = load_mesh(args.mesh)
    ensure_available()  # fail before any work when there is no headless OpenGL

    scene = Scene(mesh, backface=args.backface)
    for view in views:
        camera = view.camera if args.scale == 1.0 else view.camera.scaled(args.scale)
        result = check_view(camera, mesh, backface=args.backface, scene=scene, oversample=args.oversample)
        write_check(result, args.out, view.name)
        r = result.report
        fid, cov, d = r["face_id"], r["coverage"], r["disagreements"]
        out_id = fid["outside_band"]["agreement"]
        print(f"{view.name}: coverage {_pct(cov['agreement'])} ({_pct(cov['outside_band']['agreement'])} outside "
              f"the edge band), face id {_pct(fid['agreement'])} ({_pct(out_id)} outside), face IoU "
              f"{_num(r['faces']['iou'])}, depth ({DEPTH_KIND_WORDS[r['depth']['kind']]}) p99 "
              f"{_num(r['depth']['same_face']['p99'])} "
              f"(bound {_num(r['depth']['bound'])}), unexplained {d['unexplained']} px")
    return 0


def _pct(x) -> str:
    return "n/a" if x is None else f"{100.0 * x:.3f}%"


def _num(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"
