"""The first run's compile, split over two processes (``visibility.warmup``): the warm-up calls give the
engine's kernels exactly the types a real view passes, so that the view loads them from numba's cache
rather than compiling them again."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from calib import Camera
from visibility import Scene, warmup
from visibility.accel import binning, frustum, tiles

SETUP_KERNELS = (frustum._vertex_outcodes, frustum._not_culled_parts, frustum._face_regions_parts, binning._bin_parts)


def _camera(kind):
    K = [[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]]
    dist = None if kind == "pinhole" else [-0.2, 0.05, 0.001, -0.001, 0.0]
    return Camera(K, dist, "pinhole" if kind == "pinhole" else "opencv", 64, 48).look_at((0.2, -2.5, 0.4),
                                                                                       (0, 0, 0))


@pytest.mark.parametrize("kind", ["pinhole", "scattered"])
def test_warm_up_gives_the_kernels_the_types_a_view_passes(kind):
    warmup.compile_setup()
    warmup.compile_loop(kind)
    kernels = (*SETUP_KERNELS, warmup._loop_kernel(kind))
    before = [tuple(k.signatures) for k in kernels]
    assert all(before)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    hits = Scene((np.asarray(sphere.vertices), np.asarray(sphere.faces))).cast(_camera(kind))
    assert hits.mask.any() and hits.stats["path"].startswith("tiles")
    assert [tuple(k.signatures) for k in kernels] == before


def test_compile_first_view_skips_the_helper_when_the_loop_is_cached():
    warmup.compile_loop("pinhole")  # compiled, and saved by numba's cache
    assert warmup.is_cached(tiles.cast_pinhole_tiles)
    assert warmup.compile_first_view("pinhole") is False


def test_a_cold_cache_gets_the_loop_from_the_helper_process(tmp_path):
    """With an empty cache: the helper compiles the loop kernel into it, and this process then loads it
    without compiling."""
    code = r"""
from numba.core import event
from visibility import warmup
from visibility.accel import tiles
assert not warmup.is_cached(tiles.cast_pinhole_tiles)
assert warmup.compile_first_view("pinhole")
assert warmup.is_cached(tiles.cast_pinhole_tiles)
compiled = []
class L(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__name__)
    def on_end(self, ev):
        pass
with event.install_listener("numba:compile", L()):
    warmup.compile_loop("pinhole")
assert "cast_pinhole_tiles" not in compiled, compiled
print("ok")
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600,
                         cwd=str(Path(__file__).resolve().parents[1]))
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stderr[-2000:]


def test_the_helper_imports_this_copy_of_the_package_whatever_the_working_directory(tmp_path):
    """A run started in a directory that holds another ``visibility`` package (a source checkout beside an
    installed copy): the helper still compiles this copy's loop kernel, the one this process loads.
    (``python -c`` puts the working directory first on the path, so the helper would import the other.)"""
    decoy = tmp_path / "checkout" / "visibility"
    decoy.mkdir(parents=True)
    (decoy / "__init__.py").write_text("raise ImportError('the decoy package was imported')\n")
    root = str(Path(__file__).resolve().parents[1])
    code = f"""
import sys
sys.path.insert(0, {root!r})
from visibility import warmup
from visibility.accel import tiles
assert not warmup.is_cached(tiles.cast_pinhole_tiles)
assert warmup.compile_first_view("pinhole")
assert warmup.is_cached(tiles.cast_pinhole_tiles), "the helper did not fill the cache"
print("ok")
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600,
                         cwd=str(tmp_path / "checkout"))
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stdout[-500:] + res.stderr[-2000:]
