"""The first run after an install: say that the engine's kernels compile, and compile those of a second
engine path in a helper process meanwhile.

numba compiles each kernel the first time it is called and keeps it in its cache (``NUMBA_CACHE_DIR``, or
``__pycache__`` beside the sources), so only the first run pays: about a minute for the demo on two cores,
against a second or so once cached. ``CompileNotice`` listens for numba's ``numba:compile`` event, which
fires only when a kernel is really compiled (a cache hit loads it without the event), and writes
``COMPILE_MESSAGE`` once, before the first view is written.

A batch whose views take two engine paths (pinhole views and distorted ones, say) would compile the
second path's kernels only when its first view comes, after the first path's. ``start_helper`` runs
``python -m visibility.warmup CAMERA.json`` in a helper process instead, at the first compile: it casts a
two-triangle scene through a small copy of a view of the other path (the same model, so the same kernel
signatures), which compiles that path's kernels into the cache on the second core while this process
compiles the first path's. numba writes its cache files under temporary names and renames them, so the two
processes never read each other's half-written files. ``VISIBILITY_COMPILE_HELPER=0`` in the environment
turns the helper off (``scripts/bench_first_run.py`` measures with and without it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

COMPILE_MESSAGE = "visibility: compiling the engine's kernels (once; later runs start in about a second)"

#: The helper's copy of a view is this many pixels wide (its kernels do not depend on the size).
HELPER_WIDTH = 32


class CompileNotice:
    """Context manager: calls ``write(COMPILE_MESSAGE)`` and then ``on_first()`` at the first kernel
    compile inside it (in this process), never again. ``compiled`` says whether anything compiled."""

    def __init__(self, write, on_first=None):
        self._write = write
        self._on_first = on_first
        self.compiled = False
        self._ctx = None

    def __enter__(self):
        from numba.core import event

        notice = self

        class _Listener(event.Listener):
            def on_start(self, ev):
                if not notice.compiled:
                    notice.compiled = True
                    notice._write(COMPILE_MESSAGE)
                    if notice._on_first is not None:
                        notice._on_first()

            def on_end(self, ev):
                pass

        self._ctx = event.install_listener("numba:compile", _Listener())
        self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def engine_path_of(camera) -> str:
    """The kernel family a view of ``camera`` runs: its model when it has one to undistort, else pinhole."""
    return camera.model if camera.has_distortion else "pinhole"


def camera_document(camera, method=None, precision=None, backface="count") -> dict:
    """What the helper needs to cast a small copy of ``camera``."""
    return {"model": camera.model, "width": camera.width, "height": camera.height, "K": camera.K.tolist(),
            "dist": camera.dist.tolist(), "method": method, "precision": precision, "backface": backface}


def start_helper(camera, method=None, precision=None, backface="count"):
    """Start ``python -m visibility.warmup`` for ``camera``'s engine path; returns the ``Popen`` (the caller
    ends it, by its pid, when the batch is done) or None when it cannot start or is turned off."""
    if os.environ.get("VISIBILITY_COMPILE_HELPER", "1") == "0":
        return None
    fd, path = tempfile.mkstemp(prefix="visibility-warmup-", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(camera_document(camera, method, precision, backface), f)
    try:
        return subprocess.Popen([sys.executable, "-m", "visibility.warmup", path], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        os.unlink(path)
        return None


def stop_helper(proc) -> None:
    """End the helper when it is still running (it only fills the cache, which is safe to interrupt)."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def warm(document: dict) -> None:
    """Cast a two-triangle scene through a ``HELPER_WIDTH``-wide copy of the camera of ``document``."""
    from calib import Camera

    from .scene import Scene

    cam = Camera(document["K"], document["dist"], document["model"], document["width"], document["height"])
    cam = cam.scaled(HELPER_WIDTH / cam.width)
    # a quad filling the view at z = 1 (camera at the origin, looking down +z)
    s = 4.0
    verts = np.array([[-s, -s, 1.0], [s, -s, 1.0], [s, s, 1.0], [-s, s, 1.0]])
    scene = Scene((verts, np.array([[0, 1, 2], [0, 2, 3]])), bvh="never")
    scene.cast(cam, document.get("backface") or "count", document.get("method"), document.get("precision"))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0]
    try:
        with open(path) as f:
            document = json.load(f)
    finally:
        os.unlink(path)
    warm(document)
    return 0


if __name__ == "__main__":
    sys.exit(main())
