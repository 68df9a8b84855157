"""Across views: what the views of a batch see of each face, and the files that say it.

From each view's visible faces and pixel counts (``batch.view_face_counts``), ``across_views`` makes the
face x view matrix of pixel counts, each face's best view and the number of views that see it;
``write_across_views`` writes them (``ACROSS_VIEW_FILES``) beside the views' folders.

Viewing angle of face f in view j: the angle between f's normal (right-hand rule on its vertex order) and
the direction from f's centroid to camera j's centre, in degrees; above 90 when the view sees the back.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import outputs
from .mesh import Mesh

ACROSS_VIEW_FILES = ("visibility.npz", "views.json", "best_view.npz", "visible_mesh.ply", "unseen_faces.txt",
                     "coverage.ply", "summary.png")


def viewing_angles_deg(vertices: np.ndarray, faces: np.ndarray, face_idx: np.ndarray,
                       centers: np.ndarray) -> np.ndarray:
    """(N,) float64 viewing angle in degrees of faces ``face_idx`` from camera centres ``centers`` (N, 3).

    The angle between the face normal and the direction from the face centroid to the camera centre.
    """
    tri = vertices[faces[face_idx]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    to_cam = centers - tri.mean(axis=1)
    denom = np.linalg.norm(normal, axis=1) * np.linalg.norm(to_cam, axis=1)
    cos = np.einsum("ij,ij->i", normal, to_cam) / np.where(denom > 0, denom, 1.0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def across_views(mesh: Mesh, views: list, columns: list, min_pixels: int = 1,
                 max_angle_deg: float = 180.0) -> dict:
    """The face x view matrix, per-face best views and the number of views that see each face.

    Parameters
    ----------
    columns : list of (faces (k,) int, counts (k,) int)
        Per view, in ``views`` order: the faces it sees (ascending) and their pixel counts; a count of 0
        is a face seen between pixel centres only (``visibility.between``).
    min_pixels, max_angle_deg
        A view counts as seeing a face only with at least ``min_pixels`` pixels of it (a face seen between
        pixel centres passes while ``min_pixels`` is at most 1) and a viewing angle of at most
        ``max_angle_deg``; these thresholds apply to the best view, the view counts, ``visible_mesh.ply`` and
        ``unseen_faces.txt``, not to the matrix, which holds every pixel count.

    Returns
    -------
    dict
        ``matrix`` (F, V) CSR int32, ``best_view`` (F,) int32 (-1 when none), ``best_pixels`` (F,) int32,
        ``best_angle_deg`` (F,) float32 (NaN when none), ``seen`` (F,) bool, ``views_seeing`` (F,) int32.
    """
    import scipy.sparse as sp

    F, V = mesh.n_faces, len(views)
    row = np.concatenate([np.zeros(0, np.int64)] + [np.asarray(c[0], np.int64) for c in columns])
    col = np.repeat(np.arange(V, dtype=np.int64), [len(c[0]) for c in columns]) if columns \
        else np.zeros(0, np.int64)
    count = np.concatenate([np.zeros(0, np.int32)] + [np.asarray(c[1], np.int32) for c in columns])
    px = count > 0
    matrix = sp.csr_matrix((count[px], (row[px], col[px])), shape=(F, V), dtype=np.int32)
    matrix.sort_indices()
    centers = np.array([v.camera.center for v in views]).reshape(-1, 3)
    angle = viewing_angles_deg(mesh.vertices, mesh.faces, row, centers[col]) if len(row) else np.zeros(0)
    ok = ((count >= min_pixels) | ((count == 0) & (min_pixels <= 1))) & (angle <= max_angle_deg)
    r, c, n, a = row[ok], col[ok], count[ok], angle[ok]
    views_seeing = np.bincount(r, minlength=F).astype(np.int32)
    order = np.lexsort((c, a, -n.astype(np.int64), r))  # by face, most pixels, smallest angle, first view
    r, c, n, a = r[order], c[order], n[order], a[order]
    first = np.ones(len(r), bool)
    first[1:] = r[1:] != r[:-1]
    best_view = np.full(F, -1, np.int32)
    best_pixels = np.zeros(F, np.int32)
    best_angle = np.full(F, np.nan, np.float32)
    best_view[r[first]] = c[first]
    best_pixels[r[first]] = n[first]
    best_angle[r[first]] = a[first]
    return {"matrix": matrix, "best_view": best_view, "best_pixels": best_pixels, "best_angle_deg": best_angle,
            "seen": best_view >= 0, "views_seeing": views_seeing}


def visible_mesh_ply(mesh: Mesh, seen: np.ndarray) -> bytes:
    """Binary PLY of the faces in ``seen``, unreferenced vertices dropped, with a per-face ``face_id``
    property holding each face's index in the input mesh. Vertices are written as doubles, so a
    georeferenced mesh keeps its coordinates exactly (trimesh's exporter writes float32)."""
    idx = np.flatnonzero(seen)
    faces = mesh.faces[idx]
    used, inverse = np.unique(faces, return_inverse=True)
    vertex = np.ascontiguousarray(mesh.vertices[used], dtype="<f8")
    face = np.zeros(len(idx), dtype=[("n", "u1"), ("v", "<i4", (3,)), ("face_id", "<i4")])
    face["n"] = 3
    face["v"] = inverse.reshape(-1, 3)
    face["face_id"] = idx
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(vertex)}\nproperty double x\nproperty double y\nproperty double z\n"
              f"element face {len(face)}\nproperty list uchar int vertex_indices\nproperty int face_id\n"
              "end_header\n")
    return header.encode("ascii") + vertex.tobytes() + face.tobytes()


def write_across_views(out_dir: Path, mesh: Mesh, views: list, result: dict, coverage) -> None:
    """The across-view files; ``coverage`` (V,) float is the share of each view's pixels that hit."""
    outputs.write_bytes_atomic(out_dir / "visibility.npz", outputs.sparse_npz_bytes(result["matrix"]))
    outputs.write_text_atomic(out_dir / "views.json", json.dumps([v.name for v in views], indent=1) + "\n")
    outputs.write_bytes_atomic(out_dir / "best_view.npz", outputs.npz_bytes({
        "view": result["best_view"], "pixels": result["best_pixels"], "angle_deg": result["best_angle_deg"]}))
    outputs.write_bytes_atomic(out_dir / "visible_mesh.ply", visible_mesh_ply(mesh, result["seen"]))
    outputs.write_bytes_atomic(out_dir / "unseen_faces.txt", outputs.int_rows_ascii([np.flatnonzero(~result["seen"])]))
    from . import pictures

    outputs.write_bytes_atomic(out_dir / "coverage.ply", pictures.coverage_ply(mesh, result["views_seeing"]))
    outputs.write_bytes_atomic(out_dir / "summary.png", pictures.summary_png(
        [v.name for v in views], coverage, result["views_seeing"], len(views)))
