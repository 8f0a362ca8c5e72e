"""Where each half-line meets the surface: the ray machinery under :func:`morph.sample`.

A :class:`SurfaceBVH` holds one input mesh on a Warp device; :meth:`SurfaceBVH.search`
gives one of its two searches, each a :class:`Search` whose one method, :meth:`Search.hits`,
casts every half-line of a grid and returns the hits:

- ``"bvh"`` (:mod:`morph.search.bvh`): Warp's BVH (``wp.Mesh``), one thread per half-line,
  the design's path and the one taken on a GPU;
- ``"wide"`` (:mod:`morph.search.wide`): a four-wide tree of the triangles made for the CPU,
  half-lines descending it four at a time, taken on the CPU.

Both find the triangle, then recompute the crossing on it in float64 with the same code
(:func:`kernels.half_lines.write_hit`). :mod:`morph.search.geometry` holds the float64
host geometry the other steps use.
"""

from .base import Search, hits_to_numpy
from .geometry import (barycentric_of, bounding_box, closest_point_barycentric, point_triangle_distance,
                       ray_plane_distance)
from .surface import METHODS, SurfaceBVH

__all__ = [
    "METHODS",
    "Search",
    "SurfaceBVH",
    "barycentric_of",
    "bounding_box",
    "closest_point_barycentric",
    "hits_to_numpy",
    "point_triangle_distance",
    "ray_plane_distance",
]
