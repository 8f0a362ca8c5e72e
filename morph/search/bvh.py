"""Half-lines cast against Warp's BVH (``wp.Mesh``, :mod:`kernels.raycast`): the design's
path, and the only one on a GPU."""

from __future__ import annotations

import warp as wp

from kernels import raycast

from ..device import BVH_QUERY_ITEMS, cpu_parts, launch, run_parts
from .base import GridHalfLines, Search


class BVHSearch(Search):
    """One thread per half-line down Warp's BVH of the mesh (float32, relative to the
    mesh's box centre), the crossing then recomputed in float64 on the triangle found; on
    the CPU the half-lines are split over every core."""

    name = "bvh"

    def _cast(self, half_lines: GridHalfLines, count: int, last: bool, out: dict[str, wp.array]) -> None:
        surface, device = self.surface, self.surface.device
        inputs = [surface.mesh.id, wp.vec3d(*surface.center), surface.vertices_f64, surface.indices, *half_lines,
                  float(surface.offset), int(last)]
        outputs = list(out.values())

        def launch_range(index, start, stop):
            launch(raycast.sample_half_lines, stop - start, [*inputs, start], outputs, device)

        run_parts(raycast.sample_half_lines, cpu_parts(count, device, BVH_QUERY_ITEMS), launch_range, device)
