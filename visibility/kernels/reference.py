"""Float64 brute force, written for clarity: every ray against every triangle. The tests' oracle.

Plain Möller–Trumbore by Cramer's rule on origin-relative vertices, inclusive tests, closest ``t > 0``,
equal ``t`` broken by the smaller face id. No acceleration, no watertight fallback: on rays that pass
exactly through shared edges it may differ from the engine, which is the point of comparing them.
"""

from __future__ import annotations

import numpy as np

from ..hits import RayHits


def mt_all_pairs(origins, directions, tri, cull_back=False):
    """Möller–Trumbore for every (ray, triangle) pair.

    Parameters
    ----------
    origins, directions : (N, 3) float64
    tri : (F, 3, 3) float64
        Triangle vertices A, B, C in world coordinates.

    Returns
    -------
    t, u, v : (N, F) float64
        ``t = inf`` where the pair does not hit.
    """
    A = tri[None, :, 0, :] - origins[:, None, :]  # relative to each ray origin, float64
    B = tri[None, :, 1, :] - origins[:, None, :]
    C = tri[None, :, 2, :] - origins[:, None, :]
    D = np.broadcast_to(directions[:, None, :], A.shape)
    E1, E2, S = B - A, C - A, -A
    P = np.cross(D, E2)
    det = np.einsum("nfk,nfk->nf", E1, P)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("nfk,nfk->nf", S, P) / det
        Q = np.cross(S, E1)
        v = np.einsum("nfk,nfk->nf", D, Q) / det
        t = np.einsum("nfk,nfk->nf", E2, Q) / det
    ok = (det != 0) & (t > 0) & (u >= 0) & (v >= 0) & (u + v <= 1)
    if cull_back:
        ok &= det > 0
    return np.where(ok, t, np.inf), np.where(ok, u, 0.0), np.where(ok, v, 0.0)


def closest_hits(origins, directions, vertices, faces, cull_back=False, chunk=256) -> RayHits:
    """Closest hit of each ray against all faces (brute force, float64).

    Parameters
    ----------
    origins, directions : (N, 3) float
        Rays; directions are normalised here so ``t`` is a distance.
    vertices : (V, 3) float
    faces : (F, 3) int
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    directions = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    n = len(origins)
    face_id = np.full(n, -1, np.int32)
    t_best = np.full(n, np.inf)
    u_best = np.zeros(n)
    v_best = np.zeros(n)
    for s in range(0, n, chunk):
        t, u, v = mt_all_pairs(origins[s:s + chunk], directions[s:s + chunk], tri, cull_back)
        j = np.argmin(t, axis=1)  # argmin returns the first minimum: the smaller face id on ties
        rows = np.arange(len(j))
        tj = t[rows, j]
        hit = np.isfinite(tj)
        face_id[s:s + chunk] = np.where(hit, j, -1)
        t_best[s:s + chunk] = tj
        u_best[s:s + chunk] = np.where(hit, u[rows, j], 0.0)
        v_best[s:s + chunk] = np.where(hit, v[rows, j], 0.0)
    return RayHits(face_id, t_best, u_best, v_best)
