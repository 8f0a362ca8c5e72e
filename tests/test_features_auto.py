"""``detect_features(mesh, mode="auto")`` and ``sample(..., features="auto")``: the features of
CAD-like objects are kept, the noise of scanned and sculpted ones is not."""

import itertools

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, InputError, detect_features, shapes

from conftest import moved, rigid_motion
from feature_checks import bumpy_ball, sampling_problems


def chain_sets(features):
    """Chains as sets of undirected edges, for comparisons that ignore order and direction."""
    return sorted(sorted(tuple(sorted(e)) for e in itertools.pairwise(c)) for c in features.chains)


# -- the shapes ---------------------------------------------------------------------------------


def test_the_cube_keeps_its_12_edges_and_8_corners():
    for mesh in (shapes.box().mesh, trimesh.creation.box((2.0, 1.0, 3.0)).subdivide()):
        every, auto = detect_features(mesh), detect_features(mesh, mode="auto")
        assert len(auto.chains) == 12 and len(auto.conic_points) == 8
        assert chain_sets(auto) == chain_sets(every)
        assert auto.conic_points.tolist() == every.conic_points.tolist()
        assert auto.selection.cad_like and auto.selection.share == 1.0


def test_the_cone_keeps_its_rim_and_apex_and_the_cylinder_its_rims():
    cone = shapes.cone().mesh
    f = detect_features(cone, mode="auto")
    assert len(f.chains) == 1 and f.chains[0][0] == f.chains[0][-1]  # the rim, closed
    assert f.conic_points.tolist() == [int(np.argmax(cone.vertices[:, 2]))]  # the apex
    g = detect_features(shapes.cylinder().mesh, mode="auto")
    assert len(g.chains) == 2 and len(g.conic_points) == 0


@pytest.mark.parametrize("make", [shapes.sphere, shapes.fish], ids=["sphere", "fish"])
def test_smooth_shapes_get_no_features(make):
    mesh = make().mesh
    f = detect_features(mesh, mode="auto")
    assert len(f.sharp_edges) == len(f.chains) == len(f.conic_points) == 0
    assert not f.selection.cad_like


def test_a_noisy_ball_gets_none_though_most_of_its_edges_are_sharp():
    mesh = bumpy_ball()
    every = detect_features(mesh)
    assert len(every.sharp_edges) > 300  # what features=True would adjust to
    f = detect_features(mesh, mode="auto")
    assert len(f.sharp_edges) == len(f.chains) == len(f.conic_points) == 0
    assert f.selection.sharp_edges == len(every.sharp_edges) and f.selection.share < 0.1
    assert "none kept" in f.selection.summary()


def test_the_decision_does_not_change_under_rotation_or_scale():
    for mesh in (shapes.box().mesh, shapes.cone().mesh, bumpy_ball()):
        f = detect_features(mesh, mode="auto")
        for seed, scale in ((4, 3.7), (5, 1e-6), (6, 1e5)):
            matrix = rigid_motion(seed)
            matrix[:3, :3] *= scale
            matrix[:3, 3] *= scale
            g = detect_features(moved(mesh, matrix), mode="auto")
            assert chain_sets(g) == chain_sets(f)
            assert g.conic_points.tolist() == f.conic_points.tolist()
            assert g.selection.share == pytest.approx(f.selection.share, abs=1e-9)


def test_the_mode_is_checked():
    with pytest.raises(InputError, match="mode"):
        detect_features(shapes.box().mesh, mode="some")
    with pytest.raises(InputError, match="'auto'"):
        morph.sample(shapes.box().mesh, shapes.box().axis, Grid(5, 8, 2), features="cad")


# -- the shared meshes ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cow.obj", "spot.obj", "stanford-bunny.obj", "suzanne.obj"])
def test_scanned_and_sculpted_meshes_get_none(shared_mesh, name):
    mesh = morph.io.load_mesh(shared_mesh(name))
    every = detect_features(mesh)
    assert len(every.sharp_edges) > 200  # dihedral noise above 30 degrees
    f = detect_features(mesh, mode="auto")
    assert len(f.sharp_edges) == len(f.chains) == len(f.conic_points) == 0
    assert f.selection.share < 0.3


def test_the_fandisk_keeps_its_features(shared_mesh):
    mesh = morph.io.load_mesh(shared_mesh("fandisk.obj"))
    every = detect_features(mesh)
    f = detect_features(mesh, mode="auto")
    assert f.selection.cad_like and f.selection.share > 0.9
    assert chain_sets(f) == chain_sets(every)  # every chain of this CAD part is a feature
    # Corners where chains meet are kept; the two ends where a crease fades into a smooth
    # surface are not conic points.
    assert set(f.conic_points) < set(every.conic_points) and len(f.conic_points) >= 20


# -- sampling with features="auto" ------------------------------------------------------------


def test_auto_on_a_sculpted_surface_is_the_plain_sampling():
    mesh, axis, grid = bumpy_ball(), [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], Grid(24, 48, 6)
    plain = morph.sample(mesh, axis, grid)
    auto = morph.sample(mesh, axis, grid, features="auto")
    np.testing.assert_array_equal(auto.vertices, plain.vertices)
    np.testing.assert_array_equal(auto.faces, plain.faces)
    assert not auto.moved.any() and auto.adjustment is not None and len(auto.features.chains) == 0
    assert sampling_problems(auto)[:2] == sampling_problems(plain)[:2]


def test_auto_on_spot_adds_no_problem(shared_mesh):
    mesh = morph.io.load_mesh(shared_mesh("spot.obj"))
    grid = Grid(24, 48, 6)
    plain = morph.sample(mesh, None, grid, on_miss="fill", hit="last")
    auto = morph.sample(mesh, None, grid, features="auto", on_miss="fill", hit="last")
    flipped, degenerate, crossing = sampling_problems(auto)
    plain_flipped, plain_degenerate, plain_crossing = sampling_problems(plain)
    assert flipped <= plain_flipped and degenerate <= plain_degenerate and crossing <= plain_crossing


def test_auto_adjusts_a_cad_part_as_true_does():
    shape = shapes.box()
    auto = morph.sample(shape.mesh, shape.axis, Grid(7, 16, 3), features="auto")
    every = morph.sample(shape.mesh, shape.axis, Grid(7, 16, 3), features=True)
    np.testing.assert_array_equal(auto.vertices, every.vertices)
    np.testing.assert_array_equal(auto.faces, every.faces)
    assert auto.moved.sum() > 50
