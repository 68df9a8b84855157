"""The ``visibility`` command: ``run``, ``cameras``, ``check``, ``convert``. Argument parsing and exit codes only.

Exit status: 0 on success; 2 on bad input (calibration, mesh, poses file, arguments), printed as one line
``visibility: error: <file>: <problem>`` on stderr, never a traceback; 130 when interrupted (rerun the
same command to resume). Input read but left out (views not aligned) is a line ``visibility: warning: ...``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .kernels.methods import METHODS

#: ``visibility cameras`` measures the round-trip error on every ROUNDTRIP_STEP-th row and column.
ROUNDTRIP_STEP = 4

DEFAULT_OUT = "visibility_out"


class UsageError(Exception):
    """Bad command-line arguments (message without a file)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block; exit status 2 via main()
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _angle(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees, got {text!r}") from None
    if not 0.0 <= value <= 180.0:
        raise argparse.ArgumentTypeError(f"must be within [0, 180] degrees, got {value:g}")
    return value


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value <= 16.0:
        raise argparse.ArgumentTypeError(f"must be within (0, 16], got {value:g}")
    return value


def _depth_scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _output_names() -> tuple:
    from .outputs import OUTPUTS

    return tuple(OUTPUTS)


def _dask_address(text: str) -> str:
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise argparse.ArgumentTypeError(f"local:N needs a worker count N >= 1, got {text!r}")
    return text


# ------------------------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="visibility", description="Which triangles of a mesh calibrated cameras see: per-pixel "
                     "face id, depth and barycentrics, per-face visibility across views.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    run = sub.add_parser("run", help="cast every view of a calibration against a mesh and write the outputs",
                         description="Cast every view of a calibration against a mesh. With neither --mesh nor "
                         "--calib, runs the built-in demo scene and calibration.")
    run.add_argument("--mesh", help="mesh file trimesh reads (PLY, OBJ, STL, OFF, GLB)")
    run.add_argument("--calib", help="calibration file (any format 'visibility cameras' reads, see README)")
    run.add_argument("--format", help="calibration format (detected from the content when omitted)")
    run.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default ./{DEFAULT_OUT})")
    run.add_argument("--views", nargs="+", metavar="NAME", help="only these views (calibration or directory names)")
    run.add_argument("--backface", choices=("count", "cull"), default="count",
                     help="back faces are hit (count, default) or ignored (cull)")
    run.add_argument("--method", choices=tuple(METHODS), default=None,
                     help="ray/triangle method (default: the engine's moller_trumbore_watertight; see README)")
    run.add_argument("--precision", choices=("float64", "float32"), default=None,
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
    run.add_argument("--scale", type=_scale, default=1.0,
                     help="cast at this fraction of each camera's resolution (K scaled; default 1)")
    run.add_argument("--workers", type=_positive_int, default=1,
                     help="processes casting views in parallel (default 1: the engine uses every core)")
    run.add_argument("--dask", metavar="ADDRESS|local:N", type=_dask_address,
                     help="run the views on a Dask scheduler at ADDRESS, or a local cluster of N workers")
    run.add_argument("--min-pixels", type=_nonneg_int, default=1,
                     help="a view sees a face with at least this many pixels of it (default 1)")
    run.add_argument("--max-angle", type=_angle, default=180.0, metavar="DEG",
                     help="a view sees a face at most this far from frontal, in degrees (default 180)")
    run.add_argument("--outputs", metavar="LIST",
                     help="per-view files, a comma list of: default, all, " + ", ".join(_output_names()) +
                     " (default: mask, depth, face_id, visible_faces, camera, and overlay with --images; "
                     "visible_faces and camera are always written; see README \"Outputs of visibility run\")")
    run.add_argument("--depth-scale", type=_depth_scale, default=None, metavar="S",
                     help="depth.png holds round(depth * S), 0 for no hit or out of [1, 65535] "
                     "(default 1000: millimetres for a mesh in metres)")
    run.add_argument("--compress", action="store_true", help="deflate hits.npz and bary.npz")
    run.add_argument("--faces-between-pixels", action="store_true",
                     help="also find the faces visible between pixel centres (rays through points on each "
                     "face; each added face has a certificate in faces_between.csv)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_reader_arguments(run, images=False)
    run.set_defaults(func=cmd_run)

    cams = sub.add_parser("cameras", help="list the cameras of a calibration file",
                          description="One line per camera: name, size, model, fx fy cx cy, coefficients, "
                          f"centre, and the largest pixel -> ray -> pixel error over every {ROUNDTRIP_STEP}th "
                          "row and column.")
    cams.add_argument("calib", metavar="CALIB")
    cams.add_argument("--format", help="calibration format (detected from the content when omitted)")
    _add_reader_arguments(cams)
    cams.set_defaults(func=cmd_cameras)

    _add_check(sub)
    _add_convert(sub)
    return parser


def _add_reader_arguments(parser, images: bool = True) -> None:
    from .cli_convert import add_reader_arguments

    add_reader_arguments(parser, images)


def _add_convert(sub) -> None:
    """Wire ``visibility convert`` (its arguments and its run live in ``visibility.cli_convert``)."""
    from .cli_convert import add_convert_parser, run_convert

    add_convert_parser(sub).set_defaults(func=run_convert)


def _add_check(sub) -> None:
    """Wire ``visibility check`` (its arguments and its run live in ``visibility.cli_check``)."""
    from .cli_check import add_check_parser, run_check

    add_check_parser(sub).set_defaults(func=run_check)


# ----------------------------------------------------------------------------------------- commands
def _fail(message: str) -> int:
    print(f"visibility: error: {message}", file=sys.stderr)
    return 2


def _load_inputs(args):
    """Cameras (placed and scaled as asked) and the mesh of ``visibility run``."""
    from calib import load_cameras

    from . import demo
    from .cli_convert import reader_options
    from .mesh import load_mesh
    from .poses import look_at_pose, place_cameras, read_poses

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


class FileError(Exception):
    def __init__(self, filename, problem):
        super().__init__(f"{filename}: {problem}")


def cmd_run(args) -> int:
    from .batch import BatchError, BatchOptions, run_batch
    from .outputs import DEPTH_SCALE_DEFAULT, OutputError, parse_outputs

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


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def cmd_cameras(args) -> int:
    from calib import load_cameras

    from .cli_convert import reader_options

    cameras = load_cameras(args.calib, args.format, **reader_options(args, args.calib))
    errors: dict = {}  # views sharing intrinsics share the error: measured once
    for i, cam in enumerate(cameras):
        key = (cam.model, cam.width, cam.height, cam.K.tobytes(), cam.dist.tobytes())
        if key not in errors:
            errors[key] = cam.roundtrip_error(ROUNDTRIP_STEP)
        err = errors[key]
        c = cam.center
        coeffs = "[" + " ".join(_fmt(d) for d in cam.dist) + "]"
        print(f"{cam.name or f'camera_{i}'}  {cam.width}x{cam.height}  {cam.model}  "
              f"fx={_fmt(cam.fx)} fy={_fmt(cam.fy)} cx={_fmt(cam.cx)} cy={_fmt(cam.cy)}  dist={coeffs}  "
              f"centre=({_fmt(c[0])}, {_fmt(c[1])}, {_fmt(c[2])})  "
              f"roundtrip_max={err:.3g}px(step {ROUNDTRIP_STEP})")
    return 0


# -------------------------------------------------------------------------------------------- main
def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Calibration warnings as one line each; any other warning as Python prints it."""
    from calib import CalibrationWarning

    if issubclass(category, CalibrationWarning):
        print(f"visibility: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv=None) -> int:
    from calib import CalibrationError, CalibrationWarning

    from .mesh import MeshError
    from .poses import PosesError

    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        with warnings.catch_warnings():
            warnings.simplefilter("always", CalibrationWarning)
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except (CalibrationError, MeshError, PosesError, FileError, UsageError) as exc:
        return _fail(str(exc))
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # output directory not writable, disk full, ...
        name = exc.filename if exc.filename is not None else "output"
        return _fail(f"{name}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as exc:
        # Ctrl-C inside compiled code (numba) surfaces as a SystemError caused by the KeyboardInterrupt.
        if _caused_by_interrupt(exc):
            return _interrupted()
        raise


def _interrupted() -> int:
    print("visibility: interrupted; rerun the same command to resume", file=sys.stderr)
    return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


if __name__ == "__main__":
    sys.exit(main())
