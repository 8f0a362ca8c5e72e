"""Errors the library raises on purpose.

Every one derives from :class:`MorphError`, so a caller can catch them all at once; the
command line turns them into one line on stderr and exit status 2.
"""


class MorphError(Exception):
    """Base class of every error this library raises on purpose."""


class InputError(MorphError, ValueError):
    """An input (mesh, axis, grid, time, file) is malformed; the message names it and the fix."""


class SamplingError(MorphError):
    """Half-lines missed the surface: the object is not star-shaped around its axis here.

    Attributes
    ----------
    misses : (K, 3) int64
        One row per missed half-line: ``(sheet, ring, angle)`` with sheet 0 = start cap,
        1 = cylinder, 2 = end cap; ``ring`` counts from the sheet's first ring (the pole is
        ring -1 of its cap) and ``angle`` is the index j of θ_j (0 for a pole).
    """

    def __init__(self, message, misses=None):
        super().__init__(message)
        self.misses = misses


class MorphWarning(UserWarning):
    """Base class of the warnings this library issues: the result is made, but is not what a
    user would expect; the message says why and what to do."""


class SamplingWarning(MorphWarning):
    """A sampling misrepresents its object: far from its surface (Hausdorff distance), blind
    to part of it (reached area), or with triangles wound inside out (flipped faces)."""
