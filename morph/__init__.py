"""Axis-based, feature-based shape transformation (Lazarus & Verroust, INRIA RR-2264)."""

from . import _entry

if _entry.is_command_line():  # the morph command: Ctrl-C handled from here on, before the heavy imports
    _entry.install()

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("axismorph")  # pyproject.toml's version, as installed
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"

from . import device  # noqa: F401  (configures Warp before any kernel module loads)
from . import metrics, shapes, timing
from .api import Morph
from .axis import Axis
from .check import CheckReport, check
from .errors import InputError, MorphError, MorphWarning, SamplingError, SamplingWarning
from .export import export
from .features import Features, detect_features
from .fitting import fit_axis, match_axes
from .frames import rotation_minimizing_frames
from .grid import Grid
from .interpolation import interpolate_axis, interpolate_vertices
from .report import SamplingReport
from .sampling import Sampling, default_axis, sample
from .sequence import Sequence

__all__ = [
    "__version__",
    "Axis",
    "CheckReport",
    "Features",
    "Grid",
    "InputError",
    "Morph",
    "MorphError",
    "MorphWarning",
    "Sampling",
    "SamplingReport",
    "SamplingError",
    "SamplingWarning",
    "Sequence",
    "check",
    "default_axis",
    "detect_features",
    "export",
    "fit_axis",
    "interpolate_axis",
    "interpolate_vertices",
    "match_axes",
    "metrics",
    "rotation_minimizing_frames",
    "sample",
    "shapes",
    "timing",
]
