"""One input mesh on a Warp device, the searches of its half-lines, and its ray and
closest-point queries.

Warp meshes hold float32 points. Warp's BVH is built on the mesh moved to its bounding-box
centre (float32 is most precise near the origin); it only finds *which* triangle a ray or
a point meets. Positions, distances and barycentric coordinates are then recomputed in
float64 on that triangle, so results agree with an exact computation to float64 rounding
and move exactly with the input under rigid motions.
"""

from __future__ import annotations

import threading

import numpy as np
import warp as wp

from kernels import proximity, raycast

from .. import constants
from ..device import BVH_QUERY_ITEMS, launch, launch_split, resolve
from ..errors import InputError
from ..io import MeshMemo
from . import wide
from .base import Search, grid_half_lines
from .bvh import BVHSearch
from .geometry import bounding_box

#: How :func:`morph.sample` may search the half-lines: "auto" picks "wide" on the CPU and
#: "bvh" on a GPU (and for a mesh too large for the wide tree).
METHODS = ("auto", "bvh", "wide")
_SEARCHES = {"bvh": BVHSearch, "wide": wide.WideSearch}


#: The SurfaceBVHs :meth:`SurfaceBVH.of` shares, per mesh and device.
_shared = MeshMemo()


class SurfaceBVH:
    """A triangle mesh on a Warp device, with its searches built on first use.

    Warp's BVH (:attr:`mesh`) and the wide tree (:meth:`search` ``("wide")``) are each built
    the first time a query needs them: on the CPU a sampling needs only the tree.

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
        #: Every half-line and ray starts this far past its origin (:data:`morph.constants.RAY_OFFSET`).
        self.offset = constants.RAY_OFFSET * self.diagonal
        #: The flat (3 F,) int32 index buffer every kernel reads the triangles' corners from.
        self.indices = wp.array(self.faces.astype(np.int32).reshape(-1), dtype=wp.int32, device=self.device)
        #: Float64 positions, for the exact recomputation of hits on the device.
        self.vertices_f64 = wp.array(self.vertices, dtype=wp.vec3d, device=self.device)
        #: Closest-point queries run on the mesh scaled by this power of two to a diagonal of
        #: about 1 (Warp's point queries lose their faces far from that: at 1e-12 and 1e20 they
        #: found none); a power of two scales float32 coordinates exactly.
        self.unit = float(2.0 ** -np.round(np.log2(self.diagonal))) if self.diagonal > 0.0 else 1.0
        self._mesh = None
        self._unit_mesh = None
        self._searches = {}
        self._lock = threading.Lock()

    @classmethod
    def of(cls, mesh, device=None) -> SurfaceBVH:
        """The SurfaceBVH of the ``trimesh.Trimesh`` ``mesh`` on ``device``, made once and
        shared while the mesh lives unchanged: matching, sampling and the report of one
        object then build its trees once (each build of a 100k-face mesh's BVH costs tens of
        milliseconds) rather than once per step."""
        device = resolve(device)
        bvh = _shared.get(mesh, device.alias)
        return bvh if bvh is not None else _shared.put(mesh, cls(mesh.vertices, mesh.faces, device), device.alias)

    @property
    def mesh(self) -> wp.Mesh:
        """Warp's BVH mesh (float32 points relative to :attr:`center`), built on first use."""
        with self._lock:
            if self._mesh is None:
                points = wp.array((self.vertices - self.center).astype(np.float32), dtype=wp.vec3, device=self.device)
                self._mesh = wp.Mesh(points=points, indices=self.indices)
            return self._mesh

    @property
    def unit_mesh(self) -> wp.Mesh:
        """Warp's BVH mesh of float32 points ``(vertices - center) * unit``, for closest-point
        queries (:meth:`closest_faces`, :meth:`distances`), built on first use."""
        with self._lock:
            if self._unit_mesh is None:
                points = ((self.vertices - self.center) * self.unit).astype(np.float32)
                self._unit_mesh = wp.Mesh(points=wp.array(points, dtype=wp.vec3, device=self.device),
                                          indices=self.indices)
            return self._unit_mesh

    def search(self, method: str = "auto") -> Search:
        """The search ``method`` (one of :data:`METHODS`) of this mesh, made once and kept.

        Raises InputError for an unknown method, or "wide" on a mesh too large for its tree.
        """
        if method not in METHODS:
            accepted = ", ".join(repr(m) for m in METHODS)
            raise InputError(f"sampling method must be one of {accepted}, got {method!r}")
        if method == "auto":
            method = "bvh" if self.device.is_cuda or not wide.fits(len(self.faces)) else "wide"
        with self._lock:
            if method not in self._searches:
                self._searches[method] = _SEARCHES[method](self)
            return self._searches[method]

    def to_device(self, values, dtype):
        """Host float64 values as a float32 Warp array of ``dtype`` on the mesh's device."""
        return wp.array(np.ascontiguousarray(values, dtype=np.float32), dtype=dtype, device=self.device)

    def crossings(self, points, frames, grid, warp=None):
        """How many times each half-line of ``grid`` around the sections ``points (n, 3)``,
        ``frames (n, 3, 3)`` (moved by a lattice ``warp`` where given) crosses the surface:
        ``(V,) int64``."""
        count = wp.empty(grid.vertex_count, dtype=wp.int32, device=self.device)
        half_lines = grid_half_lines(points, frames, grid, self.device, warp)
        wp.launch(raycast.count_crossings, dim=grid.vertex_count,
                  inputs=[self.mesh.id, wp.vec3d(*self.center), *half_lines, self.offset], outputs=[count],
                  device=self.device)
        return count.numpy().astype(np.int64)

    def winding(self, origins, directions):
        """The winding number ``(K,) int64`` of each of ``origins (K, 3)``, counted along the
        ray in unit ``directions (K, 3)`` (:func:`kernels.raycast.winding_along_rays`): on a
        closed surface wound outward, 1 or more inside, 0 outside, whatever inner shells or
        self-intersections the ray passes (their crossings cancel)."""
        count = len(origins)
        out = wp.empty(count, dtype=wp.int32, device=self.device)
        starts = self.to_device(np.asarray(origins) - self.center, wp.vec3)
        dirs = self.to_device(directions, wp.vec3)

        def launch_range(a, b):
            launch(raycast.winding_along_rays, b - a, [self.mesh.id, starts[a:b], dirs[a:b], self.offset],
                   [out[a:b]], self.device)

        launch_split(raycast.winding_along_rays, count, launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return out.numpy().astype(np.int64)

    def cast(self, origins, directions):
        """First hits of rays ``origins (K, 3)``, unit ``directions (K, 3)``: ``face (K,) int64``, -1 = miss."""
        starts = self.to_device(origins - self.center, wp.vec3)
        return self.cast_on_device(starts, self.to_device(directions, wp.vec3)).numpy().astype(np.int64)

    def cast_on_device(self, starts, directions):
        """:meth:`cast` of rays already on the mesh's device, ``starts`` relative to :attr:`center`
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
        queries = self.to_device((points - self.center) * self.unit, wp.vec3)
        mesh = self.unit_mesh

        def launch_range(a, b):
            launch(proximity.closest_faces, b - a, [mesh.id, queries[a:b], 1.0e30], [face[a:b]], self.device)

        launch_split(proximity.closest_faces, count, launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return face.numpy().astype(np.int64)

    def distances(self, points):
        """Float64 distance ``(K,)`` from each of ``points (K, 3)`` to the surface: the nearest
        triangle found in float32, the distance to it exact in float64, on the device
        (:func:`kernels.proximity.surface_distances`)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        count = len(points)
        out = wp.empty(count, dtype=wp.float64, device=self.device)
        queries = self.to_device((points - self.center) * self.unit, wp.vec3)
        exact = wp.array(points, dtype=wp.vec3d, device=self.device)
        mesh = self.unit_mesh

        def launch_range(a, b):
            launch(proximity.surface_distances, b - a,
                   [mesh.id, queries[a:b], exact[a:b], self.vertices_f64, self.indices], [out[a:b]], self.device)

        launch_split(proximity.surface_distances, count, launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return out.numpy()

