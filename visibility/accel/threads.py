"""The per-view loops' threads: each loop one plain numba kernel (``nogil``), run at once on this thread
and on helper threads (``_Team``), the threads taking the loop's parts one at a time from a shared counter.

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

Handing a loop to the helpers: they wait for the next loop by spinning on a generation word without the
GIL (``_next_loop``) for ``SPIN_S`` after their last one, then sleep on a condition; the caller waits for
them the same way (``_wait_finished``). A view's set-up and loops follow one another within microseconds,
so the helpers are mostly still awake: on this 2-core VM, waking a sleeping thread and waiting for its
reply took 80-90 us; a loop of 170 us of work on two threads took 69-118 us beyond half of it through a
``ThreadPoolExecutor``, 10-32 us with spinning helpers. A fisheye cast through five cube faces runs 23
loops. Loops from several Python threads run one after another (``_run_lock``; ``run`` is not
re-entrant).
"""

from __future__ import annotations

import os
import threading
import time
import warnings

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


@intrinsic
def _load(typingctx, word):
    """``word[0]`` read as one atomic step (sequentially consistent): a spinning reader sees every store."""
    if not (isinstance(word, types.Array) and word.dtype == types.int64 and word.ndim == 1):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [context.get_constant(types.intp, 0)])
        return builder.load_atomic(ptr, "seq_cst", 8)

    return types.int64(word), codegen


@njit(cache=True, nogil=True)
def _fetch_add_py(word):
    """``_fetch_add`` for Python callers."""
    return _fetch_add(word)


@njit(cache=True, nogil=True)
def _wait_for(word, at_least, spins):
    """Spin (without the GIL) until ``word[0] >= at_least``, at most ``spins`` reads; returns the last value
    read."""
    v = _load(word)
    for _ in range(spins):
        if v >= at_least:
            return v
        v = _load(word)
    return v


@intrinsic
def _store(typingctx, word, value):
    """``word[0] = value`` as one atomic step (sequentially consistent)."""
    if not (isinstance(word, types.Array) and word.dtype == types.int64 and word.ndim == 1):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [context.get_constant(types.intp, 0)])
        builder.store_atomic(args[1], ptr, "seq_cst", 8)
        return context.get_dummy_value()

    return types.none(word, types.int64), codegen


@njit(cache=True, nogil=True)
def _next_loop(finished, gen, seen, counters, spins):
    """A helper between two loops, without the GIL: reports loop ``seen`` finished (``finished[0]``), spins
    until a later loop is published in ``gen`` (at most ``spins`` reads), then until the caller has claimed
    its first part from that loop's counter (``counters``, ``RING`` words 8 apart), so that it has left the
    GIL (at most ``spins // 16`` reads: a loop in Python claims nothing). Returns ``gen``'s value, ``seen``
    on a timeout."""
    _store(finished, seen)
    g = _wait_for(gen, seen + 1, spins)
    if g > seen:
        k = 8 * (g % RING)
        _wait_for(counters[k:k + 1], 1, spins // 16)
    return g


@njit(cache=True, nogil=True)
def _wait_finished(finished, workers, g, spins):
    """Spin (without the GIL) until every helper has finished loop ``g`` (its word ``finished[8 k] >= g``),
    at most ``spins`` rounds; returns whether they have."""
    for _ in range(spins):
        done = True
        for k in range(workers):
            if _load(finished[8 * k:8 * k + 1]) < g:
                done = False
                break
        if done:
            return True
    return False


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


#: How long a helper thread spins for the next loop after its last one, and the caller for its helpers to
#: finish, before they sleep (seconds; the spin's reads are counted by ``_SPINS_PER_S``, measured once).
SPIN_S = 0.0005
_SPINS_PER_S = None


def _spins(seconds: float) -> int:
    global _SPINS_PER_S
    if _SPINS_PER_S is None:
        word = np.zeros(1, np.int64)
        _wait_for(word, 1, 10)  # compiled (or loaded) first
        n = 200_000
        t0 = time.perf_counter()
        _wait_for(word, 1, n)
        _SPINS_PER_S = n / max(time.perf_counter() - t0, 1e-6)
    return max(1, int(seconds * _SPINS_PER_S))


#: Counters a team cycles through, one per loop: a loop a caller abandoned (an interrupt while it waited)
#: may still run on a helper, and must not claim the parts of the next one.
RING = 4


class _Team:
    """``workers`` helper threads that run each loop handed to them with the caller (``run``). Loop ``g`` is
    published by bumping ``gen`` to ``g``; helper k reports it finished by writing ``g`` to its word of
    ``finished``. Every handover happens in ``_next_loop`` and ``_wait_finished``, outside the GIL, so that
    neither side waits to take it from a thread that is about to let it go (CPython's GIL sleeps its
    waiters: about 40 us a wake here)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.gen = np.zeros(8, np.int64)  # each word on its own cache line
        self.finished = np.zeros(8 * workers, np.int64)
        self.counters = np.zeros(8 * RING, np.int64)
        self.job = None
        self.wake = threading.Condition()
        self.spins = _spins(SPIN_S)
        for k in range(workers):
            threading.Thread(target=self._serve, args=(k,), name=f"visibility-loop-{k}", daemon=True).start()

    def _serve(self, k):
        mine = self.finished[8 * k:8 * k + 1]
        seen = 0
        while True:
            g = int(_next_loop(mine, self.gen, seen, self.counters, self.spins))
            if g == seen:  # no loop within the spin: sleep until one is published
                with self.wake:
                    while int(self.gen[0]) == seen:
                        self.wake.wait()
            # the latest loop (a loop published and abandoned meanwhile is skipped: its caller has gone)
            g, loop, counter, args, errors = self.job
            try:
                loop(counter, *args)
            except BaseException as exc:  # raised in the caller by ``run``
                errors.append(exc)
            seen = g

    def run(self, loop, args):
        errors = []
        g = int(self.gen[0]) + 1
        counter = self.counters[8 * (g % RING):8 * (g % RING) + 1]
        counter[0] = 0
        self.job = (g, loop, counter, args, errors)
        with self.wake:
            _fetch_add_py(self.gen)
            self.wake.notify_all()
        try:
            loop(counter, *args)
        finally:
            while not _wait_finished(self.finished, self.workers, g, self.spins):
                time.sleep(20e-6)
        if errors:
            raise errors[0]


_teams: dict = {}
_run_lock = threading.Lock()


def _reset_after_fork():
    global _run_lock
    _teams.clear()  # a forked child has none of the parent's threads
    _run_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_after_fork)


def run(loop, *args) -> None:
    """``loop(counter, *args)`` on ``n_threads()`` threads at once (this one among them), sharing one
    counter from 0; returns when every call has returned, raising the first error. Loops from several
    Python threads run one after another."""
    threads = n_threads()
    if threads == 1:
        loop(np.zeros(1, np.int64), *args)
        return
    with _run_lock:
        team = _teams.get(threads - 1)
        if team is None:
            team = _teams[threads - 1] = _Team(threads - 1)
        team.run(loop, args)
