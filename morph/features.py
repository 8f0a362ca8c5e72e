"""Sharp edges and conic points of a polyhedral object (paper, section 3.2.1)."""

from dataclasses import dataclass, field

import numpy as np
import trimesh

from . import constants
from .edges import boundary_vertices
from .errors import InputError
from .io import load_mesh


@dataclass
class Features:
    """The salient features of one mesh, in priority order (later items win a contested vertex).

    Attributes
    ----------
    points : (N, 3) float64, positions the indices below refer to (the mesh's vertices)
    sharp_edges : (E, 2) int64, vertex index pairs
    chains : list of (L_c,) int64 arrays, sharp edges joined into polylines of vertex
        indices; a closed chain repeats its first vertex at the end
    conic_points : (C,) int64, vertex indices of corners and apices
    edge_faces : (E, 2) int64 or None, the two faces beside each sharp edge where known
        (detected features): where adjustment moves a vertex onto an edge, the input
        triangle under it is then one of these, found without a search
    selection : Selection or None, how ``detect_features(..., mode="auto")`` chose them
        (None for every other way of making Features)
    """

    points: np.ndarray
    sharp_edges: np.ndarray
    chains: list = field(default_factory=list)
    conic_points: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    edge_faces: np.ndarray = None
    selection: "Selection | None" = None

    @property
    def chain_lengths(self):
        """``(len(chains),) float64`` length of each chain, in the mesh's units."""
        return np.array([np.linalg.norm(np.diff(self.points[c], axis=0), axis=1).sum() for c in self.chains])

    @classmethod
    def from_lists(cls, mesh, sharp_edges=(), conic_points=()):
        """Features given by hand: sharp edges ``(E, 2)`` and conic points ``(C,)`` as vertex
        indices of ``mesh``, in priority order. Raises InputError for out-of-range indices."""
        mesh = load_mesh(mesh)
        edges = np.asarray(sharp_edges, dtype=np.int64).reshape(-1, 2)
        conic = np.asarray(conic_points, dtype=np.int64).reshape(-1)
        for name, idx in (("sharp edge", edges), ("conic point", conic)):
            if idx.size and (idx.min() < 0 or idx.max() >= len(mesh.vertices)):
                raise InputError(f"{name} indices must lie in [0, {len(mesh.vertices) - 1}], "
                                 f"found {idx.min()}..{idx.max()}")
        if len(edges) and np.any(edges[:, 0] == edges[:, 1]):
            raise InputError("a sharp edge joins a vertex to itself; give pairs of distinct vertices")
        points = np.asarray(mesh.vertices, dtype=np.float64)
        return cls(points, edges, join_chains(edges), conic)


def join_chains(edges):
    """Join edges ``(E, 2)`` into polylines, split where the edges do not meet in pairs.

    Chains run between vertices of degree other than 2; loops of degree-2 vertices become
    closed chains starting at their lowest vertex index. The order is deterministic: by
    first edge in ``edges``.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0:
        return []
    flat = edges.ravel()
    degree = np.bincount(flat)
    # Each vertex's incident edges, in edge order: slots offsets[v] .. offsets[v + 1] of `incident`.
    order = np.argsort(flat, kind="stable")
    incident = order // 2
    offsets = np.concatenate([[0], np.cumsum(degree)])
    # At a vertex of degree 2, the other edge through it: other[2 e + side] for edge e's end `side`.
    slot = np.empty(len(flat), dtype=np.int64)
    slot[order] = np.arange(len(flat))
    through = np.where(degree[flat] == 2, 2 * offsets[flat] + 1 - slot, slot)
    other = incident[through].tolist()
    # The walk is sequential; on flat Python lists (no list per edge for the garbage collector
    # to scan) it runs many times faster than on numpy scalars.
    ends, degree, used = flat.tolist(), degree.tolist(), [False] * len(edges)
    chains = []

    def walk(start, e):
        chain = [start]
        vertex = start
        while True:
            used[e] = True
            side = 1 if ends[2 * e] == vertex else 0
            vertex = ends[2 * e + side]
            chain.append(vertex)
            if degree[vertex] != 2 or vertex == start:
                return chain
            e = other[2 * e + side]
            if used[e]:
                return chain

    # Open chains from their ends (and from junctions), in the order of the edges given.
    for e in range(len(used)):
        a, b = ends[2 * e], ends[2 * e + 1]
        if not used[e] and (degree[a] != 2 or degree[b] != 2):
            chains.append(np.array(walk(a if degree[a] != 2 else b, e), dtype=np.int64))
    # What is left are loops of degree-2 vertices: each from its lowest vertex, along the
    # first edge there.
    for e in range(len(used)):
        if not used[e]:
            start = min(ends[2 * e], ends[2 * e + 1])
            first = min(f for f in incident[offsets[start]:offsets[start + 1]].tolist() if not used[f])
            chains.append(np.array(walk(start, first), dtype=np.int64))
    return chains


#: Chain lengths within this, times the mesh's size, of each other count as equal.
LENGTH_TIE = 1e-9
#: Angles within this (in degrees) of a threshold count as at it, so that a shape built at
#: a threshold (a regular 12-gon's 30 degrees) is read the same after any motion.
ANGLE_TIE = 1e-6


def _by_length(lengths, tie):
    """Indices of ``lengths`` in increasing order, those within ``tie`` of the one before
    kept in their own order: chains of equal length (a prism's edges) would otherwise be
    ordered by rounding, which a rigid motion changes, and with them which chain wins a
    vertex two of them claim."""
    lengths = np.asarray(lengths, dtype=np.float64)
    order = np.argsort(lengths, kind="stable")
    group = np.cumsum(np.diff(lengths[order], prepend=-np.inf) > tie)
    return order[np.lexsort((order, group))]


#: How :func:`detect_features` chooses: every sharp edge, or only those of CAD-like objects.
MODES = ("all", "auto")

#: ``mode="auto"``: a chain is *long* from this share of the mesh's diagonal on.
AUTO_CHAIN_LENGTH = 0.1
#: ``mode="auto"``: a chain is *consistently sharp* where the median dihedral angle of its
#: edges is at least this many times the sharp-edge angle (noise sits just above it).
AUTO_SHARPNESS = 1.5
#: ``mode="auto"``: a chain is *smooth* where nine in ten of its turns (the angle between
#: consecutive edges) are at most this, in degrees.
AUTO_TURN = 45.0
#: ``mode="auto"``: an object is CAD-like where the chains kept hold at least this share of
#: its sharp edges' length ...
AUTO_SHARE = 0.5
#: ... and add up to at least this many diagonals.
AUTO_LENGTH = 0.5
#: ``mode="auto"``: a vertex on no kept sharp edge is an apex where its angle defect exceeds
#: the ``defect`` threshold and this many times the largest of its neighbours' (off the
#: kept edges): the defect is concentrated at one vertex, not spread by curvature or noise.
AUTO_APEX_ISOLATION = 2.0


@dataclass(frozen=True)
class Selection:
    """How ``detect_features(..., mode="auto")`` decided.

    Attributes
    ----------
    sharp_edges, chains : int, what the dihedral-angle test found (every sharp edge)
    kept_chains : int, chains long, consistently sharp and smooth, or joining two such
        chains' ends, before the per-object decision
    share : float, their share of the sharp edges' length
    length : float, their length in diagonals of the mesh
    cad_like : bool, whether the object kept them (``share >= AUTO_SHARE`` and
        ``length >= AUTO_LENGTH``); when False the Features are empty
    """

    sharp_edges: int
    chains: int
    kept_chains: int
    share: float
    length: float
    cad_like: bool

    def summary(self):
        """One line for a report: what was found and what was kept."""
        head = f"{self.sharp_edges} sharp edges in {self.chains} chains; "
        kept = (f"{self.kept_chains} long, consistently sharp, smooth chains hold {self.share:.0%} of their length "
                f"({self.length:.2f} diagonals): ")
        verdict = "kept (CAD-like)" if self.cad_like else "none kept (most sharp edges are short or weak: noise)"
        return head + kept + verdict


def detect_features(mesh, angle=constants.SHARP_ANGLE, defect=constants.CONIC_DEFECT, mode="all"):
    """Detect sharp edges, their chains, and conic points.

    Parameters
    ----------
    mesh : trimesh.Trimesh, (vertices, faces) or a mesh file
    angle : float, degrees: an edge is sharp where its two faces' normals differ by more
        (boundary edges are never sharp; see :func:`face_normals` for zero-area faces)
    defect : float, radians: a vertex on no sharp edge is a (smooth) apex where its angle
        defect, 2π minus the sum of its corner angles, exceeds this
    mode : "all" (default) keeps every sharp edge and apex. "auto" keeps the features of
        CAD-like objects and drops the noise of scanned and sculpted ones: chains that are
        long (:data:`AUTO_CHAIN_LENGTH` of the diagonal), consistently sharp (median
        dihedral :data:`AUTO_SHARPNESS` times ``angle``) and smooth (:data:`AUTO_TURN`),
        and the chains of any length joining two such chains' ends; then, per object,
        these are kept only if they hold most of the sharp edges' length
        (:data:`AUTO_SHARE`) and some diagonals of it (:data:`AUTO_LENGTH`), else the
        object gets no features at all. Conic points are then the vertices where three or
        more kept edges meet (or a kept chain ends on the boundary), and the apices whose
        defect is isolated (:data:`AUTO_APEX_ISOLATION`). ``Features.selection`` says how
        it went.

    Returns
    -------
    Features
        Conic points are the vertices where sharp edges do not meet in pairs (one, three or
        more) and the smooth apices, in vertex order. Chains are ordered by increasing
        length, so that where two claim one sampling vertex the longer one wins.

    Raises InputError for an angle outside (0, 180) or an unknown mode.
    """
    mesh = load_mesh(mesh)
    if not 0.0 < angle < 180.0:
        raise InputError(f"the sharp-edge angle must lie in (0, 180) degrees, got {angle}")
    if mode not in MODES:
        raise InputError(f"mode must be 'all' or 'auto', got {mode!r}")
    points = np.asarray(mesh.vertices, dtype=np.float64)
    adjacency = mesh.face_adjacency
    dihedral = dihedral_angles(points, mesh.faces, adjacency)
    sharp = dihedral > np.radians(angle + ANGLE_TIE)
    edges = np.sort(mesh.face_adjacency_edges[sharp], axis=1).astype(np.int64)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, edge_faces = edges[order], adjacency[sharp][order].astype(np.int64)
    defects = angle_defects(points, mesh.faces)
    if mode == "auto":
        keep, selection = _auto_selection(points, edges, np.degrees(dihedral[sharp][order]), angle)
        edges, edge_faces = edges[keep], edge_faces[keep]
        corners, apices = _auto_conic_points(mesh, edges, defects, defect, selection)
    else:
        selection = None
        degree = np.bincount(edges.ravel(), minlength=len(points))
        corners = (degree > 0) & (degree != 2)
        apices = (degree == 0) & (defects > defect)
        if np.any(apices):  # only then is it worth finding the boundary, whose vertices have no defect to speak of
            apices &= _interior_vertices(mesh)
    chains = join_chains(edges)
    lengths = [np.linalg.norm(np.diff(points[c], axis=0), axis=1).sum() for c in chains]
    scale = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    chains = [chains[i] for i in _by_length(lengths, LENGTH_TIE * scale)]
    return Features(points, edges, chains, np.flatnonzero(corners | apices).astype(np.int64), edge_faces, selection)


def _scaled(points):
    """``points`` centred and scaled by a power of two (exactly, so that nothing it feeds
    depends on the mesh's size or place): unit-sized, whatever the units."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return points
    lo, hi = points.min(axis=0), points.max(axis=0)
    centred = points - 0.5 * (lo + hi)
    size = float(np.abs(centred).max())
    return np.ldexp(centred, -np.frexp(size)[1]) if size > 0.0 else centred


def face_normals(vertices, faces, adjacency=None):
    """Unit normals ``(F, 3) float64`` of triangles ``faces (F, 3)``, finite for every face.

    Computed on the vertices scaled to unit size, so they do not depend on the mesh's units
    (trimesh's absolute tolerance zeroes the normals of a mesh a millionth of a unit
    across). A face of zero area (collinear or repeated corners) has no normal of its own:
    it takes the normalised sum of the normals of the faces it shares an edge with
    (``adjacency (A, 2)``, pairs of faces, trimesh's ``face_adjacency``; found when not
    given), so that its edges do not read as sharp; where that sum vanishes too (no such
    neighbour, or ones that cancel), it takes +z.
    """
    faces = np.asarray(faces, dtype=np.int64)
    tri = _scaled(vertices)[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(cross, axis=1)
    flat = ~(length > 0.0)
    normals = cross / np.where(flat, 1.0, length)[:, None]
    normals[flat] = 0.0
    if np.any(flat):
        if adjacency is None:
            adjacency = trimesh.graph.face_adjacency(faces)
        adjacency = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
        borrowed = np.zeros_like(normals)
        np.add.at(borrowed, adjacency[:, 0], normals[adjacency[:, 1]])
        np.add.at(borrowed, adjacency[:, 1], normals[adjacency[:, 0]])
        size = np.linalg.norm(borrowed, axis=1)
        ok = flat & (size > 0.0)
        normals[ok] = borrowed[ok] / size[ok, None]
        normals[flat & ~ok] = (0.0, 0.0, 1.0)
    return normals


def dihedral_angles(vertices, faces, adjacency):
    """``(A,) float64`` radians between the normals (:func:`face_normals`) of each pair of
    faces in ``adjacency (A, 2)``."""
    adjacency = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    normals = face_normals(vertices, faces, adjacency)
    dot = np.einsum("ad,ad->a", normals[adjacency[:, 0]], normals[adjacency[:, 1]])
    return np.arccos(np.clip(dot, -1.0, 1.0))


def angle_defects(vertices, faces):
    """``(V,) float64``: 2π minus the sum of each vertex's corner angles (computed on the
    unit-sized vertices; a zero-length edge makes an angle of 0, never NaN)."""
    faces = np.asarray(faces, dtype=np.int64)
    tri = _scaled(vertices)[faces]
    total = np.zeros(len(vertices))
    for k in range(3):
        u, w = tri[:, (k + 1) % 3] - tri[:, k], tri[:, (k + 2) % 3] - tri[:, k]
        corner = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.einsum("fd,fd->f", u, w))
        np.add.at(total, faces[:, k], corner)
    return 2.0 * np.pi - total


def _grouped_quantile(values, groups, count, q):
    """The ``q`` quantile (linear between ranks, as numpy's default) of ``values`` in each of
    ``count`` groups (``groups`` the group of each value); 0 for an empty group."""
    out = np.zeros(count)
    if len(values) == 0:
        return out
    order = np.lexsort((values, groups))
    values, groups = values[order], groups[order]
    size = np.bincount(groups, minlength=count)
    start = np.cumsum(size) - size
    has = np.flatnonzero(size)
    pos = q * (size[has] - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, size[has] - 1)
    a, b = values[start[has] + lo], values[start[has] + hi]
    out[has] = a + (pos - lo) * (b - a)
    return out


def _chain_measures(points, chains, edges, edge_angles):
    """Per chain: length, the 90th percentile of its turns (degrees) and the median dihedral
    angle of its edges (degrees, ``edge_angles`` of ``edges`` sorted as detect_features
    sorts them), each ``(C,)``."""
    count = len(chains)
    sizes = np.array([len(c) for c in chains], dtype=np.int64)
    joined = np.concatenate(chains)
    last = np.cumsum(sizes) - 1
    starts = np.delete(np.arange(len(joined)), last)
    seg_chain = np.repeat(np.arange(count), sizes - 1)
    a, b = joined[starts], joined[starts + 1]
    d = points[b] - points[a]
    seg_length = np.linalg.norm(d, axis=1)
    u = d / seg_length[:, None]
    length = np.bincount(seg_chain, weights=seg_length, minlength=count)
    # Turns between consecutive segments of a chain, and across the start of a closed one.
    first_seg = np.cumsum(sizes - 1) - (sizes - 1)
    last_seg = first_seg + sizes - 2
    inner = np.flatnonzero(seg_chain[1:] == seg_chain[:-1])
    closed = np.flatnonzero(joined[last] == joined[last - sizes + 1])
    pa = np.concatenate([inner, last_seg[closed]])
    pb = np.concatenate([inner + 1, first_seg[closed]])
    cos = np.clip(np.einsum("kd,kd->k", u[pa], u[pb]), -1.0, 1.0)
    turn = _grouped_quantile(np.degrees(np.arccos(cos)), seg_chain[pa], count, 0.9)
    n = len(points)
    keys = edges[:, 0] * n + edges[:, 1]
    row = np.searchsorted(keys, np.minimum(a, b) * n + np.maximum(a, b))
    sharpness = _grouped_quantile(edge_angles[row], seg_chain, count, 0.5)
    return length, turn, sharpness


def _auto_selection(points, edges, edge_angles, angle):
    """Which of the sharp ``edges (E, 2)`` (dihedral ``edge_angles`` in degrees) a CAD-like
    object keeps: ``(keep (E,) bool, Selection)``."""
    chains = join_chains(edges)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0
    if not chains or diagonal == 0.0:
        return np.zeros(len(edges), dtype=bool), Selection(len(edges), len(chains), 0, 0.0, 0.0, False)
    length, turn, sharpness = _chain_measures(points, chains, edges, edge_angles)
    # Within the ties of a threshold counts as at it: a regular octagon's turns and its
    # prism's dihedral angles are 45 degrees, whatever the rounding after a motion.
    sharp = sharpness >= AUTO_SHARPNESS * angle - ANGLE_TIE
    kept = sharp & (length >= (AUTO_CHAIN_LENGTH - LENGTH_TIE) * diagonal) & (turn <= AUTO_TURN + ANGLE_TIE)
    # Short chains between the ends of kept ones (a box's edge between two corners on a
    # coarse grid of edges, a fandisk's short crease between two long ones) are features too.
    ends = np.array([[c[0], c[-1]] for c in chains], dtype=np.int64)
    while True:
        touched = np.zeros(len(points), dtype=bool)
        touched[ends[kept].ravel()] = True
        joining = ~kept & sharp & touched[ends[:, 0]] & touched[ends[:, 1]]
        if not joining.any():
            break
        kept |= joining
    share = float(length[kept].sum() / length.sum())
    total = float(length[kept].sum() / diagonal)
    cad_like = share >= AUTO_SHARE - LENGTH_TIE and total >= AUTO_LENGTH - LENGTH_TIE
    selection = Selection(len(edges), len(chains), int(kept.sum()), share, total, cad_like)
    keep = np.zeros(len(edges), dtype=bool)
    if cad_like:
        n = len(points)
        steps = np.concatenate([np.sort(np.stack([c[:-1], c[1:]], axis=1), axis=1)
                                for c, k in zip(chains, kept) if k])
        keep = np.isin(edges[:, 0] * n + edges[:, 1], steps[:, 0] * n + steps[:, 1])
    return keep, selection


def _auto_conic_points(mesh, edges, defects, threshold, selection):
    """``(corners (V,) bool, apices (V,) bool)`` of ``mode="auto"``: where three or more of
    the kept ``edges`` meet or one ends on the boundary, and the isolated apices (of a
    CAD-like object, or of one with no sharp edge at all to judge it by)."""
    degree = np.bincount(edges.ravel(), minlength=len(mesh.vertices))
    interior = _interior_vertices(mesh)
    corners = (degree >= 3) | ((degree == 1) & ~interior)
    apices = np.zeros(len(degree), dtype=bool)
    if selection.cad_like or selection.sharp_edges == 0:
        apices = _isolated_apices(mesh, defects, degree, interior, threshold)
    return corners, apices


def _isolated_apices(mesh, defects, degree, interior, threshold):
    """``(V,) bool``: interior vertices on no kept edge whose angle defect exceeds ``threshold``
    and :data:`AUTO_APEX_ISOLATION` times every neighbour's off the kept edges."""
    candidate = (degree == 0) & interior & (defects > threshold)
    if not candidate.any():
        return candidate
    edges = np.asarray(mesh.edges_unique, dtype=np.int64)
    spread = np.where(degree == 0, np.abs(defects), 0.0)
    around = np.zeros(len(defects))
    np.maximum.at(around, edges[:, 0], spread[edges[:, 1]])
    np.maximum.at(around, edges[:, 1], spread[edges[:, 0]])
    return candidate & (defects > AUTO_APEX_ISOLATION * around)


def _interior_vertices(mesh):
    """``(N,) bool``: vertices on no boundary edge (their angle defect is meaningful)."""
    return ~boundary_vertices(mesh.faces, len(mesh.vertices))
