"""Sampling through the flow (morph.flow): objects that are not star-shaped around their axis."""

import numpy as np
import pytest
import trimesh

import morph
from morph import flow, shapes
from morph.grid import Grid

GRID = Grid(32, 64, 8)


def _diagonal(mesh):
    return float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))


def test_flowed_points_lie_on_the_input_triangles_they_name():
    shape = shapes.mushroom()
    s = morph.sample(shape.mesh, shape.axis, Grid(16, 32, 4), through="flow")
    assert s.through == "flow" and s.flow.steps >= 1
    corners = shape.mesh.vertices[shape.mesh.faces[s.face_index]]
    np.testing.assert_allclose(s.vertices, np.einsum("kc,kcd->kd", s.barycentric, corners),
                               rtol=0, atol=1e-12 * _diagonal(shape.mesh))
    assert s.barycentric.min() >= -1e-12
    np.testing.assert_allclose(s.barycentric.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("make", [shapes.mushroom, shapes.elbow])
def test_the_flow_reaches_what_rays_hide(make):
    shape = make()
    rays = morph.sample(shape.mesh, shape.axis, GRID, through="rays", hit="last").report
    flowed = morph.sample(shape.mesh, shape.axis, GRID, through="flow").report
    assert rays.multi_hits > 0
    assert flowed.reached_area > max(rays.reached_area + 0.05, 0.9)
    assert flowed.fidelity.hausdorff < 0.75 * rays.fidelity.hausdorff


def test_auto_flows_only_an_object_that_rays_do_not_see_whole():
    ball = shapes.sphere()
    kept = morph.sample(ball.mesh, ball.axis, GRID)
    assert kept.through == "rays" and kept.flow_refused == "" and kept.flow is None
    shape = shapes.mushroom()
    flowed = morph.sample(shape.mesh, shape.axis, GRID)
    assert flowed.through == "flow"
    assert flowed.report.through == "flow" and flowed.report.flow_steps == flowed.flow.steps
    assert ("sampled through", f"flow ({flowed.flow.steps} steps, {flowed.report.flow_seconds:.2f} s)") in \
        flowed.report.rows()
    assert "multi-hit" not in " ".join(flowed.report.problems)


def _torus():
    mesh = trimesh.creation.torus(1.0, 0.45, major_sections=48, minor_sections=24)
    return mesh, [[1.0, -0.05, 0.0], [1.0, 0.05, 0.0]]


def test_a_torus_cannot_be_flowed_and_auto_says_why():
    mesh, axis = _torus()
    with pytest.raises(morph.SamplingError, match="genus 1"):
        morph.sample(mesh, axis, Grid(8, 16, 3), through="flow")
    kept = morph.sample(mesh, axis, Grid(8, 16, 3), on_miss="fill")
    assert kept.through == "rays" and "genus 1" in kept.flow_refused
    assert "genus 1" in dict(kept.report.rows())["sampled through"]


def test_an_open_mesh_is_closed_for_the_flow_only():
    shape = shapes.mushroom()
    mesh = shape.mesh.copy()
    top = np.argsort(mesh.triangles_center[:, 2])[-1:]  # a face on the cap's top: one hole
    mesh.update_faces(np.setdiff1d(np.arange(len(mesh.faces)), top))
    s = morph.sample(mesh, shape.axis, Grid(16, 32, 4), through="flow")
    assert s.flow.holes == 1
    assert s.face_index.max() < len(mesh.faces)
    corners = mesh.vertices[mesh.faces[s.face_index]]
    np.testing.assert_allclose(s.vertices, np.einsum("kc,kcd->kd", s.barycentric, corners), rtol=0,
                               atol=1e-12 * _diagonal(mesh))


def _two_tetrahedra():
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    other = -tet[1:]  # shares vertex 0 (the origin) only
    vertices = np.concatenate([tet, other])
    faces2 = np.where(faces == 0, 0, faces + 3)
    return vertices, np.concatenate([faces, faces2[:, [0, 2, 1]]])


def test_a_pinch_is_split_and_two_parts_are_refused():
    vertices, faces = _two_tetrahedra()
    split, source = flow.fan_faces(faces)
    assert len(source) == len(vertices) + 1
    np.testing.assert_array_equal(source[split], faces)
    assert "2 separate parts" in flow.obstacle(trimesh.Trimesh(vertices, faces, process=False))


def test_mean_value_coordinates_reproduce_points_inside():
    shape = shapes.elbow()
    points = shape.axis.points
    weights = flow.mean_value_weights(points, shape.mesh.vertices, shape.mesh.faces)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(weights @ shape.mesh.vertices, points, atol=1e-9 * _diagonal(shape.mesh))


def test_a_flow_out_of_steps_says_what_it_reached():
    shape = shapes.mushroom()  # needs several steps
    with pytest.raises(morph.SamplingError, match=r"in 1 steps \(the lattice still folds \d+ faces"):
        flow.sample_hits(shape.mesh, shape.axis, GRID, max_steps=1)


def test_the_cartogram_moves_points_to_equal_area_without_folding():
    grid = Grid(8, 16, 3)
    rows, cols = flow.density_shape(grid)
    density = np.ones((rows, cols))
    density[: rows // 3] = 20.0  # the start pole's third holds most of the area
    u, v = flow.grid_lattice(grid)
    moved_u, moved_v, steps = flow.equalized(density, u, v, (grid.rings + 1, grid.angles))
    assert steps > 0
    ring_u = moved_u[1:-1].reshape(grid.rings, grid.angles)
    # More rings go where the area is, and rings stay in order (no fold).
    assert np.all(np.diff(ring_u.mean(axis=1)) > 0)
    extent = (grid.rings + 1) / 3
    assert (ring_u.mean(axis=1) < extent).sum() > grid.rings * 0.6


def _bilinear_reference(field, p, extent):
    """numpy's bilinear reading of cell-centred ``field (rows, cols, 2)`` at lattice points
    ``p (K, 2)``, rows clamped, columns periodic."""
    rows, cols = field.shape[:2]
    x = np.clip(p[:, 0] * rows / extent[0] - 0.5, 0.0, rows - 1)
    i = np.minimum(x.astype(np.int64), rows - 2)
    fx = (x - i)[:, None]
    y = p[:, 1] * cols / extent[1] - 0.5
    j0 = np.floor(y).astype(np.int64) % cols
    fy = (y - np.floor(y))[:, None]
    j1 = (j0 + 1) % cols
    return ((1 - fx) * (1 - fy) * field[i, j0] + (1 - fx) * fy * field[i, j1] + fx * (1 - fy) * field[i + 1, j0]
            + fx * fy * field[i + 1, j1])


def _advected_reference(diffusion, p, start, stop, extent):
    """The cartogram's adaptive Heun steps in numpy, step for step as :func:`flow._advected`
    takes them in one kernel."""
    sign = 1.0 if stop > start else -1.0
    t, dt, p, steps = start, abs(stop - start) / 8.0, p.copy(), 0
    slope = sign * _bilinear_reference(diffusion.velocity(t), p, extent)
    while sign * (stop - t) > 0.0:
        dt = min(dt, sign * (stop - t))
        ahead = diffusion.velocity(t + sign * dt)
        corrected = sign * _bilinear_reference(ahead, p + dt * slope, extent)
        gap = 0.5 * dt * float(np.sqrt(np.max(np.sum((corrected - slope) ** 2, axis=1))))
        if gap > flow.CARTOGRAM_TOLERANCE and dt > 1e-9 * diffusion.end:
            dt *= max(0.9 * np.sqrt(flow.CARTOGRAM_TOLERANCE / gap), 0.2)
            continue
        p = p + 0.5 * dt * (slope + corrected)
        p[:, 0] = np.clip(p[:, 0], 0.0, extent[0])
        p[:, 1] = np.mod(p[:, 1], extent[1])
        scale = (t + sign * dt) / t if t > 0.0 else 1.0
        t += sign * dt
        steps += 1
        dt *= scale * min(0.9 * np.sqrt(flow.CARTOGRAM_TOLERANCE / max(gap, 1e-12)), flow.CARTOGRAM_GROWTH)
        slope = sign * _bilinear_reference(ahead, p, extent)
    return p, steps


def test_the_cartogram_kernels_step_as_numpy_does():
    """One kernel a Heun step (the Euler end's velocity, the gap, the moved point wrapped
    across the seam and clamped at the poles, the next velocity) moves the points as the
    same steps in numpy do, and reads the field as numpy does, past the seam included."""
    grid = Grid(8, 16, 3)
    extent = (grid.rings + 1, grid.angles)
    rng = np.random.default_rng(5)
    density = rng.random(flow.density_shape(grid)) ** 4 + 0.05
    diffusion = flow._Diffusion(density, extent)
    points = np.column_stack([rng.uniform(0.0, extent[0], 300), rng.uniform(0.0, extent[1], 300)])
    points[:5] = [[0.0, 0.0], [extent[0], extent[1] - 1e-9], [0.3, 15.9], [extent[0] - 0.2, 0.01], [5.0, 0.2]]
    field = diffusion.velocity(3.0)
    turns = (np.arange(len(points)) % 3 - 1.0)[:, None]  # a turn back, none, a turn on
    past = points + [0.0, extent[1]] * turns
    np.testing.assert_allclose(flow._bilinear(field, past, extent, sign=-1.0),
                               -_bilinear_reference(field, points, extent), rtol=0, atol=1e-12)
    moved, steps = flow._advected(diffusion, points, diffusion.end, flow.CARTOGRAM_BLUR, extent)
    expected, expected_steps = _advected_reference(diffusion, points, diffusion.end, flow.CARTOGRAM_BLUR, extent)
    assert steps == expected_steps > 3
    np.testing.assert_allclose(moved, expected, rtol=0, atol=1e-9)
    assert np.all((moved[:, 0] >= 0) & (moved[:, 0] <= extent[0]) & (moved[:, 1] >= 0) & (moved[:, 1] < extent[1]))
    assert np.abs(moved - points).max() > 0.5  # the density's peaks moved them


def test_bad_through_values_are_refused():
    ball = shapes.sphere()
    with pytest.raises(morph.InputError, match="through must be"):
        morph.sample(ball.mesh, ball.axis, Grid(4, 8, 2), through="flows")
    with pytest.raises(morph.InputError, match="through must be"):
        morph.Morph(ball.mesh, ball.mesh, ball.axis, ball.axis, grid=Grid(4, 8, 2), through="ray")


def test_morph_info_says_how_it_sampled(tmp_path, capsys):
    from morph.cli import main

    shape = shapes.mushroom()
    path = tmp_path / "mushroom.obj"
    shape.mesh.export(path)
    axis = tmp_path / "axis.json"
    shape.axis.save(axis)
    assert main(["info", str(path), "--axis", str(axis), "--sections", "16", "--angles", "32", "--cap-rings", "4",
                 "--through", "flow", "--quiet"]) == 0
    rows = capsys.readouterr().out
    assert "sampled through" in rows and "flow (" in rows


def test_the_warning_says_why_an_object_rays_do_not_see_was_not_flowed(shared_mesh):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", morph.MorphWarning)
        m = morph.Morph(shared_mesh("spot.obj"), shared_mesh("teapot.obj"), grid=Grid(16, 32, 4))
    assert m.reports["source"].through == "flow" and m.reports["target"].through == "rays"
    said = {str(w.message).split(":")[0]: str(w.message) for w in caught if issubclass(w.category, morph.SamplingWarning)}
    teapot = said["target (teapot.obj)"]
    assert "4 separate parts" in teapot and "one axis samples one surface" in teapot
    assert "join them into one closed surface" in teapot
    assert "fit_axis" not in teapot  # no axis brings the other parts in
    assert "features=True" not in said.get("source (spot.obj)", "")  # no features advice where it flowed


def test_collapsed_faces_are_those_below_floating_point_on_the_sphere():
    sphere = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1e-9, 0.0, 1.0], [0.0, 1e-9, 1.0]])
    faces = np.array([[1, 2, 0], [0, 3, 4]])
    assert flow.collapsed_faces(sphere, faces).tolist() == [False, True]


def test_a_thin_tail_the_flow_collapses_is_reported_not_a_failure(shared_mesh, monkeypatch):
    """The cow's tail is a long thin tube: the conformal flow shrinks it below floating point
    before the rest is star-shaped. Where its lattice is kept as the flow left it (no
    area-balanced layout), its triangles' turns are rounding, not folds: the cow is sampled
    through the flow, every vertex on the input, and the report and the warning say how much
    of the surface collapsed."""
    import warnings

    from morph.search import SurfaceBVH

    monkeypatch.setattr(flow, "LAYOUT_CONTRAST", np.inf)
    cow = morph.io.load_mesh(shared_mesh("cow.obj"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", morph.MorphWarning)
        m = morph.Morph(cow, shapes.elbow().mesh, grid=Grid(32, 64, 8), through="flow")
    report, s = m.reports["source"], m.samplings[0]
    assert report.through == "flow" and 0.005 < report.flow_collapsed < 0.1 and report.flow_layout_rounds == 0
    assert "of the surface collapsed" in dict(report.rows())["sampled through"]
    assert SurfaceBVH(cow.vertices, cow.faces).distances(s.vertices).max() <= 1e-9 * _diagonal(cow)
    said = [str(w.message) for w in caught if "the flow collapsed thin parts" in str(w.message)]
    assert len(said) == 1 and said[0].startswith("source")
    # At 32 x 64 much more than the tail is missed: the warning says a finer grid helps there.
    assert 1.0 - report.reached_area > report.flow_collapsed + 0.01 and "needs a finer grid" in said[0]


def test_the_lattice_is_laid_out_for_area_where_the_flow_collapsed_a_tail(shared_mesh, monkeypatch):
    """By default the cow's lattice, whose tail and legs the flow shrank to 1e-22 of their
    share of the sphere, is laid out again for area: nothing is collapsed, the report says
    so, every vertex is on the input, and much more of the cow is reached, much closer, than
    with the flow's own lattice on the same grid."""
    from morph.search import SurfaceBVH

    cow = morph.io.load_mesh(shared_mesh("cow.obj"))
    axis = morph.fit_axis(cow)
    laid_out = morph.sample(cow, axis, Grid(32, 64, 8), through="flow")
    report = laid_out.report
    assert report.flow_layout_rounds > 0 and report.flow_collapsed == 0.0
    assert "lattice laid out for area" in dict(report.rows())["sampled through"]
    # Its tail, now sampled, lies in its rump, where the input's own triangles cross: the
    # report counts those beside the sampling's.
    own = morph.report.crossing_count(np.asarray(cow.vertices, dtype=np.float64), np.asarray(cow.faces))
    assert report.self_intersections > 0 and report.input_self_intersections == own > 0
    assert f"the input itself has {own}" in "; ".join(report.problems)
    # Nearly all the sampling's crossing pairs, and most of its flipped faces, lie there
    # (its tail's root, the cow's rear tenth along x); the warning's advice says so.
    assert report.self_intersections_at_input_crossings >= 0.9 * report.self_intersections
    assert report.flipped_faces > report.flipped_at_input_crossings >= 0.5 * report.flipped_faces
    lo, hi = np.reshape(report.input_crossings_box, (2, 3))
    assert 0.0 <= lo[0] < hi[0] <= 0.15 and np.all(lo <= hi)
    near = morph.report.InputCrossings(cow).near(laid_out.vertices, laid_out.faces)
    assert 0 < near.mean() < 0.2
    share = (laid_out.vertices[laid_out.faces[near]].mean(axis=1) - cow.bounds[0]) / np.ptp(cow.bounds, axis=0)
    assert share[:, 0].max() < 0.25  # none of them at its head
    advice = morph.api.unfaithful_advice(laid_out)
    assert f"its input crosses itself ({own} pairs of its triangles" in advice and "part the crossing" in advice
    assert SurfaceBVH(cow.vertices, cow.faces).distances(laid_out.vertices).max() <= 1e-9 * _diagonal(cow)
    monkeypatch.setattr(flow, "LAYOUT_CONTRAST", np.inf)
    flow._LAST_PREPARED.clear()
    kept = morph.sample(cow, axis, Grid(32, 64, 8), through="flow").report
    assert kept.flow_layout_rounds == 0 and kept.flow_collapsed > 0.005
    assert report.reached_area > kept.reached_area + 0.05
    assert report.fidelity.hausdorff < 0.5 * kept.fidelity.hausdorff


def test_sample_with_defaults_flows_an_object_whose_rays_it_would_refuse(shared_mesh):
    """The cow's surface crosses itself where its tail meets its rump: around its fitted axis
    some half-lines meet it entering first, which the rays refuse. Its half-lines cross the
    surface more than once, so the default ``through="auto"`` samples it through the flow
    before the rays' checks could refuse it."""
    cow = morph.io.load_mesh(shared_mesh("cow.obj"))
    axis = morph.fit_axis(cow)
    with pytest.raises(morph.SamplingError, match="entering it"):
        morph.sample(cow, axis, Grid(32, 64, 8), through="rays")
    s = morph.sample(cow, axis, Grid(32, 64, 8))
    assert s.through == "flow" and s.flow.steps > 0 and s.flow_refused == ""


@pytest.mark.parametrize("make", [shapes.mushroom, shapes.elbow])
def test_the_flow_map_puts_each_sampled_point_back_on_its_own_grid_vertex(make):
    """FlowMap locates a point of the input through the flow: each sampled point, carried
    back from its grid vertex, is located at that vertex (the map and the sampling agree),
    but where the carried grid folds (a vertex inside a neighbour's cell on the sphere)."""
    shape = make()
    face, weights, _, flow_map, _ = flow.sample_hits(shape.mesh, shape.axis, GRID)
    points = np.einsum("kc,kcd->kd", weights, shape.mesh.vertices[shape.mesh.faces[face]])
    rho, theta, zone = flow_map.locate(points, zone=True)
    folds = GRID.faces[flow.reversed_faces(flow_map._net.vertices, GRID.faces)]
    clear = np.ones(GRID.vertex_count, dtype=bool)
    clear[folds.ravel()] = False
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(zone[clear], np.arange(GRID.vertex_count)[clear])
    inner = clear & (GRID.vertex_ring >= 0) & (GRID.vertex_ring < GRID.rings)  # the poles have no angle
    np.testing.assert_allclose(rho[inner], GRID.vertex_ring[inner], atol=1e-6)
    gap = np.abs(theta[inner] * GRID.angles / (2 * np.pi) - GRID.vertex_angle[inner])
    assert np.minimum(gap, GRID.angles - gap).max() < 1e-6


@pytest.mark.parametrize("make, through", [(shapes.bracket, "flow"), (lambda: shapes.mushroom(rounded=False), "auto")])
def test_sharp_edges_are_followed_through_the_flow(make, through):
    """A machined bracket and a mushroom with sharp rims: sampled through the flow with
    features, the sampled mesh runs along their sharp edges (rays reach only part of them,
    a flow without features none), every vertex still on the input."""
    from feature_checks import chain_coverage

    from morph.search import SurfaceBVH

    shape = make()
    features = morph.detect_features(shape.mesh)
    grid, tol = Grid(32, 64, 8), 1e-6 * _diagonal(shape.mesh)
    adjusted = morph.sample(shape.mesh, shape.axis, grid, features=features, through=through)
    assert adjusted.through == "flow" and adjusted.adjustment.moved.any()
    plain = morph.sample(shape.mesh, shape.axis, grid, through="flow")
    rays = morph.sample(shape.mesh, shape.axis, grid, features=features, through="rays", on_miss="fill")
    covered = chain_coverage(adjusted, features, tol).mean()
    assert covered > 0.8 and chain_coverage(plain, features, tol).mean() < 0.1
    assert covered >= chain_coverage(rays, features, tol).mean() - 0.01
    assert adjusted.report.fidelity.hausdorff <= plain.report.fidelity.hausdorff + 1e-9
    assert SurfaceBVH(shape.mesh.vertices, shape.mesh.faces).distances(adjusted.vertices).max() <= 1e-9 * _diagonal(shape.mesh)


def test_a_quad_folded_across_its_usual_diagonal_is_split_the_other_way():
    """Where a grid quad spans much of a leg's girth its usual split gives a face facing
    against the input; the other split, where it gives none, is taken instead."""
    from morph.report import against_input, facing_against

    shape, grid = shapes.quadruped(), Grid(48, 96, 12)
    s = morph.sample(shape.mesh, shape.axis, grid, through="flow")
    turned = np.flatnonzero(s.diagonals == 2)
    assert len(turned) > 0 and set(np.unique(s.diagonals)) <= {0, 2}
    usual = grid.faces[np.concatenate([2 * turned, 2 * turned + 1])]
    assert facing_against(shape.mesh, s.vertices, usual, s.face_index).reshape(2, -1).any(axis=0).all()
    assert not against_input(s)[np.concatenate([2 * turned, 2 * turned + 1])].any()
    assert against_input(s).sum() < facing_against(shape.mesh, s.vertices, grid.faces, s.face_index).sum()
    np.testing.assert_array_equal(s.faces, grid.triangulate(s.diagonals))


def test_equal_area_that_flips_faces_gives_way_to_the_relaxed_spread():
    """The elbow's equal-area spread folds quads at its inner corner; the spread of its
    density to the power RELAXED_EXPONENTS[0] flips none and reaches as much: it is kept,
    and the sampling and its report say so."""
    shape, grid = shapes.elbow(), Grid(48, 96, 12)
    s = morph.sample(shape.mesh, shape.axis, grid, through="flow")
    first = flow.RELAXED_EXPONENTS[0]
    assert s.flow.exponent == first and s.report.flipped_faces == 0
    assert f"grid spread to density^{first:g}" in dict(s.report.rows())["sampled through"]
    state = flow.flowed(shape.mesh, shape.axis, grid)
    assert flow._spread(shape.mesh, state, grid, None, 1.0).flipped > 0


def test_a_relaxed_spread_that_reaches_less_of_the_surface_gives_way_to_a_milder_one():
    """On a coarse grid the quadruped's legs need more than the most relaxed spread gives
    them: it flips fewer faces than equal area but reaches less of the surface, so the next
    one is tried, and kept, as it flips fewer and reaches as much."""
    shape, grid = shapes.quadruped(), Grid(48, 96, 12)
    s = morph.sample(shape.mesh, shape.axis, grid, through="flow")
    assert s.flow.exponent == flow.RELAXED_EXPONENTS[1]
    state = flow.flowed(shape.mesh, shape.axis, grid)
    equal, most, kept = (flow._spread(shape.mesh, state, grid, None, e) for e in (1.0, *flow.RELAXED_EXPONENTS[:2]))
    reach = [flow._reached(shape.mesh, x) for x in (equal, most, kept)]
    assert most.flipped < equal.flipped and reach[1] < reach[0] - flow.RELAXED_REACH
    assert kept.flipped < equal.flipped and reach[2] >= reach[0] - flow.RELAXED_REACH


def test_a_pole_moves_to_the_middle_of_a_first_ring_that_drifted_off_it():
    """The cartograms carry the rings, not the poles: a first ring drifted to one side of its
    pole winds the pole's fan over it. Moved to the middle of its ring (seen from the
    sphere's centre), the pole's fan turns the right way round."""
    grid = Grid(6, 12, 2)
    u, v = flow.grid_lattice(grid)
    m = grid.angles
    sphere = flow.lift(u, v, grid.rings, grid.angles)
    ring = slice(1, 1 + m)
    sphere[ring] += [1.5 * np.linalg.norm(sphere[1, :2]), 0.0, 0.0]  # pushed past its pole along x
    sphere[ring] /= np.linalg.norm(sphere[ring], axis=1, keepdims=True)
    u, v = flow.unlift(sphere, grid.rings, grid.angles)
    fan = grid.faces[2 * grid.quad_count:][:m]  # the start pole's fan
    assert flow.reversed_faces(sphere, fan).any()
    cu, cv = flow._centred_poles(u, v, grid)
    centred = flow.lift(cu, cv, grid.rings, grid.angles)
    assert not flow.reversed_faces(centred, fan).any()
    np.testing.assert_allclose(centred[0], sphere[ring].mean(axis=0) / np.linalg.norm(sphere[ring].mean(axis=0)),
                               atol=1e-12)
    np.testing.assert_array_equal(cu[1:-1], u[1:-1])  # only the poles move


def test_rings_that_cross_near_a_pole_are_spread_again_to_nest_around_it():
    """A cartogram can draw two of the rings nearest a pole across each other, where its
    cells are smallest: their faces fold on the sphere. Those rings are spread again along
    the great circles from the pole to the first ring beyond the fold, nested in order; a
    lattice that does not fold there is left to the bit."""
    grid = Grid(6, 12, 4)
    u, v = flow.grid_lattice(grid)
    m = grid.angles
    plain = flow._untangled_poles(u, v, grid)
    np.testing.assert_array_equal(plain[0], u)
    np.testing.assert_array_equal(plain[1], v)
    folded = u.copy()
    end = grid.vertex_count - 1
    second, first = slice(end - 2 * m, end - m), slice(end - m, end)  # the end pole's two nearest rings
    folded[second], folded[first] = u[first], u[second]
    assert flow.reversed_faces(flow.lift(folded, v, grid.rings, m), grid.faces).sum() > 0
    fu, fv = flow._untangled_poles(folded, v, grid)
    assert not flow.reversed_faces(flow.lift(fu, fv, grid.rings, m), grid.faces).any()
    np.testing.assert_array_equal(fu[:end - 2 * m], folded[:end - 2 * m])  # only the folded rings move
    # Nested evenly between the pole and the first ring beyond the fold (two rings away from it).
    np.testing.assert_allclose(fu[first], folded[end] - (folded[end] - folded[end - 3 * m]) / 3.0, atol=1e-9)
    np.testing.assert_allclose(fu[second], folded[end] - 2.0 * (folded[end] - folded[end - 3 * m]) / 3.0, atol=1e-9)


def open_ball():
    """An icosphere with its top (above z = 0.8) cut off: one hole, around the end of a vertical axis."""
    ball = trimesh.creation.icosphere(subdivisions=3)
    return trimesh.Trimesh(ball.vertices, ball.faces[ball.triangles_center[:, 2] < 0.8], process=True)


def test_grid_vertices_are_pushed_off_a_closed_hole_rather_than_crowded_onto_its_rim():
    """The fan that closes a hole holds no input, and the cartograms leave it a patch of the
    lattice: its grid vertices, each sent to the rim, came out as folded, crossed and
    degenerate triangles there. Pushed out of the hole instead (the disk around it mapped
    onto the ring outside its rim, in each direction from its centre), none lands on the
    fan and the ball with its top cut off samples with no such triangle."""
    from morph.search import SurfaceBVH

    mesh = open_ball()
    axis, grid = morph.Axis([[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]]), Grid(16, 32, 4)
    state = flow.flowed(mesh, axis, grid)
    spread = flow.spread_grid(mesh, state, grid)
    directions = flow.lift(spread.u, spread.v, grid.rings, grid.angles)
    face = SurfaceBVH(state.sphere, state.surface.faces).cast(np.zeros_like(directions), directions)
    assert state.surface.holes == 1 and np.all((face >= 0) & (face < state.surface.input_faces))
    report = morph.sample(mesh, axis, grid, through="flow").report
    assert (report.flipped_faces, report.self_intersections, report.degenerate_faces) == (0, 0, 0)
    share = np.linspace(0.0, flow.HOLE_PUSH, 201)
    pushed = flow._pushed_radius(share, flow.HOLE_PUSH)
    assert np.all(np.diff(pushed) > 0.0) and pushed[0] == 1.0 + flow.HOLE_CLEAR * flow.HOLE_BAND > 1.0
    np.testing.assert_allclose(flow._pushed_radius(np.array([1.0, flow.HOLE_PUSH]), flow.HOLE_PUSH),
                               [1.0 + flow.HOLE_BAND, flow.HOLE_PUSH], rtol=1e-15)


def test_a_long_hole_is_opened_from_a_slit_not_its_centre(monkeypatch):
    """A long slot cut across the top of a ball: pushed out from the hole's centre, its two
    ends' grid vertices crowd onto the rim's far arcs and the sampling flips and crosses
    faces there; pushed from the nearest point of the slot's slit, none, and no grid vertex
    lands on the fan."""
    from morph.search import SurfaceBVH

    ball = trimesh.creation.icosphere(subdivisions=4)
    centres = ball.triangles_center
    mesh = trimesh.Trimesh(ball.vertices, ball.faces[~((centres[:, 2] > 0.55) & (np.abs(centres[:, 1]) < 0.22))],
                           process=True)
    axis, grid = morph.Axis([[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]]), Grid(32, 64, 8)
    state = flow.flowed(mesh, axis, grid)
    u, v = flow._carried_net(mesh, state, grid, None, 1.0)[:2]  # pushed, before any vertex is searched
    directions = flow.lift(u, v, grid.rings, grid.angles)
    face = SurfaceBVH(state.sphere, state.surface.faces).cast(np.zeros_like(directions), directions)
    assert state.surface.holes == 1 and np.all((face >= 0) & (face < state.surface.input_faces))
    report = morph.sample(mesh, axis, grid, through="flow").report
    assert (report.flipped_faces, report.self_intersections, report.degenerate_faces) == (0, 0, 0)
    monkeypatch.setattr(flow, "HOLE_LONG", np.inf)  # every hole opened from its centre
    report = morph.sample(mesh, axis, grid, through="flow").report
    assert report.flipped_faces > 10 and report.self_intersections > 10


def test_through_the_flow_an_open_input_is_measured_with_its_holes_closed():
    """A ball with its top cut off: the sampled surface spans the hole (no surface on the
    input can), so its fidelity is taken to the input with the hole closed as the flow
    closes it, and the report says so; to the open input the span alone is far from it."""
    mesh = open_ball()
    s = morph.sample(mesh, [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], Grid(16, 32, 4), through="flow")
    report = s.report
    assert report.flow_holes == 1 and "its 1 hole closed" in dict(report.rows())["fidelity (/ diagonal)"]
    closed = flow.prepared(mesh)
    assert report.fidelity == morph.metrics.fidelity(s, (closed.vertices, closed.faces))
    assert report.fidelity.hausdorff < 0.03 < 0.1 < morph.metrics.fidelity(s, mesh).hausdorff


def test_a_fold_the_flow_keeps_is_laid_out_again_around_it():
    """A conformal flow keeps a sharp crease of the input folded in the lattice, step after
    step: its neighbourhood is laid out again on the sphere (its rim held), which unfolds
    it and leaves the rest of the lattice as it was."""
    grid = Grid(16, 32, 4)
    ball = trimesh.creation.icosphere(3)
    sphere = np.asarray(ball.vertices)
    neighbour = ball.vertex_neighbors[100][0]
    folded = sphere.copy()
    folded[100] = sphere[neighbour] + 0.6 * (sphere[neighbour] - sphere[100])  # past its neighbour
    folded[100] /= np.linalg.norm(folded[100])
    u, v = flow.unlift(folded, grid.rings, grid.angles)
    faces, none = np.asarray(ball.faces), np.zeros(len(ball.faces), dtype=bool)
    assert flow.reversed_faces(flow.lift(u, v, grid.rings, grid.angles), faces).sum() >= 2
    out = flow._unfolded(u, v, faces, none, grid)
    assert out is not None
    again = flow.lift(*out, grid.rings, grid.angles)
    assert not flow.reversed_faces(again, faces).any()
    moved = np.flatnonzero((out[0] != u) | (out[1] != v))
    assert 100 in moved and len(moved) < 0.05 * len(sphere)


def test_small_separate_parts_are_left_out_of_the_flow_and_said_to_be(shared_mesh):
    """Suzanne: a head with its eyes as separate parts (5.6% of the area), and two faces
    doubled back on each other. The head is flowed alone; the report's rows and the warning
    say what was left out, which counts as not reached; every point lies on the input."""
    import warnings

    from morph.search import SurfaceBVH

    suzanne = morph.io.load_mesh(shared_mesh("suzanne.obj"))
    assert suzanne.metadata["morph_dropped_doubled"] == 2
    grid = Grid(16, 32, 4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", morph.MorphWarning)
        m = morph.Morph(suzanne, shapes.elbow().mesh, grid=grid)
    report, s = m.reports["source"], m.samplings[0]
    assert report.through == "flow" and report.flow_parts_left == 2
    assert 0.05 < report.flow_share_left < 0.07 and report.reached_area < 1.0 - report.flow_share_left + 0.01
    assert "2 separate parts holding 5.6% of the surface left out" in dict(report.rows())["sampled through"]
    assert "2 degenerate or doubled faces dropped (2 doubled)" in dict(report.rows())["input"]
    assert SurfaceBVH(suzanne.vertices, suzanne.faces).distances(s.vertices).max() <= 1e-9 * _diagonal(suzanne)
    rays = morph.sample(suzanne, s.axis, grid, through="rays")
    assert report.fidelity.hausdorff < 0.5 * rays.report.fidelity.hausdorff
    said = [str(w.message) for w in caught if str(w.message).startswith("source")]
    assert len(said) == 1 and "only the largest was" in said[0]


def test_an_object_of_parts_of_like_size_is_not_flowed():
    """Two balls of one size: leaving either out would lose half the object."""
    a, b = trimesh.creation.icosphere(2), trimesh.creation.icosphere(2)
    b.apply_translation([3.0, 0.0, 0.0])
    both = trimesh.util.concatenate([a, b])
    assert "2 separate parts, the smaller ones 50% of its area" in flow.obstacle(both)


def test_vertices_of_faces_that_face_against_the_input_are_moved_off_them():
    """The quadruped's equal-area grid at 48 x 96, carried back, has chords facing against its
    legs where the grid does not fold on the sphere. Moving some of their vertices part of
    the way to a neighbour leaves fewer such faces, no more crossing triangles, no new fold
    on the sphere, and every vertex on the input; the vertices not moved keep their places."""
    from morph.report import crossing_count, facing_against
    from morph.search import SurfaceBVH

    shape, grid = shapes.quadruped(), Grid(48, 96, 12)
    state = flow.flowed(shape.mesh, shape.axis, grid)
    u, v, net, carrier, _ = flow._carried_net(shape.mesh, state, grid, None, 1.0)
    before = net.flipped().sum()
    points, crossed = net.points.copy(), crossing_count(net.points, net.faces)
    folded = flow.reversed_faces(net.sphere, grid.faces)
    assert before > 0
    out = flow._unflipped(net, carrier, None)
    assert out.moved.any() and out.flipped().sum() < before
    assert facing_against(shape.mesh, out.points, out.faces, out.face).sum() == out.flipped().sum()
    assert crossing_count(out.points, out.faces) <= crossed
    assert not (flow.reversed_faces(out.sphere, grid.faces) & ~folded).any()
    assert SurfaceBVH(shape.mesh.vertices, shape.mesh.faces).distances(out.points).max() <= 1e-9 * _diagonal(shape.mesh)
    np.testing.assert_array_equal(out.points[~out.moved], points[~out.moved])
    again_u, _ = out.lattice(u, v)
    assert np.array_equal(again_u[~out.moved], u[~out.moved]) and not np.array_equal(again_u, u)


def test_vertices_no_face_uses_are_left_out_of_the_flow():
    """Stray vertices (a file's unused points, or faces cut away from a mesh) have no row in
    the flow's Laplacian: left in, its system is singular. They are dropped as the mesh is
    loaded (morph.io.load_mesh), so the sampling is the same, to the bit, as that of the mesh
    without them."""
    shape = shapes.mushroom()
    vertices, faces = np.asarray(shape.mesh.vertices), np.asarray(shape.mesh.faces)
    strays = np.array([[9.0, 9.0, 9.0], [-9.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    stray = trimesh.Trimesh(np.vstack([strays, vertices]), faces + len(strays), process=False)
    with_strays = morph.sample(stray, shape.axis, Grid(16, 32, 4), through="flow")
    without = morph.sample(shape.mesh, shape.axis, Grid(16, 32, 4), through="flow")
    assert np.array_equal(with_strays.vertices, without.vertices)
    assert np.array_equal(with_strays.face_index, without.face_index)


def test_each_flow_step_casts_the_grid_as_a_rays_sampling_of_the_flowed_surface_would():
    # The flow's steps search their own closed, clean surface directly (morph.flow._plain_vertices),
    # skipping the checks a user's mesh gets: the points must be the rays' sampling's, and an
    # axis that has left the surface must be told (None), as the sampling would refuse it.
    shape = shapes.elbow()
    surface = flow.prepared(shape.mesh)
    x, faces = surface.vertices, surface.faces
    vertices, points, frames = flow._plain_vertices(x, faces, shape.axis, GRID, None)
    plain = morph.sample((x, faces), shape.axis, GRID, through="rays")
    np.testing.assert_array_equal(vertices, plain.vertices)
    np.testing.assert_array_equal(points, plain.axis_points)
    np.testing.assert_array_equal(frames, plain.axis_frames)
    ball = shapes.sphere()
    outside = morph.Axis(np.array([[3.0, 0.0, -0.5], [3.0, 0.0, 0.5]]))
    with pytest.raises(morph.SamplingError):
        morph.sample(ball.mesh, outside, GRID, through="rays")
    assert flow._plain_vertices(np.asarray(ball.mesh.vertices), np.asarray(ball.mesh.faces), outside, GRID, None) is None


def test_the_flows_systems_are_ordered_for_how_regular_the_surface_is():
    # Minimum degree suits a scan; SuperLU's default column ordering factors a subdivided,
    # regular surface two to three times sooner (morph.flow._factor_options).
    box = trimesh.creation.box()
    irregular = flow._factor_options(box.faces, len(box.vertices))  # corners of valence 4 and 5
    assert irregular["permc_spec"] == "MMD_AT_PLUS_A"
    vertices, faces = trimesh.remesh.subdivide_loop(box.vertices, box.faces, iterations=3)
    assert flow._factor_options(faces, len(vertices)) == {}
