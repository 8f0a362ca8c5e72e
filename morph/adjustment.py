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

A guard then compares the adjusted sampling with the plain one (:func:`_guard`): where a
move makes a face flipped (facing the axis) or degenerate, or makes two faces cross, and
the plain sampling's faces are not, the quad is split the other way or the move undone,
and the faces around are checked again. On a noisy mesh forced to adjust to every sharp
edge this is what keeps needle spikes out; on CAD models it undoes a few moves beside
corners, where the grid is too coarse for the features meeting there.
"""

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from kernels import intersect

from .search import closest_point_barycentric
from .grid import CYLINDER
from .parameters import ParameterMap, diagonal_of, neighbours
from .report import face_problems, facing_against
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
#: Rounds of the guard (:func:`_guard`) that undo moves: in the first
#: :data:`GUARD_WORST_ROUNDS` one move per bad face, then every move in it, and after
#: :data:`GUARD_ROUNDS` every move within a growing number of grid steps of it.
GUARD_ROUNDS = 6
GUARD_WORST_ROUNDS = 2
#: A moved triangle is tested for crossings against the faces within this many grid cells
#: of it: a moved vertex stays inside its own deformation zone, so its faces cover the
#: parameter space of their own zones and their neighbours' only.
GUARD_REACH = 1
#: Faces whose footprint in the (ρ, θ) lattice is folded or thinner than this (in cells;
#: a face of the plain sampling covers half a cell) are where the sampled surface may fold
#: over itself: the guard looks for crossings beside them (and only there).
GUARD_FOOTPRINT = 0.05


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
    undone : (U,) int64, vertices whose move was undone, in increasing order: it made a
        sampled face flipped (facing the axis), degenerate (other than three moved vertices
        in a line along a feature) or crossing another face, where the plain sampling's face
        was not; these vertices keep their plain positions
    undone_owner : (U,) int64, the feature item each undone vertex had been moved onto
    resplit : (R,) int64, quads that no chain gave a diagonal, split the other way from the
        plain sampling (``base``) by the guard, because the plain split made a face flipped,
        crossing, or degenerate in line along a feature (a chain turning through three of
        the quad's corners); :attr:`split` has them, ``diagonals`` does not
    base : (Q,) int8, how the plain sampling split its quads (its own ``diagonals``: the
        usual split everywhere from rays; through the flow, some quads the other way)
    """

    moved: np.ndarray
    diagonals: np.ndarray
    owner: np.ndarray
    conflicts: np.ndarray
    diagonal_conflicts: np.ndarray
    gaps: np.ndarray
    undone: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    undone_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    resplit: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    base: np.ndarray | None = None

    def __post_init__(self):
        if self.base is None:
            self.base = np.zeros(len(self.diagonals), dtype=np.int8)

    @property
    def split(self):
        """``(Q,) int8`` how each quad is split: ``diagonals`` where a chain set one, else
        ``base``, turned the other way for the quads in ``resplit``."""
        return _split(self.diagonals, self.base, _mask(self.resplit, len(self.diagonals)))

    @classmethod
    def none(cls, grid, base=None):
        """Nothing moved: the plain sampling split as ``base`` (its ``diagonals``)."""
        empty = np.zeros((0, 3), dtype=np.int64)
        return cls(np.zeros(grid.vertex_count, bool), np.zeros(grid.quad_count, np.int8),
                   np.full(grid.vertex_count, -1, np.int64), empty, empty.copy(), empty.copy(), base=base)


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
    """The half-lines of grid vertices ``vertex (K,)``, as :func:`_half_line_metric` takes them;
    ``axis`` is ``(points, frames)``, ``(points, frames, lattice warp or None)`` or, for a
    sampling through the flow, a function of ``(grid, vertex)`` that gives them
    (:meth:`morph.flow.FlowMap.half_lines`)."""
    if callable(axis):
        return axis(grid, vertex)
    points, frames, *warp = axis
    origins, directions = half_lines(points, frames, grid, vertex, *warp)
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


def adjust(sampling, features, bvh, device=None, guard=True, flow_map=None):
    """Move ``sampling``'s vertices onto ``features`` and add diagonals.

    Parameters
    ----------
    sampling : Sampling, plain (as :func:`morph.sample` makes it without features)
    features : Features of the sampled mesh
    bvh : SurfaceBVH of the input mesh (to find the triangle under each moved vertex)
    guard : bool, undo the moves that would make a face flipped or degenerate or make two
        faces cross where the plain sampling's do not (:func:`_guard`); recorded in
        ``Adjustment.undone`` and ``Adjustment.resplit``
    flow_map : for a sampling through the flow, its :class:`morph.flow.FlowMap`: features
        are located in the grid through the flow, not by rays from the axis

    Returns
    -------
    (vertices (V, 3), face_index (V,), barycentric (V, 3), Adjustment)
    """
    grid = sampling.grid
    if flow_map is None:
        pmap = ParameterMap(sampling.vertices, sampling.axis_points, sampling.axis_frames, grid, device)
        axis = (sampling.axis_points, sampling.axis_frames, sampling.warp)  # the half-lines as sampled
    else:
        pmap, axis = flow_map, partial(flow_map.half_lines, sampling.vertices, sampling.face_index)
    segments = _chain_segments(features)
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
    undone, resplit = np.zeros(0, np.int64), np.zeros(grid.quad_count, dtype=bool)
    if guard:
        undone, resplit = _guard(sampling, pmap, vertices, face_index, barycentric, moved, runs, 1e-9 * diag)
    undone_owner = owner[undone]
    owner[undone] = -1
    steps = _chain_steps(*runs, vertices, 1e-9 * diag, _mask(undone, grid.vertex_count))
    diagonals, diagonal_conflicts, gaps = _diagonals(grid, steps)
    resplit &= diagonals == 0
    report = Adjustment(moved, diagonals, owner, conflicts, diagonal_conflicts, gaps, undone, undone_owner,
                        np.flatnonzero(resplit), np.asarray(sampling.diagonals, dtype=np.int8))
    return vertices, face_index, barycentric, report


def _guard(sampling, pmap, vertices, face_index, barycentric, moved, runs, tol):
    """Undo what makes the adjusted sampling worse than the plain one.

    Where a face touching a moved vertex is flipped, degenerate or crosses another face and
    the plain sampling's face is not (:func:`_new_problems`), the guard first splits the
    face's quad the other way, if no chain's diagonal holds it (a quad whose corners sit on
    two features, beside a corner, is often only badly split); where that does not help, it
    undoes moves: the vertex goes back to its plain position, hit and all, and the chains'
    diagonals are drawn again without it. In the first :data:`GUARD_WORST_ROUNDS` rounds one
    move per face: the corner a chain turns through where all three vertices moved, else
    the move that went farthest; later every move in the face, and after
    :data:`GUARD_ROUNDS` rounds every move within one more grid step each round, until no
    face is worse (at worst, the plain sampling). Each round after the first looks again
    only at the faces beside what the last one changed. Faces whose three vertices all moved
    may be degenerate: three grid vertices in a line along a sharp edge are the construction.

    ``vertices``, ``face_index``, ``barycentric`` and ``moved`` are updated in place.
    Returns ``(undone (U,) int64 sorted, resplit (Q,) bool)``: the undone vertices, and the
    quads split the other way from the plain sampling's ``diagonals`` where the chains set
    no diagonal.
    """
    grid, plain, base = sampling.grid, sampling.vertices, sampling.diagonals
    lattice = _lattice(grid, pmap, vertices, moved)
    undone = np.zeros(grid.vertex_count, dtype=bool)
    resplit = np.zeros(grid.quad_count, dtype=bool)
    tried = np.zeros(grid.quad_count, dtype=bool)
    around = np.flatnonzero(moved)  # the vertices whose faces are looked at this round
    round_ = 0
    while len(around) and moved.any():
        chained, _, _ = _diagonals(grid, _chain_steps(*runs, vertices, tol, undone))
        diagonals = _split(chained, base, resplit)
        bad, line = _new_problems(sampling, vertices, lattice, _faces_around(grid, around), moved, diagonals,
                                  pmap.diagonal, face_index)
        # A chain turning through three corners of a quad makes a degenerate face there, in
        # line along the feature; split the other way, the quad holds two faces of area.
        line = line[(line < 2 * grid.quad_count) & ~tried[np.minimum(line // 2, grid.quad_count - 1)]]
        line = line[chained[line // 2] == 0]
        if len(bad) == 0 and len(line) == 0:
            break
        changed = [grid.quads[line // 2].ravel()]
        tried[line // 2] = resplit[line // 2] = True
        quad = np.minimum(bad // 2, grid.quad_count - 1)
        in_quad = bad < 2 * grid.quad_count
        free = in_quad & (chained[quad] == 0)
        resplit[quad[free & resplit[quad]]] = False  # split the other way and still bad: back
        fresh = free & ~tried[quad]
        tried[quad[fresh]] = resplit[quad[fresh]] = True
        changed.append(grid.quads[quad[free]].ravel())
        bad, in_quad = bad[~fresh], in_quad[~fresh]
        if len(bad):
            corners = _corners(grid, bad, diagonals)
            if round_ < GUARD_WORST_ROUNDS:
                rows = np.arange(len(bad))
                shift = np.where(moved[corners], np.linalg.norm(vertices[corners] - plain[corners], axis=2), -1.0)
                back = corners[rows, np.argmax(shift, axis=1)]
                # A face whose three vertices all moved is a chain turning through three
                # corners of a quad: the corner off the quad's diagonal goes back, and the
                # chain's diagonal between the other two covers it.
                inside = moved[corners].all(axis=1) & in_quad
                back[inside] = corners[rows, _off_diagonal(bad, diagonals)][inside]
            else:
                spread = np.unique(corners)
                for _ in range(max(round_ - GUARD_ROUNDS + 1, 0)):
                    spread = np.unique(_corners(grid, _faces_around(grid, spread), diagonals))
                back = spread[moved[spread]]
            back = np.unique(back)
            vertices[back] = plain[back]
            face_index[back] = sampling.face_index[back]
            barycentric[back] = sampling.barycentric[back]
            moved[back] = False
            undone[back] = True
            lattice[back, 0], lattice[back, 1] = grid.vertex_ring[back], grid.vertex_angle[back]
            changed.append(back)
            round_ += 1
        # A change reaches the faces beside it and, through the diagonals redrawn, the next
        # quads: the vertices of the faces around the changed ones are looked at again.
        changed = np.unique(np.concatenate(changed))
        around = np.unique(_corners(grid, _faces_around(grid, changed), diagonals))
    return np.flatnonzero(undone), resplit


def _faces_around(grid, vertex):
    """Indices (sorted, unique) of the faces of the quads and pole fans around grid
    vertices ``vertex (K,)``: every face that can hold one of them, whatever the splits."""
    m, rows, quads = grid.angles, grid.rings - 1, 2 * grid.quad_count
    vertex = np.asarray(vertex, dtype=np.int64)
    out = np.zeros(grid.triangle_count, dtype=bool)
    if np.any(vertex == 0):
        out[quads:quads + m] = True
    if np.any(vertex == grid.vertex_count - 1):
        out[quads + m:] = True
    pole = (vertex == 0) | (vertex == grid.vertex_count - 1)
    r, j = np.divmod(vertex[~pole] - 1, m)
    for dj in (-1, 0):
        for dr in (-1, 0):
            row, col = r + dr, (j + dj) % m
            ok = (row >= 0) & (row < rows)
            q = row[ok] * m + col[ok]
            out[2 * q] = out[2 * q + 1] = True
        out[quads + (j[r == 0] + dj) % m] = True  # the start pole's fan: face j holds (0, j) and (0, j + 1)
        out[quads + m + (j[r == rows] + dj) % m] = True
    return np.flatnonzero(out)


def _corners(grid, face, diagonals):
    """``(K, 3) int64`` corners of faces ``face (K,)`` of :meth:`Grid.triangulate(diagonals)`,
    without building the whole triangulation."""
    face = np.asarray(face, dtype=np.int64)
    quads = 2 * grid.quad_count
    out = np.empty((len(face), 3), dtype=np.int64)
    fan = face >= quads
    out[fan] = grid.pole_triangles[face[fan] - quads]
    q = face[~fan] // 2
    second = face[~fan] % 2 == 1
    other = diagonals[q] == 2
    pattern = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3]])[2 * other + second]
    out[~fan] = np.take_along_axis(grid.quads[q], pattern, axis=1)
    return out


def _off_diagonal(face, diagonals):
    """``(K,)`` corner (0, 1 or 2) of each quad face ``face`` (as :meth:`Grid.triangulate`
    orders them) opposite the quad's diagonal: the corner the chain turns through."""
    quad = np.minimum(face // 2, len(diagonals) - 1)
    second = face % 2 == 1
    # Split 0/1: faces q[0, 1, 2] and q[0, 2, 3], diagonal q0-q2, corners q1 (1) and q3 (2).
    # Split 2: faces q[0, 1, 3] and q[1, 2, 3], diagonal q1-q3, corners q0 (0) and q2 (1).
    return np.where(diagonals[quad] == 2, np.where(second, 1, 0), np.where(second, 2, 1))


def _lattice(grid, pmap, vertices, moved):
    """``(V, 2)`` lattice coordinates (ρ, θ in angle cells) of the sampling ``vertices``: a
    grid vertex's own (r, j), and for the ``moved`` ones (a mask or indices) where
    ``pmap`` locates them."""
    out = np.stack([grid.vertex_ring, grid.vertex_angle], axis=1).astype(np.float64)
    index = np.flatnonzero(moved) if np.asarray(moved).dtype == bool else np.asarray(moved)
    if len(index):
        rho, theta = pmap.locate(vertices[index])
        out[index] = np.stack([rho, theta * grid.angles / (2.0 * np.pi)], axis=1)
    return out


def _footprint(grid, lattice, corners):
    """``(K,)`` signed area, in lattice cells, of the faces ``corners (K, 3)`` in the (ρ, θ)
    lattice, positive for the grid's own winding; NaN for a pole's fan faces (no θ there)."""
    at = lattice[corners]
    m = grid.angles
    d = at[:, 1:] - at[:, :1]
    d[..., 1] = np.mod(d[..., 1] + 0.5 * m, m) - 0.5 * m  # across the θ seam
    area = 0.5 * (d[:, 0, 0] * d[:, 1, 1] - d[:, 0, 1] * d[:, 1, 0])
    pole = (grid.vertex_ring[corners] < 0).any(axis=1) | (grid.vertex_ring[corners] >= grid.rings).any(axis=1)
    return np.where(pole, np.nan, -area)  # the grid's faces run (ρ, θ) clockwise


def _new_problems(sampling, vertices, lattice, candidates, moved, diagonals, diagonal, face_index):
    """Of the faces ``candidates`` (indices into the triangulation of ``diagonals``), those
    touching a moved vertex whose moves the guard undoes: flipped or degenerate where the
    plain sampling's face is not; and of each pair of faces that cross where the plain
    sampling's do not, one: the face in more such pairs, else the one whose vertices moved
    farther. A face the plain sampling does not have (across a quad split the other way)
    counts as clean there. ``diagonal`` is the size degenerate faces are measured against
    (the plain sampling's: a move onto the surface hardly changes it). Through the flow a
    face is flipped where it faces against the input beneath its corners (their input faces
    ``face_index``, as the report counts them), not towards the axis.

    Crossings are looked for beside the faces folded or thin (:data:`GUARD_FOOTPRINT`) in
    the lattice (``lattice``, the vertices' (ρ, θ)), a pole's fan faces, and the faces
    flipped as the plain sampling's were: elsewhere the faces cover the parameter space in
    order, one beside the other, and the sampled surface over it is a graph along the
    half-lines, whose faces cannot cross.
    """
    plain, points, attachment = sampling.vertices, sampling.axis_points, sampling.attachment
    grid = sampling.grid
    corners = _corners(grid, candidates, diagonals)
    touched = moved[corners].any(axis=1)
    candidates, corners = candidates[touched], corners[touched]
    if len(candidates) == 0:
        return candidates, candidates
    flowed = sampling.through == "flow"
    degenerate, flipped = face_problems(vertices, corners, points, attachment, diagonal=diagonal)
    if flowed:
        flipped = ~degenerate & facing_against(sampling.mesh, vertices, corners, face_index)
    # The plain sampling's faces, where the adjusted ones have a problem: did it have it too?
    was_degenerate, was_flipped = np.zeros_like(degenerate), np.zeros_like(flipped)
    base = sampling.diagonals
    ill = np.flatnonzero((degenerate | flipped) & ~_not_plain(grid, candidates, diagonals, base))
    was_degenerate[ill], was_flipped[ill] = face_problems(plain, corners[ill], points, attachment, diagonal=diagonal)
    if flowed:
        was_flipped[ill] = ~was_degenerate[ill] & facing_against(sampling.mesh, plain, corners[ill], sampling.face_index)
    in_line = moved[corners].all(axis=1)
    bad = (flipped & ~was_flipped) | (degenerate & ~was_degenerate & ~in_line)
    line = candidates[degenerate & ~was_degenerate & in_line]
    footprint = _footprint(grid, lattice, corners)
    suspect = flipped | ~(footprint >= GUARD_FOOTPRINT)  # NaN (a fan face) is suspect too
    out = [candidates[bad]]
    pairs = _crossing_pairs(vertices, grid, candidates[suspect & ~bad], diagonals)
    if len(pairs):
        was = triangles_cross(plain[_corners(grid, pairs[:, 0], diagonals)], plain[_corners(grid, pairs[:, 1], diagonals)])
        was &= ~_not_plain(grid, pairs[:, 0], diagonals, base) & ~_not_plain(grid, pairs[:, 1], diagonals, base)
        pairs = pairs[~was]
    if len(pairs):
        face, inverse = np.unique(pairs, return_inverse=True)
        count = np.bincount(inverse.ravel())[inverse.reshape(-1, 2)]
        corner = _corners(grid, face, diagonals)[inverse.reshape(-1, 2)]  # (P, 2, 3)
        reach = np.where(moved[corner], np.linalg.norm(vertices[corner] - plain[corner], axis=3), -1.0).max(axis=2)
        # Of each pair, the second face takes the blame where it is in more pairs, or in as
        # many and moved farther; a face with no move left in it (reach -1) never does.
        second = (reach[:, 1] >= 0) & ((reach[:, 0] < 0) | (count[:, 1] > count[:, 0])
                                       | ((count[:, 1] == count[:, 0]) & (reach[:, 1] > reach[:, 0])))
        out.append(pairs[np.arange(len(pairs)), second.astype(np.int64)])
    return np.unique(np.concatenate(out)), line


def _not_plain(grid, face, diagonals, base):
    """``(K,) bool``: faces ``face`` of quads split by ``diagonals`` the other way from the
    plain sampling's ``base``, which the plain sampling does not have."""
    quad = np.minimum(face // 2, grid.quad_count - 1)
    return (face < 2 * grid.quad_count) & ((diagonals[quad] == 2) != (base[quad] == 2))


def _split(chained, base, resplit):
    """``(Q,) int8``: the chains' diagonals ``chained`` where set (non-zero), else the plain
    sampling's split ``base``, turned the other way where ``resplit (Q,) bool``."""
    turned = np.where(base == 2, np.int8(0), np.int8(2))
    return np.where(chained != 0, chained, np.where(resplit, turned, base)).astype(np.int8)


def _crossing_pairs(vertices, grid, subset, diagonals):
    """``(P, 2) int64`` pairs of faces (indices into the triangulation of ``diagonals``,
    each pair once, smaller first) that cross and share no vertex, one of them in
    ``subset``, the other within :data:`GUARD_REACH` grid cells of it, tested in float64
    (:func:`triangles_cross`) where their bounding boxes overlap. A pole's fan faces are the
    cells of a row beyond the first and last rings.

    Why the grid and not a search of the whole mesh: a moved vertex stays inside its own
    deformation zone, so the faces of a moved vertex cover, in parameter space, their own
    cells and their neighbours' only, and two faces that cross overlap there. (A pole's zone
    is a disc reaching half way to the first ring: its fan faces, whose other corners are
    that ring's vertices, still cover no more than their own cells and their neighbours'
    beyond the disc, and inside it they share the pole.) The grid gives the pairs without
    building a tree, and float64 does not read touching as crossing beside the slivers that
    adjustment leaves along sharp edges (morph.check's float32 kernel does).
    """
    if len(subset) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    m, rows, reach = grid.angles, grid.rings - 1, GUARD_REACH  # quad rows 0..rows-1
    quads = 2 * grid.quad_count
    fan = subset >= quads
    # Cells: quad q at (q // m, q % m); the start fan's face j at (-1, j), the end fan's at (rows, j).
    row = np.where(fan, np.where(subset < quads + m, -1, rows), subset // 2 // m)
    col = np.where(fan, (subset - quads) % m, subset // 2 % m)
    offsets = np.arange(-reach, reach + 1)
    dr, dc = (x.ravel() for x in np.meshgrid(offsets, offsets, indexing="ij"))
    mine = np.repeat(subset, len(dr))
    r = np.repeat(row, len(dr)) + np.tile(dr, len(row))
    c = (np.repeat(col, len(dr)) + np.tile(dc, len(row))) % m
    inside = (r >= -1) & (r <= rows)
    mine, r, c = mine[inside], r[inside], c[inside]
    quad = (r >= 0) & (r < rows)
    other = np.where(quad, 2 * (np.clip(r, 0, rows - 1) * m + c), np.where(r < 0, quads + c, quads + m + c))
    mine, other = np.concatenate([mine, mine[quad]]), np.concatenate([other, other[quad] + 1])  # two faces a quad
    # Each pair once: a pair of two subset faces is kept from its smaller face only.
    member = np.zeros(quads + 2 * m, dtype=bool)
    member[subset] = True
    keep = (other != mine) & (~member[other] | (mine < other))
    mine, other = mine[keep], other[keep]
    a, b = _corners(grid, mine, diagonals), _corners(grid, other, diagonals)
    tri_a, tri_b = vertices[a], vertices[b]
    overlap = np.all((tri_a.min(axis=1) <= tri_b.max(axis=1)) & (tri_b.min(axis=1) <= tri_a.max(axis=1)), axis=1)
    overlap &= ~(a[:, :, None] == b[:, None, :]).any(axis=(1, 2))
    cross = np.flatnonzero(overlap)
    cross = cross[triangles_cross(tri_a[cross], tri_b[cross])]
    return np.unique(np.sort(np.stack([mine[cross], other[cross]], axis=1), axis=1), axis=0).reshape(-1, 2)


def _segments_cross(p, q, a, b, c):
    """Whether segments ``pq`` pass through the interiors of triangles ``abc`` (all ``(K, 3)``):
    the float64 twin of ``kernels.intersect.segment_crosses``, with its tolerance."""
    eps = float(intersect.EPS)
    d, e1, e2 = q - p, b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("kd,kd->k", e1, h)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d, axis=1)
    ok = np.abs(det) > 1e-12 * scale
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p - a
    u = np.einsum("kd,kd->k", s, h) * inv
    k = np.cross(s, e1)
    v = np.einsum("kd,kd->k", d, k) * inv
    t = np.einsum("kd,kd->k", e2, k) * inv
    return ok & (u > eps) & (u < 1.0 - eps) & (v > eps) & (u + v < 1.0 - eps) & (t > eps) & (t < 1.0 - eps)


def triangles_cross(first, second):
    """``(K,) bool``: whether triangles ``first (K, 3, 3)`` and ``second (K, 3, 3)`` cross (an
    edge of one through the other's interior), in float64, as ``kernels.intersect`` tests.
    Pairs where one triangle lies wholly on one side of the other's plane are settled
    first, without the edge tests."""
    out = np.zeros(len(first), dtype=bool)
    apart = np.zeros(len(first), dtype=bool)
    for x, y in ((first, second), (second, first)):
        normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        side = np.einsum("kvd,kd->kv", y - x[:, :1], normal)
        apart |= np.all(side > 0.0, axis=1) | np.all(side < 0.0, axis=1)
    todo = np.flatnonzero(~apart)
    x, y = first[todo], second[todo]
    hit = np.zeros(len(todo), dtype=bool)
    for a, b in ((x, y), (y, x)):
        for k in range(3):
            hit |= _segments_cross(a[:, k], a[:, (k + 1) % 3], b[:, 0], b[:, 1], b[:, 2])
    out[todo] = hit
    return out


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


def _mask(indices, count):
    out = np.zeros(count, dtype=bool)
    out[indices] = True
    return out


def _chain_steps(run_zone, run_position, run_item, vertices, tol, undone=None):
    """``(item, a, b)`` steps between consecutive zones of each chain's path, skipping the
    zones whose vertex ended up elsewhere (another feature won it, or its move was
    ``undone``, a ``(V,) bool`` mask). Where the skipped vertex's two path neighbours are diagonal neighbours, as
    often beside a corner, the chain is still covered, by that diagonal."""
    kept = np.linalg.norm(vertices[run_zone] - run_position, axis=1) <= tol
    if undone is not None:
        kept &= ~undone[run_zone]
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
