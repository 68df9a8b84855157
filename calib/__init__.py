"""Camera models, calibration-file readers and back-projection of pixels to rays."""

from .camera import Camera
from .errors import CalibrationError
from .readers import load_cameras

__all__ = ["Camera", "CalibrationError", "load_cameras"]
