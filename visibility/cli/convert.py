"""``visibility convert``: argument parsing and file writing only (reading is ``calib.readers``, the output
formats are ``calib.writers`` and ``calib.readers.colmap``).

Every output is written to a temporary name in its own folder and renamed over the final one, so an
interrupted conversion leaves the old output or the new one, never half of one.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .args import add_reader_arguments, reader_options

#: The file written when ``OUTPUT`` is a folder, per target that writes one file.
DEFAULT_NAMES = {"nerf": "transforms.json", "opencv": "calibration.yml"}


def add_convert_parser(sub):
    """Add ``convert`` to ``sub`` (from ``ArgumentParser.add_subparsers``)."""
    from calib.readers import FORMATS
    from calib.writers import TARGETS

    parser = sub.add_parser("convert", help="convert a calibration to COLMAP, transforms.json or OpenCV",
                            description="Read every camera of INPUT (any format 'visibility cameras' reads) and "
                            "write them to OUTPUT: a COLMAP model folder (colmap: text, colmap-bin: binary), a "
                            "NeRF / nerfstudio transforms.json (nerf), or an OpenCV FileStorage file (opencv: "
                            ".yml, .yaml, .xml or .json). Cameras a target cannot hold exactly are a one-line "
                            "error.")
    parser.add_argument("input", metavar="INPUT")
    parser.add_argument("output", metavar="OUTPUT")
    parser.add_argument("--to", required=True, choices=TARGETS, help="output format")
    parser.add_argument("--format", choices=tuple(FORMATS),
                        help="input format (detected from the content when omitted)")
    add_reader_arguments(parser)
    parser.set_defaults(func=run_convert)
    return parser


def _write_colmap(folder: Path, cameras, binary: bool) -> None:
    """A COLMAP model written into a temporary folder beside ``folder``, then each file renamed into it."""
    from calib.readers import write_colmap_binary, write_colmap_text

    tmp = folder.parent / f".{folder.name}.tmp-{os.getpid()}"
    try:
        written = (write_colmap_binary if binary else write_colmap_text)(tmp, cameras)
        folder.mkdir(parents=True, exist_ok=True)
        for f in sorted(written.iterdir()):
            os.replace(f, folder / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_convert(args) -> int:
    from calib import load_cameras
    from calib.readers import detect_format
    from calib.writers import nerf_transforms_bytes, opencv_storage_bytes

    from ..outputs import write_bytes_atomic

    cameras = load_cameras(args.input, args.format, **reader_options(args, args.input))
    output = Path(args.output)
    if args.to in ("colmap", "colmap-bin"):
        _write_colmap(output, cameras, binary=args.to == "colmap-bin")
    else:
        if output.is_dir():
            output = output / DEFAULT_NAMES[args.to]
        if not output.parent.is_dir():
            output.parent.mkdir(parents=True, exist_ok=True)
        if args.to == "nerf":
            data = nerf_transforms_bytes(cameras, str(output))
        else:
            data = opencv_storage_bytes(cameras, output.suffix.lower(), str(output))
        write_bytes_atomic(output, data)
    print(f"{len(cameras)} cameras of {args.input} ({args.format or detect_format(args.input)}) written to {output} "
          f"({args.to})")
    return 0
