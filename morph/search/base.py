"""What the searches share: the grid's half-lines as the kernels take them, and the arrays
every search writes its hits into."""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
import warp as wp

#: The arrays a search writes, one item per grid vertex (see :meth:`Search.hits`).
HIT_DTYPES = {
    "face": wp.int32,
    "distance": wp.float64,
    "barycentric": wp.vec3d,
    "vertices": wp.vec3d,
    "local": wp.vec3d,
    "facing": wp.float64,
}


class GridHalfLines(NamedTuple):
    """A grid's half-lines on a device, in the order the sampling kernels take them: the
    axis sections ``points (n,) vec3d`` and ``frames (n,) mat33d``, ``(cos, sin)`` of the
    angles θ_j and of the cap levels' polar angles α_l, and the grid's ``sections``,
    ``angles`` and ``cap_rings``. Each kernel thread builds its own half-line from these
    (:func:`kernels.half_lines.half_line_direction`)."""

    points: wp.array
    frames: wp.array
    angle_cos_sin: wp.array
    level_cos_sin: wp.array
    sections: int
    angles: int
    cap_rings: int


def grid_half_lines(points: np.ndarray, frames: np.ndarray, grid, device, warp=None) -> GridHalfLines:
    """The half-lines of ``grid`` around the sections ``points (n, 3)`` and ``frames (n, 3, 3)``
    (float64, world coordinates) on ``device``; with a :class:`morph.lattice_warp.LatticeWarp`,
    each vertex's own angle and polar angle (tables of one entry per grid vertex)."""
    tables = _angle_tables(grid, device.alias) if warp is None else warp.tables(device)
    return GridHalfLines(
        wp.array(np.ascontiguousarray(points, dtype=np.float64), dtype=wp.vec3d, device=device),
        wp.array(np.ascontiguousarray(frames, dtype=np.float64), dtype=wp.mat33d, device=device),
        *tables,
        grid.sections,
        grid.angles,
        grid.cap_rings,
    )


@functools.lru_cache(maxsize=8)
def _angle_tables(grid, device):
    """``(cos, sin)`` of the grid's angles θ_j and of its cap levels' polar angles α_l, as
    ``wp.vec2d`` arrays on ``device`` (a name), shared by every sampling on the grid: the
    host's own values, so host and kernels build the same directions to the bit."""
    theta, alpha = grid.half_line_angles
    return tuple(wp.array(np.stack([np.cos(a), np.sin(a)], axis=1), dtype=wp.vec2d, device=device)
                 for a in (theta, alpha))


def hit_arrays(count: int, device) -> dict[str, wp.array]:
    """Empty arrays on ``device`` for the hits of ``count`` grid vertices (:data:`HIT_DTYPES`)."""
    return {name: wp.empty(count, dtype=dtype, device=device) for name, dtype in HIT_DTYPES.items()}


def hits_to_numpy(hits: dict[str, wp.array]) -> dict[str, np.ndarray]:
    """:meth:`Search.hits` as numpy arrays: ``face (V,) int64``, the others float64."""
    result = {name: array.numpy() for name, array in hits.items()}
    result["face"] = result["face"].astype(np.int64)
    return result


class Search:
    """Finds, for every half-line of a grid, the triangle it crosses first (or last) and
    writes the crossing recomputed in float64 on that triangle
    (:func:`kernels.half_lines.write_hit`, shared by every search, so that all give the same
    point for the same triangle). Subclasses set :attr:`name` and :meth:`_cast`.

    Parameters
    ----------
    surface : morph.search.SurfaceBVH, the mesh searched
    """

    #: The ``method`` name that picks this search in :func:`morph.sample`.
    name = ""

    def __init__(self, surface):
        self.surface = surface

    def hits(self, points: np.ndarray, frames: np.ndarray, grid, last: bool = False,
             warp=None) -> dict[str, wp.array]:
        """Sample every half-line of ``grid`` around the axis sections ``points (n, 3)`` and
        ``frames (n, 3, 3)`` (float64, world coordinates): with ``last``, each half-line's
        last crossing of the surface instead of its first.

        Returns a dict of Warp arrays on the surface's device over the V grid vertices,
        queued, not synchronised (:func:`hits_to_numpy` brings them to the host):
        ``face (V,) int32`` (-1 for a miss), ``distance (V,) float64`` from the half-line's
        origin, ``barycentric (V,) vec3d`` on the face's corners, ``vertices (V,) vec3d``,
        ``local (V,) vec3d`` (coordinates in the attached frame) and ``facing (V,) float64``
        (positive where the half-line leaves the surface). ``warp``, a
        :class:`morph.lattice_warp.LatticeWarp`, moves each half-line's angle and polar angle.
        """
        out = hit_arrays(grid.vertex_count, self.surface.device)
        half_lines = grid_half_lines(points, frames, grid, self.surface.device, warp)
        self._cast(half_lines, grid.vertex_count, bool(last), out)
        return out

    def _cast(self, half_lines: GridHalfLines, count: int, last: bool, out: dict[str, wp.array]) -> None:
        raise NotImplementedError
