"""The first run after an install: say that the engine's kernels are being compiled, once.

numba compiles each kernel the first time it is called and keeps it in its cache (``NUMBA_CACHE_DIR``, or
``__pycache__`` beside the sources), so only the first run pays: about a minute for the demo on two
cores, against a second or so once cached. ``CompileNotice`` listens for numba's ``numba:compile`` event,
which fires only when a kernel is really compiled (a cache hit loads it without the event), and writes
``COMPILE_MESSAGE`` once, before the first view is written. ``scripts/bench_first_run.py`` measures a cold
and a warm run and lists the kernels a cold run compiles.

Compiling the second engine path's kernels (the demo's distorted view) in a helper process while this one
compiles the first path's was tried and left out: on the project's shared 2-core machines it made the
first view later (136 s against 71 s) and the whole run longer (147 s against 104 s), the two compiles
and the cast's threads competing for the same cores.
"""

from __future__ import annotations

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
