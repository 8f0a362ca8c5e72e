"""Adjusting a sampling to the object's sharp edges and conic points (paper, section 3.2.2).

Each sharp chain is followed through the deformation zones it crosses (located in the
lattice of :mod:`morph.parameters`); the grid vertex of every zone crossed moves onto the
chain — onto the chain vertex (an edge end) inside the zone if there is one, else onto the
point of the edge nearest the vertex's half-line (cylinder: in distance; caps: in angle,
i.e. in spherical projection), kept inside the zone. A diagonal is added wherever two
consecutive zones of a chain are diagonal neighbours. Conic points move the vertex whose
zone holds them, last. Where two features claim one vertex or one quad, the later in
priority order wins and the loss is recorded in :class:`Adjustment`.

Everything is vectorised over all chains at once: chains are sampled densely (refined
until consecutive samples fall in neighbouring zones), zone crossings are found by
regula falsi (all of them in one Warp launch) and nearest points in closed form.
"""

from dataclasses import dataclass

import numpy as np

from .search import closest_point_barycentric
from .grid import CYLINDER
from .parameters import ParameterMap, diagonal_of, neighbours
from .sampling import half_lines

#: Initial samples per zone width along a sharp edge, before refinement.
SAMPLES_PER_CELL = 4
#: Segments at most this many cells long whose ends' zones are one or side neighbours get
#: no inner samples (see :func:`_initial_samples`).
DIRECT_CELLS = 1.0
#: Refinement rounds: each halves the gaps between samples in non-neighbouring zones.
REFINE_ROUNDS = 24
#: A diagonal step is refined until its gap is this small (segment parameter), to tell a
#: true corner crossing from a short visit to a third zone.
CORNER_GAP = 1e-7
#: Fractions of the way to the inside end by which a point found a hair outside its zone
#: is tried (:func:`_pull_inside`), and for the few that none brings inside, the rounds and
#: points of a search between the last fraction and the inside end: 1/4096 of that span.
PULL_FRACTIONS = (1e-12, 1e-9, 1e-6, 1e-3)
PULL_ROUNDS = 3
PULL_PROBES = 15
#: Regula falsi iterations for a zone crossing (the zone excess is nearly linear across a
#: bracket of at most a quarter cell).
CROSSING_STEPS = 6


@dataclass
class Adjustment:
    """What adjustment did to one sampling, and what it could not do.

    Attributes
    ----------
    moved : (V,) bool, vertices moved onto a feature
    diagonals : (Q,) int8 per grid quad, 0 none, 1 ``(r,j)–(r+1,j+1)``, 2 ``(r,j+1)–(r+1,j)``
    owner : (V,) int64, the feature item each moved vertex lies on (-1 for none); items
        are numbered chains first (0..C-1), then conic points (C..C+P-1)
    conflicts : (K, 3) int64 rows ``(vertex, winning item, losing item)``: two features
        claimed one vertex at different places and the grid is too coarse for both
    diagonal_conflicts : (K, 3) int64 rows ``(quad, winning item, losing item)``
    gaps : (K, 3) int64 rows ``(item, vertex, vertex)``: consecutive zones of a chain that are
        not grid neighbours (the chain jumps across the parameter space there)
    """

    moved: np.ndarray
    diagonals: np.ndarray
    owner: np.ndarray
    conflicts: np.ndarray
    diagonal_conflicts: np.ndarray
    gaps: np.ndarray

    @classmethod
    def none(cls, grid):
        empty = np.zeros((0, 3), dtype=np.int64)
        return cls(np.zeros(grid.vertex_count, bool), np.zeros(grid.quad_count, np.int8),
                   np.full(grid.vertex_count, -1, np.int64), empty, empty.copy(), empty.copy())


def _half_line_metric(p, half_line):
    """How far points ``p (K, 3)`` are from half-lines ``(origins (K, 3), directions (K, 3),
    cylinder (K,) bool)``: distance on the cylinder, angle on the caps (spherical projection)."""
    origin, d, cylinder = half_line
    w = p - origin
    along = np.einsum("kd,kd->k", w, d)
    across = np.linalg.norm(w - along[:, None] * d, axis=1)
    distance = np.where(along > 0.0, across, np.linalg.norm(w, axis=1))
    angle = np.arctan2(across, along)
    return np.where(cylinder, distance, angle)


def _half_lines_of(axis, grid, vertex):
    """The half-lines of grid vertices ``vertex (K,)``, as :func:`_half_line_metric` takes them."""
    origins, directions = half_lines(*axis, grid, vertex)
    return origins, directions, grid.sheet[vertex] == CYLINDER


def _chain_segments(features):
    """Segments of all chains in order: ``a, b (S, 3)``, ``chain (S,)``, and the indices of
    their ends into ``features.points``, ``ia, ib (S,)``."""
    lengths = np.array([len(c) for c in features.chains], dtype=np.int64)
    if not len(lengths):
        empty = np.zeros(0, np.int64)
        return np.zeros((0, 3)), np.zeros((0, 3)), empty, empty, empty
    joined = np.concatenate(features.chains).astype(np.int64)
    last = (np.cumsum(lengths) - 1)[lengths > 0]  # each chain's last vertex starts no segment
    starts = np.delete(np.arange(len(joined)), last)
    chain = np.repeat(np.arange(len(lengths)), np.maximum(lengths - 1, 0))
    ia, ib = joined[starts], joined[starts + 1]
    return features.points[ia], features.points[ib], chain, ia, ib


def _locate_chain_points(pmap, points, ia, ib):
    """``(rho, theta, zone)``, each ``(len(points),)``, of the chain vertices among
    ``points`` (indices ``ia``, ``ib``), each located once though it ends two segments."""
    used = np.zeros(len(points), dtype=bool)
    used[ia] = used[ib] = True
    used = np.flatnonzero(used)
    rho, theta = np.zeros(len(points)), np.zeros(len(points))
    zone = np.zeros(len(points), dtype=np.int64)
    rho[used], theta[used], zone[used] = pmap.locate(points[used], zone=True)
    return rho, theta, zone


def _initial_samples(grid, rho_a, th_a, rho_b, th_b, kind):
    """Segment index and parameter of initial samples, by each segment's extent in cells
    (from its ends' lattice coordinates); the first and last samples are at t = 0 and 1.

    ``kind (S,)`` is how the zones of each segment's ends neighbour (:func:`neighbours`).
    A segment within one cell whose ends share a zone or lie in two side-neighbour zones
    gets no inner samples: zones are lattice squares, one or two of them side by side make
    a convex region, and the segment's short, nearly straight image stays in it, so inner
    samples would only lengthen its ends' runs. Finely tessellated edges are made of such
    segments, so this spares most of the searches on them.
    """
    dth = np.abs(np.angle(np.exp(1j * (th_b - th_a)))) * grid.angles / (2 * np.pi)
    cells = np.abs(rho_b - rho_a) + dth
    count = np.clip(np.ceil(cells * SAMPLES_PER_CELL).astype(np.int64) + 1, 2, 4096)
    count[(cells <= DIRECT_CELLS) & (kind <= 1)] = 2
    seg = np.repeat(np.arange(len(rho_a)), count)
    first = np.cumsum(count) - count
    t = (np.arange(len(seg)) - first[seg]) / (count[seg] - 1)
    return seg, t


def _refine(pmap, a, b, seg, t, zone_a, zone_b):
    """Insert samples until consecutive samples of a segment lie in the same or neighbouring
    zones, and diagonal steps are short enough to be corner crossings. ``zone_a``, ``zone_b``
    ``(S,)`` are the zones of the segments' ends, where the samples at t = 0 and 1 lie."""
    g = pmap.grid
    zone = np.where(t == 0.0, zone_a[seg], zone_b[seg])
    inner = np.flatnonzero((t > 0.0) & (t < 1.0))
    zone[inner] = pmap.zone(a[seg[inner]] + t[inner, None] * (b[seg[inner]] - a[seg[inner]]))
    kind = neighbours(g, zone[:-1], zone[1:])  # of each pair of consecutive samples
    for _ in range(REFINE_ROUNDS):
        same_seg = seg[1:] == seg[:-1]
        gap = t[1:] - t[:-1]
        bad = same_seg & ((kind == 3) | ((kind == 2) & (gap > CORNER_GAP)))
        if not np.any(bad):
            break
        where = np.flatnonzero(bad)
        mid_t = 0.5 * (t[where] + t[where + 1])
        mid_seg = seg[where]
        mid_zone = pmap.zone(a[mid_seg] + mid_t[:, None] * (b[mid_seg] - a[mid_seg]))
        # Pair `where` splits in two around its new sample: only those pairs' kinds are new.
        left, right = neighbours(g, zone[where], mid_zone), neighbours(g, mid_zone, zone[where + 1])
        kind = np.insert(kind, where + 1, right)
        kind[where + np.arange(len(where))] = left
        seg = np.insert(seg, where + 1, mid_seg)
        t = np.insert(t, where + 1, mid_t)
        zone = np.insert(zone, where + 1, mid_zone)
    return seg, t, zone


def _outside(pmap, rho, theta, zone):
    """How far, in lattice cells, each located point lies outside the zone of grid vertex
    ``zone`` (negative inside): the larger of its ring and angle excesses."""
    g = pmap.grid
    ring, angle = g.vertex_ring[zone], g.vertex_angle[zone]
    cells = theta * g.angles / (2.0 * np.pi)
    gap = np.abs(cells - angle)
    gap = np.minimum(gap, g.angles - gap) - 0.5
    excess = np.maximum(np.abs(rho - ring) - 0.5, gap)
    excess = np.where(ring < 0, rho + 0.5, excess)  # the start pole's zone: rho < -1/2
    return np.where(ring >= g.rings, (g.rings - 0.5) - rho, excess)


def _crossings(pmap, a, b, seg, t_out, t_in, zone_in):
    """Where each segment enters the zone of ``zone_in`` between ``t_out`` (outside) and
    ``t_in`` (inside): regula falsi, Illinois variant, on the zone excess; returns the
    bracket's inside end. One Warp launch searches them all
    (:meth:`ParameterMap.crossings`); the few whose rays leave the quads around their guesses
    (or meet no triangle of the net) are searched again here with every window."""
    # The rays start from the bracket's axis point throughout: the bracket is a fraction of a
    # cell, and the search only has to end inside it.
    foot = pmap.feet(a[seg] + (0.5 * (t_out + t_in))[:, None] * (b[seg] - a[seg]))
    t, settled = pmap.crossings(a[seg], b[seg] - a[seg], t_out, t_in, zone_in, foot, CROSSING_STEPS)
    again = np.flatnonzero(~settled)
    if len(again):
        t[again] = _crossings_on_host(pmap, a, b, seg[again], t_out[again], t_in[again], zone_in[again],
                                      (foot[0][again], foot[1][again]))
    return t


def _crossings_on_host(pmap, a, b, seg, t_out, t_in, zone_in, foot):
    """:func:`_crossings` in numpy, each evaluation a full :meth:`ParameterMap.locate`."""
    lo, hi = t_out.copy(), t_in.copy()

    def excess(t):
        return _outside(pmap, *pmap.locate(a[seg] + t[:, None] * (b[seg] - a[seg]), foot), zone_in)

    f_lo, f_hi = excess(lo), excess(hi)
    f_lo = np.where(f_lo > 0.0, f_lo, 1e-12)  # the outside end must count as outside
    f_hi = np.minimum(f_hi, 0.0)
    side = np.zeros(len(lo), dtype=np.int8)
    for _ in range(CROSSING_STEPS):
        t = np.clip((lo * f_hi - hi * f_lo) / np.where(f_hi != f_lo, f_hi - f_lo, -1.0), np.minimum(lo, hi),
                    np.maximum(lo, hi))
        f = excess(t)
        inside = f <= 0.0
        # Illinois: halve the kept end's value when the same end is kept twice running.
        f_lo = np.where(inside & (side == 1), 0.5 * f_lo, f_lo)
        f_hi = np.where(~inside & (side == -1), 0.5 * f_hi, f_hi)
        hi, f_hi = np.where(inside, t, hi), np.where(inside, f, f_hi)
        lo, f_lo = np.where(inside, lo, t), np.where(inside, f_lo, f)
        side = np.where(inside, 1, -1).astype(np.int8)
    return hi


def _pull_inside(pmap, a, b, seg, t, t_in, zone):
    """``t (K,)`` on segments ``seg``, with those whose points lie outside the zone of
    ``zone (K,)`` moved towards ``t_in`` (inside) until they are in it.

    A nearest point clamped to a crossing can land a hair outside the zone: the crossing
    search casts its rays from one foot per bracket, the zone test from each point's own,
    and the two disagree by some 1e-10 of a cell. Along the segment the metric only grows
    away from the clamped point, so the inside point nearest it is the best one left. The
    point is tried :data:`PULL_FRACTIONS` of the way to ``t_in`` at once and the least that
    lands inside kept, so that it moves by little more than the hair and follows a rigid
    motion of the scene (a bisection over the whole bracket moved it by up to 1/256 of it:
    3e-4 of the diagonal on a prism's rim). What none brings inside is searched between the
    last fraction and ``t_in``, :data:`PULL_PROBES` points at once, :data:`PULL_ROUNDS` times.
    Each zone test costs a launch or two: they are few, and each takes many points.
    """
    t = t.copy()
    out = np.flatnonzero(pmap.zone(_on_segments(a, b, seg, t)) != zone)
    if len(out) == 0:
        return t
    s, z = seg[out], zone[out]
    lo, hi = t[out], t_in[out].copy()  # outside, inside
    fractions = np.asarray(PULL_FRACTIONS)
    lo, hi, pending = _first_inside(pmap, a, b, s, z, lo, hi, lo[:, None] + fractions * (hi - lo)[:, None])
    steps = np.arange(1, PULL_PROBES + 1) / (PULL_PROBES + 1)
    for _ in range(PULL_ROUNDS if len(pending) else 0):
        trials = lo[pending, None] + steps * (hi[pending] - lo[pending])[:, None]
        lo[pending], hi[pending], _ = _first_inside(pmap, a, b, s[pending], z[pending], lo[pending], hi[pending],
                                                    trials)
    t[out] = hi
    return t


def _first_inside(pmap, a, b, seg, zone, lo, hi, trials):
    """Of ``trials (K, S)`` on segments ``seg`` between ``lo`` (outside) and ``hi`` (inside),
    in increasing order of distance from ``lo``, the first inside the zone of ``zone`` and the
    trial before it, tested in one call: the new ``(lo, hi)``, and the rows whose trials were
    all outside (their ``lo`` now the last trial)."""
    count, samples = trials.shape
    points = a[seg][:, None, :] + trials[:, :, None] * (b[seg] - a[seg])[:, None, :]
    inside = pmap.zone(points.reshape(-1, 3)).reshape(count, samples) == zone[:, None]
    first = np.where(inside.any(axis=1), inside.argmax(axis=1), samples)
    rows = np.arange(count)
    new_lo = np.where(first > 0, trials[rows, np.maximum(first - 1, 0)], lo)
    new_hi = np.where(first < samples, trials[rows, np.minimum(first, samples - 1)], hi)
    return new_lo, new_hi, np.flatnonzero(first == samples)


def _on_segments(a, b, seg, t):
    """Points ``a + t (b - a)`` of segments ``seg``: ``(K, 3)``."""
    return a[seg] + t[:, None] * (b[seg] - a[seg])


def _nearest_on_segment(a, b, seg, lo, hi, half_line):
    """Where on each segment ``seg``, within ``[lo, hi]``, the half-line metric is least.

    Along a line the metric is unimodal (the distance to a half-line is convex, the angle to
    a direction quasi-convex), so its least value over an interval is at the line's
    stationary point, clamped to the interval, or at an end: the best of those three.
    Stationary points: on the cylinder the line's closest point to the half-line (to its
    origin where that falls behind it); on the caps the root of d/dt cos∠(w(t), d), linear
    in t for ``w(t) = w0 + t e``.
    """
    origin, d, cylinder = half_line
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    e = b[seg] - a[seg]
    w0 = a[seg] - origin
    dot = lambda x, y: np.einsum("kd,kd->k", x, y)  # noqa: E731
    ed, wd, we, ee, ww = dot(e, d), dot(w0, d), dot(w0, e), dot(e, e), dot(w0, w0)
    with np.errstate(divide="ignore", invalid="ignore"):
        line = -(we - wd * ed) / (ee - ed * ed)
        line = np.where(np.isfinite(line) & (wd + line * ed >= 0.0), line, -we / ee)
        cap = (wd * we - ed * ww) / (ed * we - wd * ee)
    stationary = np.where(cylinder, line, cap)
    stationary = np.clip(np.where(np.isfinite(stationary), stationary, lo), lo, hi)
    candidates = np.stack([stationary, lo, hi])
    score = np.stack([_half_line_metric(a[seg] + c[:, None] * e, half_line) for c in candidates])
    return candidates[np.argmin(score, axis=0), np.arange(len(seg))]


def chain_claims(pmap, features, axis, segments=None):
    """Where each chain wants grid vertices to move.

    Returns one row per run of a chain through a zone, in chain order: ``vertex (K,)``
    (the zone's grid vertex), ``position (K, 3)``, ``item (K,)`` (the chain), and where on
    the chain the position lies: segment ``seg (K,)`` (into ``segments``, the chains'
    segments as :func:`_chain_segments` gives them, found here when not given) and
    parameter ``t (K,)``.
    """
    g = pmap.grid
    a, b, chain, ia, ib = _chain_segments(features) if segments is None else segments
    empty = np.zeros(0, np.int64)
    if len(a) == 0:
        return empty, np.zeros((0, 3)), empty, empty, np.zeros(0)
    rho, theta, end_zone = _locate_chain_points(pmap, features.points, ia, ib)
    kind = neighbours(g, end_zone[ia], end_zone[ib])
    seg, t = _initial_samples(g, rho[ia], theta[ia], rho[ib], theta[ib], kind)
    seg, t, zone = _refine(pmap, a, b, seg, t, end_zone[ia], end_zone[ib])
    item = chain[seg]
    # Runs of consecutive samples of one chain in one zone.
    new_run = np.ones(len(seg), dtype=bool)
    new_run[1:] = (zone[1:] != zone[:-1]) | (item[1:] != item[:-1])
    run = np.cumsum(new_run) - 1
    first = np.flatnonzero(new_run)
    last = np.append(first[1:] - 1, len(seg) - 1)
    run_zone, run_item = zone[first], item[first]
    position = np.empty((len(first), 3))
    # Where on the chain each run's position lies: segment and parameter.
    run_seg, run_t = np.empty(len(first), dtype=np.int64), np.empty(len(first))

    # Runs holding a chain vertex (an edge end) move onto it: the one nearest the half-line.
    # A chain vertex between two segments is sampled twice in a row (t = 1, then t = 0 of
    # the next segment); the second sample stands for both.
    ends = np.flatnonzero((t == 0.0) | (t == 1.0))
    twice = np.zeros(len(ends), dtype=bool)
    twice[:-1] = (t[ends[:-1]] == 1.0) & (ends[1:] == ends[:-1] + 1) & (item[ends[1:]] == item[ends[:-1]])
    ends = ends[~twice]
    has_end = np.zeros(len(first), dtype=bool)
    if len(ends):
        p_end = np.where((t[ends] == 0.0)[:, None], a[seg[ends]], b[seg[ends]])
        # Only runs holding several ends need their ends scored; a lone end wins at score 0.
        several = np.bincount(run[ends], minlength=len(first))[run[ends]] > 1
        score = np.zeros(len(ends))
        score[several] = _half_line_metric(p_end[several], _half_lines_of(axis, g, zone[ends[several]]))
        # Ends come in sample order, so their runs do too: the first least score of each run.
        group = np.flatnonzero(np.diff(run[ends], prepend=-1))
        least = np.repeat(np.minimum.reduceat(score, group), np.diff(np.append(group, len(ends))))
        at_least = np.flatnonzero(score == least)
        pick = at_least[np.flatnonzero(np.diff(run[ends][at_least], prepend=-1))]
        has_end[run[ends[pick]]] = True
        position[run[ends[pick]]] = p_end[pick]
        run_seg[run[ends[pick]]], run_t[run[ends[pick]]] = seg[ends[pick]], t[ends[pick]]

    # Other runs lie inside one segment: find where it enters and leaves the zone, then search it.
    inner = np.flatnonzero(~has_end)
    if len(inner):
        f, l = first[inner], last[inner]
        s = seg[f]
        # Both ends of every run found in one batch.
        both = _crossings(pmap, a, b, np.concatenate([s, s]), np.concatenate([t[f - 1], t[l + 1]]),
                          np.concatenate([t[f], t[l]]), np.concatenate([run_zone[inner], run_zone[inner]]))
        enter, leave = both[:len(inner)], both[len(inner):]
        best_t = _nearest_on_segment(a, b, s, enter, leave, _half_lines_of(axis, g, run_zone[inner]))
        best_t = _pull_inside(pmap, a, b, s, best_t, t[f], run_zone[inner])
        position[inner] = a[s] + best_t[:, None] * (b[s] - a[s])
        run_seg[inner], run_t[inner] = s, best_t

    return run_zone, position, run_item, run_seg, run_t


def _last_wins(keys):
    """Index of the last occurrence of each distinct key, and for every entry its key's winner."""
    keys = np.asarray(keys)
    uniq, rev_first, inverse = np.unique(keys[::-1], return_index=True, return_inverse=True)
    winners = len(keys) - 1 - rev_first
    return winners, winners[inverse[::-1]]


def _resolve(vertex, position, item, diag):
    """Last claim wins per vertex (claims come in priority order). Returns the winners'
    indices into the claims and the ``(vertex, winner, loser)`` conflicts: claims by another
    feature at a different place."""
    if len(vertex) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    winners, winner_of = _last_wins(vertex)
    lost = (item != item[winner_of]) & (np.linalg.norm(position - position[winner_of], axis=1) > 1e-9 * diag)
    conflicts = np.stack([vertex[lost], item[winner_of][lost], item[lost]], axis=1)
    return np.sort(winners), np.unique(conflicts, axis=0).astype(np.int64).reshape(-1, 3)


def adjust(sampling, features, bvh, device=None):
    """Move ``sampling``'s vertices onto ``features`` and add diagonals.

    Parameters
    ----------
    sampling : Sampling, plain (as :func:`morph.sample` makes it without features)
    features : Features of the sampled mesh
    bvh : SurfaceBVH of the input mesh (to find the triangle under each moved vertex)

    Returns
    -------
    (vertices (V, 3), face_index (V,), barycentric (V, 3), Adjustment)
    """
    grid = sampling.grid
    pmap = ParameterMap(sampling.vertices, sampling.axis_points, sampling.axis_frames, grid, device)
    segments = _chain_segments(features)
    axis = (sampling.axis_points, sampling.axis_frames)
    vertex, position, item, seg, t = chain_claims(pmap, features, axis, segments)
    runs = vertex, position, item
    chains = len(features.chains)
    conic = features.points[features.conic_points]
    if len(conic):
        vertex = np.concatenate([vertex, pmap.zone(conic)])
        position = np.concatenate([position, conic])
        item = np.concatenate([item, chains + np.arange(len(conic))])
        seg = np.concatenate([seg, np.full(len(conic), -1)])  # a conic point lies on no segment
        t = np.concatenate([t, np.zeros(len(conic))])
    diag = bvh.diagonal
    keep, conflicts = _resolve(vertex, position, item, diag)
    vertex, position, item, seg, t = vertex[keep], position[keep], item[keep], seg[keep], t[keep]

    vertices = sampling.vertices.copy()
    vertices[vertex] = position
    face_index = sampling.face_index.copy()
    barycentric = sampling.barycentric.copy()
    if len(vertex):
        face_index[vertex], barycentric[vertex] = _input_triangles(features, bvh, segments, seg, t, position)
    moved = np.zeros(grid.vertex_count, dtype=bool)
    moved[vertex] = True
    owner = np.full(grid.vertex_count, -1, dtype=np.int64)
    owner[vertex] = item
    steps = _chain_steps(*runs, vertices, 1e-9 * diag)
    diagonals, diagonal_conflicts, gaps = _diagonals(grid, steps)
    report = Adjustment(moved, diagonals, owner, conflicts, diagonal_conflicts, gaps)
    return vertices, face_index, barycentric, report


def _input_triangles(features, bvh, segments, seg, t, position):
    """The input triangle under each moved vertex and its barycentric weights there:
    ``(face (K,), weights (K, 3))``.

    A vertex moved to parameter t of chain segment ``seg`` of ``segments`` (as
    :func:`_chain_segments` gives them; -1: a conic point) lies on that
    sharp edge, so where the features know the faces beside their edges, one of those is
    the triangle and the weights are ``1 - t`` and ``t`` at the edge's ends; elsewhere the
    triangle is the nearest one in the input's BVH.
    """
    face = np.full(len(seg), -1, dtype=np.int64)
    weights = np.zeros((len(seg), 3))
    edges = features.sharp_edges
    on_edge = np.flatnonzero(seg >= 0)
    if features.edge_faces is not None and len(edges) and len(on_edge):
        _, _, _, ia, ib = segments
        a, b, u = ia[seg[on_edge]], ib[seg[on_edge]], t[on_edge]
        n = len(features.points)
        keys = np.minimum(edges[:, 0], edges[:, 1]) * n + np.maximum(edges[:, 0], edges[:, 1])
        order = np.argsort(keys, kind="stable")
        wanted = np.minimum(a, b) * n + np.maximum(a, b)
        row = order[np.minimum(np.searchsorted(keys[order], wanted), len(keys) - 1)]
        candidate = features.edge_faces[row, 0]
        corners = bvh.faces[candidate]
        w = (corners == a[:, None]) * (1.0 - u)[:, None] + (corners == b[:, None]) * u[:, None]
        # Only where the edge is a sharp edge of this very mesh and the face holds both ends.
        ok = (keys[row] == wanted) & np.any(corners == a[:, None], axis=1) & np.any(corners == b[:, None], axis=1)
        face[on_edge[ok]], weights[on_edge[ok]] = candidate[ok], w[ok]
    rest = np.flatnonzero(face < 0)
    if len(rest):
        face[rest] = bvh.closest_faces(position[rest])
        weights[rest] = closest_point_barycentric(position[rest], bvh.vertices[bvh.faces[face[rest]]])[1]
    return face, weights


def _chain_steps(run_zone, run_position, run_item, vertices, tol):
    """``(item, a, b)`` steps between consecutive zones of each chain's path, skipping the
    zones whose vertex ended up elsewhere (another feature won it). Where the skipped
    vertex's two path neighbours are diagonal neighbours, as often beside a corner, the
    chain is still covered, by that diagonal."""
    kept = np.linalg.norm(vertices[run_zone] - run_position, axis=1) <= tol
    zone, item = run_zone[kept], run_item[kept]
    same = (item[1:] == item[:-1]) & (zone[1:] != zone[:-1])
    return np.stack([item[:-1], zone[:-1], zone[1:]], axis=1)[same]


def _diagonals(grid, steps):
    """Diagonals from chains' consecutive zones; later items win a quad."""
    diagonals = np.zeros(grid.quad_count, dtype=np.int8)
    empty = np.zeros((0, 3), dtype=np.int64)
    if len(steps) == 0:
        return diagonals, empty, empty
    kind = neighbours(grid, steps[:, 1], steps[:, 2])
    gaps = steps[kind == 3]
    diag = steps[kind == 2]
    if len(diag) == 0:
        return diagonals, empty, gaps
    quad, which = diagonal_of(grid, diag[:, 1], diag[:, 2])
    winners, winner_of = _last_wins(quad)
    diagonals[quad[winners]] = which[winners]
    lost = (which != which[winner_of]) & (diag[:, 0] != diag[winner_of, 0])
    conflicts = np.stack([quad[lost], diag[winner_of, 0][lost], diag[lost, 0]], axis=1)
    return diagonals, np.unique(conflicts, axis=0).astype(np.int64).reshape(-1, 3), gaps
