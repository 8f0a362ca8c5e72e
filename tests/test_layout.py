"""The flowed lattice laid out again for area (morph.layout)."""

import numpy as np
import pytest

import morph
from morph import flow, layout, shapes
from morph.grid import Grid

GRID = Grid(32, 64, 8)


@pytest.fixture(scope="module")
def long_legs():
    """A body on legs 28 voxels long (the quadruped's are 12) and its flow's lattice: the
    conformal flow shrinks the legs' feet below floating point."""
    shape = shapes.quadruped(legs=28)
    surface = flow.prepared(shape.mesh)
    u, v, _, collapsed = flow.flowed_lattice(surface, shape.axis, GRID)
    weight = flow.mass_face_areas(surface.vertices, surface.faces)
    return shape, surface, flow.lift(u, v, GRID.rings, GRID.angles), weight, collapsed


def test_floater_weights_are_positive_and_finite_for_slivers_and_flat_faces():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 1e-12, 0.0], [1.0, 0.0, 0.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2], [0, 4, 1]])  # a sliver, and a face with two corners at one point
    weights = layout.floater_weights(vertices, faces)
    values = weights.data
    assert len(values) and np.all(np.isfinite(values)) and np.all(values > 0)
    # An equilateral fan: the weights towards the ring are all alike.
    ring = np.stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3), np.zeros(6)], axis=1)
    fan = np.array([[6, k, (k + 1) % 6] for k in range(6)])
    row = layout.floater_weights(np.vstack([ring, [[0.0, 0.0, 0.0]]]), fan)[6].toarray().ravel()[:6]
    assert np.allclose(row, row[0]) and np.isclose(row[0], 2 * np.tan(np.pi / 6))


def test_the_layout_is_one_to_one_and_grows_what_the_flow_shrank(long_legs):
    shape, surface, sphere, weight, collapsed = long_legs
    assert collapsed.any() and layout.face_contrast(sphere, surface.faces, weight).max() > flow.LAYOUT_CONTRAST
    laid, rounds = layout.area_balanced_layout(surface.vertices, surface.faces, sphere, weight)
    assert 0 < rounds <= layout.LAYOUT_ROUNDS
    assert np.allclose(np.linalg.norm(laid, axis=1), 1.0)
    assert not flow.reversed_faces(laid, surface.faces).any()
    assert not flow.collapsed_faces(laid, surface.faces).any()
    # Orders of magnitude less contrast (the cartograms spread what is left).
    before = layout.face_contrast(sphere, surface.faces, weight).max()
    after = layout.face_contrast(laid, surface.faces, weight).max()
    assert after < 1e-6 * before
    # The faces across the equator, where the flow distorts least, are held where they were.
    z = sphere[:, 2]
    across = (z[surface.faces] < 0).any(axis=1) & (z[surface.faces] > 0).any(axis=1)
    held = np.unique(surface.faces[across])
    assert np.array_equal(laid[held], sphere[held])


def test_a_long_legged_body_is_sampled_whole_through_the_laid_out_lattice(long_legs, monkeypatch):
    shape = long_legs[0]
    s = morph.sample(shape.mesh, shape.axis, GRID, through="flow")
    assert s.flow.layout_rounds > 0 and s.flow.collapsed == 0.0
    monkeypatch.setattr(flow, "LAYOUT_CONTRAST", np.inf)
    flow._LAST_PREPARED.clear()
    kept = morph.sample(shape.mesh, shape.axis, GRID, through="flow")
    assert kept.flow.layout_rounds == 0 and kept.flow.collapsed > 0.05
    # Measured: 98.6% reached, Hausdorff 2.9% of the diagonal, no crossing pair; the flow's own
    # lattice 74% and 24%, 42 crossing pairs.
    assert s.report.reached_area > 0.97 and kept.report.reached_area < 0.9
    assert s.report.fidelity.hausdorff < 0.25 * kept.report.fidelity.hausdorff
    assert s.report.self_intersections == 0


def test_a_lattice_the_cartograms_can_spread_is_kept_as_the_flow_left_it():
    shape = shapes.quadruped()
    state = flow.flowed(shape.mesh, shape.axis, GRID)
    assert state.layout_rounds == 0
    assert layout.face_contrast(state.sphere, state.surface.faces, state.weight).max() <= flow.LAYOUT_CONTRAST


def test_where_no_round_lays_it_out_without_folds_the_flows_lattice_is_kept(long_legs, monkeypatch):
    """A layout that folds in every try is given up: the flow's own lattice is sampled, and
    what it collapsed is reported as before."""
    shape, surface, sphere, weight, _ = long_legs
    monkeypatch.setattr(layout, "LAYOUT_TRIES", 0)
    assert layout.area_balanced_layout(surface.vertices, surface.faces, sphere, weight) is None
    state = flow.flowed(shape.mesh, shape.axis, GRID)
    assert state.layout_rounds == 0 and state.collapsed > 0.05
    assert np.array_equal(state.sphere, sphere)


def test_an_open_long_legged_body_is_closed_for_the_flow_and_laid_out(long_legs):
    """A hole cut in the body's side (its vertices left in the mesh): the flow closes it, the
    lattice, fans and all, is laid out again, and every sampled point is on the input."""
    import trimesh

    from morph.search import SurfaceBVH

    mesh = long_legs[0].mesh
    centres = mesh.triangles_center
    kept = np.linalg.norm(centres - centres[np.argmax(centres[:, 1])], axis=1) > 0.08
    cut = trimesh.Trimesh(mesh.vertices, mesh.faces[kept], process=False)
    s = morph.sample(cut, long_legs[0].axis, GRID, through="flow")
    assert s.flow.holes == 1 and s.flow.layout_rounds > 0 and s.flow.collapsed == 0.0
    diagonal = float(np.linalg.norm(np.ptp(cut.vertices, axis=0)))
    assert SurfaceBVH(cut.vertices, cut.faces).distances(s.vertices).max() <= 1e-9 * diagonal
    assert s.report.reached_area > 0.95


def _pole_places(vertices, faces, sphere):
    """The surface's points at the lattice's two poles."""
    return [w @ vertices[faces[f]] for f, w in layout._at_poles(sphere, faces)]


def test_the_layout_keeps_the_poles_where_the_flows_lattice_had_them(long_legs):
    """Growing the legs and the neck near the end pole pushed it off the head, down the neck:
    the poles go back to the points of the surface the flow put there, by a Möbius map that
    folds nothing."""
    shape, surface, sphere, weight, _ = long_legs
    vertices, faces = surface.vertices, surface.faces
    laid, _ = layout.area_balanced_layout(vertices, faces, sphere, weight)
    ends = flow._axis_ends(surface, shape.axis, GRID)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    flowed, drifted = _pole_places(vertices, faces, sphere), _pole_places(vertices, faces, laid)
    assert np.linalg.norm(flowed[1] - ends[1]) < 0.05 * diagonal  # the flow's end pole is on the head
    assert np.linalg.norm(drifted[1] - ends[1]) > 0.1 * diagonal  # the layout's is not
    kept = layout.poles_kept(vertices, faces, sphere, laid, ends)
    for place, expected in zip(_pole_places(vertices, faces, kept), flowed):
        # The same point up to the Möbius map bending the pole's face's chord (measured 5e-5).
        assert np.linalg.norm(place - expected) < 1e-3 * diagonal
    assert np.allclose(np.linalg.norm(kept, axis=1), 1.0)
    assert not flow.reversed_faces(kept, faces).any()
    # A layout that kept its poles is returned as it is.
    assert layout.poles_kept(vertices, faces, sphere, sphere, ends) is sphere


def test_a_tall_necked_quadrupeds_end_cap_samples_its_head(monkeypatch):
    """Through the flow its grid's end pole is its head's, where the axis ends, not its chest's:
    mid-morph a shorter-necked animal's head then grows into a head."""
    tall = shapes.quadruped(legs=18, neck=12)
    surface = flow.prepared(tall.mesh)
    end = flow._axis_ends(surface, tall.axis, GRID)[1]
    diagonal = float(np.linalg.norm(np.ptp(tall.mesh.vertices, axis=0)))
    s = morph.sample(tall.mesh, tall.axis, GRID, through="flow")
    assert s.flow.layout_rounds > 0
    assert np.linalg.norm(s.vertices[-1] - end) < 0.1 * diagonal
    monkeypatch.setattr(flow, "poles_kept", lambda vertices, faces, sphere, laid, ends: laid)
    flow._LAST_PREPARED.clear()
    drifted = morph.sample(tall.mesh, tall.axis, GRID, through="flow")
    assert np.linalg.norm(drifted.vertices[-1] - end) > 0.2 * diagonal
