import numpy as np
import pytest
import trimesh

from morph import Grid, InputError
from morph.grid import CYLINDER, END_CAP, START_CAP

GRIDS = [Grid(2, 3, 0), Grid(7, 16, 3), Grid(5, 8, 1), Grid(16, 24, 6)]


@pytest.mark.parametrize("grid", GRIDS)
def test_counts_follow_the_formulas(grid):
    n, m, k = grid.sections, grid.angles, grid.cap_rings
    assert grid.vertex_count == m * (n + 2 * k) + 2
    assert grid.quads.shape == ((n + 2 * k - 1) * m, 4)
    assert grid.pole_triangles.shape == (2 * m, 3)
    assert grid.faces.shape == (2 * (n + 2 * k - 1) * m + 2 * m, 3)
    assert grid.faces.dtype == np.int64
    assert (grid.sheet == START_CAP).sum() == m * k + 1
    assert (grid.sheet == CYLINDER).sum() == m * n
    assert (grid.sheet == END_CAP).sum() == m * k + 1


@pytest.mark.parametrize("grid", GRIDS)
def test_the_net_is_a_closed_sphere(grid):
    mesh = trimesh.Trimesh(np.random.default_rng(0).normal(size=(grid.vertex_count, 3)), grid.faces, process=False)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.euler_number == 2
    # Every vertex is used, each once per incident face, with no repeated corner.
    assert np.unique(grid.faces).size == grid.vertex_count
    assert np.all(np.diff(np.sort(grid.faces, axis=1), axis=1) > 0)


def test_attachment_and_locate():
    grid = Grid(4, 6, 2)
    # Poles and cap rings hang on the extremity frames, cylinder ring r on section r.
    assert grid.attachment[0] == 0 and grid.attachment[-1] == 3
    assert grid.attachment[grid.ring_vertex(2, 5)] == 0
    assert grid.attachment[grid.ring_vertex(3, 0)] == 1
    assert grid.attachment[grid.ring_vertex(6, 0)] == 3
    rows = grid.locate([0, grid.ring_vertex(0, 4), grid.ring_vertex(1, 2), grid.ring_vertex(3, 1),
                        grid.ring_vertex(6, 3), grid.vertex_count - 1])
    assert rows.tolist() == [[START_CAP, 3, 0], [START_CAP, 2, 4], [START_CAP, 1, 2], [CYLINDER, 1, 1],
                             [END_CAP, 1, 3], [END_CAP, 3, 0]]


@pytest.mark.parametrize(
    "args, message",
    [((1, 16, 3), "sections must be at least 2"), ((7, 2, 3), "angles must be at least 3"),
     ((7, 16, -1), "cap_rings must be at least 0"), ((7.5, 16, 3), "whole number"),
     ((100000, 100000, 0), "over the limit")],
)
def test_bad_grids_are_refused(args, message):
    with pytest.raises(InputError, match=message):
        Grid(*args)


def test_triangulate_splits_each_quad_along_its_diagonal():
    grid = Grid(6, 10, 2)
    diagonals = np.random.default_rng(1).integers(0, 3, grid.quad_count).astype(np.int8)
    for fresh in (True, False):  # before and after the default net is cached
        g = Grid(6, 10, 2) if fresh else grid
        if not fresh:
            g.faces
        faces = g.triangulate(diagonals)
        for q, (a, b, c, d) in enumerate(g.quads):
            expected = [[a, b, d], [b, c, d]] if diagonals[q] == 2 else [[a, b, c], [a, c, d]]
            np.testing.assert_array_equal(faces[2 * q:2 * q + 2], expected)
        np.testing.assert_array_equal(faces[2 * g.quad_count:], g.pole_triangles)
    assert grid.faces.flags.writeable is False
