"""Exact camera-projection visibility: which faces a calibrated camera sees, per pixel face id, depth and
barycentrics, by Möller–Trumbore ray casting (numba), cross-checked against rasterization (pyrender)."""

from .hits import Hits, RayHits
from .mesh import Mesh, MeshError, load_mesh
from .scene import Scene

__all__ = ["Hits", "RayHits", "Mesh", "MeshError", "Scene", "load_mesh"]
