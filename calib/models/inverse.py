"""The shared inverse of every distortion model: distorted -> undistorted normalised coordinates.

Each model writes only its forward map ``distort`` (with the analytic Jacobian) and a starting estimate
(OpenCV's own ``undistortPoints``). OpenCV's estimate alone is not enough. With its default criteria it runs
five fixed-point iterations; reprojected with ``cv2.projectPoints``, its worst pixel is off by 0.47 px on
OpenCV's own sample calibration (640x480) and by 1296 px on the Kodak SP360 camera_info file (1440x1440),
where the fixed-point iteration diverges towards the corners (1581 px after 1000 iterations), although the
mapping is invertible over the whole image (measured over every pixel centre with OpenCV 5.1). So
``undistort`` refines it with Newton's method and falls back to further starts where it fails:

1. OpenCV's estimate (``model.initial_undistort``);
2. the distorted point itself;
3. continuation along the segment from ``distort(0)`` to the target: the target is moved there in
   ``CONTINUATION_STEPS`` equal steps from the centre, each solved by Newton from the previous solution.

Every start runs the same damped Newton iteration: solve ``J dx = distort(x) - xy_d`` in closed form
(2x2), then halve the step until the squared residual decreases by Armijo's rule and the iterate stays
inside the fold-over radius ``model.max_radius`` (a disc, so the segment to a solution inside it never leaves
it). A start that is NaN or beyond the fold radius, a singular Jacobian, or a step that cannot be made to
decrease the residual ends that start for that point. Only the points not yet converged are carried to the
next iteration and the next start.

A point is reported converged only when, at the returned solution, the residual
``max |distort(x) - xy_d|`` is at most ``tol``, ``x`` is finite, lies inside ``model.max_radius`` and
``det(J) > 0`` (the map is locally orientation preserving, i.e. not on a folded sheet). Every other point is
reported ``converged=False`` with NaN coordinates, never a silently wrong value.
"""

from __future__ import annotations

import numpy as np

from .base import DistortionModel

#: Newton iterations per start. From OpenCV's estimate Newton is quadratic within 2-4 steps (6 on the Kodak
#: file, where OpenCV's estimate is hundreds of pixels off); 20 leaves margin without letting points that
#: have no solution (beyond the fold) iterate for long.
MAX_NEWTON_ITERATIONS = 20
#: Step halvings per Newton iteration (down to 1/256 of the Newton step) before the start is abandoned for
#: that point: needing more means it is stuck near a fold, where the next start does better.
MAX_STEP_HALVINGS = 8
#: Armijo's sufficient-decrease constant for the squared residual (the customary 1e-4).
ARMIJO_C = 1e-4
#: Points solved together. numpy's temporaries for a block this size stay in the CPU caches; whole-image
#: arrays (2M points, 16 MB per temporary) made the inverse 2-3x slower, memory-bound.
BLOCK_SIZE = 1 << 16
#: Steps of the continuation start; each moves the target 1/16 of the way, close enough for Newton from the
#: previous solution to converge quadratically on the real calibrations.
CONTINUATION_STEPS = 16
#: Newton iterations per continuation step: each starts within 1/16 of the way from its solution.
CONTINUATION_NEWTON_ITERATIONS = 8
#: Residual at which an intermediate continuation step is good enough (normalised units, ~1e-3 px): the
#: next target is ~1/16 of the radius away, so this error is irrelevant to where Newton lands next.
CONTINUATION_TOLERANCE = 1e-6


def _solve2x2(jac: np.ndarray, rhs: np.ndarray, det: np.ndarray) -> np.ndarray:
    """Closed-form solution of ``jac @ dx = rhs`` for (M, 2, 2) ``jac``, (M, 2) ``rhs`` and (M,) ``det(jac)``."""
    a, b, c, d = jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1]
    dx = np.empty_like(rhs)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / det
        dx[:, 0] = (d * rhs[:, 0] - b * rhs[:, 1]) * inv_det
        dx[:, 1] = (a * rhs[:, 1] - c * rhs[:, 0]) * inv_det
    return dx


def _det(jac: np.ndarray) -> np.ndarray:
    return jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]


def _finite(x: np.ndarray) -> np.ndarray:
    return np.isfinite(x[:, 0]) & np.isfinite(x[:, 1])


def _inside(x: np.ndarray, r_max: float) -> np.ndarray:
    """(M,) bool: finite and strictly inside the fold-over radius."""
    with np.errstate(invalid="ignore"):
        return _finite(x) & (np.hypot(x[:, 0], x[:, 1]) < r_max)


def _sq(r: np.ndarray) -> np.ndarray:
    return r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]


def _newton(model: DistortionModel, target: np.ndarray, x0: np.ndarray, params: np.ndarray, tol: float,
            r_max: float, max_iterations: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Damped Newton iteration from ``x0`` towards ``distort(x) = target``.

    Parameters
    ----------
    model : DistortionModel
    target : (M, 2) float64
        Distorted normalised coordinates.
    x0 : (M, 2) float64
        Starting undistorted estimates (NaN or beyond ``r_max``: the point fails at once).
    params : (P,) float64
    tol : float
        Residual tolerance, max norm, normalised units.
    r_max : float
        Fold-over radius of the model.
    max_iterations : int, optional
        Newton steps before giving up; ``MAX_NEWTON_ITERATIONS`` by default.

    Returns
    -------
    x : (M, 2) float64
        The solution where converged, NaN elsewhere.
    converged : (M,) bool
    """
    if max_iterations is None:
        max_iterations = MAX_NEWTON_ITERATIONS
    x = np.full(x0.shape, np.nan)
    converged = np.zeros(len(x0), dtype=bool)
    active = np.flatnonzero(_inside(x0, r_max))
    if active.size == 0:
        return x, converged
    xa = x0[active]
    ta = target[active]
    f, jac = model.distort(xa, params)
    for iteration in range(max_iterations + 1):
        res = f - ta
        det = _det(jac)
        done = (np.maximum(np.abs(res[:, 0]), np.abs(res[:, 1])) <= tol) & (det > 0)
        if done.any():
            converged[active[done]] = True
            x[active[done]] = xa[done]
            go = ~done
            active, xa, ta, res, jac, det = active[go], xa[go], ta[go], res[go], jac[go], det[go]
        if iteration == max_iterations or active.size == 0:
            break
        dx = _solve2x2(jac, res, det)
        merit = _sq(res)

        # Backtracking: halve the step where it does not decrease the residual enough or leaves the disc.
        x_new = xa - dx
        f_new, jac_new = model.distort(x_new, params)
        accepted = _inside(x_new, r_max) & (_sq(f_new - ta) <= (1.0 - 2.0 * ARMIJO_C) * merit)
        pending = np.flatnonzero(~accepted)
        step = 1.0
        for _ in range(MAX_STEP_HALVINGS):
            if pending.size == 0:
                break
            step *= 0.5
            trial = xa[pending] - step * dx[pending]
            f_t, jac_t = model.distort(trial, params)
            ok = _inside(trial, r_max) & (_sq(f_t - ta[pending]) <= (1.0 - 2.0 * ARMIJO_C * step) * merit[pending])
            idx = pending[ok]
            x_new[idx], f_new[idx], jac_new[idx] = trial[ok], f_t[ok], jac_t[ok]
            accepted[idx] = True
            pending = pending[~ok]
        if pending.size:
            active, xa, ta = active[accepted], x_new[accepted], ta[accepted]
            f, jac = f_new[accepted], jac_new[accepted]
        else:
            xa, f, jac = x_new, f_new, jac_new
        if active.size == 0:
            break
    return x, converged


def _undistort_block(model: DistortionModel, xy_d: np.ndarray, params: np.ndarray, tol: float,
                     r_max: float) -> tuple[np.ndarray, np.ndarray]:
    """``undistort`` on one block of points: the three starts in turn, each on what is still unconverged."""
    xy = np.full(xy_d.shape, np.nan)
    converged = np.zeros(len(xy_d), dtype=bool)
    todo = np.flatnonzero(_finite(xy_d))

    def take(idx: np.ndarray, x: np.ndarray, ok: np.ndarray) -> np.ndarray:
        xy[idx[ok]] = x[ok]
        converged[idx[ok]] = True
        return idx[~ok]

    if todo.size:
        todo = take(todo, *_newton(model, xy_d[todo], model.initial_undistort(xy_d[todo], params), params, tol,
                                   r_max))
    if todo.size:
        todo = take(todo, *_newton(model, xy_d[todo], xy_d[todo], params, tol, r_max))
    if todo.size:
        centre = model.distort(np.zeros((1, 2)), params)[0][0]
        x = np.zeros((todo.size, 2))
        alive = np.arange(todo.size)
        for k in range(1, CONTINUATION_STEPS + 1):
            target = centre + (k / CONTINUATION_STEPS) * (xy_d[todo[alive]] - centre)
            step_tol = tol if k == CONTINUATION_STEPS else max(tol, CONTINUATION_TOLERANCE)
            x_k, ok = _newton(model, target, x[alive], params, step_tol, r_max, CONTINUATION_NEWTON_ITERATIONS)
            x[alive[ok]] = x_k[ok]
            alive = alive[ok]
            if alive.size == 0:
                break
        ok = np.zeros(todo.size, dtype=bool)
        ok[alive] = True
        take(todo, x, ok)
    return xy, converged


def undistort(model: DistortionModel, xy_d: np.ndarray, params: np.ndarray,
              tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Invert ``model.distort``: distorted -> undistorted normalised coordinates on z = 1.

    Parameters
    ----------
    model : DistortionModel
        A registered model.
    xy_d : (N, 2) float
        Distorted normalised coordinates (pixels with K inverted).
    params : (P,) float
        The model's coefficients.
    tol : float
        Convergence tolerance on ``max |distort(xy) - xy_d|``, normalised units.

    Returns
    -------
    xy : (N, 2) float64
        Undistorted coordinates; NaN where not converged.
    converged : (N,) bool
        The residual is within ``tol``, ``xy`` is finite, inside ``model.max_radius`` and ``det(J) > 0``.

    Examples
    --------
    >>> from calib.models import get_model
    >>> m = get_model("opencv")
    >>> params = np.array([-0.3, 0.1, 0.0, 0.0])
    >>> xy, ok = undistort(m, m.distort(np.array([[0.3, -0.2]]), params)[0], params, 1e-12)
    >>> xy.round(12).tolist(), ok.tolist()
    ([[0.3, -0.2]], [True])
    """
    xy_d = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    params = np.asarray(params, dtype=np.float64).ravel()
    r_max = model.max_radius(params)
    xy = np.empty(xy_d.shape)
    converged = np.empty(len(xy_d), dtype=bool)
    # Iterates from a poor start may overflow; they fail the finiteness and residual tests, so no warnings.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for start in range(0, len(xy_d), BLOCK_SIZE):
            stop = start + BLOCK_SIZE
            xy[start:stop], converged[start:stop] = _undistort_block(model, xy_d[start:stop], params, tol, r_max)
    return xy, converged
