"""Loading and validating triangle meshes (trimesh), degenerate faces, camera-relative copies."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numba import njit

from calib import InputError

from .accel import threads


class MeshError(InputError):
    """Bad mesh input (see ``calib.errors.InputError``: one line, ``<source>: <problem>``, exit status 2)."""


@dataclass
class Mesh:
    """A validated triangle mesh, exactly as loaded (no merging, no reordering of faces).

    Attributes
    ----------
    vertices : (V, 3) float64
        World coordinates, as in the file.
    faces : (F, 3) int32
        Vertex indices per face; face ids index this array.
    degenerate : (F,) bool
        Zero-area faces (repeated vertex, or collinear in float64): skipped by the engine, never hit.
    source : str or None
        Where the mesh came from, for messages.
    """

    vertices: np.ndarray
    faces: np.ndarray
    degenerate: np.ndarray
    source: str | None = None

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_degenerate(self) -> int:
        return int(self.degenerate.sum())

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64, min and max corner of the vertices used by faces."""
        used = self.vertices[_used_vertices(self.faces, len(self.vertices))] if len(self.faces) else self.vertices
        return np.stack([used.min(axis=0), used.max(axis=0)])

    def relative_to(self, origin) -> np.ndarray:
        """(V, 3) float64 vertices minus ``origin``, computed in float64 (the camera-relative copy)."""
        return self.vertices - np.asarray(origin, dtype=np.float64)

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def engine_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices, faces) for the engine: the same faces in the same order, each with its vertices in
        the same order and with the same coordinates, but for a big mesh whose vertices lie far from the
        order its faces use them in, renumbered in order of first use (``vertex_fetch_order``), so that a
        view's passes over its faces in face order read the vertices nearly sequentially. Face ids,
        barycentrics and every hit are unchanged; only vertex ids differ from ``vertices`` and ``faces``.
        """
        if not scattered_vertex_order(self.faces):
            return self.vertices, self.faces
        order, faces = vertex_fetch_order(self.faces, len(self.vertices))
        return np.ascontiguousarray(self.vertices[order]), faces


def _zero_area(vertices, faces):
    """(F,) bool: faces of exactly zero area in float64, (B-A) x (C-A) == 0 relative to their first vertex.

    Any face with a non-zero cross product can be hit, and M-T decides thin ones by its own test; these
    cannot, so the engine skips them and counts them.
    """
    out = np.empty(faces.shape[0], np.bool_)
    threads.run(_zero_area_parts, 16, vertices, faces, out)
    return out


@threads.loop_kernel
def _zero_area_parts(counter, n_parts, vertices, faces, out):
    while True:
        part, lo, hi = threads.claim_range(counter, faces.shape[0], n_parts)
        if part < 0:
            return
        for f in range(lo, hi):
            a = vertices[faces[f, 0]]
            b = vertices[faces[f, 1]]
            c = vertices[faces[f, 2]]
            e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
            e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
            nx = e1y * e2z - e1z * e2y
            ny = e1z * e2x - e1x * e2z
            nz = e1x * e2y - e1y * e2x
            out[f] = nx == 0.0 and ny == 0.0 and nz == 0.0


#: Meshes from this many faces have their vertices renumbered for the engine when their order is scattered
#: (``Mesh.engine_arrays``): as ``frustum.GROUP_MIN_FACES``, where a view's passes are over many faces.
RENUMBER_MIN_FACES = 200_000
#: Scattered: the median jump in vertex id between consecutive faces' first vertices exceeds this many
#: vertices (24 bytes each: 1024 of them span 24 KiB, within a core's L1 and L2 caches). A mesh written
#: strip by strip or cell by cell jumps by a few ids; the zoo's 6.4M-face subdivided mesh by 611,329.
SCATTERED_VERTEX_JUMP = 1024


def scattered_vertex_order(faces: np.ndarray) -> bool:
    """Whether a big mesh's faces read their vertices far apart, in the order of the faces (median jump
    of the first vertex id between consecutive faces above ``SCATTERED_VERTEX_JUMP``)."""
    if faces.shape[0] < RENUMBER_MIN_FACES:
        return False
    jumps = np.abs(np.diff(faces[:, 0].astype(np.int64)))
    return bool(np.median(jumps) > SCATTERED_VERTEX_JUMP)


@njit(cache=True)
def vertex_fetch_order(faces, n_vertices):
    """Vertex ids in order of first use by ``faces`` (face by face, corner by corner), and ``faces``
    renumbered to them: (order (U,) int64 of the U used vertices, faces (F, 3) int32). Unused vertices
    are left out. ``vertices[order][new_faces] == vertices[faces]`` exactly."""
    new_id = np.full(n_vertices, -1, np.int32)
    order = np.empty(n_vertices, np.int64)
    out = np.empty((faces.shape[0], 3), np.int32)
    k = 0
    for f in range(faces.shape[0]):
        for j in range(3):
            v = faces[f, j]
            if new_id[v] < 0:
                new_id[v] = k
                order[k] = v
                k += 1
            out[f, j] = new_id[v]
    return order[:k], out


def _used_vertices(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) bool, vertices some face uses (a scatter, O(F): np.unique would sort 3F indices)."""
    used = np.zeros(n_vertices, dtype=bool)
    used[faces.ravel()] = True
    return used


def _from_arrays(vertices, faces, source) -> Mesh:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"vertices must be (V, 3), got shape {vertices.shape}", source)
    if faces.size == 0 or len(vertices) == 0:
        raise MeshError("mesh is empty (no faces)", source)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshError(f"faces must be triangles (F, 3), got shape {faces.shape}", source)
    if not np.issubdtype(faces.dtype, np.integer):
        raise MeshError("face indices must be integers", source)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"face indices out of range [0, {len(vertices)}): min {faces.min()}, max {faces.max()}",
                        source)
    used = _used_vertices(faces, len(vertices))
    if not np.all(np.isfinite(vertices[used])):
        raise MeshError("vertices have NaN or inf coordinates", source)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    vertices = np.ascontiguousarray(vertices)
    return Mesh(vertices, faces, _zero_area(vertices, faces), source)


def load_mesh(mesh) -> Mesh:
    """A Mesh from a ``trimesh.Trimesh``, a ``Mesh``, a ``(vertices, faces)`` pair, or a path trimesh can load.

    A multi-mesh file (a scene) is concatenated, face ids in file order. Raises ``MeshError`` with a one-line
    message on empty meshes, NaN/inf vertices, out-of-range indices and unreadable files.
    """
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, trimesh.Trimesh):
        return _from_arrays(mesh.vertices, mesh.faces, None)
    if isinstance(mesh, tuple) and len(mesh) == 2:
        return _from_arrays(mesh[0], mesh[1], None)
    path = Path(mesh)
    source = str(path)
    if not path.is_file():
        raise MeshError("mesh file not found", source)
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:  # trimesh raises many types; all mean the same to the user
        raise MeshError(f"cannot read mesh ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
                        source) from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not geoms:
            raise MeshError("file holds no triangle mesh", source)
        vertices, faces, offset = [], [], 0
        for g in geoms:
            vertices.append(np.asarray(g.vertices, dtype=np.float64))
            faces.append(np.asarray(g.faces) + offset)
            offset += len(g.vertices)
        return _from_arrays(np.concatenate(vertices), np.concatenate(faces), source)
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"file holds no triangle mesh (got {type(loaded).__name__})", source)
    return _from_arrays(loaded.vertices, loaded.faces, source)
