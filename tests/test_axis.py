import json

import numpy as np
import pytest

import morph
from morph import Axis, InputError, MorphError


def test_input_error_is_a_value_error_and_a_morph_error():
    assert issubclass(InputError, ValueError)
    assert issubclass(InputError, MorphError)
    assert issubclass(morph.SamplingError, MorphError)


@pytest.mark.parametrize(
    "points, message",
    [
        ([[0, 0, 0]], "at least 2 points"),
        ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], "zero length"),
        ([[0, 0], [1, 1]], "must be (m, 3)"),
        ([[0, 0, 0], [np.nan, 0, 1]], "not finite"),
        ([[0, 0, 0], [np.inf, 0, 1]], "not finite"),
        ([[0, 0, 0], [0, 0, 1], [0, 0, 0.5]], "reverses on itself at point 1"),
        ("abc", "must be numbers"),
        ([["a", "b", "c"], [1, 2, 3]], "must be numbers"),
    ],
)
def test_bad_axes_are_refused_with_the_problem_named(points, message):
    with pytest.raises(InputError) as info:
        Axis(points)
    assert message in str(info.value)


def test_consecutive_duplicates_are_removed():
    axis = Axis([[0, 0, 0], [0, 0, 0], [0, 0, 1], [0, 0, 1], [0, 1, 1]])
    assert axis.points.shape == (3, 3)
    assert axis.length == pytest.approx(2.0)


def test_up_along_the_axis_is_refused():
    with pytest.raises(InputError, match="parallel"):
        Axis([[0, 0, 0], [0, 0, 1]], up=[0, 0, 2])
    with pytest.raises(InputError, match="non-zero"):
        Axis([[0, 0, 0], [0, 0, 1]], up=[0, 0, 0])


def test_resample_is_uniform_in_arc_length_and_keeps_extremities():
    axis = Axis([[0, 0, 0], [1, 0, 0], [1, 3, 0]])
    pts = axis.resample(9)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    # The corner at (1, 0, 0) falls on a sample (arc 1 of 4), so every chord is 0.5.
    np.testing.assert_allclose(steps, 0.5, atol=1e-12)
    np.testing.assert_array_equal(pts[0], [0, 0, 0])
    np.testing.assert_array_equal(pts[-1], [1, 3, 0])
    with pytest.raises(InputError, match="at least 2 sections"):
        axis.resample(1)


def test_axis_file_round_trip(tmp_path):
    axis = Axis([[0, 0, 0], [0, 1, 2]], up=[1, 0, 0])
    path = tmp_path / "axis.json"
    axis.save(path)
    back = Axis.load(path)
    np.testing.assert_array_equal(back.points, axis.points)
    np.testing.assert_array_equal(back.up, axis.up)


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "not valid JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"pts": [[0,0,0],[0,0,1]]}', "unknown key 'pts'"),
        ('{"up": [1,0,0]}', "missing key 'points'"),
        ('{"points": [[0,0,0],[0,0]]}', "must be numbers"),
        ('{"points": [[0,0,0]]}', "at least 2 points"),
        ('{"points": [[0,0,0],[0,0,1]], "up": [1, 0]}', "up must be a finite, non-zero 3-vector"),
    ],
)
def test_malformed_axis_files_name_the_key_and_what_was_expected(tmp_path, text, message):
    path = tmp_path / "axis.json"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        Axis.load(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)


def test_missing_axis_file(tmp_path):
    with pytest.raises(InputError, match="axis file not found"):
        morph.axis.as_axis(tmp_path / "nope.json")


def test_as_axis_accepts_arrays_files_and_axes(tmp_path):
    pts = [[0, 0, 0], [0, 0, 1]]
    path = tmp_path / "a.json"
    path.write_text(json.dumps({"points": pts}))
    for given in (pts, np.array(pts), str(path), path, Axis(pts)):
        np.testing.assert_array_equal(morph.axis.as_axis(given).points, pts)


def test_an_axis_too_wide_for_its_lengths_is_refused():
    with pytest.raises(InputError, match=r"the axis' points span .*: too large for its lengths to be computed"):
        Axis([[0.0, 0.0, -1e300], [0.0, 0.0, 1e300]])
