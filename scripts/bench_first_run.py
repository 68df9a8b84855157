"""First run: ``visibility run`` (the demo) with an empty numba cache, then again with the cache it filled.

Each run is a fresh ``visibility run`` process with ``NUMBA_CACHE_DIR`` pointing at a new empty directory
(the cold runs) or at the one the cold run filled (the warm run). Reported per run: seconds from the
process start to the first view's ``done.json`` (its files are written before it), to the end, and whether
the one-time compile message was printed; with ``--kernels``, the numba compile events of another cold
run: which kernels compile, with which signature, and how long each takes (in the run's own process: the
first view's loop kernel, which ``visibility.warmup`` compiles in a helper process, is not among them).

    python scripts/bench_first_run.py [--kernels] [--json PATH]

A benchmark, never a test. It does not make a fresh virtual environment: run it inside one just made
(``python3 -m venv v && . v/bin/activate && pip install . && python scripts/bench_first_run.py``) to
include everything a first run after an install pays.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed_run(cache_dir: Path, out_dir: Path) -> dict:
    """One ``visibility run`` process; the first done.json's time by polling every 20 ms."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    exe = Path(sys.executable).with_name("visibility")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "visibility"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd + ["run", "--out", str(out_dir)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = None
    while proc.poll() is None:
        if first is None and any(out_dir.glob("*/done.json")):
            first = time.perf_counter() - t0
        time.sleep(0.02)
    total = time.perf_counter() - t0
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"visibility run failed:\n{err}")
    return {"first_view_s": first if first is not None else total, "total_s": total,
            "compile_message": "compiling the engine's kernels" in err}


def kernel_times(cache_dir: Path, out_dir: Path) -> list:
    """Compile events of a cold demo run in a child process: (kernel, seconds) in compile order."""
    code = r"""
import json, sys, time
from numba.core import event
records, starts = [], {}
def key(ev):
    return id(ev.data["dispatcher"]), str(ev.data["args"])
class L(event.Listener):
    def on_start(self, ev):
        starts[key(ev)] = time.perf_counter()
    def on_end(self, ev):
        d = ev.data["dispatcher"]
        records.append([d.py_func.__module__ + "." + d.py_func.__qualname__, str(ev.data["args"]),
                        time.perf_counter() - starts.pop(key(ev))])
event.register("numba:compile", L())
from visibility.cli import main
main(["run", "--out", sys.argv[1], "--quiet"])
print(json.dumps(records))
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    res = subprocess.run([sys.executable, "-c", code, str(out_dir)], env=env, capture_output=True, text=True,
                         check=True)
    records = json.loads(res.stdout.strip().splitlines()[-1])
    # numba's own helpers (np.zeros, quicksort ...) compile inside the project's kernels: keep the top level
    return [r for r in records if r[0].split(".")[0] in ("visibility", "calib")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", action="store_true", help="also list the kernels a cold run compiles")
    ap.add_argument("--json", default=str(ROOT / "bench_out" / "bench_first_run.json"))
    args = ap.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench_first_run_") as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        cache.mkdir()
        rows["cold"] = timed_run(cache, tmp / "out_cold")
        rows["warm"] = timed_run(cache, tmp / "out_warm")
        kernels = kernel_times(tmp / "cache_k", tmp / "out_k") if args.kernels else []
    print(f"\n{'run':<18} {'first view s':>12} {'total s':>8}  message")
    for name, r in rows.items():
        print(f"{name:<18} {r['first_view_s']:>12.1f} {r['total_s']:>8.1f}  {'yes' if r['compile_message'] else 'no'}")
    if kernels:
        print(f"\n{'compile s':>9}  kernel (signature)")
        for name, sig, dt in kernels:
            print(f"{dt:>9.2f}  {name} {sig[:90]}")
        print(f"{sum(k[2] for k in kernels):>9.2f}  total")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"runs": rows, "kernels": kernels}, indent=1) + "\n")
    print(f"\nJSON: {out}")


if __name__ == "__main__":
    main()
