"""Corresponding features (morph.correspondence, morph.lattice_warp): matched features on the
same grid vertices in both objects, exact in-betweens of boxes and prisms, valid morphs."""

import warnings

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, Morph, shapes
from morph import correspondence
from morph.correspondence import correspond, features_of
from morph.errors import InputError
from morph.io import load_mesh
from morph.lattice_warp import LatticeWarp
from morph.report import crossing_count
from morph.search import SurfaceBVH
from morph.topology import common_topology

TIMES = np.linspace(0.0, 1.0, 9)


def prism(sides, radius, height, turn=0.0):
    """A regular prism around z (a corner at angle ``turn``) and the vertical axis of shapes.cylinder."""
    shape = shapes.cylinder(radius, height, sides)
    mesh = shape.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(turn, [0.0, 0.0, 1.0]))
    return mesh, shape.axis


def box_distance(points, extents):
    """Distance of ``points (K, 3)`` from the surface of the centred box of ``extents``."""
    return np.abs(np.max(np.abs(points) - 0.5 * np.asarray(extents), axis=1))


def prism_distance(points, sides, radius, height, z0):
    """Distance of ``points`` from the surface of a prism of shapes.cylinder (its base at z0)."""
    phi = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    normals = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    apothem = radius * np.cos(np.pi / sides)
    side = points[:, :2] @ normals.T - apothem
    cap = np.abs(points[:, 2] - (z0 + 0.5 * height)) - 0.5 * height
    return np.abs(np.maximum(side.max(axis=1), cap))


def assert_on_surface(m, t, distance, area, volume):
    """Every vertex and face centre of the in-between at t on the surface ``distance`` measures
    (to 1e-9 of its diagonal), its area and volume those of that solid: it is that solid."""
    v = m.vertices(t)
    diagonal = float(np.linalg.norm(np.ptp(v, axis=0)))
    assert distance(v).max() <= 1e-9 * diagonal
    assert distance(v[m.faces].mean(axis=1)).max() <= 1e-9 * diagonal
    mesh = trimesh.Trimesh(v, m.faces, process=False)
    assert mesh.area == pytest.approx(area, rel=1e-9)
    assert mesh.volume == pytest.approx(volume, rel=1e-9)


def never_reverses(m, times):
    """Whether no triangle's normal reverses between any two of ``times``."""
    tri = m.vertices(times)[:, m.faces]
    normal = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    unit = normal / np.linalg.norm(normal, axis=2, keepdims=True)
    return bool(np.all(np.einsum("sfk,tfk->stf", unit, unit) > 0.0))


@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(16, 32, 4), Grid(64, 128, 6)])
def test_box_into_box_is_the_box_of_interpolated_extents(grid):
    a, b = (2.0, 2.0, 2.0), (1.0, 2.0, 3.0)
    source, target = shapes.box(a), shapes.box(b)
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=grid)
    kinds = sorted(p[0] for p in m.correspondence.pairs)
    assert kinds == ["edge"] * 4 + ["rim"] * 2
    for t in (0.25, 0.5, 0.75):
        e = (1.0 - t) * np.array(a) + t * np.array(b)
        assert_on_surface(m, t, lambda p, e=e: box_distance(p, e), 2.0 * (e[0] * e[1] + e[1] * e[2] + e[0] * e[2]),
                          e.prod())


def test_without_correspondence_the_box_is_chamfered():
    """What the correspondence fixes (the report's method): the same morph with correspond="none"."""
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=Grid(16, 32, 4), correspond="none")
    e = np.array([1.5, 2.0, 2.5])
    v = m.vertices(0.5)
    assert m.correspondence is None
    assert box_distance(v[m.faces].mean(axis=1), e).max() > 1e-3


@pytest.mark.parametrize("sides", [3, 4, 6, 8])
def test_prisms_of_one_orientation_morph_through_prisms(sides):
    (ma, aa), (mb, ab) = prism(sides, 1.0, 2.0), prism(sides, 1.6, 1.2)
    m = morph.Morph(ma, mb, aa, ab, grid=Grid(16, 32, 4))
    assert sum(p[0] == "edge" for p in m.correspondence.pairs) == sides
    for t in (0.25, 0.5, 0.75):
        r, h = 1.0 + 0.6 * t, 2.0 - 0.8 * t
        z0 = -0.5 * h  # shapes.cylinder is centred
        apothem = r * np.cos(np.pi / sides)
        area = 2.0 * sides * apothem * r * np.sin(np.pi / sides) + sides * 2.0 * r * np.sin(np.pi / sides) * h
        volume = sides * apothem * r * np.sin(np.pi / sides) * h
        assert_on_surface(m, t, lambda p, r=r, h=h, z0=z0: prism_distance(p, sides, r, h, z0), area, volume)
    assert never_reverses(m, TIMES)


@pytest.mark.parametrize("sides", [3, 4, 6, 8])
@pytest.mark.parametrize("turned", [False, True])
def test_prism_morphs_are_valid(sides, turned):
    """No self-intersecting triangle in the samplings or any in-between, none reverses."""
    (ma, aa), (mb, ab) = prism(sides, 1.0, 2.0), prism(sides, 1.6, 1.2, np.pi / sides / 2 if turned else 0.0)
    m = morph.Morph(ma, mb, aa, ab, grid=Grid(32, 64, 6))
    assert m.reports["source"].self_intersections == m.reports["target"].self_intersections == 0
    assert all(crossing_count(v, m.faces) == 0 for v in m.vertices(TIMES))
    assert never_reverses(m, TIMES)


def test_turned_prism_corners_meet_on_grid_angles():
    """A prism turned against the other: its edges are matched with the nearest in angle order,
    each pair on one grid angle in both objects (so the corners travel, not tear)."""
    (ma, aa), (mb, ab) = prism(6, 1.0, 2.0), prism(6, 1.6, 1.2, np.radians(20.0))
    m = morph.Morph(ma, mb, aa, ab, grid=Grid(16, 32, 4))
    edges = [p for p in m.correspondence.pairs if p[0] == "edge"]
    assert len(edges) == 6
    for sampling, mesh in ((m.source, ma), (m.target, mb)):
        corners = mesh.vertices[np.abs(mesh.vertices[:, :2]).sum(axis=1) > 0.1]
        for _, _, _, column in edges:
            ring = sampling.grid.ring_vertex(np.arange(sampling.grid.rings), column)
            near = np.min(np.linalg.norm(sampling.vertices[ring][:, None] - corners[None], axis=2), axis=0)
            assert np.sum(near < 1e-9) >= 2  # the edge's two corners are vertices of that grid angle


def test_cube_to_cone_keeps_the_bottom_rim_one_crisp_ring_and_the_bottom_planar():
    cube, cone = shapes.box(), shapes.cone()
    for grid in (Grid(7, 16, 3), Grid(32, 64, 6)):
        m = morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=grid)
        rims = [p for p in m.correspondence.pairs if p[0] == "rim"]
        assert len(rims) == 1
        ring = rims[0][3]
        g = m.grid
        inside = np.concatenate([[0], g.ring_vertex(np.repeat(np.arange(ring + 1), g.angles),
                                                     np.tile(np.arange(g.angles), ring + 1))])
        above = g.ring_vertex(ring + 1, np.arange(g.angles))
        bottom = np.zeros(len(m.vertices(0.0)), dtype=bool)
        bottom[inside] = True
        for t in (0.0, 0.25, 0.5, 0.75, 1.0):
            v = m.vertices(t)
            z = v[inside, 2]
            assert np.ptp(z) <= 1e-12  # the bottom face (pole to rim) is planar at every time
            assert np.all(v[above, 2] > z.max() + 1e-3)  # the ring above is off it: the rim is a crease
            faces = m.faces[bottom[m.faces].all(axis=1)]
            assert len(faces) >= g.angles * (ring + 1)  # the whole bottom, up to the rim, is faces of that plane


@pytest.mark.filterwarnings("ignore::morph.errors.SamplingWarning")  # the default axis does not see it all
def test_fandisk_into_a_scaled_copy_is_the_scaled_fandisk(shared_mesh):
    mesh = load_mesh(shared_mesh("fandisk.obj"))
    axis = morph.default_axis(mesh)
    scaled = mesh.copy()
    scaled.apply_scale(1.5)
    # Through rays, where matched features are placed (by default the fandisk, which the
    # default axis's half-lines cross more than once, is sampled through the flow).
    m = morph.Morph(mesh, scaled, axis, axis.transformed(np.diag([1.5, 1.5, 1.5, 1.0])), grid=Grid(16, 32, 4),
                    through="rays")
    warps = m.correspondence.warps
    if warps["source"] is not None:
        np.testing.assert_allclose(warps["source"].theta, warps["target"].theta, atol=1e-9)
    v0 = m.vertices(0.0)
    diagonal = float(np.linalg.norm(np.ptp(v0, axis=0)))
    # Each feature is matched with its own copy, at the same place in both lattices.
    assert all(p[1] == p[2] for p in m.correspondence.pairs)
    # The adjustment's zone searches stop within 1e-8 of a cell, not at a scale-free point.
    for t in (0.25, 0.5):
        assert np.abs(m.vertices(t) - (1.0 + 0.5 * t) * v0).max() <= 1e-7 * diagonal


def test_correspond_none_is_the_reports_method():
    cube, cone = shapes.box(), shapes.cone()
    grid = Grid(7, 16, 3)
    m = morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=grid, correspond="none")
    plain = [morph.sample(mesh, axis, grid, features="auto", on_miss="auto", hit="auto")
             for mesh, axis in ((cube.mesh, cube.axis), (cone.mesh, cone.axis))]
    source, target = common_topology(*plain)
    for mine, theirs in ((m.source, source), (m.target, target)):
        assert mine.warp is None
        np.testing.assert_array_equal(mine.vertices, theirs.vertices)
        np.testing.assert_array_equal(mine.faces, theirs.faces)


def test_user_pairs_place_only_what_they_name():
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    fa, fb = (features_of(s.mesh, "auto") for s in (source, target))
    auto = correspond(source.mesh, source.axis, fa, target.mesh, target.axis, fb, Grid(7, 16, 3))
    rim = next(p for p in auto.pairs if p[0] == "rim")
    pair = (rim[1][0], rim[2][0])  # one chain of each rim names the whole rim
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=Grid(7, 16, 3), correspond=[pair])
    assert [(p[0], p[1], p[2]) for p in m.correspondence.pairs] == [rim[:3]]


@pytest.mark.parametrize("value, message", [
    ("sometimes", "correspond must be"),
    ([(0, 1, 2)], "two feature numbers"),
    ([(0, -1)], "0 or more"),
    ([(0, 999)], "there is no feature 999"),
    (3, "correspond must be"),
])
def test_bad_correspond_says_what_is_wrong(value, message):
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    with pytest.raises(InputError, match=message):
        morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=Grid(7, 16, 3), correspond=value)


def test_a_rim_cannot_pair_with_an_edge():
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    fa, fb = (features_of(s.mesh, "auto") for s in (source, target))
    auto = correspond(source.mesh, source.axis, fa, target.mesh, target.axis, fb, Grid(7, 16, 3))
    rim = next(p for p in auto.pairs if p[0] == "rim")
    edge = next(p for p in auto.pairs if p[0] == "edge")
    with pytest.raises(InputError, match="rim cannot be matched with a edge|rim cannot be matched with an edge"):
        correspond(source.mesh, source.axis, fa, target.mesh, target.axis, fb, Grid(7, 16, 3),
                   [(rim[1][0], edge[2][0])])


def test_faces_between_edges_spread_evenly_in_arc_length():
    """Along a side of a box, the middle ring's vertices are evenly spaced (not evenly in angle)."""
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=Grid(7, 32, 3))
    g = m.grid
    columns = sorted(p[3] for p in m.correspondence.pairs if p[0] == "edge")
    ring = g.cap_rings + g.sections // 2
    for sampling in (m.source, m.target):
        v = sampling.vertices[g.ring_vertex(ring, np.arange(columns[0], columns[1] + 1))]
        steps = np.linalg.norm(np.diff(v, axis=0), axis=1)
        np.testing.assert_allclose(steps, steps.mean(), rtol=1e-9)


def _loop(radius, turn):
    """Points ``(x, y)`` of a closed loop around the origin at angles ``turn`` (radians, in loop order)."""
    return np.append(radius * np.cos(turn), radius[0] * np.cos(turn[0])), \
        np.append(radius * np.sin(turn), radius[0] * np.sin(turn[0]))


def test_rim_crossings_found_by_angle_order_are_the_first_crossings():
    """A loop whose angle turns one way: the segment found by its angle order is the first
    that crosses each half-plane, as testing every segment finds; any other loop is tested
    segment by segment."""
    from morph.correspondence import _crossing, _monotone_segments

    rng = np.random.default_rng(3)
    theta = np.concatenate([np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False), rng.uniform(0.0, 2.0 * np.pi, 64)])
    for sign in (1.0, -1.0):
        turn = 0.3 + sign * np.sort(rng.uniform(0.0, 2.0 * np.pi, 40))
        x, y = _loop(rng.uniform(0.5, 2.0, 40), turn)
        theta_all = np.concatenate([theta, np.mod(turn[:5], 2.0 * np.pi)])  # exactly at some points too
        segment = _monotone_segments(x, y, theta_all)
        hit, _ = _crossing(x, y, theta_all[:, None], np.arange(len(x) - 1)[None])
        assert hit.any(axis=1).all()
        first = np.argmax(hit, axis=1)
        np.testing.assert_array_equal(segment[:len(theta)], first[:len(theta)])
        # At a point's own angle the segments on both sides of it cross there: the same point.
        def point(s):
            _, u = _crossing(x, y, theta_all[:, None], s[:, None])
            return np.stack([x[s] + u[:, 0] * (x[s + 1] - x[s]), y[s] + u[:, 0] * (y[s + 1] - y[s])], axis=1)
        np.testing.assert_allclose(point(segment), point(first), rtol=0, atol=1e-12)
    back = np.array([0.0, 1.0, 0.8, 2.5, 4.0, 5.5])  # turns back once
    assert _monotone_segments(*_loop(np.ones(6), back), theta) is None


@pytest.mark.parametrize("ends", [(0.0, 1.0), (0.1, 0.8)])
def test_a_straight_axis_locates_by_projection_as_the_polyline_search_does(ends):
    """Features around a straight axis are located by projection on its chord: the same
    feet and coordinates as the polyline search, within rounding; a bent axis is not
    taken for straight."""
    from morph.parameters import closest_on_polyline

    cube = shapes.box()
    axis = morph.Axis([[0.1, -0.2, -0.9], [0.3, 0.1, 0.8]])
    obj = correspondence._Object(cube.mesh, axis, morph.detect_features(cube.mesh), Grid(16, 32, 4), None, ends)
    assert obj.straight
    p = np.random.default_rng(5).uniform(-1.5, 1.5, (500, 3))
    foot, coordinate = obj._feet(p, coordinate=True)
    ref_foot, ref_coordinate = closest_on_polyline(p, obj.points, coordinate=True)
    np.testing.assert_allclose(foot, ref_foot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(coordinate, ref_coordinate, rtol=0, atol=1e-12)
    assert coordinate.min() == 0.0 and coordinate.max() == len(obj.points) - 1  # clipped at both ends
    bent = morph.Axis([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.2, 0.0, 1.0]])
    assert not correspondence._Object(cube.mesh, bent, morph.detect_features(cube.mesh), Grid(16, 32, 4), None).straight


def test_edges_each_paired_with_the_nearest_match_as_the_alignment_does(monkeypatch):
    """Where every edge's nearest partner is one turn of the order, the quick answer is the
    full alignment's."""
    import morph.correspondence as c

    rng = np.random.default_rng(5)

    def groups(theta):
        return [c.Group(c.EDGE, (i,), 0.0, float(t), "", np.zeros(1, dtype=np.int64)) for i, t in enumerate(theta)]

    cases = []
    for count in (1, 2, 4, 6, 12, 40):
        base = np.sort(rng.uniform(0.0, 2.0 * np.pi, count))
        cases.append((base, np.mod(base + rng.normal(0.0, 0.02, count), 2.0 * np.pi)))  # each near its own
        cases.append((base, np.mod(base + 2.0 * np.pi * 3 / count, 2.0 * np.pi)))  # turned by three places
    regular = 2.0 * np.pi * np.arange(4) / 4
    cases.append((regular, np.mod(regular + np.pi / 4, 2.0 * np.pi)))  # halfway: equal turns
    quick = [c.match_edges(groups(a), groups(b)) for a, b in cases]
    taken = [c._every_edge_paired(np.abs(c._wrapped(a[:, None] - b[None])), c.EDGE_SKIP / 2) is not None
             for a, b in cases]
    assert taken[0] and taken[2] and taken[6]  # one, two and six edges, each near its own
    monkeypatch.setattr(c, "_every_edge_paired", lambda distance, skip: None)
    assert quick == [c.match_edges(groups(a), groups(b)) for a, b in cases]


def test_lattice_warp_refuses_what_is_not_a_net():
    g = Grid(7, 16, 3)
    warp = LatticeWarp.identity(g)
    with pytest.raises(InputError, match="sections must increase"):
        LatticeWarp(g, warp.sections[::-1], warp.theta, warp.alpha)
    with pytest.raises(InputError, match="sections must increase"):
        LatticeWarp(g, warp.sections * 1.1, warp.theta, warp.alpha)  # past the axis' end
    LatticeWarp(g, 0.1 + 0.8 * warp.sections, warp.theta, warp.alpha)  # caps starting inside the axis
    with pytest.raises(InputError, match="theta must be"):
        LatticeWarp(g, warp.sections, warp.theta[:-1], warp.alpha)
    with pytest.raises(InputError, match="polar angles"):
        LatticeWarp(g, warp.sections, warp.theta, warp.alpha + 2.0)
    backwards = warp.theta.copy()
    backwards[1:17] = backwards[1:17][::-1]  # the first ring's angles the wrong way round
    with pytest.raises(InputError, match="once around every ring"):
        LatticeWarp(g, warp.sections, backwards, warp.alpha)
    turned = warp.theta.copy()
    turned[5] += 4.0 * np.pi  # one angle a whole number of turns on: the same half-line
    LatticeWarp(g, warp.sections, turned, warp.alpha)
    crossed = warp.alpha.copy()
    crossed[1:17], crossed[17:33] = warp.alpha[17:33], warp.alpha[1:17]  # two cap rings swapped
    with pytest.raises(InputError, match="keep their order"):
        LatticeWarp(g, warp.sections, warp.theta, crossed)


def test_identity_warp_samples_as_the_grid():
    box = shapes.box((1.0, 2.0, 3.0))
    g = Grid(7, 16, 3)
    for method in ("bvh", "wide"):
        plain = morph.sample(box.mesh, box.axis, g, method=method)
        warped = morph.sample(box.mesh, box.axis, g, method=method, warp=LatticeWarp.identity(g))
        np.testing.assert_allclose(warped.vertices, plain.vertices, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(warped.face_index, plain.face_index)


def test_crossings_of_moved_faces_are_those_of_the_mesh_with_the_vertex_moved():
    """``Crossings.of`` counts, for a face with a vertex moved, the triangles it would cross
    with the rest of the mesh where it is: as a brute-force test of the moved mesh finds."""
    from feature_checks import crossing_pairs as brute_force

    from morph.report import Crossings

    box = shapes.box()
    s = morph.sample(box.mesh, box.axis, Grid(7, 16, 3))
    g = s.grid
    vertex = g.ring_vertex(6, 4)
    moved = s.vertices.copy()
    moved[vertex] = -1.5 * moved[vertex]  # through the far side of the box
    around = np.flatnonzero((s.faces == vertex).any(axis=1))
    counts = Crossings(s.vertices, s.faces).of(around, moved[s.faces[around]])
    pairs = brute_force(moved, s.faces)
    for face, count in zip(around, counts):
        corners = tuple(sorted(s.faces[face]))
        assert count == sum(corners in pair for pair in pairs)
    assert counts.sum() > 0
    assert not Crossings(s.vertices, s.faces).of(around, s.vertices[s.faces[around]]).any()


def test_report_counts_crossing_triangles():
    """A sampling whose vertices are pushed through each other: the report counts and names it."""
    box = shapes.box()
    s = morph.sample(box.mesh, box.axis, Grid(7, 16, 3))
    assert s.report.self_intersections == 0
    v = s.vertices.copy()
    g = s.grid
    v[g.ring_vertex(6, 4)] = -1.5 * v[g.ring_vertex(6, 4)]  # through the far side of the box
    from dataclasses import replace

    bent = replace(s, vertices=v)
    bent.__dict__.pop("_report", None)
    report = bent.report
    assert report.self_intersections > 0
    assert any("self-intersecting triangle pairs" in p for p in report.problems)


CONVEX = {"cube": shapes.box(), "box": shapes.box((1.0, 2.0, 3.0)), "cone": shapes.cone(),
          "cylinder": shapes.cylinder(), "sphere": shapes.sphere()}


@pytest.mark.parametrize("source, target", [("cube", "cone"), ("box", "cylinder"), ("cube", "sphere"),
                                            ("cone", "cylinder"), ("box", "cone")])
def test_convex_objects_never_self_intersect(source, target):
    """No sampling of a convex object, and no in-between of two, has crossing triangles."""
    a, b = CONVEX[source], CONVEX[target]
    m = morph.Morph(a.mesh, b.mesh, a.axis, b.axis, grid=Grid(16, 32, 4))
    assert m.reports["source"].self_intersections == m.reports["target"].self_intersections == 0
    assert all(crossing_count(v, m.faces) == 0 for v in m.vertices(TIMES))


def test_user_pairs_of_conic_points_share_a_grid_vertex():
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    fa, fb = (features_of(s.mesh, "auto") for s in (source, target))
    ia = int(np.argmax(fa.points[fa.conic_points] @ [1.0, 1.0, 1.0]))  # the corner at +x +y +z
    ib = int(np.argmax(fb.points[fb.conic_points] @ [1.0, 1.0, 1.0]))
    pair = (len(fa.chains) + ia, len(fb.chains) + ib)
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=Grid(7, 16, 3), correspond=[pair])
    (_, _, _, (ring, angle)), = m.correspondence.pairs
    vertex = m.grid.ring_vertex(ring, angle)
    np.testing.assert_allclose(m.source.vertices[vertex], fa.points[fa.conic_points[ia]], atol=1e-12)
    np.testing.assert_allclose(m.target.vertices[vertex], fb.points[fb.conic_points[ib]], atol=1e-12)
    # The cone's apex lies on the axis: no angle to put it at, and the report says so.
    cube, cone = shapes.box(), shapes.cone()
    fc, fk = (features_of(s.mesh, "auto") for s in (cube, cone))
    apex = len(fk.chains) + int(np.argmax(fk.points[fk.conic_points][:, 2]))
    c = correspond(cube.mesh, cube.axis, fc, cone.mesh, cone.axis, fk, Grid(7, 16, 3),
                   [(len(fc.chains) + ia, apex)])
    assert c.pairs == [] and "on the axis" in c.dropped[0][3]


@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(16, 32, 4)])
def test_box_vertices_spread_evenly_so_each_moves_with_the_scaling(grid):
    """Faces between matched features are spread in proportion to their length (sides by the
    cross-section's arc length, tops between the pole and the rim, rings along the axis), so
    each vertex of the taller box is its cube vertex scaled: points move evenly."""
    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=grid)
    np.testing.assert_allclose(m.target.vertices, m.source.vertices * [0.5, 1.0, 1.5], rtol=0, atol=1e-12)


def test_command_line_correspond(tmp_path, capsys):
    from morph.cli import main

    source, target = shapes.box((2.0, 2.0, 2.0)), shapes.box((1.0, 2.0, 3.0))
    paths = []
    for name, shape in (("a", source), ("b", target)):
        shape.mesh.export(tmp_path / f"{name}.obj")
        shape.axis.save(tmp_path / f"{name}.json")
        paths += [str(tmp_path / f"{name}.obj")]
    common = [*paths, "--source-axis", str(tmp_path / "a.json"), "--target-axis", str(tmp_path / "b.json"),
              "--sections", "7", "--angles", "16", "--cap-rings", "3", "--frames", "3", "--quiet", "--format", "obj"]
    frames = {}
    for choice in ("auto", "none"):
        out = tmp_path / choice
        assert main(["run", *common, "--correspond", choice, "--out", str(out)]) == 0
        middle = trimesh.load(out / "frame_0001.obj", process=False)
        frames[choice] = box_distance(middle.triangles_center, [1.5, 2.0, 2.5]).max()
    assert frames["auto"] < 1e-9 < frames["none"]
    capsys.readouterr()
    assert main(["run", *common, "--correspond", "sometimes", "--out", str(tmp_path / "bad")]) == 2
    assert "--correspond" in capsys.readouterr().err


def test_a_sequence_of_boxes_passes_through_boxes():
    """Three boxes, their features matched each with the next: every in-between is a box
    (the extents the splines give), never a chamfered one; without correspondence it is."""
    sizes = [(2.0, 2.0, 2.0), (1.0, 2.0, 3.0), (3.0, 1.0, 1.5)]
    boxes = [shapes.box(e) for e in sizes]
    s = morph.Sequence([b.mesh for b in boxes], [b.axis for b in boxes], keys=[0.0, 0.4, 1.0], grid=Grid(16, 32, 4))
    tracks = [p for p in s.correspondence.pairs if p[0] == "edge"]
    assert len(tracks) == 4 and all(len(p) == 5 and None not in p for p in tracks)
    assert sorted(s.correspondence.warps) == ["shape_0", "shape_1", "shape_2"]
    for t in (0.2, 0.5, 0.7):
        v = s.vertices(t)
        e = v.max(axis=0) - v.min(axis=0)
        np.testing.assert_allclose(v.max(axis=0), -v.min(axis=0), atol=1e-12)  # centred, as every key
        assert_on_surface(s, t, lambda p, e=e: box_distance(p, e), 2.0 * (e[0] * e[1] + e[1] * e[2] + e[0] * e[2]),
                          e.prod())
    plain = morph.Sequence([b.mesh for b in boxes], [b.axis for b in boxes], keys=[0.0, 0.4, 1.0],
                           grid=Grid(16, 32, 4), correspond="none")
    v = plain.vertices(0.5)
    assert box_distance(v, v.max(axis=0) - v.min(axis=0)).max() > 1e-3


def test_a_sequence_keeps_a_rim_matched_through_every_key_one_crisp_ring():
    """Cube -> cone -> hexagonal prism: the bottom rim, matched from each object to the next,
    lies on one ring in all three, so that the bottom face stays planar and the rim a crease
    at every time; the cube's edges, with no partner in the cone, vanish into it; every
    in-between is valid."""
    cube, cone = shapes.box(), shapes.cone()
    hexagon, hexagon_axis = prism(6, 0.6, 1.0)
    s = morph.Sequence([cube.mesh, cone.mesh, hexagon], [cube.axis, cone.axis, hexagon_axis], grid=Grid(16, 32, 4))
    through = [p for p in s.correspondence.pairs if p[0] == "rim" and None not in p]
    assert len(through) == 1
    ring, g = through[0][-1], s.grid
    inside = np.concatenate([[0], g.ring_vertex(np.repeat(np.arange(ring + 1), g.angles),
                                                 np.tile(np.arange(g.angles), ring + 1))])
    above = g.ring_vertex(ring + 1, np.arange(g.angles))
    for t in np.linspace(0.0, 1.0, 11):
        v = s.vertices(t)
        assert np.ptp(v[inside, 2]) <= 1e-12  # the bottom face, pole to rim, is planar
        assert np.all(v[above, 2] > v[inside, 2].max() + 1e-3)  # and the rim a crease
    assert s.correspondence.unmatched["shape_0"]  # the cube's edges: nothing in the cone to match
    assert all(crossing_count(v, s.faces) == 0 for v in s.vertices(TIMES))
    plain = morph.Sequence([cube.mesh, cone.mesh, hexagon], [cube.axis, cone.axis, hexagon_axis],
                           grid=Grid(16, 32, 4), correspond="none")
    assert np.ptp(plain.vertices(0.25)[inside, 2]) > 1e-3


def oblique_cone(dx, dy):
    """shapes.cone with its apex moved off the axis by (dx, dy): a smooth apex, a conic point
    on no sharp edge."""
    shape = shapes.cone(sections=64)
    vertices = shape.mesh.vertices.copy()
    vertices[np.argmax(vertices[:, 2]), :2] += (dx, dy)
    return trimesh.Trimesh(vertices, shape.mesh.faces, process=False), shape.axis


@pytest.mark.filterwarnings("ignore::morph.errors.SamplingWarning")  # the coarse grid, on the side
def test_conic_points_off_the_axis_are_matched_and_share_a_grid_vertex():
    """Two cones whose apices lie off the axis at other places: the apices are paired
    automatically, lie on one grid vertex in both, and the tip travels sharp (at every time
    the in-between's highest point, halfway the midpoint of the two); with correspondence
    off the tip is blunted."""
    (a, axis_a), (b, axis_b) = oblique_cone(0.4, 0.0), oblique_cone(0.3, 0.15)
    m = morph.Morph(a, b, axis_a, axis_b, grid=Grid(16, 32, 4))
    conics = [p for p in m.correspondence.pairs if p[0] == "conic"]
    assert len(conics) == 1
    vertex = m.grid.ring_vertex(*conics[0][3])
    apex_a, apex_b = a.vertices[np.argmax(a.vertices[:, 2])], b.vertices[np.argmax(b.vertices[:, 2])]
    np.testing.assert_allclose(m.source.vertices[vertex], apex_a, atol=1e-12)
    np.testing.assert_allclose(m.target.vertices[vertex], apex_b, atol=1e-12)
    np.testing.assert_allclose(m.vertices(0.5)[vertex], 0.5 * (apex_a + apex_b), atol=1e-9)
    for t in (0.25, 0.5, 0.75):
        assert m.vertices(t)[:, 2].max() == pytest.approx(2.0, abs=1e-9)
    plain = morph.Morph(a, b, axis_a, axis_b, grid=Grid(16, 32, 4), correspond="none")
    assert plain.vertices(0.5)[:, 2].max() < 2.0 - 1e-2
    # Turned too far around the axis to be the same point: left to vanish and appear.
    far, far_axis = oblique_cone(0.25, 0.3)
    assert not [p for p in morph.Morph(a, far, axis_a, far_axis, grid=Grid(16, 32, 4)).correspondence.pairs
                if p[0] == "conic"]


def _in_order(knots):
    """Whether knots ``[(grid angle, angle), ...]`` keep their order around the axis: angles
    increasing with the grid angles, once around the circle."""
    if len(knots) < 2:
        return True
    theta = np.array([a for _, a in sorted(knots)])
    steps = np.mod(np.diff(np.concatenate([theta, theta[:1]])), 2.0 * np.pi)
    return bool(np.all(steps > 0.0) and abs(steps.sum() - 2.0 * np.pi) < 1e-9)


def test_a_knot_keeps_the_order_where_it_falls_between_its_neighbours():
    """The incremental test placing knots uses is the whole order's, knot after knot."""
    from morph.correspondence import _keeps_order

    rng = np.random.default_rng(11)
    agreed = 0
    for _ in range(300):
        knots, count = [], int(rng.integers(0, 6))
        start = rng.uniform(0.0, 2.0 * np.pi)
        for column, theta in zip(sorted(rng.choice(64, count, replace=False)),
                                 start + np.sort(rng.uniform(0.0, 2.0 * np.pi, count))):
            knots.append((int(column), float(np.mod(theta, 2.0 * np.pi))))
        assert _in_order(knots)
        free = sorted(set(range(64)) - {c for c, _ in knots})
        column, theta = int(rng.choice(free)), float(rng.uniform(0.0, 2.0 * np.pi))
        assert _keeps_order(sorted(knots), column, theta) == _in_order(knots + [(column, theta)])
        agreed += _keeps_order(sorted(knots), column, theta)
    assert 30 < agreed < 270  # both answers were asked for


def slanted_prism(radius, top=0.3, bottom=0.0):
    """:func:`morph.shapes.slanted_prism` as ``(mesh, axis)``."""
    shape = shapes.slanted_prism(radius, top, bottom)
    return shape.mesh, shape.axis


def slanted_distance(points, radius, top, bottom, sides=8):
    """Distance of ``points`` from the surface of :func:`slanted_prism` (exact on its faces'
    planes, the largest of the signed distances to them)."""
    phi = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    normals = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    side = (points[:, :2] @ normals.T - radius * np.cos(np.pi / sides)).max(axis=1)
    up = (points[:, 2] - 1.0 - top * points[:, 0]) / np.hypot(1.0, top)
    down = (-1.0 + bottom * points[:, 1] - points[:, 2]) / np.hypot(1.0, bottom)
    return np.abs(np.maximum(side, np.maximum(up, down)))


@pytest.mark.parametrize("bottom", [0.0, 0.3])
@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(32, 64, 8)])
def test_a_slanted_rim_crossing_onto_a_cap_moves_the_caps_start_and_morphs_exactly(grid, bottom):
    """Slanted tops (and bottoms) whose rims cross from the cylinder onto a cap: the cap's
    half-lines start short of each rim, which then lies wholly on the cap and is matched; in
    between, the prism of interpolated radius with the same slanted faces."""
    source, target = slanted_prism(1.0, bottom=bottom), slanted_prism(0.6, bottom=bottom)
    m = morph.Morph(*source[:1], *target[:1], source[1], target[1], grid=grid)
    c = m.correspondence
    assert [p[0] for p in c.pairs].count("rim") == 2 and not c.dropped
    for warp in c.warps.values():
        assert warp.sections[-1] < 1.0 and (warp.sections[0] > 0.0) == (bottom > 0.0)
    for t in (0.25, 0.5, 0.75):
        v = m.vertices(t)
        diagonal = float(np.linalg.norm(np.ptp(v, axis=0)))
        radius = (1.0 - t) * 1.0 + t * 0.6
        on = slanted_distance(np.concatenate([v, v[m.faces].mean(axis=1)]), radius, 0.3, bottom)
        assert on.max() <= 1e-9 * diagonal
    report = morph.check(m, TIMES)
    assert report.ok
    plain = morph.Morph(*source[:1], *target[:1], source[1], target[1], grid=grid, correspond="none")
    v = plain.vertices(0.5)
    assert slanted_distance(np.concatenate([v, v[plain.faces].mean(axis=1)]), 0.8, 0.3, bottom).max() > 1e-3


def kinked_prism(scale=1.0):
    """:func:`morph.shapes.kinked_prism` as ``(mesh, axis)``."""
    shape = shapes.kinked_prism(scale)
    return shape.mesh, shape.axis


@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(32, 64, 8)])
def test_a_rim_not_square_to_the_axis_tilts_its_rings_half_lines_and_morphs_exactly(grid, monkeypatch):
    """A kink of the sides along a slanted loop on the cylinder: its ring's half-lines (and
    those of the rings beside it) are tilted, angle by angle, through it, so that it is one
    ring in both objects and the in-betweens are the prism scaled between the two."""
    (source, axis), (target, target_axis) = kinked_prism(), kinked_prism(0.75)
    m = morph.Morph(source, target, axis, target_axis, grid=grid, features=True)
    assert [p[0] for p in m.correspondence.pairs].count("rim") == 3
    k, n = grid.cap_rings, grid.sections
    for warp in m.correspondence.warps.values():
        side = warp.alpha[1:-1].reshape(grid.rings, grid.angles)[k:k + n]
        assert np.any(side < 0.5 * np.pi - 0.1) and np.any(side > 0.5 * np.pi + 0.1)
    for t in (0.25, 0.5, 0.75):
        v = m.vertices(t)
        ideal, _ = kinked_prism(1.0 - 0.25 * t)
        points = np.concatenate([v, v[m.faces].mean(axis=1)])
        diagonal = float(np.linalg.norm(np.ptp(v, axis=0)))
        assert SurfaceBVH(ideal.vertices, ideal.faces).distances(points).max() <= 1e-9 * diagonal
    assert morph.check(m, TIMES).ok
    monkeypatch.setattr(correspondence, "TILT_RINGS", np.inf)  # the ring square to the axis, at its mean place
    square = morph.Morph(source, target, axis, target_axis, grid=Grid(7, 16, 3), features=True)
    v = square.vertices(0.5)
    ideal, _ = kinked_prism(0.875)
    assert SurfaceBVH(ideal.vertices, ideal.faces).distances(v[square.faces].mean(axis=1)).max() > 1e-4


def test_tilted_half_lines_are_the_same_on_the_host_and_in_the_kernels():
    """Each sampled vertex of a warp with tilted cylinder half-lines lies on its half-line as
    ``morph.sampling.half_lines`` builds it, at the distance the kernel found."""
    from morph.sampling import half_lines

    (source, axis), (target, target_axis) = kinked_prism(), kinked_prism(0.75)
    grid = Grid(16, 32, 4)
    warp = correspond(source, axis, morph.detect_features(source), target, target_axis,
                      morph.detect_features(target), grid).warps["source"]
    s = morph.sample(source, axis, grid, warp=warp, through="rays")
    origins, directions = half_lines(s.axis_points, s.axis_frames, grid, warp=warp)
    tilted = np.abs(directions @ np.array([0.0, 0.0, 1.0])) > 0.1
    assert tilted[1 + grid.cap_rings * grid.angles:-1 - grid.cap_rings * grid.angles].any()
    np.testing.assert_allclose(origins + s.distance[:, None] * directions, s.vertices, rtol=0, atol=1e-12)


def test_a_flat_top_into_a_slanted_one_keeps_both_rims_matched():
    """A flat top beyond the axis' end (on the cap) and a slanted one crossing onto it (its
    cap's start moved): both rims on the end cap, matched, and the morph valid."""
    flat, slanted = shapes.slanted_prism(1.0, top=0.0), shapes.slanted_prism(0.6, top=0.3)
    m = morph.Morph(flat.mesh, slanted.mesh, flat.axis, slanted.axis, grid=Grid(16, 32, 4), features=True)
    c = m.correspondence
    assert [p[0] for p in c.pairs].count("rim") == 2 and not c.dropped
    assert c.warps["source"].sections[-1] == 1.0 and c.warps["target"].sections[-1] < 1.0
    assert morph.check(m, TIMES).ok


def test_objects_sampled_through_the_flow_are_not_warped_by_matched_features():
    """The voxel quadrupeds read as CAD-like: matched, their warps kept both samplings on
    rays (a warp places half-lines), and their legs came out as blades. Objects the flow
    samples are matched by their tips instead (registration)."""
    short, tall = shapes.quadruped(), shapes.quadruped(legs=18, neck=12)
    grid = Grid(32, 64, 8)
    assert morph.sampling.would_flow(short.mesh, short.axis, grid)
    assert not morph.sampling.would_flow(shapes.box().mesh, shapes.box().axis, grid)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.MorphWarning)
        m = Morph(short.mesh, tall.mesh, short.axis, tall.axis, grid=grid)
        assert m.source.through == m.target.through == "flow" and m.correspondence is None
        with pytest.raises(morph.InputError, match="object 0 is sampled through the flow"):
            Morph(short.mesh, tall.mesh, short.axis, tall.axis, grid=grid, correspond=[(0, 0)])
        rays = Morph(short.mesh, tall.mesh, short.axis, tall.axis, grid=grid, through="rays", hit="last",
                     on_miss="fill")
    assert rays.correspondence is not None and rays.source.through == "rays"
