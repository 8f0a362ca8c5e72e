"""Axis-based, feature-based shape transformation (Lazarus & Verroust, INRIA RR-2264)."""

from . import device  # noqa: F401  (configures Warp before any kernel module loads)
from . import metrics, shapes
from .api import Morph
from .axis import Axis
from .check import CheckReport, check
from .errors import InputError, MorphError, SamplingError
from .features import Features, detect_features
from .frames import rotation_minimizing_frames
from .grid import Grid
from .interpolation import interpolate_axis, interpolate_vertices
from .report import SamplingReport
from .sampling import Sampling, default_axis, sample

__all__ = [
    "Axis",
    "CheckReport",
    "Features",
    "Grid",
    "InputError",
    "Morph",
    "MorphError",
    "Sampling",
    "SamplingReport",
    "SamplingError",
    "check",
    "default_axis",
    "detect_features",
    "interpolate_axis",
    "interpolate_vertices",
    "metrics",
    "rotation_minimizing_frames",
    "sample",
    "shapes",
]
