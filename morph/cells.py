"""Half-lines of a straight axis from triangles binned by grid cell (:mod:`kernels.slices`).

Around a straight axis the cylinder half-lines of one section form a flat fan from one
point, the fans of all sections are parallel, and each cap's half-lines fan out from one
extremity. Listing every triangle in the cells whose half-lines it can meet costs one
pass over the triangles; each half-line then tests a handful of triangles instead of
descending a tree. On the CPU this beats the half-lines' own descents (:mod:`morph.wide`)
once there is more than about one half-line per four triangles (:func:`worth_binning`).
The hits are found exactly, in float64.
"""

import threading
from collections import namedtuple

import numpy as np
import warp as wp

from kernels import slices

from . import device as devices
from .device import cpu_parts, launch, run_parts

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
#: Faces per half-line above which the half-lines descend the wide tree (the BVH on a
#: GPU), counting :data:`FIXED_FACES` more faces for the cells' fixed cost (four passes,
#: each a wake of the CPU threads): listing every triangle then costs more than the
#: descents, four half-lines at a time. Measured on this project's benchmark meshes
#: around a straight axis (2-core Xeon VM), the descents and the cells broke even at
#: some 39k half-lines over 20k faces, 70k over 82k, 210k over 0.3M and 770k over 1.3M
#: (the tree took 0.90 to 0.94 of the cells' time at 0.7 times those counts on 20k and 82k
#: faces, 1.13 to 1.16 at 1.6 to 2.1 times them on 82k and 0.3M).
MAX_FACES_PER_HALF_LINE = 1.8
FIXED_FACES = 50_000
#: Listings per cell, on average, above which the cells are given up for the BVH after
#: counting them: long slivers (a flat cap triangulated rim to rim) or triangles near the
#: axis are listed in many cells each. Smooth meshes average 2 to 3.
MAX_LISTINGS_PER_CELL = 8
#: Items (:data:`morph.device.BVH_QUERY_ITEMS` to a BVH query of about a microsecond) that
#: one unit of each pass stands for when judging whether splitting it over CPU threads
#: pays, from single-thread times on the benchmark meshes: a vertex's lattice coordinates
#: (22-24 ns: three float64 divisions), a triangle's test (10-40 ns) and each cell it is then tallied in (about
#: 10 ns; a triangle is tallied in some two cells per cell it has to itself), a listed
#: triangle's writes, and a half-line's tests in its cell (75-170 ns).
LATTICE_ITEMS = 0.75
TRIANGLE_ITEMS = 1.0
TALLY_ITEMS = 0.33
LIST_ITEMS = 0.5
CELL_ITEMS = 4.0


class Scratch:
    """Work arrays kept from one listing to the next on one mesh (the lattice, counters,
    spans and lists), each grown as needed and handed out as a view of its first items.

    A fresh array costs a page fault per 4 KiB on its first write: a 1.3M-face listing
    writes some 40 MB of work arrays, and keeping them took 5% off its sampling (60 against
    63 ms, 2-core Xeon VM). ``lock`` is held by whoever uses the arrays, from listing to
    sampling, so that two threads sampling one mesh do not share them.
    """

    def __init__(self, device):
        self.device = device
        self.lock = threading.Lock()
        self._arrays = {}

    def get(self, name, count, dtype):
        """A ``(count,)`` Warp array of ``dtype``, its contents left from earlier use."""
        array = self._arrays.get(name)
        if array is None or array.dtype != dtype or array.shape[0] < count:
            array = self._arrays[name] = wp.empty(max(count, 1), dtype=dtype, device=self.device)
        return array[:count]

    def zeros(self, name, count, dtype):
        array = self.get(name, count, dtype)
        array.zero_()
        return array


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
    bins.cells = grid.vertex_count
    bins.margin = LATTICE_MARGIN
    # Corner angles come from an approximation of atan2 (kernels.slices.azimuth).
    bins.turn_margin = LATTICE_MARGIN + grid.angles / (2.0 * np.pi) * float(slices.ATAN_ERROR)
    levels = grid.cap_rings + 1
    bins.level_margin = LATTICE_MARGIN + levels / (0.5 * np.pi) * float(slices.ATAN_ERROR)
    bins.cap_reach = cap_reach(grid.angles, levels, bins.turn_margin)
    bins.radius_margin = AXIS_MARGIN * diagonal
    return bins


def cap_reach(angles, levels, turn_margin):
    """Cap levels by which a triangle's interior may come nearer the pole than its nearest
    corner when its corners lie within two consecutive wedges
    (:func:`kernels.slices.out_of_reach`): (k + 1)(1 - c) / (π c) for c = cos(Δθ / 2),
    bounded below by 1 - Δθ² / 8, Δθ being two angle steps and both corners' margins. The
    bound needs Δθ under a half-turn; past that, all k + 1 levels, so that the cap test
    drops nothing."""
    span = (2.0 + 2.0 * turn_margin) * 2.0 * np.pi / angles
    cosine = 1.0 - span * span / 8.0
    if span >= np.pi or cosine <= 0.0:
        return float(levels)  # no interval is that wide: the cap test never drops a triangle
    return levels * (1.0 - cosine) / (np.pi * cosine)


def worth_binning(face_count, grid, device):
    """Whether cells beat the half-lines' own descents for this many faces on this grid: on
    the CPU, with at most :data:`MAX_FACES_PER_HALF_LINE` faces per half-line,
    :data:`FIXED_FACES` counted on top."""
    return not device.is_cuda and face_count + FIXED_FACES <= MAX_FACES_PER_HALF_LINE * grid.vertex_count


#: The triangles of a grid's cells (:func:`list_triangles`): ``start``, an int32 Warp array,
#: and ``entries``, a vec4i one of (face, its three corner indices); ``parts``, the number P
#: of parts the triangles were split in; ``cells``, how many cells, from the first, are
#: listed (all C, or the cylinder's n m). Cell c's triangles are
#: ``entries[start[p C + c]:start[p C + c + 1]]`` for p = 0..P-1 in turn, in index order.
Listing = namedtuple("Listing", "start entries parts cells")


def list_triangles(vertices, indices, face_count, bins, grid, device, limit=MAX_LISTINGS_PER_CELL, scratch=None,
                   caps_apart=True):
    """The triangles of the grid's cells, a :class:`Listing` (:func:`cell_triangles` gathers
    them on the host). Where they would average more than ``limit`` per cell (None: no
    limit), only the cylinder's cells are listed if they average at most that and
    ``caps_apart``, leaving the caps to the BVH (long slivers of a flat cap triangulated rim
    to rim, or fan triangles with a corner on the axis, are listed in many cap cells each);
    else None. The arrays
    come from ``scratch`` (a :class:`Scratch`, its lock held by the caller) when given, and
    stay valid until its next use."""
    scratch = Scratch(device) if scratch is None else scratch
    lattice = scratch.get("lattice", len(vertices), wp.vec4d)
    codes = scratch.get("codes", len(vertices), wp.vec2i)

    def locate(index, a, b):
        launch(slices.lattice_coordinates, b - a, [vertices, bins, a], [lattice, codes], device)

    run_parts(slices.lattice_coordinates, cpu_parts(len(vertices), device, LATTICE_ITEMS), locate, device)
    cells = grid.vertex_count
    # On a fine grid over a coarse mesh the tallies, not the triangles, are the work.
    parts = cpu_parts(face_count, device, TRIANGLE_ITEMS + TALLY_ITEMS * 2 * cells / max(face_count, 1))
    counts = scratch.zeros("counts", cells * len(parts) + 1, wp.int32)
    listed = scratch.zeros("listed", len(parts), wp.int32)
    listed_faces = scratch.get("listed_faces", face_count, wp.int32)
    spans = scratch.get("spans", 2 * face_count, wp.vec4i)

    def count(index, a, b):
        launch(slices.count_triangles, b - a, [lattice, codes, indices, bins, a, index],
               [counts, listed, listed_faces, spans], device)

    run_parts(slices.count_triangles, parts, count, device)
    per_part = counts.numpy()[:-1].reshape(len(parts), cells)  # a view: edits reach the counts
    total = int(per_part.sum(dtype=np.int64))
    listed_cells = cells
    if limit is not None and total > limit * cells:
        listed_cells = grid.sections * grid.angles
        total = int(per_part[:, :listed_cells].sum(dtype=np.int64))
        if total > limit * listed_cells or not caps_apart:
            return None  # the listing is not worth it
        per_part[:, listed_cells:] = 0  # the caps are left out of the slots
    if total >= 2**31:
        return None  # int32 slots would overflow
    cursor = scratch.get("cursor", len(counts), wp.int32)
    wp.utils.array_scan(counts, cursor, inclusive=False)
    cell_start = scratch.get("cell_start", len(counts), wp.int32)
    wp.copy(cell_start, cursor)
    entries = scratch.get("entries", max(total, 1), wp.vec4i)
    lengths = listed.numpy()
    # Each part's listed triangles start where its range of triangles starts.
    fills = [(a, a + int(length)) for (a, _), length in zip(parts, lengths)]

    def fill(index, a, b):
        launch(slices.list_triangles, b - a,
               [listed_faces, spans, indices, bins, a, index, int(listed_cells == cells), cursor], [entries], device)

    worth = sum(int(length) for length in lengths) * LIST_ITEMS >= devices.MIN_ITEMS_PER_THREAD
    run_parts(slices.list_triangles, fills, fill, device, parallel=worth)
    return Listing(cell_start, entries, len(parts), listed_cells)


def cell_triangles(listing, cell_count):
    """Host copy of a :class:`Listing` of a grid of ``cell_count`` cells: a list of
    ``(k,) int32`` triangle indices per listed cell, in cell order."""
    start, faces = listing.start.numpy(), listing.entries.numpy()[:, 0]
    return [np.concatenate([faces[start[p * cell_count + c]:start[p * cell_count + c + 1]]
                            for p in range(listing.parts)])
            for c in range(listing.cells)]


def cell_launcher(axis_inputs, vertices, grid, listing, offset, last, out, device):
    """``launch_cells(start, stop)``: sample the half-lines of cells ``start..stop - 1`` from their
    triangles into ``out`` (the arrays of :meth:`morph.bvh.SurfaceBVH.sample_grid_on_device`)."""
    _, points, frames, angle_cos_sin, level_cos_sin = axis_inputs
    inputs = [points, frames, angle_cos_sin, level_cos_sin, vertices, listing.start, listing.entries,
              grid.sections, grid.angles, grid.cap_rings, listing.parts, float(offset), CROSSING_TOLERANCE,
              int(bool(last))]

    def launch_cells(a, b):
        launch(slices.sample_cells, b - a, [*inputs, a], list(out.values()), device)

    return launch_cells


def cap_vertex_ranges(grid):
    """The grid vertices of the two caps, rings and poles: ``[(start, stop), (start, stop)]``."""
    n, m, k = grid.sections, grid.angles, grid.cap_rings
    return [(0, 1 + k * m), (1 + (k + n) * m, grid.vertex_count)]


def cell_vertices(grid):
    """``(V,) int64``: the grid vertex of every cell, in the cell order of :mod:`kernels.slices`
    (cylinder rings, then each cap's rings from the cylinder side and its pole)."""
    n, m, k = grid.sections, grid.angles, grid.cap_rings
    j = np.arange(m)
    body = [grid.ring_vertex(k + i, j) for i in range(n)]
    start = [grid.ring_vertex(k - level, j) for level in range(1, k + 1)] + [[0]]
    end = [grid.ring_vertex(k + n - 1 + level, j) for level in range(1, k + 1)] + [[grid.vertex_count - 1]]
    return np.concatenate([np.ravel(r) for r in body + start + end]).astype(np.int64)
