"""Objects of any size and place, and an honest warning when a sampling misrepresents one."""

import json
import warnings

import numpy as np
import pytest
import trimesh

import morph
from morph.cli import main

GRID = morph.Grid(8, 16, 3)


def cube_and_cone():
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    return cube.mesh, cone.mesh, cube.axis, cone.axis


def two_balls():
    """A ball and a ball with a long bump: not star-shaped around the bump-free axis, so
    its sampling misses the bump's far side."""
    ball = trimesh.creation.icosphere(3)
    bumped = trimesh.creation.icosphere(4)
    v = bumped.vertices
    bumped.vertices = v * (1.0 + 1.5 * np.exp(-((v[:, 0] - 1.0) ** 2 + v[:, 1] ** 2 + v[:, 2] ** 2) / 0.08))[:, None]
    return ball, bumped


def test_a_faithful_morph_warns_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error", morph.MorphWarning)
        m = morph.Morph(*cube_and_cone()[:2], *cube_and_cone()[2:], grid=GRID)
    for report in m.reports.values():
        assert report.fidelity.hausdorff <= morph.constants.FAITHFUL_HAUSDORFF
        assert report.reached_area >= morph.constants.FAITHFUL_REACHED and report.flipped_faces == 0


def test_a_sampling_that_misrepresents_its_object_is_warned_about():
    ball, bumped = two_balls()
    with pytest.warns(morph.SamplingWarning) as caught:
        m = morph.Morph(ball, bumped, [[0, 0, -0.3], [0, 0, 0.3]], [[0, 0, -0.3], [0, 0, 0.3]], grid=GRID,
                        features=False)
    messages = [str(w.message) for w in caught if issubclass(w.category, morph.SamplingWarning)]
    assert len(messages) == 1 and messages[0].startswith("target")
    report = m.reports["target"]
    assert report.fidelity.hausdorff > morph.constants.FAITHFUL_HAUSDORFF
    assert f"{report.fidelity.hausdorff:.1%}" in messages[0] and f"{report.reached_area:.1%}" in messages[0]
    # Its input does not cross itself: nothing is laid at the input's door.
    assert report.input_self_intersections == report.flipped_at_input_crossings == 0
    assert report.input_crossings_box == () and "crosses itself" not in messages[0]


def test_normalize_moves_and_scales_each_object_and_its_axis():
    cube, cone, cube_axis, cone_axis = cube_and_cone()
    big = cube.copy()
    big.apply_scale(250.0)
    big.apply_translation([1e3, -40.0, 7.0])
    big_axis = cube_axis.transformed(np.diag([250.0, 250.0, 250.0, 1.0]) @ np.eye(4))
    big_axis = morph.Axis(big_axis.points + [1e3, -40.0, 7.0], up=cube_axis.up)
    m = morph.Morph(big, cone, big_axis, cone_axis, grid=GRID, normalize=True)
    plain = morph.Morph(cube, cone, cube_axis, cone_axis, grid=GRID, normalize=True)
    for sampling in (m.source, m.target):
        lo, hi = sampling.vertices.min(axis=0), sampling.vertices.max(axis=0)
        np.testing.assert_allclose(np.linalg.norm(hi - lo), 1.0, rtol=1e-9)
        np.testing.assert_allclose(0.5 * (lo + hi), 0.0, atol=1e-9)
    # The same shapes at another size and place give the same normalized morph.
    np.testing.assert_allclose(m.vertices([0.0, 0.5, 1.0]), plain.vertices([0.0, 0.5, 1.0]), atol=1e-9)
    # The transform maps the input onto what was sampled.
    moved = trimesh.transform_points(big.vertices, m.transforms["source"])
    np.testing.assert_allclose(np.linalg.norm(np.ptp(moved, axis=0)), 1.0, rtol=1e-12)
    assert np.array_equal(morph.Morph(cube, cone, cube_axis, cone_axis, grid=GRID).transforms["source"], np.eye(4))


def test_morph_run_prints_warnings_in_one_line_and_records_reports(tmp_path, capsys):
    ball, bumped = two_balls()
    ball.export(tmp_path / "ball.ply")
    bumped.export(tmp_path / "bumped.ply")
    for name in ("a", "b"):
        morph.Axis([[0, 0, -0.3], [0, 0, 0.3]]).save(tmp_path / f"{name}.json")
    code = main(["run", str(tmp_path / "ball.ply"), str(tmp_path / "bumped.ply"), "--source-axis",
                 str(tmp_path / "a.json"), "--target-axis", str(tmp_path / "b.json"), "--sections", "8", "--angles",
                 "16", "--cap-rings", "3", "--frames", "2", "--no-features", "--normalize", "--quiet",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.splitlines()
    assert code == 0
    warned = [line for line in err if line.startswith("morph: warning: target (bumped.ply)")]
    assert len(warned) == 1 and "Hausdorff distance" in warned[0]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert set(manifest["reports"]) == {"source", "target"}
    assert manifest["reports"]["target"]["fidelity"]["hausdorff"] > morph.constants.FAITHFUL_HAUSDORFF
    assert np.asarray(manifest["transforms"]["source"]).shape == (4, 4)


def test_the_view_turns_with_the_worlds_up():
    from viewer.camera import view_for_up

    z_direction, z_up = view_for_up("z")
    np.testing.assert_allclose(z_up, [0, 0, 1])
    for name, up in (("y", [0, 1, 0]), ("-z", [0, 0, -1]), ("x", [1, 0, 0])):
        direction, up_vector = view_for_up(name)
        np.testing.assert_allclose(up_vector, up)
        # The view keeps its angle to the up.
        np.testing.assert_allclose(direction @ up_vector, z_direction @ z_up, atol=1e-12)
    with pytest.raises(ValueError, match="up must be one of"):
        view_for_up("w")


def test_the_up_guess_takes_y_for_meshes_taller_in_y():
    from morph.cli import _guessed_up

    cube, cone, cube_axis, cone_axis = cube_and_cone()
    m = morph.Morph(cube, cone, cube_axis, cone_axis, grid=GRID)
    assert _guessed_up(m) == "z"  # the cone stands along z
    turn = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
    tall = cone.copy()
    tall.apply_transform(turn)
    m = morph.Morph(cube, tall, cube_axis, cone_axis.transformed(turn), grid=GRID)
    assert _guessed_up(m) == "y"


def test_rendering_objects_of_very_different_sizes_warns(tmp_path):
    viewer = pytest.importorskip("viewer")
    if not viewer.context_available()[0]:
        pytest.skip("no headless EGL context")
    cube, cone, cube_axis, cone_axis = cube_and_cone()
    small = cube.copy()
    small.apply_scale(0.02)
    m = morph.Morph(small, cone, morph.Axis(cube_axis.points * 0.02, up=cube_axis.up), cone_axis, grid=GRID)
    with pytest.warns(morph.MorphWarning, match=r"differ in size by \d+x.*--normalize"):
        viewer.render_sequence(m, [0.0, 1.0], tmp_path / "frames", size=(64, 48), samples=0, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", morph.MorphWarning)
        plain = morph.Morph(cube, cone, cube_axis, cone_axis, grid=GRID)
        viewer.render_sequence(plain, [0.0, 1.0], tmp_path / "plain", size=(64, 48), samples=0, progress=False)


def test_an_open_mesh_whose_misses_are_filled_is_told_to_close_its_holes():
    """A hemisphere: a quarter of its half-lines go out through its open side and are filled
    across it, far from its surface at every grid; a finer grid would not help."""
    ball = trimesh.creation.icosphere(2)
    hemisphere = trimesh.Trimesh(ball.vertices, ball.faces[ball.triangles_center[:, 2] > 0.0])
    for grid in (morph.Grid(8, 16, 2), morph.Grid(16, 32, 4)):
        s = morph.sample(hemisphere, [[0.0, 0.0, 0.05], [0.0, 0.0, 0.6]], grid, on_miss="fill")
        assert s.report.misses > 0.1 * len(s.vertices) and s.report.fidelity.hausdorff > 0.1
        advice = morph.api.unfaithful_advice(s)
        assert "were filled across them" in advice and "close the holes" in advice and "finer grid" not in advice


def test_normalize_brings_meshes_of_any_size_within_reach(tmp_path):
    """A ball 1e300 across: its squared diagonal overflows, so it is measured scaled; without
    normalize it is refused, naming the object and what to do."""
    ball = trimesh.creation.icosphere(2)
    huge = trimesh.Trimesh(ball.vertices * 1e300, ball.faces, process=False)
    t = morph.api.normalizing_transform(huge)
    moved = huge.vertices @ t[:3, :3].T + t[:3, 3]
    assert np.linalg.norm(np.ptp(moved, axis=0)) == pytest.approx(1.0, rel=1e-12)
    assert np.abs(moved.max(axis=0) + moved.min(axis=0)).max() < 1e-12
    m = morph.Morph(huge, huge, grid=GRID, normalize=True)
    assert np.isfinite(m.vertices(0.5)).all()
    with pytest.raises(morph.InputError, match="source: its vertices lie up to .* scale it down"):
        morph.Morph(huge, huge, grid=GRID)
