"""Every registered distortion model, held to OpenCV.

One suite runs over ``calib.models.REGISTRY``: a model cannot be registered without example coefficients,
random-coefficient bounds and a sampling radius here (``test_every_registered_model_has_test_data``), and
then gets the same checks as every other model: coefficient counts, ``distort`` against OpenCV's own
projection at several depths, the analytic Jacobian against central differences, pixel -> ray -> pixel over
every pixel of an image (reprojected by OpenCV), ray -> pixel -> ray at several depths, and property tests
over seeded log-uniform coefficients. Then: fold-over inside the image, the shared inverse's fallbacks, and
round trips on the real calibrations in ../shared/data/calib (numbers copied from the files; see that
folder's README.md for where each file comes from).
"""

from __future__ import annotations

import dataclasses
import re

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from calib import Camera, CalibrationError
from calib.models import REGISTRY, get_model, inverse

# ----------------------------------------------------------------------------------------- tolerances
#: ``distort`` against ``cv2.projectPoints``: the same float64 formula evaluated in a slightly different
#: order, measured at ~3e-13 px; 1e-9 px leaves three orders of margin and still catches any wrong term.
OPENCV_AGREEMENT_PX = 1e-9
#: Pixel -> ray -> pixel through OpenCV's forward model: the project's round-trip bound.
ROUNDTRIP_PX = 1e-6
#: Ray -> pixel -> ray: sine of the angle between the returned ray and the direction to the point. The
#: inverse stops at 1e-9 px, ~1e-11 rad at these focal lengths; 1e-9 allows for ill-conditioned corners.
RAY_ANGLE = 1e-9
#: Central-difference step: truncation ~h^2 |f'''| ~ 1e-12, rounding ~eps / h ~ 2e-10.
FD_STEP = 1e-6
#: Allowed |analytic - central difference| Jacobian entry, relative to max(1, |J|); 500x the error above.
FD_TOLERANCE = 1e-7
#: Depths along each ray (camera z), from very near to very far: projection must not depend on them.
DEPTHS = (1e-3, 1.0, 1e3, 1e6)
#: Pixels within this distance (distorted radius) of the fold circle may go either way; the fold test
#: requires everything further inside to be valid. Measured: every pixel inside the fold is valid.
FOLD_MARGIN_PX = 0.01
#: Bisection steps of the independent radial reference inverse: halves a unit interval to below 1e-15.
REFERENCE_BISECTION_STEPS = 52
#: Pixels checked against that reference: this many nearest the fold, and as many more at random.
REFERENCE_SAMPLE = 5000

# ------------------------------------------------------------------------------- synthetic cameras
#: 320x240 with an off-centre principal point and fx != fy; corners ~34 degrees off axis.
K_NARROW = np.array([[300.0, 0.0, 161.3], [0.0, 295.0, 118.9], [0.0, 0.0, 1.0]])
#: The same image with a wide-angle lens for the fisheye model; corners ~64 degrees off axis.
K_WIDE = np.array([[180.0, 0.0, 161.3], [0.0, 179.0, 118.9], [0.0, 0.0, 1.0]])
SIZE = (320, 240)
#: Skew for the skewed variant of every example (pixels; OpenCV ignores K[0, 1], the models must not).
SKEW = 1.7

#: Per model: (label, coefficients, camera matrix) examples, covering every accepted coefficient count.
EXAMPLES = {
    "pinhole": [("none", [], K_NARROW)],
    "opencv": [
        ("k1k2p1p2", [-0.15, 0.04, 0.002, -0.003], K_NARROW),
        ("plus_k3", [-0.15, 0.04, 0.002, -0.003, 0.01], K_NARROW),
        ("pincushion", [0.12, -0.03, -0.001, 0.002, 0.004], K_NARROW),
        ("rational", [-0.15, 0.04, 0.002, -0.003, 0.01, 0.05, -0.02, 0.005], K_NARROW),
        ("thin_prism", [-0.15, 0.04, 0.002, -0.003, 0.01, 0.05, -0.02, 0.005, 0.004, -0.002, 0.003, 0.001],
         K_NARROW),
        ("tilted", [-0.15, 0.04, 0.002, -0.003, 0.01, 0.05, -0.02, 0.005, 0.004, -0.002, 0.003, 0.001,
                    0.03, -0.04], K_NARROW),
    ],
    "fisheye": [
        # Kalibr cam0 of kalibr_imucam_chain_equidistant.yaml, on a wider lens than its own.
        ("kalibr_cam0", [-0.029225109913193572, 0.02082403492287568, -0.03194158971070967, 0.0165934134408496],
         K_WIDE),
        ("mixed", [0.03, -0.01, 0.002, -0.0005], K_WIDE),
    ],
}

#: Per model: magnitude bounds of random coefficients (OpenCV's order, longest form), small enough that the
#: map is invertible over the synthetic image even at the bounds themselves. Checked once over every sign
#: combination (up to 8 coefficients; for 12 and 14, every sign of the non-radial terms with the most
#: barrel- and pincushion-like radial signs). With k1 up to 0.15 instead, some sign combinations of the
#: 12- and 14-coefficient maps fold inside the image corners: no preimage exists there (least-squares
#: search from 400 starts), and the inverse rightly reports those pixels invalid.
COEFFICIENT_BOUNDS = {
    "pinhole": (),
    "opencv": (0.12, 0.05, 0.01, 0.01, 0.02, 0.05, 0.02, 0.01, 0.005, 0.005, 0.005, 0.005, 0.02, 0.02),
    "fisheye": (0.04, 0.015, 0.004, 0.0015),
}
#: Random coefficients are bound * 10^-e with e uniform in [0, LOG_DECADES]: six orders of magnitude.
LOG_DECADES = 6.0

#: Per model: undistorted radius on z = 1 out to which points are sampled (then kept if inside the image).
SAMPLE_RADIUS = {"pinhole": 0.8, "opencv": 0.8, "fisheye": float(np.tan(1.2))}


def _with_skew(K: np.ndarray, skew: float) -> np.ndarray:
    K = np.array(K, dtype=np.float64)
    K[0, 1] = skew
    return K


def _cases(against_opencv: bool):
    """pytest params (name, params, K) for every example, without and with skew. ``against_opencv``: the
    test compares with ``model.project_opencv``, which the pinhole model gets wrong for skewed K."""
    cases = []
    for name in REGISTRY:
        for label, params, K in EXAMPLES.get(name, []):
            for skew in (0.0, SKEW):
                marks = []
                cases.append(pytest.param(name, np.array(params, dtype=np.float64), _with_skew(K, skew),
                                          id=f"{name}-{label}-{'skew' if skew else 'noskew'}", marks=marks))
    return cases


CASES = _cases(against_opencv=False)
CASES_VS_OPENCV = _cases(against_opencv=True)
#: The same cases without the skew variants (for checks where K does not enter).
CASES_NO_SKEW = [c for c in CASES if c.id.endswith("noskew")]


def _camera(name, params, K, R=None, t=None) -> Camera:
    return Camera(K, params, name, SIZE[0], SIZE[1], R=R, t=t)


def _pixels_in_image(cam: Camera, pixels: np.ndarray) -> np.ndarray:
    return ((pixels[:, 0] >= -0.5) & (pixels[:, 0] <= cam.width - 0.5)
            & (pixels[:, 1] >= -0.5) & (pixels[:, 1] <= cam.height - 0.5))


def _sample_undistorted(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) points on z = 1, uniform in the disc of SAMPLE_RADIUS, plus the centre and tiny radii."""
    r = SAMPLE_RADIUS[name] * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(0, 2 * np.pi, size=n)
    xy = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    return np.concatenate([xy, [[0.0, 0.0], [1e-12, 0.0], [0.0, -1e-9], [3e-7, 4e-7]]])


def _boundary_pixels(cam: Camera) -> np.ndarray:
    """Every pixel centre on the image border (where distortion is strongest)."""
    w, h = cam.width, cam.height
    u = np.arange(w, dtype=np.float64)
    v = np.arange(h, dtype=np.float64)
    return np.concatenate([np.stack([u, np.zeros(w)], 1), np.stack([u, np.full(w, h - 1.0)], 1),
                           np.stack([np.zeros(h), v], 1), np.stack([np.full(h, w - 1.0), v], 1)])


def _reproject_opencv(cam: Camera, dirs_cam: np.ndarray) -> np.ndarray:
    """Pixels of camera-frame directions through OpenCV's own forward model for the camera's family."""
    return get_model(cam.model).project_opencv(dirs_cam, cam.K, cam.dist)


def _pose():
    R, _ = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))
    return R, np.array([0.5, -1.0, 2.0])


# ======================================================================== registry-wide checks
def test_every_registered_model_has_test_data():
    """A new model must bring examples for each coefficient count, random bounds and a sampling radius."""
    for name, model in REGISTRY.items():
        assert name in EXAMPLES and name in COEFFICIENT_BOUNDS and name in SAMPLE_RADIUS, name
        assert {len(p) for _, p, _ in EXAMPLES[name]} == set(model.param_counts), name
        assert len(COEFFICIENT_BOUNDS[name]) == max(model.param_counts), name


@pytest.mark.parametrize("name", list(REGISTRY))
def test_coefficient_counts(name):
    model = get_model(name)
    assert len(model.param_names) == max(model.param_counts) == len(set(model.param_names))
    assert model.name == name
    for count in range(17):
        dist = np.full(count, 1e-3)
        if count in model.param_counts:
            cam = Camera(K_NARROW, dist, name, *SIZE)
            assert cam.dist.shape == (count,)
        else:
            with pytest.raises(CalibrationError, match="coefficients"):
                Camera(K_NARROW, dist, name, *SIZE)
    if max(model.param_counts):
        with pytest.raises(CalibrationError, match="NaN or inf"):
            Camera(K_NARROW, [np.nan] * max(model.param_counts), name, *SIZE)


@pytest.mark.parametrize("name, params, K", CASES_VS_OPENCV)
def test_distort_matches_opencv_projection(name, params, K):
    cam = _camera(name, params, K)
    model = get_model(name)
    xy = _sample_undistorted(name, 2000, np.random.default_rng(1))
    for depth in DEPTHS:
        points_cam = np.concatenate([xy * depth, np.full((len(xy), 1), depth)], axis=1)
        ours, in_front = cam.project_cam(points_cam)
        assert in_front.all()
        ref = model.project_opencv(points_cam, cam.K, cam.dist)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=OPENCV_AGREEMENT_PX, err_msg=f"depth {depth}")


@pytest.mark.parametrize("name, params, K", CASES_NO_SKEW)
def test_jacobian_matches_central_differences(name, params, K):
    model = get_model(name)
    xy = _sample_undistorted(name, 500, np.random.default_rng(2))
    _, jac = model.distort(xy, params)
    fd = np.empty_like(jac)
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = FD_STEP
        fd[:, :, axis] = (model.distort(xy + step, params)[0] - model.distort(xy - step, params)[0]) / (2 * FD_STEP)
    scale = np.maximum(1.0, np.abs(jac))
    assert np.all(np.abs(jac - fd) <= FD_TOLERANCE * scale), np.abs(jac - fd).max()


@pytest.mark.parametrize("name, params, K", CASES_VS_OPENCV)
def test_pixel_ray_pixel_every_pixel(name, params, K):
    """Every pixel centre -> world ray (posed camera) -> back into the camera -> OpenCV's projection."""
    R, t = _pose()
    cam = _camera(name, params, K, R, t)
    pixels = cam.pixel_grid()
    origins, dirs, valid = cam.pixel_rays()
    assert valid.all()
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(origins, np.broadcast_to(cam.center, origins.shape), rtol=0, atol=0)
    points_cam = (origins + 10.0 * dirs) @ R.T + t
    back = _reproject_opencv(cam, points_cam)
    assert np.abs(back - pixels).max() <= ROUNDTRIP_PX
    dirs_cam, valid_cam = cam.rays_cam(pixels)
    assert valid_cam.all()
    np.testing.assert_allclose(dirs_cam, dirs @ R.T, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name, params, K", CASES)
def test_ray_pixel_ray_several_depths(name, params, K):
    R, t = _pose()
    cam = _camera(name, params, K, R, t)
    xy = _sample_undistorted(name, 3000, np.random.default_rng(3))
    for depth in DEPTHS:
        points_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) * depth
        points_world = (points_cam - t) @ R
        pixels, in_front = cam.project(points_world)
        keep = in_front & _pixels_in_image(cam, pixels)
        assert keep.sum() >= 100
        origins, dirs, valid = cam.pixel_rays(pixels[keep])
        assert valid.all()
        expected = points_world[keep] - origins
        expected /= np.linalg.norm(expected, axis=1, keepdims=True)
        assert np.all(np.einsum("ij,ij->i", dirs, expected) > 0)
        assert np.linalg.norm(np.cross(dirs, expected), axis=1).max() <= RAY_ANGLE, f"depth {depth}"


# ---------------------------------------------------------------------------- property tests
def _random_coefficients(name: str, count: int):
    bounds = np.array(COEFFICIENT_BOUNDS[name][:count])
    return st.tuples(
        st.lists(st.floats(0.0, LOG_DECADES), min_size=count, max_size=count),
        st.lists(st.sampled_from((-1.0, 1.0)), min_size=count, max_size=count),
    ).map(lambda es: bounds * 10.0 ** -np.array(es[0], dtype=np.float64) * np.array(es[1]))


@pytest.mark.parametrize("name, count", [(n, c) for n, m in REGISTRY.items() for c in m.param_counts])
def test_random_coefficients_round_trip(name, count):
    K = EXAMPLES[name][0][2]
    model = get_model(name)
    rng = np.random.default_rng(4)
    xy = _sample_undistorted(name, 300, rng)

    @seed(20260101 + count)
    @settings(max_examples=15, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(params=_random_coefficients(name, count))
    def check(params):
        cam = Camera(K, params, name, *SIZE)
        # forward model against OpenCV, and the Jacobian
        points_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) * 7.0
        ours, _ = cam.project_cam(points_cam)
        np.testing.assert_allclose(ours, model.project_opencv(points_cam, K, params), rtol=0,
                                   atol=OPENCV_AGREEMENT_PX)
        _, jac = model.distort(xy, params)
        fd = np.stack([(model.distort(xy + d, params)[0] - model.distort(xy - d, params)[0]) / (2 * FD_STEP)
                       for d in ([FD_STEP, 0.0], [0.0, FD_STEP])], axis=2)
        assert np.all(np.abs(jac - fd) <= FD_TOLERANCE * np.maximum(1.0, np.abs(jac)))
        # pixel -> ray -> pixel on a coarse grid and the whole border
        u, v = np.meshgrid(np.arange(0.0, SIZE[0], 8.0), np.arange(0.0, SIZE[1], 8.0))
        pixels = np.concatenate([np.stack([u.ravel(), v.ravel()], 1), _boundary_pixels(cam)])
        dirs, valid = cam.rays_cam(pixels)
        assert valid.all()
        assert np.abs(_reproject_opencv(cam, dirs) - pixels).max() <= ROUNDTRIP_PX
        # ray -> pixel -> ray
        px, _ = cam.project_cam(points_cam)
        keep = _pixels_in_image(cam, px)
        back, ok = cam.rays_cam(px[keep])
        expected = points_cam[keep] / np.linalg.norm(points_cam[keep], axis=1, keepdims=True)
        assert ok.all()
        assert np.linalg.norm(np.cross(back, expected), axis=1).max() <= RAY_ANGLE

    check()


# ============================================================================ fold-over radius
def _radial_h(model, params, r: np.ndarray) -> np.ndarray:
    """Distorted radius of undistorted radius r for a radially symmetric model, from ``distort`` alone."""
    return model.distort(np.stack([r, np.zeros_like(r)], axis=1), params)[0][:, 0]


def test_max_radius_opencv_matches_polynomial_root():
    """k1 k2 k3 only: d(r radial)/dr = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 with s = r^2, solved exactly."""
    model = get_model("opencv")
    k1, k2, k3 = -0.41802327018241026, 0.50715243805833121, -0.57843596847939704  # OpenCV's sample
    roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0])
    s = min(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0)
    assert model.max_radius(np.array([k1, k2, 0, 0, k3])) == pytest.approx(np.sqrt(s), rel=1e-12)
    assert model.max_radius(np.array([k1, k2, 0.0, 0.0])) == float("inf")  # 1 - 1.25 s + 2.5 s^2 > 0
    assert model.max_radius(np.array([0.0, 0.0, 0.01, -0.02])) == float("inf")  # tangential only: ignored
    assert get_model("pinhole").max_radius(np.zeros(0)) == float("inf")


def test_max_radius_opencv_rational_pole():
    """A denominator 1 + k4 r^2 reaching zero (k4 = -1: at r = 1) bounds the radius even if h' > 0."""
    model = get_model("opencv")
    r = model.max_radius(np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0]))
    assert r == pytest.approx(1.0, rel=1e-12)


def test_max_radius_fisheye_matches_dense_sampling():
    model = get_model("fisheye")
    params = np.array([-0.3, 0.01, 0.0, 0.0])
    theta = np.linspace(0, np.pi / 2, 2_000_001)[1:-1]
    dtheta_d = 1 + 3 * params[0] * theta**2 + 5 * params[1] * theta**4
    expected = np.tan(theta[np.argmax(dtheta_d <= 0)])
    assert model.max_radius(params) == pytest.approx(expected, rel=1e-5)
    assert model.max_radius(np.array([-0.029225109913193572, 0.02082403492287568, -0.03194158971070967,
                                      0.0165934134408496])) == float("inf")


FOLD_CASES = [
    # OpenCV's sample intrinsics (opencv_sample_out_camera_data.yml) with k3 scaled 5x: folds at a distorted
    # radius of ~308 px, inside the 640x480 image.
    pytest.param("opencv", [-0.41802327018241026, 0.50715243805833121, 0.0, 0.0, 5 * -0.57843596847939704],
                 [[657.46697810243404, 0, 319.5], [0, 657.46697810243404, 239.5], [0, 0, 1]], 640, 480,
                 id="opencv_sample_k3x5"),
    # The unmodified sample folds at ~417 px; on a 900x700 image (corners at 570 px) the corners lie beyond.
    pytest.param("opencv", [-0.41802327018241026, 0.50715243805833121, 0.0, 0.0, -0.57843596847939704],
                 [[657.46697810243404, 0, 449.5], [0, 657.46697810243404, 349.5], [0, 0, 1]], 900, 700,
                 id="opencv_sample_larger_image"),
    # Equidistant with k1 = -0.3 folds at theta = 1.054 rad (theta_d = 0.703, 169 px), inside this image.
    pytest.param("fisheye", [-0.3, 0.0, 0.0, 0.0], [[240.0, 0, 199.5], [0, 240.0, 149.5], [0, 0, 1]], 400, 300,
                 id="fisheye_k1"),
]


@pytest.mark.parametrize("name, params, K, width, height", FOLD_CASES)
def test_fold_inside_image(name, params, K, width, height):
    """Beyond the fold nothing is valid; inside it everything is, round-trips, and has the right ray.

    The right ray comes from an independent inverse: bisection on the monotonic radial map
    ``r -> |distort((r, 0))|`` over ``[0, max_radius]`` (these models are radially symmetric here).
    """
    cam = Camera(K, params, name, width, height)
    model = cam.distortion
    f = cam.fx
    pixels = cam.pixel_grid()
    dirs, valid = cam.rays_cam()
    xy_d = cam.normalized_from_pixel(pixels)
    r_d = np.hypot(xy_d[:, 0], xy_d[:, 1])
    r_fold = cam.max_radius()
    h_fold = _radial_h(model, cam.dist, np.array([r_fold]))[0]
    beyond = r_d > h_fold
    assert np.isfinite(r_fold) and beyond.any() and not beyond.all()
    assert not valid[beyond].any()
    assert valid[r_d < h_fold - FOLD_MARGIN_PX / f].all()
    assert np.abs(_reproject_opencv(cam, dirs[valid]) - pixels[valid]).max() <= ROUNDTRIP_PX

    # On [0, r_fold) the radial map is strictly increasing, so a valid ray inside the fold radius that
    # reprojects onto its pixel is the only right one; the bisection reference confirms it on the pixels
    # nearest the fold and a random sample of the rest.
    xy = dirs[valid, :2] / dirs[valid, 2:]
    r = np.hypot(xy[:, 0], xy[:, 1])
    assert r.max() < r_fold
    cross = xy[:, 0] * xy_d[valid, 1] - xy[:, 1] * xy_d[valid, 0]
    assert np.abs(cross).max() <= 1e-12 and np.all(np.einsum("ij,ij->i", xy, xy_d[valid]) >= 0)
    order = np.argsort(r_d[valid])
    check = np.union1d(order[-REFERENCE_SAMPLE:],
                       np.random.default_rng(5).choice(len(order), REFERENCE_SAMPLE, replace=False))
    target = r_d[valid][check]
    lo, hi = np.zeros(len(check)), np.full(len(check), r_fold)
    for _ in range(REFERENCE_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        below = _radial_h(model, cam.dist, mid) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    assert np.abs(r[check] - 0.5 * (lo + hi)).max() <= 1e-6


# ======================================================================= the shared inverse
#: kodak: ros_camera_info_kodak_sp360.yaml. OpenCV's undistortPoints diverges towards its corners (1296 px
#: at the worst pixel with its default criteria, measured with OpenCV 5.1), although the map is invertible.
KODAK = dict(K=[[559.7772332675477, 0, 654.6891822497959], [0, 537.9001480261843, 757.5374958985061], [0, 0, 1]],
             dist=[-0.1710342568253523, 0.01562344385534763, -0.006842079559350427, 0.005880933792022186, 0],
             model="opencv", width=1440, height=1440)


def _kodak_grid(step: int):
    cam = Camera(**KODAK)
    u, v = np.meshgrid(np.arange(0.0, cam.width, step), np.arange(0.0, cam.height, step))
    return cam, np.stack([u.ravel(), v.ravel()], axis=1)


def test_inverse_pinned_kodak_where_opencv_diverges():
    cam, pixels = _kodak_grid(3)
    dirs, valid = cam.rays_cam(pixels)
    assert valid.all()
    assert np.abs(_reproject_opencv(cam, dirs) - pixels).max() <= ROUNDTRIP_PX


def test_inverse_without_opencv_start_falls_back(monkeypatch):
    """With OpenCV's start unusable (NaN) the distorted-point start takes over; with Newton from both starts
    disabled, continuation from the centre alone still inverts the Kodak map."""
    cam, pixels = _kodak_grid(24)
    model = dataclasses.replace(cam.distortion, initial_undistort=lambda xy_d, p: np.full_like(xy_d, np.nan))
    xy_d = cam.normalized_from_pixel(pixels)
    tol = 1e-9 / cam.fx
    for patch_iterations in (False, True):
        if patch_iterations:
            monkeypatch.setattr(inverse, "MAX_NEWTON_ITERATIONS", 0)
        xy, ok = inverse.undistort(model, xy_d, cam.dist, tol)
        assert ok.all()
        assert np.abs(model.distort(xy, cam.dist)[0] - xy_d).max() <= tol


def test_inverse_rejects_a_root_on_the_folded_sheet():
    """Started exactly on a preimage beyond the fold (zero residual, but det J < 0 there) and with the
    fold-radius guard lifted, the inverse must not accept it, and finds the preimage inside the fold."""
    name, params, _, _, _ = FOLD_CASES[0].values
    params = np.array(params)
    model = get_model(name)
    r_fold = model.max_radius(params)
    r_out = 1.1 * r_fold
    start = np.array([[r_out, 0.0]])
    target, jac = model.distort(start, params)
    assert np.linalg.det(jac[0]) < 0 and target[0, 0] > 0
    unguarded = dataclasses.replace(model, initial_undistort=lambda xy_d, p: start.copy(),
                                    max_radius=lambda p: float("inf"))
    xy, ok = inverse.undistort(unguarded, target, params, 1e-13)
    assert ok.all() and 0 < xy[0, 0] < r_fold and xy[0, 1] == pytest.approx(0.0, abs=1e-15)
    assert np.linalg.det(model.distort(xy, params)[1][0]) > 0
    assert np.abs(model.distort(xy, params)[0] - target).max() <= 1e-13


def test_inverse_reports_failures_never_wrong_values():
    model = get_model("opencv")
    params = np.array(KODAK["dist"])
    xy_d = np.array([[0.1, 0.2], [np.nan, 0.0], [np.inf, 1.0], [0.3, -0.4]])
    xy, ok = inverse.undistort(model, xy_d, params, 1e-12)
    assert ok.tolist() == [True, False, False, True]
    assert np.isnan(xy[1:3]).all() and np.isfinite(xy[ok]).all()
    xy, ok = inverse.undistort(model, xy_d, params, -1.0)  # an unreachable tolerance
    assert not ok.any() and np.isnan(xy).all()
    xy, ok = inverse.undistort(model, np.zeros((0, 2)), params, 1e-12)
    assert xy.shape == (0, 2) and ok.shape == (0,)


# ======================================================================= real calibrations
#: (file, Camera arguments, numbers that must appear in the file). Copied from the files; the readers are
#: tested separately (tests/test_readers.py). NeRF stores the principal point with the top-left pixel
#: centre at (0.5, 0.5); OpenCV's convention is 0.5 px less.
REAL = {
    "opencv_sample": ("opencv_sample_out_camera_data.yml",
                      dict(K=[[657.46697810243404, 0, 319.5], [0, 657.46697810243404, 239.5], [0, 0, 1]],
                           dist=[-0.41802327018241026, 0.50715243805833121, 0, 0, -0.57843596847939704],
                           model="opencv", width=640, height=480),
                      [657.46697810243404, 319.5, 239.5, -0.41802327018241026, 0.50715243805833121,
                       -0.57843596847939704]),
    "kodak": ("ros_camera_info_kodak_sp360.yaml", KODAK,
              [559.7772332675477, 654.6891822497959, 537.9001480261843, 757.5374958985061, -0.1710342568253523,
               0.01562344385534763, -0.006842079559350427, 0.005880933792022186]),
    "kalibr_cam0": ("kalibr_imucam_chain_equidistant.yaml",
                    dict(K=[[497.81111262347383, 0, 396.48820025924294], [0, 497.8055103598601, 463.4451903675188],
                            [0, 0, 1]],
                         dist=[-0.029225109913193572, 0.02082403492287568, -0.03194158971070967,
                               0.0165934134408496], model="fisheye", width=816, height=960),
                    [497.81111262347383, 497.8055103598601, 396.48820025924294, 463.4451903675188,
                     -0.029225109913193572, 0.02082403492287568, -0.03194158971070967, 0.0165934134408496]),
    "kalibr_cam1": ("kalibr_imucam_chain_equidistant.yaml",
                    dict(K=[[494.7591785888601, 0, 384.67971500453064], [0, 494.9156071869387, 488.34269230328925],
                            [0, 0, 1]],
                         dist=[-0.028463396839828604, 0.012205852066252196, -0.01306188175421103,
                               0.001536051968099967], model="fisheye", width=816, height=960),
                    [494.7591785888601, 494.9156071869387, 384.67971500453064, 488.34269230328925,
                     -0.028463396839828604, 0.012205852066252196, -0.01306188175421103, 0.001536051968099967]),
    "nerf_fox": ("nerf_transforms_instant_ngp_fox.json",
                 dict(K=[[1375.52, 0, 554.558 - 0.5], [0, 1374.49, 965.268 - 0.5], [0, 0, 1]],
                      dist=[0.0578421, -0.0805099, -0.000980296, 0.00015575], model="opencv", width=1080,
                      height=1920),
                 [1375.52, 1374.49, 554.558, 965.268, 0.0578421, -0.0805099, -0.000980296, 0.00015575]),
}

_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@pytest.mark.parametrize("key", list(REAL))
def test_real_calibration_every_pixel_round_trips(key, calib_dir):
    filename, args, numbers = REAL[key]
    in_file = {float(s) for s in _NUMBER.findall((calib_dir / filename).read_text())}
    assert set(numbers) <= in_file, set(numbers) - in_file
    cam = Camera(**args)
    dirs, valid = cam.rays_cam()
    assert valid.all()
    assert np.abs(_reproject_opencv(cam, dirs) - cam.pixel_grid()).max() <= ROUNDTRIP_PX


@pytest.mark.parametrize("name", list(REGISTRY))
def test_camera_roundtrip_error(name):
    _, params, K = EXAMPLES[name][-1]
    err = _camera(name, np.array(params, dtype=np.float64), K).roundtrip_error(step=5)
    assert np.isfinite(err) and 0 <= err <= ROUNDTRIP_PX


def test_camera_roundtrip_error_strong_distortion_and_fold():
    """Kodak (where OpenCV's own inverse diverges) and a fold inside the image (invalid pixels left out)."""
    assert Camera(**KODAK).roundtrip_error(step=9) <= ROUNDTRIP_PX
    name, params, K, width, height = FOLD_CASES[0].values
    assert Camera(K, params, name, width, height).roundtrip_error(step=4) <= ROUNDTRIP_PX


def test_project_marks_points_beyond_the_fold_invalid():
    """OpenCV's sample calibration folds at r = 0.833 on z = 1 (~40 degrees off axis). A point beyond the
    fold lands on a pixel whose ray is another one, so it must come back not valid."""
    K = [[657.46697810243404, 0, 319.5], [0, 657.46697810243404, 239.5], [0, 0, 1]]
    cam = Camera(K, [-0.41802327018241026, 0.50715243805833121, 0, 0, -0.57843596847939704], "opencv", 640, 480)
    r_fold = cam.max_radius()
    pts = np.array([[0.5 * r_fold, 0, 1], [0.99 * r_fold, 0, 1], [1.25 * r_fold, 0, 1], [0.1, 0.1, -1]])
    px, valid = cam.project_cam(pts)
    assert valid.tolist() == [True, True, False, False]
    # beyond the fold the image radius shrinks again: the folded point lands nearer the centre than the fold
    assert abs(px[2, 0] - 319.5) < abs(px[1, 0] - 319.5)


@pytest.mark.parametrize("model, dist", [("pinhole", []), ("opencv", [-0.1, 0.02, 1e-3, -1e-3, 0.0]),
                                         ("fisheye", [-0.05, 0.01, 0.0, 0.0])])
@pytest.mark.parametrize("scale", [0.5, 0.25, 2.0])
def test_scaled_camera_keeps_pixel_centres_in_place(model, dist, scale):
    """``Camera.scaled``: a world point lands at ``(u + 0.5) s - 0.5`` in the scaled image (OpenCV pixel
    centres, image corner fixed), same distortion and pose, size ``round(W s)`` x ``round(H s)``."""
    K = [[500.0, 0.3, 319.5], [0.0, 505.0, 239.5], [0.0, 0.0, 1.0]]
    cam = Camera(K, dist, model, 640, 480).look_at((0.3, -4.0, 1.0), (0.0, 0.0, 0.0))
    small = cam.scaled(scale)
    assert (small.width, small.height) == (round(640 * scale), round(480 * scale))
    np.testing.assert_allclose(small.R, cam.R, atol=1e-15)
    np.testing.assert_allclose(small.t, cam.t, atol=1e-15)
    assert small.model == cam.model and np.array_equal(small.dist, cam.dist)
    pts = np.random.default_rng(0).uniform(-0.8, 0.8, size=(200, 3))
    uv, ok = cam.project(pts)
    uv_s, ok_s = small.project(pts)
    assert ok.all() and ok_s.all()
    np.testing.assert_allclose(uv_s, (uv + 0.5) * scale - 0.5, rtol=0, atol=1e-9)
