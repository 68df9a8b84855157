"""The ``visibility`` command: ``run``, ``cameras``, ``check``, ``convert``, one module each beside this one
(``args`` holds what they share). Argument parsing and exit statuses only.

Exit status: 0 on success; 2 on bad input (calibration, mesh, poses file, arguments, no headless OpenGL for
``check``), printed as one line ``visibility: error: <file>: <problem>`` on stderr, never a traceback; 130
when interrupted (rerun the same command to resume). Input read but left out (views not aligned) is a line
``visibility: warning: ...``. ``main`` is the one place that maps an error to its status.
"""

from __future__ import annotations

import sys
import warnings

from .args import FileError, Parser, UsageError
from .cameras import ROUNDTRIP_STEP, add_cameras_parser
from .check import add_check_parser
from .convert import add_convert_parser
from .run import DEFAULT_OUT, add_run_parser

__all__ = ["main", "build_parser", "ROUNDTRIP_STEP", "DEFAULT_OUT", "UsageError", "FileError"]


def build_parser() -> Parser:
    parser = Parser(prog="visibility", description="Which triangles of a mesh calibrated cameras see: per-pixel "
                    "face id, depth and barycentrics, per-face visibility across views.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    add_run_parser(sub)
    add_cameras_parser(sub)
    add_check_parser(sub)
    add_convert_parser(sub)
    return parser


def _input_errors() -> tuple:
    """The exceptions that are bad input, exit status 2 (imported only when an error reaches ``main``)."""
    from calib import InputError

    from ..raster_gl import RasterUnavailable

    return (InputError, FileError, UsageError, RasterUnavailable)


def _fail(message: str) -> int:
    print(f"visibility: error: {message}", file=sys.stderr)
    return 2


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Calibration warnings as one line each; any other warning as Python prints it."""
    from calib import CalibrationWarning

    if issubclass(category, CalibrationWarning):
        print(f"visibility: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv=None) -> int:
    from calib import CalibrationWarning

    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        with warnings.catch_warnings():
            warnings.simplefilter("always", CalibrationWarning)
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except _input_errors() as exc:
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
