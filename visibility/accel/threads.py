"""The per-view loops' threads: each loop one plain numba kernel (``nogil``), run at once on this thread
and on a small pool's, the threads taking the loop's parts one at a time from a shared counter.

Why not numba's ``prange``: its parallel transform compiles a loop's body twice (the function and its
gufunc) and lowers each parfor for seconds more, and the first run after an install waits for it. The
pinhole tile loop compiled in 20-21 s as a ``prange`` loop and in 10-11 s as a plain kernel; the set-up
kernels of a view (culling, face regions, binning) lost 2-3 s each to their ``prange`` wrappers
(``scripts/bench_first_run.py --kernels``). Here a loop is a kernel ``loop(counter, ...)`` that calls
``claim(counter)`` for its next part until none is left: the dynamic schedule of
``parallel_chunksize(1)``, without a return to Python per part (which would wait for the GIL wherever
another Python thread holds it, such as a batch's writers).

Which thread takes which part never changes a bit of the output: each part writes its own elements.
The BVH's traversal loops (``cast_rays``, the per-camera BVH path) are loop kernels too, for their speed:
loaded from numba's cache, their ``prange`` forms ran 15-30 % slower than freshly compiled (the same code
in the same process; a 6.4M-face whole view, 108-130 against 93-97 ms), the loop kernels at the fresh
speed. The BVH's build stays ``prange``: no default run's first view needs it.
"""

from __future__ import annotations

import threading
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import get_num_threads, njit, types
from numba.core import cgutils
from numba.core.errors import NumbaPerformanceWarning
from numba.extending import intrinsic

#: numba's options for a loop kernel. ``parallel`` with every transformation off sends the kernel through
#: numba's parallel pipeline without making a parfor (so without the second compile of a body): that
#: pipeline's passes give the loop the code a ``prange`` body gets, which a plain ``njit`` kernel does not
#: (the pinhole tile loop alone on one thread, terrain oblique: 73-74 ms, as a prange body's 76-86 ms,
#: against 87-101 ms as a plain kernel). ``error_model="numpy"``, as numba compiles a prange body: a
#: division by zero gives inf or nan, which the kernels' tests already handle.
LOOP_OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy",
                "parallel": dict.fromkeys(("comprehension", "prange", "setitem", "reduction", "numpy", "stencil",
                                           "fusion", "inplace_binop"), False)}
# numba warns, once per kernel compiled, that ``parallel`` found nothing to parallelise: that is the intent.
warnings.filterwarnings("ignore", message=r"(?s).*no transformation for parallel execution was possible",
                        category=NumbaPerformanceWarning)

_pool = None
_pool_workers = 0
_pool_lock = threading.Lock()


@intrinsic
def _fetch_add(typingctx, counter):
    """``counter[0] += 1`` as one atomic step (sequentially consistent); returns the value before."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64 and counter.ndim == 1):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [context.get_constant(types.intp, 0)])
        return builder.atomic_rmw("add", ptr, context.get_constant(types.int64, 1), "seq_cst")

    return types.int64(counter), codegen


@njit(cache=True, nogil=True)
def claim(counter):
    """The next part of a loop shared by several threads: 0, 1, 2, ... each to exactly one caller."""
    return _fetch_add(counter)


@njit(cache=True, inline="always")
def claim_range(counter, n, n_parts):
    """The next of ``n_parts`` equal contiguous parts of ``range(n)``: (part, lo, hi), or (-1, 0, 0) when
    every part is taken."""
    part = _fetch_add(counter)
    if part >= n_parts:
        return -1, 0, 0
    per = (n + n_parts - 1) // n_parts
    return part, min(n, part * per), min(n, (part + 1) * per)


def loop_kernel(py_func):
    """Decorator: ``py_func`` compiled as a loop kernel (``LOOP_OPTIONS``), to be run by ``run``."""
    return njit(**LOOP_OPTIONS)(py_func)


def n_threads() -> int:
    """Threads a loop runs on: numba's (``NUMBA_NUM_THREADS``, ``numba.set_num_threads``)."""
    return max(1, int(get_num_threads()))


def _executor(workers: int) -> ThreadPoolExecutor:
    global _pool, _pool_workers
    with _pool_lock:
        if _pool is None or _pool_workers < workers:
            if _pool is not None:
                _pool.shutdown(wait=False)  # its threads finish their tasks, then exit
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="visibility-loop")
            _pool_workers = workers
        return _pool


def run(loop, *args) -> None:
    """``loop(counter, *args)`` on ``n_threads()`` threads at once (this one among them), sharing one
    counter from 0; returns when every call has returned, raising the first error."""
    counter = np.zeros(1, np.int64)
    threads = n_threads()
    if threads == 1:
        loop(counter, *args)
        return
    pool = _executor(threads - 1)
    futures = [pool.submit(loop, counter, *args) for _ in range(threads - 1)]
    try:
        loop(counter, *args)
    finally:
        for fut in futures:
            fut.result()
