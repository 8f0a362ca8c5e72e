"""Registration: two or more objects sampled through the flow, their tips put on the same grid vertices.

Through the flow (:mod:`morph.flow`) each object's grid is spread to equal area over its own
flowed surface, so where a leg falls in the grid depends on how much of the object lies on
either side of it along the axis: spot's fore feet land some ten rings from the cow's at
32 x 64, and in the in-betweens the legs of one object shrink into the other's belly while
its own grow out of the flank. Legs, ears, horns and tails are the **tips** of an object:
points of its sampled surface farther from its centre than everything around them. So,
before the common topology, :func:`register_all`

1. finds each object's tips on its sampling (:func:`tips`): grid vertices farthest from the
   sampled surface's centre within :data:`TIP_REACH` of the rings around them, standing out
   from that neighbourhood by at least :data:`TIP_PROMINENCE` of the object's diagonal;
2. matches each object's tips with the next object's (:func:`match_tips`): an assignment of
   least total cost (:func:`scipy.optimize.linear_sum_assignment`), where a pair's cost is
   its distance in the grid (rings and angles, a share of the rings) plus how differently
   the two tips stand off the axis and point from it, seen from the sections they hang on
   (:func:`_hanging`; :data:`ACROSS_WEIGHT`, :data:`POINTING_WEIGHT`), a tip left unmatched
   costing half of :data:`MATCH_MOST`: a
   fore foot pairs with a fore foot, not with a snout nearby in the grid, and not with a
   hind foot about as near, since the hind feet pair closer still;
3. puts a track of matched tips (one per object it reaches) at its mean grid place, and
   moves each object's grid over its equal-area lattice so that the grid vertex at that
   place samples its own tip (:func:`tip_warp`): a displacement interpolated between the
   tips by Gaussians :data:`WARP_WIDTH` of the rings wide, applied in :data:`WARP_STEPS`
   small steps, each too small to fold the lattice, so that their composition is one to
   one; it fades within :data:`POLE_SHARE` of the rings of the poles, which stay put;
4. spreads each object's grid again over its flowed object through those moved points
   (:func:`morph.sampling.spread_again`: the flow and its cartograms are not made again).

Tracks are registered one at a time, the least costly first; one that would bring a warp's
Jacobian below :data:`LEAST_JACOBIAN` or above :data:`MOST_JACOBIAN` is left out (spot's
stub of a tail, put where the cow's long tail starts, would crowd spot's grid there
sixfold). Registration is undone where it would take a sampling more than
:data:`HAUSDORFF_GROWTH` times farther from its object. :class:`Registration` says what was
done. Objects sampled through rays are not registered: their half-lines are where the
report puts them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment

from .errors import InputError

#: What ``Morph(register=...)`` and ``Sequence(register=...)`` accept.
MODES = ("auto", "none")
#: A tip is the farthest grid vertex from the centre within this share of the grid's rings around it.
TIP_REACH = 1.0 / 12.0
#: ... and stands at least this share of the object's diagonal farther out than the nearest
#: point of that neighbourhood (a bump of the skin is no tip).
TIP_PROMINENCE = 0.03
#: Tips kept per object at most, the most prominent first.
TIPS_MOST = 12
#: A pair's cost: its distance in the grid (over the rings), plus this many times how
#: differently the two tips stand off the axis (over the diagonal; a snout from a foot) ...
ACROSS_WEIGHT = 1.5
#: ... plus this many times how differently they point from their sections (a head's corner
#: from a foot that hangs on a neck's section).
POINTING_WEIGHT = 0.35
#: Pairs of tips costing more than this are left unmatched (leaving a tip costs half of it).
MATCH_MOST = 0.6
#: The Gaussians the displacement is interpolated by are this share of the rings wide.
WARP_WIDTH = 0.15
#: Steps the displacement is applied in: each moves the tips an eighth of the way.
WARP_STEPS = 8
#: Within this share of the rings of a pole the displacement fades to nothing (smoothly).
POLE_SHARE = 0.1
#: The warp's Jacobian is judged on a lattice of at most this many rings by twice as many
#: angles (the warp is smooth over a Gaussian's width, several of its cells).
JUDGED_RINGS = 64
#: A track of tips is registered only where every warp it is in keeps its Jacobian above
#: this (below, the grid's cells crowd there, and the in-betweens fold).
LEAST_JACOBIAN = 0.3
#: ... and below this: above, a grid cell spreads over so much more of the surface that the
#: sampling loses what lies there (the bunny's ears, 2.5% of its diagonal from it becoming 5.6%).
MOST_JACOBIAN = 2.5
#: Registration is undone where it would take an object's sampling more than this many times
#: farther from it (its Hausdorff distance): spot's grows 1.7 times at 32 x 64, the Stanford
#: bunny's 2.3 times into suzanne (its ears thinned).
HAUSDORFF_GROWTH = 2.0
#: Tracks whose places lie closer than this many grid cells: the costlier is dropped (the
#: interpolation between two tips so close, moving apart, would tear the lattice between them).
TRACKS_APART = 2.0


@dataclass
class Registration:
    """How the objects' grids were registered by their tips.

    Attributes
    ----------
    tracks : list of tuples, one per registered run of matched tips: per object, the grid
        vertex of its tip before registration, or None where the track does not reach it
    places : (T, 2) float64, each track's place in the grid (ring + 1, angle), where its
        tips now lie
    tips : list of int, the tips found per object
    matched : int, the tracks matched, the registered ones among them (the others would
        have folded a lattice, or lay too near a registered one)
    warped : list of bool, which objects were spread again
    jacobians : list of (float, float), the least and most Jacobian of each object's warp
        ((1, 1) where none)
    seconds : float, wall clock of finding, matching and spreading again
    why : str, why nothing was registered ("" where something was)
    """

    tracks: list
    places: np.ndarray
    tips: list
    matched: int
    warped: list
    jacobians: list
    seconds: float
    why: str = ""


def as_register(value) -> str:
    """``"auto"`` or ``"none"``; raises InputError naming the value otherwise."""
    if not isinstance(value, str) or value not in MODES:
        raise InputError(f"register must be 'auto' or 'none', got {value!r}")
    return value


def _neighbours(grid):
    """The grid's vertex adjacency, CSR ``(indptr (V + 1,), indices)`` (each vertex its own
    neighbour too, so that no row is empty)."""
    from .flow import _adjacency

    graph = (_adjacency(np.asarray(grid.faces), grid.vertex_count) + sp.identity(grid.vertex_count)).tocsr()
    return graph.indptr, graph.indices


def _widest(values, neighbours, reach):
    """``values (V,)`` maximised over each vertex's neighbourhood of ``reach`` edges."""
    indptr, indices = neighbours
    out = values
    for _ in range(reach):
        out = np.maximum.reduceat(out[indices], indptr[:-1])
    return out


def tips(sampling, most: int = TIPS_MOST) -> np.ndarray:
    """``(K,) int64``: the grid vertices of ``sampling`` at its tips, the most prominent first:
    each the farthest from the sampled surface's centre within :data:`TIP_REACH` of the rings
    around it, at least :data:`TIP_PROMINENCE` of the diagonal farther out than the nearest
    vertex there."""
    grid = sampling.grid
    points = sampling.vertices[: grid.vertex_count]  # the grid's own (a common topology's centres follow)
    reach = max(1, int(round(TIP_REACH * grid.rings)))
    neighbours = _neighbours(grid)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    # Of equal distances the lower vertex counts as the farther, so that a flat top gives one tip.
    distance = np.linalg.norm(points - points.mean(axis=0), axis=1)
    distance = distance - np.arange(grid.vertex_count) * (1e-12 * diagonal / grid.vertex_count)
    peak = distance >= _widest(distance, neighbours, reach)
    prominence = distance + _widest(-distance, neighbours, reach)
    candidates = np.flatnonzero(peak & (prominence > TIP_PROMINENCE * diagonal))
    return candidates[np.argsort(-prominence[candidates], kind="stable")][:most]


def grid_places(grid, vertices) -> np.ndarray:
    """``(K, 2)`` float64: grid vertices ``vertices (K,)`` in the equal-area lattice, ``(ring +
    1, angle)`` (the poles at 0 and rings + 1)."""
    from .flow import grid_lattice

    u, v = grid_lattice(grid)
    vertices = np.asarray(vertices, dtype=np.int64)
    return np.column_stack([u[vertices], v[vertices]])


def _wrapped(dv, angles):
    return (np.asarray(dv) + angles / 2.0) % angles - angles / 2.0


def _diagonal(sampling):
    return max(float(np.linalg.norm(np.ptp(sampling.vertices[: sampling.grid.vertex_count], axis=0))), 1e-300)


def _hanging(s, tips):
    """``(sections (K,), local (K, 3))``: the section of sampling ``s`` each of ``tips (K,)``
    hangs on, the nearest to it along the axis' sections, and its coordinates in that
    section's frame. Through the flow the grid's rings follow area, not the axis: a fore
    foot's ring may be attached to a section of the neck, or of the head, so the section its
    ring is attached to says little of how it stands off the axis."""
    from .parameters import closest_on_polyline

    points = s.vertices[tips]
    _, along = closest_on_polyline(points, s.axis_points, coordinate=True)
    sections = np.clip(np.rint(along).astype(np.int64), 0, len(s.axis_points) - 1)
    return sections, np.einsum("kji,kj->ki", s.axis_frames[sections], points - s.axis_points[sections])


def _across(a, hang_a, b, hang_b):
    """``(p, q)``: how differently the tips stand off the axis: their offsets across it, in
    the frames of the sections they hang on (:func:`_hanging`), over each object's diagonal."""
    off_a, off_b = hang_a[1][:, 1:] / _diagonal(a), hang_b[1][:, 1:] / _diagonal(b)
    return np.linalg.norm(off_a[:, None] - off_b[None], axis=2)


def _unit(x):
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


def _pointing(a, hang_a, b, hang_b):
    """``(p, q)``: how differently the tips point, from the sections they hang on
    (:func:`_hanging`): each tip's direction from its section carried into the other
    object's frame of the same section, against the other's own, both ways, halved (0 to 2)."""
    def own(s, hang):
        return _unit(np.einsum("kij,kj->ki", s.axis_frames[hang[0]], hang[1]))

    def carried(hang, into):
        return _unit(np.einsum("kij,kj->ki", into.axis_frames[hang[0]], hang[1]))

    there = np.linalg.norm(carried(hang_a, b)[:, None] - own(b, hang_b)[None], axis=2)
    back = np.linalg.norm(own(a, hang_a)[:, None] - carried(hang_b, a)[None], axis=2)
    return (there + back) / 2.0


def match_tips(a, tips_a, b, tips_b, costs=False) -> list:
    """Pairs ``(i, j)`` of tips ``tips_a[i]`` of sampling ``a`` and ``tips_b[j]`` of ``b``
    (grid vertices, :func:`tips`) on one grid: the assignment of least total cost, each
    pair's cost its distance in the grid over the rings, plus :data:`ACROSS_WEIGHT` times
    how differently the two stand off the axis (:func:`_across`) and :data:`POINTING_WEIGHT`
    times how differently they point (:func:`_pointing`), each tip left unpaired half of
    :data:`MATCH_MOST` (so no pair costs more); with ``costs``, ``(i, j, cost)``."""
    if not len(tips_a) or not len(tips_b):
        return []
    grid = a.grid
    pa, pb = grid_places(grid, tips_a), grid_places(grid, tips_b)
    along = pa[:, None, 0] - pb[None, :, 0]
    around = _wrapped(pa[:, None, 1] - pb[None, :, 1], grid.angles)
    cost = np.hypot(along, around) / (grid.rings + 1)
    hang_a, hang_b = _hanging(a, tips_a), _hanging(b, tips_b)
    cost += ACROSS_WEIGHT * _across(a, hang_a, b, hang_b) + POINTING_WEIGHT * _pointing(a, hang_a, b, hang_b)
    # Each tip may also be left out, at half of MATCH_MOST: the assignment of the tips and
    # of one stand-in per tip of the other object pairs two tips only where that costs less.
    p, q = cost.shape
    skip = np.full((p, p), np.inf)
    np.fill_diagonal(skip, MATCH_MOST / 2.0)
    other = np.full((q, q), np.inf)
    np.fill_diagonal(other, MATCH_MOST / 2.0)
    table = np.block([[np.where(cost <= MATCH_MOST, cost, np.inf), skip], [other, np.zeros((q, p))]])
    rows, cols = linear_sum_assignment(np.where(np.isfinite(table), table, 1e6))
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if i < p and j < q]
    return [(i, j, float(cost[i, j])) for i, j in pairs] if costs else pairs


def _gaussian_step(u, v, at, shift, width, grid):
    """Points ``(u, v)`` moved by the Gaussian interpolation of ``shift (T, 2)`` given at
    ``at (T, 2)``, faded near the poles."""
    angles, top = grid.angles, grid.rings + 1.0

    def kernel(pu, pv):
        du = pu[:, None] - at[None, :, 0]
        dv = _wrapped(pv[:, None] - at[None, :, 1], angles)
        return np.exp(-(du * du + dv * dv) / (2.0 * width * width))

    weights = np.linalg.solve(kernel(at[:, 0], at[:, 1]) + 1e-9 * np.eye(len(at)), shift)
    move = kernel(u, v) @ weights
    near = np.clip(np.minimum(u, top - u) / (POLE_SHARE * top), 0.0, 1.0)
    fade = near * near * (3.0 - 2.0 * near)  # smoothstep: no kink where the fade ends
    return np.clip(u + fade * move[:, 0], 0.0, top), np.mod(v + fade * move[:, 1], angles)


def _warped(u, v, places, targets, grid):
    """Points ``(u, v)`` carried by the warp taking ``places (T, 2)`` to ``targets (T, 2)``
    in :data:`WARP_STEPS` Gaussian steps."""
    width = WARP_WIDTH * (grid.rings + 1.0)
    shift = np.column_stack([targets[:, 0] - places[:, 0], _wrapped(targets[:, 1] - places[:, 1], grid.angles)])
    at = places.astype(np.float64).copy()
    for _ in range(WARP_STEPS):
        step = shift / WARP_STEPS
        u, v = _gaussian_step(u, v, at, step, width, grid)
        at = np.column_stack([at[:, 0] + step[:, 0], np.mod(at[:, 1] + step[:, 1], grid.angles)])
    return u, v


def jacobians(places, targets, grid) -> tuple[float, float]:
    """The least and most Jacobian determinant of the warp taking ``places`` to ``targets`` over the
    lattice between the poles, judged on :data:`JUDGED_RINGS` rings by twice as many angles
    at most (differences between neighbours: the warp is smooth over many cells)."""
    top = grid.rings + 1.0
    rings = min(grid.rings, JUDGED_RINGS)
    angles = min(grid.angles, 2 * JUDGED_RINGS)
    step_u, step_v = top / (rings + 1), grid.angles / angles
    u, v = np.meshgrid(step_u * np.arange(1, rings + 1), step_v * np.arange(angles), indexing="ij")
    wu, wv = _warped(u.ravel(), v.ravel(), places, targets, grid)
    wu, wv = wu.reshape(u.shape), wv.reshape(u.shape)
    wu, wv = np.concatenate([wu, wu[:, :1]], axis=1), np.concatenate([wv, wv[:, :1]], axis=1)  # around once
    du_u, dv_u = np.diff(wu, axis=0)[:, :-1], _wrapped(np.diff(wv, axis=0), grid.angles)[:, :-1]
    du_v, dv_v = np.diff(wu, axis=1)[:-1], _wrapped(np.diff(wv, axis=1), grid.angles)[:-1]
    determinant = (du_u * dv_v - dv_u * du_v) / (step_u * step_v)
    return float(determinant.min()), float(determinant.max())


def tip_warp(grid, places, targets):
    """``(u (V,), v (V,))``: the grid's vertices moved over the equal-area lattice so that the
    grid places ``places (T, 2)`` (where the tracks of tips are to lie) sample ``targets (T,
    2)`` (where this object's own tips are), one to one (:func:`jacobians` tells how near it
    comes to folding, and how far it spreads a grid cell). A tip within :data:`POLE_SHARE`
    of the rings of a pole moves only part of the way: the poles stay put."""
    from .flow import grid_lattice

    u, v = grid_lattice(grid)
    if not len(places):
        return u, v
    return _warped(u, v, np.asarray(places, dtype=np.float64), np.asarray(targets, dtype=np.float64), grid)


def _tracks(samplings, found):
    """Runs of matched tips through consecutive samplings: ``(tracks, costs)``, each track a
    list of one tip index (into ``found[k]``) or None per sampling, its cost the sum of its
    pairs' (:func:`match_tips`)."""
    tracks, costs, where = [], [], {}
    for k in range(len(samplings) - 1):
        a, b = samplings[k], samplings[k + 1]
        if a is None or b is None:
            continue
        for i, j, cost in match_tips(a, found[k], b, found[k + 1], costs=True):
            t = where.get((k, i))
            if t is None:
                t = len(tracks)
                tracks.append([None] * len(samplings))
                costs.append(0.0)
                tracks[t][k] = i
                where[(k, i)] = t
            tracks[t][k + 1] = j
            costs[t] += cost
            where[(k + 1, j)] = t
    return tracks, costs


def _place(grid, points):
    """The mean grid place of a track's tips ``points (K, 2)`` (angles around the circle)."""
    turn = 2.0 * np.pi / grid.angles
    angle = np.arctan2(np.sin(points[:, 1] * turn).sum(), np.cos(points[:, 1] * turn).sum())
    return np.array([points[:, 0].mean(), np.mod(angle / turn, grid.angles)])


def _kept(grid, places, own, order):
    """The tracks (indices, in ``order``) that are registered: each in turn, unless it lies
    within :data:`TRACKS_APART` cells of one kept before it, or one of the objects it
    reaches would be warped with a Jacobian outside [:data:`LEAST_JACOBIAN`,
    :data:`MOST_JACOBIAN`] with it and those kept before it (a stub of a tail put where
    another object's long tail starts would crush the lattice around it). Returns the kept
    indices and each object's least and most Jacobian ((1, 1) where unwarped)."""
    count = len(own[0]) if own else 0
    kept, ranges = [], [(1.0, 1.0)] * count
    for t in order:
        if any(np.hypot(places[t, 0] - places[q, 0], _wrapped(places[t, 1] - places[q, 1], grid.angles)) < TRACKS_APART
               for q in kept):
            continue
        trial = {}
        for k in range(count):
            if own[t][k] is None:
                continue
            held = [q for q in kept + [t] if own[q][k] is not None]
            trial[k] = jacobians(places[held], np.array([own[q][k] for q in held]), grid)
        if all(LEAST_JACOBIAN <= low and high <= MOST_JACOBIAN for low, high in trial.values()):
            kept.append(t)
            for k, span in trial.items():
                ranges[k] = span
    return kept, ranges


def _thinned(plain, registered, warped):
    """Why registration is undone ("" where it is kept): a warped sampling more than
    :data:`HAUSDORFF_GROWTH` times farther from its object than its plain sampling."""
    from .report import sampling_fidelity

    for k, moved in enumerate(warped):
        if not moved:
            continue
        # The registered sampling's own report (kept: its morph reports it next), the plain's
        # fidelity alone (needed again only where registration is undone).
        before, after = sampling_fidelity(plain[k]).hausdorff, registered[k].report.fidelity.hausdorff
        if after > HAUSDORFF_GROWTH * before:
            return (f"registering would take object {k}'s sampling from {before:.2%} to {after:.2%} of its "
                    "diagonal from it (its grid spread too thin around a moved tip)")
    return ""


def register_all(samplings):
    """The samplings of objects morphed one into the next, each through the flow spread again
    so that its tips matched with the objects beside it lie on the same grid vertices
    (module docstring). Returns ``(samplings, Registration)``; samplings through rays, and
    all of them where fewer than two are through the flow or no tips match, are returned as
    they are (``Registration.why`` says why), as are all of them where registering would
    take one sampling more than :data:`HAUSDORFF_GROWTH` times farther from its object."""
    from .sampling import spread_again

    start = time.perf_counter()
    count = len(samplings)
    flowed = [s if s.through == "flow" and s.flow_lattice is not None else None for s in samplings]
    found = [np.zeros(0, np.int64) if s is None else tips(s) for s in flowed]

    def unregistered(why, matched=0):
        return list(samplings), Registration([], np.zeros((0, 2)), [len(f) for f in found], matched,
                                             [False] * count, [(1.0, 1.0)] * count, time.perf_counter() - start, why)

    if sum(s is not None for s in flowed) < 2:
        return unregistered("fewer than two objects are sampled through the flow")
    tracks, costs = _tracks(flowed, found)
    if not tracks:
        return unregistered("no tips matched")
    grid = next(s for s in flowed if s is not None).grid
    own = [[None if i is None else grid_places(grid, [found[k][i]])[0] for k, i in enumerate(t)] for t in tracks]
    places = np.array([_place(grid, np.array([p for p in t if p is not None])) for t in own])
    kept, ranges = _kept(grid, places, own, np.argsort(costs, kind="stable"))
    if not kept:
        return unregistered("every matched track would fold a lattice", len(tracks))
    out, warped = list(samplings), [False] * count
    for k, sampling in enumerate(flowed):
        held = [t for t in kept if own[t][k] is not None]
        targets = np.array([own[t][k] for t in held]).reshape(len(held), 2)
        gap = np.hypot(targets[:, 0] - places[held, 0], _wrapped(targets[:, 1] - places[held, 1], grid.angles))
        if sampling is None or not np.any(gap > 1e-9):
            continue  # its tips already lie where the tracks are (the same object on both sides)
        points = tip_warp(grid, places[held], targets)
        out[k] = spread_again(sampling, points)
        warped[k] = True
    why = _thinned(samplings, out, warped)
    if why:
        return unregistered(why, len(tracks))
    vertices = [tuple(None if i is None else int(found[k][i]) for k, i in enumerate(tracks[t])) for t in kept]
    return out, Registration(vertices, places[kept], [len(f) for f in found], len(tracks), warped, ranges,
                             time.perf_counter() - start)
