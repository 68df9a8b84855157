"""The OpenGL side of the rasterizer: the headless platform, the single-sample renderer and the pool of
renderers (``visibility.raster`` draws with them).

``PYOPENGL_PLATFORM`` is read by PyOpenGL when it is first imported. When the user has not set it, the
platforms of ``PLATFORMS`` (EGL, then OSMesa) are each tried in a subprocess and the first that can make
an offscreen renderer is set before pyrender is imported.

Renderers are reused and released (``release_renderers()``, also at exit). With EGL one context serves
every size: it keeps a framebuffer per size (``MAX_CACHED_FRAMEBUFFERS``, least recently used deleted
first). One context, not one per size, because pyrender's EGL platform calls ``eglTerminate`` when a
renderer is deleted, and the display it terminates is shared by every EGL context of the process, so
deleting one renderer breaks all the others; the renderers made here destroy only their own context. A
platform without framebuffers (OSMesa draws into a buffer of fixed size) gets one renderer per size
(``MAX_CACHED_RENDERERS``). Rendering is not thread-safe; a module lock serialises it.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys
import threading
from collections import OrderedDict

import numpy as np

#: Environment variable through which PyOpenGL picks its platform.
PLATFORM_ENV = "PYOPENGL_PLATFORM"
#: Headless platforms, in order of preference: EGL (Mesa's llvmpipe needs no GPU), then OSMesa.
PLATFORMS = ("egl", "osmesa")
#: Seconds a platform probe may take before it counts as not working.
PROBE_TIMEOUT_S = 120
#: Framebuffers (one per size) kept by the renderer of a platform with framebuffers (EGL).
MAX_CACHED_FRAMEBUFFERS = 4
#: Renderers kept, keyed by size, for a platform that draws into a buffer of fixed size (OSMesa).
MAX_CACHED_RENDERERS = 4


class RasterUnavailable(RuntimeError):
    """No headless OpenGL platform works here. The message is one line; the CLI exits with status 2."""


_PROBE = "import pyrender; r = pyrender.OffscreenRenderer(8, 8); r.delete()"
LOCK = threading.RLock()
_GL = None
_RENDERERS: "OrderedDict[tuple[int, int], object]" = OrderedDict()
_SHARED = None


def _probe(platform: str) -> str | None:
    """None when ``platform`` can make an offscreen renderer in a fresh interpreter, else why not."""
    env = dict(os.environ, **{PLATFORM_ENV: platform})
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                              timeout=PROBE_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return type(exc).__name__
    if proc.returncode == 0:
        return None
    lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {proc.returncode}"


def gl_platform() -> str:
    """The PyOpenGL platform in use: the user's ``PYOPENGL_PLATFORM``, else the first of ``PLATFORMS``
    that works here, which is then set. Raises ``RasterUnavailable`` (one line) when none works."""
    chosen = os.environ.get(PLATFORM_ENV)
    if chosen:
        return chosen
    if "OpenGL.platform" in sys.modules:  # PyOpenGL has already loaded its (default, GLX) platform
        raise RasterUnavailable(
            f"PyOpenGL was imported before {PLATFORM_ENV} was set; set {PLATFORM_ENV}=egl (or osmesa) "
            f"before anything imports OpenGL")
    why = []
    for platform in PLATFORMS:
        err = _probe(platform)
        if err is None:
            os.environ[PLATFORM_ENV] = platform
            return platform
        why.append(f"{platform}: {err}")
    raise RasterUnavailable("no headless OpenGL for the rasterizer (" + "; ".join(why) + "); install Mesa's "
                            "EGL (libegl1 libgl1 libgl1-mesa-dri) or OSMesa (libosmesa6, PyOpenGL>=3.1.5)")


def load_gl():
    """pyrender, OpenGL and the classes built on them, imported once the platform is chosen."""
    global _GL
    if _GL is not None:
        return _GL
    platform = gl_platform()
    try:
        import pyrender
        from OpenGL import GL
        from pyrender.renderer import Renderer
    except Exception as exc:  # PyOpenGL raises many types when its platform library is missing
        raise RasterUnavailable(f"cannot load pyrender/OpenGL with {PLATFORM_ENV}={platform}: "
                                f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None

    class _SingleSampleRenderer(Renderer):
        """pyrender's renderer with one single-sample offscreen framebuffer, read back raw: RGBA bytes
        and window depth in [0, 1], rows top first. (pyrender 0.1.45 has no option for this.)"""

        def __init__(self, width, height):
            super().__init__(width, height)
            self._framebuffers = OrderedDict()  # (w, h) -> (framebuffer, colour, depth renderbuffers)

        def _configure_main_framebuffer(self):
            key = (self.viewport_width, self.viewport_height)
            buffers = self._framebuffers.pop(key, None)
            if buffers is None:
                while len(self._framebuffers) >= MAX_CACHED_FRAMEBUFFERS:
                    _, old = self._framebuffers.popitem(last=False)
                    GL.glDeleteFramebuffers(1, [old[0]])
                    GL.glDeleteRenderbuffers(2, [old[1], old[2]])
                cb, db = GL.glGenRenderbuffers(2)
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, cb)
                GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, *key)
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, db)
                GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, *key)
                fb = GL.glGenFramebuffers(1)
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, cb)
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, db)
                status = GL.glCheckFramebufferStatus(GL.GL_DRAW_FRAMEBUFFER)
                if status != GL.GL_FRAMEBUFFER_COMPLETE:
                    raise RuntimeError(f"offscreen framebuffer incomplete (status 0x{int(status):x})")
                buffers = (fb, cb, db)
            self._framebuffers[key] = buffers
            self._main_fb, self._main_cb, self._main_db = buffers
            self._main_fb_ms = self._main_fb  # pyrender draws into _main_fb_ms: the same, single-sample
            self._main_fb_dims = key

        def _delete_main_framebuffer(self):
            for fb, cb, db in getattr(self, "_framebuffers", {}).values():
                GL.glDeleteFramebuffers(1, [fb])
                GL.glDeleteRenderbuffers(2, [cb, db])
            self._framebuffers = OrderedDict()
            self._main_fb = self._main_cb = self._main_db = None
            self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
            self._main_fb_dims = (None, None)

        def _read_raw(self):
            width, height = self.viewport_width, self.viewport_height
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
            rgba = GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
            rgba = np.frombuffer(rgba, dtype=np.uint8).reshape(height, width, 4)[::-1]
            depth = GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
            depth = np.frombuffer(depth, dtype=np.float32).reshape(height, width)[::-1]
            return np.ascontiguousarray(rgba), np.ascontiguousarray(depth)

        def _read_main_framebuffer(self, scene, flags):  # framebuffer path (EGL)
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
            return self._read_raw()

        def read_color_buf(self):  # default-framebuffer path (OSMesa): pyrender calls these two after render
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, 0)
            return self._read_raw()[0]

        def read_depth_buf(self):
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, 0)
            return self._read_raw()[1]

    class _MatrixCamera(pyrender.camera.Camera):
        """A pyrender camera with a given OpenGL projection matrix."""

        def __init__(self, P, znear, zfar):
            super().__init__(znear=znear, zfar=zfar)
            self.P = P

        def get_projection_matrix(self, width=None, height=None):
            return self.P

    from types import SimpleNamespace

    _GL = SimpleNamespace(pyrender=pyrender, GL=GL, Renderer=_SingleSampleRenderer, Camera=_MatrixCamera,
                          platform=platform)
    return _GL


def _destroy_context_only(platform) -> None:
    """EGL ``delete_context`` without ``eglTerminate``: pyrender terminates the display, which is shared
    by every EGL context of the process, so deleting one renderer would break all the others."""
    from OpenGL.EGL import eglDestroyContext

    if platform._egl_display is not None and platform._egl_context is not None:
        eglDestroyContext(platform._egl_display, platform._egl_context)
    platform._egl_context = None
    platform._egl_display = None


def _new_renderer(width: int, height: int):
    gl = load_gl()
    try:
        r = gl.pyrender.OffscreenRenderer(width, height)
    except Exception as exc:
        hint = " (pyrender's OSMesa platform needs PyOpenGL>=3.1.5)" if gl.platform == "osmesa" else ""
        raise RasterUnavailable(f"cannot create a {width}x{height} offscreen renderer with "
                                f"{PLATFORM_ENV}={gl.platform}: {type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}{hint}") from None
    if type(r._platform).__name__ == "EGLPlatform":
        r._platform.delete_context = lambda: _destroy_context_only(r._platform)
    r._platform.make_current()
    r._renderer.delete()
    r._renderer = gl.Renderer(width, height)
    r._platform.make_uncurrent()
    return r


def renderer(width: int, height: int):
    """A single-sample offscreen renderer drawing width x height.

    A platform with framebuffers (EGL) has one renderer for every size, which keeps one framebuffer per
    size (``MAX_CACHED_FRAMEBUFFERS``); one without (OSMesa draws into a buffer of fixed size) has one
    renderer per size (``MAX_CACHED_RENDERERS``, least recently used released first).
    """
    global _SHARED
    key = (int(width), int(height))
    if _SHARED is not None:
        try:
            _SHARED._platform.make_current()
        except Exception:  # the context was lost (another EGL user terminated the display): start again
            _SHARED = None
        else:
            _SHARED.viewport_width, _SHARED.viewport_height = key
            return _SHARED
    r = _RENDERERS.pop(key, None)
    if r is None:
        r = _new_renderer(*key)
        if r._platform.supports_framebuffers():
            _SHARED = r
            return r
        while len(_RENDERERS) >= MAX_CACHED_RENDERERS:
            _, old = _RENDERERS.popitem(last=False)
            old.delete()
    _RENDERERS[key] = r
    return r


#: OpenGL's minimum sub-pixel precision of vertex positions (GL_SUBPIXEL_BITS is at least 4).
GL_MIN_SUBPIXEL_BITS = 4


def subpixel_bits() -> int:
    """GL_SUBPIXEL_BITS of the platform: rasterizers snap vertices to a grid of 2^-bits pixels."""
    gl = load_gl()
    if getattr(gl, "subpixel_bits", None) is None:
        with LOCK:
            r = renderer(8, 8)
            r._platform.make_current()
            gl.subpixel_bits = max(int(gl.GL.glGetIntegerv(gl.GL.GL_SUBPIXEL_BITS)), GL_MIN_SUBPIXEL_BITS)
    return gl.subpixel_bits


def ensure_available() -> str:
    """Make (or reuse) an offscreen renderer now; the platform name, or ``RasterUnavailable``."""
    with LOCK:
        renderer(8, 8)
        return load_gl().platform


def release_renderers() -> None:
    """Release every renderer, framebuffer and OpenGL context made here."""
    global _SHARED
    with LOCK:
        cached = list(_RENDERERS.values()) + ([_SHARED] if _SHARED is not None else [])
        _RENDERERS.clear()
        _SHARED = None
        for r in cached:
            try:
                r.delete()
            except Exception:  # at interpreter exit the GL library may already be gone
                pass


atexit.register(release_renderers)
