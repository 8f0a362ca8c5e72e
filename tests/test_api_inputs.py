"""The inputs of the public API: a grid as a tuple, times that are not numbers, grid fields."""

import numpy as np
import pytest
import trimesh

from morph import Grid, InputError, Morph
from morph.api import check_times
from morph.constants import MAX_HALF_LINES

pytestmark = pytest.mark.filterwarnings("ignore::morph.SamplingWarning")

AXES = ([[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]])


@pytest.fixture(scope="module")
def morph():
    return Morph(trimesh.creation.box((2.0, 2.0, 2.0)), trimesh.creation.cone(1.0, 2.0), *AXES, grid=(6, 12, 2))


@pytest.mark.parametrize("grid", [(6, 12, 2), [6, 12, 2], (np.int64(6), 12, 2)])
def test_a_grid_may_be_three_whole_numbers(grid):
    m = Morph(trimesh.creation.box((2.0, 2.0, 2.0)), trimesh.creation.cone(1.0, 2.0), *AXES, grid=grid)
    assert m.grid == Grid(6, 12, 2)
    assert m.vertices(0.5).shape == (Grid(6, 12, 2).vertex_count, 3)


@pytest.mark.parametrize("grid, match", [((6, 12), "grid must be a morph.Grid or a tuple"),
                                         ("6x12x2", "grid must be a morph.Grid or a tuple"),
                                         ((6, 12.0, 2), "grid angles must be a whole number"),
                                         ((6, 12, -1), "grid cap_rings must be at least 0")])
def test_other_grids_are_refused(grid, match):
    with pytest.raises(InputError, match=match):
        Morph(trimesh.creation.box(), trimesh.creation.cone(1.0, 2.0), *AXES, grid=grid)


@pytest.mark.parametrize("fields, name", [((0, 16, 3), "sections"), ((7, -4, 3), "angles"), ((7, 16, -1), "cap_rings"),
                                          ((7.0, 16, 3), "sections"), ((7, "16", 3), "angles"), ((7, 16, True), "cap_rings"),
                                          ((10**30, 16, 3), "sections"), ((7, MAX_HALF_LINES + 1, 3), "angles"),
                                          ((7, 16, 2**62), "cap_rings")])
def test_grid_errors_name_the_field(fields, name):
    with pytest.raises(InputError, match=f"grid {name} must"):
        Grid(*fields)


def test_a_grid_over_the_limit_in_total_is_refused():
    with pytest.raises(InputError, match="over the limit"):
        Grid(8192, 8192, 8)


@pytest.mark.parametrize("times", [None, "0.5", b"0.5", ["0.5"], [True, False], object(), [[0.1], [0.2, 0.3]]])
def test_times_that_are_not_numbers_are_refused(morph, times):
    with pytest.raises(InputError, match="times must be a number or a 1-D sequence of numbers"):
        morph.vertices(times)


def test_a_2d_array_of_times_is_refused_not_flattened(morph):
    with pytest.raises(InputError, match=r"shape \(2, 2\)"):
        morph.vertices(np.array([[0.0, 0.5], [0.5, 1.0]]))
    with pytest.raises(InputError, match="1-D"):
        check_times([[0.5]])


def test_numbers_and_1d_sequences_are_accepted(morph):
    assert morph.vertices(0).shape == morph.vertices(np.float32(0.0)).shape
    assert morph.vertices([0, 1]).shape == (2, len(morph.source.vertices), 3)
    np.testing.assert_array_equal(check_times(np.array([0, 1], dtype=np.int64)), [0.0, 1.0])
    assert check_times(np.float64(0.25)).shape == (1,)
