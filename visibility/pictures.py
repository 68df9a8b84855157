"""Pictures of a run, for looking rather than reading: ``coverage.ply`` and ``summary.png``.

``coverage.ply`` is the whole mesh with every face coloured by the number of views that see it
(``COVERAGE_UNSEEN_RGB`` for none, then a ramp from ``COVERAGE_LOW_RGB`` for one view to
``COVERAGE_HIGH_RGB`` at ``COVERAGE_FULL_VIEWS`` views or more), so unseen regions stand out in any mesh
viewer. Each face gets its own three vertices, coloured as the face: vertex colours are what every viewer
shows (MeshLab, CloudCompare, Blender, Open3D, trimesh), face colours are not. Each face also keeps its
input index (``face_id``) and its count (``views``) as face properties; vertices are doubles, so a
georeferenced mesh keeps its coordinates.

``summary.png`` has two panels: the share of each view's pixels that hit the mesh, and a histogram of how
many views see each face (the unseen faces in the colour they have in ``coverage.ply``).

Both are functions of their inputs alone (matplotlib's Agg canvas, no date in the PNG), so they repeat
bit for bit.
"""

from __future__ import annotations

import io

import numpy as np

#: Colours of ``coverage.ply`` (RGB): faces no view sees, one view, and ``COVERAGE_FULL_VIEWS`` or more.
COVERAGE_UNSEEN_RGB = (230, 20, 140)
COVERAGE_LOW_RGB = (70, 70, 80)
COVERAGE_HIGH_RGB = (60, 200, 90)
#: Views from which a face counts as fully covered in the colour ramp (enough for multi-view texturing).
COVERAGE_FULL_VIEWS = 5

#: Size of ``summary.png`` in inches at ``SUMMARY_DPI``.
SUMMARY_SIZE_IN = (11.0, 4.0)
SUMMARY_DPI = 100
#: At most this many view names are written under the bars of the coverage panel.
SUMMARY_MAX_LABELS = 40


def coverage_colors(views_seeing: np.ndarray) -> np.ndarray:
    """(F, 3) uint8 RGB colour per face of its number of views (see the module docstring)."""
    n = np.asarray(views_seeing, dtype=np.int64)
    lo = np.array(COVERAGE_LOW_RGB, np.float64)
    hi = np.array(COVERAGE_HIGH_RGB, np.float64)
    share = np.clip((n - 1) / max(COVERAGE_FULL_VIEWS - 1, 1), 0.0, 1.0)[:, None]
    rgb = np.rint(lo + share * (hi - lo)).astype(np.uint8)
    rgb[n <= 0] = COVERAGE_UNSEEN_RGB
    return rgb


def coverage_ply(mesh, views_seeing: np.ndarray) -> bytes:
    """Binary PLY of the whole mesh, three vertices a face coloured by ``views_seeing`` (F,) int."""
    F = mesh.n_faces
    rgb = coverage_colors(views_seeing)
    vertex = np.zeros(3 * F, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    corners = mesh.vertices[mesh.faces].reshape(-1, 3)
    vertex["x"], vertex["y"], vertex["z"] = corners[:, 0], corners[:, 1], corners[:, 2]
    per_vertex = np.repeat(rgb, 3, axis=0)
    vertex["red"], vertex["green"], vertex["blue"] = per_vertex[:, 0], per_vertex[:, 1], per_vertex[:, 2]
    face = np.zeros(F, dtype=[("n", "u1"), ("v", "<i4", (3,)), ("face_id", "<i4"), ("views", "<i4")])
    face["n"] = 3
    face["v"] = np.arange(3 * F, dtype=np.int32).reshape(-1, 3)
    face["face_id"] = np.arange(F, dtype=np.int32)
    face["views"] = np.asarray(views_seeing, dtype=np.int32)
    header = ("ply\nformat binary_little_endian 1.0\n"
              "comment faces coloured by the number of views that see them (visibility run)\n"
              f"element vertex {len(vertex)}\nproperty double x\nproperty double y\nproperty double z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\n"
              f"element face {F}\nproperty list uchar int vertex_indices\nproperty int face_id\n"
              "property int views\nend_header\n")
    return header.encode("ascii") + vertex.tobytes() + face.tobytes()


def summary_png(view_names, coverage, views_seeing: np.ndarray, n_views: int) -> bytes:
    """``summary.png``: coverage per view (``coverage`` (V,) float, share of pixels hit) and the histogram
    of ``views_seeing`` (F,) int over 0 .. ``n_views``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=SUMMARY_SIZE_IN, dpi=SUMMARY_DPI)
    FigureCanvasAgg(fig)
    ax_cov, ax_hist = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    cov = 100.0 * np.asarray(coverage, dtype=np.float64)
    x = np.arange(len(cov))
    ax_cov.bar(x, cov, color=np.array(COVERAGE_HIGH_RGB) / 255)
    ax_cov.set_ylim(0, 100)
    ax_cov.set_ylabel("pixels that hit the mesh (%)")
    ax_cov.set_title(f"coverage per view ({len(cov)} views)")
    if len(cov) <= SUMMARY_MAX_LABELS:
        ax_cov.set_xticks(x, list(view_names), rotation=90, fontsize=7)
    else:
        ax_cov.set_xlabel("view (column of visibility.npz)")
    counts = np.bincount(np.asarray(views_seeing, dtype=np.int64), minlength=n_views + 1)
    colors = [np.array(c) / 255 for c in coverage_colors(np.arange(len(counts)))]
    ax_hist.bar(np.arange(len(counts)), counts, color=colors)
    total = max(int(counts.sum()), 1)
    ax_hist.set_title(f"views per face\n{counts[0]} of {total} faces unseen ({100 * counts[0] / total:.1f}%)")
    ax_hist.set_xlabel("number of views that see the face")
    ax_hist.set_ylabel("faces")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()
