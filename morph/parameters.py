"""Locating points in the sampling's parameter space (paper, section 3.1: features are
"localized w.r.t. the parametrization induced by the axis").

The three sheets share one lattice: a *ring coordinate* ρ and the angle θ. Ring r of the
grid (DESIGN.md vertex order) sits at ρ = r, the start pole at ρ = -1 and the end pole at
ρ = rings; on the cylinder ρ = k + s with s the section index, on the caps the polar
angle α maps linearly onto ρ between the rings α_l. A grid vertex's *deformation zone* is
the cell ``|ρ - r| <= 1/2``, ``|θ - θ_j| <= π/m`` (the poles: ``ρ < -1/2`` and
``ρ > rings - 1/2``).

A point is located through the plain sampled mesh, which realises this parametrization: the
ray from the point's closest point on the axis through the point meets the sampled mesh in
one grid triangle, and the barycentric weights of that hit interpolate the corners'
lattice coordinates. So sampling vertices map exactly to their own (r, θ_j) (the ray
through a vertex meets the mesh there), θ is exact for a straight axis (the ray stays in
the normal plane), the map is continuous across the θ seam, the cap/cylinder rings and the
poles, and it stays well defined where the normal planes of a curved, discretised axis
cross inside the object, where a purely axis-based rule is ambiguous.

The ray is not cast against a BVH of the sampled mesh: the axis parametrization says near
which ring and angle it must meet the net, and a Warp kernel tests the quads of a small
window around that cell (:mod:`kernels.lattice`). Only rays the window does not settle
fall back to a BVH, built the first time one is needed.
"""

import functools

import numpy as np
import warp as wp

from kernels import lattice, proximity

from . import constants
from .search import SurfaceBVH, barycentric_of, bounding_box, closest_point_barycentric, ray_plane_distance
from .device import BVH_QUERY_ITEMS, launch, launch_split, resolve

#: Points within this many cells of a zone boundary go to the upper zone, so that a
#: feature lying exactly on a boundary (common on CAD models) is assigned consistently.
BOUNDARY_BIAS = 1e-9
#: Half-widths, in rings and angles, of the windows of quads searched around a ray's
#: guessed cell, tried in turn on the rays the previous one did not settle (0: only the
#: quad the guess falls in): the guess from the axis is within a fraction of a cell of the
#: sampled mesh's own realisation except near the poles and where the axis bends.
LATTICE_WINDOWS = (0, 1, 4)


@functools.lru_cache(maxsize=8)
def corner_lattice(grid):
    """``(F, 3, 2)`` (ρ, θ in angle cells) of the corners of each triangle of ``grid.faces``,
    θ unwrapped per triangle (read-only, shared by every map on the grid)."""
    faces = grid.faces
    ring = grid.vertex_ring[faces].astype(np.float64)
    cell = grid.vertex_angle[faces].astype(np.float64)
    on_ring = (ring >= 0) & (ring < grid.rings)
    # Across the θ seam a triangle has corners at m-1 and 0: lift the 0s to m.
    top = np.where(on_ring, cell, -np.inf).max(axis=1, keepdims=True)
    cell = np.where(on_ring & (top - cell > grid.angles / 2), cell + grid.angles, cell)
    # A pole has no angle: give it the mean of its triangle's other corners.
    ring_mean = np.where(on_ring, cell, 0.0).sum(axis=1, keepdims=True) / np.maximum(on_ring.sum(1, keepdims=True), 1)
    cell = np.where(on_ring, cell, ring_mean)
    out = np.stack([ring, cell], axis=2)
    out.flags.writeable = False
    return out


class ParameterMap:
    """Maps 3D points to lattice coordinates (ρ, θ) and to the grid vertex whose zone holds them.

    Parameters
    ----------
    vertices : (V, 3) float64, the plain (unadjusted) sampling vertices
    axis_points : (n, 3) float64 and axis_frames : (n, 3, 3) float64, the sections the rays
        start from and their frames
    grid : Grid
    device : Warp device of the searches
    """

    def __init__(self, vertices, axis_points, axis_frames, grid, device=None):
        self.grid = grid
        self.device = resolve(device)
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.axis_points = np.asarray(axis_points, dtype=np.float64)
        self.faces = grid.faces
        self.corners = corner_lattice(grid)
        lo, hi = bounding_box(self.vertices)
        self.diagonal = float(np.linalg.norm(hi - lo))
        dev = self.device
        self._axis = polyline_blocks(self.axis_points, dev)
        self._lattice = [
            wp.array(np.ascontiguousarray(axis_frames, dtype=np.float64), dtype=wp.mat33d, device=dev),
            wp.array(self.vertices, dtype=wp.vec3d, device=dev),
            grid.sections, grid.angles, grid.cap_rings,
        ]
        self._offset = constants.RAY_OFFSET * self.diagonal
        self._bvh = None

    @property
    def bvh(self):
        """A BVH of the sampled mesh, built on first use: the global search for rays the
        lattice windows do not settle."""
        if self._bvh is None:
            self._bvh = SurfaceBVH(self.vertices, self.faces, self.device)
        return self._bvh

    def feet(self, p):
        """The rays' origins for points ``p (K, 3)``: their closest points on the axis and
        those points' coordinates along it, ``(foot (K, 3), coordinate (K,))``."""
        return closest_on_polyline(p, self.axis_points, self.device, coordinate=True)

    def search(self, p, foot=None):
        """Where the ray from each point's foot through it meets the sampled mesh.

        Returns ``face (K,) int64`` (-1 where none does: a point on the axis, or a sampled
        mesh that does not enclose it), the hit's lattice coordinates ``(K, 2)`` (ρ, θ in
        angle cells, not wrapped) and its zone ``(K,) int64``. ``foot``, as :meth:`feet`
        gives it, defaults to the points' own.
        """
        p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
        face, at, zone, foot, coordinate = self._search_in_window(p, foot, LATTICE_WINDOWS[0])
        unsettled = np.flatnonzero(face < 0)
        for window in LATTICE_WINDOWS[1:]:
            if not len(unsettled):
                return face, at, zone
            found = self._search_in_window(p[unsettled], (foot[unsettled], coordinate[unsettled]), window)
            face[unsettled], at[unsettled], zone[unsettled] = found[:3]
            unsettled = unsettled[face[unsettled] < 0]
        if len(unsettled):
            # Rays no window settled (a strongly curved axis, a folded sampling): search globally.
            face[unsettled], at[unsettled] = self._cast_globally(p[unsettled], foot[unsettled])
            zone[unsettled] = self._zone_of(at[unsettled])
        return face, at, zone

    def _search_in_window(self, p, foot, window):
        """:meth:`search` through the quads within ``window`` rings and angles of each guess,
        in one Warp launch that also finds the feet when ``foot`` is None; returns ``(face,
        at, zone, foot, coordinate)``."""
        dev, count = self.device, len(p)
        given = foot is not None
        foot, coordinate = foot if given else (np.zeros((0, 3)), np.zeros(0))
        inputs = [wp.array(p, dtype=wp.vec3d, device=dev),
                  wp.array(np.ascontiguousarray(foot, dtype=np.float64), dtype=wp.vec3d, device=dev),
                  wp.array(np.ascontiguousarray(coordinate, dtype=np.float64), dtype=wp.float64, device=dev)]
        out = [wp.empty(count, dtype=dtype, device=dev)
               for dtype in (wp.int32, wp.vec2d, wp.int32, wp.vec3d, wp.float64)]
        fixed = [*self._axis, *self._lattice, window, self._offset, BOUNDARY_BIAS]

        def launch_range(a, b):
            sliced = [x[a:b] if given or k == 0 else x for k, x in enumerate(inputs)]
            launch(lattice.lattice_ray_hits, b - a, [*sliced, int(given), *fixed], [x[a:b] for x in out], dev)

        queries = BVH_QUERY_ITEMS * max(window, 1) ** 2  # the work of one point, in items
        launch_split(lattice.lattice_ray_hits, count, launch_range, dev, items_per_unit=queries)
        face, at, zone, foot, coordinate = (x.numpy() for x in out)
        return face.astype(np.int64), at, zone.astype(np.int64), foot, coordinate

    def crossings(self, start, step, t_out, t_in, zone, foot, iterations):
        """Where segments ``start + t step`` (``(K, 3)`` each) enter the zone of grid vertex
        ``zone (K,)`` between ``t_out`` (outside) and ``t_in`` (inside), ``(K,)`` each: the
        inside end of the bracket after ``iterations`` steps of regula falsi, every ray from
        ``foot`` (``(foot (K, 3), coordinate (K,))`` as :meth:`feet` gives it), in one Warp
        launch. Returns ``(t (K,), settled (K,) bool)``; where a ray was not settled by the
        quads around its guess, ``settled`` is False and ``t`` is to be found otherwise."""
        dev, count = self.device, len(start)
        g = self.grid
        arrays = [(start, wp.vec3d), (step, wp.vec3d), (t_out, wp.float64), (t_in, wp.float64),
                  (g.vertex_ring[zone], wp.int32), (g.vertex_angle[zone], wp.int32), (foot[0], wp.vec3d),
                  (foot[1], wp.float64)]
        dtypes = {wp.vec3d: np.float64, wp.float64: np.float64, wp.int32: np.int32}
        inputs = [wp.array(np.ascontiguousarray(x, dtype=dtypes[t]), dtype=t, device=dev) for x, t in arrays]
        out_t = wp.empty(count, dtype=wp.float64, device=dev)
        settled = wp.empty(count, dtype=wp.int32, device=dev)
        fixed = [*self._lattice, self._offset, int(iterations)]

        def launch_range(a, b):
            launch(lattice.zone_crossings, b - a, [*(x[a:b] for x in inputs), *fixed], [out_t[a:b], settled[a:b]], dev)

        launch_split(lattice.zone_crossings, count, launch_range, dev, items_per_unit=BVH_QUERY_ITEMS * (iterations + 2))
        return out_t.numpy(), settled.numpy() == 1

    def _cast_globally(self, p, foot):
        """The ray search through a BVH of the whole sampled mesh: ``(face, at)`` as in
        :meth:`search`."""
        ray = p - foot
        length = np.linalg.norm(ray, axis=1)
        ok = length > 1e-12 * self.diagonal
        direction = ray / np.where(ok, length, 1.0)[:, None]
        face = np.where(ok, self.bvh.cast(foot, direction), -1)
        at = np.zeros((len(p), 2))
        hit = face >= 0
        if np.any(hit):
            tri = self.vertices[self.faces[face[hit]]]
            dist = ray_plane_distance(foot[hit], direction[hit], tri)
            weights = barycentric_of(foot[hit] + dist[:, None] * direction[hit], tri[:, 0], tri[:, 1], tri[:, 2])
            at[hit] = np.einsum("kc,kcl->kl", weights, self.corners[face[hit]])
        return face, at

    def _lattice_of(self, p, foot=None):
        """``(K, 2)`` lattice coordinates and ``(K,)`` zones of points: :meth:`search`, with
        the points it finds no ray hit for located at their closest point on the sampled mesh."""
        p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
        face, at, zone = self.search(p, foot)
        missed = np.flatnonzero(face < 0)
        if len(missed):  # on the axis, or a sampled mesh that does not enclose it
            near = self.bvh.closest_faces(p[missed])
            weights = closest_point_barycentric(p[missed], self.vertices[self.faces[near]])[1]
            at[missed] = np.einsum("kc,kcl->kl", weights, self.corners[near])
            zone[missed] = self._zone_of(at[missed])
        return at, zone

    def _zone_of(self, at):
        """Zones ``(K,)`` of lattice coordinates ``(K, 2)``, as the kernel rounds them."""
        return self.vertex_of(*self.cells(at[:, 0], self._theta(at)))

    def _theta(self, at):
        return np.mod(at[:, 1], self.grid.angles) * (2.0 * np.pi / self.grid.angles)

    def locate(self, p, foot=None, zone=False):
        """``(rho (K,), theta (K,))`` of points ``p (K, 3)``; θ in radians, in [0, 2π); with
        ``zone``, also the grid vertex ``(K,) int64`` whose zone holds each.

        ``foot``, the rays' origins as :meth:`feet` gives them, defaults to the points' own; a
        search that locates many nearby points can pass one it computed once.
        """
        at, zones = self._lattice_of(p, foot)
        located = at[:, 0], self._theta(at)
        return (*located, zones) if zone else located

    def cells(self, rho, theta):
        """Integer lattice cells ``(ring (K,), angle (K,))``: ring -1 / ``rings`` are the poles
        (their angle is 0)."""
        return lattice_cells(self.grid, rho, theta)

    def zone(self, p, foot=None):
        """Grid vertex ``(K,) int64`` whose deformation zone holds each point of ``p (K, 3)``."""
        return self._lattice_of(p, foot)[1]

    def vertex_of(self, ring, angle):
        """Grid vertex index of lattice cells (poles included)."""
        return lattice_vertex(self.grid, ring, angle)


def lattice_cells(grid, rho, theta):
    """Integer lattice cells ``(ring (K,), angle (K,))`` of ``grid`` holding (ρ, θ radians):
    ring -1 / ``rings`` are the poles (their angle is 0)."""
    ring = np.floor(np.asarray(rho) + 0.5 + BOUNDARY_BIAS).astype(np.int64)
    ring = np.clip(ring, -1, grid.rings)
    angle = np.mod(np.floor(np.asarray(theta) * grid.angles / (2.0 * np.pi) + 0.5 + BOUNDARY_BIAS), grid.angles)
    angle = np.where((ring < 0) | (ring >= grid.rings), 0, angle).astype(np.int64)
    return ring, angle


def lattice_vertex(grid, ring, angle):
    """Grid vertex index of lattice cells ``(ring, angle)`` (poles included)."""
    return np.where(ring < 0, 0, np.where(ring >= grid.rings, grid.vertex_count - 1, 1 + ring * grid.angles + angle))


#: Axis segments per bounding box in the closest-point search.
AXIS_BLOCK = 16


def polyline_blocks(points, device):
    """A polyline ``(n, 3)`` on the device for :func:`kernels.proximity.polyline_foot`:
    ``(points, block size, block lower corners, block upper corners, 1 / |segment|²)``."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    segments = len(points) - 1
    blocks = -(-segments // AXIS_BLOCK)
    first = np.arange(blocks) * AXIS_BLOCK
    last = np.minimum(first + AXIS_BLOCK, segments)  # index of each block's last point
    lower = np.array([points[a:b + 1].min(axis=0) for a, b in zip(first, last)])
    upper = np.array([points[a:b + 1].max(axis=0) for a, b in zip(first, last)])
    step = np.diff(points, axis=0)
    inverse = 1.0 / np.einsum("sd,sd->s", step, step)  # an Axis has no zero-length segment
    return [wp.array(points, dtype=wp.vec3d, device=device), AXIS_BLOCK,
            wp.array(lower, dtype=wp.vec3d, device=device), wp.array(upper, dtype=wp.vec3d, device=device),
            wp.array(inverse, dtype=wp.float64, device=device)]


def closest_on_polyline(p, points, device=None, coordinate=False, blocks=None):
    """Closest points ``(K, 3)`` on the polyline ``points (n, 3)`` to ``p (K, 3)`` (one Warp
    thread per point, float64; segments pruned by blocks of AXIS_BLOCK with bounding boxes).

    With ``coordinate``, also their coordinates ``(K,)`` along the polyline, in [0, n - 1]:
    ``s + u`` for the point at parameter u of segment s. ``blocks``: the polyline's
    :func:`polyline_blocks` on ``device``, where a caller searching it often keeps them.
    """
    device = resolve(device)
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
    out = wp.empty(len(p), dtype=wp.vec3d, device=device)
    along = wp.empty(len(p), dtype=wp.float64, device=device)
    queries = wp.array(p, dtype=wp.vec3d, device=device)
    inputs = polyline_blocks(points, device) if blocks is None else blocks

    def launch_range(a, b):
        launch(proximity.closest_on_polyline, b - a, [queries[a:b], *inputs], [out[a:b], along[a:b]], device)

    launch_split(proximity.closest_on_polyline, len(p), launch_range, device, items_per_unit=AXIS_BLOCK)
    foot = out.numpy().reshape(-1, 3)
    return (foot, along.numpy()) if coordinate else foot


def neighbours(grid, a, b):
    """``(kind (K,) int8)`` of vertex pairs: 0 same, 1 grid edge, 2 quad diagonal, 3 neither."""
    ra, rb = grid.vertex_ring[a], grid.vertex_ring[b]
    ja, jb = grid.vertex_angle[a], grid.vertex_angle[b]
    dj = np.abs(ja - jb)
    dj = np.minimum(dj, grid.angles - dj)
    dr = np.abs(ra - rb)
    pole = (ra < 0) | (ra >= grid.rings) | (rb < 0) | (rb >= grid.rings)
    kind = np.full(len(ra), 3, dtype=np.int8)
    kind[(dr == 1) & pole] = 1
    kind[~pole & (((dr == 1) & (dj == 0)) | ((dr == 0) & (dj == 1)))] = 1
    kind[~pole & (dr == 1) & (dj == 1)] = 2
    kind[a == b] = 0
    return kind


def diagonal_of(grid, a, b):
    """For diagonal-neighbour vertex pairs: the quad index ``(K,)`` and which diagonal
    ``(K,) int8``: 1 is ``(r,j)–(r+1,j+1)``, 2 is ``(r,j+1)–(r+1,j)``."""
    ra, rb = grid.vertex_ring[a], grid.vertex_ring[b]
    ja, jb = grid.vertex_angle[a], grid.vertex_angle[b]
    swap = ra > rb
    ra, rb = np.where(swap, rb, ra), np.where(swap, ra, rb)
    ja, jb = np.where(swap, jb, ja), np.where(swap, ja, jb)
    m = grid.angles
    rising = np.mod(jb - ja, m) == 1  # the upper vertex is one angle further: (r,j)–(r+1,j+1)
    low_j = np.where(rising, ja, jb)
    return ra * m + low_j, np.where(rising, 1, 2).astype(np.int8)
