"""Half-lines cast down a four-wide tree of the triangles (:mod:`kernels.wide`), made for the CPU.

Each half-line descends a tree built once per mesh: a complete binary tree split at the
median of the longest side at every node, read two levels at a time, the four boxes of a
quad side by side in one cache line (a byte a side, in steps across the box of the quad's
node), and the one or two triangles of each leaf tested exactly in float64, on a copy of
the vertices in the order the leaves use them. On the CPU the half-lines descend it four
at a time, two angles on two rings (:func:`packet_range`), whose paths are mostly the same:
each box is read and tested once for all four, and on a deep tree the last subtrees a
packet enters are asked for whole, at once (:func:`kernels.wide.subtree_level`). On a GPU
each half-line descends alone.

The tree is built in Warp kernels on first use (:func:`build_tree`): a Morton sort, then
one median selection per node, level by level. It keeps 27 to 59 bytes per triangle and 24
per vertex, on the CPU in 2 MB pages where the system offers them
(:func:`morph.device.zeros`), since the descents read it at random.
"""

from __future__ import annotations

import threading

import numpy as np
import warp as wp

from kernels import wide, wide_build

from .. import constants
from ..device import BVH_QUERY_ITEMS, cpu_parts, launch, launch_items, launch_split, run_parts, zeros
from ..errors import InputError
from .base import GridHalfLines, Search

#: Levels below the root, at most: 2^25 leaves of one or two triangles, 64M faces (the
#: stack of :mod:`kernels.wide` holds three nodes per quad level).
MAX_DEPTH = 25
#: Length, times the mesh's bounding-box diagonal, by which every float32 box is widened:
#: far more than float32 rounding of coordinates and ray parameters (6e-8 of the diagonal),
#: so that a half-line that crosses a triangle always enters the boxes above it.
BOX_PAD = 1e-5
#: Items (:data:`morph.device.BVH_QUERY_ITEMS` to a BVH query of about a microsecond) one
#: node's median selection stands for per triangle under it, when splitting a level over
#: CPU threads: a few comparisons and swaps.
SELECT_ITEMS = 0.1


class WideSearch(Search):
    """Half-lines down the wide tree of the mesh (:func:`build_tree`, built on first use):
    on the CPU four at a time, split over every core; on a GPU one thread each.

    Raises InputError for a mesh too large for the tree (:func:`fits`)."""

    name = "wide"

    def __init__(self, surface):
        super().__init__(surface)
        if not fits(len(surface.faces)):
            raise InputError(f"the wide tree takes at most {2 ** (MAX_DEPTH + 1) - 1} faces, "
                             f"got {len(surface.faces)}; use method='bvh'")
        self._tree = None
        self._lock = threading.Lock()

    @property
    def tree(self) -> wide.WideTree:
        """The mesh's :class:`kernels.wide.WideTree`, built on first use."""
        with self._lock:
            if self._tree is None:
                s = self.surface
                self._tree = build_tree(s.vertices_f64, s.indices, s.box, s.device)
            return self._tree

    def _cast(self, half_lines: GridHalfLines, count: int, last: bool, out: dict[str, wp.array]) -> None:
        device = self.surface.device
        self.cast_ranges(half_lines, cpu_parts(count, device, BVH_QUERY_ITEMS), last, out,
                         packets=not device.is_cuda)

    def cast_ranges(self, half_lines: GridHalfLines, ranges: list[tuple[int, int]], last: bool,
                    out: dict[str, wp.array], packets: bool = True) -> None:
        """Sample the grid vertices of ``ranges`` (``[(start, stop), ...]``, run at once on the
        CPU threads) into ``out``, leaving the others as they are: four half-lines at a time
        where ``packets``, each alone otherwise (both find the same triangles)."""
        device, tree = self.surface.device, self.tree
        inputs = [tree, *half_lines, float(self.surface.offset), constants.CROSSING_TOLERANCE, int(bool(last))]
        outputs = list(out.values())
        sections, angles, cap_rings = half_lines[-3:]

        def launch_packets(index, start, stop):
            first, count = packet_range(sections, angles, cap_rings, start, stop)
            launch(wide.sample_wide_packets, count, [*inputs, start, stop, first], outputs, device)

        def launch_alone(index, start, stop):
            launch(wide.sample_wide, stop - start, [*inputs, start], outputs, device)

        kernel = wide.sample_wide_packets if packets else wide.sample_wide
        run_parts(kernel, ranges, launch_packets if packets else launch_alone, device)


def fits(face_count):
    """Whether a mesh of ``face_count`` triangles has a wide tree (at most 2^(MAX_DEPTH + 1) - 1)."""
    return tree_depth(face_count) <= MAX_DEPTH


def tree_depth(face_count):
    """Levels below the root: the most leaves, a power of two, with a triangle each at least."""
    return max(int(face_count).bit_length() - 1, 0)


def leaf_slots(face_count, depth):
    """``(2^depth + 1,)`` int64: leaf l holds entries ``[slots[l], slots[l + 1])``, the
    triangles split evenly, ``(l F) >> depth`` (the descent computes the same)."""
    return (np.arange(2**depth + 1, dtype=np.int64) * face_count) >> depth


def packet_count(sections, angles, cap_rings):
    """Packets of four half-lines the vertices of a grid fall in (:func:`kernels.wide.packet_vertex`):
    one per pole and one per two rings and two angles."""
    rings = sections + 2 * cap_rings
    return ((rings + 1) // 2) * ((angles + 1) // 2) + 2


def packet_range(sections, angles, cap_rings, start, stop):
    """``(first, count)``: the packets that hold the grid vertices ``start .. stop - 1``, with
    others of their rings (the kernel leaves those out)."""
    count = packet_count(sections, angles, cap_rings)
    if stop <= start:
        return 0, 0
    pairs = (angles + 1) // 2
    vertex_count = angles * (sections + 2 * cap_rings) + 2
    first = 0 if start == 0 else 1 + ((start - 1) // angles // 2) * pairs
    # past the ring pair of the last vertex (the start pole: packet 0 alone)
    end = count if stop == vertex_count else 1 if stop == 1 else 1 + ((stop - 2) // angles // 2 + 1) * pairs
    return first, end - first


def quad_count(depth):
    """Quads of a tree of ``depth`` levels: one per node at each even level above the leaves."""
    return sum(2**level for level in range(0, depth, 2))


def quad_boxes(tree):
    """The boxes of every quad as the descent reads them: ``(Q, 2, 3, 4)`` float32, per quad
    the low then high corners (x, y, z) of its four boxes, relative to the tree's centre
    (an empty box's low corner lies above its high one)."""
    quads = tree.quads.numpy()
    sides = quads["sides"][:, :24].reshape(-1, 3, 2, 4).transpose(0, 2, 1, 3).astype(np.float32)
    return quads["base"][:, None, :, None] + sides * quads["step"][:, None, :, None]


def build_tree(vertices, indices, box, device):
    """The :class:`kernels.wide.WideTree` of a mesh.

    ``vertices`` is the mesh's (N,) vec3d and ``indices`` its flat (3 F,) int32 Warp array
    on ``device`` (the tree keeps a copy of the vertices); ``box`` the vertices' bounding box
    ``(lo (3,), hi (3,))``; the mesh :func:`fits`.
    """
    face_count = len(indices) // 3
    depth = tree_depth(face_count)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in box)
    center = 0.5 * (lo + hi)
    # Morton order first: the selections then move triangles only a little, and the
    # leaves of one quad read nearby memory.
    scale = wp.vec3d(*((2**wide_build.MORTON_BITS - 1) / np.maximum(hi - lo, 1e-300)))
    codes = wp.empty(2 * face_count, dtype=wp.int32, device=device)
    order = wp.empty(2 * face_count, dtype=wp.int32, device=device)
    low, high = (wp.empty(face_count, dtype=wp.vec3d, device=device) for _ in range(2))
    launch_items(wide_build.triangle_boxes, face_count, [vertices, indices, wp.vec3d(*lo), scale],
            [low, high, codes, order], device)
    wp.utils.radix_sort_pairs(codes, order, face_count, end_bit=3 * wide_build.MORTON_BITS)
    order = order[:face_count]
    centres = wp.empty(face_count, dtype=wp.vec3f, device=device)
    launch_items(wide_build.gather_centres, face_count, [low, high, order], [centres], device)
    for level in range(depth):
        _split_level(centres, order, face_count, level, device)
    tree = wide.WideTree()
    tree.center = wp.vec3d(*center)
    tree.depth = depth
    leaves, nodes = 2**depth, 2 ** (depth + 1) - 1
    leaf_start = wp.array(leaf_slots(face_count, depth).astype(np.int32), dtype=wp.int32, device=device)
    node_low = wp.empty(nodes, dtype=wp.vec3d, device=device)
    node_high = wp.empty(nodes, dtype=wp.vec3d, device=device)
    tree.entries = zeros(face_count, wp.vec4i, device)
    tree.vertices, renumber, first_keys = _leaf_ordered_vertices(vertices, indices, order, device)
    launch_items(wide_build.leaf_boxes, leaves, [order, low, high, indices, renumber, leaf_start, leaves - 1],
                 [node_low, node_high, tree.entries], device)
    for level in range(depth - 1, -1, -1):
        launch_items(wide_build.parent_boxes, 2**level, [node_low, node_high], [], device, base=2**level - 1)
    tree.quads = zeros(max(quad_count(depth), 1), wide.Quad, device)
    pad = BOX_PAD * float(np.linalg.norm(hi - lo))
    for level in range(0, depth, 2):
        launch_items(wide_build.pack_quads, 2**level, [node_low, node_high, tree.center, pad, depth, level],
                     [tree.quads], device)
    subtree = wide.subtree_level(depth)
    if subtree >= 0:
        launch_items(wide_build.write_first_vertices, 2 ** (subtree - 2),
                     [first_keys, len(tree.vertices), face_count, depth, subtree], [tree.quads], device)
    return tree


def _leaf_ordered_vertices(vertices, indices, order, device):
    """A copy of the mesh's vertices in the order the leaves first use them, each old
    index's new one, and each new vertex's first use, ``3 slot + corner`` (2^31 - 1 for an
    unused vertex), ascending: ``(vertices (N,) vec3d, renumber (N,) int32, first (2 N,)
    int32)``, the first N of ``first`` meaningful. A leaf's corners then lie side by side,
    mostly in one or two cache lines."""
    face_count, vertex_count = len(order), len(vertices)
    keys = wp.full(2 * vertex_count, 2**31 - 1, dtype=wp.int32, device=device)  # unused vertices: last
    # One launch, not split over CPU threads: the minima are taken by atomics.
    wp.launch(wide_build.first_use, dim=face_count, inputs=[order, indices], outputs=[keys], device=device)
    vertex_order = wp.array(np.arange(2 * vertex_count, dtype=np.int32), device=device)  # sorted: the first half
    wp.utils.radix_sort_pairs(keys, vertex_order, vertex_count)
    copy = zeros(vertex_count, wp.vec3d, device)
    renumber = wp.empty(vertex_count, dtype=wp.int32, device=device)
    launch_items(wide_build.reorder_vertices, vertex_count, [vertices, vertex_order], [copy, renumber], device)
    return copy, renumber, keys


def _split_level(centres, order, face_count, level, device):
    """Every node of ``level`` split at its median, the nodes shared out over CPU threads."""
    nodes = 2**level

    def launch_range(a, b):
        launch(wide_build.split_level, b - a, [centres, order, face_count, level, a], device=device)

    launch_split(wide_build.split_level, nodes, launch_range, device,
                 items_per_unit=SELECT_ITEMS * face_count / nodes)
