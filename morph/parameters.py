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
"""

import numpy as np
import warp as wp

from kernels import proximity

from .bvh import SurfaceBVH, barycentric_of, closest_point_barycentric, ray_plane_distance
from .device import launch_split, resolve

#: Points within this many cells of a zone boundary go to the upper zone, so that a
#: feature lying exactly on a boundary (common on CAD models) is assigned consistently.
BOUNDARY_BIAS = 1e-9


class ParameterMap:
    """Maps 3D points to lattice coordinates (ρ, θ) and to the grid vertex whose zone holds them.

    Parameters
    ----------
    vertices : (V, 3) float64, the plain (unadjusted) sampling vertices
    axis_points : (n, 3) float64, the sections the rays start from
    grid : Grid
    device : Warp device for the sampled mesh's BVH
    """

    def __init__(self, vertices, axis_points, grid, device=None):
        self.grid = grid
        self.axis_points = np.asarray(axis_points, dtype=np.float64)
        self.faces = np.array(grid.faces)
        self.bvh = SurfaceBVH(vertices, self.faces, device)
        self.corners = self._corner_lattice()

    def _corner_lattice(self):
        """``(F, 3, 2)`` (ρ, θ in angle cells) of each triangle's corners, θ unwrapped per triangle."""
        g = self.grid
        ring = g.vertex_ring[self.faces].astype(np.float64)
        cell = g.vertex_angle[self.faces].astype(np.float64)
        on_ring = (ring >= 0) & (ring < g.rings)
        # Across the θ seam a triangle has corners at m-1 and 0: lift the 0s to m.
        top = np.where(on_ring, cell, -np.inf).max(axis=1, keepdims=True)
        cell = np.where(on_ring & (top - cell > g.angles / 2), cell + g.angles, cell)
        # A pole has no angle: give it the mean of its triangle's other corners.
        ring_mean = np.where(on_ring, cell, 0.0).sum(axis=1, keepdims=True) / np.maximum(on_ring.sum(1, keepdims=True), 1)
        cell = np.where(on_ring, cell, ring_mean)
        return np.stack([ring, cell], axis=2)

    def locate(self, p, foot=None):
        """``(rho (K,), theta (K,))`` of points ``p (K, 3)``; θ in radians, in [0, 2π).

        ``foot (K, 3)``, the rays' origins on the axis, defaults to the points' closest
        points on it; a search that locates many nearby points can pass one it computed once.
        """
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        foot = closest_on_polyline(p, self.axis_points, self.bvh.device) if foot is None else foot
        ray = p - foot
        length = np.linalg.norm(ray, axis=1)
        ok = length > 1e-12 * self.bvh.diagonal
        direction = ray / np.where(ok, length, 1.0)[:, None]
        face = np.where(ok, self.bvh.cast(foot, direction), -1)
        weights = np.empty((len(p), 3))
        hit = face >= 0
        if np.any(hit):
            tri = self.bvh.vertices[self.faces[face[hit]]]
            dist = ray_plane_distance(foot[hit], direction[hit], tri)
            at = foot[hit] + dist[:, None] * direction[hit]
            weights[hit] = barycentric_of(at, tri[:, 0], tri[:, 1], tri[:, 2])
        if not np.all(hit):  # on the axis, or a sampled mesh that does not enclose it
            near = self.bvh.closest_faces(p[~hit])
            face[~hit] = near
            weights[~hit] = closest_point_barycentric(p[~hit], self.bvh.vertices[self.faces[near]])[1]
        lattice = np.einsum("kc,kcl->kl", weights, self.corners[face])
        theta = np.mod(lattice[:, 1], self.grid.angles) * (2.0 * np.pi / self.grid.angles)
        return lattice[:, 0], theta

    def cells(self, rho, theta):
        """Integer lattice cells ``(ring (K,), angle (K,))``: ring -1 / ``rings`` are the poles
        (their angle is 0)."""
        g = self.grid
        ring = np.floor(np.asarray(rho) + 0.5 + BOUNDARY_BIAS).astype(np.int64)
        ring = np.clip(ring, -1, g.rings)
        angle = np.mod(np.floor(np.asarray(theta) * g.angles / (2.0 * np.pi) + 0.5 + BOUNDARY_BIAS), g.angles)
        angle = np.where((ring < 0) | (ring >= g.rings), 0, angle).astype(np.int64)
        return ring, angle

    def zone(self, p, foot=None):
        """Grid vertex ``(K,) int64`` whose deformation zone holds each point of ``p (K, 3)``."""
        return self.vertex_of(*self.cells(*self.locate(p, foot)))

    def vertex_of(self, ring, angle):
        """Grid vertex index of lattice cells (poles included)."""
        g = self.grid
        return np.where(ring < 0, 0, np.where(ring >= g.rings, g.vertex_count - 1, 1 + ring * g.angles + angle))


#: Axis segments per bounding sphere in the closest-point search.
AXIS_BLOCK = 16


def closest_on_polyline(p, points, device=None):
    """Closest points ``(K, 3)`` on the polyline ``points (n, 3)`` to ``p (K, 3)`` (one Warp
    thread per point, float64; segments pruned by blocks of AXIS_BLOCK with bounding spheres)."""
    device = resolve(device)
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
    points = np.ascontiguousarray(points, dtype=np.float64)
    segments = len(points) - 1
    blocks = -(-segments // AXIS_BLOCK)
    first = np.arange(blocks) * AXIS_BLOCK
    last = np.minimum(first + AXIS_BLOCK, segments)  # index of each block's last point
    center = 0.5 * (points[first] + points[last])
    radius = np.array([np.linalg.norm(points[a:b + 1] - c, axis=1).max() for a, b, c in zip(first, last, center)])
    out = wp.empty(len(p), dtype=wp.vec3d, device=device)
    queries = wp.array(p, dtype=wp.vec3d, device=device)
    inputs = [wp.array(points, dtype=wp.vec3d, device=device), AXIS_BLOCK,
              wp.array(center, dtype=wp.vec3d, device=device), wp.array(radius, dtype=wp.float64, device=device)]

    def launch_range(a, b):
        wp.launch(proximity.closest_on_polyline, dim=b - a, inputs=[queries[a:b], *inputs], outputs=[out[a:b]],
                  device=device)

    launch_split(proximity.closest_on_polyline, len(p), launch_range, device, items_per_unit=AXIS_BLOCK)
    return out.numpy().reshape(-1, 3)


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
