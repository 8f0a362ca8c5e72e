"""Axis-based, feature-based shape transformation (Lazarus & Verroust, INRIA RR-2264).

The public names load on first use (PEP 562): ``import morph`` and ``morph --help`` do not
wait for Warp, trimesh and scipy, about two seconds of imports that a command then pays
once it runs.
"""

from . import _entry

if _entry.is_command_line():  # the morph command: Ctrl-C handled from here on, before the heavy imports
    _entry.install()

import importlib
import importlib.util
import sys
import types
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

try:
    __version__ = version("axismorph")  # pyproject.toml's version, as installed
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"

#: Each public name and the module it is defined in (None: the name is a module itself).
_PUBLIC = {
    "Axis": "axis", "CheckReport": "check", "Features": "features", "Grid": "grid", "InputError": "errors",
    "Morph": "api", "MorphError": "errors", "MorphWarning": "errors", "Sampling": "sampling",
    "SamplingReport": "report", "SamplingError": "errors", "SamplingWarning": "errors", "Sequence": "sequence",
    "check": "check", "default_axis": "sampling", "detect_features": "features", "export": "export",
    "fit_axis": "fitting", "interpolate_axis": "interpolation", "interpolate_vertices": "interpolation",
    "match_axes": "fitting", "metrics": None, "rotation_minimizing_frames": "frames", "sample": "sampling",
    "shapes": None, "timing": None,
}
#: Functions named as the modules they are defined in: ``morph.check`` is the function.
_SHADOWED = frozenset(name for name, module in _PUBLIC.items() if module == name)

__all__ = ["__version__", *sorted(_PUBLIC, key=lambda name: (name[0].islower(), name))]


class _Package(types.ModuleType):
    """The package, whose attributes that name both a function and its module stay the
    function: the import system binds a submodule to its parent's attribute as it first
    loads it, which would otherwise replace ``morph.check`` by the module."""

    def __setattr__(self, name, value):
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def _module(name):
    importlib.import_module(".device", __name__)  # Warp configured before anything else of ours loads
    return importlib.import_module(f".{name}", __name__)


def __getattr__(name):
    if name in _PUBLIC:
        module = _PUBLIC[name]
        value = _module(name) if module is None else getattr(_module(module), name)
    elif not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        # A submodule, as morph.io after a plain ``import morph`` (or morph.log, which the
        # command line reads before any of Warp): those that launch kernels import .device.
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # what type checkers and editors read; at run time, __getattr__ loads these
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
