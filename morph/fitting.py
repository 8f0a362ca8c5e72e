"""Fitted axes: straight and curved candidates, each scored by a sampling on a probe grid.

:func:`fit_axis` draws an axis for a mesh that has none; :func:`match_axes` turns two
fitted axes to each other, so that a morph goes from start to start and from angle 0 to
angle 0 of two objects that correspond.

The curve skeleton is computed here, on a voxel grid of the inside (:class:`Solid`):
a voxel is inside where most of the winding numbers counted along the columns of rays
through it (in x, y and z, from either end: six votes) are positive, so inner shells,
self-intersections and a few holes do not fool it; its depth is the Euclidean distance
transform (``scipy.ndimage``); the skeleton's spine is the heaviest path of a
shortest-path tree over the inside voxels (``scipy.sparse.csgraph``), whose edges cost
``length (depth_max / depth)^4`` so that the paths keep to the medial ridge. All of it is
numpy and scipy, with no loop over voxels or vertices in Python.

Why not a package: those on the index were tried on the shared test meshes first.
PyGEL3D's local-separator skeleton took 1.4 s on spot and 59 s on fandisk, against a
budget of about 1 s for the whole fit. Skeletor's wavefront skeleton is fast (0.1-0.2 s),
but brings pandas, igraph and ncollpyde with it, and its points are the centroids of
rings of vertices, which leave a bent or flat part (the sickle's blade). Kimimaro (TEASAR,
on labelled volumes) needs the voxel grid made anyway, and eight compiled dependencies.
The voxel grid is needed here besides, for the straight candidates' slab centres and to
tell which sections of a candidate lie inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from .axis import Axis, as_axis
from .errors import InputError, SamplingError
from .grid import Grid
from .io import ensure_searchable, load_mesh
from .search import SurfaceBVH, ray_plane_distance
from .types import AxisLike, DeviceLike, MeshLike

#: What :func:`fit_axis` accepts as ``kind``.
KINDS = ("auto", "straight", "curved")

#: The grid every candidate is sampled on, unless told otherwise.
PROBE_GRID = Grid(16, 32, 4)

#: Voxels along the longest side of the mesh's box for the inside grid.
RESOLUTION = 64

#: A thin object gets finer voxels: at most its volume-to-area ratio (about half its
#: thickness) over this many, so that its inside is some voxels deep ...
THIN_VOXELS = 1.5

#: ... within this many voxels in all.
MAX_VOXELS = 2_000_000

#: Straight candidates reach these fractions of the way from their centre to the surface
#: (one candidate each; default_axis reaches 0.6).
REACHES = (0.6, 0.8)

#: Most crossings followed along one ray.
MAX_CROSSINGS = 64

#: After a crossing, the next search along a ray starts this far past it (times the
#: mesh's bounding-box diagonal).
CROSSING_STEP = 1e-6


@dataclass(frozen=True)
class Solid:
    """The inside of a mesh on a voxel grid.

    Attributes
    ----------
    origin : (3,) float64, the centre of voxel (0, 0, 0)
    spacing : float, the voxels' side
    inside : (X, Y, Z) bool, voxels whose centre lies inside
    depth : (X, Y, Z) float64, distance from each inside voxel's centre to the nearest
        outside voxel centre, in the mesh's units (0 outside)
    """

    origin: np.ndarray
    spacing: float
    inside: np.ndarray
    depth: np.ndarray

    def contains(self, points):
        """``(K,) bool``: which points fall in an inside voxel (outside the grid: False)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ijk = np.rint((points - self.origin) / self.spacing).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < np.array(self.inside.shape)), axis=1)
        out = np.zeros(len(points), dtype=bool)
        out[ok] = self.inside[tuple(ijk[ok].T)]
        return out

    def centres(self, ijk):
        """``(K, 3) float64`` centres of voxels ``ijk (K, 3)``."""
        return self.origin + np.asarray(ijk, dtype=np.float64) * self.spacing


def crossings(bvh, origins, directions, orientation=1.0):
    """Every crossing of rays ``origins (R, 3)``, unit ``directions (R, 3)`` with the surface,
    followed from hit to hit: ``(t (R, L), sign (R, L))``, t ascending and padded with inf,
    sign +1 where the ray enters the surface (against the outward normal), -1 where it
    leaves, 0 in the padding. ``orientation`` is -1 for a mesh wound inside out.

    Each next search starts :data:`CROSSING_STEP` past the last crossing: Warp's BVH is
    float32, and from a start a few of its rounding steps past a triangle it may find that
    triangle again; two crossings of one ray closer than that are one (or none).
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    triangles = bvh.vertices[bvh.faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    step = CROSSING_STEP * bvh.diagonal
    reach = np.zeros(len(origins))
    active = np.arange(len(origins))
    ts, signs = [], []
    for _ in range(MAX_CROSSINGS):
        if len(active) == 0:
            break
        starts = origins[active] + reach[active, None] * directions[active]
        face = bvh.cast(starts, directions[active])
        hit = face >= 0
        active, face, starts = active[hit], face[hit], starts[hit]
        t = reach[active] + np.maximum(ray_plane_distance(starts, directions[active], triangles[face]), 0.0)
        row_t = np.full(len(origins), np.inf)
        row_s = np.zeros(len(origins))
        row_t[active] = t
        facing = np.einsum("ij,ij->i", normals[face], directions[active]) * orientation
        row_s[active] = np.where(facing < 0.0, 1.0, -1.0)
        ts.append(row_t)
        signs.append(row_s)
        reach[active] = t + step
    if not ts:
        return np.full((len(origins), 1), np.inf), np.zeros((len(origins), 1))
    return np.stack(ts, axis=1), np.stack(signs, axis=1)


def solid(mesh, bvh, resolution=RESOLUTION):
    """The :class:`Solid` of ``mesh``: voxels of side ``longest box side / resolution`` (finer
    for a thin object, see :data:`THIN_VOXELS`), a voxel inside where at least four of six
    winding numbers at its centre are positive (counted along the columns through it in
    x, y and z, from either end)."""
    lo, hi = bvh.box
    extent = hi - lo
    spacing = float(np.max(extent)) / resolution
    thickness = abs(_volume(mesh)) / max(float(mesh.area), 1e-300)
    if 0.0 < thickness < THIN_VOXELS * spacing:
        # The finest spacing the voxel budget allows: (e + 3 h)^3 products up to MAX_VOXELS.
        finest = float(np.max(extent)) / 2.0
        for _ in range(40):
            finest *= 0.8
            if np.prod(extent / finest + 3.0) > MAX_VOXELS:
                finest /= 0.8
                break
        spacing = max(thickness / THIN_VOXELS, finest)
    # Centres off the box's planes by a fixed odd fraction, so that no column runs along a
    # face or through the edges of an axis-aligned mesh.
    origin = lo - 1.5 * spacing + 0.0137 * spacing
    shape = np.ceil((hi - origin) / spacing + 1.5).astype(np.int64)
    orientation = _orientation(mesh)
    votes = np.zeros(tuple(shape), dtype=np.int8)
    for a in range(3):
        b, c = [d for d in range(3) if d != a]
        jb, jc = np.meshgrid(np.arange(shape[b]), np.arange(shape[c]), indexing="ij")
        columns = np.zeros((jb.size, 3))
        columns[:, b] = origin[b] + jb.ravel() * spacing
        columns[:, c] = origin[c] + jc.ravel() * spacing
        columns[:, a] = origin[a] - spacing
        direction = np.zeros((len(columns), 3))
        direction[:, a] = 1.0
        t, sign = crossings(bvh, columns, direction, orientation)
        along = (np.arange(shape[a]) + 1.0) * spacing  # voxel centres' distance from the column start
        below, above = _windings(t, sign, along)
        count = (below >= 0.5).astype(np.int8) + (above >= 0.5).astype(np.int8)
        count = count.reshape(shape[b], shape[c], shape[a])
        votes += np.moveaxis(count, 2, a)
    inside = votes >= 4
    depth = ndimage.distance_transform_edt(inside) * spacing
    return Solid(origin, spacing, inside, depth)


def _windings(t, sign, along):
    """Winding numbers ``(below (R, K), above (R, K))`` at the points ``along (K,)`` (increasing)
    of R columns, from their crossings ``t (R, L)`` (increasing, inf for none) of signs
    ``sign (R, L)``: ``below`` sums the signs of the crossings before each point, ``above``
    minus those of the finite ones after it. Each crossing adds its sign from the first point
    past it on, so the sums are a running total along each column, not an (R, K, L) table."""
    rows, points = t.shape[0], len(along)
    first = np.searchsorted(along, t.ravel(), side="right")  # the first point past each crossing
    finite = np.isfinite(t.ravel()) & (first < points)
    steps = np.bincount((np.repeat(np.arange(rows), t.shape[1]) * points + first)[finite],
                        sign.ravel()[finite], rows * points).reshape(rows, points)
    below = np.cumsum(steps, axis=1)
    total = np.where(np.isfinite(t), sign, 0.0).sum(axis=1)
    return below, below - total[:, None]


#: Half of the 26 neighbours of a voxel: each edge of the voxel graph is made once.
_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                     if (i, j, k) > (0, 0, 0)], dtype=np.int64)

#: Exponent of the skeleton's edge cost ``length (depth_max / depth)^p``: high enough that
#: the cheapest paths keep to the medial ridge.
RIDGE_EXPONENT = 4.0

#: Exponent of a path's mass ``sum length (depth / depth_max)^q``, by which the spine's
#: ends are chosen: high enough that a thin part (a leg, a horn) weighs next to nothing
#: beside a thick one (a body, a head).
MASS_EXPONENT = 6.0


def _voxel_graph(body):
    """The inside voxels of ``body`` (a Solid) as a graph: ``(ijk (N, 3), depth (N,), cost)``,
    ``cost`` a symmetric ``(N, N)`` CSR matrix over the 26-neighbour edges,
    ``length (depth_max / depth)^p`` with the two ends' mean depth."""
    inside, depth = body.inside, body.depth
    flat = np.flatnonzero(inside)  # the grid's outer layer is outside: no neighbour wraps
    node = np.full(inside.size, -1, dtype=np.int64)
    node[flat] = np.arange(len(flat))
    strides = np.array(inside.strides) // inside.itemsize
    rows, cols, lengths = [], [], []
    for off in _OFFSETS:
        j = node[flat + int(off @ strides)]
        keep = j >= 0
        rows.append(np.flatnonzero(keep))
        cols.append(j[keep])
        lengths.append(np.full(int(keep.sum()), np.linalg.norm(off) * body.spacing))
    rows, cols, lengths = np.concatenate(rows), np.concatenate(cols), np.concatenate(lengths)
    d = depth.ravel()[flat]
    cost = lengths * (d.max() / (0.5 * (d[rows] + d[cols]))) ** RIDGE_EXPONENT
    count = len(flat)
    both = (np.concatenate([rows, cols]), np.concatenate([cols, rows]))
    cost = sparse.csr_matrix((np.concatenate([cost, cost]), both), shape=(count, count))
    return np.stack(np.unravel_index(flat, inside.shape), axis=1), d, cost


def _tree_sums(parent, edge, root):
    """Sum of ``edge`` over each node's path to ``root`` in the tree ``parent (N,)`` (the root
    its own parent), by pointer jumping: ``(N,)``."""
    acc, ptr = edge.copy(), parent.copy()
    while np.any(ptr != root):
        acc = acc + acc[ptr]
        ptr = ptr[ptr]
    return acc


def _heaviest_from(cost, points, depth, source, reached):
    """Shortest-path tree of ``cost`` from ``source`` over the ``reached`` nodes: its parent
    array and each node's mass, ``sum length (depth / depth_max)^q`` along its tree path
    (q = :data:`MASS_EXPONENT`, the depth the mean of each edge's ends)."""
    _, pred = csgraph.dijkstra(cost, indices=source, return_predecessors=True)
    parent = np.where(pred >= 0, pred, np.arange(len(pred)))
    parent[~reached] = source
    length = np.linalg.norm(points - points[parent], axis=1)
    edge = length * (0.5 * (depth + depth[parent]) / depth.max()) ** MASS_EXPONENT
    edge[~reached] = 0.0
    return parent, _tree_sums(parent, edge, source)


def _tree_path(parent, start, root):
    """Nodes from ``start`` up to ``root`` in the tree ``parent``, by binary lifting: ``(H + 1,)``."""
    hops = _tree_sums(parent, (np.arange(len(parent)) != root).astype(np.int64), root)[start]
    lifts = [parent]
    while (1 << len(lifts)) <= hops:
        lifts.append(lifts[-1][lifts[-1]])
    k = np.arange(hops + 1)
    nodes = np.full(hops + 1, start, dtype=np.int64)
    for j, up in enumerate(lifts):
        bit = ((k >> j) & 1).astype(bool)
        nodes[bit] = up[nodes[bit]]
    return nodes


#: The skeleton's graph takes every k-th voxel in each direction, k the least that leaves
#: at most this many inside.
SKELETON_VOXELS = 40000


def coarsened(body, limit=SKELETON_VOXELS):
    """``body`` with every k-th voxel in each direction (k the least leaving at most ``limit``
    inside), its depths kept, framed by a layer of outside voxels; ``body`` itself for k = 1."""
    count = int(np.count_nonzero(body.inside))
    k = 1
    while count / k**3 > limit:
        k += 1
    if k == 1:
        return body
    inside = np.pad(body.inside[::k, ::k, ::k], 1)
    depth = np.pad(body.depth[::k, ::k, ::k], 1)
    return Solid(body.origin - k * body.spacing, k * body.spacing, inside, depth)


def skeleton_path(body):
    """The spine of the curve skeleton of a :class:`Solid`: ``(points (P, 3), depth (P,))``,
    voxel centres from one end to the other (none where no voxel is inside).

    Over the voxels connected to the deepest one (of at most :data:`SKELETON_VOXELS`, see
    :func:`coarsened`), shortest paths by the cost ``length (depth_max / depth)^4`` follow
    the medial ridge; of the tree of those paths from the deepest voxel, the end A whose
    path is heaviest (``sum length (depth / depth_max)^6``, which favours long, thick parts
    over thin protrusions such as legs) is taken, then the end B heaviest from A, and the
    spine is the path from A to B.
    """
    if not np.any(body.inside):
        return np.empty((0, 3)), np.empty(0)
    body = coarsened(body)
    ijk, depth, cost = _voxel_graph(body)
    points = body.centres(ijk)
    root = int(np.argmax(depth))
    _, labels = csgraph.connected_components(cost, directed=False)
    reached = labels == labels[root]
    _, from_root = _heaviest_from(cost, points, depth, root, reached)
    a = int(np.argmax(np.where(reached, from_root, -1.0)))
    parent, from_a = _heaviest_from(cost, points, depth, a, reached)
    b = int(np.argmax(np.where(reached, from_a, -1.0)))
    nodes = _tree_path(parent, b, a)[::-1]
    return points[nodes], depth[nodes]


# ----------------------------------------------------------------------------------------
# Candidates
# ----------------------------------------------------------------------------------------


def _volume(mesh):
    """The mesh's signed volume (trimesh's), quietly 0 for a flat one."""
    with np.errstate(divide="ignore", invalid="ignore"):  # trimesh divides by it for the centroid
        return float(np.nan_to_num(mesh.volume))


def _orientation(mesh):
    """-1 for a mesh wound inside out, else 1."""
    return float(np.sign(_volume(mesh)) or 1.0)


def _signed(u):
    """``u`` with its largest component positive (the sign convention of default_axis)."""
    return u * np.sign(u[np.argmax(np.abs(u))])


def _principal(points, weights):
    """Weighted mean ``(3,)`` and principal directions ``(3, 3)`` (rows, longest first)."""
    w = weights / weights.sum()
    centre = w @ points
    spread = points - centre
    vectors = np.linalg.eigh((spread * w[:, None]).T @ spread)[1][:, ::-1].T
    return centre, np.array([_signed(v) for v in vectors])


def _closed(mesh):
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


def inside_interval(mesh, bvh, body, centre, u):
    """The stretch ``(s0, s1)`` of the line ``centre + s u`` inside the mesh that holds
    ``centre`` (else the longest), or None where the line misses the inside.

    The line's crossings are found from beyond the mesh's box; on a closed mesh a stretch
    is inside where the winding number counted from that end is positive, on an open one
    where its midpoint's voxel is inside. Neighbouring inside stretches (split by an inner
    shell or where two parts overlap) are one.
    """
    far = bvh.diagonal + float(np.linalg.norm(centre - bvh.center))
    t, sign = crossings(bvh, (centre - far * u)[None], u[None], _orientation(mesh))
    hit = np.isfinite(t[0])
    s, sign = t[0, hit] - far, sign[0, hit]
    if len(s) < 2:
        return None
    lo, hi = s[:-1], s[1:]
    if _closed(mesh):
        inside = np.cumsum(sign)[:-1] >= 0.5
    else:
        inside = body.contains(centre + (0.5 * (lo + hi))[:, None] * u)
    inside &= hi > lo
    if not np.any(inside):
        return None
    # Runs of inside stretches, merged.
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    starts, ends = lo[first], hi[last]
    holding = np.flatnonzero((starts < 0.0) & (ends > 0.0))
    k = int(holding[0]) if len(holding) else int(np.argmax(ends - starts))
    return float(starts[k]), float(ends[k])


def clipped_line(mesh, bvh, body, centre, u, reach=REACHES[0]):
    """A straight :class:`Axis` along ``u`` through ``centre``, its extremities ``reach`` of
    the way from ``centre`` to the surface (from the middle of the inside stretch where
    ``centre`` lies outside), or None where the line misses the inside."""
    stretch = inside_interval(mesh, bvh, body, centre, u)
    if stretch is None:
        return None
    s0, s1 = stretch
    if not s0 < 0.0 < s1:
        middle = 0.5 * (s0 + s1)
        centre, s0, s1 = centre + middle * u, s0 - middle, s1 - middle
    try:
        return Axis([centre + reach * s0 * u, centre + reach * s1 * u])
    except InputError:
        return None


def _centroid(mesh):
    """The volume centroid of a closed mesh, else the area-weighted centroid of its surface."""
    if mesh.is_volume:
        return np.asarray(mesh.center_mass, dtype=np.float64)
    area = mesh.area_faces
    return (mesh.triangles_center * area[:, None]).sum(axis=0) / area.sum()


def _slice_centres(body, u, slices):
    """The deepest inside voxel of each of ``slices`` slabs across ``u``: ``(points, depth)``."""
    ijk = np.argwhere(body.inside)
    points = body.centres(ijk)
    depth = body.depth[tuple(ijk.T)]
    along = points @ u
    edges = np.linspace(along.min(), along.max(), slices + 1)
    slab = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, slices - 1)
    order = np.lexsort((np.arange(len(depth)), -depth, slab))  # deepest first in each slab, ties by index
    _, first = np.unique(slab[order], return_index=True)
    pick = order[first]
    return points[pick], depth[pick]


def straight_candidates(mesh, bvh, body, spine=None):
    """Straight axes: ``[(name, Axis), ...]``, each clipped inside the mesh.

    The three principal directions of the surface (area-weighted covariance of its
    triangles' centres) through its centroid; the least-squares line through the deepest
    voxel of 16 slabs across the longest principal direction (weighted by depth squared);
    and the least-squares line through the curve skeleton's spine, ``spine = (points (P, 3),
    depth (P,))``, where given (weighted the same way). Each makes one candidate per reach
    of :data:`REACHES`.
    """
    centre = _centroid(mesh)
    spread = mesh.triangles_center - centre
    area = mesh.area_faces
    directions = np.linalg.eigh((spread * area[:, None]).T @ spread)[1][:, ::-1].T
    lines = [(f"principal {i}", centre, _signed(u)) for i, u in enumerate(directions)]
    if np.count_nonzero(body.inside) >= 2:
        points, depth = _slice_centres(body, _signed(directions[0]), PROBE_GRID.sections)
        if len(points) >= 2:
            c, dirs = _principal(points, depth**2)
            lines.append(("slice centres", c, dirs[0]))
    if spine is not None and len(spine[0]) >= 2:
        c, dirs = _principal(spine[0], np.maximum(spine[1], 1e-300) ** 2)
        lines.append(("skeleton line", c, dirs[0]))
    out = []
    for name, c, u in lines:
        for reach in REACHES:
            axis = clipped_line(mesh, bvh, body, c, u, reach)
            if axis is not None:
                out.append((f"{name} reach {reach:g}", axis))
    return out


#: Points of a curved candidate.
CURVE_POINTS = 33

#: The curved candidates' ends are pulled in along the spine to the first point whose
#: distance to the surface is at least these fractions of the largest within the end's
#: :data:`END_WINDOW` (one candidate each), so that a thin part beyond a thick one keeps
#: its stretch of axis.
END_DEPTHS = (0.5, 0.9)

#: Share of the spine's length at each end in which the end's depth is measured.
END_WINDOW = 0.25

#: The spine is smoothed by a Gaussian of sigma 2 voxels ("fine"), and of this many times
#: its median depth ("smooth"): an axis that bends more tightly than the object is thick
#: folds the grid's rings on the inside of the bend.
SMOOTHING = (None, 1.0)


def smoothed_spine(spine, bvh, spacing, sigma):
    """The spine ``(points, depth)`` resampled every voxel and smoothed (Gaussian, ``sigma``
    in the mesh's units, its ends held), with the exact distance to the surface at each
    point: ``(points (P, 3), clearance (P,))``, or None for a spine of one voxel."""
    points = spine[0]
    if len(points) < 2:
        return None
    axis = Axis(points)
    count = max(int(np.ceil(axis.length / spacing)) + 1, 2)
    smooth = ndimage.gaussian_filter1d(axis.resample(count), sigma=sigma / spacing, axis=0, mode="nearest")
    return smooth, bvh.distances(smooth)


def curved_candidates(spine, bvh, spacing, body):
    """Curved axes along the skeleton's spine: ``[(name, Axis), ...]``, one per smoothing of
    :data:`SMOOTHING` and end depth of :data:`END_DEPTHS`, each of :data:`CURVE_POINTS`
    points uniform in arc length."""
    out = []
    for level, sigma in enumerate(SMOOTHING):
        scale = max(sigma * float(np.median(spine[1])), 2.0 * spacing) if level else 2.0 * spacing
        smooth = smoothed_spine(spine, bvh, spacing, scale)
        if smooth is None:
            return []
        points, clearance = smooth
        clearance = np.where(body.contains(points), clearance, 0.0)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        near_start, near_end = arc <= END_WINDOW * arc[-1], arc >= (1.0 - END_WINDOW) * arc[-1]
        for fraction in END_DEPTHS:
            first = np.flatnonzero(clearance >= fraction * clearance[near_start].max())
            last = np.flatnonzero(clearance >= fraction * clearance[near_end].max())
            if len(first) == 0 or len(last) == 0 or last[-1] - first[0] < 2:
                continue
            try:
                axis = Axis(Axis(points[first[0]:last[-1] + 1]).resample(CURVE_POINTS))
            except InputError:
                continue
            out.append((f"skeleton {'smooth' if level else 'fine'} {fraction:g}", axis))
    return out


# ----------------------------------------------------------------------------------------
# Scores
# ----------------------------------------------------------------------------------------

#: Weights of the score (lower is better): each share is of the probe sampling's half-lines
#: (misses, multi-hit half-lines, folds: cylinder half-lines reaching past the centre of
#: curvature of their section, where the rings of a finer grid would cross and its faces
#: flip), faces (flipped) or sections (outside the mesh); the
#: Hausdorff distance is over the bounding-box diagonal, the unreached area a share of the
#: surface. A sampling refused for half-lines that start outside or meet the surface
#: entering it adds ``refused`` and is measured with ``hit="last"``.
WEIGHTS = {"outside": 20.0, "misses": 10.0, "multi_hits": 2.0, "flipped": 2.0, "folds": 2.0, "hausdorff": 2.0,
           "unreached": 1.0, "refused": 100.0}

#: Added once to the score of a candidate with any missed half-line, and with any section
#: outside the mesh: a hole filled by interpolation, or an axis that leaves the object,
#: is worse than any share of hidden surface.
PENALTIES = {"misses": 1.0, "outside": 2.0}

#: Surface samples of the quick measures (the report takes 20000).
QUICK_SAMPLES = 2000

#: Candidates whose full report is computed, best quick scores first.
FINALISTS = 2

#: Scores within this of the best are a tie, won by the earliest candidate: principal
#: directions first, then the slab centres' line, the skeleton's line, the curved ones
#: (the simpler axis, where the sampling cannot tell them apart).
TIE = 0.02


@dataclass
class Candidate:
    """One axis tried by :func:`fit_axis`.

    Attributes
    ----------
    name : what it is, e.g. ``"principal 0 reach 0.6"``, ``"skeleton smooth 0.9"``
    axis : Axis, with the ``up`` of its section 0's largest radius for the finalists
    sampling : Sampling around ``axis``, on the probe grid
    refused : ``hit="first"`` was refused (the sampling is ``hit="last"``)
    measures : dict of the measures its score sums (see :data:`WEIGHTS`)
    score : float, lower is better
    full : the measures come from the sampling's full report
    chosen : the one :func:`fit_axis` returns
    """

    name: str
    axis: Axis
    sampling: object = None
    refused: bool = False
    measures: dict = None
    score: float = np.inf
    full: bool = False
    chosen: bool = False

    @property
    def curved(self) -> bool:
        return len(self.axis.points) > 2


def _probe(mesh, axis, grid, bvh):
    """The probe sampling of ``axis`` and whether ``hit="first"`` was refused."""
    from .sampling import sample

    try:
        return sample(mesh, axis, grid, bvh=bvh, on_miss="fill", hit="first", features=None, method="auto",
                      through="rays"), False
    except SamplingError:
        pass
    try:
        return sample(mesh, axis, grid, bvh=bvh, on_miss="fill", hit="last", features=None, method="auto",
                      through="rays"), True
    except SamplingError:
        return None, True


#: The folds are looked for at this many points of the axis per section of the probe grid.
FOLD_SUBSAMPLES = 4


def folds(sampling):
    """Share of the half-lines of ``sampling`` on the cylinder whose vertex lies beyond a
    centre of curvature of the axis near their section (``distance (κ · direction) >= 1``,
    κ taken at :data:`FOLD_SUBSAMPLES` points of the axis per section): there neighbouring
    normal planes meet inside the object, and a grid with more sections has rings that
    cross and faces that flip."""
    from .frames import section_tangents
    from .sampling import half_lines

    grid = sampling.grid
    n = grid.sections
    dense = sampling.axis.resample(FOLD_SUBSAMPLES * (n - 1) + 1)
    tangent = section_tangents(dense)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    curvature = np.gradient(tangent, arc, axis=0)
    # Each section owns the dense points nearest to it.
    owner = np.clip((np.arange(len(dense)) + FOLD_SUBSAMPLES // 2) // FOLD_SUBSAMPLES, 0, n - 1)
    ring = np.flatnonzero(grid.sheet == 1)
    _, direction = half_lines(sampling.axis_points, sampling.axis_frames, grid, ring)
    section, angle = grid.attachment[ring], grid.vertex_angle[ring]
    reach = np.zeros((n, grid.angles, 3))
    reach[section, angle] = direction * sampling.distance[ring, None]
    bend = np.einsum("kd,kjd->kj", curvature, reach[owner])  # (dense, angles)
    worst = np.full((n, grid.angles), -np.inf)
    np.maximum.at(worst, owner, bend)
    return float(np.count_nonzero(worst >= 1.0)) / grid.vertex_count


def _score(measures, refused):
    total = sum(WEIGHTS[key] * value for key, value in measures.items())
    total += sum(penalty for key, penalty in PENALTIES.items() if measures[key] > 0.0)
    return total + (WEIGHTS["refused"] if refused else 0.0)


class Scorer:
    """The measures of candidate samplings of one mesh, sharing its searches and samples."""

    def __init__(self, mesh, bvh, body):
        from .metrics import surface_samples

        self.mesh, self.bvh, self.body = mesh, bvh, body
        self.diagonal = bvh.diagonal
        vertices = mesh.vertices[:: max(1, len(mesh.vertices) // QUICK_SAMPLES)]
        self.samples = surface_samples(mesh, QUICK_SAMPLES, 0)
        self.reference = np.concatenate([self.samples, vertices])

    def outside(self, sampling):
        """Share of the sections outside the mesh (by its voxels)."""
        return float(np.mean(~self.body.contains(sampling.axis_points)))

    def quick(self, sampling):
        """Measures of ``sampling`` with fewer samples than its report: a dict of shares."""
        from .parameters import closest_on_polyline
        from .report import face_problems

        grid = sampling.grid
        multi = self.bvh.crossings(sampling.axis_points, sampling.axis_frames, grid) > 1
        _, flipped = face_problems(sampling.vertices, sampling.faces, sampling.axis_points, sampling.attachment)
        sampled = SurfaceBVH(sampling.vertices, sampling.faces, self.bvh.device)
        hausdorff = max(float(self.bvh.distances(sampling.vertices).max()),
                        float(sampled.distances(self.reference).max())) / self.diagonal
        foot = closest_on_polyline(self.samples, sampling.axis_points, self.bvh.device)
        ray = self.samples - foot
        dist = np.linalg.norm(ray, axis=1)
        direction = ray / np.maximum(dist, 1e-300)[:, None]
        face = self.bvh.cast(foot, direction)
        first = np.full(len(foot), np.inf)
        ok = face >= 0
        first[ok] = ray_plane_distance(foot[ok], direction[ok], self.bvh.vertices[self.bvh.faces[face[ok]]])
        reached = float(np.mean(first >= dist - 1e-7 * self.diagonal))
        return {"outside": self.outside(sampling), "misses": float(sampling.filled.mean()),
                "multi_hits": float(multi.mean()), "flipped": float(flipped.mean()), "folds": folds(sampling),
                "hausdorff": hausdorff, "unreached": 1.0 - reached}

    def full(self, sampling):
        """The same measures from the sampling's :class:`morph.SamplingReport`."""
        report = sampling.report
        return {"outside": self.outside(sampling), "misses": report.misses / report.half_lines,
                "multi_hits": report.multi_hits / report.half_lines,
                "flipped": report.flipped_faces / len(sampling.faces), "folds": folds(sampling),
                "hausdorff": report.fidelity.hausdorff, "unreached": 1.0 - report.reached_area}


def _ring_zero_up(sampling):
    """The unit direction ``(3,)`` of section 0's largest radius (the angle refined between
    grid angles by a parabola through the largest and its neighbours), made normal to the
    axis's first segment: the start's normal plane on any grid with more sections."""
    grid = sampling.grid
    m = grid.angles
    radii = sampling.distance[1 + grid.cap_rings * m + np.arange(m)]
    return _across_start(sampling.axis, _direction_at(sampling.axis_frames[0], _peak(radii) * 2.0 * np.pi / m))


def _across_start(axis, up):
    """``up`` without its component along the first segment of ``axis``, of unit length."""
    t = axis.points[1] - axis.points[0]
    t = t / np.linalg.norm(t)
    up = up - np.dot(up, t) * t
    return up / np.linalg.norm(up)


#: Values within this share of the largest tie for :func:`_peak`, won by the first: the
#: two equal radii of a symmetric object must not be told apart by rounding.
PEAK_TIE = 1e-9


def _peak(values):
    """Index of the largest of circular ``values`` (ties within :data:`PEAK_TIE` go to the
    first), refined by a parabola through it and its neighbours: a float in [0, m)."""
    top = float(values.max())
    j = int(np.flatnonzero(values >= top - PEAK_TIE * max(abs(top), float(np.abs(values).max())))[0])
    a, b, c = values[j - 1], values[j], values[(j + 1) % len(values)]
    bend = a - 2.0 * b + c
    shift = 0.5 * (a - c) / bend if bend < 0.0 else 0.0
    return (j + float(np.clip(shift, -0.5, 0.5))) % len(values)


def _direction_at(frame, theta):
    return np.cos(theta) * frame[:, 1] + np.sin(theta) * frame[:, 2]


def _conventional(axis):
    """``axis`` run so that its chord's largest component is positive (as default_axis)."""
    chord = axis.points[-1] - axis.points[0]
    if chord[np.argmax(np.abs(chord))] < 0.0:
        return Axis(axis.points[::-1], axis.up)
    return axis


# ----------------------------------------------------------------------------------------
# The two calls
# ----------------------------------------------------------------------------------------


#: Two straight candidates whose ends are this close, times the diagonal, are one: the
#: earlier is kept.
SAME = 0.02


def candidates(mesh, kind="auto", device=None, bvh=None):
    """The candidate axes of ``mesh`` for ``kind``: ``([(name, Axis), ...], bvh, body)``,
    without near-duplicates (:data:`SAME`)."""
    if kind not in KINDS:
        accepted = ", ".join(repr(k) for k in KINDS)
        raise InputError(f"axis kind must be one of {accepted}, got {kind!r}")
    bvh = SurfaceBVH.of(mesh, device) if bvh is None else bvh
    body = solid(mesh, bvh)
    spine = skeleton_path(body)
    found = []
    if kind in ("auto", "straight"):
        found += straight_candidates(mesh, bvh, body, spine)
    if kind in ("auto", "curved"):
        found += curved_candidates(spine, bvh, body.spacing, body)
    kept = []
    for name, axis in found:
        axis = _conventional(axis)
        if not any(_same(axis, other, bvh.diagonal) for _, other in kept):
            kept.append((name, axis))
    return kept, bvh, body


def _same(a, b, diagonal):
    """Whether two candidates are one: straight lines whose ends are within :data:`SAME`
    of the diagonal, or curves with the very same points (two curves as close may still
    bend differently)."""
    if len(a.points) != len(b.points):
        return False
    if len(a.points) > 2:
        return a.points.tobytes() == b.points.tobytes()
    return float(np.abs(a.points - b.points).max()) <= SAME * diagonal


def _no_inside(mesh, body):
    """Why a mesh may hold no axis, where that is plain: it is flat, or encloses nothing."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    centred = vertices - vertices.mean(axis=0)
    thickness = float(np.linalg.svd(centred, compute_uv=False)[-1]) / np.sqrt(len(vertices)) if len(vertices) > 2 else 0.0
    if thickness <= 1e-9 * diagonal:
        return " (all its vertices lie in one plane: it has no inside)"
    if not body.inside.any():
        return " (it encloses no volume: it is open, or its faces turn inwards)"
    return ""


def _kind_phrase(kind):
    return "an axis" if kind == "auto" else f"a {kind} axis"


def fit_candidates(mesh: MeshLike, kind: str = "auto", grid: Grid | None = None,
                   device: DeviceLike = None) -> list[Candidate]:
    """Every candidate axis of ``mesh`` for ``kind``, sampled on ``grid`` and scored, in the
    order they were made; the one :func:`fit_axis` returns has ``chosen`` set.

    Each candidate holds its probe sampling, its measures and score (lower is better), and
    whether its measures come from the full report (``full``: the best :data:`FINALISTS`
    by the quick measures). Raises as :func:`fit_axis` does.
    """
    mesh = load_mesh(mesh)
    ensure_searchable(mesh)
    grid = PROBE_GRID if grid is None else grid
    if not isinstance(grid, Grid):
        raise InputError(f"grid must be a morph.Grid, got {type(grid).__name__}")
    found, bvh, body = candidates(mesh, kind, device)
    if not found:
        raise InputError(f"cannot fit {_kind_phrase(kind)}: no candidate line lies inside the mesh{_no_inside(mesh, body)}; "
                         "give an axis")
    scorer = Scorer(mesh, bvh, body)
    tried = []
    for name, axis in found:
        sampling, refused = _probe(mesh, axis, grid, bvh)
        if sampling is not None:
            measures = scorer.quick(sampling)
            tried.append(Candidate(name, axis, sampling, refused, measures, _score(measures, refused)))
    if not tried:
        raise InputError(f"cannot fit {_kind_phrase(kind)}: every candidate's sampling failed; give an axis")
    finalists = sorted(range(len(tried)), key=lambda i: (tried[i].score, i))[:FINALISTS]
    for i in finalists:
        # The finalists are sampled again with the up they are returned with, so that the
        # report scores the very axis fit_axis gives.
        up = Axis(tried[i].axis.points, _ring_zero_up(tried[i].sampling))
        sampling, refused = _probe(mesh, up, grid, bvh)
        if sampling is not None:
            tried[i].axis, tried[i].sampling, tried[i].refused = up, sampling, refused
        tried[i].measures = scorer.full(tried[i].sampling)
        tried[i].score = _score(tried[i].measures, tried[i].refused)
        tried[i].full = True
    least = min(tried[i].score for i in finalists)
    tried[min(i for i in finalists if tried[i].score <= least + TIE)].chosen = True
    return tried


def fit_axis(mesh: MeshLike, kind: str = "auto", grid: Grid | None = None, device: DeviceLike = None) -> Axis:
    """An axis for ``mesh``, the best of straight and curved candidates by their sampling.

    Parameters
    ----------
    mesh : trimesh.Trimesh, (vertices, faces) or a mesh file path
    kind : "auto" (default: every candidate), "straight" or "curved"
    grid : Grid, the probe grid each candidate is sampled on (default ``Grid(16, 32, 4)``)
    device : Warp device, default CUDA when available, else CPU

    Candidates (:func:`candidates`): straight lines along the three principal directions
    of the surface through its centroid, through the deepest points of slabs across the
    longest one, and through the curve skeleton, each reaching :data:`REACHES` of its
    inside stretch; curved polylines along the skeleton's spine, smoothed twice, with
    their ends pulled in to two depths. Each is sampled on ``grid`` with
    ``on_miss="fill"``; quick measures (:data:`QUICK_SAMPLES` surface samples) rank them,
    the full :class:`morph.SamplingReport` of the best :data:`FINALISTS` decides, by the
    weighted sum :data:`WEIGHTS` of the shares of missed and multi-hit half-lines, flipped
    faces, folds and outside sections, the Hausdorff distance and the unreached area,
    plus :data:`PENALTIES` for any miss or outside section (:func:`fit_candidates` gives
    them all). Scores within :data:`TIE` go to the earlier (simpler) candidate; nothing is
    random, so the same input gives the same axis.

    The axis's ``up`` points where the winner's section 0 has its largest radius, so that
    two objects' angles 0 tend to agree (:func:`match_axes` makes them agree).

    Returns
    -------
    Axis, run so that its chord's largest component is positive; a curved one has
    :data:`CURVE_POINTS` points.

    Raises
    ------
    InputError
        for a malformed mesh, an unknown ``kind`` (naming the accepted ones), or a mesh
        with no candidate inside it.
    """
    return next(c for c in fit_candidates(mesh, kind, grid, device) if c.chosen).axis


def _probed(mesh, axis, grid, bvh):
    sampling, _ = _probe(mesh, axis, grid, bvh)
    if sampling is None:
        raise InputError("cannot match the axes: the sampling around an axis failed; give both axes")
    return sampling


def radius_profile(sampling):
    """Mean distance of each ring of ``sampling`` from the axis, poles included, from the
    start pole to the end pole, over its mean: ``(rings + 2,)``, so two objects of
    different sizes compare."""
    grid = sampling.grid
    d = sampling.distance
    rings = np.concatenate([d[:1], d[1:-1].reshape(grid.rings, grid.angles).mean(axis=1), d[-1:]])
    return rings / max(float(rings.mean()), 1e-300)


def angular_profile(sampling):
    """The cylinder's radii summed over sections, per angle, centred and of unit norm: ``(m,)``."""
    grid = sampling.grid
    d = sampling.distance[1:-1].reshape(grid.rings, grid.angles)[grid.cap_rings:grid.cap_rings + grid.sections]
    r = d.sum(axis=0)
    r = r - r.mean()
    norm = float(np.linalg.norm(r))
    return r / norm if norm > 0.0 else r


def oriented(reference, mesh, axis, grid, bvh):
    """``axis`` of ``mesh`` turned to the sampling ``reference`` of the other object: reversed
    where its radius profile matches the reference's better backwards, and its ``up`` at
    the angle where the circular cross-correlation of the two angular profiles peaks."""
    sampling = _probed(mesh, Axis(axis.points), grid, bvh)
    want, have = radius_profile(reference), radius_profile(sampling)
    forward, backward = float(np.sum((want - have) ** 2)), float(np.sum((want - have[::-1]) ** 2))
    if backward < forward * (1.0 - 1e-9):
        axis = Axis(axis.points[::-1])
        sampling = _probed(mesh, axis, grid, bvh)
    a, b = angular_profile(reference), angular_profile(sampling)
    m = grid.angles
    shifts = np.arange(m)
    correlation = b[(np.arange(m)[None, :] + shifts[:, None]) % m] @ a  # [s] = sum_j a_j b_(j+s)
    return Axis(axis.points, _across_start(axis, _direction_at(sampling.axis_frames[0],
                                                               _peak(correlation) * 2.0 * np.pi / m)))


def match_axes(source_mesh: MeshLike, source_axis: AxisLike | None, target_mesh: MeshLike,
               target_axis: AxisLike | None, grid: Grid | None = None, device: DeviceLike = None) -> tuple[Axis, Axis]:
    """The axes of a morph from ``source_mesh`` to ``target_mesh``, fitted where not given and
    turned to each other.

    An axis given (an Axis, an (m, 3) array or an axis-file path) is kept as it is. Where
    one is None it is fitted (:func:`fit_axis`) and then oriented to the other:

    - its start: the two objects' radius profiles along their axes (the mean radius of
      each ring of a sampling on ``grid``, over its mean, :func:`radius_profile`) are
      compared forwards and backwards, and the fitted axis is reversed where backwards
      matches better;
    - its angle 0: its ``up`` is put at the shift that maximises the circular
      cross-correlation of the two objects' radii per angle (summed over the sections,
      :func:`angular_profile`), refined between grid angles, so that a morph of an object
      into a turned copy of itself turns instead of twisting.

    Where both are None the source's fitted axis is the reference and the target's is
    turned to it. ``grid`` is the probe grid (default ``Grid(16, 32, 4)``).

    Returns
    -------
    (source Axis, target Axis)

    Raises
    ------
    InputError for a malformed mesh or axis, or where no axis can be fitted.
    """
    source_mesh, target_mesh = load_mesh(source_mesh), load_mesh(target_mesh)
    grid = PROBE_GRID if grid is None else grid
    if not isinstance(grid, Grid):
        raise InputError(f"grid must be a morph.Grid, got {type(grid).__name__}")
    if source_axis is not None and target_axis is not None:
        return as_axis(source_axis), as_axis(target_axis)
    source = fit_axis(source_mesh, grid=grid, device=device) if source_axis is None else as_axis(source_axis)
    target = fit_axis(target_mesh, grid=grid, device=device) if target_axis is None else as_axis(target_axis)
    if target_axis is None:
        bvh = SurfaceBVH.of(target_mesh, device)
        reference = _probed(source_mesh, source, grid, SurfaceBVH.of(source_mesh, device))
        return source, oriented(reference, target_mesh, target, grid, bvh)
    bvh = SurfaceBVH.of(source_mesh, device)
    reference = _probed(target_mesh, target, grid, SurfaceBVH.of(target_mesh, device))
    return oriented(reference, source_mesh, source, grid, bvh), target
