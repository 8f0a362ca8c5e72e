"""Golden-image comparison for tests: ``compare`` and ``assert_matches_golden``.

Goldens are written only by pytest's ``--update-golden`` option (the plugin
``viewer.pytest_plugin``, registered in a project's ``conftest.py`` with
``pytest_plugins = ["viewer.pytest_plugin"]``); a missing golden is a failure.
Render goldens small (at most 256 px a side), with MSAA off and a fixed camera and style,
so that they agree across machines.
"""

import pathlib
import re
import tempfile
from dataclasses import dataclass

import numpy as np

from . import constants
from .png import read_png, write_png
from .sheet import as_image

#: Set by the pytest plugin from ``--update-golden``; nothing else writes goldens.
_update_goldens = False
#: Set by the pytest plugin for each test: a callable making that test's output folder.
_output_dir_factory = None


@dataclass(frozen=True)
class Difference:
    """How an image differs from its golden, in plain units.

    Attributes
    ----------
    max_channel : int, the largest absolute difference of one channel of one pixel (0..255)
    fraction_over : float, the fraction of pixels with some channel differing by more than ``atol``
    mean : float, the mean absolute channel difference over the image
    atol : int, the tolerance ``fraction_over`` counts against
    """

    max_channel: int
    fraction_over: float
    mean: float
    atol: int

    def within(self, max_fraction=constants.GOLDEN_MAX_FRACTION):
        """True when at most ``max_fraction`` of the pixels differ by more than ``atol``."""
        return self.fraction_over <= max_fraction

    def __str__(self):
        return (f"max channel difference {self.max_channel}, {100 * self.fraction_over:.3f}% of pixels over "
                f"atol={self.atol}, mean difference {self.mean:.3f}")


def compare(image, golden, atol=constants.GOLDEN_ATOL):
    """The :class:`Difference` between two images (arrays or file paths) of one size.

    Raises ValueError when their sizes differ.
    """
    a, b = as_image(image).astype(np.int16), as_image(golden).astype(np.int16)
    if a.shape != b.shape:
        raise ValueError(f"image is {a.shape[1]}x{a.shape[0]} but the golden is {b.shape[1]}x{b.shape[0]}")
    diff = np.abs(a - b)
    per_pixel = diff.max(axis=2)
    return Difference(int(diff.max()), float(np.mean(per_pixel > atol)), float(diff.mean()), int(atol))


def diff_image(image, golden, atol=constants.GOLDEN_ATOL):
    """``(h, w, 3) uint8``: the golden faded to grey, pixels over ``atol`` in red, brighter
    the larger the difference."""
    a, b = as_image(image).astype(np.int16), as_image(golden).astype(np.int16)
    per_pixel = np.abs(a - b).max(axis=2)
    grey = (160 + b.mean(axis=2) * 0.35).astype(np.uint8)
    out = np.repeat(grey[:, :, None], 3, axis=2)
    over = per_pixel > atol
    out[over] = np.stack([np.full(over.sum(), 255), np.clip(200 - 2 * per_pixel[over], 0, 200),
                          np.clip(200 - 2 * per_pixel[over], 0, 200)], axis=1).astype(np.uint8)
    return out


def _output_dir(out_dir):
    if out_dir is not None:
        path = pathlib.Path(out_dir)
    elif _output_dir_factory is not None:
        path = pathlib.Path(_output_dir_factory())
    else:
        path = pathlib.Path(tempfile.mkdtemp(prefix="golden-"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def assert_matches_golden(image, path, atol=constants.GOLDEN_ATOL, max_fraction=constants.GOLDEN_MAX_FRACTION,
                          out_dir=None):
    """Fail (AssertionError) unless ``image`` matches the golden PNG at ``path``.

    It matches when the sizes agree and at most ``max_fraction`` of the pixels differ by
    more than ``atol`` in some channel. On failure, the actual image and (when the sizes
    agree) a diff image are written to ``out_dir`` (default: the running test's temporary
    folder under pytest with the viewer plugin, else a new temporary folder), never beside
    the golden, and the message names both paths. A missing golden fails the same way.

    Under ``pytest --update-golden`` the golden is written instead and the check passes.
    """
    image = as_image(image)
    path = pathlib.Path(path)
    if _update_goldens:
        if max(image.shape[:2]) > constants.GOLDEN_MAX_SIDE:
            raise AssertionError(f"goldens are at most {constants.GOLDEN_MAX_SIDE} px a side, "
                                 f"this image is {image.shape[1]}x{image.shape[0]}")
        path.parent.mkdir(parents=True, exist_ok=True)
        write_png(path, image)
        return
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem)
    if not path.exists():
        actual = write_png(_output_dir(out_dir) / f"{stem}.actual.png", image)
        raise AssertionError(f"golden image {path} is missing; the actual image is {actual}. "
                             "Look at it, then run pytest with --update-golden to write the golden.")
    golden = read_png(path)
    if golden.shape != image.shape:
        actual = write_png(_output_dir(out_dir) / f"{stem}.actual.png", image)
        raise AssertionError(f"image is {image.shape[1]}x{image.shape[0]} but golden {path} is "
                             f"{golden.shape[1]}x{golden.shape[0]}; actual: {actual}")
    difference = compare(image, golden, atol)
    if not difference.within(max_fraction):
        folder = _output_dir(out_dir)
        actual = write_png(folder / f"{stem}.actual.png", image)
        diff = write_png(folder / f"{stem}.diff.png", diff_image(image, golden, atol))
        raise AssertionError(f"image differs from golden {path}: {difference} (at most "
                             f"{100 * max_fraction:.3f}% allowed); actual: {actual}; diff: {diff}")
