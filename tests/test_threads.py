"""The per-view loops' threads (``visibility.accel.threads``): every part claimed exactly once, errors raised
in the caller, and outputs that do not depend on the number of threads."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import trimesh

from calib import Camera
from visibility import Scene
from visibility.accel import threads


@threads.loop_kernel
def _count_claims(counter, n_parts, claims, work):
    while True:
        part = threads.claim(counter)
        if part >= n_parts:
            return
        s = 0.0
        for k in range(200 * (part % 7)):  # parts of unequal cost, so that the threads interleave
            s += np.sqrt(k + 1.0)
        work[part] = s
        claims[part] += 1


@pytest.fixture
def two_threads():
    before = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    yield numba.get_num_threads()
    numba.set_num_threads(before)


def test_every_part_is_claimed_exactly_once(two_threads):
    n = 5000
    claims, work = np.zeros(n, np.int64), np.zeros(n)
    for _ in range(3):
        threads.run(_count_claims, n, claims, work)
    assert np.all(claims == 3)
    assert np.array_equal(work, [sum(np.sqrt(k + 1.0) for k in range(200 * (p % 7))) for p in range(n)])


def test_an_error_in_a_thread_is_raised_in_the_caller(two_threads):
    calls = []

    def loop(counter, name):
        calls.append(name)
        if len(calls) == 2 or two_threads == 1:
            raise ValueError(f"boom {name}")

    with pytest.raises(ValueError, match="boom x"):
        threads.run(loop, "x")
    assert len(calls) == two_threads


def _cast(threads_n, camera, mesh):
    numba.set_num_threads(threads_n)
    hits = Scene(mesh).cast(camera)
    return hits.face_id, hits.t, hits.stats["candidate_pairs"]


@pytest.mark.parametrize("dist", [None, [-0.2, 0.05, 0.001, -0.001, 0.0]])
def test_one_thread_and_two_give_the_same_bits(two_threads, dist):
    sphere = trimesh.creation.icosphere(subdivisions=4)
    mesh = (np.asarray(sphere.vertices), np.asarray(sphere.faces))
    K = [[90.0, 0.0, 63.5], [0.0, 90.0, 47.5], [0.0, 0.0, 1.0]]
    camera = Camera(K, dist, "pinhole" if dist is None else "opencv", 128, 96).look_at((0.3, -2.2, 0.5), (0, 0, 0))
    f1, t1, p1 = _cast(1, camera, mesh)
    f2, t2, p2 = _cast(two_threads, camera, mesh)
    assert (f1 >= 0).sum() > 1000
    assert np.array_equal(f1, f2) and np.array_equal(t1, t2) and p1 == p2


def test_every_thread_runs_each_loop_once_after_a_pause(two_threads):
    """The pool's threads, idle for a while between loops, still run each loop: once on every thread."""
    import threading
    import time

    for pause in (0.0, 0.01, 0.0):
        idents = []
        threads.run(lambda counter: idents.append(threading.get_ident()))
        assert len(idents) == two_threads and len(set(idents)) == two_threads
        time.sleep(pause)


def test_loops_from_several_python_threads_each_run_whole(two_threads):
    """Loops run from several Python threads at once: each loop's parts are all claimed, exactly once."""
    from concurrent.futures import ThreadPoolExecutor

    n, rounds = 700, 25

    def many(_):
        claims, work = np.zeros(n, np.int64), np.zeros(n)
        for _ in range(rounds):
            threads.run(_count_claims, n, claims, work)
        return claims

    with ThreadPoolExecutor(4) as pool:
        for claims in pool.map(many, range(4)):
            assert np.all(claims == rounds)
