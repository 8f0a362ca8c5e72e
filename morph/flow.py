"""Sampling through a flow: objects that are not star-shaped around their axis.

The report's sampling needs every half-line to cross the surface once. Legs, ears and
handles break that. Here the *object* is deformed instead of the half-lines:

1. conformalized mean curvature flow (Kazhdan, Solomon and Ben-Chen, SGP 2012) rounds the
   surface, with its connectivity, step by step; the axis rides along, each of its points a
   fixed mean value combination of the input's vertices (Ju, Schaefer and Warren 2005);
2. at the first step where the flowed surface is star-shaped around the flowed axis (every
   input triangle keeps its orientation when seen in the axis' parameter lattice (ρ, θ)),
   each input vertex gets the lattice coordinates of its flowed position; folds that the
   flow keeps step after step (a sharp crease) are laid out again where they are
   (:func:`_unfolded`); small separate parts (an eye) are left out (:data:`FLOW_PARTS_LEFT`);
3. the flow shrinks thin parts exponentially in their length over their girth: where some
   face holds more than :data:`morph.layout.LAYOUT_CONTRAST` times its share of the sphere
   (the cow's legs and tail, 1e22), the lattice is first laid out again, one to one, by
   convex combinations reweighted towards equal area (:mod:`morph.layout`); then
   flow-based cartograms
   (Gastner, Seguy and More, PNAS 2018), integrated backwards and composed, carry the grid's
   vertices, without folding, to where every cell holds about the same input area (less
   towards the poles, as a sphere's bands do), rings drawn across each other near a pole
   spread again to nest around it (:func:`_untangled_poles`); where that leaves flipped faces, the first
   spread of the density raised to one of :data:`RELAXED_EXPONENTS` that flips fewer and
   reaches as much of the surface is kept instead (:func:`spread_grid`), so that a leg's
   cells keep their shape too;
4. each grid vertex is located among the input triangles in the lattice, and its sampled
   point is the same barycentric combination of that triangle's corners on the *input*;
   a quad whose usual split gives a face facing against the input, and whose other split
   does not, is split the other way (:func:`unflipping_diagonals`); the grid is pushed out
   of the fans that close an open input's holes, which hold no input (:func:`_pushed_off_holes`);
   a vertex of a face still facing against the input, or crossing another, moves part of
   the way to a neighbour on the sphere where that leaves fewer such faces around it
   (:func:`_unflipped`).

So every sampled vertex lies on the input, the map is one to one, and the rest of the
method (features, common topology, interpolation) is unchanged: the adjustment locates
sharp edges in the grid through the same map backwards (:class:`FlowMap`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.fft as fft
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
import warp as wp

from . import constants
from .axis import Axis
from .device import launch_items, resolve
from .edges import parts_and_euler, unique_edges
from .errors import SamplingError
from .layout import LAYOUT_CONTRAST, area_balanced_layout, face_contrast, poles_kept
from .search import SurfaceBVH, barycentric_of, ray_plane_distance


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """The cotangent Laplacian ``(V, V)``, negative semi-definite: ``L_ij = (cot α + cot β) / 2``
    for each edge, ``L_ii = -sum_j L_ij``. Cotangents of nearly flat angles are clamped so
    that slivers do not make the matrix indefinite."""
    tri = vertices[faces]
    count = len(vertices)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = faces[:, (k + 1) % 3], faces[:, (k + 2) % 3], k
        a = tri[:, (k + 1) % 3] - tri[:, o]
        b = tri[:, (k + 2) % 3] - tri[:, o]
        cot = np.einsum("fd,fd->f", a, b) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1), 1e-300)
        cot = np.clip(cot, -1e3, 1e3) * 0.5
        rows += [i, j]
        cols += [j, i]
        vals += [cot, cot]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    off = sp.coo_matrix((vals, (rows, cols)), shape=(count, count)).tocsr()
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()


def mass_diagonal(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Barycentric vertex areas ``(V,)``: a third of each incident triangle's area."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return np.bincount(faces.ravel(), np.repeat(area / 3.0, 3), minlength=len(vertices))


def mean_value_weights(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, device=None) -> np.ndarray:
    """Mean value coordinates ``(P, V)`` of ``points (P, 3)`` inside the closed triangle mesh
    (Ju, Schaefer and Warren, 2005), rows summing to 1: each point is the same combination of
    the vertices wherever they move, so an axis stays inside a surface that flows. Each
    face's share is a kernel item (:func:`kernels.flow.mean_value_face_weights`); the shares
    are summed per vertex in one fixed order (``np.bincount``)."""
    from kernels import flow as flow_kernels

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    vertices = np.asarray(vertices, dtype=np.float64)
    device = resolve(device)
    shares = wp.empty((len(points), len(faces)), dtype=wp.vec3d, device=device)
    launch_items(flow_kernels.mean_value_face_weights, len(points) * len(faces),
                 [wp.array(points, dtype=wp.vec3d, device=device), wp.array(vertices, dtype=wp.vec3d, device=device),
                  wp.array(np.ascontiguousarray(faces, dtype=np.int32), dtype=wp.vec3i, device=device)],
                 [shares], device)
    shares = shares.numpy()
    out = np.zeros((len(points), len(vertices)))
    for row, x in enumerate(points):
        dist = np.linalg.norm(vertices - x, axis=1)
        if np.min(dist) < 1e-12:
            out[row, np.argmin(dist)] = 1.0
            continue
        out[row] = np.bincount(faces.ravel(), shares[row].ravel(), minlength=len(vertices))
        out[row] /= out[row].sum()
    return out


def lift(u: np.ndarray, v: np.ndarray, rings: int, angles: int) -> np.ndarray:
    """Lattice coordinates to the unit sphere, ``(K, 3)``: ``u`` in [0, R] from the start pole
    (``u = ρ + 1``, ``R = rings + 1``) to the end pole, ``v`` in angle cells (period
    ``angles``). The lattice wraps and closes at the poles there, as the grid does."""
    phi = np.pi * np.asarray(u) / (rings + 1)
    lam = 2.0 * np.pi * np.asarray(v) / angles
    return np.stack([np.sin(phi) * np.cos(lam), np.sin(phi) * np.sin(lam), -np.cos(phi)], axis=-1)


def unlift(p: np.ndarray, rings: int, angles: int) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`lift` for points on (or near) the unit sphere: ``(u, v)``, v in [0, angles)."""
    r = np.linalg.norm(p, axis=-1)
    phi = np.arccos(np.clip(-p[..., 2] / np.maximum(r, 1e-300), -1.0, 1.0))
    lam = np.mod(np.arctan2(p[..., 1], p[..., 0]), 2.0 * np.pi)
    return phi * (rings + 1) / np.pi, lam * angles / (2.0 * np.pi)


def reversed_faces(sphere: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,) bool``: faces whose lifted triangle turns the wrong way (or is flat) seen from
    the sphere's centre: there the lattice map folds."""
    tri = sphere[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return np.einsum("fd,fd->f", normal, tri.sum(axis=1)) <= 0.0


def split_pinches(faces: np.ndarray) -> np.ndarray:
    """``(V',) int64``: for each corner fan of the surface, the input vertex it belongs to.

    A vertex where two sheets touch (a pinch: its faces form two or more fans that share no
    edge) is split into one vertex per fan, so that a closed surface pinched at a point is a
    sphere again. Returns the input vertex of each new vertex; the new faces are
    ``fans[corner]`` as :func:`fan_faces` gives them.
    """
    return fan_faces(faces)[1]


def fan_faces(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(faces (F, 3), source (V',))``: ``faces`` renumbered with one vertex per corner fan
    (see :func:`split_pinches`) and, per new vertex, the input vertex it copies."""
    count = len(faces)
    corners = np.arange(3 * count).reshape(count, 3)
    links = []
    for k in range(3):  # edge (k, k+1) of each face, with its two corners
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        key = np.minimum(a, b) * (faces.max() + 1) + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        links.append((key[order], order, k))
    keys = np.concatenate([x[0] for x in links])
    face_of = np.concatenate([x[1] for x in links])
    first = np.concatenate([faces[x[1], x[2]] for x in links])
    second = np.concatenate([faces[x[1], (x[2] + 1) % 3] for x in links])
    slot_a = np.concatenate([np.full(len(x[0]), x[2]) for x in links])
    order = np.argsort(keys, kind="stable")
    keys, face_of, first, second, slot_a = keys[order], face_of[order], first[order], second[order], slot_a[order]
    pair = np.flatnonzero(keys[1:] == keys[:-1])  # the two faces of a manifold edge
    rows, cols = [], []
    for i, j in ((pair, pair + 1),):
        for end in (first, second):
            vertex = end[i]
            ci = corners[face_of[i], np.argmax(faces[face_of[i]] == vertex[:, None], axis=1)]
            cj = corners[face_of[j], np.argmax(faces[face_of[j]] == vertex[:, None], axis=1)]
            rows.append(ci)
            cols.append(cj)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * count, 3 * count))
    _, label = csgraph.connected_components(graph, directed=False)
    # A vertex's first fan keeps its index; further fans (pinches) are numbered after the
    # input's vertices, in order of their first corner, so the result does not depend on labels.
    _, first_corner, fan = np.unique(label, return_index=True, return_inverse=True)
    owner = faces.ravel()[first_corner]
    order = np.lexsort((first_corner, owner))
    leading = np.ones(len(order), dtype=bool)
    leading[1:] = owner[order][1:] != owner[order][:-1]
    index = np.empty(len(order), dtype=np.int64)
    extra = order[~leading]
    index[order[leading]] = owner[order[leading]]
    index[extra] = faces.max() + 1 + np.arange(len(extra))
    new_faces = index[fan].reshape(count, 3)
    source = np.arange(faces.max() + 1 + len(extra))
    source[index[extra]] = owner[extra]
    return new_faces, source


def filled_holes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The surface with each hole closed by a fan around a new vertex at its boundary's
    centroid: ``(vertices (V', 3), faces (F', 3), holes)``; the first F faces and V vertices
    are the input's. Expects one fan per vertex (:func:`fan_faces`), so that every boundary
    vertex starts one boundary edge."""
    directed = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)
    # One integer per undirected edge (as morph.edges does): row-wise unique is far slower.
    base = int(faces.max()) + 1 if faces.size else 1
    key = directed.min(axis=1).astype(np.int64) * base + directed.max(axis=1)
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    rim = directed[counts[inverse] == 1]
    following = dict(zip(rim[:, 1].tolist(), rim[:, 0].tolist()))  # holes run against the faces' edges
    new_vertices, new_faces = [vertices], [faces]
    holes = 0
    while following:
        start = min(following)
        loop = [start]
        while following.get(loop[-1], start) != start:
            loop.append(following.pop(loop[-1]))
        following.pop(loop[-1], None)
        centre = len(vertices) + holes
        new_vertices.append(vertices[loop].mean(axis=0, keepdims=True))
        ring = np.array(loop)
        new_faces.append(np.stack([ring, np.roll(ring, -1), np.full(len(ring), centre)], axis=1))
        holes += 1
    return np.concatenate(new_vertices), np.concatenate(new_faces), holes


#: The axis rides the flow by this many of its points at most (mean value coordinates cost
#: a pass over the faces each); it serves only to place the lattice on the flowed surface.
FLOW_AXIS_POINTS = 12
#: A face of the flowed surface whose lattice image holds at most this share of the sphere's
#: area per face has collapsed (:func:`collapsed_faces`).
FLOW_COLLAPSED = 1e-12
#: Flow steps, each of ``FLOW_STEP`` times the surface's area, tried before giving up.
FLOW_MAX_STEPS = 40
#: A flow whose lattice has folded the same faces or more for this many steps has stalled
#: there (a sharp crease of the input that a conformal flow keeps): the folds are smoothed
#: out of the lattice where they are (:func:`_unfolded`).
FLOW_STALL = 3
#: The rings of neighbours around a stalled fold that :func:`_unfolded` lays out again, at
#: most: each try doubles them, from one.
UNFOLD_RINGS = 8
#: The time step of the flow, relative to the surface's area (scale-free: the cotangent
#: Laplacian has no units, the mass matrix has those of area).
FLOW_STEP = 1e-3
#: Faces added to close an open surface for the flow count with this share of their area
#: in the sampling density, so that few half-lines land on what is not the input.
FILL_WEIGHT = 1e-3
#: Largest error, in lattice cells, of one step of the cartogram's integration.
CARTOGRAM_TOLERANCE = 0.25
#: The most a step of the cartogram's integration grows over the one before: going back
#: towards the input's density the field sharpens, and a step grown more is mostly refused.
CARTOGRAM_GROWTH = 1.5
#: The density is flattened until its remaining contrast decays below this factor.
CARTOGRAM_DECAY = 1e-4
#: The cartogram stops this long (in squared lattice cells) before the input's density: it
#: equalizes the density blurred over about a cell, as a grid of cells can only follow it,
#: and the sharpest, slowest part of the integration is skipped.
CARTOGRAM_BLUR = 1.0
#: Cartograms composed at most, each equalizing what the ones before left (:func:`equalizing_maps`).
CARTOGRAM_PASSES = 8
#: A density whose largest cell holds less than this many times the mean needs no pass (at
#: 8 a leg of the quadruped is left a pass short at 128 x 256: 1.7% of its surface unreached).
CARTOGRAM_FLAT = 4.0
#: The powers of the input's density the cartograms equalize, in this order, where equal
#: area (power 1) leaves flipped faces (:func:`spread_grid`). Power 0 would keep the flow's
#: conformal lattice (a leg gets a handful of half-lines: a spike); 1 gives every cell the
#: same input area, but not the same shape: a tube the lattice sees as a disk gets few
#: half-lines around its girth near its tip and crowded ones at its base, and grid
#: triangles across much of its girth come out as chords through it, facing inwards.
#: Between the two, area distortion is traded against angle distortion, as spherical
#: parametrizations that balance them do (measured on the quadruped at 128 x 256 before
#: any vertex was moved off a flipped face (:func:`_unflipped`): 356 flipped faces at 1, 6
#: at 0.8, Hausdorff 0.8% and 1.1% of its diagonal; at 64 x 128, 45 at 1, none at 0.8 but
#: 2.8% less of its surface reached, 9 at 0.9 with more of it reached; the cow at 128 x
#: 256, 606 at 1, 190 at 0.95, 2.5% less reached at 0.9; with the moves, the quadruped
#: flips none at 0.8, the cow 11 at 0.95).
RELAXED_EXPONENTS = (0.8, 0.9, 0.95)
#: The relaxed spread is kept only where it reaches as much of the surface as equal area
#: does, less at most this share of its area.
RELAXED_REACH = 0.005
#: The least share of a cylinder cell's area a cell next to a pole is to get (:func:`polar_target`).
POLAR_FLOOR = 0.05
#: A floor under the density, relative to its mean, so that the velocity -∇ρ/ρ is finite.
DENSITY_FLOOR = 1e-3
#: Near the poles the lattice has no angle: within this many rings, motion along the angle
#: fades out so that the fans around the poles keep their order.
POLE_TAPER = 2.0


@dataclass(frozen=True)
class FlowInfo:
    """How a sampling through the flow was made.

    Attributes
    ----------
    steps : flow steps until the surface was star-shaped around its axis
    seconds : time of the flow and the cartogram, wall clock
    holes : holes of an open input closed for the flow (the sampled points stay on the input)
    pinches : vertices where two sheets touch, split for the flow
    collapsed : share of the input's area in thin parts the flow collapsed below floating
        point (:func:`collapsed_faces`): few or no half-lines reach them
    exponent : the power of the input's density the grid was spread to equal: 1 (equal
        area), or one of :data:`RELAXED_EXPONENTS` where that flipped fewer faces
        (:func:`spread_grid`)
    parts_left, share_left : separate small parts of the input left out of the flow, and
        their share of its area (:data:`FLOW_PARTS_LEFT`): no half-line reaches them
    layout_rounds : rounds of the area-balanced layout of the lattice
        (:func:`morph.layout.area_balanced_layout`) where the flow shrank thin parts beyond
        what the cartograms spread; 0 where the flow's own lattice was kept
    """

    steps: int
    seconds: float
    holes: int = 0
    pinches: int = 0
    collapsed: float = 0.0
    exponent: float = 1.0
    parts_left: int = 0
    share_left: float = 0.0
    layout_rounds: int = 0


def obstacle(mesh) -> str:
    """Why ``mesh`` cannot be flowed to a star shape, ``""`` where it can: the flow needs one
    connected surface of genus 0 (holes are closed for it, pinches split)."""
    surface = prepared(mesh)
    if surface.crowded_edges:
        count = surface.crowded_edges
        return f"{count} of its edges {'has' if count == 1 else 'have'} more than two faces"
    parts, chi = parts_and_euler(surface.faces)
    if parts > 1:
        return (f"it has {parts} separate parts, the smaller ones {surface.share_left:.0%} of its area (the flow "
                f"leaves out at most {FLOW_PARTS_LEFT:.0%})")
    genus = (2 - chi) // 2
    if genus:
        return f"it has genus {genus} (a through-hole) and cannot be flowed to a star shape"
    return ""


@dataclass
class _Surface:
    """The input made ready for the flow: one fan per vertex, holes closed."""

    vertices: np.ndarray  # (V', 3), the input's vertices (copied per fan), then the holes' centres
    faces: np.ndarray  # (F', 3), the input's faces in order, then the holes' fans
    source: np.ndarray  # (V',) input vertex of each vertex (-1 for a hole's centre)
    input_faces: int
    holes: int
    pinches: int
    crowded_edges: int  # edges of more than two faces: no surface to flow (holes not closed then)
    kept: np.ndarray | None = None  # (input_faces,) the input face of each of the first faces; None: all, in order
    left: np.ndarray | None = None  # input faces of the separate parts left out of the flow (FLOW_PARTS_LEFT)
    parts_left: int = 0
    share_left: float = 0.0  # their share of the input's area (where too large to leave: of all but the largest part)

    def input_face(self, face):
        """The input faces of faces ``face (K,)`` of the surface (each among its first ``input_faces``)."""
        return face if self.kept is None else self.kept[face]


#: The last surface :func:`prepared` made, for the mesh object it was made of: the choice of
#: ``through="auto"`` and the flow read the same one.
_LAST_PREPARED: list = []


def prepared(mesh) -> _Surface:
    """``mesh`` made ready for the flow: one vertex per corner fan, holes closed by fans."""
    faces_in = np.asarray(mesh.faces)
    key = (id(mesh), hash(mesh))  # trimesh hashes its arrays' contents, kept up to date as they change
    if _LAST_PREPARED and _LAST_PREPARED[0] == key:
        return _LAST_PREPARED[1]
    faces, source = fan_faces(faces_in)
    pinches = len(source) - len(np.unique(source))
    crowded = int((unique_edges(faces)[1] > 2).sum())
    vertices, closed, holes = np.asarray(mesh.vertices, dtype=np.float64)[source], faces, 0
    parts = _parts(vertices, faces) if not crowded else None
    if parts is not None and parts.kept is not None:
        used = np.unique(faces[parts.kept])
        renumber = np.full(len(source), -1, dtype=np.int64)
        renumber[used] = np.arange(len(used))
        closed, source, vertices = renumber[faces[parts.kept]], source[used], vertices[used]
    inner = len(closed)
    if not crowded:
        vertices, closed, holes = filled_holes(vertices, closed)
    surface = _Surface(vertices, closed, np.concatenate([source, np.full(holes, -1)]), inner, holes, pinches,
                       crowded)
    if parts is not None:
        surface.kept, surface.left, surface.parts_left, surface.share_left = parts
    _LAST_PREPARED[:] = [key, surface]
    return surface


#: Separate parts of an input holding together at most this share of its area (an eye, a
#: button) are left out of the flow: it takes the largest part alone, and the report counts
#: what is left out as not reached.
FLOW_PARTS_LEFT = 0.1


class _Parts(NamedTuple):
    kept: np.ndarray | None  # (K,) faces of the largest part, where the others may be left out
    left: np.ndarray | None  # the faces of the others
    count: int  # the others
    share: float  # their share of the area


def _parts(vertices, faces):
    """Of the surface ``faces (F, 3)`` (one vertex per corner fan), the largest part by area
    and the others (:class:`_Parts`); None where it is one part. ``kept`` is None where the
    others hold more than :data:`FLOW_PARTS_LEFT` of the area."""
    count = len(vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    parts, label = csgraph.connected_components(graph, directed=False)
    part = label[faces[:, 0]]
    others = len(np.unique(part)) - 1
    if not others:
        return None
    area = np.bincount(part, mass_face_areas(vertices, faces), minlength=parts)
    largest = int(np.argmax(area))
    share = 1.0 - float(area[largest] / max(area.sum(), 1e-300))
    if share > FLOW_PARTS_LEFT:
        return _Parts(None, None, others, share)
    return _Parts(np.flatnonzero(part == largest), np.flatnonzero(part != largest), others, share)


def _lattice(x, faces, axis, weights, grid, device):
    """Lattice coordinates ``(u (V,), v (V,))`` of the flowed surface ``x`` around the flowed
    axis, the number of faces the lattice folds (None where the axis left the surface) and
    the faces it collapses ``(F,) bool`` (:func:`collapsed_faces`; not counted as folds)."""
    from .parameters import ParameterMap

    moved = Axis(weights @ x, up=axis.up)
    plain = _plain_vertices(x, faces, moved, grid, device)
    if plain is None:
        return None, None, None, None
    located = ParameterMap(*plain, grid, device)
    rho, theta = located.locate(x)
    u, v = rho + 1.0, theta * grid.angles / (2.0 * np.pi)
    sphere = lift(u, v, grid.rings, grid.angles)
    collapsed = collapsed_faces(sphere, faces)
    return u, v, int((reversed_faces(sphere, faces) & ~collapsed).sum()), collapsed


def _plain_vertices(x, faces, axis, grid, device):
    """``(vertices (V, 3), axis points (n, 3), axis frames (n, 3, 3))`` of the rays' sampling
    of the flowed surface ``(x, faces)`` around ``axis``, as ``morph.sample(...,
    through="rays")`` makes it; None where the axis has left the surface: a half-line
    misses it, or first meets it entering (the flowed surface is closed, its faces wound
    one way). The surface is the flow's own, already closed and cleaned: it is searched as
    it is, without the checks and diagnoses a user's mesh gets (a third of a flow step's
    time on the bunny)."""
    from .frames import rotation_minimizing_frames
    from .sampling import starting_outside
    from .search import hits_to_numpy

    points = axis.resample(grid.sections)
    frames = rotation_minimizing_frames(points, axis.up)
    hits = hits_to_numpy(SurfaceBVH(x, faces, device).search("auto").hits(points, frames, grid))
    tri = x[faces]
    volume = np.einsum("fd,fd->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    if np.any(starting_outside(hits, volume)):
        return None
    return hits["vertices"], points, frames


def collapsed_faces(sphere: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,) bool``: faces whose lifted triangle's area is at most :data:`FLOW_COLLAPSED` of
    the sphere's area per face. A conformal flow shrinks a long thin part (a tail) by a
    factor exponential in its length over its width, so that its triangles fall below
    floating point: their orientation is rounding, no longer a fold the flow can undo; they
    get no share of the grid they could be told apart in."""
    tri = sphere[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return area <= FLOW_COLLAPSED * 4.0 * np.pi / len(faces)


#: A surface where at least this share of the vertices have six neighbours is regular, as a
#: subdivided one is (spot and the cow subdivided twice: 0.99 and 0.97; the bunny's scan
#: 0.75, spot and the cow themselves 0.78 and 0.50): see :func:`_factor_options`.
REGULAR_VALENCE = 0.9


def _factor_options(faces, count):
    """SuperLU's options for the flow's systems on a surface of ``count`` vertices and
    ``faces (F, 3)``. The systems are symmetric positive definite: minimum degree ordering
    on A + A^T, factored without pivoting, fills least, and factors a scan soonest (the
    bunny's 35k vertices: 2.2 s over its five steps, against 4.4 s with SuperLU's default
    column ordering, on a 2-core Xeon); but on a regular surface (:data:`REGULAR_VALENCE`)
    the default ordering, filling more, factors two to three times sooner (spot and the
    cow subdivided to 47k vertices: 2.2 s over two steps against 4.7 s; 4.3 s over five
    against 9.5 s)."""
    edges, _ = unique_edges(faces)
    valence = np.bincount(edges.ravel(), minlength=count)
    if np.mean(valence == 6) >= REGULAR_VALENCE:
        return {}
    return {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}


def flowed_lattice(surface: _Surface, axis, grid, device=None, max_steps: int = FLOW_MAX_STEPS):
    """Flow ``surface`` by conformalized mean curvature until the axis' lattice holds it
    without a fold (:func:`collapsed_faces` aside); returns ``(u (V,), v (V,), steps,
    collapsed (F,) bool)``, its vertices' lattice coordinates and the faces it collapsed.

    Each step solves ``(M(t) - dt L0) x(t + dt) = M(t) x(t)`` (``L0`` the cotangent Laplacian
    of the input, ``M`` the lumped mass of the current surface), then restores the centre
    and area (the flow shrinks; the lattice does not care, the solver's conditioning does).

    Raises SamplingError naming the steps taken and the folds left when ``max_steps`` do
    not make it star-shaped.
    """
    x = surface.vertices.copy()
    faces = surface.faces
    area = float(mass_diagonal(x, faces).sum())
    laplacian = cotangent_laplacian(x, faces)
    carried_axis = Axis(axis.resample(min(len(axis.points), FLOW_AXIS_POINTS)), up=axis.up)
    weights = mean_value_weights(carried_axis.points, x, faces, device)
    folds, history = None, []
    options = _factor_options(faces, len(x))
    for step in range(1, max_steps + 1):
        mass = mass_diagonal(x, faces)
        system = (sp.diags(mass) - FLOW_STEP * area * laplacian).tocsc()
        factor = spla.splu(system, **options)
        x = factor.solve(mass[:, None] * x)
        mass = mass_diagonal(x, faces)
        x = (x - mass @ x / mass.sum()) * np.sqrt(area / mass.sum())
        u, v, folds, collapsed = _lattice(x, faces, carried_axis, weights, grid, device)
        if folds == 0:
            return u, v, step, collapsed
        history.append(np.inf if folds is None else folds)  # None: the axis left the surface
        if folds is not None and len(history) > FLOW_STALL and min(history[-FLOW_STALL - 1:]) == history[-FLOW_STALL - 1]:
            unfolded = _unfolded(u, v, faces, collapsed, grid)
            if unfolded is not None:
                return *unfolded, step, collapsed
    left = "the axis left the flowed surface" if folds is None else f"the lattice still folds {folds} faces"
    raise SamplingError(f"the flow did not make the object star-shaped around its axis in {max_steps} steps ({left}); "
                        "fit another axis (morph.fit_axis) or sample through rays (through=\"rays\", --through rays)")


def _unfolded(u, v, faces, collapsed, grid):
    """Lattice coordinates ``(u, v)`` with the folded faces (:func:`reversed_faces`, those
    ``collapsed (F,) bool`` aside) laid out again, or None where that does not unfold them.

    Each fold's neighbourhood (its vertices and 1, 2, 4 ... :data:`UNFOLD_RINGS` rings of
    neighbours) is drawn on the sphere's tangent plane at its centre, its rim held, its
    inner vertices each at the mean of its neighbours (Tutte's embedding, one to one where
    the rim is convex), and lifted back; a try is kept only where no face of the lattice is
    left folded. The vertices keep their order around the sphere elsewhere, so the map
    stays one to one, only no longer conformal there.
    """
    sphere = lift(u, v, grid.rings, grid.angles)
    folded = reversed_faces(sphere, faces) & ~collapsed
    adjacency = _adjacency(faces, len(sphere)).astype(np.float64)
    inside = np.zeros(len(sphere), dtype=bool)
    inside[faces[folded].ravel()] = True
    grown, rings = 0, 1
    while rings <= UNFOLD_RINGS:
        for _ in range(rings - grown):
            inside |= (adjacency @ inside) > 0
        grown, rings = rings, 2 * rings
        out = _laid_out(sphere, adjacency, inside)
        if out is not None and not (reversed_faces(out, faces) & ~collapsed).any():
            moved = np.any(out != sphere, axis=1)  # the others keep their coordinates to the bit
            u, v = u.copy(), v.copy()
            u[moved], v[moved] = unlift(out[moved], grid.rings, grid.angles)
            return u, v
    return None


def _laid_out(sphere, adjacency, inside):
    """``sphere (V, 3)`` with the vertices ``inside (V,) bool`` each at the mean of its
    neighbours on the tangent plane at their centre (the others held), or None where they
    span more than that plane shows (:class:`_Tangent`)."""
    out = sphere.copy()
    index = np.flatnonzero(inside)
    parts, label = csgraph.connected_components(adjacency[index][:, index], directed=False)
    for part in range(parts):
        region = np.zeros(len(sphere), dtype=bool)
        region[index[label == part]] = True
        rim = ((adjacency @ region) > 0) & ~region
        centre = sphere[region].mean(axis=0)
        if not rim.any() or np.linalg.norm(centre) < 1e-9:
            return None
        plane = _Tangent(centre / np.linalg.norm(centre))
        near = np.flatnonzero(region | rim)
        flat = plane.of(sphere[near])
        if flat is None:
            return None
        local = adjacency[near][:, near]
        laplacian = (sp.diags(np.asarray(local.sum(axis=1)).ravel()) - local).tocsr()
        held, free = rim[near], region[near]
        solved = spla.spsolve(laplacian[free][:, free].tocsc(), -(laplacian[free][:, held] @ flat[held]))
        out[near[free]] = plane.lifted(np.asarray(solved).reshape(-1, 2))
    return out


def density_shape(grid) -> tuple[int, int]:
    """The density's cells ``(rows, cols)``: about one per lattice cell, ``R = rings + 1`` from
    pole to pole and m around, rounded up to lengths the FFT is fast for."""
    return fft.next_fast_len(grid.rings + 1, real=True), fft.next_fast_len(grid.angles, real=True)


def lattice_density(sphere: np.ndarray, faces: np.ndarray, weight: np.ndarray, grid) -> np.ndarray:
    """``(rows, cols)`` (:func:`density_shape`) input area per density cell, from ``weight
    (F,)`` (each face's area) spread over each face's lattice image by seeded points: at least
    one per face, four per lattice cell it covers."""
    rings, angles = grid.rings, grid.angles
    rows, cols = density_shape(grid)
    tri = sphere[faces]
    spherical = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    u = unlift(tri.mean(axis=1), rings, angles)[0]
    cell = (np.pi / (rings + 1)) * (2.0 * np.pi / angles) * np.maximum(np.sin(np.pi * u / (rings + 1)), 1e-3)
    count = np.clip(np.ceil(4.0 * spherical / cell), 1, 4096).astype(np.int64)
    face = np.repeat(np.arange(len(faces)), count)
    rng = np.random.default_rng(0)
    r1, r2 = rng.random(len(face)), rng.random(len(face))
    s = np.sqrt(r1)
    points = np.einsum("kc,kcd->kd", np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1), tri[face])
    u, v = unlift(points, rings, angles)
    row = np.clip((u * (rows / (rings + 1))).astype(np.int64), 0, rows - 1)
    col = np.clip((v * (cols / angles)).astype(np.int64), 0, cols - 1)
    cells = np.bincount(row * cols + col, (weight / count)[face], minlength=rows * cols)
    return cells.reshape(rows, cols)


class _Diffusion:
    """The density's diffusion ρ(t) on the lattice (Neumann across the poles' rows, periodic
    in the angle), solved spectrally, and the cartogram's velocity ``-∇ρ/ρ`` at time t, in
    lattice units (one ring, one angle step).

    ``density (rows, cols)`` covers u in [0, R] and v in [0, m); its size is the lattice's
    rounded up to lengths the FFT is fast for (193 rings is prime: 10x slower).

    The field's transforms run in single precision, three times faster than in double on
    these sizes (half the bytes through the cache). Their rounding is about 1e-7 of the
    density's root mean square, and the density is at least :data:`DENSITY_FLOOR` of its
    mean: even a part holding 1e4 times the mean in one cell leaves the velocity a few
    percent off where the density is floor, against the integration's own tolerance of a
    quarter of a cell per step (:data:`CARTOGRAM_TOLERANCE`). The points themselves move
    in double precision."""

    def __init__(self, density, extent):
        rows, cols = density.shape
        self.extent = extent  # (R, m), lattice units covered by the rows and columns
        rho = density / density.mean() + DENSITY_FLOOR
        self.coefficients = fft.rfft(fft.dct(rho, axis=0), axis=1).astype(np.complex64)
        kp = np.pi * np.arange(rows) / extent[0]
        kq = 2.0 * np.pi * np.arange(cols // 2 + 1) / extent[1]
        # The wavenumbers in the field's precision: across the rows, around (times i), squared.
        self.kp, self.ikq = kp.astype(np.float32), (1j * kq).astype(np.complex64)
        self.k2 = (kp[:, None] ** 2 + kq[None, :] ** 2).astype(np.float32)
        self.cols = cols
        ring = (np.arange(rows) + 0.5) * extent[0] / rows
        taper = np.clip(np.minimum(ring, extent[0] - ring) / POLE_TAPER, 0.0, 1.0)[:, None]
        self.taper = np.ascontiguousarray(np.broadcast_to(taper, (rows, cols)), dtype=np.float32)
        self.end = np.log(1.0 / CARTOGRAM_DECAY) / min(kp[1], kq[1]) ** 2

    def velocity(self, t):
        """``(rows, cols, 2)`` float64: (du/dt, dv/dt) at the cells' centres."""
        at = self.coefficients * np.exp(self.k2 * np.float32(-t))
        # ρ, ∂ρ/∂u (the sine series' coefficients shifted down a row) and ∂ρ/∂v: their inverse
        # transforms around, at once, then along.
        spectra = np.empty((3, *at.shape), dtype=at.dtype)
        spectra[0] = at
        spectra[1, -1] = 0.0
        np.multiply(-self.kp[1:, None], at[1:], out=spectra[1, :-1])
        np.multiply(at, self.ikq[None, :], out=spectra[2])
        rows = fft.irfft(spectra, self.cols, axis=2, workers=-1)
        rho, d_v = fft.idct(rows[0::2], axis=1, workers=-1)
        d_u = fft.idst(rows[1], axis=0, workers=-1)
        # Diffusion keeps ρ above its floor; the floor's half guards the rounding.
        scale = self.taper / np.maximum(rho, np.float32(0.5 * DENSITY_FLOOR))
        out = np.empty((*rho.shape, 2))
        np.multiply(d_u, -scale, out=out[..., 0])
        np.multiply(d_v, -scale, out=out[..., 1])
        return out


class _Points:
    """Lattice points ``(K, 2)`` on the CPU as a Warp ``vec2d`` array read and written in place
    by the cartogram's kernels (:mod:`kernels.flow`), beside its numpy view."""

    def __init__(self, count):
        self.device = resolve("cpu")
        self.array = wp.empty(count, dtype=wp.vec2d, device=self.device)
        self.values = self.array.numpy()  # a view: the kernels' writes show here


def _shared_vec2d(a):
    """``a (K, 2)`` or ``(rows, cols, 2)`` as a Warp ``vec2d`` array on the CPU sharing its
    memory (contiguous float64; the kernels only read it)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    return wp.array(a, dtype=wp.vec2d, device=resolve("cpu"), copy=False)


def _field_scales(field, extent):
    rows, cols = field.shape[:2]
    return float(rows / extent[0]), float(cols / extent[1])


def _bilinear(field, points, extent, sign=1.0):
    """``sign`` times ``field (rows, cols, 2)`` at lattice points ``points (K, 2)``
    (cell-centred samples covering ``extent``), periodic in v: ``(K, 2)``
    (:func:`kernels.flow.field_at`, on the CPU: it is called some hundred times per cartogram
    on a few ten thousand points)."""
    from kernels import flow as flow_kernels

    out = _Points(len(points))
    launch_items(flow_kernels.field_at, len(points),
                 [_shared_vec2d(field), _shared_vec2d(points), float(sign), *_field_scales(field, extent)], [out.array], out.device)
    return out.values


def _advected(diffusion, p, start, stop, extent):
    """Points ``p (K, 2)`` carried by the cartogram's velocity from time ``start`` to ``stop``
    (either way): Heun steps (the Euler step's end corrected by the velocity there), each as
    long as the gap between the Euler and Heun displacements allows (at most
    :data:`CARTOGRAM_TOLERANCE` lattice cells). The field at a step's end starts the next
    step, so that a step costs one field (three inverse transforms) and one kernel
    (:func:`kernels.flow.heun_step`, which moves the points into a second buffer, kept
    where the step is). Returns the points and the steps taken."""
    from kernels import flow as flow_kernels

    sign = 1.0 if stop > start else -1.0
    t, dt = start, abs(stop - start) / 8.0
    count = len(p)
    points, slope, moved, moved_slope = (_Points(count) for _ in range(4))
    points.values[:] = p
    error = wp.empty(count, dtype=wp.float64, device=points.device)
    field = diffusion.velocity(t)
    scales = (*_field_scales(field, extent), float(extent[0]), float(extent[1]))
    launch_items(flow_kernels.field_at, count, [_shared_vec2d(field), points.array, sign, *scales[:2]], [slope.array],
                 points.device)
    steps = 0
    while sign * (stop - t) > 0.0:
        dt = min(dt, sign * (stop - t))
        field = diffusion.velocity(t + sign * dt)
        last = not sign * (stop - (t + sign * dt)) > 0.0
        launch_items(flow_kernels.heun_step, count,
                     [_shared_vec2d(field), points.array, slope.array, dt, sign, *scales, int(not last)],
                     [moved.array, moved_slope.array, error], points.device, items_per_unit=2)
        gap = 0.5 * dt * float(np.sqrt(np.max(error.numpy())))
        if gap > CARTOGRAM_TOLERANCE and dt > 1e-9 * diffusion.end:
            dt *= max(0.9 * np.sqrt(CARTOGRAM_TOLERANCE / gap), 0.2)
            continue
        points, moved, slope, moved_slope = moved, points, moved_slope, slope
        # The field changes at a rate set by the time itself (its modes decay as exp(-k² t)):
        # the next step is scaled by where it starts, then by the error.
        scale = (t + sign * dt) / t if t > 0.0 else 1.0
        t += sign * dt
        steps += 1
        dt *= scale * min(0.9 * np.sqrt(CARTOGRAM_TOLERANCE / max(gap, 1e-12)), CARTOGRAM_GROWTH)
    return points.values.copy(), steps


def equalized(density: np.ndarray, u: np.ndarray, v: np.ndarray, extent) -> tuple[np.ndarray, np.ndarray, int]:
    """Where lattice points ``(u, v)`` of the equal-density lattice come from in the flowed one.

    The flow-based cartogram (Gastner, Seguy and More, 2018) moves every point with the
    velocity ``-∇ρ/ρ`` of the diffusing density until it is flat; a flow of a smooth field
    never folds. Integrated backwards, from flat to the input's density (blurred over
    :data:`CARTOGRAM_BLUR`), it carries the grid's vertices to where they must sample the
    flowed surface so that each grid cell gets about the same input area.

    ``density (rows, cols)`` covers ``extent = (R, m)``. Returns ``(u, v, steps)``, u in
    [0, R], v in [0, m).
    """
    diffusion = _Diffusion(density, extent)
    p, steps = _advected(diffusion, np.stack([u, v], axis=1), diffusion.end, CARTOGRAM_BLUR, extent)
    return p[:, 0], p[:, 1], steps


def _face_density(sphere, faces, weight, grid):
    """``(F,)`` input weight per lattice area of each face of the lifted surface: the area
    of its corners' (u, v) triangle, angles unwrapped across the seam; a face around a pole,
    whose angles span the whole turn, from its spherical area instead."""
    u, v = unlift(sphere, grid.rings, grid.angles)
    fu, fv = u[faces], v[faces]
    half = grid.angles / 2.0
    fv = fv[:, [0]] + (fv - fv[:, [0]] + half) % grid.angles - half
    lattice = 0.5 * np.abs((fu[:, 1] - fu[:, 0]) * (fv[:, 2] - fv[:, 0]) - (fu[:, 2] - fu[:, 0]) * (fv[:, 1] - fv[:, 0]))
    polar = np.ptp(fv, axis=1) > half / 2.0
    if np.any(polar):
        cell = (np.pi / (grid.rings + 1)) * (2.0 * np.pi / grid.angles)
        top = np.sin(np.pi * fu[polar].max(axis=1) / (grid.rings + 1))
        lattice[polar] = mass_face_areas(sphere, faces[polar]) / (cell * np.maximum(top, 1e-6))
    return weight / np.maximum(lattice, 1e-300)


class _Composite:
    """The backward cartograms made so far, carrying points of the latest equal-area lattice
    onto the flowed one: through the latest map exactly, then through all the ones before it
    at once, by interpolating where they took the centres of the density's cells (so that
    each pass costs one map, not all of them)."""

    def __init__(self, shape, extent):
        self.shape, self.extent = shape, extent
        rows, cols = shape
        cu = (np.arange(rows) + 0.5) * extent[0] / rows
        cv = (np.arange(cols) + 0.5) * extent[1] / cols
        self.centres = np.stack(np.meshgrid(cu, cv, indexing="ij"), axis=-1).reshape(-1, 2)
        self.maps = []
        self.before = None  # (rows, cols, 2) displacement the maps before the latest give each centre
        self._centres_carried = None  # the centres carried by the maps so far, once computed

    def add(self, diffusion):
        """Take one more map: the one that carries the next lattice onto the latest."""
        if self.maps:
            self.before = self._unwrapped(self._carried_centres() - self.centres).reshape(*self.shape, 2)
        self.maps.append(diffusion)
        self._centres_carried = None

    def _carried_centres(self):
        if self._centres_carried is None:
            self._centres_carried = self.carry(self.centres)
        return self._centres_carried

    def carry(self, points):
        """``points (K, 2)`` of the latest lattice, where they lie in the flowed one: ``(K, 2)``."""
        latest = self.maps[-1]
        p = _advected(latest, points, latest.end, CARTOGRAM_BLUR, self.extent)[0]
        if self.before is not None:
            p = p + _bilinear(self.before, p, self.extent)
            p[:, 0] = np.clip(p[:, 0], 0.0, self.extent[0])
            p[:, 1] = np.mod(p[:, 1], self.extent[1])
        return p

    def _unwrapped(self, d):
        """``d (..., 2)`` differences of lattice points, their angles taken across the seam the
        short way (in place)."""
        d[..., 1] = (d[..., 1] + self.extent[1] / 2) % self.extent[1] - self.extent[1] / 2
        return d

    def density(self, locate, face_density):
        """``(rows, cols)`` input density over the latest lattice: the cells' centres carried
        onto the flowed one, the face under each read, times the area the cell covers there
        (from the carried neighbours' differences: periodic around, one-sided at the poles)."""
        rows, cols = self.shape
        points = self._carried_centres()
        density = face_density[locate(points[:, 0], points[:, 1])].reshape(rows, cols)
        p = points.reshape(rows, cols, 2)
        unwrapped = self._unwrapped
        ahead, behind = unwrapped(np.roll(p, -1, axis=1) - p), unwrapped(p - np.roll(p, 1, axis=1))
        along_v = (ahead + behind) / 2.0
        up = unwrapped(np.diff(p, axis=0))
        along_u = np.concatenate([up[:1], (up[1:] + up[:-1]) / 2.0, up[-1:]])
        area = np.abs(along_u[..., 0] * along_v[..., 1] - along_u[..., 1] * along_v[..., 0])
        return density * area


def equalizing_maps(flowed_object, grid, device=None, exponent=1.0):
    """The backward cartograms that take the equal-area lattice to the flowed one: the first
    equalizes the flowed density at the resolution of a cell; each next one the density
    that remains, read through the maps before it, so that parts the flow shrank below a cell
    (a leg's tip) are resolved once the first maps have grown them. Applied last to first
    (:func:`carried`), they never fold: each is the flow of a smooth field.

    ``flowed_object`` is a :class:`Flowed`; ``exponent`` the power of its density equalized
    (1: equal area). (One map for two objects' summed densities spreads
    neither well where their parts lie apart in the lattice: each object gets its own.)
    """
    extent = (grid.rings + 1, grid.angles)
    shape = density_shape(grid)
    reader = _DensityReader(flowed_object, grid, device, exponent)
    composite = _Composite(shape, extent)
    target = polar_target(shape, grid)
    density = reader.lattice() / target
    while density.max() >= CARTOGRAM_FLAT * density.mean():
        composite.add(_Diffusion(density, extent))
        if len(composite.maps) == CARTOGRAM_PASSES:
            break
        density = composite.density(reader.locate, reader.face_density) / target
    return composite


def polar_target(shape, grid) -> np.ndarray:
    """``(rows, cols)`` the share of input area each density cell is to get, relative to the
    cylinder's: 1 on the cylinder, shrinking on the caps as a sphere's bands do towards its
    poles (``sin`` of the polar angle), so that the rings around a pole stay close to it and
    its fan's triangles short, as on the report's own caps. Not below :data:`POLAR_FLOOR`."""
    rows, cols = shape
    u = (np.arange(rows) + 0.5) * (grid.rings + 1) / rows
    polar = np.pi / 2.0 * np.minimum(u, grid.rings + 1 - u) / (grid.cap_rings + 1)
    share = np.clip(np.sin(np.minimum(polar, np.pi / 2.0)), POLAR_FLOOR, 1.0)
    return np.broadcast_to(share[:, None], (rows, cols))


class _DensityReader:
    """A flowed object's density on the lattice, over its own area (raised to
    ``exponent``), and the faces under lattice points."""

    def __init__(self, flowed, grid, device, exponent=1.0):
        self.flowed, self.grid = flowed, grid
        total = float(flowed.weight.sum())
        self.weight = flowed.weight / total
        self.bvh = flowed.sphere_bvh(device)
        self.exponent = exponent
        self.face_density = _face_density(flowed.sphere, flowed.surface.faces, self.weight, grid) ** exponent

    def lattice(self):
        return lattice_density(self.flowed.sphere, self.flowed.surface.faces, self.weight, self.grid) ** self.exponent

    def locate(self, u, v):
        directions = lift(u, v, self.grid.rings, self.grid.angles)
        face = self.bvh.cast(np.zeros_like(directions), directions)
        lost = face < 0
        if np.any(lost):
            face[lost] = self.bvh.closest_faces(directions[lost])
        return face


def carried(composite, u, v):
    """Lattice points ``(u, v)`` of the equal-area lattice carried onto the flowed one by the
    maps of :func:`equalizing_maps` (none: where they are): ``(u, v)``."""
    if not composite.maps:
        return u, v
    p = composite.carry(np.stack([u, v], axis=1))
    return p[:, 0], p[:, 1]


def grid_lattice(grid) -> tuple[np.ndarray, np.ndarray]:
    """``(u (V,), v (V,))``: the grid's own vertices in the lattice (ring r at u = r + 1)."""
    u = np.concatenate([[0.0], grid.vertex_ring[1:-1] + 1.0, [grid.rings + 1.0]])
    return u, grid.vertex_angle.astype(np.float64)


class _Carrier:
    """Carries points of the flowed sphere back onto the input: the input triangle and
    barycentric weights ``(face (K,), weights (K, 3))`` under unit points ``directions (K,
    3)``, by rays from the sphere's centre against the lifted surface ``sphere (V', 3)`` of
    ``surface``, searched by ``bvh``, its :class:`morph.search.SurfaceBVH`. A point on a
    hole's fan moves to that hole's rim, on the input."""

    def __init__(self, surface, sphere, bvh):
        self.surface, self.sphere, self.bvh = surface, sphere, bvh

    def __call__(self, directions):
        surface, bvh = self.surface, self.bvh
        origins = np.zeros_like(directions)
        face = bvh.cast(origins, directions)
        if np.any(face < 0):  # rounding between two lifted triangles: take the nearest
            lost = face < 0
            face[lost] = bvh.closest_faces(directions[lost])
        tri = self.sphere[surface.faces[face]]
        distance = ray_plane_distance(origins, directions, tri)
        weights = barycentric_of(directions * distance[:, None], tri[:, 0], tri[:, 1], tri[:, 2])
        fan = face >= surface.input_faces
        if np.any(fan):
            face[fan], weights[fan] = _on_rim(surface, face[fan], weights[fan])
        return surface.input_face(face), weights


def _on_rim(surface, face, weights):
    """Points on holes' fans ``(face, weights)`` moved to the rim edge they face, expressed on
    the input face of that edge. A fan ``(a, b, centre)`` keeps ``(w_a, w_b)`` renormalised."""
    rim = surface.faces[face][:, :2]
    share = weights[:, :2].sum(axis=1, keepdims=True)
    kept = np.where(share > 0.0, weights[:, :2] / np.where(share > 0.0, share, 1.0), 0.5)
    # The input face whose directed edge (b, a) the fan's rim edge (a, b) runs against.
    inner = surface.faces[: surface.input_faces]
    count = int(surface.faces.max()) + 1
    keys = (inner * count + np.roll(inner, -1, axis=1)).ravel()  # face f, slot k: edge (k, k+1)
    order = np.argsort(keys, kind="stable")
    at = order[np.searchsorted(keys[order], rim[:, 1] * count + rim[:, 0])]
    out_face, slot = np.divmod(at, 3)
    out_weights = np.zeros((len(face), 3))
    rows = np.arange(len(face))
    out_weights[rows, slot] = kept[:, 1]
    out_weights[rows, (slot + 1) % 3] = kept[:, 0]
    return out_face, out_weights


@dataclass
class Flowed:
    """One object flowed to a star shape: its surface for the flow, the lattice coordinates of
    its vertices lifted to the sphere ``(V', 3)``, each face's weight in the density (its
    area; a hole's fan a :data:`FILL_WEIGHT` of it) and how the flow went."""

    surface: _Surface
    sphere: np.ndarray
    weight: np.ndarray
    steps: int
    seconds: float
    collapsed: float = 0.0
    layout_rounds: int = 0  # rounds of :func:`morph.layout.area_balanced_layout`; 0: the flow's own lattice
    _bvhs: dict = field(default_factory=dict, repr=False, compare=False)

    def sphere_bvh(self, device) -> SurfaceBVH:
        """The :class:`morph.search.SurfaceBVH` of the lifted surface ``(sphere, surface.faces)``
        on ``device``, built once: every spread's cartograms and carrier search it."""
        device = resolve(device)
        if device.alias not in self._bvhs:
            self._bvhs[device.alias] = SurfaceBVH(self.sphere, self.surface.faces, device)
        return self._bvhs[device.alias]


def flowed(mesh, axis, grid, device=None, max_steps: int = FLOW_MAX_STEPS) -> Flowed:
    """``mesh`` flowed until star-shaped around ``axis`` in ``grid``'s lattice.

    Raises SamplingError where the mesh cannot be flowed (:func:`obstacle`) or the flow does
    not make it star-shaped within ``max_steps``.
    """
    start = time.perf_counter()
    why = obstacle(mesh)
    if why:
        raise SamplingError(f"cannot sample through the flow: {why}; sample through rays (through=\"rays\", "
                            "--through rays)")
    surface = prepared(mesh)
    u, v, steps, collapsed = flowed_lattice(surface, axis, grid, device, max_steps)
    sphere = lift(u, v, grid.rings, grid.angles)
    weight = mass_face_areas(surface.vertices, surface.faces)
    weight[surface.input_faces:] *= FILL_WEIGHT
    rounds = 0
    if face_contrast(sphere, surface.faces, weight).max() > LAYOUT_CONTRAST:
        laid_out = area_balanced_layout(surface.vertices, surface.faces, sphere, weight)
        if laid_out is not None:
            ends = _axis_ends(surface, axis, grid, device)
            sphere, rounds = poles_kept(surface.vertices, surface.faces, sphere, laid_out[0], ends), laid_out[1]
            collapsed = collapsed_faces(sphere, surface.faces)
    area = weight[:surface.input_faces]  # the input's own faces, not scaled as the fans are
    share = float(area[collapsed[:surface.input_faces]].sum() / max(area.sum(), 1e-300))
    return Flowed(surface, sphere, weight, steps, time.perf_counter() - start, share, rounds)


def _axis_ends(surface, axis, grid, device=None):
    """``[start, end]``: where the half-lines from the axis' extremities along its end
    tangents first meet ``surface`` (a :class:`_Surface`), the points the report's poles
    sample, ``(3,)`` each; None for one that misses."""
    from .frames import section_tangents

    points = axis.resample(grid.sections)
    tangents = section_tangents(points)
    origins, directions = points[[0, -1]], np.stack([-tangents[0], tangents[-1]])
    face = SurfaceBVH(surface.vertices, surface.faces, device).cast(origins, directions)
    distance = ray_plane_distance(origins, directions, surface.vertices[surface.faces[np.maximum(face, 0)]])
    return [None if f < 0 else o + t * d for f, o, t, d in zip(face, origins, distance, directions)]


def sample_hits(mesh, axis, grid, device=None, max_steps: int = FLOW_MAX_STEPS, bvh=None, lattice=None,
                points=None):
    """Sample ``mesh`` through the flow: ``(face (V,), weights (V, 3), FlowInfo, FlowMap,
    FlowLattice)`` for every grid vertex, the input triangle and barycentric weights of its
    sampled point; the map locates points of the input in the grid as the sampling does
    (features); the lattice is what spreading the grid again needs. ``bvh`` is the input's
    SurfaceBVH where the caller has one.

    ``lattice`` (a :class:`FlowLattice` of this mesh, axis and grid) spreads again what
    was flowed and spread once, with the grid's vertices at ``points = (u (V,), v (V,))``
    of the equal-area lattice instead of their own (:mod:`morph.registration`): the flow
    and the cartograms are not made again.

    Raises SamplingError where the mesh cannot be flowed (:func:`obstacle`) or the flow does
    not make it star-shaped within ``max_steps``.
    """
    start = time.perf_counter()
    if lattice is None:
        state = flowed(mesh, axis, grid, device, max_steps)
        start = time.perf_counter()
        spread = spread_grid(mesh, state, grid, device)
        seconds = state.seconds + time.perf_counter() - start
    else:
        state = lattice.state
        spread = _repaired(_spread(mesh, state, grid, device, lattice.exponent, lattice.maps, points), device)
        seconds = lattice.seconds + time.perf_counter() - start
    info = FlowInfo(steps=state.steps, seconds=seconds, holes=state.surface.holes, pinches=state.surface.pinches,
                    collapsed=state.collapsed, exponent=spread.exponent, parts_left=state.surface.parts_left,
                    share_left=state.surface.share_left, layout_rounds=state.layout_rounds)
    bvh = SurfaceBVH.of(mesh, device) if bvh is None else bvh
    return (spread.face, spread.weights, info,
            FlowMap(bvh, state, lift(spread.u, spread.v, grid.rings, grid.angles), grid),
            FlowLattice(state, spread.maps, spread.exponent, seconds))


@dataclass(eq=False)
class FlowLattice:
    """What a sampling through the flow was spread with: the flowed object (a
    :class:`Flowed`), the cartograms of its spread (:func:`equalizing_maps`), the power of
    the density they equalize and the seconds the flow and spread took; enough to spread
    the grid again with its vertices moved (:func:`sample_hits` with ``lattice``)."""

    state: Flowed
    maps: object = field(repr=False)
    exponent: float
    seconds: float


@dataclass
class Spread:
    """The grid spread over a flowed object: its vertices' lattice points ``u, v (V,)`` on the
    flowed sphere, the input face ``face (V,)`` and barycentric ``weights (V, 3)`` of each
    one's sampled point, the power of the density equalized, the sampled surface ``points
    (V, 3)``, ``faces (F, 3)`` (its quads split as :func:`unflipping_diagonals` says) and
    how many of its faces face against the input."""

    u: np.ndarray
    v: np.ndarray
    face: np.ndarray
    weights: np.ndarray
    exponent: float
    points: np.ndarray
    faces: np.ndarray
    flipped: int
    net: object = field(default=None, repr=False)  # the _Net and _Carrier it was made with, for _repaired
    carrier: object = field(default=None, repr=False)
    maps: object = field(default=None, repr=False)  # the cartograms (equalizing_maps) it was carried by


def _spread(mesh, state, grid, device, exponent, maps=None, points=None):
    u, v, net, carrier, maps = _carried_net(mesh, state, grid, device, exponent, maps, points)
    return Spread(u, v, net.face, net.weights, exponent, net.points, net.faces, int(net.flipped().sum()), net, carrier,
                  maps)


def _repaired(spread, device):
    """``spread`` with vertices of its flipped and crossing faces moved (:func:`_unflipped`),
    where there are some and at most :data:`UNFLIP_MOST` of its faces."""
    from .report import Crossings

    net = spread.net
    crossings = Crossings(net.points, net.faces, device)
    crossed = crossings.of(np.arange(len(net.faces)), net.points[net.faces])  # each pair from both sides
    if not 0 < spread.flipped + crossed.sum() // 2 <= UNFLIP_MOST * len(net.faces):
        return spread
    net = _unflipped(net, spread.carrier, device, (crossings, crossed))
    u, v = net.lattice(spread.u, spread.v)
    return Spread(u, v, net.face, net.weights, spread.exponent, net.points, net.faces, int(net.flipped().sum()),
                  maps=spread.maps)


def _carried_net(mesh, state, grid, device, exponent, maps=None, points=None):
    """``(u (V,), v (V,), net, carrier, maps)``: the grid's lattice points (or ``points``, ``(u
    (V,), v (V,))`` of the equal-area lattice) spread to the density to the power
    ``exponent`` by the cartograms ``maps`` (made here where None: :func:`equalizing_maps`),
    the grid so carried onto ``mesh`` (a :class:`_Net`), the :class:`_Carrier` that carried
    it and the maps."""
    maps = equalizing_maps(state, grid, device, exponent) if maps is None else maps
    u, v = _centred_poles(*carried(maps, *(grid_lattice(grid) if points is None else points)), grid)
    u, v = _pushed_off_holes(*_untangled_poles(u, v, grid), state, grid)
    carrier = _Carrier(state.surface, state.sphere, state.sphere_bvh(device))
    sphere = lift(u, v, grid.rings, grid.angles)
    return u, v, _Net(mesh, grid, sphere, *carrier(sphere)), carrier, maps


class _Net:
    """The grid carried onto the input: its vertices' unit points on the flowed sphere
    ``sphere (V, 3)``, input faces ``face (V,)``, barycentric ``weights (V, 3)`` and sampled
    ``points (V, 3)``, its triangles ``faces (F, 3)`` (quads split as
    :func:`unflipping_diagonals` says) and which vertices have moved since it was made."""

    def __init__(self, mesh, grid, sphere, face, weights):
        from .report import outward_normals

        self.mesh, self.grid = mesh, grid
        self.sphere, self.face, self.weights = sphere.copy(), face.copy(), weights.copy()
        self.moved = np.zeros(len(sphere), dtype=bool)
        self.crossings = None  # a morph.report.Crossings of the faces, where faults are to count them
        self.corners = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
        self.size = float(np.linalg.norm(np.ptp(np.asarray(mesh.vertices), axis=0)))  # the diagonal
        self.normals = outward_normals(mesh)
        self.points = np.einsum("kc,kcd->kd", weights, self.corners[face])
        self.split()

    def split(self):
        none = np.zeros(self.grid.quad_count, dtype=np.int8)
        self.faces = self.grid.triangulate(unflipping_diagonals(self.mesh, self.points, self.face, self.grid, none))

    def flipped(self):
        """``(F,) bool``: faces facing against the input beneath them."""
        from .report import faces_against

        return faces_against(self.normals, self.points[self.faces], self.face[self.faces])

    def flat(self, triangles):
        """``(K,) bool``: which of ``triangles (K, 3, 3)`` are degenerate, as the report
        measures them (:func:`morph.report.face_problems`)."""
        area = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]),
                                    axis=1)
        return area <= 1e-12 * self.size**2

    def faults(self, vertex, incident, moved=None):
        """``(K,)`` per vertex of ``vertex (K,)``: how many of the faces around it face against
        the input or are degenerate, and how many triangles they cross (where
        :attr:`crossings` is set), plus a hundred for each that folds on the sphere; with
        ``moved = (sphere (K, 3), face (K,), weights (K, 3))``, as they would be with each
        vertex moved there. ``incident`` is :func:`_incidence` of the faces."""
        from .report import faces_against

        counts = np.diff(incident.indptr)[vertex]
        owner = np.repeat(np.arange(len(vertex)), counts)
        first = np.repeat(incident.indptr[vertex] - (np.cumsum(counts) - counts), counts)
        around = incident.indices[first + np.arange(counts.sum())]
        faces = self.faces[around]
        sphere, points, face = self.sphere[faces], self.points[faces], self.face[faces]
        if moved is not None:
            here = faces == vertex[owner][:, None]
            row = np.broadcast_to(owner[:, None], faces.shape)[here]
            sphere[here], face[here] = moved[0][row], moved[1][row]
            points[here] = np.einsum("kc,kcd->kd", moved[2][row], self.corners[moved[1][row]])
        normal = np.cross(sphere[:, 1] - sphere[:, 0], sphere[:, 2] - sphere[:, 0])
        folded = np.einsum("fd,fd->f", normal, sphere.sum(axis=1)) <= 0.0
        bad = faces_against(self.normals, points, face) | self.flat(points)
        crossings = 0
        if self.crossings is not None:
            crossings = self.crossings.of(around, points)
        return np.bincount(owner, bad + crossings + 100.0 * folded, minlength=len(vertex))

    def move(self, vertex, sphere, face, weights, moved=True):
        """Vertices ``vertex (K,)`` to the sphere's points ``sphere (K, 3)`` on input faces
        ``face (K,)`` at ``weights (K, 3)``, marked ``moved`` (the split is not redone)."""
        self.sphere[vertex], self.face[vertex], self.weights[vertex] = sphere, face, weights
        self.points[vertex] = np.einsum("kc,kcd->kd", weights, self.corners[face])
        self.moved[vertex] = moved

    def lattice(self, u, v):
        """The lattice coordinates ``(u, v)`` of the vertices, those of the ones not moved as given."""
        u, v = u.copy(), v.copy()
        u[self.moved], v[self.moved] = unlift(self.sphere[self.moved], self.grid.rings, self.grid.angles)
        return u, v


#: Rounds of the search that moves the grid's vertices off flipped and crossing faces
#: (:func:`_unflipped`; on the cow and the bunny at 128 x 256 it stops sooner, stuck).
UNFLIP_ROUNDS = 10
#: The search is a local repair: a spread with more flipped faces and crossing pairs than
#: this share of its faces is left as it is (a milder spread does better, and the search's
#: long chords would make it slow: the taller quadruped's equal-area spread at 64 x 128,
#: 2067 flipped faces, took 250 s).
UNFLIP_MOST = 0.01
#: The shares of the way, on the flowed sphere, towards each of its neighbours that a vertex
#: of a flipped face is tried at.
UNFLIP_SHARES = (0.1, 0.2, 0.35, 0.5, 0.65, 0.8)


def _unflipped(net, carrier, device, crossings=None):
    """``net`` (a :class:`_Net`) with vertices of its flipped and crossing faces moved, on
    the flowed sphere, part of the way towards one of their neighbours, where that leaves
    fewer of the faces around them flipped, degenerate or crossing others, and none of them
    folded on the sphere.

    Carried back, a grid triangle is the chord of three points of the input: where the
    lattice's scale changes fast (a leg's root) or the input turns sharply within a cell (an
    ear's rim), a chord can face against the surface it spans, or pass through another,
    though the grid does not fold. A few rounds of a greedy search move one vertex of each
    such face at a time (never two neighbours in one round: the faces around a vertex are
    judged with the others where they are). Where the moves together leave more crossing
    pairs than there were, all are undone. Every vertex stays on the input, and the grid
    one to one on the sphere. ``crossings`` is ``(Crossings of the net, its count per face)``
    where the caller has them.
    """
    from .report import Crossings

    incident = _incidence(net.faces, len(net.sphere))
    neighbours = _adjacency(net.faces, len(net.sphere))
    start = (net.sphere.copy(), net.face.copy(), net.weights.copy())
    everything = np.arange(len(net.faces))
    if crossings is None:
        tested = Crossings(net.points, net.faces, device)
        crossings = tested, tested.of(everything, net.points[net.faces])
    net.crossings, crossed = crossings  # crossed: per face, as it started
    crossing, recheck = crossed > 0, None
    for _ in range(UNFLIP_ROUNDS):
        if recheck is not None:  # only faces that moved, or crossed, can have changed
            net.crossings.refit(net.points)
            crossing[recheck] = net.crossings.of(recheck, net.points[net.faces[recheck]]) > 0
        bad = np.unique(net.faces[net.flipped() | net.flat(net.points[net.faces]) | crossing])
        if not len(bad):
            break
        rows, cols = neighbours[bad].nonzero()
        owner = np.tile(bad[rows], len(UNFLIP_SHARES))
        share = np.repeat(UNFLIP_SHARES, len(rows))[:, None]
        tried = (1.0 - share) * net.sphere[owner] + share * net.sphere[np.tile(cols, len(UNFLIP_SHARES))]
        tried /= np.linalg.norm(tried, axis=1, keepdims=True)
        face, weights = carrier(tried)
        gain = (net.faults(bad, incident)[np.searchsorted(bad, owner)]
                - net.faults(owner, incident, (tried, face, weights)))
        better = np.flatnonzero(gain > 0)
        chosen = _independent(better[np.argsort(-gain[better], kind="stable")], owner, neighbours)
        if not len(chosen):
            break
        net.move(owner[chosen], tried[chosen], face[chosen], weights[chosen])
        recheck = np.union1d(np.flatnonzero(crossing), incident[owner[chosen]].indices)
    net.crossings = None
    if not net.moved.any():
        return net
    net.split()
    # Moves of two vertices apart in one round can make their faces cross, which later rounds
    # see; what cannot be undone that way is undone whole.
    if Crossings(net.points, net.faces, device).of(everything, net.points[net.faces]).sum() > crossed.sum():
        net.move(np.arange(len(net.sphere)), *start, moved=False)
        net.split()
    return net


def _incidence(faces, count):
    """``(V, F)`` CSR matrix: the faces around each vertex."""
    rows = faces.ravel()
    cols = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(count, len(faces)))


def _adjacency(faces, count):
    """``(V, V)`` CSR matrix, symmetric: the vertices each shares an edge of ``faces`` with."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    return ((graph + graph.T) > 0).tocsr()


def _independent(order, owner, neighbours):
    """Of candidate moves ``order`` (indices into ``owner``, best first), the first of each
    vertex, skipping any whose vertex or a neighbour of it moves already."""
    taken = np.zeros(neighbours.shape[0], dtype=bool)
    out = []
    for k in order.tolist():
        o = owner[k]
        if taken[o] or taken[neighbours.indices[neighbours.indptr[o]:neighbours.indptr[o + 1]]].any():
            continue
        taken[o] = True
        out.append(k)
    return np.array(out, dtype=np.int64)


def _centred_poles(u, v, grid):
    """Lattice points ``(u, v)`` of the grid's vertices with each pole moved to the middle of
    its first ring, seen from the sphere's centre: the cartograms carry the rings but not
    the poles, and a ring that drifted off its pole would wind its fan's triangles over it."""
    u, v, m = u.copy(), v.copy(), grid.angles
    for pole, ring in ((0, slice(1, 1 + m)), (len(u) - 1, slice(len(u) - 1 - m, len(u) - 1))):
        middle = lift(u[ring], v[ring], grid.rings, grid.angles).mean(axis=0)
        u[pole], v[pole] = unlift(middle, grid.rings, grid.angles)
    return u, v


#: A fold of the lattice this many cap rings from a pole at most, times the cap rings, is
#: untangled by :func:`_untangled_poles`.
POLE_BAND = 0.5


def _untangled_poles(u, v, grid):
    """Lattice points ``(u, v)`` of the grid's vertices with the rings nearest each pole
    spread again where their triangles fold on the sphere: each of those rings' vertices
    moves along the great circle from the pole to the vertex of the same angle on the first
    ring D beyond the fold whose points turn once around the pole in order, to share d / D
    of the way at ring d. Rings so placed nest around the pole, and a cartogram that drew
    two of them across each other near a pole (where its cells are smallest) no longer
    flips their faces. Poles whose rings do not fold, or only farther than
    :data:`POLE_BAND` of the cap rings, are left as they are."""
    m, rings, k = grid.angles, grid.rings, grid.cap_rings
    band = max(1, int(POLE_BAND * k))
    points = lift(u, v, rings, m)
    reversed_face = reversed_faces(points, grid.faces)
    out_u, out_v = u.copy(), v.copy()
    for pole, ring_at in ((0, lambda d: d - 1), (grid.vertex_count - 1, lambda d: rings - d)):
        ring_vertices = [1 + ring_at(d) * m + np.arange(m) for d in range(1, band + 2)]
        # The farthest ring a reversed face near the pole touches (faces of the pole's fan: ring 1).
        near = np.zeros(grid.vertex_count, dtype=np.int64)
        for d, vertices in enumerate(ring_vertices, start=1):
            near[vertices] = d
        near[pole] = 1
        touched = near[grid.faces[reversed_face]]
        inside = touched.min(axis=1) > 0
        if not inside.any():
            continue
        fold = int(touched[inside].max())
        outer = next((d for d in range(fold + 1, band + 2) if _turns_once(points[pole], points[ring_vertices[d - 1]])), None)
        if outer is None:
            continue
        moved = points.copy()
        target = points[ring_vertices[outer - 1]]
        for d in range(1, outer):
            moved[ring_vertices[d - 1]] = _slerp(points[pole], target, d / outer)
        band_faces = (near[grid.faces] > 0).all(axis=1) & (near[grid.faces] <= outer).all(axis=1)
        if reversed_faces(moved, grid.faces[band_faces]).any():
            continue
        for d in range(1, outer):
            out_u[ring_vertices[d - 1]], out_v[ring_vertices[d - 1]] = unlift(moved[ring_vertices[d - 1]], rings, m)
    return out_u, out_v


#: Around each closed hole, the grid vertices within this many times the rim's distance
#: (from the nearest point of the hole's slit, that way) are pushed out of it by
#: :func:`_pushed_off_holes`.
HOLE_PUSH = 2.0
#: The patch of lattice a hole holds is squeezed into a band this share of its radius wide
#: just outside its rim (so that the triangles that span the hole run near the rim, not
#: down the surface around it), the rest of the disk into the ring beyond. Measured on the
#: bunny at 128 x 256, pushed from each hole's centre before the vertex search (flipped
#: faces, crossing pairs, Hausdorff): 0.1 70, 320, 0.90%; 0.2
#: 48, 209, 0.88%; 0.3 45, 201, 0.95%; 0.5 (the disk in proportion) 58, 163, 1.01%; each
#: vertex on a fan sent to its rim instead, 83, 432, 0.92%.
HOLE_BAND = 0.2
#: Least share of a disk that a hole's push may keep where another hole lies close: nearer
#: than that, the hole is left as it is (its points go to its rim one by one).
HOLE_PUSH_LEAST = 1.25


#: A long hole is opened from a slit, not a point: the segment through its rim's centroid
#: along the rim's longest extent (its principal direction), this share of that extent long,
#: or shorter until it lies inside the rim. Pushed outward from its nearest point of the
#: slit, a long hole's inside crowds no lobe onto one arc of its rim; on the bunny at
#: 128 x 256 (its largest hole kidney-shaped) the grid folds 71 triangles around the holes
#: before the vertex search, against 27 (0.5: 34; 0.9: 25), and 5 flipped faces are left,
#: against none. A round hole is opened from its centre, as its fan is made (a slit across
#: the open ball's hole, at its grid's pole, turned 11 faces).
HOLE_SLIT = 0.8
#: How much longer than wide a hole's rim is, at least, to be opened from a slit.
HOLE_LONG = 1.25


def _pushed_off_holes(u, v, state, grid):
    """Lattice points ``(u, v)`` of the grid's vertices moved out of the fans that close the
    input's holes for the flow. A fan holds no input, so a grid vertex on it would go to its
    rim, and the cartograms leave each fan a cell or more of the lattice (they equalize the
    density blurred over a cell): the vertices of such a patch would all crowd onto the rim,
    their triangles folded and crossed. Seen on the tangent plane at each hole's centre (a
    central projection, in which the fan is the star of its triangles), each point within
    :data:`HOLE_PUSH` times the rim's distance, in its direction from the nearest point of
    the hole's slit (:func:`_slit`), is moved along that direction into the ring between the
    rim and that distance (:func:`_pushed_radius`): one to one and turning no triangle,
    except those across the slit, which now span the hole."""
    surface = state.surface
    if not surface.holes:
        return u, v
    m = grid.angles
    points = lift(u, v, grid.rings, m)
    moved = np.zeros(len(points), dtype=bool)
    fans = surface.faces[surface.input_faces:]
    centres = np.unique(fans[:, 2])
    for centre in centres.tolist():
        fan = fans[fans[:, 2] == centre]
        c = state.sphere[centre] / np.linalg.norm(state.sphere[centre])
        plane = _Tangent(c)
        rim = plane.of(state.sphere[fan[:, 0]])
        if rim is None:
            continue
        if _turn(np.arctan2(rim[:, 1], rim[:, 0])) <= 0:
            continue  # the fan is not the star of its triangles around the centre: left as it is
        slit = _slit(rim)
        push = HOLE_PUSH
        others = fans[fans[:, 2] != centre]
        if len(others):
            near = plane.of(state.sphere[np.unique(others[:, :2])], keep=True)
            if len(near):
                _, _, distance, edge = _from_slit(near, slit, rim)
                push = min(push, 0.9 * float((distance / edge).min()))  # a tenth of the way to the nearest kept clear
        if push < HOLE_PUSH_LEAST:
            continue
        index = np.flatnonzero(points @ c > _Tangent.LEAST)
        seen = plane.of(points[index], keep=True)
        # The rim lies no farther from a point of the slit than its farthest corner from the
        # slit's ends: points beyond push times that are not looked at (most of the sphere).
        reach = np.sqrt(np.maximum(((rim - slit[0]) ** 2).sum(axis=1), ((rim - slit[1]) ** 2).sum(axis=1)).max())
        close = _slit_foot(seen, slit)[1] < push * reach
        index, seen = index[close], seen[close]
        foot, direction, distance, edge = _from_slit(seen, slit, rim)
        inside = distance < push * edge  # (False where no rim lies that way: an infinite edge)
        if not inside.any():
            continue
        pushed = _pushed_radius(distance[inside] / edge[inside], push) * edge[inside]
        index = index[inside]
        points[index] = plane.lifted(foot[inside] + pushed[:, None] * direction[inside])
        moved[index] = True
    u, v = u.copy(), v.copy()
    u[moved], v[moved] = unlift(points[moved], grid.rings, m)
    return u, v


def _slit(rim):
    """``(a (2,), b (2,))``: for a long hole (its rim ``rim (L, 2)``'s corners spanning at least
    :data:`HOLE_LONG` times as much along their principal direction as across), the segment
    through their centroid that way, :data:`HOLE_SLIT` of their extent along it, shortened
    (by 3% at a time) until it lies inside the rim; else, or where it never does, the origin
    (the fan's centre, which the rim is star-shaped around)."""
    centre = rim.mean(axis=0)
    axes = np.linalg.eigh(np.cov((rim - centre).T))[1]
    along, across = (rim - centre) @ axes[:, -1], (rim - centre) @ axes[:, 0]
    if np.ptp(along) >= HOLE_LONG * np.ptp(across):
        for k in range(40):
            ends = centre + np.outer(HOLE_SLIT * 0.97**k * np.array([along.min(), along.max()]), axes[:, -1])
            if _inside_polygon(ends[0] + np.linspace(0.0, 1.0, 33)[:, None] * (ends[1] - ends[0]), rim).all():
                return ends[0], ends[1]
    return np.zeros(2), np.zeros(2)


def _inside_polygon(points, polygon):
    """``(K,) bool``: which of ``points (K, 2)`` the polygon ``polygon (L, 2)`` holds (even-odd)."""
    x, y = points[:, :1], points[:, 1:]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    spans = (a[:, 1] > y) != (b[:, 1] > y)
    rise = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
    return (spans & (x < a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / rise)).sum(axis=1) % 2 == 1


def _slit_foot(points, slit):
    """``(foot (K, 2), distance (K,))``: the nearest point of the segment ``slit`` to each of
    ``points (K, 2)``, and how far it is."""
    a, b = slit
    ab = b - a
    length2 = float(ab @ ab)
    share = np.clip((points - a) @ ab / length2, 0.0, 1.0) if length2 > 0.0 else np.zeros(len(points))
    foot = a + share[:, None] * ab
    off = points - foot
    return foot, np.hypot(off[:, 0], off[:, 1])


def _from_slit(points, slit, rim):
    """Of ``points (K, 2)`` seen from the segment ``slit``: the nearest point of it ``(K, 2)``,
    the unit direction from there ``(K, 2)`` (the plane's first axis for a point on it), the
    distance ``(K,)``, and how far the polygon ``rim (L, 2)`` lies that way ``(K,)`` (its
    first crossing; infinite where there is none)."""
    foot, distance = _slit_foot(points, slit)
    off = points - foot
    direction = np.where(distance[:, None] > 0.0, off / np.where(distance > 0.0, distance, 1.0)[:, None], [1.0, 0.0])
    start, side = rim, np.roll(rim, -1, axis=0) - rim
    cross = lambda p, q: p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]  # noqa: E731
    across = cross(direction[:, None, :], side[None])
    gap = start[None] - foot[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t, at = cross(gap, side[None]) / across, cross(gap, direction[:, None, :]) / across
    hit = (across != 0.0) & (t > 0.0) & (at >= 0.0) & (at <= 1.0)
    return foot, direction, distance, np.where(hit, t, np.inf).min(axis=1)


#: The share of the band just outside a hole's rim that the push keeps clear of it: a point at
#: the hole's centre (a grid's pole over a hole at the axis' end) goes this far out, not onto
#: the rim itself, where the ray that locates it would meet the fan and the input alike.
HOLE_CLEAR = 0.01


def _pushed_radius(share, push):
    """Where the push puts a point ``share`` of the rim's radius from a hole's centre (in that
    direction; ``share < push``): the hole itself, [0, 1), into [1 + c, 1 + HOLE_BAND) (c =
    :data:`HOLE_CLEAR` of the band), the rest of the disk, [1, push), into
    [1 + HOLE_BAND, push), each linearly: increasing, and the identity from ``push`` on."""
    band, clear = 1.0 + HOLE_BAND, HOLE_CLEAR * HOLE_BAND
    return np.where(share < 1.0, 1.0 + clear + (HOLE_BAND - clear) * share,
                    band + (share - 1.0) * (push - band) / (push - 1.0))


class _Tangent:
    """The central projection of the unit sphere onto its tangent plane at the unit point
    ``c``, in a basis ``e1, e2`` of that plane: great circles become lines, and the lifted
    flowed surface's flat triangles (which rays from the centre meet) become triangles."""

    #: Only points whose cosine to ``c`` is above this are projected.
    LEAST = 0.2

    def __init__(self, c):
        self.c = c
        self.e1 = np.cross(c, [1.0, 0.0, 0.0] if abs(c[0]) < 0.9 else [0.0, 1.0, 0.0])
        self.e1 /= np.linalg.norm(self.e1)
        self.e2 = np.cross(c, self.e1)

    def angles(self, p):
        """``(K,)`` the angle of each of ``p (K, 3)`` around ``c``, from ``e1`` towards ``e2``."""
        return np.arctan2(p @ self.e2, p @ self.e1)

    def of(self, p, keep=False):
        """``(K, 2)`` the projections of points ``p (K, 3)``; with ``keep``, of those ahead of
        the plane only (farther than :data:`LEAST` round dropped), else None where one is not."""
        ahead = p @ self.c
        if not keep and np.any(ahead <= self.LEAST):
            return None
        p = p[ahead > self.LEAST] / ahead[ahead > self.LEAST, None]
        return np.stack([p @ self.e1, p @ self.e2], axis=1)

    def lifted(self, flat):
        """Points ``(K, 3)`` of the unit sphere projecting to ``flat (K, 2)``."""
        p = self.c + flat[:, :1] * self.e1 + flat[:, 1:] * self.e2
        return p / np.linalg.norm(p, axis=1, keepdims=True)


def _wrapped_turn(angle):
    return np.mod(np.asarray(angle) + np.pi, 2.0 * np.pi) - np.pi


def _turn(angle):
    """1 where the closed loop of angles ``angle (L,)`` turns once round counterclockwise,
    each step less than half a turn, -1 clockwise, 0 otherwise."""
    step = _wrapped_turn(np.diff(np.concatenate([angle, angle[:1]])))
    for sign in (1, -1):
        if np.all(sign * step > 0.0) and abs(sign * step.sum() - 2.0 * np.pi) < 1e-6:
            return sign
    return 0


def _turns_once(pole, ring):
    """Whether the points ``ring (m, 3)`` on the unit sphere turn once around ``pole (3,)``, in
    order, each step the same way and less than half a turn."""
    return _turn(_Tangent(pole).angles(ring)) != 0


def _slerp(a, b, share):
    """Points ``share`` of the way along the great circles from ``a (3,)`` to each of ``b (m, 3)``."""
    omega = np.arccos(np.clip(b @ a, -1.0, 1.0))[:, None]
    sine = np.sin(omega)
    safe = np.where(sine > 1e-12, sine, 1.0)
    out = np.where(sine > 1e-12, (np.sin((1.0 - share) * omega) * a + np.sin(share * omega) * b) / safe,
                   (1.0 - share) * a + share * b)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _reached(mesh, spread):
    from .report import represented_share

    return represented_share(mesh, spread.points, spread.faces)


def spread_grid(mesh, state, grid, device=None) -> Spread:
    """The grid spread over the flowed object ``state`` (a :class:`Flowed` of ``mesh``) to
    equal input area per cell; where that leaves flipped faces, the spread of the density
    raised to the first of :data:`RELAXED_EXPONENTS` (the most relaxed first) that flips
    fewer and reaches as much of the surface (within :data:`RELAXED_REACH`). On a fine grid
    a leg's equal-area cells are long chords around its girth; on a coarse one the most
    relaxed spread gives the leg too few. The one kept then has its vertices moved off the
    faces still flipped or crossing (:func:`_repaired`)."""
    spread = _spread(mesh, state, grid, device, 1.0)
    if not spread.flipped:
        return _repaired(spread, device)
    reach = None
    for exponent in RELAXED_EXPONENTS:
        relaxed = _spread(mesh, state, grid, device, exponent)
        if relaxed.flipped >= spread.flipped:
            continue
        reach = _reached(mesh, spread) if reach is None else reach
        if _reached(mesh, relaxed) >= reach - RELAXED_REACH:
            return _repaired(relaxed, device)
    return _repaired(spread, device)


class FlowMap:
    """Locates points of the input in the grid's lattice (ρ, θ) through the flow, as
    :class:`morph.parameters.ParameterMap` does through rays, for the feature adjustment of a
    sampling through the flow: a point's input triangle and barycentric weights give its
    place on the flowed sphere (the triangle's corners' lifts, so combined), and a ray from
    the sphere's centre through it meets the grid as the cartograms carried it there (its
    vertices' lifts, :data:`morph.parameters.corner_lattice` at that triangle's corners).

    Only the methods the adjustment reads: ``grid``, ``diagonal``, :meth:`locate`,
    :meth:`zone`, :meth:`feet` and :meth:`crossings` (none settled here: the adjustment
    brackets crossings by :meth:`locate`), and :meth:`half_lines`, what a grid vertex's
    half-line is to the adjustment through rays.

    ``bvh`` is the input's SurfaceBVH, ``state`` its :class:`Flowed`, ``grid_sphere (V, 3)``
    the grid's vertices where the cartograms carried them, lifted.
    """

    def __init__(self, bvh, state, grid_sphere, grid):
        from .parameters import corner_lattice

        self.grid = grid
        self.device = bvh.device
        self._surface, self._sphere = state.surface, state.sphere
        self._input = bvh
        kept = state.surface.kept  # points are located on the part that was flowed
        self._flowed = bvh if kept is None else SurfaceBVH(bvh.vertices, bvh.faces[kept], bvh.device)
        self._net = SurfaceBVH(grid_sphere, grid.faces, bvh.device)
        self._corners = corner_lattice(grid)
        self.diagonal = bvh.diagonal

    def half_lines(self, points, face_index, grid, vertex):
        """``(origins, directions, cylinder)`` of grid vertices ``vertex (K,)`` of a sampling
        (its ``points (V, 3)`` on input faces ``face_index (V,)``) as the adjustment's
        half-line metric reads them: the line along the input's normal through each sampled
        point, so that a feature moves its vertex the least distance along the surface
        (through the flow there is no half-line from the axis to be near)."""
        vertex = np.asarray(vertex, dtype=np.int64)
        tri = self._input.vertices[self._input.faces[face_index[vertex]]]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
        return points[vertex], normal, np.ones(len(vertex), dtype=bool)

    def _lattice_of(self, p):
        """``(K, 2)`` lattice coordinates (ρ, θ in angle cells) of points ``p (K, 3)`` of the input."""
        from .search import closest_point_barycentric

        p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
        face = self._flowed.closest_faces(p)
        weights = closest_point_barycentric(p, self._flowed.vertices[self._flowed.faces[face]])[1]
        direction = np.einsum("kc,kcd->kd", weights, self._sphere[self._surface.faces[face]])
        direction /= np.maximum(np.linalg.norm(direction, axis=1), 1e-300)[:, None]
        origins = np.zeros_like(direction)
        net = self._net.cast(origins, direction)
        if np.any(net < 0):  # rounding between two of the net's triangles: the nearest
            lost = net < 0
            net[lost] = self._net.closest_faces(direction[lost])
        tri = self._net.vertices[self._net.faces[net]]
        distance = ray_plane_distance(origins, direction, tri)
        at_net = barycentric_of(direction * distance[:, None], tri[:, 0], tri[:, 1], tri[:, 2])
        return np.einsum("kc,kcl->kl", at_net, self._corners[net])

    def locate(self, p, foot=None, zone=False):
        """``(rho (K,), theta (K,))`` of points ``p (K, 3)`` of the input, θ in radians in
        [0, 2π); with ``zone``, also the grid vertex ``(K,) int64`` whose zone holds each.
        ``foot`` is not needed here (the rays start at the sphere's centre)."""
        from .parameters import lattice_cells, lattice_vertex

        at = self._lattice_of(p)
        theta = np.mod(at[:, 1], self.grid.angles) * (2.0 * np.pi / self.grid.angles)
        if not zone:
            return at[:, 0], theta
        return at[:, 0], theta, lattice_vertex(self.grid, *lattice_cells(self.grid, at[:, 0], theta))

    def zone(self, p, foot=None):
        """Grid vertex ``(K,) int64`` whose deformation zone holds each point of ``p (K, 3)``."""
        return self.locate(p, zone=True)[2]

    def feet(self, p):
        """Placeholders for the rays' origins of :class:`ParameterMap` (unused here)."""
        return np.zeros((len(p), 3)), np.zeros(len(p))

    def crossings(self, start, step, t_out, t_in, zone, foot, iterations):
        """None settled: the adjustment finds where segments enter zones by :meth:`locate`."""
        return np.asarray(t_in, dtype=np.float64).copy(), np.zeros(len(start), dtype=bool)


def mass_face_areas(vertices, faces):
    """``(F,)`` triangle areas."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def unflipping_diagonals(mesh, vertices, face_index, grid, diagonals) -> np.ndarray:
    """``(Q,) int8``: ``diagonals`` with each quad that has none (0) split the other way (2)
    where its usual split gives a face facing against ``mesh`` beneath its corners and the
    other split gives none (a quad folded across its diagonal, as happens where a grid
    triangle spans much of a leg's girth); every other quad as it was.

    ``vertices (V, 3)`` are the sampled points, each on input face ``face_index (V,)``."""
    from .report import facing_against

    q = grid.quad_count
    usual = facing_against(mesh, vertices, grid.faces[:2 * q], face_index).reshape(q, 2).any(axis=1)
    free = np.flatnonzero(usual & (np.asarray(diagonals) == 0))
    other = grid.quads[free]
    turned = np.concatenate([other[:, [0, 1, 3]], other[:, [1, 2, 3]]])
    bad = facing_against(mesh, vertices, turned, face_index).reshape(2, len(free)).any(axis=0)
    out = np.array(diagonals, dtype=np.int8, copy=True)
    out[free[~bad]] = 2
    return out
