"""Distortion models, registered in one table.

How to add a model (COLMAP's recipe, adapted):

1. Write ``calib/models/<family>.py`` defining ``MODEL = DistortionModel(...)`` (see ``base.py``): a name,
   the accepted coefficient counts and names in OpenCV's order, the forward map ``distort`` on the z = 1
   plane with its analytic Jacobian, a starting inverse (OpenCV's), the fold-over radius, and OpenCV's own
   forward projection as the oracle.
2. Add it to ``REGISTRY`` below. Nothing is registered until it works.
3. ``tests/test_models.py`` runs over every registered model: coefficient checks, pixel -> ray -> pixel
   round trips against OpenCV's projection, ray -> pixel -> ray at several depths, fold-over handling.

The inverse (pixel to ray) is shared by all models: ``calib.models.inverse.undistort`` refines the
starting estimate with Newton steps on ``distort`` and reports which points converged.
"""

from __future__ import annotations

from . import fisheye, opencv, pinhole
from .base import DistortionModel

REGISTRY: dict[str, DistortionModel] = {m.name: m for m in (pinhole.MODEL, opencv.MODEL, fisheye.MODEL)}


def get_model(name: str) -> DistortionModel:
    """The registered model called ``name``; KeyError lists the known names."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown distortion model {name!r} (known: {', '.join(REGISTRY)})") from None


__all__ = ["DistortionModel", "REGISTRY", "get_model"]
