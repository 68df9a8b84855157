"""The methods of ``visibility.kernels.methods`` against their numpy references, and in the tile path.

- Each kernel, in float32 and float64, gives the same bits as its numpy reference in
  ``visibility.kernels.reference`` (written in the kernels' order of operations) on random triangles and
  rays at log-uniform scales.
- In float64 every method agrees with the oracle (plain Möller–Trumbore, ``reference.mt_all_pairs``) away
  from edges; in float32 within float32's own resolution.
- In the tile path, every method runs in the same loops as the engine: forced through the method kernels,
  the engine's own configuration gives the default kernels' bits, and every configuration matches the
  float64 brute force on real meshes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from calib import Camera
from visibility import Scene
from visibility.accel import tiles
from visibility.kernels import cases, methods
from visibility.kernels import reference as ref
from visibility.kernels.methods import METHODS, PRECISIONS, method_pairs
from visibility.kernels.reference import closest_hits, mt_all_pairs
from visibility.mesh import load_mesh

CONFIGS = [(m, p) for m in METHODS for p in PRECISIONS]
OPENCV_SAMPLE_K = [[657.46697810243404, 0, 319.5], [0, 657.46697810243404, 239.5], [0, 0, 1]]
OPENCV_SAMPLE_DIST = [-0.41802327018241026, 0.50715243805833121, 0, 0, -0.57843596847939704]


def random_pairs(rng, n, lo_exp, hi_exp):
    """Rays from the origin towards random triangles at log-uniform scales 10**lo_exp .. 10**hi_exp, aimed
    near the triangles (about half hit), seen by cameras looking near each ray."""
    s = cases.log_uniform(rng, 10.0 ** lo_exp, 10.0 ** hi_exp, (n, 1))
    centre = rng.normal(size=(n, 3)) * s * cases.log_uniform(rng, 3.0, 300.0, (n, 1))
    a, b, c = (centre + rng.normal(size=(n, 3)) * s for _ in range(3))
    target = (a + b + c) / 3 + rng.normal(size=(n, 3)) * s * 0.4
    d = target / np.linalg.norm(target, axis=1, keepdims=True)
    inputs = cases.pair_inputs(a, b, c, d, cases.camera_frames(d, rng))
    return cases.select(inputs, cases.in_front(inputs))


def as_precision(inputs, precision):
    dt = methods.dtype_of(precision)
    return [np.ascontiguousarray(x, dtype=dt) for x in inputs]


# ------------------------------------------------------------------------- kernels vs numpy, bitwise
@seed(20260501)
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(-6, 6), st.integers(0, 4))
def test_kernels_give_the_bits_of_their_numpy_references(rng_seed, lo_exp, span):
    rng = np.random.default_rng(rng_seed)
    inputs = random_pairs(rng, 400, lo_exp, lo_exp + span)
    for method, code in METHODS.items():
        for precision in PRECISIONS:
            args = as_precision(inputs, precision)
            for cull in (False, True):
                t, u, v = method_pairs(code, *args, cull)
                with np.errstate(all="ignore"):  # float32 overflows at the largest scales, alike in both
                    tr, ur, vr = ref.method_pairs(method, *args, cull)
                np.testing.assert_array_equal(t, tr, err_msg=f"{method} {precision} cull={cull}")
                hit = np.isfinite(t)
                np.testing.assert_array_equal(u[hit], ur[hit], err_msg=f"{method} {precision}")
                np.testing.assert_array_equal(v[hit], vr[hit], err_msg=f"{method} {precision}")


def test_float32_variants_compute_in_float32():
    """The float32 kernels round like numpy float32, not like float64 rounded at the end."""
    rng = np.random.default_rng(4)
    inputs = random_pairs(rng, 2000, 0, 2)
    for method, code in METHODS.items():
        t32 = method_pairs(code, *as_precision(inputs, "float32"), False)[0]
        t64 = method_pairs(code, *as_precision(inputs, "float64"), False)[0]
        both = np.isfinite(t32) & np.isfinite(t64)
        rel = np.abs(t32[both] / t64[both] - 1)
        assert 1e-9 < np.median(rel) < 1e-6, method  # float32 rounding, neither float64 nor garbage


# ------------------------------------------------------------------ agreement with the M-T oracle
def _oracle(inputs):
    a, b, c, _, _, _, d, _, _ = inputs
    tri = np.stack([a, b, c], axis=1)
    t = np.empty(len(a))
    u = np.empty(len(a))
    v = np.empty(len(a))
    for s in range(0, len(a), 64):  # pairs, not every ray against every triangle
        tt, uu, vv = mt_all_pairs(np.zeros((len(a[s:s + 64]), 3)), d[s:s + 64], tri[s:s + 64])
        k = np.arange(len(tt))
        t[s:s + 64], u[s:s + 64], v[s:s + 64] = tt[k, k], uu[k, k], vv[k, k]
    return t, u, v


def _clear_of_edges(inputs, t, u, v, margin):
    """Pairs whose oracle hit lies more than ``margin`` inside the triangle, or whose oracle barycentrics put
    the ray more than ``margin`` outside; ``t`` finite or not alike."""
    a, b, c, _, _, _, d, _, _ = inputs
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        uu = np.einsum("ij,ij->i", -a, p) / det
        vv = np.einsum("ij,ij->i", d, np.cross(-a, e1)) / det
    w = np.minimum(np.minimum(uu, vv), 1 - uu - vv)
    n = np.cross(e1, e2)
    sin = np.abs(np.einsum("ij,ij->i", n, d)) / np.linalg.norm(n, axis=1)
    return (np.abs(w) > margin) & (sin > 1e-2)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("method", list(METHODS))
def test_methods_agree_with_the_oracle_away_from_edges(method, precision):
    rng = np.random.default_rng(17)
    inputs = random_pairs(rng, 20_000, -3, 5)
    t0, u0, v0 = _oracle(inputs)
    margin = 1e-6 if precision == "float64" else 1e-2
    ok = _clear_of_edges(inputs, t0, u0, v0, margin)
    if method == "moller_trumbore_eps":  # the paper's threshold drops small determinants by design
        a, b, c, *_ = inputs
        d = inputs[6]
        det = np.einsum("ij,ij->i", b - a, np.cross(d, c - a))
        ok &= np.abs(det) > 10 * methods.MT_PAPER_EPS
    t, u, v = method_pairs(METHODS[method], *as_precision(inputs, precision), False)
    assert ok.sum() > 10_000
    np.testing.assert_array_equal(np.isfinite(t[ok]), np.isfinite(t0[ok]))
    hit = ok & np.isfinite(t0)
    rtol = 1e-9 if precision == "float64" else 1e-3
    np.testing.assert_allclose(t[hit], t0[hit], rtol=rtol)
    np.testing.assert_allclose(u[hit], u0[hit], atol=rtol * 10)
    np.testing.assert_allclose(v[hit], v0[hit], atol=rtol * 10)


def test_every_method_culls_the_same_back_faces():
    rng = np.random.default_rng(23)
    inputs = random_pairs(rng, 5000, 0, 1)
    a, b, c, _, _, _, d, _, _ = inputs
    facing = np.einsum("ij,ij->i", np.cross(b - a, c - a), d) < 0  # outward normal towards the origin
    ok = _clear_of_edges(inputs, *_oracle(inputs), 1e-6)
    for method, code in METHODS.items():
        t_all = method_pairs(code, *as_precision(inputs, "float64"), False)[0]
        t_cull = method_pairs(code, *as_precision(inputs, "float64"), True)[0]
        hit = ok & np.isfinite(t_all)
        np.testing.assert_array_equal(np.isfinite(t_cull[hit]), facing[hit], err_msg=method)


def test_names_are_checked():
    with pytest.raises(ValueError, match="method"):
        methods.method_code("moller")
    with pytest.raises(ValueError, match="precision"):
        methods.dtype_of("float16")
    v, f = np.eye(3), np.array([[0, 1, 2]])
    cam = Camera([[50, 0, 15.5], [0, 50, 11.5], [0, 0, 1]], width=32, height=24).look_at((2, 2, 2), (0, 0, 0))
    with pytest.raises(ValueError):
        Scene((v, f)).cast(cam, method="raster")


# ------------------------------------------------------------------------------------- tile path
def unit_mesh(path):
    m = load_mesh(path)
    lo, hi = m.bounds
    return (m.vertices - (lo + hi) / 2) / (hi - lo).max(), m.faces


def _cameras():
    pin = Camera([[96, 0, 39.5], [0, 96, 29.5], [0, 0, 1]], width=80, height=60).look_at((0.5, -1.6, 0.4), (0, 0, 0))
    s = 0.15
    K = np.array(OPENCV_SAMPLE_K) * [[s, 1, s], [1, s, s], [1, 1, 1]]
    dist = Camera(K, OPENCV_SAMPLE_DIST, "opencv", 96, 72).look_at((0.3, -1.3, 0.3), (0, 0, 0))
    return {"pinhole": pin, "distorted": dist}


@pytest.mark.parametrize("kind", ["pinhole", "distorted"])
def test_method_kernels_run_the_engine_kernel_bit_for_bit(mesh_dir, kind):
    """Same binning, same rays: the engine's configuration sent through the method kernels gives the
    default kernels' bits, so a difference between methods is the kernels' alone."""
    v, f = unit_mesh(mesh_dir / "cow.obj")
    scene = Scene((v, f))
    cam = _cameras()[kind]
    default = scene.cast(cam)
    assert default.stats["method"] == methods.DEFAULT_METHOD and default.stats["precision"] == "float64"
    xy, valid = cam.undistorted_normalized() if cam.has_distortion else (None, None)
    args = (scene.mesh.relative_to(cam.center), f, scene.face_ok, cam.R, cam.K, cam.width, cam.height, xy, valid,
            False, methods.DEFAULT_METHOD, "float64")
    ours = tiles.cast_camera(*args)
    forced = tiles.cast_camera(*args, default_kernels=False)
    np.testing.assert_array_equal(ours[0], default.face_id.ravel())
    for name, a, b in zip(("face_id", "t", "depth", "bary"), forced[:4], ours[:4]):
        np.testing.assert_array_equal(a, b, err_msg=name)


@pytest.mark.parametrize("kind", ["pinhole", "distorted"])
def test_every_configuration_matches_the_brute_force(mesh_dir, kind):
    v, f = unit_mesh(mesh_dir / "suzanne.obj")
    scene = Scene((v, f))
    cam = _cameras()[kind]
    origins, dirs, valid = cam.pixel_rays()
    oracle = closest_hits(origins[valid], dirs[valid], v, f)
    for method, precision in CONFIGS:
        hits = scene.cast(cam, method=method, precision=precision)
        assert hits.stats["path"] == f"tiles/{kind}"
        ours = hits.face_id.ravel()[valid]
        t = hits.t.ravel()[valid]
        same = ours == oracle.face_id
        with np.errstate(invalid="ignore"):
            tie = (ours >= 0) & (oracle.face_id >= 0) & (np.abs(t - oracle.t) <= 1e-5 * oracle.t)
        assert (same | tie).mean() >= 0.999, (method, precision, (same | tie).mean())
        both = same & (ours >= 0)
        rtol = 1e-12 if precision == "float64" else 1e-5
        np.testing.assert_allclose(t[both], oracle.t[both], rtol=rtol, err_msg=f"{method} {precision}")
        assert np.all(hits.face_id.ravel()[~valid] == -1)
