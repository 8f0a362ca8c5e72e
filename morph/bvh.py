"""A Warp BVH over one input mesh, and the float64 work around its float32 queries.

Warp meshes hold float32 points. The BVH is built on the mesh moved to its bounding-box
centre (float32 is most precise near the origin); it only finds *which* triangle a ray or
a point meets. Positions, distances and barycentric coordinates are then recomputed in
float64 on that triangle, so results agree with an exact computation to float64 rounding
and move exactly with the input under rigid motions.
"""

import functools
import threading

import numpy as np
import warp as wp

from kernels import proximity, raycast, slices
from kernels.wide import sample_wide, sample_wide_packets

from . import cells, constants, fans, wide
from .device import BVH_QUERY_ITEMS, cpu_parts, launch, launch_split, resolve, run_parts
from .errors import InputError


#: How :meth:`SurfaceBVH.sample_grid` may find each half-line's triangle.
SAMPLING_METHODS = ("auto", "bvh", "cells", "fans", "wide")


class SurfaceBVH:
    """Warp BVH of a triangle mesh.

    On the CPU it also keeps the work arrays of the cells search (:mod:`morph.cells`)
    from one sampling to the next: up to about 40 bytes per vertex, 36 per triangle and
    65 per half-line of the largest grid sampled (on two threads), and, once sampled by
    fans (:mod:`morph.fans`), their tree (about 44 bytes per triangle and 24 per vertex)
    and 40 bytes per half-line, and once sampled down the wide tree (:mod:`morph.wide`),
    that tree (27 to 59 bytes per triangle and 24 per vertex); all freed with the BVH. Warp's BVH itself is
    built on first use (:attr:`mesh`).

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int
    device : Warp device or name, optional (None: CUDA when available, else CPU)
    """

    def __init__(self, vertices, faces, device=None):
        self.device = resolve(device)
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        lo, hi = self.box = bounding_box(self.vertices)
        self.center = 0.5 * (lo + hi)
        self.diagonal = float(np.linalg.norm(hi - lo))
        self.offset = constants.RAY_OFFSET * self.diagonal
        #: The flat (3 F,) int32 index buffer every kernel reads the triangles' corners from.
        self.indices = wp.array(self.faces.astype(np.int32).reshape(-1), dtype=wp.int32, device=self.device)
        # Float64 positions for the exact recomputation of hits on the device.
        self.vertices_f64 = wp.array(self.vertices, dtype=wp.vec3d, device=self.device)
        self.scratch = cells.Scratch(self.device)
        self._mesh = self._fan_tree = self._wide_tree = None
        self._tree_lock = threading.Lock()

    @property
    def mesh(self):
        """The Warp BVH mesh (``wp.Mesh``, float32 points relative to :attr:`center`), built on
        first use: on the CPU a sampling may need none (the cells, the fans and the wide
        tree search without it), and it takes 0.5 s to build on 1.3M faces."""
        with self._tree_lock:
            if self._mesh is None:
                points = wp.array((self.vertices - self.center).astype(np.float32), dtype=wp.vec3, device=self.device)
                self._mesh = wp.Mesh(points=points, indices=self.indices)
            return self._mesh

    def to_device(self, values, dtype):
        """Host float64 positions, moved to the BVH's frame, as a float32 Warp array."""
        return wp.array(np.ascontiguousarray(values, dtype=np.float32), dtype=dtype, device=self.device)

    def _grid_inputs(self, points, frames, grid):
        """The axis on the device, as the grid kernels take it after the BVH mesh's id
        ``(center, points, frames, angle cos/sin, level cos/sin)``, and the lattice
        ``(sections, angles, cap_rings, offset)``."""
        dev = self.device
        axis = [
            wp.vec3d(*self.center),
            wp.array(np.ascontiguousarray(points, dtype=np.float64), dtype=wp.vec3d, device=dev),
            wp.array(np.ascontiguousarray(frames, dtype=np.float64), dtype=wp.mat33d, device=dev),
            *_angle_tables(grid, dev.alias),
        ]
        return axis, [grid.sections, grid.angles, grid.cap_rings, self.offset]

    def sample_grid(self, points, frames, grid, last=False, method="auto"):
        """Sample every half-line of ``grid`` in one launch, one thread per half-line.

        ``points (n, 3)`` and ``frames (n, 3, 3)`` are the axis sections in world
        coordinates; the directions are built from the frames inside the kernel. With
        ``last`` each half-line keeps its last crossing of the surface instead of its first.
        ``method`` "bvh" casts every half-line against the BVH; "cells" tests each against
        the triangles listed in its grid cell (:mod:`morph.cells`; a straight axis, on the
        CPU only); "fans" searches ring by ring down a tree of the triangles
        (:mod:`morph.fans`; any axis, made for the CPU: one thread per ring); "wide" casts
        every half-line down a four-wide tree made for one CPU thread (:mod:`morph.wide`);
        "auto" (default) takes whichever is fastest here (:meth:`auto_method`).

        Returns a dict of numpy arrays over the V grid vertices: ``face (V,) int64`` (-1 for a
        miss), ``distance (V,)``, ``barycentric (V, 3)``, ``vertices (V, 3)``, ``local (V, 3)``
        and ``facing (V,)`` (positive where the half-line leaves the surface), all float64.
        """
        on_device = self.sample_grid_on_device(points, frames, grid, last, method)
        result = {name: array.numpy() for name, array in on_device.items()}
        result["face"] = result["face"].astype(np.int64)
        return result

    def outputs(self, count):
        """Empty arrays on the BVH's device for the samples of ``count`` grid vertices, as
        :meth:`sample_grid_on_device` returns them."""
        dev = self.device
        return {
            "face": wp.empty(count, dtype=wp.int32, device=dev),
            "distance": wp.empty(count, dtype=wp.float64, device=dev),
            "barycentric": wp.empty(count, dtype=wp.vec3d, device=dev),
            "vertices": wp.empty(count, dtype=wp.vec3d, device=dev),
            "local": wp.empty(count, dtype=wp.vec3d, device=dev),
            "facing": wp.empty(count, dtype=wp.float64, device=dev),
        }

    def sample_grid_on_device(self, points, frames, grid, last=False, method="auto"):
        """:meth:`sample_grid` with its results left on the BVH's device: a dict of Warp
        arrays (``face`` int32, the others float64 and vec3d), queued, not synchronised.

        Raises InputError for an unknown ``method``, "cells" on an axis that is not straight,
        or "wide" on a mesh too large for its tree.
        """
        if method not in SAMPLING_METHODS:
            raise InputError(f"sampling method must be one of {', '.join(SAMPLING_METHODS)}, got {method!r}")
        count = grid.vertex_count
        dev = self.device
        out = self.outputs(count)
        axis, lattice = self._grid_inputs(points, frames, grid)
        auto = method == "auto"
        if auto and not self._cells_first(grid):
            method = self._method_beside_cells(count)
        if method in ("auto", "cells"):
            # Cells run on the CPU, whose launches return when done: the scratch is free after.
            with self.scratch.lock:
                listing = self._listing(points, frames, grid, forced=not auto)
                if listing is not None:
                    launch_cells = cells.cell_launcher(axis, self.vertices_f64, grid, listing, self.offset, last,
                                                       out, dev)
                    run_parts(slices.sample_cells, cpu_parts(listing.cells, dev, cells.CELL_ITEMS),
                              lambda index, a, b: launch_cells(a, b), dev)
                    if listing.cells < count:  # the caps' half-lines go to a tree
                        caps = cells.cap_vertex_ranges(grid)
                        threads = len(cpu_parts(sum(b - a for a, b in caps), dev, BVH_QUERY_ITEMS))
                        pieces = max(1, threads // len(caps))  # each thread takes a piece of one cap
                        ranges = [(a + (b - a) * i // pieces, a + (b - a) * (i + 1) // pieces)
                                  for a, b in caps for i in range(pieces)]
                        self._cast(self._descent() if auto else "bvh", ranges, axis, lattice, last, out)
                    return out
            method = self._method_beside_cells(count)
        if method == "fans":
            return self._sample_fans(axis, grid, last, out)
        return self._cast(method, cpu_parts(count, dev, BVH_QUERY_ITEMS), axis, lattice, last, out)

    def _method_beside_cells(self, count):
        """What "auto" takes where the cells are not used, for ``count`` half-lines: the fans
        where they pay (:func:`morph.fans.worth_fans`), else on the CPU the wide tree, else
        the BVH."""
        return "fans" if fans.worth_fans(len(self.faces), count, self.device) else self._descent()

    def _descent(self):
        """How "auto" casts half-lines one by one: down the wide tree on the CPU (0.41 to 0.71
        of the BVH's time on the benchmark meshes, :mod:`morph.wide`), else down the BVH."""
        return "bvh" if self.device.is_cuda or not wide.fits(len(self.faces)) else "wide"

    def _cast(self, method, ranges, axis, lattice, last, out, alone=False):
        """Sample the grid vertices of ``ranges`` (``[(start, stop), ...]``, run at once on
        the CPU threads) one half-line at a time, down the wide tree (``method`` "wide"; on
        the CPU four at a time, unless ``alone``) or Warp's BVH ("bvh"), into ``out``; return it."""
        dev = self.device
        if method == "wide" and not (dev.is_cuda or alone):
            return self._cast_packets(ranges, axis, lattice, last, out)
        if method == "wide":
            tree = self.wide_tree()
            kernel, inputs = sample_wide, [tree, *axis[1:], *lattice[:3], float(self.offset),
                                           cells.CROSSING_TOLERANCE, int(bool(last))]
        else:
            kernel, inputs = raycast.sample_half_lines, [self.mesh.id, *axis, self.vertices_f64, self.indices,
                                                         *lattice, int(bool(last))]

        def launch_range(index, start, stop):
            launch(kernel, stop - start, [*inputs, start], list(out.values()), dev)

        run_parts(kernel, ranges, launch_range, dev)
        return out

    def _cast_packets(self, ranges, axis, lattice, last, out):
        """:meth:`_cast` down the wide tree on the CPU, four half-lines at a time: each range
        launches the packets that hold its vertices (:func:`morph.wide.packet_range`) and
        writes only its own."""
        dev, tree = self.device, self.wide_tree()
        sections, angles, cap_rings = lattice[:3]
        inputs = [tree, *axis[1:], sections, angles, cap_rings, float(self.offset), cells.CROSSING_TOLERANCE,
                  int(bool(last))]

        def launch_range(index, start, stop):
            first, count = wide.packet_range(sections, angles, cap_rings, start, stop)
            launch(sample_wide_packets, count, [*inputs, start, stop, first], list(out.values()), dev)

        run_parts(sample_wide_packets, ranges, launch_range, dev)
        return out

    def _cells_first(self, grid):
        """Whether "auto" tries cells first: where they beat the BVH and the fans both
        (:func:`morph.cells.worth_binning`, :data:`morph.fans.MAX_FACES_OVER_CELLS`)."""
        face_count = len(self.faces)
        return cells.worth_binning(face_count, grid, self.device) and face_count > fans.MAX_FACES_OVER_CELLS

    def auto_method(self, points, frames, grid):
        """The method "auto" takes for this axis and grid: "cells", "fans", "wide" or "bvh".
        Cells whose caps turn out dense when counted hand the caps' half-lines to the wide
        tree (the BVH on a GPU), or the whole grid to the fans where those pay on it."""
        if self._cells_first(grid) and cells.straight_bins(points, frames, grid, self.diagonal) is not None:
            return "cells"
        return self._method_beside_cells(grid.vertex_count)

    def _sample_fans(self, axis, grid, last, out):
        """Sample every half-line of ``grid`` by fans into ``out``; return it."""
        with self.scratch.lock:
            fans.sample(axis, self.fan_tree(), grid, self.diagonal, self.offset, last, out, self.scratch, self.device)
            if self.device.is_cuda:
                wp.synchronize_device(self.device)  # the work arrays are reused by the next sampling
        return out

    def fan_tree(self):
        """The tree of triangles the fans search walks (:func:`morph.fans.build_tree`), built on first use."""
        with self._tree_lock:
            if self._fan_tree is None:
                self._fan_tree = fans.build_tree(self.vertices_f64, self.indices, self.box, self.device)
            return self._fan_tree

    def wide_tree(self):
        """The four-wide tree half-lines descend one by one (:func:`morph.wide.build_tree`),
        built on first use."""
        with self._tree_lock:
            if self._wide_tree is None:
                self._wide_tree = wide.build_tree(self.vertices_f64, self.indices, self.box, self.device)
            return self._wide_tree

    def _listing(self, points, frames, grid, forced=False):
        """The grid's cells (:func:`morph.cells.list_triangles`) where the axis is straight
        and cells beat the BVH (or, ``forced``, wherever the axis is straight); None where
        they are not used and the fans or the BVH sample every half-line."""
        face_count = len(self.faces)
        if forced and self.device.is_cuda:
            # The counting passes rely on one CPU thread running its part of the triangles in order.
            raise InputError("sampling by cells runs on the CPU only; use method='bvh' or 'auto' on a GPU")
        if not (forced or cells.worth_binning(face_count, grid, self.device)):
            return None
        bins = cells.straight_bins(points, frames, grid, self.diagonal)
        if bins is None and forced:
            raise InputError("sampling by cells needs a straight axis with evenly spaced sections; use method='bvh'")
        if bins is None:
            return None
        # Where fans would take the whole grid, they beat cells that leave the caps to the BVH
        # (on the 100k-face gear at 256 x 512: 15 against 28 ms; its cap triangles fan out
        # from the axis, too many to a cap cell).
        caps_apart = forced or not fans.worth_fans(face_count, grid.vertex_count, self.device)
        listing = cells.list_triangles(self.vertices_f64, self.indices, face_count, bins, grid, self.device,
                                       scratch=self.scratch, caps_apart=caps_apart)
        if listing is None and forced:
            listing = cells.list_triangles(self.vertices_f64, self.indices, face_count, bins, grid,
                                           self.device, limit=None, scratch=self.scratch)
            if listing is None:
                raise InputError("the grid's cells would list over 2**31 triangles; use method='bvh'")
        return listing

    def crossings(self, points, frames, grid):
        """How many times each half-line of ``grid`` crosses the surface: ``(V,) int64``."""
        count = wp.empty(grid.vertex_count, dtype=wp.int32, device=self.device)
        axis, lattice = self._grid_inputs(points, frames, grid)
        wp.launch(raycast.count_crossings, dim=grid.vertex_count, inputs=[self.mesh.id, *axis, *lattice], outputs=[count],
                  device=self.device)
        return count.numpy().astype(np.int64)

    def cast(self, origins, directions):
        """First hits of rays ``origins (K, 3)``, unit ``directions (K, 3)``: ``face (K,) int64``, -1 = miss."""
        starts = self.to_device(origins - self.center, wp.vec3)
        return self.cast_on_device(starts, self.to_device(directions, wp.vec3)).numpy().astype(np.int64)

    def cast_on_device(self, starts, directions):
        """:meth:`cast` of rays already on the BVH's device, ``starts`` in the BVH's frame
        (:meth:`to_device` of ``origins - center``): an int32 Warp array, queued."""
        count = len(starts)
        face = wp.empty(count, dtype=wp.int32, device=self.device)

        def launch_range(a, b):
            launch(raycast.cast_rays, b - a, [self.mesh.id, starts[a:b], directions[a:b], self.offset], [face[a:b]],
                   self.device)

        launch_split(raycast.cast_rays, count, launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return face

    def closest_faces(self, points):
        """Index ``(K,) int64`` of the triangle nearest to each of ``points (K, 3)``."""
        count = len(points)
        face = wp.empty(count, dtype=wp.int32, device=self.device)
        queries = self.to_device(points - self.center, wp.vec3)

        def launch_range(a, b):
            launch(proximity.closest_faces, b - a, [self.mesh.id, queries[a:b], 1.0e30], [face[a:b]], self.device)

        launch_split(proximity.closest_faces, count, launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return face.numpy().astype(np.int64)

    def distances(self, points):
        """Float64 distance ``(K,)`` from each point to the surface."""
        points = np.asarray(points, dtype=np.float64)
        face = self.closest_faces(points)
        return point_triangle_distance(points, self.vertices[self.faces[face]])


@functools.lru_cache(maxsize=8)
def _angle_tables(grid, device):
    """``(cos, sin)`` of the grid's angles θ_j and of its cap levels' polar angles α_l, as
    ``wp.vec2d`` arrays on ``device`` (a name), shared by every sampling on the grid."""
    theta, alpha = grid.half_line_angles
    return tuple(wp.array(np.stack([np.cos(a), np.sin(a)], axis=1), dtype=wp.vec2d, device=device)
                 for a in (theta, alpha))


def bounding_box(points):
    """Lower and upper corners ``(3,), (3,)`` of ``points (K, 3)``, K >= 1.

    Reducing the transposed copy: numpy reduces a (K, 3) array along its first axis several
    times slower than three contiguous rows.
    """
    rows = np.ascontiguousarray(np.asarray(points).reshape(-1, 3).T)
    return rows.min(axis=1), rows.max(axis=1)


def ray_plane_distance(origins, directions, triangles):
    """Float64 distance ``(K,)`` along unit ``directions (K, 3)`` from ``origins (K, 3)`` to the
    planes of ``triangles (K, 3, 3)``."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(b - a, c - a)
    return np.einsum("ij,ij->i", normal, a - origins) / np.einsum("ij,ij->i", normal, directions)


def barycentric_of(points, a, b, c):
    """Barycentric weights ``(K, 3)`` of points in triangles ``a, b, c (K, 3)``, clipped to the
    triangle and renormalised (a float32 hit near an edge may land a hair outside)."""
    v0, v1, v2 = b - a, c - a, points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    denom = d00 * d11 - d01 * d01
    denom = np.where(denom == 0.0, 1.0, denom)
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    bary = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, 1.0)
    return bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)


def point_triangle_distance(points, triangles):
    """Exact float64 distance ``(K,)`` from ``points (K, 3)`` to ``triangles (K, 3, 3)``.

    The closest point is on the face, on one of its three edges, or at a corner: take the
    face's projection when it falls inside, else the best of the three edge segments.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(b - a, c - a)
    area2 = np.einsum("ij,ij->i", normal, normal)
    safe = np.where(area2 == 0.0, 1.0, area2)
    plane = np.einsum("ij,ij->i", points - a, normal) / safe
    proj = points - plane[:, None] * normal
    inside = area2 > 0.0
    for p, q in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(q - p, proj - p), normal) >= 0.0
    best = np.where(inside, np.linalg.norm(points - proj, axis=1), np.inf)
    for p, q in ((a, b), (b, c), (c, a)):
        best = np.minimum(best, _segment_distance(points, p, q))
    return best


def closest_point_barycentric(points, triangles):
    """Closest points on ``triangles (K, 3, 3)`` to ``points (K, 3)`` and their barycentric
    weights ``(K, 3)`` (Ericson, Real-Time Collision Detection, 5.1.5), float64."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, points - a
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = points - b, points - c
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0.0, vb / denom, 0.0)
        w = np.where(denom != 0.0, vc / denom, 0.0)
        weights = np.stack([1.0 - v - w, v, w], axis=1)  # inside the face
        t_ab = np.clip(d1 / (d1 - d3), 0.0, 1.0)
        t_ac = np.clip(d2 / (d2 - d6), 0.0, 1.0)
        t_bc = np.clip((d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0, 1.0)
    edge_ab = np.stack([1.0 - t_ab, t_ab, 0.0 * t_ab], axis=1)
    edge_ac = np.stack([1.0 - t_ac, 0.0 * t_ac, t_ac], axis=1)
    edge_bc = np.stack([0.0 * t_bc, 1.0 - t_bc, t_bc], axis=1)
    cases = [
        ((d1 <= 0) & (d2 <= 0), np.array([1.0, 0.0, 0.0])),
        ((d3 >= 0) & (d4 <= d3), np.array([0.0, 1.0, 0.0])),
        ((d6 >= 0) & (d5 <= d6), np.array([0.0, 0.0, 1.0])),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), edge_ab),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), edge_ac),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), edge_bc),
    ]
    done = np.zeros(len(points), dtype=bool)
    for mask, value in cases:
        pick = mask & ~done
        weights[pick] = value if value.ndim == 1 else value[pick]
        done |= pick
    weights = np.nan_to_num(weights)
    closest = np.einsum("kc,kcd->kd", weights, triangles)
    return closest, weights


def _segment_distance(points, p, q):
    seg = q - p
    length2 = np.einsum("ij,ij->i", seg, seg)
    s = np.einsum("ij,ij->i", points - p, seg) / np.where(length2 == 0.0, 1.0, length2)
    closest = p + np.clip(s, 0.0, 1.0)[:, None] * seg
    return np.linalg.norm(points - closest, axis=1)
