"""Half-lines of a straight axis from triangles binned by grid cell (:mod:`kernels.slices`).

Around a straight axis the cylinder half-lines of one section form a flat fan from one
point, the fans of all sections are parallel, and each cap's half-lines fan out from one
extremity. Listing every triangle in the cells whose half-lines it can meet costs one
pass over the triangles; each half-line then tests a handful of triangles instead of
descending a BVH. On the CPU this beats the BVH once there are more than a few
half-lines per hundred triangles. The hits are found exactly, in float64.
"""

import numpy as np
import warp as wp

from kernels import slices

from .device import cpu_parts, run_parts

#: How far, times the mesh's bounding-box diagonal, the axis may stray from one straight
#: line with evenly spaced sections and one frame for cells to be used.
STRAIGHT = 1e-9
#: Lattice units (section spacings, angle steps, cap levels) by which each triangle's
#: cells are widened, far more than the rounding of its corners' coordinates: listing a
#: triangle in one cell too many costs one test, missing one would lose a hit.
LATTICE_MARGIN = 1e-6
#: Corners nearer the axis than this, times the diagonal, have no reliable angle.
AXIS_MARGIN = 1e-9
#: A crossing counts where all barycentric weights are at least ``-CROSSING_TOLERANCE``,
#: so that a half-line through a shared edge meets one of its two triangles.
CROSSING_TOLERANCE = 1e-10
#: Faces per half-line above which the BVH is used: listing every triangle then costs
#: more than the half-lines' descents (measured on this project's benchmark meshes).
MAX_FACES_PER_HALF_LINE = 4.0
#: Listings per cell, on average, above which the cells are given up for the BVH after
#: counting them: long slivers (a flat cap triangulated rim to rim) or triangles near the
#: axis are listed in many cells each. Smooth meshes average 2 to 3.
MAX_LISTINGS_PER_CELL = 8
#: Element-wise items one triangle or vertex of the binning passes stands for when
#: judging whether splitting a pass over CPU threads pays.
BINNING_ITEMS = 2


def straight_bins(points, frames, grid, diagonal):
    """:class:`kernels.slices.AxisBins` of an axis whose sections ``points (n, 3)`` lie on one
    straight line, evenly spaced, with one frame ``frames (n, 3, 3)``; None for any other axis."""
    n = len(points)
    tolerance = STRAIGHT * diagonal
    if np.abs(frames - frames[0]).max() > STRAIGHT:
        return None
    e1, e2, e3 = frames[0].T
    along = (points - points[0]) @ e1
    spacing = along[-1] / (n - 1)
    if spacing <= 0.0:
        return None
    across = points - points[0] - along[:, None] * e1
    if np.abs(across).max() > tolerance or np.abs(along - spacing * np.arange(n)).max() > tolerance:
        return None
    bins = slices.AxisBins()
    bins.origin = wp.vec3d(*points[0])
    bins.e1, bins.e2, bins.e3 = wp.vec3d(*e1), wp.vec3d(*e2), wp.vec3d(*e3)
    bins.spacing = float(spacing)
    bins.sections, bins.angles, bins.cap_rings = grid.sections, grid.angles, grid.cap_rings
    bins.margin = LATTICE_MARGIN
    # Corner angles come from an approximation of atan2 (kernels.slices.azimuth).
    bins.turn_margin = LATTICE_MARGIN + grid.angles / (2.0 * np.pi) * float(slices.ATAN_ERROR)
    bins.radius_margin = AXIS_MARGIN * diagonal
    return bins


def worth_binning(face_count, grid, device):
    """Whether cells beat the BVH for this many faces on this grid: on the CPU, with at
    most :data:`MAX_FACES_PER_HALF_LINE` faces per half-line."""
    return not device.is_cuda and face_count <= MAX_FACES_PER_HALF_LINE * grid.vertex_count


def list_triangles(vertices, indices, face_count, bins, grid, device, limit=MAX_LISTINGS_PER_CELL):
    """The triangles of every cell: ``(cell_start, cell_faces, parts)``, two int32 Warp
    arrays and the number of parts the triangles were split in; cell c's triangles are
    ``cell_faces[cell_start[c parts]:cell_start[(c + 1) parts]]``, in index order. None when
    they would average more than ``limit`` per cell (None: no limit)."""
    lattice = wp.empty(len(vertices), dtype=wp.vec4d, device=device)

    def locate(index, a, b):
        wp.launch(slices.lattice_coordinates, dim=b - a, inputs=[vertices, bins, a], outputs=[lattice], device=device)

    run_parts(slices.lattice_coordinates, cpu_parts(len(vertices), device, BINNING_ITEMS), locate, device)
    cells = grid.vertex_count
    parts = cpu_parts(face_count, device, BINNING_ITEMS)
    counts = wp.zeros(cells * len(parts) + 1, dtype=wp.int32, device=device)
    spans = wp.empty(2 * face_count, dtype=wp.vec4i, device=device)

    def count(index, a, b):
        wp.launch(slices.count_triangles, dim=b - a, inputs=[lattice, indices, bins, a, index, len(parts)],
                  outputs=[counts, spans], device=device)

    run_parts(slices.count_triangles, parts, count, device)
    total = int(counts.numpy().sum(dtype=np.int64))
    if total >= 2**31 or (limit is not None and total > limit * cells):
        return None  # int32 slots would overflow, or the listing is not worth it
    cursor = wp.empty_like(counts)
    wp.utils.array_scan(counts, cursor, inclusive=False)
    cell_start = wp.clone(cursor)
    cell_faces = wp.empty(max(total, 1), dtype=wp.int32, device=device)

    def fill(index, a, b):
        wp.launch(slices.list_triangles, dim=b - a, inputs=[spans, bins, a, index, len(parts), cursor],
                  outputs=[cell_faces], device=device)

    run_parts(slices.list_triangles, parts, fill, device)
    return cell_start, cell_faces, len(parts)


def cell_launcher(axis_inputs, vertices, indices, grid, listing, offset, last, out, device):
    """``launch(start, stop)``: sample the half-lines of cells ``start..stop - 1`` from their
    triangles into ``out`` (the arrays of :meth:`morph.bvh.SurfaceBVH.sample_grid_on_device`)."""
    _, _, points, frames, angle_cos_sin, level_cos_sin = axis_inputs
    cell_start, cell_faces, parts = listing
    inputs = [points, frames, angle_cos_sin, level_cos_sin, vertices, indices, cell_start, cell_faces,
              grid.sections, grid.angles, grid.cap_rings, parts, float(offset), CROSSING_TOLERANCE, int(bool(last))]

    def launch(a, b):
        wp.launch(slices.sample_cells, dim=b - a, inputs=[*inputs, a], outputs=list(out.values()), device=device)

    return launch


def cell_vertices(grid):
    """``(V,) int64``: the grid vertex of every cell, in the cell order of :mod:`kernels.slices`
    (cylinder rings, then each cap's rings from the cylinder side and its pole)."""
    n, m, k = grid.sections, grid.angles, grid.cap_rings
    j = np.arange(m)
    body = [grid.ring_vertex(k + i, j) for i in range(n)]
    start = [grid.ring_vertex(k - level, j) for level in range(1, k + 1)] + [[0]]
    end = [grid.ring_vertex(k + n - 1 + level, j) for level in range(1, k + 1)] + [[grid.vertex_count - 1]]
    return np.concatenate([np.ravel(r) for r in body + start + end]).astype(np.int64)
