"""``visibility cameras``: one line per camera of a calibration file, with its pixel -> ray -> pixel error."""

from __future__ import annotations

from .args import add_reader_arguments, reader_options

#: ``visibility cameras`` measures the round-trip error on every ROUNDTRIP_STEP-th row and column.
ROUNDTRIP_STEP = 4


def add_cameras_parser(subparsers):
    """Add ``cameras`` to ``subparsers`` (from ``ArgumentParser.add_subparsers``); returns it."""
    cams = subparsers.add_parser(
        "cameras", help="list the cameras of a calibration file",
        description="One line per camera: name, size, model, fx fy cx cy, coefficients, centre, and the largest "
        f"pixel -> ray -> pixel error over every {ROUNDTRIP_STEP}th row and column.")
    cams.add_argument("calib", metavar="CALIB")
    cams.add_argument("--format", help="calibration format (detected from the content when omitted)")
    add_reader_arguments(cams)
    cams.set_defaults(func=cmd_cameras)
    return cams


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def cmd_cameras(args) -> int:
    from calib import load_cameras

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
