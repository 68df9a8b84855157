"""Helpers the engine's tests share: meshes made unit-sized, pinhole cameras, and the comparisons every
path is held to (bit for bit against each other, and against the float64 brute force)."""

from __future__ import annotations

import numpy as np

from calib import Camera
from visibility.kernels import mt
from visibility.kernels.reference import closest_hits
from visibility.mesh import load_mesh

#: Two faces "tie" for a ray when they are hit within this relative distance of each other: they share
#: the hit point (an edge or a vertex), and which one is reported depends on the tie rule only.
TIE_REL = 1e-9


def unit_mesh(path, size=1.0):
    """A mesh file's vertices centred and scaled to a largest extent of ``size``, and its faces."""
    m = load_mesh(path)
    lo, hi = m.bounds
    return (m.vertices - (lo + hi) / 2) * (size / (hi - lo).max()), m.faces


def pinhole(width, height, f_factor=1.2, cx=None, cy=None):
    """A pinhole camera with f = f_factor * width and the principal point at the image centre (or cx, cy)."""
    f = f_factor * width
    cx = (width - 1) / 2 if cx is None else cx
    cy = (height - 1) / 2 if cy is None else cy
    return Camera([[f, 0, cx], [0, f, cy], [0, 0, 1]], width=width, height=height)


def plain_barycentrics(o, d, tri):
    """(t, u, v) of plain M-T for one ray (o, d (3,)) and one triangle (3, 3), no tests."""
    A, B, C = tri - o
    E1, E2 = B - A, C - A
    P = np.cross(d, E2)
    det = E1 @ P
    u = (-A) @ P / det
    Q = np.cross(-A, E1)
    return (E2 @ Q) / det, u, (d @ Q) / det


def assert_paths_agree(scene, camera, backface="count"):
    """The tile path (culled by outcodes or by face groups, without a BVH, and by the BVH's records), the
    per-camera BVH path and ``Scene.cast_rays`` give the same face ids and the same t, bit for bit, on every pixel
    (invalid pixels: misses). Returns the hits of the default cast."""
    from visibility import Scene

    from visibility.accel.frustum import FaceGroups

    o, d, valid = camera.pixel_rays()
    by_outcodes = Scene(scene.mesh, bvh="never")
    by_outcodes.face_groups = None
    without_bvh = by_outcodes.cast(camera, backface=backface)
    assert set(without_bvh.stats["culled_by"].split("/")) <= {"outcodes", "none"}
    # culled by face groups, whatever the mesh's size and face order (the rule that enables them aside)
    by_groups = Scene(scene.mesh, bvh="never")
    by_groups.face_groups = FaceGroups(scene.mesh.vertices, scene.mesh.faces, by_groups.face_ok)
    grouped = by_groups.cast(camera, backface=backface)
    assert set(grouped.stats["culled_by"].split("/")) <= {"groups", "none"}
    rays = scene.cast_rays(o[valid], d[valid], backface=backface)
    default = scene.cast(camera, backface=backface)
    for h in (without_bvh, grouped, default):
        np.testing.assert_array_equal(h.face_id.ravel()[valid], rays.face_id)
        np.testing.assert_array_equal(h.t.ravel()[valid], rays.t)
    for path in ("tiles", "bvh"):
        h = scene.cast(camera, backface=backface, path=path)
        assert h.stats["path"].startswith(path), h.stats["path"]
        f, t = h.face_id.ravel(), h.t.ravel()
        np.testing.assert_array_equal(f[valid], rays.face_id, err_msg=f"{path}: face ids differ from cast_rays")
        np.testing.assert_array_equal(t[valid], rays.t, err_msg=f"{path}: t differs from cast_rays")
        assert np.all(f[~valid] == -1)
        np.testing.assert_array_equal(h.face_id, default.face_id)
        np.testing.assert_array_equal(h.depth, default.depth)
        np.testing.assert_array_equal(h.bary, default.bary)
    return default


def assert_matches_reference(scene, camera, backface="count", sample=None, rng=None, min_agreement=1.0):
    """The engine against the float64 brute force on every pixel (or ``sample`` random ones): the same
    face id wherever the reference's nearest hit is not shared with another face (a tie at an edge or a
    vertex, within TIE_REL); where they differ otherwise, the nearer answer's face was decided within the
    watertight band of its boundary (plain M-T and the watertight test may decide an edge ray apart).
    Returns the hits."""
    hits = scene.cast(camera, backface=backface)
    origins, dirs, valid = camera.pixel_rays()
    idx = np.flatnonzero(valid)
    if sample is not None and sample < len(idx):
        idx = (rng or np.random.default_rng(0)).choice(idx, sample, replace=False)
    v, f = scene.mesh.vertices, scene.mesh.faces
    ref = closest_hits(origins[idx], dirs[idx], v, f, cull_back=(backface == "cull"))
    ours = hits.face_id.ravel()[idx]
    t_ours = hits.t.ravel()[idx]
    same = ours == ref.face_id
    both = same & (ours >= 0)
    # t's rounding is relative to the face's distance from the origin, not to t (a face passing a hair from
    # the centre is hit at a tiny t with the rounding of its vertices)
    reach = np.linalg.norm(v[f[ours[both]]] - origins[idx][both][:, None, :], axis=2).max(axis=1)
    assert np.all(np.abs(t_ours[both] - ref.t[both]) <= 1e-12 * (ref.t[both] + reach))
    explained = same.copy()
    for k in np.nonzero(~same)[0]:
        fo, fr = ours[k], ref.face_id[k]
        if fo >= 0 and fr >= 0 and abs(t_ours[k] - ref.t[k]) <= TIE_REL * ref.t[k]:
            explained[k] = True
            continue
        # the nearer of the two answers was decided at its face's edge, where the watertight test and
        # plain M-T may differ by design
        face = fo if (fr < 0 or (fo >= 0 and t_ours[k] < ref.t[k])) else fr
        _, u, w = plain_barycentrics(origins[idx][k], dirs[idx][k], v[f[face]])
        explained[k] = min(u, w, 1 - u - w) <= 10 * mt.EDGE_BAND
    assert explained.mean() >= min_agreement, f"{np.sum(~explained)} of {len(idx)} pixels unexplained"
    assert np.all(hits.face_id.ravel()[~valid] == -1)
    return hits
