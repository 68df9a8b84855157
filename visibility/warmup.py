"""The first run after an install: compile the first view's kernels on both cores, and say that the
engine's kernels are being compiled, once.

numba compiles each kernel the first time it is called and keeps it in its cache (``NUMBA_CACHE_DIR``, or
``__pycache__`` beside the sources), so only the first run pays: about 17 s for the demo on two cores (10 s
to its first view), against a second or so once cached. ``CompileNotice`` listens for numba's
``numba:compile`` event, which fires only when a kernel is really compiled (a cache hit loads it without the
event), and writes ``COMPILE_MESSAGE`` once, before the first view is written.
``scripts/bench_first_run.py`` measures a cold and a warm run and lists the kernels a cold run compiles.

numba compiles on one core. When the first view's loop kernel is not in the cache yet,
``compile_first_view`` splits that view's compile in two: a helper process compiles the loop kernel
(``tiles.cast_pinhole_tiles``, or ``cast_scattered_cells`` for a distorted or wide camera) into the cache,
while this process compiles the set-up kernels (culling, face regions, binning) on a tiny scene of the
same types; it then waits for the helper and loads the loop from the cache. A mismatch of types would only
cost a second compile, never a different result.

Compiling the second engine path's kernels (the demo's distorted view) in a helper process while this one
compiled the first path's was tried and left out: on the project's shared 2-core machines it made the
first view later (136 s against 71 s) and the whole run longer (147 s against 104 s), the two compiles
and the cast's threads competing for the same cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

COMPILE_MESSAGE = "visibility: compiling the engine's kernels (once; later runs start in about a second)"


class CompileNotice:
    """Context manager: calls ``write(COMPILE_MESSAGE)`` at the first kernel compile inside it (in this
    process), never again. ``compiled`` says whether anything compiled."""

    def __init__(self, write):
        self._write = write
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

            def on_end(self, ev):
                pass

        self._ctx = event.install_listener("numba:compile", _Listener())
        self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


# ----------------------------------------------------------------------- the first view's compile, split
#: The helper process may take this long (seconds) before this process stops waiting and compiles itself.
HELPER_TIMEOUT_S = 300.0


def _tiny_view():
    """One triangle in front of an 8 x 8 pinhole view, with the types ``tiles.cast_camera`` passes."""
    verts = np.array([[-1.0, -1.0, 4.0], [1.0, -1.0, 4.0], [0.0, 1.0, 4.0]])
    faces = np.array([[0, 1, 2]], np.int32)
    return verts, faces, np.ones(1, np.bool_), np.eye(3), np.zeros(3), (8.0, 0.0, 3.5, 8.0, 3.5)


def compile_setup() -> None:
    """Compile a view's set-up kernels (culling, face regions, binning) by running them on a tiny view (one
    signature serves pinhole and scattered views)."""
    from .accel.binning import bin_faces
    from .accel.frustum import cull_faces, face_regions
    from .accel.views import pinhole_rect

    verts, faces, face_ok, R, origin, (fx, skew, cx, fy, cy) = _tiny_view()
    rect = pinhole_rect(8, 8)
    cand = cull_faces(verts, origin, faces, face_ok, R, fx, skew, cx, fy, cy, rect)
    box, _, keep, lines = face_regions(verts, origin, faces, cand, face_ok, R, fx, skew, cx, fy, cy, rect, False,
                                       True)
    bin_faces(box, keep, lines, -0.5, -0.5, 8.0, 1, 1)


def compile_loop(kind: str) -> None:
    """Compile the tile loop of a ``kind`` ("pinhole" or "scattered") view, on a tiny view of no faces."""
    from .accel import threads, tiles
    from .accel.frustum import LINE_WORDS
    from .accel.views import scattered_pixels

    verts, faces, _, R, origin, (fx, skew, cx, fy, cy) = _tiny_view()
    cand, items = np.zeros(0, np.int32), np.zeros(0, np.int32)
    box, zmin, lines = np.zeros((0, 4)), np.zeros(0), np.zeros((0, LINE_WORDS))
    outs = tiles.miss_outputs(4)
    if kind == "pinhole":
        threads.run(tiles.cast_pinhole_tiles, verts, origin, faces, cand, box, zmin, lines, np.zeros(2, np.int64),
                    items, 1, 1, 2, 2, fx, skew, cx, fy, cy, R, False, *outs)
        return
    sp = scattered_pixels(np.zeros((4, 2)), None, np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]))
    threads.run(tiles.cast_scattered_cells, verts, origin, faces, cand, box, zmin, lines,
                np.zeros(sp.nx * sp.ny + 1, np.int64), items, sp.pix_start, sp.pix_list, sp.x0, sp.y0, sp.cell, sp.nx,
                sp.cell_sub, sp.sub_base, sp.sub_start, sp.cell_uv, *tiles.ray_sources(sp), R, False, *outs)


def loop_kind(camera) -> str:
    """The tile loop a camera's view takes: "pinhole" (rays made from K on the fly), else "scattered" (a
    distorted camera, or one whose rays are unit directions), as ``Scene.cast`` chooses."""
    return "pinhole" if camera.rays_on_plane and not camera.has_distortion else "scattered"


def _loop_kernel(kind: str):
    from .accel import tiles

    return tiles.cast_pinhole_tiles if kind == "pinhole" else tiles.cast_scattered_cells


def is_cached(dispatcher) -> bool:
    """Whether numba's cache holds a compiled version of ``dispatcher`` (its index file exists); True
    when that cannot be told (an unknown numba layout: compile as usual)."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:
        return True


def compile_first_view(kind: str) -> bool:
    """Before the first view of a run: when its loop kernel is not cached, compile it in a helper process
    while this one compiles the set-up kernels (see the module's docstring). Returns whether it did."""
    if is_cached(_loop_kernel(kind)):
        return False
    # The helper imports this very copy of the package, first on its path: numba's cache is keyed by the
    # source file, so a copy found elsewhere (``python -c`` puts the working directory first, which may be
    # a source checkout beside an installed package) would fill the cache for nothing.
    root = str(Path(__file__).resolve().parents[1])
    try:
        helper = subprocess.Popen([sys.executable, "-c", f"import sys; sys.path.insert(0, {root!r}); "
                                   f"from visibility.warmup import compile_loop; compile_loop({kind!r})"],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return False  # no helper: the view compiles everything here, as before
    try:
        try:
            compile_setup()
        except Exception:  # noqa: BLE001 - a speed-up only: the view compiles what it needs as usual
            pass  # (tests/test_warmup.py calls compile_setup and compile_loop directly)
        try:
            helper.wait(timeout=HELPER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            helper.kill()  # the view then compiles its loop here
            helper.wait()
    except BaseException:
        helper.kill()
        helper.wait()
        raise
    return True
