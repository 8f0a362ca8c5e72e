"""Half-lines found ring by ring down a tree of the triangles (:mod:`kernels.fans`).

Every ring of the grid is a fan of half-lines from one point sweeping one surface (a
plane across the axis, a cone at a cap, a line at a pole). One CPU thread per ring walks
a tree of the mesh's triangles down the boxes that meet that surface near one of the
ring's angles, and tests the triangles there against the half-lines of their angles,
exactly, in float64, as the cells search does (:mod:`morph.cells`). It works on any axis,
straight or bent, where the cells need a straight one. It beats the descents of the
wide tree once a ring's half-lines are dense on the surface, with up to about one face
per four half-lines (:func:`worth_fans`), and beats the cells too on small meshes.

The tree is built once per mesh, in Warp kernels and a radix sort, on first use: 0.1 s
for 1.3M faces on the 2-core CPU, against 0.5 s for Warp's BVH. It keeps about 44 bytes
per triangle and 24 per vertex; a sampling's work arrays 40 bytes per half-line.
"""

import numpy as np
import warp as wp

from kernels import fans, slices
from kernels.fans import MORTON_BITS

from .cells import CROSSING_TOLERANCE, LATTICE_MARGIN
from .device import cpu_parts, launch, launch_items, run_parts

#: Triangles per leaf of the tree, about (between this and twice it): the boxes of a
#: leaf's few triangles are tested one by one, which is cheaper than one more level.
LEAF_SIZE = 4
#: Lengths, times the mesh's bounding-box diagonal, by which boxes and triangles are
#: taken to meet a fan's surface: far more than float64 rounding, far less than a triangle.
SURFACE_MARGIN = 1e-9
#: Items (:data:`morph.device.BVH_QUERY_ITEMS` to a BVH query) one fan stands for when
#: judging whether splitting the rings over CPU threads pays: a walk costs tens of queries.
FAN_ITEMS = 512
def tree_depth(face_count):
    """Levels below the root: the most leaves, a power of two, with at least
    :data:`LEAF_SIZE` triangles each (one leaf for fewer)."""
    depth = 0
    while (face_count >> (depth + 1)) >= LEAF_SIZE:
        depth += 1
    return depth


def build_tree(vertices, indices, box, device):
    """The :class:`kernels.fans.FanTree` of a mesh: its triangles in Morton order of their
    boxes' centres, in 2^D leaves of consecutive triangles (D from :func:`tree_depth`), each
    node's exact float64 box, and the vertices in Morton order too, so that the triangles
    of one leaf, and of neighbouring leaves, read nearby memory.

    ``vertices`` is a (N,) vec3d and ``indices`` a flat (3 F,) int32 Warp array on ``device``;
    ``box`` the vertices' bounding box ``(lo (3,), hi (3,))``.
    """
    face_count, vertex_count = len(indices) // 3, len(vertices)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in box)
    low = wp.vec3d(*lo)
    scale = wp.vec3d(*((2**MORTON_BITS - 1) / np.maximum(hi - lo, 1e-300)))
    # Sort keys and values need room for twice their count.
    codes = wp.empty(2 * face_count, dtype=wp.int32, device=device)
    order = wp.empty(2 * face_count, dtype=wp.int32, device=device)
    boxes = [wp.empty(face_count, dtype=wp.vec3d, device=device) for _ in range(2)]
    launch_items(fans.triangle_boxes, face_count, [vertices, indices, low, scale], [*boxes, codes, order], device)
    wp.utils.radix_sort_pairs(codes, order, face_count, end_bit=3 * MORTON_BITS)
    vertex_keys = wp.empty(2 * vertex_count, dtype=wp.int32, device=device)
    vertex_order = wp.empty(2 * vertex_count, dtype=wp.int32, device=device)
    launch_items(fans.vertex_codes, vertex_count, [vertices, low, scale], [vertex_keys, vertex_order], device)
    wp.utils.radix_sort_pairs(vertex_keys, vertex_order, vertex_count, end_bit=3 * MORTON_BITS)
    tree = fans.FanTree()
    tree.vertices = wp.empty(vertex_count, dtype=wp.vec3d, device=device)
    renumber = wp.empty(vertex_count, dtype=wp.int32, device=device)
    launch_items(fans.reorder_vertices, vertex_count, [vertices, vertex_order], [tree.vertices, renumber], device)
    depth = tree_depth(face_count)
    leaves, nodes = 2**depth, 2 ** (depth + 1) - 1
    tree.first_leaf = leaves - 1
    leaf_start = (np.arange(leaves + 1, dtype=np.int64) * face_count) >> depth
    tree.leaf_start = wp.array(leaf_start.astype(np.int32), dtype=wp.int32, device=device)
    node_low = wp.empty(nodes, dtype=wp.vec3d, device=device)
    node_high = wp.empty(nodes, dtype=wp.vec3d, device=device)
    tree.entries = wp.empty(face_count, dtype=wp.vec4i, device=device)
    launch_items(fans.leaf_boxes, leaves, [order, *boxes, indices, renumber, tree.leaf_start, tree.first_leaf],
            [node_low, node_high, tree.entries], device, items_per_unit=LEAF_SIZE)
    for level in range(depth - 1, -1, -1):  # each level up: the union of pairs
        launch_items(fans.parent_boxes, 2**level, [node_low, node_high], [], device, base=2**level - 1)
    tree.center = wp.empty(nodes, dtype=wp.vec3d, device=device)
    tree.half = wp.empty(nodes, dtype=wp.vec3d, device=device)
    tree.radius = wp.empty(nodes, dtype=wp.float64, device=device)
    launch_items(fans.node_spheres, nodes, [node_low, node_high], [tree.center, tree.half, tree.radius], device)
    return tree


#: Faces per half-line up to which fans beat the half-lines' own descents of the wide tree
#: (:mod:`morph.wide`, four half-lines at a time) on the CPU. Measured on this project's
#: benchmark meshes around a bent axis, 1k to 1.3M faces, 16 x 32 to 512 x 1024 (2-core
#: Xeon VM): at 0.1 faces per half-line the tree took 1.10 to 1.22 times the fans' time,
#: at 0.19 1.02 to 1.05, at 0.42 0.87 to 0.95, at 1.7 0.59 to 0.90.
MAX_FACES_PER_HALF_LINE = 0.25
#: Faces up to which fans beat the cells too around a straight axis, on every grid
#: measured: 1.3k and 5k faces (0.6 to 1.0 of the cells' time); at 20k the cells won on all
#: but the finest grid, and by more on larger meshes.
MAX_FACES_OVER_CELLS = 8192


def worth_fans(face_count, half_lines, device):
    """Whether fans beat a descent per half-line for this many faces and half-lines: on the CPU, with at
    most :data:`MAX_FACES_PER_HALF_LINE` faces per half-line (one thread per ring would
    leave a GPU idle)."""
    return not device.is_cuda and face_count <= MAX_FACES_PER_HALF_LINE * half_lines


def fan_count(grid):
    """Fans of a grid: its rings and its two poles."""
    return grid.sections + 2 * grid.cap_rings + 2


def fan_launcher(axis_inputs, tree, grid, diagonal, offset, last, out, scratch, device):
    """``launch_fans(start, stop)``: sample the half-lines of fans ``start..stop - 1`` into ``out``
    (the arrays of :meth:`morph.bvh.SurfaceBVH.sample_grid_on_device`), the work arrays
    from ``scratch`` (a :class:`morph.cells.Scratch`, its lock held by the caller)."""
    _, points, frames, angle_cos_sin, level_cos_sin = axis_inputs
    count = grid.vertex_count
    # Angles come from an approximation of atan2 (kernels.slices.azimuth).
    turn_margin = LATTICE_MARGIN + grid.angles / (2.0 * np.pi) * float(slices.ATAN_ERROR)
    inputs = [points, frames, angle_cos_sin, level_cos_sin, tree, grid.sections, grid.angles,
              grid.cap_rings, float(offset), CROSSING_TOLERANCE, SURFACE_MARGIN * diagonal, turn_margin,
              int(bool(last))]
    work = [scratch.get("fan_directions", count, wp.vec3d), scratch.get("fan_reach", count, wp.float64),
            scratch.get("fan_best", count, wp.int32), scratch.get("fan_slot", count, wp.int32)]

    def launch_fans(a, b):
        launch(fans.sample_fans, b - a, [*inputs, a], [*work, *out.values()], device)

    return launch_fans


def sample(axis_inputs, tree, grid, diagonal, offset, last, out, scratch, device):
    """Sample every half-line of ``grid`` by fans into ``out``, the rings split over the CPU threads."""
    launch_fans = fan_launcher(axis_inputs, tree, grid, diagonal, offset, last, out, scratch, device)
    run_parts(fans.sample_fans, cpu_parts(fan_count(grid), device, FAN_ITEMS), lambda index, a, b: launch_fans(a, b),
              device)
