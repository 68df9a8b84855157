"""Many views of one mesh: scheduling (in process, a process pool, Dask), resume, across-view outputs.

``run_batch`` casts every view of a calibration against one scene and writes, in ``out_dir``:

- per view, in ``out_dir/<view>/`` (``visibility.outputs.safe_view_names``): the files of the outputs
  chosen (``visibility.outputs.OUTPUTS``; by default ``mask.png``, ``depth.png``, ``face_id.png``,
  ``visible_faces.txt``, ``camera.json``), then ``done.json`` last;
- across views: ``visibility.npz`` (CSR face x view pixel counts, ``scipy.sparse.load_npz`` reads it),
  ``views.json`` (view names in column order), ``best_view.npz`` (per face: best view, its pixel count and
  viewing angle), ``visible_mesh.ply``, ``unseen_faces.txt``, ``coverage.ply`` and ``summary.png``
  (``visibility.pictures``), and ``summary.json``.

Writing. With ``workers=1`` the files of a view are encoded and written on ``WRITER_THREADS`` background
threads while the next view is cast (OpenCV's encoders, zlib and file writes release the GIL); at most
``WRITES_PENDING`` views wait to be written, which bounds the memory held. Pool and Dask workers write their
views themselves, in turn with their casts (the other processes overlap them).

Scheduling. The scene is built once per process. ``workers=1`` casts in this process (the engine's numba
kernels already use every core); ``workers=N`` runs a pool of N spawned processes, the mesh sent to each
once (pool initializer), each with ``cores // N`` numba threads; ``dask="local:N"`` or a scheduler address
runs each view as a Dask task, the mesh scattered to every worker once. Workers write their views'
files themselves, so on a remote cluster ``out_dir`` must be on a file system the workers share.

Resume. Each view has an input hash (``view_hash``: mesh geometry, camera parameters, view name, options,
the photo's bytes). A view is skipped when its ``done.json`` holds that hash and every file it lists has
its recorded size; anything else is cleared and computed again. ``done.json`` is written after every
other file of its view, each of which is written atomically, so a killed run never leaves a view that
looks finished. Across-view files are rebuilt from the per-view files at the end of every run.

Determinism. Every output except the timings in ``done.json`` and ``summary.json`` is a function of the
inputs alone: a resumed run, a pool run and a Dask run write the same bytes as one uninterrupted run.

Faces between pixel centres (``faces_between_pixels``, ``visibility.between``): each view also lists the
faces no pixel centre sees but a ray from its centre does, with 0 pixels in ``visible_faces.txt`` and their
certificates in ``faces_between.csv``. Across views they count as seen by that view while ``min_pixels`` is
at most 1 (visible, by less than a pixel); ``visibility.npz`` holds pixel counts only.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


from . import outputs, overlay
from .across import across_views, write_across_views
from .outputs import DEPTH_SCALE_DEFAULT
from .kernels.methods import BACKFACE_MODES, DEFAULT_METHOD, METHODS, PRECISIONS
from .mesh import Mesh, load_mesh
from .scene import Scene

#: Bumped whenever a per-view file changes form, so resumed runs never mix old and new files.
OUTPUT_FORMAT = 2

SUMMARY_NAME = "summary.json"

#: Background threads writing views' files in a local run: one keeps the writes of a view going while the
#: next is cast; the encoders of one view are sequential, so more threads would only queue.
WRITER_THREADS = 1
#: Views cast and waiting to be written, at most (each holds its hits: ~20 bytes a pixel).
WRITES_PENDING = 2


# ------------------------------------------------------------------------------------------- inputs
class BatchError(ValueError):
    """Bad batch input that is no file's fault alone: an unknown view name, a bad ``--dask`` address.

    ``about`` is ``"views"`` when the calibration is the file to name, else ``None``.
    """

    def __init__(self, message: str, about: str | None = None):
        self.about = about
        super().__init__(message)


@dataclass
class View:
    """One view of a batch.

    Attributes
    ----------
    index : int
        Column of this view in ``visibility.npz``.
    name : str
        Directory name (safe, unique).
    source_name : str or None
        The name the calibration gave (image name).
    camera : calib.Camera
    photo : str or None
        Photo file for the overlay, when ``--images`` holds one.
    hash : str
        Input hash (``view_hash``), filled by ``run_batch``.
    """

    index: int
    name: str
    source_name: str | None
    camera: object
    photo: str | None = None
    hash: str = ""


@dataclass(frozen=True)
class CastOptions:
    """What is asked for each view: back faces, ray/triangle method and precision (None: the engine's
    default, see README "Ray/triangle methods"), faces between pixel centres, and the files to write."""

    backface: str = "count"
    method: str | None = None
    precision: str | None = None
    faces_between_pixels: bool = False
    output: outputs.OutputOptions = outputs.OutputOptions()

    def record(self) -> dict:
        return {"backface": self.backface, "method": self.method, "precision": self.precision,
                "faces_between_pixels": self.faces_between_pixels, **self.output.record()}


@dataclass
class BatchOptions:
    """Options of ``run_batch``.

    Attributes
    ----------
    outputs : str or tuple of str, optional
        Per-view outputs (``visibility.outputs.parse_outputs``: a comma list or names); None for the
        default set (with the overlay when ``images`` is given).
    depth_scale : float
        Stored value per unit of depth in ``depth.png``.
    compress : bool
        Deflate ``hits.npz`` and ``bary.npz``.
    faces_between_pixels : bool
        Also find the faces seen between pixel centres (``visibility.between``).
    """

    backface: str = "count"
    method: str | None = None
    precision: str | None = None
    images: str | None = None
    min_pixels: int = 1
    max_angle_deg: float = 180.0
    workers: int = 1
    dask: str | None = None
    progress: bool = True
    outputs: object = None
    depth_scale: float = DEPTH_SCALE_DEFAULT
    compress: bool = False
    faces_between_pixels: bool = False
    extra: dict = field(default_factory=dict)  # recorded in summary.json only

    @property
    def output(self) -> outputs.OutputOptions:
        chosen = self.outputs
        if chosen is None or isinstance(chosen, str):
            names = outputs.parse_outputs(chosen, photos=self.images is not None)
        else:
            names = outputs.parse_outputs(",".join(chosen), photos=self.images is not None)
        return outputs.OutputOptions(names, float(self.depth_scale), bool(self.compress))

    @property
    def cast(self) -> CastOptions:
        return CastOptions(self.backface, self.method, self.precision, self.faces_between_pixels, self.output)


def mesh_hash(mesh: Mesh) -> str:
    """sha256 of the geometry as loaded (vertices float64, faces int32), independent of the file format."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int32).tobytes())
    return h.hexdigest()


def camera_record(camera) -> dict:
    """The camera's parameters as JSON (floats exact through ``repr``)."""
    return {"model": camera.model, "width": camera.width, "height": camera.height,
            "K": camera.K.tolist(), "dist": camera.dist.tolist(), "R": camera.R.tolist(), "t": camera.t.tolist()}


def _file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def view_hash(mesh_sha: str, view: View, cast: CastOptions) -> str:
    """Input hash of one view: everything its files depend on."""
    h = hashlib.sha256()
    h.update(json.dumps({
        "format": OUTPUT_FORMAT, "mesh": mesh_sha, "name": view.name, **cast.record(),
        "camera": {k: np.asarray(v).tobytes().hex() if k in ("K", "dist", "R", "t") else v
                   for k, v in camera_record(view.camera).items()},
        "photo": _file_sha256(view.photo) if view.photo else None,
    }, sort_keys=True).encode())
    return h.hexdigest()


def make_views(cameras, select=None, images=None) -> list[View]:
    """Views of a calibration: safe names over all cameras (so a selection keeps the full run's names),
    then the selection (by calibration name or safe name), then the photo of each.

    Raises
    ------
    BatchError
        A selected name that is no view (the message lists some that are).
    """
    names = outputs.safe_view_names([c.name for c in cameras])
    views = [View(i, n, c.name, c) for i, (n, c) in enumerate(zip(names, cameras))]
    if select:
        by_name = {}
        for v in views:
            by_name.setdefault(v.name, v)
            if v.source_name is not None:
                by_name.setdefault(v.source_name, v)
        missing = [s for s in select if s not in by_name]
        if missing:
            known = ", ".join(v.name for v in views[:8]) + (" ..." if len(views) > 8 else "")
            raise BatchError(f"no view named {missing[0]!r} (views: {known})", about="views")
        chosen, seen = [], set()
        for s in select:
            v = by_name[s]
            if v.name not in seen:
                seen.add(v.name)
                chosen.append(v)
        views = [View(i, v.name, v.source_name, v.camera) for i, v in enumerate(chosen)]
    for v in views:
        path = overlay.find_photo(images, v.source_name or v.name)
        v.photo = str(path.resolve()) if path is not None else None
    return views


# ----------------------------------------------------------------------------------------- one view
def _set_threads(threads: int | None) -> None:
    if threads:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


def _timing_stats(stats: dict) -> tuple[dict, dict]:
    """Split the engine's stats into timings (keys ending in ``_s``) and the rest."""
    timings = {k: float(v) for k, v in stats.items() if k.endswith("_s")}
    timings.update({f"{k}_s": float(v) for k, v in stats.get("phase_times", {}).items()})
    rest = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in stats.items()
            if not k.endswith("_s") and k != "phase_times"}
    return timings, rest


class ViewWriter:
    """Runs views' write jobs on ``threads`` background threads (none: in the caller, at once), with at most
    ``pending`` jobs waiting; ``drain`` waits for every job and raises the first job's error."""

    def __init__(self, threads: int = WRITER_THREADS, pending: int = WRITES_PENDING):
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="visibility-writer") if threads else None
        self._pending: deque = deque()
        self._limit = max(1, pending)

    def submit(self, job) -> None:
        if self._pool is None:
            job()
            return
        while len(self._pending) >= self._limit:
            self._pending.popleft().result()
        self._pending.append(self._pool.submit(job))

    def drain(self) -> None:
        while self._pending:
            self._pending.popleft().result()

    def close(self, cancel: bool = False) -> None:
        if self._pool is not None:
            if not cancel:
                self.drain()
            self._pool.shutdown(wait=True, cancel_futures=cancel)


def process_view(scene: Scene, view: View, out_dir, cast: CastOptions, writer: ViewWriter | None = None) -> dict:
    """Cast one view, then write its files and then its done-marker (on ``writer``'s threads when given,
    else here); return the marker (its timings without the writing when written in the background), the
    faces seen with their pixel counts, and a warning."""
    view_dir = Path(out_dir) / view.name
    view_dir.mkdir(parents=True, exist_ok=True)
    outputs.clear_view(view_dir)
    t0 = time.perf_counter()
    hits = scene.cast(view.camera, cast.backface, cast.method, cast.precision)
    t1 = time.perf_counter()
    between = None
    if cast.faces_between_pixels:
        from .between import faces_between_pixels

        between = faces_between_pixels(scene, view.camera, hits, cast.backface)
    t2 = time.perf_counter()
    photo, warning = None, None
    if view.photo and "overlay" in cast.output.outputs:
        photo, problem = overlay.load_photo(view.photo, view.camera.width, view.camera.height)
        if problem:
            warning = f"{view.photo}: {problem}; overlay drawn over the shaded render"
    engine_timings, engine_stats = _timing_stats(hits.stats)
    done = {
        "format": OUTPUT_FORMAT, "hash": view.hash, "name": view.name, "source_name": view.source_name,
        "pixels_hit": int(np.count_nonzero(hits.face_id >= 0)), "visible_faces": int(len(hits.visible_faces)),
        "faces_between_pixels": None if between is None else int(len(between.face_id)),
        "engine_path": engine_stats.pop("path", None),
        "degenerate_faces_skipped": int(engine_stats.pop("degenerate_faces", scene.mesh.n_degenerate)),
        "photo": os.path.basename(view.photo) if photo is not None else None,
        "engine": engine_stats,
        "timings": {"cast_s": t1 - t0, "between_s": t2 - t1, "engine": engine_timings},
    }
    vertices, faces = scene.mesh.vertices, scene.mesh.faces

    def write():
        t3 = time.perf_counter()
        files = outputs.write_view(view_dir, hits, view.camera, vertices, faces, photo, cast.output, between,
                                   view.name)
        done["files"] = files
        done["timings"]["write_s"] = time.perf_counter() - t3
        outputs.write_json_atomic(view_dir / outputs.DONE_NAME, done)

    if writer is None:
        write()
    else:
        writer.submit(write)
    faces_seen, counts = hits.visible_faces, hits.pixel_count
    if between is not None and len(between.face_id):
        faces_seen = np.concatenate([faces_seen, between.face_id])
        counts = np.concatenate([counts, np.zeros(len(between.face_id), np.int64)])
        order = np.argsort(faces_seen, kind="stable")
        faces_seen, counts = faces_seen[order], counts[order]
    return {"done": done, "faces": faces_seen, "counts": counts, "warning": warning}


def finished_view(out_dir, view: View) -> dict | None:
    """The done-marker of ``view`` when the view is complete and its hash matches, else None."""
    view_dir = Path(out_dir) / view.name
    done = outputs.read_done(view_dir)
    if done is None or done.get("hash") != view.hash or done.get("format") != OUTPUT_FORMAT:
        return None
    outputs.remove_stale_temporaries(view_dir)
    return done


def view_face_counts(out_dir, view: View, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Visible faces of a finished view and their pixel counts (0: seen between pixel centres only), from
    its ``visible_faces.txt``."""
    faces, counts = outputs.read_visible_faces(Path(out_dir) / view.name / outputs.OUTPUTS["visible_faces"])
    return faces, counts


# ------------------------------------------------------------------------------------ process pool
_WORKER: dict = {}


def _pool_init(mesh: Mesh, threads: int | None, bvh_mode: str) -> None:
    _WORKER["scene"] = Scene(mesh, bvh=bvh_mode)
    _WORKER["threads"] = threads


def _pool_task(view: View, out_dir: str, cast: CastOptions) -> dict:
    _set_threads(_WORKER["threads"])
    return process_view(_WORKER["scene"], view, out_dir, cast)


# -------------------------------------------------------------------------------------------- dask
_DASK_SCENES: dict = {}

#: Give up connecting to a ``--dask ADDRESS`` scheduler after this long.
DASK_CONNECT_TIMEOUT = "15s"


def _dask_task(mesh: Mesh, mesh_sha: str, view: View, out_dir: str, cast: CastOptions, threads,
               bvh_mode: str = "never") -> dict:
    """One view on a Dask worker. The scattered mesh arrives once per worker; its Scene is kept here."""
    scene = _DASK_SCENES.get(mesh_sha)
    if scene is None:
        _DASK_SCENES.clear()
        scene = _DASK_SCENES[mesh_sha] = Scene(mesh, bvh=bvh_mode)
    _set_threads(threads)
    return process_view(scene, view, out_dir, cast)


def _dask_client(address: str):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise BatchError("--dask needs dask.distributed: pip install 'visibility[dask]'") from None
    if address.startswith("local:"):
        try:
            n = int(address.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise BatchError(f"--dask local:N needs a worker count N >= 1, got {address!r}")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        threads = max(1, (os.cpu_count() or 1) // n)
        return Client(cluster), cluster, threads
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT), None, None
    except (OSError, TimeoutError, ValueError) as exc:
        raise BatchError(f"--dask: cannot connect to a scheduler at {address!r} ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None


# --------------------------------------------------------------------------------------- scheduling
def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="view", desc="views", file=sys.stderr,
                disable=not enabled, dynamic_ncols=True, smoothing=0.1)


def _run_views(scene: Scene, mesh_sha: str, todo: list[View], out_dir: Path, opts: BatchOptions, bar) -> dict:
    """Compute ``todo``; return view index -> result of ``process_view``."""
    results: dict = {}

    def take(view, res):
        # int32 halves what is held until the matrix is built (face ids and counts both fit)
        res["faces"] = np.asarray(res["faces"], dtype=np.int32)
        res["counts"] = np.asarray(res["counts"], dtype=np.int32)
        results[view.index] = res
        if res.get("warning"):
            bar.write(f"visibility: warning: {res['warning']}", file=sys.stderr)
        bar.update(1)

    if not todo:
        return results
    if opts.dask:
        client, cluster, threads = _dask_client(opts.dask)
        try:
            from dask.distributed import as_completed as dask_completed

            mesh_future = client.scatter(scene.mesh, broadcast=True, hash=False)
            futures = {client.submit(_dask_task, mesh_future, mesh_sha, v, str(out_dir), opts.cast, threads,
                                     scene.bvh_mode, key=f"visibility-view-{v.hash[:16]}-{v.index}", pure=False): v for v in todo}
            for fut in dask_completed(futures):
                take(futures[fut], fut.result())
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    elif opts.workers > 1:
        import multiprocessing

        threads = max(1, (os.cpu_count() or 1) // opts.workers)
        with ProcessPoolExecutor(max_workers=opts.workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_pool_init, initargs=(scene.mesh, threads, scene.bvh_mode)) as pool:
            futures = {pool.submit(_pool_task, v, str(out_dir), opts.cast): v for v in todo}
            try:
                for fut in as_completed(futures):
                    take(futures[fut], fut.result())
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    else:
        _run_local(scene, todo, out_dir, opts, bar, take)
    return results


def _run_local(scene: Scene, todo: list[View], out_dir: Path, opts: BatchOptions, bar, take) -> None:
    """The views in this process, written on a ``ViewWriter``; at the first kernel compile (a cold numba
    cache) the progress output says so, once, and the first view's compile is split over two processes
    (``visibility.warmup``)."""
    from .warmup import CompileNotice, compile_first_view, loop_kind

    cast = opts.cast

    def say(message):
        if opts.progress:
            bar.write(message, file=sys.stderr)

    writer = ViewWriter()
    try:
        with CompileNotice(say):
            if todo and cast.method in (None, DEFAULT_METHOD) and cast.precision in (None, "float64"):
                compile_first_view(loop_kind(todo[0].camera))
            for v in todo:
                take(v, process_view(scene, v, out_dir, cast, writer))
    except BaseException:
        writer.close(cancel=True)
        raise
    writer.close()


# ------------------------------------------------------------------------------------------ the batch
def run_batch(mesh, cameras, out_dir, options: BatchOptions | None = None, select=None,
              mesh_source: str | None = None, calib_source: str | None = None) -> dict:
    """Cast every view of ``cameras`` against ``mesh`` and write per-view and across-view outputs.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh, (vertices, faces) or path
    cameras : list of calib.Camera
    out_dir : str or Path
        Created if missing. Views already finished there with the same inputs are skipped.
    options : BatchOptions
    select : list of str, optional
        View names (calibration names or directory names) to run; all when omitted.

    Returns
    -------
    dict
        What ``summary.json`` holds.
    """
    opts = options or BatchOptions()
    if opts.backface not in BACKFACE_MODES:
        raise BatchError(f"backface must be one of {BACKFACE_MODES}, got {opts.backface!r}")
    if opts.method is not None and opts.method not in METHODS:
        raise BatchError(f"method must be one of {', '.join(METHODS)}, got {opts.method!r}")
    if opts.precision is not None and opts.precision not in PRECISIONS:
        raise BatchError(f"precision must be float32 or float64, got {opts.precision!r}")
    if opts.workers < 1:
        raise BatchError(f"workers must be >= 1, got {opts.workers}")
    if not (np.isfinite(opts.depth_scale) and opts.depth_scale > 0):
        raise BatchError(f"depth scale must be a positive number, got {opts.depth_scale!r}")
    try:
        cast_options = opts.cast
    except outputs.OutputError as exc:
        raise BatchError(str(exc)) from None
    t_start = time.perf_counter()
    mesh = load_mesh(mesh)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out_dir = out_dir.resolve()  # workers (pool, Dask) may not share this process's working directory
    outputs.remove_stale_temporaries(out_dir)
    scene = Scene(mesh, opts.backface)
    sha = mesh_hash(mesh)
    views = make_views(cameras, select, opts.images)
    for v in views:
        v.hash = view_hash(sha, v, cast_options)

    dones: dict = {}
    for v in views:
        done = finished_view(out_dir, v)
        if done is not None:
            dones[v.index] = done
    todo = [v for v in views if v.index not in dones]
    # whether views that want the BVH path build it, decided once for the batch, so that every view takes
    # the same path whatever the number of workers and the order of the views
    scene.plan_bvh([v.camera for v in todo])
    bar = _progress(len(views), len(dones), opts.progress)
    try:
        results = _run_views(scene, sha, todo, out_dir, opts, bar)
    finally:
        bar.close()
    t_views = time.perf_counter()

    columns, entries = [], []
    for v in views:
        if v.index in results:
            res = results[v.index]
            done, faces, counts, resumed = res["done"], res["faces"], res["counts"], False
        else:
            done = dones[v.index]
            faces, counts = view_face_counts(out_dir, v, mesh.n_faces)
            resumed = True
        columns.append((np.asarray(faces), np.asarray(counts)))
        entry = {k: done[k] for k in ("name", "source_name", "hash", "pixels_hit", "visible_faces",
                                      "faces_between_pixels", "engine_path", "degenerate_faces_skipped", "photo",
                                      "engine", "timings")}
        entry.update(column=v.index, width=v.camera.width, height=v.camera.height, resumed=resumed)
        entries.append(entry)

    result = across_views(mesh, views, columns, opts.min_pixels, opts.max_angle_deg)
    coverage = [e["pixels_hit"] / (v.camera.width * v.camera.height) for e, v in zip(entries, views)]
    write_across_views(out_dir, mesh, views, result, coverage)
    t_end = time.perf_counter()

    summary = {
        "format": OUTPUT_FORMAT,
        "mesh": {"source": mesh_source or mesh.source, "sha256": sha, "faces": mesh.n_faces,
                 "vertices": int(len(mesh.vertices)), "degenerate_faces": mesh.n_degenerate},
        "calibration": {"source": calib_source, "cameras": len(cameras)},
        "options": {**cast_options.record(), "images": opts.images, "min_pixels": opts.min_pixels,
                    "max_angle_deg": opts.max_angle_deg, **opts.extra},
        "views": entries,
        "across_views": {
            "views": len(views), "faces": mesh.n_faces, "faces_seen": int(result["seen"].sum()),
            "faces_unseen": int((~result["seen"]).sum()), "matrix_nonzeros": int(result["matrix"].nnz),
            "faces_hit_by_any_view": int(np.count_nonzero(np.diff(result["matrix"].indptr))),
            "faces_seen_only_between_pixels": int(np.count_nonzero(result["seen"] & (result["best_pixels"] == 0))),
        },
        "run": {"workers": opts.workers, "dask": opts.dask, "views_computed": len(results),
                "views_resumed": len(dones), "views_s": t_views - t_start, "across_views_s": t_end - t_views,
                "total_s": t_end - t_start,
                "views_per_s": (len(results) / (t_views - t_start)) if results else None},
    }
    outputs.write_json_atomic(out_dir / SUMMARY_NAME, summary)
    return summary
