"""What the renderer draws for one object: a triangle mesh and its overlays, as index arrays.

A :class:`Model` is made from a ``trimesh.Trimesh``, a ``(vertices, faces)`` pair, a
:class:`morph.Sampling` or a :class:`morph.Morph` (its common topology); overlays the style
does not ask for are left out (None), so nothing is computed for them.
"""

from dataclasses import dataclass

import numpy as np
import trimesh

import morph
from morph.edges import unique_edges

from . import constants
from .style import Style


@dataclass
class Model:
    """A mesh and its overlays. Index arrays refer to rows of ``vertices``.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    edges : (E, 2) int64 or None, the wireframe (a grid's quad edges, or triangle edges)
    diagonals : (D, 2) int64 or None, a sampling's diagonals, drawn in their own colour
    feature_edges : (K, 2) int64 or None, drawn bold
    points : (P,) int64 or None, highlighted vertices (a sampling's moved vertices)
    axis_points : (n, 3) float64 or None, the axis sections
    axis_frames : (n, 3, 3) float64 or None, the frames, tangent in column 0
    colors : (V, 3 or 4) float in [0, 1] or None, per-vertex colours drawn instead of the
        style's surface colour (alpha ignored)
    closed : bool, the faces bound a volume and wind counter-clockwise seen from outside
        (so back faces may be culled)
    creases : (K, 2) int64 or None, edges across which ``shading="creased"`` does not
        smooth the normals (a sampling's feature edges, a mesh's sharp edges)
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray = None
    diagonals: np.ndarray = None
    feature_edges: np.ndarray = None
    points: np.ndarray = None
    axis_points: np.ndarray = None
    axis_frames: np.ndarray = None
    colors: np.ndarray = None
    closed: bool = False
    creases: np.ndarray = None

    def __post_init__(self):
        self.vertices, self.faces = _mesh_arrays(self.vertices, self.faces)
        count = len(self.vertices)
        for name in ("edges", "diagonals", "feature_edges", "creases"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, _indices(name, np.asarray(value).reshape(-1, 2), count))
        if self.points is not None:
            self.points = _indices("points", np.asarray(self.points).reshape(-1), count)
        if self.colors is not None:
            self.colors = vertex_colors(self.colors, count)
        if (self.axis_points is None) != (self.axis_frames is None):
            raise ValueError("give both axis_points and axis_frames, or neither")
        if self.axis_points is not None:
            self.axis_points = np.asarray(self.axis_points, dtype=np.float64)
            self.axis_frames = np.asarray(self.axis_frames, dtype=np.float64)
            n = len(self.axis_points)
            if self.axis_points.shape != (n, 3) or self.axis_frames.shape != (n, 3, 3):
                raise ValueError(f"axis points must be (n, 3) and frames (n, 3, 3), got "
                                 f"{self.axis_points.shape} and {self.axis_frames.shape}")

    def all_points(self, axis=True):
        """``(N, 3) float64``: the vertices (and, with ``axis``, the axis points)."""
        if axis and self.axis_points is not None:
            return np.concatenate([self.vertices, self.axis_points])
        return np.asarray(self.vertices, dtype=np.float64)

    def bounds(self, axis=True):
        """``(2, 3) float64`` bounds of the vertices (and, with ``axis``, of the axis points)."""
        pts = self.all_points(axis)
        return np.stack([pts.min(axis=0), pts.max(axis=0)])


def _mesh_arrays(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must be a non-empty (V, 3) array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
        raise ValueError(f"faces must be a (F, 3) integer array, got shape {f.shape} of {f.dtype}")
    return v, _indices("faces", f.astype(np.int64), len(v))


def vertex_colors(colors, count):
    """``(count, 3) float32`` RGB of ``colors`` (count, 3 or 4) float in [0, 1] (alpha dropped).

    Raises ValueError for another shape or values that are not finite."""
    c = np.asarray(colors, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != count or c.shape[1] not in (3, 4):
        raise ValueError(f"colors must be ({count}, 3) or ({count}, 4), got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("colors must be finite")
    return np.clip(c[:, :3], 0.0, 1.0).astype(np.float32)


def _indices(name, idx, count):
    idx = np.asarray(idx)
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"{name} must be integer vertex indices, got {idx.dtype}")
    idx = idx.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= count):
        raise ValueError(f"{name} index vertices {idx.min()}..{idx.max()}, outside 0..{count - 1}")
    return idx


def triangle_edges(faces):
    """``(E, 2) int64`` the unique edges of triangles ``faces (F, 3)``, lower index first,
    in sorted order (:func:`morph.edges.unique_edges`)."""
    return unique_edges(faces)[0]


def grid_edges(grid):
    """``(E, 2) int64`` the edges of the grid's quads and pole fans (no diagonal)."""
    m, rings = grid.angles, grid.rings
    r, j = np.divmod(np.arange(rings * m), m)
    v = grid.ring_vertex
    around = np.stack([v(r, j), v(r, j + 1)], axis=1)
    along = np.stack([v(r[:-m], j[:-m]), v(r[:-m] + 1, j[:-m])], axis=1)
    jj = np.arange(m)
    poles = np.concatenate([np.stack([np.zeros(m, np.int64), v(0, jj)], axis=1),
                            np.stack([v(rings - 1, jj), np.full(m, grid.vertex_count - 1)], axis=1)])
    return np.concatenate([around, along, poles]).astype(np.int64)


def diagonal_edges(grid, codes):
    """``(D, 2) int64`` the diagonals of quads with code 1 ``(r,j)–(r+1,j+1)`` or 2 ``(r,j+1)–(r+1,j)``."""
    codes = np.asarray(codes)
    q = grid.quads
    return np.concatenate([q[codes == 1][:, [0, 2]], q[codes == 2][:, [1, 3]]]).astype(np.int64)


def centre_spokes(faces, grid_vertex_count):
    """``(S, 2) int64`` edges from the centre vertices (index >= the grid's vertex count) of
    quads split into four to the quads' corners."""
    faces = np.asarray(faces)
    rows = faces[(faces >= grid_vertex_count).any(axis=1)]
    if len(rows) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    order = np.argsort(rows, axis=1)
    rows = np.take_along_axis(rows, order, axis=1)  # the centre, the largest index, last
    spokes = np.concatenate([rows[:, [0, 2]], rows[:, [1, 2]]])
    return np.unique(spokes, axis=0).astype(np.int64)


def own_diagonals(sampling):
    """``(Q,) int8`` a sampling's own diagonals: those adjustment added (``adjustment.diagonals``),
    else ``sampling.diagonals``. After :func:`morph.topology.common_topology`, ``diagonals``
    also holds the fixed split of every other quad, which is not drawn as a diagonal."""
    adjustment = getattr(sampling, "adjustment", None)
    return np.asarray(adjustment.diagonals if adjustment is not None else sampling.diagonals)


def sampled_feature_paths(vertices, candidates, features, mesh_edges, tol):
    """``(K, 2) int64`` mesh edges along the sampled path of each sharp chain.

    The ``candidates`` (vertex indices, moved vertices) lying on a chain within ``tol`` are
    ordered by arc length along it; consecutive ones joined by an edge of ``mesh_edges``
    (E, 2) make the path (a chord between non-consecutive ones is not drawn). A candidate
    on a chain is placed on the nearest of its segments (the first of equals).
    """
    if features is None or len(candidates) == 0 or not features.chains:
        return np.zeros((0, 2), dtype=np.int64)
    count = len(vertices)
    known = np.unique(np.sort(mesh_edges, axis=1) @ np.array([count, 1]))
    candidates = np.asarray(candidates, dtype=np.int64)
    point, seg, chain_of, dist, t, start, lengths = _near_segments(vertices[candidates], features, tol)
    if not len(point):  # no candidate on a chain (moved onto conic points only)
        return np.zeros((0, 2), dtype=np.int64)
    # Per chain and candidate, its nearest segment; then each chain's candidates by arc length.
    best = np.lexsort((seg, dist, point, chain_of))
    first = np.ones(len(best), dtype=bool)
    first[1:] = (chain_of[best][1:] != chain_of[best][:-1]) | (point[best][1:] != point[best][:-1])
    best = best[first]
    chain, point, arc = chain_of[best], point[best], start[seg[best]] + t[best] * lengths[seg[best]]
    order = np.lexsort((point, arc, chain))
    chain, on = chain[order], candidates[point[order]]
    same = chain[1:] == chain[:-1]
    pairs = [np.stack([on[:-1][same], on[1:][same]], axis=1)]
    # A closed chain with more than two of them on it closes its path, last to first.
    begins = np.flatnonzero(np.concatenate([[True], ~same]))
    ends = np.concatenate([begins[1:], [len(on)]]) - 1
    closed = np.array([features.chains[c][0] == features.chains[c][-1] for c in chain[begins]], dtype=bool)
    loop = closed & (ends - begins + 1 > 2)
    pairs.append(np.stack([on[ends[loop]], on[begins[loop]]], axis=1))
    pairs = np.sort(np.concatenate(pairs), axis=1)
    pairs = pairs[np.isin(pairs @ np.array([count, 1]), known) & (pairs[:, 0] != pairs[:, 1])]
    return np.unique(pairs, axis=0).astype(np.int64) if len(pairs) else np.zeros((0, 2), dtype=np.int64)


def _near_segments(points, features, tol):
    """Pairs of ``points (K, 3)`` and segments of ``features.chains`` within ``tol`` of each
    other: ``(point, segment, chain, distance, parameter)`` per pair (``(P,)`` each), with each
    segment's arc length from its chain's start and its length (``(S,)`` each).

    The pairs come from a k-d tree of the points queried around pieces of each segment no
    longer than a typical segment, instead of every point against every segment (a CAD
    part's sharp edges have tens of thousands of segments, its sampling as many points)."""
    from scipy.spatial import cKDTree

    sizes = np.array([len(c) - 1 for c in features.chains], dtype=np.int64)
    chain_of_seg = np.repeat(np.arange(len(sizes)), sizes)
    a = features.points[np.concatenate([c[:-1] for c in features.chains])]
    b = features.points[np.concatenate([c[1:] for c in features.chains])]
    lengths = np.linalg.norm(b - a, axis=1)
    before = np.cumsum(lengths) - lengths
    start = before - np.repeat(before[np.cumsum(sizes) - sizes], sizes)
    piece = max(float(np.median(lengths)), tol, 1e-300)
    pieces = np.maximum(np.ceil(lengths / piece), 1).astype(np.int64)
    of = np.repeat(np.arange(len(lengths)), pieces)
    k = np.arange(len(of)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    middle = a[of] + ((k + 0.5) / pieces[of])[:, None] * (b - a)[of]
    radius = (0.5 * lengths[of] / pieces[of] + tol) * (1.0 + 1e-9)
    # Every piece within the largest radius, in one pass of the two trees (no list per piece).
    near = cKDTree(points).sparse_distance_matrix(cKDTree(middle), float(radius.max()), output_type="ndarray")
    near = near[near["v"] <= radius[near["j"]]]
    key = np.unique(of[near["j"]] * len(points) + near["i"])  # a point near two pieces of one segment once
    seg, point = key // len(points), key % len(points)
    ab = (b - a)[seg]
    ll = np.einsum("ij,ij->i", ab, ab)
    ap = points[point] - a[seg]
    t = np.clip(np.einsum("ij,ij->i", ap, ab) / np.where(ll > 0.0, ll, 1.0), 0.0, 1.0)
    dist = np.linalg.norm(ap - t[:, None] * ab, axis=1)
    near = dist <= tol
    return point[near], seg[near], chain_of_seg[seg[near]], dist[near], t[near], start, lengths


def _diagonal(vertices):
    return float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0


def mesh_model(mesh, style=None):
    """A :class:`Model` of a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair: triangle
    edges for the wireframe, sharp edges (:func:`morph.detect_features`) as features."""
    style = style or Style()
    if isinstance(mesh, trimesh.Trimesh):
        vertices, faces = mesh.vertices, mesh.faces
    else:
        try:
            vertices, faces = mesh
        except (TypeError, ValueError):
            raise TypeError(f"a mesh must be a trimesh.Trimesh or a (vertices, faces) pair, got "
                            f"{type(mesh).__name__}") from None
    model = Model(vertices, faces)
    if style.wireframe:
        model.edges = triangle_edges(model.faces)
    tm = None
    if (style.features or style.shading == "creased") and len(model.faces):
        tm = trimesh.Trimesh(model.vertices, model.faces, process=False)
        sharp = morph.detect_features(tm).sharp_edges
        model.feature_edges = sharp if style.features else None
        model.creases = sharp
    if style.cull_back_faces is None and style.shading != "none" and len(model.faces):
        tm = tm or trimesh.Trimesh(model.vertices, model.faces, process=False)
        model.closed = bool(tm.is_watertight and tm.is_winding_consistent and tm.volume > 0.0)
    return model


def sampling_model(sampling, style=None):
    """A :class:`Model` of a :class:`morph.Sampling`: the grid's quads, its own diagonals (and
    the spokes of quads split into four), the sampled paths of its sharp chains, its moved
    vertices, and its axis sections and frames."""
    style = style or Style()
    grid = sampling.grid
    model = Model(sampling.vertices, sampling.faces, axis_points=sampling.axis_points,
                  axis_frames=sampling.axis_frames, closed=True)
    wire = grid_edges(grid)
    diagonals = np.concatenate([diagonal_edges(grid, own_diagonals(sampling)),
                                centre_spokes(model.faces, grid.vertex_count)])
    if style.wireframe:
        model.edges = wire
        model.diagonals = diagonals if style.diagonals else None
    if style.features or style.shading == "creased":
        paths = _sampling_features(sampling, model.vertices, np.concatenate([wire, diagonals]))
        model.feature_edges = paths if style.features else None
        model.creases = paths
    if style.points:
        model.points = np.flatnonzero(np.asarray(sampling.moved))
    return model


def _sampling_features(sampling, vertices, mesh_edges):
    moved = np.flatnonzero(np.asarray(sampling.moved))
    tol = constants.ON_FEATURE_TOLERANCE * _diagonal(vertices)
    return sampled_feature_paths(vertices, moved, sampling.features, mesh_edges, tol)


def morph_model(m, style=None):
    """A :class:`Model` of a :class:`morph.Morph` at t = 0: its common topology, the union of
    the two objects' diagonals (spokes where they differ), the feature paths of either
    object, the vertices moved in either, and the source axis; for a morph made with
    ``attributes=True``, its colours at t = 0. In-betweens change only ``vertices``, the
    axis and the colours."""
    style = style or Style()
    samplings = list(m.samplings)  # a Sequence's keys, a Morph's source and target
    source = samplings[0]
    grid = source.grid
    model = Model(source.vertices, m.faces, axis_points=source.axis_points, axis_frames=source.axis_frames,
                  colors=m.colors(0.0) if getattr(m, "attributes", False) else None, closed=True)
    owns = np.stack([own_diagonals(s) for s in samplings])
    first, second = np.any(owns == 1, axis=0), np.any(owns == 2, axis=0)
    union = np.zeros_like(owns[0])
    union[first & ~second] = 1
    union[second & ~first] = 2
    wire = grid_edges(grid)
    diagonals = np.concatenate([diagonal_edges(grid, union), centre_spokes(model.faces, grid.vertex_count)])
    if style.wireframe:
        model.edges = wire
        model.diagonals = diagonals if style.diagonals else None
    if style.features or style.shading == "creased":
        edges = np.concatenate([wire, diagonals])
        paths = np.unique(np.concatenate([_sampling_features(s, s.vertices, edges) for s in samplings]), axis=0)
        model.feature_edges = paths if style.features else None
        model.creases = paths
    if style.points:
        model.points = np.flatnonzero(np.any([np.asarray(s.moved) for s in samplings], axis=0))
    return model


def crease_corners(faces, creases):
    """Split the vertices of a triangulation at its creases: the corners around a vertex
    that edges of exactly two faces, not in ``creases (K, 2)``, join are one split vertex.

    Returns ``(groups (F, 3) int64, origin (S,) int64)``: each corner's split vertex, and
    each split vertex's original vertex (split vertices ordered by original vertex, so a
    vertex no crease touches keeps one, and the first copy of every vertex comes first).
    """
    import scipy.sparse
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, dtype=np.int64)
    count = len(faces)
    if count == 0:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    width = int(faces.max()) + 1
    start, end = faces, np.roll(faces, -1, axis=1)
    key = (np.minimum(start, end) * width + np.maximum(start, end)).ravel()
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    shared = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
    lone = np.ones(len(shared), bool)  # only edges of exactly two faces join corners
    lone[1:] &= shared[1:] != shared[:-1] + 1
    lone[:-1] &= shared[:-1] + 1 != shared[1:]
    shared = shared[lone]
    if creases is not None and len(creases):
        c = np.sort(np.asarray(creases, dtype=np.int64).reshape(-1, 2), axis=1)
        shared = shared[~np.isin(sorted_key[shared], c[:, 0] * width + c[:, 1])]
    h1, h2 = order[shared], order[shared + 1]  # half-edges, as flat corner indices 3f + i
    f1, f2 = h1 // 3, h2 // 3
    corner = np.arange(3 * count).reshape(count, 3)
    b1 = corner[f1, (h1 % 3 + 1) % 3]
    flat = faces.ravel()
    next2 = corner[f2, (h2 % 3 + 1) % 3]
    same = flat[h2] == flat[h1]  # the second face walks the edge the same way
    a2, b2 = np.where(same, h2, next2), np.where(same, next2, h2)
    joins = scipy.sparse.coo_matrix((np.ones(2 * len(h1)), (np.concatenate([h1, b1]), np.concatenate([a2, b2]))),
                                    shape=(3 * count, 3 * count))
    ncomp, labels = connected_components(joins, directed=False)
    origin = np.empty(ncomp, np.int64)
    origin[labels] = flat
    rank = np.empty(ncomp, np.int64)
    rank[np.lexsort((np.arange(ncomp), origin))] = np.arange(ncomp)
    split = np.empty(ncomp, np.int64)
    split[rank] = origin
    return rank[labels].reshape(count, 3), split


def as_model(obj, style=None):
    """The :class:`Model` of ``obj``: a Model (returned as is), a :class:`morph.Sampling`, a
    :class:`morph.Morph` (at t = 0), a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair."""
    if isinstance(obj, Model):
        return obj
    if isinstance(obj, morph.Sampling):
        return sampling_model(obj, style)
    if isinstance(obj, (morph.Morph, morph.Sequence)):
        return morph_model(obj, style)
    return mesh_model(obj, style)
