"""Refusals say what is true of the input and what to do (morph.diagnosis)."""

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, SamplingError, diagnosis
from morph.cli import main
from morph.search import SurfaceBVH

GRID = Grid(8, 16, 3)


def overlapping_boxes():
    """Two boxes concatenated, overlapping: a self-intersecting input; inside both is inside."""
    a = trimesh.creation.box((2.0, 1.0, 1.0))
    b = trimesh.creation.box((1.0, 1.0, 2.0))
    b.apply_translation([0.3, 0.0, 0.4])
    return trimesh.util.concatenate([a, b])


def with_inner_shell():
    """A sphere holding a smaller one off-centre, both wound outward (an eye in a head)."""
    outer = trimesh.creation.icosphere(3, radius=1.0)
    inner = trimesh.creation.icosphere(2, radius=0.25)
    inner.apply_translation([0.45, 0.0, 0.0])
    return trimesh.util.concatenate([outer, inner])


def test_genus_counts_through_holes_of_closed_meshes_only():
    assert diagnosis.genus(trimesh.creation.icosphere(2)) == 0
    assert diagnosis.genus(trimesh.creation.torus(1.0, 0.3)) == 1
    two = trimesh.util.concatenate([trimesh.creation.torus(1.0, 0.3),
                                    trimesh.creation.torus(1.0, 0.3).apply_translation([5.0, 0, 0])])
    assert diagnosis.genus(two) == 2
    open_ball = trimesh.creation.icosphere(2)
    open_ball.update_faces(open_ball.triangles_center[:, 2] < 0.8)
    assert diagnosis.genus(open_ball) is None and diagnosis.boundary_edges(open_ball) > 0


def test_inside_by_winding_sees_through_inner_shells_and_overlaps():
    mesh = with_inner_shell()
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    points = np.array([[0.0, 0.0, 0.0], [-0.5, 0.2, 0.1], [0.45, 0.0, 0.0], [1.5, 0.0, 0.0]])
    # Inside the inner shell too is inside (winding 2); beyond the outer one is outside.
    np.testing.assert_array_equal(diagnosis.inside(bvh, mesh, points), [True, True, True, False])
    boxes = overlapping_boxes()
    bvh = SurfaceBVH(boxes.vertices, boxes.faces, "cpu")
    inside = diagnosis.inside(bvh, boxes, [[0.3, 0.0, 0.3], [-0.8, 0.0, 0.0], [0.3, 0.0, 1.2], [-0.8, 0.0, 1.0]])
    np.testing.assert_array_equal(inside, [True, True, True, False])


@pytest.mark.parametrize("make, axis", [
    (overlapping_boxes, [[-0.8, 0.0, 0.0], [0.3, 0.0, 1.0]]),
    (with_inner_shell, [[0.0, 0.0, -0.6], [0.0, 0.0, 0.6]]),
])
def test_an_input_with_inner_surfaces_is_told_to_keep_the_last_hit(make, axis):
    mesh = make()
    with pytest.raises(SamplingError) as caught:
        morph.sample(mesh, axis, GRID, through="rays")
    message = str(caught.value)
    assert "self-intersects or has inner shells" in message and 'hit="last" (--hit last)' in message
    assert "leaves the object" not in message
    last = morph.sample(mesh, axis, GRID, hit="last", through="rays")
    assert last.face_index.min() >= 0


def test_by_default_an_inner_shell_is_left_out_of_the_flow_of_the_outer_one():
    """An eye inside a head: its half-lines cross the surface more than once, so the default
    flows it, and the flow takes the outer shell alone; every sampled point lies on it."""
    mesh = with_inner_shell()
    s = morph.sample(mesh, [[0.0, 0.0, -0.6], [0.0, 0.0, 0.6]], GRID)
    assert s.through == "flow" and s.report.flow_parts_left == 1
    np.testing.assert_allclose(np.linalg.norm(s.vertices, axis=1), 1.0, atol=0.02)


def test_misses_through_holes_suggest_filling_them():
    ball = trimesh.creation.icosphere(3)
    ball.update_faces(ball.triangles_center[:, 2] < 0.8)
    with pytest.raises(SamplingError, match=r'mesh is open \(\d+ boundary edges\).*on_miss="fill" \(--on-miss fill\)'):
        morph.sample(ball, [[0, 0, -0.3], [0, 0, 0.3]], GRID)


def test_an_axis_that_leaves_a_closed_object_is_told_to_move_inside():
    ball = trimesh.creation.icosphere(3)
    with pytest.raises(SamplingError) as caught:
        morph.sample(ball, [[0, 0, 0.0], [0, 0, 1.5]], GRID)
    message = str(caught.value)
    assert "the axis leaves the object" in message and "move the axis inside" in message
    assert "hit=" not in message and "genus" not in message


def test_an_object_with_a_through_hole_is_told_no_axis_sees_it_whole():
    torus = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(morph.InputError, match="genus 1 .*no axis sees it whole.*--write-axis.*--hit last"):
        morph.default_axis(torus)
    with pytest.raises(SamplingError, match="genus 1"):
        morph.sample(torus, [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], GRID)


def test_the_cow_is_told_to_keep_the_last_hit(shared_mesh, capsys):
    grid = ["--sections", "16", "--angles", "32", "--cap-rings", "4"]
    rays = ["--hit", "first", "--through", "rays"]
    code = main(["info", str(shared_mesh("cow.obj")), "--on-miss", "raise", *rays, *grid])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--hit last" in err[0] and "inner shells" in err[0]
    assert main(["info", str(shared_mesh("cow.obj")), "--hit", "last", *grid]) == 0
    assert main(["info", str(shared_mesh("cow.obj")), *grid]) == 0  # hit="auto", the default


def test_a_pinch_is_not_a_through_hole(shared_mesh):
    """The cow's tail touches its back at one vertex: V - E + F is 1, as for a through-hole,
    but counted with one vertex per fan of faces the cow has genus 0."""
    cow = morph.io.load_mesh(shared_mesh("cow.obj"))
    assert len(np.unique(cow.faces)) - len(cow.edges_unique) + len(cow.faces) == 1
    assert diagnosis.genus(cow) == 0
    assert diagnosis.genus(trimesh.creation.torus(1.0, 0.3)) == 1
