"""What a distortion model is: a small stateless unit with a name, its parameters and both directions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class DistortionModel:
    """One lens-distortion family, acting on the normalised image plane z = 1 of the camera frame.

    Attributes
    ----------
    name : str
        Registry name (``camera.model``).
    param_counts : tuple of int
        Accepted numbers of coefficients, in OpenCV's order.
    param_names : tuple of str
        Names of the coefficients in OpenCV's order (the longest form).
    distort : callable
        ``distort(xy (N,2) float64, params (P,)) -> (xy_d (N,2), jac (N,2,2))``: the forward mapping from
        undistorted to distorted normalised coordinates and its analytic Jacobian d xy_d / d xy.
    initial_undistort : callable
        ``initial_undistort(xy_d (N,2), params) -> xy (N,2)``: a starting estimate of the inverse
        (OpenCV's own ``undistortPoints``), refined by the shared Newton inverse in ``calib.models.inverse``.
    max_radius : callable
        ``max_radius(params) -> float``: the undistorted radius on z = 1 beyond which the mapping stops
        being monotonic (folds over); ``inf`` when it never does. Pixels whose ray lies beyond are invalid.
    project_opencv : callable
        ``project_opencv(points_cam (N,3), K (3,3), params) -> pixels (N,2)``: OpenCV's own forward
        projection for this family, the oracle the tests hold ``distort`` to.
    """

    name: str
    param_counts: tuple[int, ...]
    param_names: tuple[str, ...]
    distort: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    initial_undistort: Callable[[np.ndarray, np.ndarray], np.ndarray]
    max_radius: Callable[[np.ndarray], float]
    project_opencv: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
