"""What every command shares: the one-line usage and file errors, the argument types, and the calibration
readers' options (``--images``, ``--image-size``, ``--world``). Imports nothing of the other commands."""

from __future__ import annotations

import argparse


class UsageError(Exception):
    """Bad command-line arguments (message without a file)."""


class FileError(Exception):
    """A named input file or folder that cannot be used (``<file>: <problem>``)."""

    def __init__(self, filename, problem):
        super().__init__(f"{filename}: {problem}")


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block; exit status 2 via main()
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _number(text: str, kind, what: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def _int_at_least(lowest: int, what: str):
    """An argument type: an integer (``what`` names it in the message) of at least ``lowest``."""
    def parse(text: str) -> int:
        value = _number(text, int, what)
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be >= {lowest}, got {value}")
        return value

    return parse


positive_int = _int_at_least(1, "an integer")
nonneg_int = _int_at_least(0, "an integer")
image_size = _int_at_least(1, "a number of pixels")


def angle(text: str) -> float:
    value = _number(text, float, "degrees")
    if not 0.0 <= value <= 180.0:
        raise argparse.ArgumentTypeError(f"must be within [0, 180] degrees, got {value:g}")
    return value


def scale(text: str) -> float:
    """A resolution factor in (0, 16] (``--scale`` of ``run`` and ``check``, ``--oversample``)."""
    value = _number(text, float, "a number")
    if not 0.0 < value <= 16.0:
        raise argparse.ArgumentTypeError(f"must be within (0, 16], got {value:g}")
    return value


def depth_scale(text: str) -> float:
    value = _number(text, float, "a number")
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def dask_address(text: str) -> str:
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise argparse.ArgumentTypeError(f"local:N needs a worker count N >= 1, got {text!r}")
    return text


def add_reader_arguments(parser, images: bool = True) -> None:
    """The reader options of ``calib.readers.load_cameras`` as command-line arguments."""
    from calib.readers.opensfm import WORLDS

    if images:
        parser.add_argument("--images", metavar="DIR",
                            help="folder of the photos, for formats that take image sizes from them (Bundler, "
                                 "RealityCapture, OpenMVS with a normalised K)")
    parser.add_argument("--image-size", nargs=2, type=image_size, metavar=("W", "H"),
                        help="image size of every view when the photos are absent (Bundler, RealityCapture, OpenMVS)")
    parser.add_argument("--world", choices=WORLDS, default=None,
                        help="OpenSfM / OpenDroneMap: the file's frame (default), ODM's full UTM coordinates, "
                             "or ECEF from reference_lla.json")


def reader_options(args, calib_path, images_for_overlays: bool = False) -> dict:
    """The reader options given on the command line for ``calib_path``.

    ``--images`` of ``visibility run`` is the folder of the overlays' photos; it is passed to the reader
    too when the format takes it (``images_for_overlays``), and otherwise not.
    """
    from calib.readers import FORMATS, detect_format

    options = {"image_size": tuple(args.image_size) if args.image_size else None, "world": args.world}
    if getattr(args, "images", None) is not None:
        if not images_for_overlays:
            options["images"] = args.images
        elif "images" in getattr(FORMATS.get(args.format or detect_format(calib_path)), "OPTIONS", ()):
            options["images"] = args.images
    return options
