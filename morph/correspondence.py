"""Corresponding features: two objects' sharp edges and corners matched and put on the same grid vertices.

Adjustment (:mod:`morph.adjustment`) fits each sampling to its own features, but the two
objects' features then fall on different grid vertices, and the in-betweens tear along
them. Before sampling, :func:`correspond` therefore

1. *locates* every feature of both objects in its lattice (ρ, θ; :mod:`morph.lattice_warp`)
   around its axis, and sorts the chains into **rims**, loops of chains that go once around
   the axis (a box's top edges, a cone's base), and **edges**, chains that keep one angle
   around the axis (a prism's vertical edges); chains that are neither are left to
   adjustment alone. A rim that crosses from the cylinder onto a cap (a slanted top around
   an axis that nearly reaches it) moves the start of that cap's half-lines inwards, short
   of the rim, so that it lies wholly on the cap, and the object is located again;
2. *matches* them: rims by their order along the axis, edges by their order around it
   (each an order-keeping alignment of least total distance; a feature with no partner
   closer than :data:`RIM_SKIP` rings or :data:`EDGE_SKIP` radians is left to vanish or
   appear, as the report allows), then the tips (conic points off the axis and on no sharp
   edge: a cone's apex) each with its nearest, or as the user pairs them;
3. *warps* both lattices (:class:`morph.lattice_warp.LatticeWarp`) so that each matched
   edge lies on one grid angle and each matched rim on one grid ring in both objects: the
   angles of all rings move together (an edge keeps its angle along the axis), spread
   between the edges in proportion to the arc length of the object's middle cross-section;
   a rim on a cap is put on its ring angle by angle (each half-line's polar angle through
   the rim's point at that angle), a rim on the cylinder moves its ring's section along the
   axis (to its mean place, the ring's half-lines tilted through its points where it is not
   square to the axis); the cap rings around a rim are spread evenly along a face across
   the axis (pole to rim) and one along it (rim to cylinder), other rings evenly in ring
   coordinate between their neighbours.

Corners, where a matched rim meets a matched edge, then lie on one grid vertex in both.
A matched pair of conic points is put on one grid vertex (its angle for all rings, its ring
only on its own angle). Through three or more objects (:func:`correspond_all`) each is
matched with the next, and a feature matched through a run of them is placed in all.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .frames import rotation_minimizing_frames
from .lattice_warp import LatticeWarp, points_at_shares, rho_to_alpha
from .device import resolve
from .parameters import closest_on_polyline, polyline_blocks

#: What ``correspond`` accepts besides a list of pairs.
MODES = ("auto", "none")
#: A rim matched with one more than this many rings away from it is left unmatched instead.
RIM_SKIP = 2.0
#: An edge matched with one more than this many radians around the axis from it is left unmatched.
EDGE_SKIP = np.pi / 4
#: A chain is an edge where its angle around the axis varies by at most this many angle cells.
EDGE_SPREAD = 0.05
#: A loop of chains is a rim where its turn around the axis is within this share of a full turn.
RIM_TURN = 0.02
#: Turns of one object's edges against the other's aligned in full, at most (see match_edges).
SHIFTS_ALIGNED = 8
#: Rays per angle cell of the middle cross-section whose arc length spreads the angles (on a
#: straight side the spread is exact with any number: the rays' points lie on the side).
ARC_SAMPLES = 8
#: Points this close to the axis (times the object's size) have no angle around it.
ON_AXIS = 1e-9
#: A rim that crosses from the cylinder onto a cap moves the start of that cap's half-lines
#: inwards, to this many section spacings short of the rim's nearest point, so that the whole
#: rim lies on the cap (a box's tilted top around an axis that nearly reaches it)...
END_CLEARANCE = 0.5
#: ... by at most this share of the axis: farther, the cap would take too much of the side.
END_MOVE = 0.25
#: A rim on the cylinder whose crossings of the grid angles lie farther apart than this many
#: rings along the axis is not square to it: its ring's half-lines are tilted to follow it.
TILT_RINGS = 1e-6
#: Kinds of a feature group.
RIM, EDGE, CONIC = "rim", "edge", "conic"
#: Regions a rim lies in.
START_CAP, CYLINDER, END_CAP = "start cap", "cylinder", "end cap"


@dataclass(eq=False, slots=True)  # one made for each corner of a CAD part: kept cheap, told apart by identity
class Group:
    """One feature of an object as correspondence sees it (two groups are equal only when
    they are the same one).

    Attributes
    ----------
    kind : "rim", "edge" or "conic"
    items : tuple of int, the feature items it is made of (chains 0..C-1, then conic points
        C..C+P-1, as :class:`morph.adjustment.Adjustment` numbers them)
    rho : float, mean ring coordinate; theta : float, mean angle (radians; edges and conic points)
    region : "start cap", "cylinder", "end cap" or "" where a rim crosses from one to another
    vertices : (L,) int64, its points in order, as indices into the features' points (a rim:
        its loop, closed)
    """

    kind: str
    items: tuple
    rho: float
    theta: float
    region: str
    vertices: np.ndarray = field(repr=False)


@dataclass
class Correspondence:
    """Which features of two objects were matched, and each object's lattice warp.

    Attributes
    ----------
    pairs : list of (kind, source items, target items, grid place): matched and placed; the
        place is the grid angle j of an edge, the grid ring r of a rim, (r, j) of a conic point
    unmatched : dict ``{"source": [items], "target": [items]}``: grouped features with no
        partner (left to vanish or appear)
    dropped : list of (kind, source items, target items, why): matched, but the grid has no
        place for both (too coarse, or on a cap in one object and the cylinder in the other)
    warps : dict ``{"source": LatticeWarp or None, "target": LatticeWarp or None}`` (None:
        the grid's own half-lines)
    """

    pairs: list
    unmatched: dict
    dropped: list
    warps: dict


def as_correspond(value):
    """``"auto"``, ``"none"`` or a list of ``(source item, target item)`` pairs of whole numbers;
    raises InputError naming what is wrong otherwise."""
    if isinstance(value, str):
        if value not in MODES:
            raise InputError(f"correspond must be 'auto', 'none' or a list of (source feature, target feature) pairs, "
                             f"got {value!r}")
        return value
    try:
        pairs = [tuple(p) for p in value]
    except TypeError:
        raise InputError(f"correspond must be 'auto', 'none' or a list of (source feature, target feature) pairs, "
                         f"got {type(value).__name__}") from None
    out = []
    for p in pairs:
        if len(p) != 2 or not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in p):
            raise InputError(f"each correspond pair must be two feature numbers (chains first, then conic points), "
                             f"got {p!r}")
        if min(p) < 0:
            raise InputError(f"feature numbers are 0 or more, got the pair {p!r}")
        out.append((int(p[0]), int(p[1])))
    return out


class _Object:
    """One object's axis sections and frames on the unwarped grid, and its features located
    there; ``ends``, the shares of the axis' arc length where its caps' half-lines start (its
    extremities, unless :func:`_moved_ends` moved one inwards)."""

    def __init__(self, mesh, axis, features, grid, device, ends=(0.0, 1.0)):
        self.mesh, self.axis, self.features, self.grid, self.device = mesh, axis, features, grid, device
        # The shares of the axis where the cylinder ends and the caps' half-lines start.
        self.ends = (float(ends[0]), float(ends[1]))
        if self.ends == (0.0, 1.0):
            self.points = axis.resample(grid.sections)
        else:
            self.points = points_at_shares(axis.points, np.linspace(*self.ends, grid.sections))
        self.frames = rotation_minimizing_frames(self.points, axis.up)
        self.length = axis.length
        # A straight axis (the default of most objects, and of CAD parts) is searched by
        # projection on its chord, in numpy: its features are located without a kernel launch.
        self.straight = _evenly_on_chord(self.points)
        self.blocks = None if self.straight else polyline_blocks(self.points, resolve(device))
        lo, hi = mesh.bounds
        self.size = float(np.linalg.norm(hi - lo))
        # The chains once as arrays, and all their vertices end to end (a CAD part has hundreds).
        self.chains = [np.asarray(c, dtype=np.int64) for c in features.chains]
        self.chain_lengths = np.fromiter(map(len, self.chains), np.int64, len(self.chains))
        self.chain_vertices = np.concatenate(self.chains) if self.chains else np.zeros(0, np.int64)

    def locate(self, p):
        """``(rho (K,), theta (K,), off_axis (K,) bool)`` of points ``p (K, 3)`` in the unwarped
        lattice (θ in radians in [0, 2π); ``off_axis`` False where θ means nothing)."""
        g = self.grid
        k, n = g.cap_rings, g.sections
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        foot, coordinate = self._feet(p, coordinate=True)
        frame = self.frames[np.clip(np.rint(coordinate).astype(np.int64), 0, n - 1)]
        w = p - foot
        along = np.einsum("kd,kd->k", w, frame[:, :, 0])
        x, y = np.einsum("kd,kd->k", w, frame[:, :, 1]), np.einsum("kd,kd->k", w, frame[:, :, 2])
        across = np.hypot(x, y)
        rho = k + coordinate
        start = (coordinate <= 0.0) & (along < 0.0)
        end = (coordinate >= n - 1) & (along > 0.0)
        rho = np.where(start, (k + 1) * 2.0 * np.arctan2(across, -along) / np.pi - 1.0, rho)
        rho = np.where(end, (k + n - 1) + (k + 1) * (1.0 - 2.0 * np.arctan2(across, along) / np.pi), rho)
        theta = np.mod(np.arctan2(y, x), 2.0 * np.pi)
        return rho, theta, across > ON_AXIS * self.size

    def _feet(self, p, coordinate=False):
        """The closest points ``(K, 3)`` of the sections' polyline to ``p (K, 3)`` (and, with
        ``coordinate``, their coordinates along it ``(K,)``, in [0, n - 1]): projections on
        the chord of a straight axis, else :func:`morph.parameters.closest_on_polyline`."""
        if not self.straight:
            return closest_on_polyline(p, self.points, self.device, coordinate=coordinate, blocks=self.blocks)
        a, chord = self.points[0], self.points[-1] - self.points[0]
        along = np.clip((p - a) @ chord / (chord @ chord), 0.0, 1.0)
        foot = a + along[:, None] * chord
        return (foot, along * (len(self.points) - 1)) if coordinate else foot

    def _places(self):
        """``(rho, theta, off_axis)`` of every point of the features (each ``(N,)``; located
        where a chain (at its :func:`_spaced_all` points) or a conic point uses it, in one search;
        kept as :attr:`places`, with :attr:`located`, which points these are, and :attr:`spaced`)."""
        f = self.features
        used = np.zeros(len(f.points), dtype=bool)
        if self.chains:
            self.spaced = _spaced_all(self.chain_vertices, self.chain_lengths)
            used[self.spaced[0]] = True
        used[np.asarray(f.conic_points, dtype=np.int64)] = True
        rho, theta, off = np.zeros(len(used)), np.zeros(len(used)), np.zeros(len(used), dtype=bool)
        index = np.flatnonzero(used)
        if len(index):
            rho[index], theta[index], off[index] = self.locate(f.points[index])
        self.located = used
        return rho, theta, off

    def groups(self):
        """The object's rims, edges and conic points, as :class:`Group` s."""
        f = self.features
        chains = self.chains
        out = []
        self.places = self._places()
        if chains:
            edge, rim_candidates, rho_mean, theta_mean = self._kinds(chains)
            rho_mean, theta_mean = rho_mean.tolist(), theta_mean.tolist()
            out += [Group(EDGE, (c,), rho_mean[c], theta_mean[c], "", chains[c])
                    for c in np.flatnonzero(edge).tolist()]
            out.extend(self._rims(chains, np.flatnonzero(rim_candidates).tolist()))
        conic = np.asarray(f.conic_points, dtype=np.int64)
        rho, theta, off = (x[conic] for x in self.places)
        theta = np.where(off, theta, np.nan)
        vertices = conic[:, None]
        out += [Group(CONIC, (len(chains) + p,), r, t, region, vertices[p])
                for p, (r, t, region) in enumerate(zip(rho.tolist(), theta.tolist(), self._regions(rho, rho)))]
        return out

    def _kinds(self, chains):
        """Per chain, from its :func:`_spaced` points, all chains at once: ``(edge (C,) bool,
        rim candidate (C,) bool, mean ρ (C,), mean θ (C,))``. An edge keeps one angle
        (within :data:`EDGE_SPREAD` of a cell) over a stretch of ρ; a rim candidate has every
        point off the axis."""
        count = len(chains)
        index, chain = self.spaced
        rho, theta, off = (x[index] for x in self.places)
        size = np.bincount(chain, minlength=count)
        sin = np.bincount(chain, np.sin(theta) * off, count)
        cos = np.bincount(chain, np.cos(theta) * off, count)
        mean = np.mod(np.arctan2(sin, cos), 2.0 * np.pi)
        spread = np.zeros(count)
        np.maximum.at(spread, chain, np.where(off, np.abs(_wrapped(theta - mean[chain])), 0.0))
        low, high = np.full(count, np.inf), np.full(count, -np.inf)
        np.minimum.at(low, chain, rho)
        np.maximum.at(high, chain, rho)
        off_count = np.bincount(chain, off, count)
        edge = (off_count >= 2) & (spread <= EDGE_SPREAD * 2.0 * np.pi / self.grid.angles) & (high > low)
        return edge, ~edge & (off_count == size), np.bincount(chain, rho, count) / size, mean

    def _rims(self, chains, candidates):
        """Loops of the ``candidates`` chains (joined at shared ends, each vertex in exactly two)
        that turn once around the axis, told from their located points in loop order."""
        start = np.cumsum(self.chain_lengths) - self.chain_lengths  # of each chain in chain_vertices
        head = dict(zip(candidates, self.chain_vertices[start[candidates]].tolist()))
        tail = dict(zip(candidates, self.chain_vertices[start[candidates] + self.chain_lengths[candidates] - 1].tolist()))
        ends = {}
        for index in candidates:
            ends.setdefault(head[index], []).append(index)
            ends.setdefault(tail[index], []).append(index)
        used, out = set(), []
        for first in candidates:
            if first in used:
                continue
            loop, forwards, vertex, index = [], [], head[first], first
            while index is not None:
                used.add(index)
                loop.append(index)
                forward = head[index] == vertex
                forwards.append(forward)
                vertex = tail[index] if forward else head[index]
                meeting = ends[vertex]
                # The loop goes on through a vertex two candidates share, to the one not yet used.
                following = meeting[0] if meeting[1 % len(meeting)] == index else meeting[-1]
                index = following if len(meeting) == 2 and following not in used else None
            # Closed where the walk ends at the vertex it began from (most candidates, a CAD
            # part's open edges among them, are not: they are told apart before joining).
            if vertex != head[first] or int(self.chain_lengths[loop].sum()) - len(loop) + 1 < 4:
                continue
            joined = _joined(self.chain_vertices, start[loop], self.chain_lengths[loop], forwards)
            located = joined[self.located[joined]]
            rho, theta = self.places[0][located], self.places[1][located]
            turn = np.sum(_wrapped(np.diff(theta))) / (2.0 * np.pi)
            if abs(abs(turn) - 1.0) <= RIM_TURN:
                region = self._regions(rho.min(keepdims=True), rho.max(keepdims=True))[0]
                out.append(Group(RIM, tuple(loop), float(rho.mean()), float("nan"), region, joined))
        return out

    def _regions(self, low, high):
        """The region of each feature whose points' ring coordinates span ``[low, high]``
        (each ``(K,)``): a list of K of START_CAP, CYLINDER, END_CAP, or "" (it crosses)."""
        k, n = self.grid.cap_rings, self.grid.sections
        out = np.full(len(low), "", dtype=object)
        out[(low >= k) & (high <= k + n - 1)] = CYLINDER
        out[high < k] = START_CAP
        out[low > k + n - 1] = END_CAP
        return out.tolist()

    def rim_rhos(self, rims, theta, points=False):
        """``[(m,), ...]`` per rim of ``rims``, the ring coordinate where it crosses the
        half-plane of each angle ``theta (m,)`` around the axis (NaN where it does not): on a
        cap, around the extremity (so that the half-line of that angle through the crossing
        is found exactly). The crossings of all rims are located in one search. With
        ``points``, ``[((m,), (m, 3)), ...]``: each with the crossings themselves (NaN rows
        where there are none)."""
        crossings = [self._crossings(group, theta) for group in rims]
        found = [rows for rows, _ in crossings]
        located = self.locate(np.concatenate([p for _, p in crossings]))[0] if any(len(r) for r in found) else []
        out, start = [], 0
        for rows, (_, where) in zip(found, crossings):
            rho = np.full(len(theta), np.nan)
            rho[rows] = located[start:start + len(rows)]
            start += len(rows)
            if points:
                at = np.full((len(theta), 3), np.nan)
                at[rows] = where
                out.append((rho, at))
            else:
                out.append(rho)
        return out

    def distances(self, p):
        """``(K,)`` the distances of points ``p (K, 3)`` from the axis' sections polyline (NaN
        for a point with a NaN coordinate)."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(p), np.nan)
        finite = np.isfinite(p).all(axis=1)
        if finite.any():
            foot = self._feet(p[finite])
            out[finite] = np.linalg.norm(p[finite] - foot, axis=1)
        return out

    def _crossings(self, group, theta):
        """``(rows (K,), points (K, 3))``: the angles of ``theta (m,)`` whose half-plane the rim
        ``group`` crosses, and where (its first crossing in loop order)."""
        g = self.grid
        index = {START_CAP: 0, END_CAP: g.sections - 1}.get(group.region, g.sections // 2)
        centre, frame = self.points[index], self.frames[index]
        points = self.features.points[group.vertices]
        w = points - centre
        x, y = w @ frame[:, 1], w @ frame[:, 2]
        rows = np.arange(len(theta))
        segment = _monotone_segments(x, y, theta)
        if segment is None:
            segment, dense = np.zeros(len(theta), dtype=np.int64), rows
        else:
            dense = rows[~_crossing(x, y, theta[:, None], segment[:, None])[0][:, 0]]
        if len(dense):  # every segment against the angles whose crossing is not where expected
            hit = _crossing(x, y, theta[dense, None], np.arange(len(x) - 1)[None])[0]
            segment[dense] = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
        rows = rows[segment >= 0]
        segment = segment[rows]
        u = _crossing(x, y, theta[rows, None], segment[:, None])[1]
        return rows, points[segment] + u * (points[segment + 1] - points[segment])

    def arc_angles(self, knots_theta, knots_column, m, bvh):
        """``(m,)`` the angle of every grid column: the knots' angles at their columns, and
        between them the angles whose points on the middle cross-section are spread evenly
        in arc length (evenly in angle where that cross-section is not whole)."""
        from .search import ray_plane_distance

        order = np.argsort(knots_column)
        cols, thetas = np.asarray(knots_column)[order], np.unwrap(np.asarray(knots_theta)[order])
        while np.any(np.diff(thetas) <= 0.0):
            bad = np.flatnonzero(np.diff(thetas) <= 0.0)[0] + 1
            thetas[bad:] += 2.0 * np.pi
        cols = np.concatenate([cols, [cols[0] + m]])
        thetas = np.concatenate([thetas, [thetas[0] + 2.0 * np.pi]])
        j = np.arange(cols[0], cols[0] + m)
        linear = np.interp(j, cols, thetas)
        section = self.grid.sections // 2
        centre, frame = self.points[section], self.frames[section]
        dense = np.unique(np.mod(np.concatenate([np.linspace(thetas[0], thetas[0] + 2.0 * np.pi, ARC_SAMPLES * m,
                                                             endpoint=False), thetas[:-1]]) - thetas[0], 2.0 * np.pi))
        dense += thetas[0]
        directions = np.cos(dense)[:, None] * frame[:, 1] + np.sin(dense)[:, None] * frame[:, 2]
        origins = np.broadcast_to(centre, directions.shape)
        face = bvh.cast(origins, directions)
        if np.any(face < 0):
            return np.mod(linear, 2.0 * np.pi)[np.argsort(np.mod(j, m))]
        dist = ray_plane_distance(origins, directions, bvh.vertices[bvh.faces[face]])
        ring = origins + dist[:, None] * directions
        ring = np.concatenate([ring, ring[:1]])
        length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))])
        angle = np.concatenate([dense, [dense[0] + 2.0 * np.pi]])
        at_knots = np.interp(thetas, angle, length)
        wanted = np.interp(j, cols, at_knots)
        # The point of the cross-section's polyline at that arc length, and its angle: exact
        # on a straight side, where the dense points lie on the side itself.
        point = np.stack([np.interp(wanted, length, ring[:, d]) for d in range(3)], axis=1) - centre
        out = np.arctan2(point @ frame[:, 2], point @ frame[:, 1])
        out = thetas[0] + np.mod(out - thetas[0], 2.0 * np.pi)
        out[cols[:-1] - cols[0]] = thetas[:-1]  # the knots' own angles (j runs from cols[0] on)
        if np.any(np.diff(out) <= 0.0):
            out = linear
        return np.mod(out, 2.0 * np.pi)[np.argsort(np.mod(j, m))]


def _evenly_on_chord(points):
    """Whether ``points (n, 3)`` lie on the segment from the first to the last, evenly spaced
    along it, within 1e-12 of its length: a polyline whose closest points are projections on
    that segment, at coordinates its share of the way times n - 1."""
    a, chord = points[0], points[-1] - points[0]
    length2 = float(chord @ chord)
    if not length2 > 0.0:
        return False
    along = (points - a) @ chord / length2
    off = points - a - along[:, None] * chord
    return bool(np.abs(along - np.linspace(0.0, 1.0, len(points))).max() <= 1e-12
                and np.sqrt(np.einsum("nd,nd->n", off, off).max() / length2) <= 1e-12)


#: Points of a chain located to tell what it is, at most: evenly spaced along it, its ends
#: included (a straight edge keeps one angle at any of its points).
CHAIN_SAMPLES = 17


def _spaced_all(joined, lengths):
    """``(vertices (K,), chain (K,))``: of each chain at most :data:`CHAIN_SAMPLES` vertices,
    evenly spaced in index, both ends kept, in order; with the chain each is of. The chains
    are given end to end, ``joined``, with their ``lengths (C,)``."""
    samples = np.minimum(lengths, CHAIN_SAMPLES)
    chain = np.repeat(np.arange(len(lengths)), samples)
    k = np.arange(len(chain)) - np.repeat(np.cumsum(samples) - samples, samples)
    step = (lengths - 1) / np.maximum(samples - 1, 1)
    offset = np.rint(k * step[chain]).astype(np.int64)
    return joined[np.repeat(np.cumsum(lengths) - lengths, samples) + offset], chain


def _joined(joined, first, lengths, forwards):
    """The vertices of chains walked in turn, each forwards or backwards as ``forwards (P,)``
    says and, after the first, without the vertex it shares with the one before: the chains
    are ``joined[first[i]:first[i] + lengths[i]]`` (each ``(P,)``) of all chains end to end."""
    keep = lengths - 1
    keep[0] += 1
    piece = np.repeat(np.arange(len(lengths)), keep)
    k = np.arange(len(piece)) - np.repeat(np.cumsum(keep) - keep, keep) + (piece > 0)  # place in its chain
    forward = np.asarray(forwards)[piece]
    return joined[first[piece] + np.where(forward, k, lengths[piece] - 1 - k)]


def _wrapped(angle):
    return np.mod(np.asarray(angle) + np.pi, 2.0 * np.pi) - np.pi


def _crossing(x, y, theta, segment):
    """Whether segment ``segment`` of the loop of points ``(x, y)`` (each ``(L,)``, in the plane
    across the axis) crosses the half-plane of angle ``theta``, and at which share ``u`` of it:
    ``(hit, u)``, both of the broadcast shape of ``theta`` and ``segment``."""
    cos, sin = np.cos(theta), np.sin(theta)
    xa, ya, xb, yb = x[segment], y[segment], x[segment + 1], y[segment + 1]
    a, b = -xa * sin + ya * cos, -xb * sin + yb * cos  # signed distances to the angle's plane
    same = a == b
    u = np.where(same, 0.0, a / np.where(same, 1.0, a - b))
    radial_a = xa * cos + ya * sin
    r = radial_a + u * (xb * cos + yb * sin - radial_a)
    hit = (((a <= 0.0) & (b > 0.0)) | ((a >= 0.0) & (b < 0.0))) & (r > 0.0)  # the half-plane only
    return hit, u


def _monotone_segments(x, y, theta):
    """For a loop of points ``(x, y)`` whose angle around the origin turns one way only, the
    segment ``(m,)`` holding each angle of ``theta (m,)``; None for any other loop."""
    angle = np.arctan2(y, x)
    step = _wrapped(np.diff(angle))
    if np.all(step > 0.0):
        increasing = True
    elif np.all(step < 0.0):
        increasing = False
    else:
        return None
    unwrapped = angle[0] + np.concatenate([[0.0], np.cumsum(step if increasing else -step)])
    sign = 1.0 if increasing else -1.0
    wanted = angle[0] + np.mod(sign * (np.asarray(theta) - angle[0]), 2.0 * np.pi)
    return np.clip(np.searchsorted(unwrapped, wanted, side="right") - 1, 0, len(x) - 2)


def _circular_mean(theta):
    return float(np.mod(np.arctan2(np.sin(theta).mean(), np.cos(theta).mean()), 2.0 * np.pi))


def _align_table(costs, skip):
    """The table of least costs of :func:`_align`, ``(p + 1, q + 1)`` (or ``(S, p + 1, q + 1)``
    for a stack of S cost tables ``(S, p, q)``, all at once), a row at a time: in a row,
    reaching column j from column k < j by skipping costs ``skip (j - k)``, so the row is a
    running minimum of ``cand[k] - skip k``, plus ``skip j``."""
    costs = np.asarray(costs, dtype=np.float64)
    p, q = costs.shape[-2:]
    best = np.empty(costs.shape[:-2] + (p + 1, q + 1))
    steps = skip * np.arange(q + 1)
    best[..., 0, :] = steps
    for i in range(1, p + 1):
        cand = best[..., i - 1, :] + skip
        cand[..., 1:] = np.minimum(cand[..., 1:], best[..., i - 1, :-1] + costs[..., i - 1, :])
        best[..., i, :] = np.minimum.accumulate(cand - steps, axis=-1) + steps
    return best


def _align(costs, skip, table=None):
    """Order-keeping alignment of least cost: pairs ``(i, j)`` of rows and columns of
    ``costs (p, q)`` (inf: may not pair), each row and column at most once, increasing in
    both, every unpaired row or column costing ``skip``. Returns ``(cost, pairs)``.
    ``table``: its :func:`_align_table`, where already made."""
    p, q = costs.shape
    best = (_align_table(costs, skip) if table is None else table).tolist()
    cost = costs.tolist()
    pairs, i, j = [], p, q
    while i > 0 and j > 0:
        here = best[i][j]
        if abs(here - (best[i - 1][j - 1] + cost[i - 1][j - 1])) <= 1e-12:
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif abs(here - (best[i - 1][j] + skip)) <= 1e-12:
            i -= 1
        else:
            j -= 1
    return best[p][q], pairs[::-1]


def _every_edge_paired(distance, skip):
    """The turn of the target's order that pairs edge i with edge i + turn, when that is an
    alignment of least cost (:func:`_align`) for the ``(p, p)`` angle ``distance`` table: where
    every edge's nearest partner is closer than ``skip`` and some turn pairs each edge with
    its nearest, no alignment that leaves one unpaired costs as little. The first such turn
    (as the alignment's search takes the first of equal ones); None where there is none."""
    p, q = distance.shape
    if p != q:
        return None
    nearest = distance.min(axis=1)
    if not np.all(nearest < skip):
        return None
    rows = np.arange(p)
    totals = distance[rows[:, None], (rows[:, None] + rows[None, :]) % q].sum(axis=0)  # per turn
    if totals.min() > nearest.sum() + 1e-12:
        return None
    return int(np.argmin(np.round(totals, 12)))


def match_rims(source, target):
    """Pairs ``(i, j)`` of the rims ``source`` and ``target`` (lists of :class:`Group`), by
    their order along the axis."""
    a = sorted(range(len(source)), key=lambda i: source[i].rho)
    b = sorted(range(len(target)), key=lambda j: target[j].rho)
    if not a or not b:
        return []
    costs = np.array([[abs(source[i].rho - target[j].rho) for j in b] for i in a])
    _, pairs = _align(costs, RIM_SKIP / 2)
    return [(a[i], b[j]) for i, j in pairs]


def match_edges(source, target):
    """Pairs ``(i, j)`` of the edges ``source`` and ``target`` (lists of :class:`Group`), by
    their order around the axis (cyclic: every turn of the target's order is tried)."""
    a = sorted(range(len(source)), key=lambda i: source[i].theta)
    b = sorted(range(len(target)), key=lambda j: target[j].theta)
    if not a or not b:
        return []
    ta, tb = np.array([source[i].theta for i in a]), np.array([target[j].theta for j in b])
    distance = np.abs(_wrapped(ta[:, None] - tb[None, :]))
    shift = _every_edge_paired(distance, EDGE_SKIP / 2)
    if shift is not None:
        return [(a[i], b[(i + shift) % len(b)]) for i in range(len(a))]
    shifts = np.arange(len(b))
    if len(a) * len(b) ** 2 > SHIFTS_ALIGNED * len(b):
        # Many edges: align only the turns whose pairs (i, i + shift), each costing at most
        # its two skips, add up least; the others are far from the best.
        rows = np.arange(len(a))
        proxy = np.minimum(distance[rows[:, None], (rows[:, None] + shifts[None]) % len(b)], EDGE_SKIP).sum(axis=0)
        shifts = np.sort(np.argsort(np.round(proxy, 12), kind="stable")[:SHIFTS_ALIGNED])
    columns = (np.arange(len(b))[None, :] + shifts[:, None]) % len(b)  # each turn of the target's order
    tables = _align_table(distance[:, columns].transpose(1, 0, 2), EDGE_SKIP / 2)
    best = int(np.argmin(np.round(tables[:, -1, -1], 12)))  # the first of equal ones, whatever the rounding
    shift = int(shifts[best])
    _, pairs = _align(np.roll(distance, -shift, axis=1), EDGE_SKIP / 2, tables[best])
    return [(a[i], b[(j + shift) % len(b)]) for i, j in pairs]


def _tips(obj, groups):
    """The conic points of ``groups`` that auto matching pairs: tips, off the axis and on no
    sharp edge (a cone's apex). Corners, where chains meet, are placed by the rims and edges
    matched there, or left to adjustment: a corner's angle put on one grid angle for every
    ring and its ring on its own angle kinks the lattice around it, and a CAD part's many
    corners would fold its in-betweens."""
    on_chain = np.zeros(len(obj.features.points), dtype=bool)
    on_chain[obj.chain_vertices] = True
    conics = [g for g in groups if g.kind == CONIC]
    if not conics:
        return []
    theta = np.array([g.theta for g in conics])
    vertex = np.array([g.vertices[0] for g in conics], dtype=np.int64)
    keep = np.isfinite(theta) & ~on_chain[vertex]
    return [g for g, k in zip(conics, keep.tolist()) if k and g.region]


def match_conics(source, target):
    """Pairs ``(i, j)`` of the conic points ``source`` and ``target`` (lists of :class:`Group`
    off the axis, :func:`_tips`), each the other's nearest in the same region, fewer than
    :data:`RIM_SKIP` rings along and :data:`EDGE_SKIP` radians around the axis apart (a
    cone's apex that moves a little); the others are left to vanish or appear."""
    if not source or not target:
        return []
    rho_a, rho_b = np.array([g.rho for g in source]), np.array([g.rho for g in target])
    turn = np.abs(_wrapped(np.array([g.theta for g in source])[:, None] - np.array([g.theta for g in target])[None]))
    along = np.abs(rho_a[:, None] - rho_b[None])
    cost = np.hypot(along / RIM_SKIP, turn / EDGE_SKIP)
    apart = ((along >= RIM_SKIP) | (turn >= EDGE_SKIP)
             | (np.array([g.region for g in source])[:, None] != np.array([g.region for g in target])[None]))
    cost[apart] = np.inf
    nearest_b, nearest_a = np.argmin(cost, axis=1), np.argmin(cost, axis=0)
    return [(i, int(j)) for i, j in enumerate(nearest_b) if np.isfinite(cost[i, j]) and nearest_a[j] == i]


def _by_items(groups, items, role, total):
    """The group holding each of ``items``: rims and edges by any chain of theirs."""
    out = []
    for item in items:
        if item >= total:
            raise InputError(f"correspond: the {role} has {total} features (chains, then conic points), "
                             f"there is no feature {item}")
        found = [g for g in groups if item in g.items]
        if not found:
            raise InputError(f"correspond: {role} feature {item} is a chain neither around the axis (a rim) nor "
                             "along it at one angle (an edge): it cannot be matched; leave it out of the pairs")
        out.append(found[0])
    return out


def _columns(wanted, m):
    """Grid angles (whole, strictly increasing around the circle, fewer than m apart in all)
    for the wanted angle cells ``wanted`` (in cyclic order); None where no place is left."""
    if not len(wanted):
        return []
    unwrapped = np.asarray(wanted, dtype=np.float64).copy()
    for i in range(1, len(unwrapped)):
        while unwrapped[i] < unwrapped[i - 1]:
            unwrapped[i] += m
    out, last = [], None
    first = int(np.rint(unwrapped[0]))
    for u in unwrapped:
        column = int(np.rint(u)) if last is None else max(int(np.rint(u)), last + 1)
        if column > first + m - 1:
            out.append(None)
            continue
        out.append(column)
        last = column
    return [None if c is None else c % m for c in out]


def _rings(grid, region, wanted):
    """The grid rings a rim of ``region`` may take, and the one nearest ``wanted``."""
    k, n, rings = grid.cap_rings, grid.sections, grid.rings
    low, high = {START_CAP: (0, k - 1), CYLINDER: (k + 1, k + n - 2), END_CAP: (k + n, rings - 1)}[region]
    if low > high:
        return None
    return int(np.clip(np.rint(wanted), low, high))


def correspond(source_mesh, source_axis, source_features, target_mesh, target_axis, target_features, grid,
               pairs="auto", device=None, bvhs=(None, None)):
    """Match two objects' features and build each one's :class:`LatticeWarp`.

    Parameters
    ----------
    source_mesh, target_mesh : trimesh.Trimesh
    source_axis, target_axis : morph.Axis
    source_features, target_features : morph.Features or None (no feature: nothing to match)
    grid : morph.Grid
    pairs : "auto" (match by place around and along the axes) or a list of
        ``(source item, target item)`` (chains 0..C-1, then conic points C..C+P-1); "none"
        matches nothing
    bvhs : the two meshes' :class:`morph.search.SurfaceBVH` where already built

    Returns
    -------
    Correspondence; a warp is None where its object has nothing matched.

    Raises InputError for pairs naming features that do not exist, chains that are neither
    rims nor edges, or a pair of two kinds (a rim with an edge).
    """
    pairs = as_correspond(pairs)
    empty = _empty(ROLES)
    if pairs == "none" or source_features is None or target_features is None:
        if isinstance(pairs, list) and pairs:
            raise InputError("correspond pairs need features in both objects (features='auto' or True)")
        return empty
    objects = [_Object(source_mesh, source_axis, source_features, grid, device),
               _Object(target_mesh, target_axis, target_features, grid, device)]
    groups = _grouped(objects)
    tracks = [list(p) for p in _matched(groups, objects, pairs)]
    return _corresponded(objects, groups, tracks, bvhs, ROLES)


def correspond_all(meshes, axes, features, grid, device=None):
    """Match the features of two or more objects, each with the next (as :func:`correspond`
    with ``"auto"``), and build each one's :class:`LatticeWarp`: a feature matched through a
    run of consecutive objects lies on one grid place in all of them (a **track**), and
    vanishes or appears where the run ends.

    Parameters
    ----------
    meshes : list of K trimesh.Trimesh; axes : list of K morph.Axis
    features : list of K morph.Features or None (an object without features ends every track)
    grid : morph.Grid

    Returns
    -------
    Correspondence with roles ``"shape_0" .. "shape_{K-1}"``; each entry of ``pairs`` is
    ``(kind, items of shape 0, ..., items of shape K-1, place)``, None for the objects a
    track does not reach.
    """
    roles = tuple(f"shape_{i}" for i in range(len(meshes)))
    objects = [None if f is None else _Object(mesh, axis, f, grid, device)
               for mesh, axis, f in zip(meshes, axes, features)]
    groups = _grouped(objects)
    tracks, where = [], {}  # where: (object, id of its group) -> the track holding it
    for i in range(len(objects) - 1):
        if objects[i] is None or objects[i + 1] is None:
            continue
        for x, y in _matched(groups[i:i + 2], objects[i:i + 2], "auto"):
            t = where.get((i, id(x)))
            if t is None:
                t = len(tracks)
                tracks.append([None] * len(objects))
                tracks[t][i] = x
                where[(i, id(x))] = t
            tracks[t][i + 1] = y
            where[(i + 1, id(y))] = t
    return _corresponded(objects, groups, tracks, [None] * len(objects), roles)


def _grouped(objects):
    """Each object's groups (``[]`` for None); an object one of whose rims crosses from the
    cylinder onto a cap is made again with that cap's start moved inwards
    (:func:`_moved_ends`), in ``objects``, and grouped again."""
    groups = []
    for side, obj in enumerate(objects):
        if obj is None:
            groups.append([])
            continue
        found = obj.groups()
        ends = _moved_ends(obj, found)
        if ends is not None:
            obj = objects[side] = _Object(obj.mesh, obj.axis, obj.features, obj.grid, obj.device, ends)
            found = obj.groups()
        groups.append(found)
    return groups


def _moved_ends(obj, groups):
    """``(start, end)``, the shares of the axis where ``obj``'s caps would start for its rims
    that cross from the cylinder onto one cap (region "") to lie wholly on that cap:
    :data:`END_CLEARANCE` section spacings short of the rim's point nearest the middle, moved
    by at most :data:`END_MOVE` of the axis; None where no rim crosses (or one would need more)."""
    k, n = obj.grid.cap_rings, obj.grid.sections
    low_end, high_end = obj.ends
    spacing = (high_end - low_end) / (n - 1)
    start, end = low_end, high_end
    for g in groups:
        if g.kind != RIM or g.region:
            continue
        located = g.vertices[obj.located[g.vertices]]
        rho = obj.places[0][located]
        low, high = float(rho.min()), float(rho.max())
        if k <= low <= k + n - 1 < high:  # from the cylinder onto the end cap
            end = min(end, low_end + spacing * (low - k - END_CLEARANCE))
        elif low < k <= high <= k + n - 1:  # from the start cap onto the cylinder
            start = max(start, low_end + spacing * (high - k + END_CLEARANCE))
    reach = END_MOVE * (high_end - low_end)
    if (start, end) == (low_end, high_end) or start - low_end > reach or high_end - end > reach:
        return None
    return start, end


#: The roles of the two objects of :func:`correspond`.
ROLES = ("source", "target")


def _empty(roles):
    return Correspondence([], {role: [] for role in roles}, [], {role: None for role in roles})


def _corresponded(objects, groups, tracks, bvhs, roles):
    """The Correspondence of ``tracks`` (lists of one group or None per object) of ``objects``."""
    from .search import SurfaceBVH

    if not tracks:
        out = _empty(roles)
        out.unmatched = _unmatched(groups, [], roles)
        return out
    bvhs = [None if o is None else b if b is not None else SurfaceBVH.of(o.mesh, o.device)
            for o, b in zip(objects, bvhs)]
    return _placed(objects, groups, tracks, bvhs, roles)


def _matched(groups, objects, pairs):
    """Matched pairs of groups ``[(source group, target group), ...]``."""
    if pairs == "auto":
        out = []
        for kind, match in ((RIM, match_rims), (EDGE, match_edges)):
            a, b = ([x for x in gs if x.kind == kind] for gs in groups)
            out += [(a[i], b[j]) for i, j in match(a, b)]
        a, b = (_tips(o, gs) for o, gs in zip(objects, groups))
        out += [(a[i], b[j]) for i, j in match_conics(a, b)]
        return out
    totals = [len(o.features.chains) + len(o.features.conic_points) for o in objects]
    a = _by_items(groups[0], [p[0] for p in pairs], "source", totals[0])
    b = _by_items(groups[1], [p[1] for p in pairs], "target", totals[1])
    out = []
    for x, y, pair in zip(a, b, pairs):
        if x.kind != y.kind:
            raise InputError(f"correspond pair {pair}: a {x.kind} cannot be matched with a {y.kind}")
        if (x, y) not in out:
            out.append((x, y))
    return out


def _present(track):
    return [g for g in track if g is not None]


def _items(track):
    """The feature items of each object's group of ``track`` (None where it has none)."""
    return tuple(None if g is None else g.items for g in track)


def _key(track):
    return tuple(None if g is None else id(g) for g in track)


def _unmatched(groups, tracks, roles):
    used = [{id(t[side]) for t in tracks if t[side] is not None} for side in range(len(roles))]
    return {role: [g.items for g in gs if g.kind != CONIC and id(g) not in u]
            for role, gs, u in zip(roles, groups, used)}


def _placed(objects, groups, tracks, bvhs, roles):
    """The grid places of the matched tracks and every object's warp.

    Features with no partner are placed too, in their own object only (the other's lattice
    is interpolated across the place): a cube's edges that vanish into a cone's smooth side
    then lie on one grid angle in the cube, and its rim on one ring, so that they fade
    straight and whole rather than notched."""
    grid = next(o for o in objects if o is not None).grid
    m, count = grid.angles, len(objects)
    cell = m / (2.0 * np.pi)
    pairs, dropped = [], []
    used = [{id(t[side]) for t in tracks if t[side] is not None} for side in range(count)]
    solos = [[g for g in gs if g.kind != CONIC and id(g) not in u] for gs, u in zip(groups, used)]
    # Angles: matched edges and conic points first, in the first object's order around the axis.
    angular, on_axis = [], []
    for t in tracks:
        if _present(t)[0].kind in (EDGE, CONIC):
            (angular if all(np.isfinite(g.theta) for g in _present(t)) else on_axis).append(t)
    dropped += [(CONIC, *_items(t), ("it lies on the axis in one object: no angle to place it at (a pole holds what "
                                     "lies beyond an extremity)")) for t in on_axis if _present(t)[0].kind == CONIC]
    angular.sort(key=lambda t: _present(t)[0].theta)
    # Each track's mean angle: its groups' unit vectors summed (0 for the objects it misses).
    theta = np.array([[np.nan if g is None else g.theta for g in t] for t in angular]).reshape(len(angular), count)
    present = ~np.isnan(theta)
    mean = np.arctan2(np.where(present, np.sin(theta), 0.0).sum(axis=1),
                      np.where(present, np.cos(theta), 0.0).sum(axis=1))
    columns = _columns(np.mod(np.mod(mean, 2.0 * np.pi) * cell, m).tolist(), m)
    knots = {}  # the ids of a track's groups -> grid angle
    taken = set()  # the grid angles of knots
    angles = [[] for _ in range(count)]  # per object: (grid angle, angle)
    for t, column in zip(angular, columns):
        kind = _present(t)[0].kind
        if column is None or column in taken:
            dropped.append((kind, *_items(t), "no grid angle left between its neighbours"))
            continue
        if not all(_keeps_order(angles[side], column, g.theta) for side, g in enumerate(t) if g is not None):
            dropped.append((kind, *_items(t), "its grid angle would cross another matched feature's"))
            continue
        knots[_key(t)] = column
        taken.add(column)
        for side, g in enumerate(t):
            if g is not None:
                bisect.insort(angles[side], (column, g.theta))
        if kind == EDGE:
            pairs.append((EDGE, *_items(t), column))
    for side in range(count):
        for g in sorted((g for g in solos[side] if g.kind == EDGE), key=lambda g: g.theta):
            column = int(np.rint(g.theta * cell)) % m
            if column not in taken and _keeps_order(angles[side], column, g.theta):
                knots[_key([g if s == side else None for s in range(count)])] = column
                taken.add(column)
                bisect.insort(angles[side], (column, g.theta))
    theta_columns = []
    for side, obj in enumerate(objects):
        if angles[side]:
            theta_columns.append(obj.arc_angles([a for _, a in angles[side]], [c for c, _ in angles[side]], m,
                                                bvhs[side]))
        else:
            theta_columns.append(2.0 * np.pi * np.arange(m) / m)
    ring_knots = _ring_knots(objects, tracks, solos, knots, theta_columns, pairs, dropped)
    warps = {}
    for side, role in enumerate(roles):
        obj = objects[side]
        warps[role] = None if obj is None else _warp(
            grid, theta_columns[side], [(r, v[side], mask) for r, v, mask, _ in ring_knots if v[side] is not None],
            obj.ends, obj.length, [(r, radii[side]) for r, _, _, radii in ring_knots if radii[side] is not None])
    return Correspondence(pairs, _unmatched(groups, tracks, roles), dropped, warps)


def _keeps_order(knots, column, theta):
    """Whether a knot at grid angle ``column`` and angle ``theta`` keeps ``knots`` (``[(grid
    angle, angle), ...]``, sorted, whose angles increase with the grid angles once around the
    circle) in order: its angle lies strictly between those of its neighbours by grid angle,
    around the circle."""
    if not knots:
        return True
    at = bisect.bisect_left(knots, (column, -np.inf))
    before, after = knots[at - 1][1], knots[at % len(knots)][1]
    turn = 2.0 * np.pi
    # Python's float modulo takes the divisor's sign, as np.mod does, at a scalar's cost.
    a, b = (theta - before) % turn, (after - theta) % turn
    span = turn if len(knots) == 1 else (after - before) % turn
    return a > 0.0 and b > 0.0 and abs(a + b - span) < 1e-9


def _ring_knots(objects, tracks, solos, knots, theta_columns, pairs, dropped):
    """``[(ring, (ρ (m,) or None per object), mask (m,) bool, (radius (m,) or None per
    object)), ...]``: the rings of the matched rims and conic points, then of the rims with
    no partner (in their own object only), their ring coordinates per grid angle in each
    object and, for a rim on the cylinder that is not square to the axis, its distances from
    the axis per grid angle."""
    grid = next(o for o in objects if o is not None).grid
    m, count = grid.angles, len(objects)
    out = []
    candidates = [t for t in tracks if _present(t)[0].kind == RIM or (_present(t)[0].kind == CONIC and _key(t) in knots)]
    candidates.sort(key=lambda t: sum(g.rho for g in _present(t)) / len(_present(t)))
    for side in range(count):
        candidates += [[g if s == side else None for s in range(count)] for g in solos[side] if g.kind == RIM]
    rims = [list({id(t[side]): t[side] for t in candidates if t[side] is not None and t[side].kind == RIM}.values())
            for side in range(count)]
    crossing = {id(g): found for side in range(count) if rims[side]
                for g, found in zip(rims[side], objects[side].rim_rhos(rims[side], theta_columns[side], points=True))}
    for track in candidates:
        present = _present(track)
        kind, matched = present[0].kind, len(present) >= 2
        if any(not g.region for g in present) or len({g.region for g in present}) > 1:
            if matched:
                dropped.append((kind, *_items(track), ("not in the same part of the grid (a cap, or the cylinder) "
                                                       "in every object")))
            continue
        region = present[0].region
        ring = _rings(grid, region, np.mean([g.rho for g in present]))
        if ring is None:
            if matched:
                dropped.append((kind, *_items(track), "the grid has no free ring there"))
            continue
        mask = np.ones(m, dtype=bool)
        radii = [None] * count
        if kind == RIM:
            values = [None if g is None else crossing[id(g)][0] for g in track]
            if region == CYLINDER:
                # A rim square to the axis moves its ring's section; one that is not also tilts
                # the ring's half-lines, angle by angle, through its points (at their distances).
                square = [v is None or not np.nanmax(v) - np.nanmin(v) > TILT_RINGS for v in values]
                radii = [None if ok else objects[side].distances(crossing[id(g)][1])
                         for side, (ok, g) in enumerate(zip(square, track))]
                values = [v if v is None or not ok else np.full(m, np.nanmean(v)) for v, ok in zip(values, square)]
        else:  # a conic point: its own angle only, except on the cylinder, whose rings share a section
            mask[:] = region == CYLINDER
            mask[knots[_key(track)]] = True
            values = [None if g is None else np.full(m, g.rho) for g in track]
        if any(v is not None and np.any(~np.isfinite(v[mask])) for v in values):
            if matched:
                dropped.append((kind, *_items(track), "it does not go once around the axis"))
            continue
        if not _fits(out, ring, values, mask, grid):
            if matched:
                dropped.append((kind, *_items(track), "its ring would cross another matched feature's"))
            continue
        out.append((ring, values, mask, radii))
        if matched:
            pairs.append((kind, *_items(track), ring if kind == RIM else (ring, int(np.flatnonzero(mask)[0]))))
    return out


def _fits(knots, ring, values, mask, grid):
    """Whether a ring knot keeps every angle's knots (and the fixed ones) in order in every
    object, on a ring no other knot of that angle takes."""
    k, n, m = grid.cap_rings, grid.sections, grid.angles
    fixed = [-1, k, k + n - 1, grid.rings]
    if ring in fixed or any(r == ring and np.any(mk & mask) for r, _, mk, _ in knots):
        return False
    for side in range(len(values)):
        if values[side] is None:
            continue
        # Per angle, the knots' values in ring order (NaN where a knot does not hold).
        rows = [(r, np.full(m, float(r))) for r in fixed]
        rows += [(r, np.where(mk, v[side], np.nan)) for r, v, mk, _ in knots if v[side] is not None]
        rows.append((ring, np.where(mask, values[side], np.nan)))
        rows.sort(key=lambda row: row[0])
        table = np.array([v for _, v in rows])
        below = np.fmax.accumulate(np.vstack([np.full(m, -np.inf), table[:-1]]), axis=0)
        if np.any(table <= below):  # NaN compares False: only the knots that hold
            return False
    return True


def _warp(grid, theta_columns, knots, ends=(0.0, 1.0), length=1.0, tilted=()):
    """One object's :class:`LatticeWarp` from its column angles ``(m,)`` and ring knots
    ``[(ring, ρ (m,), mask (m,)), ...]``, its cylinder spanning the ``ends`` shares of the
    axis (of arc ``length``). Where a cylinder ring's knots put it at other places along the
    axis at other angles (``tilted``, ``[(ring, radius (m,)), ...]``: its rims not square to
    the axis, with their distances from it), its section is their mean, and each of its
    half-lines is tilted through its place at the distance of those rims (:func:`_tilt_radii`)."""
    k, n, m, rings = grid.cap_rings, grid.sections, grid.angles, grid.rings
    fixed = [(-1, np.full(m, -1.0)), (k, np.full(m, float(k))), (k + n - 1, np.full(m, float(k + n - 1))),
             (rings, np.full(m, float(rings)))]
    rho, polar = np.zeros((rings, m)), np.full((rings, m), 0.5 * np.pi)
    masks = np.array([mask for _, _, mask in knots], dtype=bool).reshape(len(knots), m)
    # Angles whose knots are the same (most are: a conic point holds at its angle only) at once.
    if masks.all():
        patterns, column_pattern = np.ones((1, len(knots)), dtype=bool), np.zeros(m, dtype=np.int64)
    else:
        patterns, column_pattern = np.unique(masks.T, axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        columns = np.flatnonzero(column_pattern.ravel() == p)
        first = columns[0]
        if len(columns) == m:
            columns = slice(None)  # every angle: a view, not a gathered copy
        rows = sorted(fixed + [(ring, v) for (ring, v, _), on in zip(knots, pattern) if on], key=lambda row: row[0])
        at = np.array([r for r, _ in rows], dtype=np.float64)
        values = np.array([v[columns] for _, v in rows])  # (knots, columns)
        for low, high, cap in ((0, k, True), (k, k + n, False), (k + n, rings, True)):
            if low == high or (not cap and first != 0 and not tilted):
                continue  # the cylinder's rings share their section: it is read at angle 0 only
            part = np.arange(low, high)
            segment = np.clip(np.searchsorted(at, part, side="right") - 1, 0, len(at) - 2)
            w = ((part - at[segment]) / (at[segment + 1] - at[segment]))[:, None]
            rho[low:high, columns] = (1.0 - w) * values[segment] + w * values[segment + 1]
            if cap:
                polar[low:high, columns] = rho_to_alpha(rho[low:high, columns], grid)
        for cap in (0, 1):
            placed = [r for r, _ in rows if (r < k if cap == 0 else k + n <= r < rings) and r >= 0]
            if len(placed) == 1:
                polar[:, columns] = _spread_cap(polar[:, columns], placed[0], grid, cap == 1)
    # The cylinder's rings share their section: its knots hold for every angle.
    cylinder = rho[k:k + n, 0].copy()
    slanted = np.zeros(n, dtype=bool)
    if tilted:
        slanted = np.ptp(rho[k:k + n], axis=1) > 0.0
        cylinder[slanted] = rho[k:k + n][slanted].mean(axis=1)
    sections = ends[0] + (ends[1] - ends[0]) * ((cylinder - k) / (n - 1))
    sections[0], sections[-1] = ends
    # Vertices are the start pole, the rings in order, each angle by angle, then the end pole.
    theta, alpha = np.zeros(grid.vertex_count), np.zeros(grid.vertex_count)
    theta[1:-1] = np.tile(theta_columns, rings)
    alpha[1:-1] = np.clip(polar, 0.0, 0.5 * np.pi).ravel()
    if slanted.any():
        # Each tilted half-line from its ring's section through its place along the axis, at
        # the tilted rims' distance from it there.
        ahead = (rho[k:k + n][slanted] - cylinder[slanted, None]) * ((ends[1] - ends[0]) / (n - 1) * length)
        cylinder_alpha = np.full((n, m), 0.5 * np.pi)
        cylinder_alpha[slanted] = np.arctan2(_tilt_radii(tilted, np.flatnonzero(slanted) + k, m), ahead)
        alpha[1 + k * m:1 + (k + n) * m] = cylinder_alpha.ravel()
    return LatticeWarp(grid, sections, theta, alpha)


def _tilt_radii(tilted, rings, m):
    """``(R, m)`` the distances from the axis at which rings ``rings (R,)`` aim their tilted
    half-lines: per angle, those of the tilted rims ``[(ring, radius (m,)), ...]``,
    interpolated between them in ring order (the nearest one's beyond)."""
    at = np.array([r for r, _ in tilted], dtype=np.float64)
    order = np.argsort(at)
    at, radius = at[order], np.array([v for _, v in tilted])[order]
    if len(at) == 1:
        return np.broadcast_to(radius[0], (len(rings), m))
    segment = np.clip(np.searchsorted(at, rings, side="right") - 1, 0, len(at) - 2)
    w = np.clip((rings - at[segment]) / (at[segment + 1] - at[segment]), 0.0, 1.0)[:, None]
    return (1.0 - w) * radius[segment] + w * radius[segment + 1]


def _spread_cap(polar, knot, grid, end):
    """``polar (rings, K)``, the polar angles of K angles' rings, with the cap rings around the
    one rim ``knot`` (a ring) on that cap respread evenly in length on the faces a CAD part
    has there: between the pole and the rim a face across the axis (the hit's distance from
    the axis grows as ``tan α``), between the rim and the cylinder a face along it (the hit's
    height above the extremity shrinks as ``cot α``). On such faces (a box's, a prism's, a
    cone's base) the points then lie evenly along them; elsewhere the rings keep their order."""
    k, n = grid.cap_rings, grid.sections
    polar = polar.copy()
    # Rings from the pole outwards: the start cap's are 0..k-1, the end cap's rings-1 .. k+n.
    order = np.arange(k) if not end else np.arange(grid.rings - 1, k + n - 1, -1)
    place = int(np.flatnonzero(order == knot)[0])
    rim = np.tan(polar[knot])[None, :]
    inner = ((np.arange(place) + 1.0) / (place + 1.0))[:, None]  # from the pole (0) to the rim (1)
    polar[order[:place]] = np.arctan(inner * rim)
    outer = ((np.arange(place + 1, len(order)) - place) / (len(order) - place))[:, None]  # rim (0) to cylinder (1)
    polar[order[place + 1:]] = np.arctan2(np.broadcast_to(rim, outer.shape[:1] + rim.shape[1:]), 1.0 - outer)
    return polar


def features_of(mesh, features):
    """The :class:`morph.Features` a sampling of ``mesh`` adjusts to, as :func:`morph.sample`
    reads its ``features``: None or False none, True every one detected, "auto" those of a
    CAD-like object, or the Features given."""
    from .features import Features, detect_features

    if features is None or features is False:
        return None
    if features is True:
        return detect_features(mesh)
    if isinstance(features, str) and features == "auto":
        return detect_features(mesh, mode="auto")
    if isinstance(features, Features):
        return features
    raise InputError(f"features must be None, True, 'auto' or a morph.Features, got {type(features).__name__}")
