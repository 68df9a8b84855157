"""``visibility run``: cast every view of a calibration against a mesh (or the built-in demo) and write the
outputs (``visibility.batch``). Argument parsing and the inputs' loading only."""

from __future__ import annotations

from pathlib import Path

from ..kernels.methods import BACKFACE_MODES, METHODS, PRECISIONS
from .args import (FileError, UsageError, add_reader_arguments, angle, dask_address, depth_scale, nonneg_int,
                   positive_int, reader_options, scale)

DEFAULT_OUT = "visibility_out"


def add_run_parser(subparsers):
    """Add ``run`` to ``subparsers`` (from ``ArgumentParser.add_subparsers``); returns it."""
    run = subparsers.add_parser(
        "run", help="cast every view of a calibration against a mesh and write the outputs",
        description="Cast every view of a calibration against a mesh. With neither --mesh nor --calib, runs the "
        "built-in demo scene and calibration.")
    run.add_argument("--mesh", help="mesh file trimesh reads (PLY, OBJ, STL, OFF, GLB)")
    run.add_argument("--calib", help="calibration file (any format 'visibility cameras' reads, see README)")
    run.add_argument("--format", help="calibration format (detected from the content when omitted)")
    run.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default ./{DEFAULT_OUT})")
    run.add_argument("--views", nargs="+", metavar="NAME", help="only these views (calibration or directory names)")
    run.add_argument("--backface", choices=BACKFACE_MODES, default="count",
                     help="back faces are hit (count, default) or ignored (cull)")
    run.add_argument("--method", choices=tuple(METHODS), default=None,
                     help="ray/triangle method (default: the engine's moller_trumbore_watertight; see README)")
    run.add_argument("--precision", choices=PRECISIONS, default=None,
                     help="the method's arithmetic (default: float64, see README \"Model no more than the scene needs\")")
    run.add_argument("--images", metavar="DIR", help="photos to draw the overlays over (looked up by view name)")
    run.add_argument("--poses", "--pose", metavar="FILE",
                     help="place the calibration at each pose of FILE (text: 16 numbers a line; JSON; NPY)")
    run.add_argument("--poses-convention", choices=("cam_from_world", "world_from_cam"), default="cam_from_world",
                     help="what the matrices of --poses map (default cam_from_world, OpenCV axes)")
    run.add_argument("--look-at", nargs=6, type=float, action="append",
                     metavar=("EYE_X", "EYE_Y", "EYE_Z", "TGT_X", "TGT_Y", "TGT_Z"),
                     help="place the calibration at EYE looking at TGT (repeatable)")
    run.add_argument("--up", nargs=3, type=float, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"),
                     help="world up for --look-at (default 0 0 1)")
    run.add_argument("--scale", type=scale, default=1.0,
                     help="cast at this fraction of each camera's resolution (K scaled; default 1)")
    run.add_argument("--workers", type=positive_int, default=1,
                     help="processes casting views in parallel (default 1: the engine uses every core)")
    run.add_argument("--dask", metavar="ADDRESS|local:N", type=dask_address,
                     help="run the views on a Dask scheduler at ADDRESS, or a local cluster of N workers")
    run.add_argument("--min-pixels", type=nonneg_int, default=1,
                     help="a view sees a face with at least this many pixels of it (default 1)")
    run.add_argument("--max-angle", type=angle, default=180.0, metavar="DEG",
                     help="a view sees a face at most this far from frontal, in degrees (default 180)")
    run.add_argument("--outputs", metavar="LIST",
                     help="per-view files, a comma list of: default, all, " + ", ".join(_output_names()) +
                     " (default: mask, depth, face_id, visible_faces, camera, and overlay with --images; "
                     "visible_faces and camera are always written; see README \"Outputs of visibility run\")")
    run.add_argument("--depth-scale", type=depth_scale, default=None, metavar="S",
                     help="depth.png holds round(depth * S), 0 for no hit or out of [1, 65535] "
                     "(default 1000: millimetres for a mesh in metres)")
    run.add_argument("--compress", action="store_true", help="deflate hits.npz and bary.npz")
    run.add_argument("--faces-between-pixels", action="store_true",
                     help="also find the faces visible between pixel centres (rays through points on each "
                     "face; each added face has a certificate in faces_between.csv)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_reader_arguments(run, images=False)
    run.set_defaults(func=cmd_run)
    return run


def _output_names() -> tuple:
    from ..outputs import OUTPUTS

    return tuple(OUTPUTS)


def _load_inputs(args):
    """Cameras (placed and scaled as asked) and the mesh of ``visibility run``."""
    from calib import load_cameras

    from .. import demo
    from ..mesh import load_mesh
    from ..poses import look_at_pose, place_cameras, read_poses

    if (args.mesh is None) != (args.calib is None):
        raise UsageError("give both --mesh and --calib, or neither for the built-in demo")
    if args.format is not None and args.calib is None:
        raise UsageError("--format applies to --calib")
    if args.dask and args.workers > 1:
        raise UsageError("--dask and --workers are exclusive (a Dask cluster sets its own workers)")
    if args.images is not None and not Path(args.images).is_dir():
        raise FileError(args.images, "images directory not found")
    if args.calib is None:
        cameras, calib_source = demo.demo_cameras(), str(demo.DEMO_CALIBRATION)
    else:
        options = reader_options(args, args.calib, images_for_overlays=True)
        cameras, calib_source = load_cameras(args.calib, args.format, **options), args.calib
    poses = []
    if args.poses:
        poses += read_poses(args.poses, args.poses_convention)
    for i, la in enumerate(args.look_at or []):
        try:
            R, t = look_at_pose(la[:3], la[3:], args.up)
        except ValueError as exc:
            raise UsageError(f"--look-at {i + 1}: {exc}") from None
        poses.append((f"look_at_{i}" if len(args.look_at) > 1 else "look_at", R, t))
    if poses:
        cameras = place_cameras(cameras, poses)
    if args.scale != 1.0:
        cameras = [c.scaled(args.scale) for c in cameras]
    mesh = load_mesh(args.mesh) if args.mesh is not None else load_mesh(demo.demo_mesh())
    return cameras, calib_source, mesh, (args.mesh or demo.DEMO_MESH_NAME)



def cmd_run(args) -> int:
    from ..batch import BatchError, BatchOptions, run_batch
    from ..outputs import DEPTH_SCALE_DEFAULT, OutputError, parse_outputs

    try:  # before anything is read: a bad list is a usage error, whatever the inputs
        parse_outputs(args.outputs, photos=args.images is not None)
    except OutputError as exc:
        raise UsageError(str(exc)) from None
    depth_scale = DEPTH_SCALE_DEFAULT if args.depth_scale is None else args.depth_scale
    cameras, calib_source, mesh, mesh_source = _load_inputs(args)
    opts = BatchOptions(backface=args.backface, method=args.method, precision=args.precision, images=args.images,
                        min_pixels=args.min_pixels, max_angle_deg=args.max_angle, workers=args.workers,
                        dask=args.dask, progress=not args.quiet, outputs=args.outputs, depth_scale=depth_scale,
                        compress=args.compress, faces_between_pixels=args.faces_between_pixels,
                        extra={"scale": args.scale, "poses": args.poses, "look_at": args.look_at})
    try:
        summary = run_batch(mesh, cameras, args.out, opts, select=args.views, mesh_source=mesh_source,
                            calib_source=calib_source)
    except BatchError as exc:
        source = calib_source if exc.about == "views" else exc.about
        raise FileError(source, str(exc)) if source else UsageError(str(exc)) from None
    run, av = summary["run"], summary["across_views"]
    print(f"{av['views']} views ({run['views_computed']} cast, {run['views_resumed']} already done), "
          f"{av['faces_seen']} of {av['faces']} faces seen, {av['faces_unseen']} unseen; outputs in {args.out}")
    return 0
