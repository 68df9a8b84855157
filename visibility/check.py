"""The agreement report of the ray caster against the rasterizer, per view, and its files.

``check(camera, mesh)`` casts with ``Scene.cast`` and draws with ``visibility.raster.rasterize`` and
compares them pixel by pixel. ``write_check(result, out_dir)`` writes ``<out_dir>/<view>/check.json`` and
``<out_dir>/<view>/diff.png``.

What is compared, stated once
-----------------------------
- **Pixels.** Only pixels both methods have a ray for: the engine's ray exists (``valid``, from
  ``camera.rays_cam()`` for a camera whose rays are unit directions, so pixels past 90 degrees included)
  and the rasterizer drew it (``Raster.rendered``). Others are counted as ``not_compared``.
- **Edge band.** A pixel is in the 1-pixel band when its 3x3 neighbourhood shows more than one face id
  (the background counts as one) in either method's image: a silhouette or a face edge passes within
  about a pixel of it. Coverage and face-id agreement are reported overall and outside the band.
- **Depth residual.** ``|depth_engine - depth_raster|`` on pixels both hit with the same face, where the
  rasterizer's depth is exact (``Raster.depth_exact``), beside ``Raster.depth_bound`` (one 24-bit step at
  zfar), both in float64 and of the kind the engine wrote (``Hits.depth_kind``, reported as
  ``depth.kind``; the rasterizer is asked for the same): ``"z"``, the engine's distance along the unit ray
  times the ray's z, or ``"ray_distance"``, that distance itself (cameras that see past 90 degrees); the
  rasterizer's depth before its float32 rounding. Each pixel is also held to its own precision tolerance
  ``depth_tolerance``: depth-buffer steps at its depth for quantisation and for the float32 arithmetic
  that computes window depth on the GPU (whose operands grow as (zfar + znear) / (zfar - znear)), in the
  depth range of the view that drew it and converted as its depth was (``Raster.depth_factor``), and the
  float32 rounding of the vertices, which moves the surface along the ray by up to
  ``GPU_VERTEX_ROUNDING * |p| / cos(incidence)``. The depth buffer itself is finer than float32 here
  (the range is the mesh's own), so the residual's median and p99 sit at a few ``depth_bound``: the
  GPU's float32 arithmetic, not the 24 bits, sets them.
- **Visible faces.** The sets of face ids seen by each method, and their intersection over union: over
  all faces; over the faces "larger than a pixel", those that fill at least one pixel's whole 3x3
  neighbourhood in either method (they are seen at a pixel outside the edge band, so no sub-pixel shift
  can hide them); and over the faces seen at ``LARGE_FACE_MIN_PIXELS`` or more pixels by either method
  (under the resampling of distorted cameras, a sample up to 0.71 px from the ray can miss a face of a
  pixel or two, so this one falls below 1 there). Faces seen by only one method are listed with their
  pixel counts.
- **Explained disagreements.** Every pixel where the methods disagree (coverage or face id) is explained
  or counted as ``unexplained``. For distorted and direction cameras the rasterizer answered at the
  canvas pixel centre nearest to the pixel's ray on the canvas of the view that drew it (up to 0.71
  canvas pixels away; ``Raster.samples``), so the engine is first asked about that exact point
  (``Scene.cast_rays`` through the sample):

  - ``resampling``: the engine's ray through the rasterizer's sample hits the rasterizer's face;
  - ``sub_pixel_edge``: at the sampled point (the pixel centre for pinhole cameras), the rasterizer's face
    is within ``edge_eps_px`` of it and it is within ``edge_eps_px`` of an edge of the engine's face or of
    the rasterizer's (measured on that view's canvas, where edges are straight, each face clipped at the
    view's znear as OpenGL clips it);
  - ``tie``: both faces contain the sampled point (within ``edge_eps_px``) at depths equal within the
    depth tolerance (coincident or crossing faces: either answer is right).

  So at the points the rasterizer actually sampled the two methods must agree up to the rasterizer's
  own sub-pixel precision.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .mesh import load_mesh
from .outputs import remove_stale_temporaries, write_bytes_atomic, write_text_atomic
from .raster import Raster, depth_step, rasterize
from .scene import Scene

#: Where the rasterizer puts an edge relative to the exact one, in steps of its sub-pixel grid: OpenGL
#: snaps vertices to 2^-GL_SUBPIXEL_BITS pixels (Mesa's llvmpipe: 8 bits, 1/256 px; at least 4 bits),
#: which moves an edge by up to 0.71 of a step, plus float32 positions. Two steps; the pinhole regression
#: scenes disagree at most 0.53 steps (0.0021 px) from an edge.
EDGE_EPS_SNAPS = 2.0
#: Depth-buffer steps of quantisation: rounding to 24 bits and the float32 read-back of the window depth.
DEPTH_QUANTA = 2.0
#: float32 roundings in the window depth the GPU computes (clip z, clip w, their quotient, the rasterizer's
#: plane interpolation), each up to half an ulp of operands as large as (zfar + znear) / (zfar - znear)
#: times the result, so counted in units of that ratio times a depth step. Four, one per operation: with
#: it the largest residual on the 110 regression scenes is 0.45 of its tolerance (without it, 1.03).
DEPTH_ARITHMETIC_ROUNDINGS = 4.0
#: Relative rounding of a float32 vertex coordinate (half an ulp, 2^-24), times sqrt(3) for the three
#: coordinates of the vertex and 2 for the transform to clip space: the GPU's error on the surface position,
#: which moves the surface along the ray by this times |p| / cos(incidence).
GPU_VERTEX_ROUNDING = 2.0 * np.sqrt(3.0) * 2.0 ** -24
#: Faces seen at this many pixels or more by at least one method count as "larger than a pixel".
LARGE_FACE_MIN_PIXELS = 2
#: Faces seen by only one method listed by name in the report (the largest first); all are counted.
MAX_LISTED_FACES = 50
#: Unexplained pixels listed by position in the report.
MAX_LISTED_PIXELS = 20

#: diff.png colours (RGB).
DIFF_COLOURS = {
    "empty in both": (0, 0, 0),
    "same face": (120, 120, 120),
    "same face, in edge band": (70, 70, 70),
    "engine only": (235, 50, 50),
    "rasterizer only": (40, 120, 255),
    "different face": (255, 200, 0),
    "unexplained disagreement": (255, 0, 255),
    "not compared (no ray in one method)": (0, 60, 60),
}


@dataclass
class CheckResult:
    """One view's report, with the two pictures it was made from and the difference picture."""

    report: dict
    hits: object
    raster: Raster
    diff: np.ndarray  # (H, W, 3) uint8 RGB


def _stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"pixels": 0, "median": None, "p99": None, "max": None}
    return {"pixels": int(x.size), "median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


def _ratio(a: int, b: int) -> float | None:
    return float(a / b) if b else None


def edge_band(*face_ids: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose 3x3 neighbourhood holds more than one id in any of the (H, W) images."""
    kernel = np.ones((3, 3), np.uint8)
    band = np.zeros(face_ids[0].shape, bool)
    for f in face_ids:
        f = f.astype(np.float64)  # exact for ids below 2^53; dilate/erode work on float64
        band |= cv2.dilate(f, kernel, borderType=cv2.BORDER_REPLICATE) != cv2.erode(
            f, kernel, borderType=cv2.BORDER_REPLICATE)
    return band


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distances from points q to segments a-b, all (N, 2)."""
    ab = b - a
    L = np.einsum("ij,ij->i", ab, ab)
    s = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.where(L > 0, L, 1.0), 0.0, 1.0)
    return np.hypot(*(q - a - s[:, None] * ab).T)


def _polygon_distances(q: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For points q (N, 2) and convex polygons poly (N, M, 2) (vertices in order, repeated ones allowed):
    distance to the polygon (0 inside) and to its boundary."""
    M = poly.shape[1]
    d_edge = np.minimum.reduce([_segment_distance(q, poly[:, k], poly[:, (k + 1) % M]) for k in range(M)])
    cross = [((poly[:, (k + 1) % M] - poly[:, k])[:, 0] * (q - poly[:, k])[:, 1]
              - (poly[:, (k + 1) % M] - poly[:, k])[:, 1] * (q - poly[:, k])[:, 0]) for k in range(M)]
    inside = (np.all([c >= 0 for c in cross], axis=0) | np.all([c <= 0 for c in cross], axis=0))
    return np.where(inside, 0.0, d_edge), d_edge


def _clip_front(tri: np.ndarray, z0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles tri (N, 3, 3) clipped to z >= z0 (scalar or (N,)): (N, 4, 3) convex polygons (the last
    vertex repeated when there are three) and (N,) whether anything is left. A triangle wholly in front
    comes back as its own three vertices, unchanged."""
    z0 = np.broadcast_to(np.asarray(z0, dtype=np.float64), (len(tri),))
    inside = tri[:, :, 2] >= z0[:, None]
    cand, keep = [], []
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        ia, ib = inside[:, k], inside[:, (k + 1) % 3]
        cand.append(a)
        keep.append(ia)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z0 - a[:, 2]) / (b[:, 2] - a[:, 2])
        cut = a + np.where(ia != ib, s, 0.0)[:, None] * (b - a)
        cut[:, 2] = np.where(ia != ib, z0, cut[:, 2])
        cand.append(cut)
        keep.append(ia != ib)
    cand, keep = np.stack(cand, axis=1), np.stack(keep, axis=1)  # (N, 6, 3), (N, 6)
    order = np.argsort(~keep, axis=1, kind="stable")
    count = keep.sum(axis=1)
    slot = np.minimum(np.arange(4)[None, :], np.maximum(count, 1)[:, None] - 1)
    picked = np.take_along_axis(order, slot, axis=1)
    return np.take_along_axis(cand, picked[:, :, None], axis=1), count >= 3


class _Geometry:
    """Camera-frame faces of the mesh for per-pixel tests (projected on the raster's canvases)."""

    def __init__(self, mesh, camera, raster: Raster):
        self.points = mesh.relative_to(camera.center) @ camera.R.T
        self.faces = mesh.faces
        self.views = raster.views

    def canvas_distances(self, f: np.ndarray, view: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For faces f (N,) and canvas positions q (N, 2) on the canvases of ``view`` (N,): distance from q
        to the face, drawn as the rasterizer draws it (clipped at its view's znear), and to its boundary,
        in canvas pixels; inf where nothing of the face is in front."""
        d_tri, d_edge = np.full(len(f), np.inf), np.full(len(f), np.inf)
        for v in np.unique(view):
            k = np.flatnonzero(view == v)
            rv = self.views[v]
            p = self.points[self.faces[f[k]]]
            if rv.name != "camera":
                p = p @ rv.R.T
            poly, any_left = _clip_front(p, rv.znear)
            z = poly[..., 2]
            zs = np.where(z > 0, z, 1.0)
            x, y = poly[..., 0] / zs, poly[..., 1] / zs
            K = rv.K
            dt, de = _polygon_distances(q[k], np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]],
                                                       -1))
            d_tri[k] = np.where(any_left, dt, np.inf)
            d_edge[k] = np.where(any_left, de, np.inf)
        return d_tri, d_edge

    def plane_depth(self, f: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the rays ``d`` (N, 3) (camera frame, any length) meet the planes of faces f, in units of
        ``d`` (z for d = (x, y, 1)), and |cos| of the incidence angle."""
        p = self.points[self.faces[f]]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        nd = np.einsum("ij,ij->i", n, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.einsum("ij,ij->i", n, p[:, 0]) / nd
            cos = np.abs(nd) / (np.linalg.norm(n, axis=1) * np.linalg.norm(d, axis=1))
        return z, cos

    def radius(self, f: np.ndarray) -> np.ndarray:
        """Largest vertex distance from the camera centre per face (the size of its float32 rounding)."""
        return np.linalg.norm(self.points[self.faces[f]], axis=2).max(axis=1)


def view_depth_tolerance(z_view, znear, zfar, cos, radius) -> np.ndarray:
    """Per-pixel precision tolerance of a depth along a view's axis, drawn over [znear, zfar] (scalars or
    arrays; see the module docstring): ``depth_step(z_view) * (DEPTH_QUANTA + DEPTH_ARITHMETIC_ROUNDINGS *
    (zfar + znear) / (zfar - znear))`` for the depth buffer and the float32 arithmetic that fills it, plus
    ``GPU_VERTEX_ROUNDING * radius / cos`` for the float32 vertices."""
    n, f = znear, zfar
    buffer = depth_step(z_view, n, f) * (DEPTH_QUANTA + DEPTH_ARITHMETIC_ROUNDINGS * (f + n) / (f - n))
    with np.errstate(divide="ignore"):
        slope = GPU_VERTEX_ROUNDING * radius / np.maximum(cos, 1e-300)
    return buffer + slope


def depth_tolerance(raster: Raster, z: np.ndarray, cos: np.ndarray, radius: np.ndarray,
                    pixels: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel precision tolerance of the depth residual (see the module docstring).

    ``depth_step(z) * (DEPTH_QUANTA + DEPTH_ARITHMETIC_ROUNDINGS * (zfar + znear) / (zfar - znear))`` for the
    depth buffer and the float32 arithmetic that fills it, plus ``GPU_VERTEX_ROUNDING * radius / cos`` for
    the float32 vertices, with ``radius`` the largest distance of the face's vertices from the camera and
    ``cos`` the cosine of the angle between the ray and the face's normal.

    Parameters
    ----------
    raster : Raster
    z : (N,) float64
        Depth of the raster's kind (``Raster.depth_kind``).
    cos, radius : (N,) float64
    pixels : (N,) int, optional
        The flat pixel indices of ``z``: each is held to the depth range of the view that drew it, through
        its depth factor (``Raster.depth_factor``). Needed when the raster has several views.
    """
    if pixels is None:
        if len(raster.views) > 1:
            raise ValueError("a raster drawn on several views needs the pixels of its depths")
        return view_depth_tolerance(z, raster.znear, raster.zfar, cos, radius)
    pixels = np.asarray(pixels, dtype=np.int64)
    if not len(pixels):
        return np.zeros(0)
    v = raster.pixel_views(pixels)
    if np.any(v < 0):
        raise ValueError("depth tolerance asked for pixels no view drew")
    znear = np.array([rv.znear for rv in raster.views])[v]
    zfar = np.array([rv.zfar for rv in raster.views])[v]
    fac = np.abs(raster.pixel_depth_factors(pixels))
    buffer = view_depth_tolerance(np.asarray(z) / fac, znear, zfar, cos, 0.0) * fac
    with np.errstate(divide="ignore"):
        slope = GPU_VERTEX_ROUNDING * radius / np.maximum(cos, 1e-300)
    return buffer + slope


def edge_eps_px(raster: Raster) -> float:
    """How far from an edge, in canvas pixels, the rasterizer may put a pixel on the other side."""
    return EDGE_EPS_SNAPS * 2.0 ** -raster.stats.get("subpixel_bits", 4)


def _face_counts(face_id: np.ndarray) -> dict:
    f, c = np.unique(face_id[face_id >= 0], return_counts=True)
    return dict(zip(f.tolist(), c.tolist()))


def _only(counts: dict, other: dict) -> dict:
    only = sorted(((n, f) for f, n in counts.items() if f not in other), reverse=True)
    return {"faces": len(only), "pixels": int(sum(n for n, _ in only)),
            "largest": [{"face": int(f), "pixels": int(n)} for n, f in only[:MAX_LISTED_FACES]]}


def _iou(a: set, b: set) -> float | None:
    return _ratio(len(a & b), len(a | b))


def _depth_residuals(hits, camera, raster: Raster, geo: _Geometry, xy, d_cam, fe, he, same, both):
    """|engine - rasterizer| depth on the pixels both hit with the same face where the rasterizer's depth is
    exact (with each one's tolerance), and on every pixel both hit."""
    H, W = camera.height, camera.width
    # both in float64 and of the kind the engine wrote: its distance along the unit ray, times the ray's z
    # for z-depth; the rasterizer's before its float32 rounding
    t_e = np.where(he, hits.t, 0.0)
    if hits.depth_kind == "ray_distance":
        depth_e = t_e
    elif camera.rays_on_plane:
        depth_e = t_e / np.sqrt(1.0 + (xy * xy).sum(axis=1)).reshape(H, W)
    else:
        depth_e = t_e * d_cam[:, 2].reshape(H, W)
    dsel = same & raster.depth_exact
    dflat = np.flatnonzero(dsel)
    ze = depth_e[dsel]
    resid = np.abs(ze - raster.depth_f64[dsel])
    _, cos = geo.plane_depth(fe[dsel], d_cam[dflat])
    tol = depth_tolerance(raster, ze, cos, geo.radius(fe[dsel]), pixels=dflat)
    return resid, tol, np.abs(depth_e[both] - raster.depth_f64[both])


@dataclass
class _Explained:
    """Each disagreeing pixel (``ys``, ``xs``; engine face ``e``, rasterizer face ``r``) and its reason."""

    ys: np.ndarray
    xs: np.ndarray
    e: np.ndarray
    r: np.ndarray
    resampled: np.ndarray
    edge: np.ndarray
    tie: np.ndarray
    unexplained: np.ndarray
    offset: np.ndarray
    tol_px: float


def _explain(scene: Scene, camera, raster: Raster, geo: _Geometry, d_cam, fe, fr, disagree, backface) -> _Explained:
    """Explain every disagreement: the rasterizer's resampling, a sub-pixel edge, or a tie in depth."""
    W = camera.width
    ys, xs = np.nonzero(disagree)
    flat = ys * W + xs
    e, r = fe[ys, xs], fr[ys, xs]
    view = raster.pixel_views(flat)
    resampled = np.zeros(len(flat), bool)
    offset = np.zeros(len(flat))
    ray_pos, q = raster.samples(flat)
    if raster.ray_uv is None:  # the canvas is the image, sampled at the pixel centres themselves
        d_q, e_q = d_cam[flat], e
    else:
        # The rasterizer sampled the canvas pixel centre nearest to the ray, on the pixel's view. Where the
        # engine's own ray through that sample hits the rasterizer's face, the disagreement is the
        # resampling offset. A pixel no view drew keeps the engine's answer at its own ray.
        sampled = view >= 0
        offset = np.where(sampled, np.hypot(*(ray_pos - q).T), 0.0)
        d_q = d_cam[flat].copy()
        for v in np.unique(view[sampled]):
            k = np.flatnonzero(view == v)
            d_q[k] = raster.views[v].rays(q[k])
        unit = d_q / np.linalg.norm(d_q, axis=1)[:, None]
        e_q = e.copy()
        if sampled.any():
            e_q[sampled] = scene.cast_rays(np.broadcast_to(camera.center, unit[sampled].shape),
                                           unit[sampled] @ camera.R, backface=backface).face_id
        resampled = sampled & (e_q == r)
    # The rest, at the point the rasterizer sampled: within edge_eps_px of an edge, or a tie in depth.
    tol_px = edge_eps_px(raster)
    inf = np.full(len(flat), np.inf)
    d_tri_e, d_edge_e, d_tri_r, d_edge_r = inf.copy(), inf.copy(), inf.copy(), inf.copy()
    for f, d_tri, d_edge in ((e_q, d_tri_e, d_edge_e), (r, d_tri_r, d_edge_r)):
        k = np.flatnonzero((f >= 0) & (view >= 0))
        if k.size:
            d_tri[k], d_edge[k] = geo.canvas_distances(f[k], view[k], q[k])
    near_r = d_tri_r <= tol_px
    on_edge = (d_edge_e <= tol_px) | (d_edge_r <= tol_px)
    explained_edge = (e_q >= 0) & (r < 0) & (d_edge_e <= tol_px)
    explained_edge |= (e_q < 0) & (r >= 0) & near_r
    explained_tie = np.zeros(len(flat), bool)
    bh = np.flatnonzero((e_q >= 0) & (r >= 0) & (e_q != r) & (view >= 0))
    explained_edge[bh] |= near_r[bh] & on_edge[bh]
    if bh.size:
        # depths along the sampled ray, in units of its view's axis (d_q has view z = 1)
        z_e, cos_e = geo.plane_depth(e_q[bh], d_q[bh])
        z_r, cos_r = geo.plane_depth(r[bh], d_q[bh])
        rad = np.maximum(geo.radius(e_q[bh]), geo.radius(r[bh]))
        rv = [raster.views[v] for v in view[bh]]
        ztol = view_depth_tolerance(np.abs(z_e), np.array([x.znear for x in rv]), np.array([x.zfar for x in rv]),
                                    np.minimum(cos_e, cos_r), rad)
        explained_tie[bh] = (np.abs(z_e - z_r) <= ztol) & near_r[bh] & (d_tri_e[bh] <= tol_px)
    explained_edge &= ~resampled
    explained_tie &= ~resampled & ~explained_edge
    unexplained = ~(resampled | explained_edge | explained_tie)
    return _Explained(ys, xs, e, r, resampled, explained_edge, explained_tie, unexplained, offset, tol_px)


def _diff_image(camera, raster: Raster, valid, compared, band, he, hr, same, id_diff, ex: _Explained) -> np.ndarray:
    """The RGB picture of where the two agree, differ, and why (``DIFF_COLOURS``)."""
    H, W = camera.height, camera.width
    diff = np.zeros((H, W, 3), np.uint8)
    C = DIFF_COLOURS
    diff[~compared & (valid.reshape(H, W) | raster.rendered)] = C["not compared (no ray in one method)"]
    diff[same & ~band] = C["same face"]
    diff[same & band] = C["same face, in edge band"]
    diff[he & ~hr] = C["engine only"]
    diff[hr & ~he] = C["rasterizer only"]
    diff[id_diff] = C["different face"]
    diff[ex.ys[ex.unexplained], ex.xs[ex.unexplained]] = C["unexplained disagreement"]
    return diff


def check_view(camera, mesh, backface: str = "count", scene: Scene | None = None,
               oversample: float = 1.0) -> CheckResult:
    """Compare ``Scene.cast`` with ``rasterize`` for one camera (see the module docstring).

    Parameters
    ----------
    camera : calib.Camera
    mesh : trimesh.Trimesh, Mesh, (vertices, faces) or path
    backface : {"count", "cull"}
    scene : Scene, optional
        A ready scene of the same mesh, to reuse between views.
    oversample : float
        Passed to ``rasterize`` (distorted and direction cameras: finer canvases).
    """
    mesh = load_mesh(mesh) if scene is None else scene.mesh
    scene = scene or Scene(mesh)
    H, W = camera.height, camera.width
    t0 = time.perf_counter()
    hits = scene.cast(camera, backface=backface)
    t1 = time.perf_counter()
    kind = hits.depth_kind
    if camera.rays_on_plane:
        xy, valid = camera.undistorted_normalized()
        d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)  # (x, y, 1): parameter = z
        rays = (xy, valid) if camera.has_distortion else None
    else:
        d_cam, valid = camera.rays_cam()  # unit directions
        rays = (d_cam, valid)
    raster = rasterize(camera, mesh, backface=backface, oversample=oversample, rays=rays, depth_kind=kind)
    t2 = time.perf_counter()

    compared = valid.reshape(H, W) & raster.rendered
    fe = np.where(compared, hits.face_id, -1)
    fr = np.where(compared, raster.face_id, -1)
    he, hr = fe >= 0, fr >= 0
    band = edge_band(fe, fr)
    outside = compared & ~band
    n_cmp, n_out = int(compared.sum()), int(outside.sum())

    cov_diff = compared & (he != hr)
    both = he & hr
    same = both & (fe == fr)
    id_diff = both & (fe != fr)
    disagree = cov_diff | id_diff

    geo = _Geometry(mesh, camera, raster)
    resid, tol, resid_all = _depth_residuals(hits, camera, raster, geo, xy if camera.rays_on_plane else None, d_cam,
                                             fe, he, same, both)

    ex = _explain(scene, camera, raster, geo, d_cam, fe, fr, disagree, backface)
    ys, xs, e, r, unexplained = ex.ys, ex.xs, ex.e, ex.r, ex.unexplained
    in_band = band[ys, xs]

    # -- visible faces
    ce, cr = _face_counts(fe), _face_counts(fr)
    se, sr = set(ce), set(cr)
    multi = {f for f in se | sr if max(ce.get(f, 0), cr.get(f, 0)) >= LARGE_FACE_MIN_PIXELS}
    large = set(np.unique(fe[outside & he]).tolist()) | set(np.unique(fr[outside & hr]).tolist())

    report = {
        "view": camera.name,
        "camera": {"width": W, "height": H, "model": camera.model, "K": camera.K.tolist(),
                   "dist": camera.dist.tolist(), "center": camera.center.tolist()},
        "mesh": {"source": mesh.source, "faces": mesh.n_faces, "degenerate_faces": mesh.n_degenerate},
        "backface": backface,
        "pixels": {"image": H * W, "compared": n_cmp, "not_compared": H * W - n_cmp,
                   "edge_band": int((band & compared).sum()), "outside_band": n_out},
        "coverage": {
            "engine_pixels": int(he.sum()), "raster_pixels": int(hr.sum()),
            "engine_only": int((he & ~hr).sum()), "raster_only": int((hr & ~he).sum()),
            "agreement": _ratio(n_cmp - int(cov_diff.sum()), n_cmp),
            "outside_band": {"pixels": n_out, "disagree": int((cov_diff & outside).sum()),
                             "agreement": _ratio(n_out - int((cov_diff & outside).sum()), n_out)},
        },
        "face_id": {
            "both_hit": int(both.sum()), "same": int(same.sum()), "agreement": _ratio(int(same.sum()), int(both.sum())),
            "outside_band": {"both_hit": int((both & outside).sum()), "same": int((same & outside).sum()),
                             "agreement": _ratio(int((same & outside).sum()), int((both & outside).sum()))},
        },
        "depth": {
            "kind": kind, "znear": raster.znear, "zfar": raster.zfar, "bound": raster.depth_bound,
            "same_face": {**_stats(resid), "within_bound": _ratio(int((resid <= raster.depth_bound).sum()),
                                                                  resid.size),
                          "within_tolerance": _ratio(int((resid <= tol).sum()), resid.size),
                          "max_over_tolerance": float((resid / tol).max()) if resid.size else None,
                          "not_exact": int((same & ~raster.depth_exact).sum())},
            "both_hit": _stats(resid_all),
        },
        "faces": {
            "engine": len(se), "raster": len(sr), "both": len(se & sr), "iou": _iou(se, sr),
            "larger_than_pixel": {"faces": len(large), "iou": _iou(se & large, sr & large)},
            f"seen_at_{LARGE_FACE_MIN_PIXELS}_or_more_pixels": {"faces": len(multi),
                                                                "iou": _iou(se & multi, sr & multi)},
            "engine_only": _only(ce, cr), "raster_only": _only(cr, ce),
        },
        "disagreements": {
            "pixels": int(len(ys)), "in_band": int(in_band.sum()), "outside_band": int((~in_band).sum()),
            "resampling": int(ex.resampled.sum()), "sub_pixel_edge": int(ex.edge.sum()),
            "tie": int(ex.tie.sum()),
            "unexplained": int(unexplained.sum()),
            "unexplained_outside_band": int((unexplained & ~in_band).sum()),
            "unexplained_pixels": [{"u": int(xs[k]), "v": int(ys[k]), "engine_face": int(e[k]),
                                    "raster_face": int(r[k])} for k in np.flatnonzero(unexplained)[:MAX_LISTED_PIXELS]],
            "edge_eps_px": ex.tol_px, "max_sample_offset_px": float(ex.offset.max()) if ex.offset.size else 0.0,
        },
        "raster": {k: (list(v) if isinstance(v, tuple) else v) for k, v in raster.stats.items()},
        "timing": {"engine_s": t1 - t0, "raster_s": t2 - t1, "compare_s": time.perf_counter() - t2},
    }

    report["diff_legend"] = {k: list(v) for k, v in DIFF_COLOURS.items()}
    diff = _diff_image(camera, raster, valid, compared, band, he, hr, same, id_diff, ex)
    return CheckResult(report, hits, raster, diff)


def check(camera, mesh, backface: str = "count") -> dict:
    """The agreement report of ``Scene.cast`` against ``rasterize`` for one camera (see the module docstring).

    Returns
    -------
    dict
        JSON-ready: ``pixels``, ``coverage``, ``face_id``, ``depth``, ``faces``, ``disagreements``, ...
    """
    return check_view(camera, mesh, backface).report


def write_check(result: CheckResult, out_dir, view: str) -> Path:
    """Write ``out_dir/<view>/check.json`` and ``out_dir/<view>/diff.png`` (each to a temporary name, then
    moved into place, as ``visibility run`` writes; the temporaries an interrupted check left are swept
    first); returns the view's folder."""
    folder = Path(out_dir) / view
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(folder)
    ok, png = cv2.imencode(".png", result.diff[..., ::-1])
    if not ok:
        raise RuntimeError("cannot encode diff.png")
    write_bytes_atomic(folder / "diff.png", png.tobytes())
    write_text_atomic(folder / "check.json", json.dumps(result.report, indent=2) + "\n")
    return folder
