"""Real meshes with default settings: fitted axes where none is given, written for editing."""

import numpy as np
import pytest

import morph
from morph.cli import main

GRID = ["--sections", "8", "--angles", "16", "--cap-rings", "3"]


def test_a_morph_with_no_axes_fits_and_matches_them():
    fish, sickle = morph.shapes.fish(), morph.shapes.sickle()
    m = morph.Morph(fish.mesh, sickle.mesh, grid=morph.Grid(8, 16, 3), features=False)
    source, target = morph.match_axes(fish.mesh, None, sickle.mesh, None)
    np.testing.assert_array_equal(m.source.axis.points, source.points)
    np.testing.assert_array_equal(m.target.axis.points, target.points)
    # A given axis is kept as given.
    kept = morph.Morph(fish.mesh, sickle.mesh, fish.axis, None, grid=morph.Grid(8, 16, 3), features=False)
    np.testing.assert_array_equal(kept.source.axis.points, fish.axis.points)


def test_a_given_axis_that_cannot_work_is_diagnosed_though_the_other_is_fitted():
    ball = morph.shapes.sphere(subdivisions=2).mesh
    with pytest.raises(morph.SamplingError, match="^target: the axis leaves the object"):
        morph.Morph(ball, ball, None, [[3.0, 0.0, 0.0], [3.0, 0.0, 1.0]], grid=morph.Grid(8, 16, 3))


def test_info_writes_the_fitted_axis_for_editing_and_never_overwrites_silently(tmp_path, capsys):
    fish = morph.shapes.fish()
    fish.mesh.export(tmp_path / "fish.ply")
    axis_file = tmp_path / "fish_axis.json"
    args = ["info", str(tmp_path / "fish.ply"), "--write-axis", str(axis_file), *GRID]
    assert main(args) == 0
    assert "axis file" in capsys.readouterr().out
    written = morph.Axis.load(axis_file)
    fitted = morph.fit_axis(morph.io.load_mesh(tmp_path / "fish.ply"))
    np.testing.assert_allclose(written.points, fitted.points, rtol=0, atol=1e-12)
    # The written axis samples as the fitted one did.
    assert main(["info", str(tmp_path / "fish.ply"), "--axis", str(axis_file), *GRID]) == 0
    before = axis_file.read_bytes()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists: pass --overwrite" in err[0] and axis_file.read_bytes() == before
    assert main([*args, "--overwrite"]) == 0
    image = tmp_path / "mine.png"
    image.write_bytes(b"not yours")
    assert main(["info", str(tmp_path / "fish.ply"), "--image", str(image), *GRID]) == 2
    assert image.read_bytes() == b"not yours"


def test_an_axis_file_that_cannot_be_written_is_one_line_and_status_2(tmp_path, capsys):
    fish = morph.shapes.fish()
    fish.mesh.export(tmp_path / "fish.ply")
    code = main(["info", str(tmp_path / "fish.ply"), "--write-axis", str(tmp_path / "missing" / "a.json"), *GRID])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot write axis file" in err[0]


def test_hit_auto_keeps_the_outermost_crossing_where_the_first_enters_the_surface():
    from test_diagnosis import GRID as DIAGNOSIS_GRID, with_inner_shell

    mesh, axis = with_inner_shell(), [[0.0, 0.0, -0.6], [0.0, 0.0, 0.6]]
    last = morph.sample(mesh, axis, DIAGNOSIS_GRID, hit="last")
    auto = morph.sample(mesh, axis, DIAGNOSIS_GRID, hit="auto")
    # The inner shell is wound outward: every crossing leaving the object is the outer sphere's.
    np.testing.assert_allclose(np.linalg.norm(auto.vertices, axis=1), 1.0, atol=0.02)
    np.testing.assert_allclose(auto.vertices, last.vertices, rtol=0, atol=1e-12)
    ball = morph.shapes.sphere(subdivisions=3)
    plain = morph.sample(ball.mesh, ball.axis, DIAGNOSIS_GRID)
    assert morph.sample(ball.mesh, ball.axis, DIAGNOSIS_GRID, hit="auto").vertices.tobytes() == plain.vertices.tobytes()


def test_on_miss_auto_fills_through_holes_and_refuses_an_axis_outside_a_closed_mesh():
    import trimesh

    ball = trimesh.creation.icosphere(3)
    open_ball = ball.copy()
    open_ball.update_faces(open_ball.triangles_center[:, 2] < 0.8)
    axis = [[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]]
    filled = morph.sample(open_ball, axis, morph.Grid(8, 16, 3), on_miss="auto")
    assert filled.filled.any() and filled.report.misses == filled.filled.sum()
    with pytest.raises(morph.SamplingError, match="the axis leaves the object"):
        morph.sample(ball, [[0.0, 0.0, 0.5], [0.0, 0.0, 1.5]], morph.Grid(8, 16, 3), on_miss="auto")


@pytest.mark.parametrize("source, target", [("spot.obj", "cow.obj"), ("fandisk.obj", "rocker-arm.obj"),
                                            ("stanford-bunny.obj", "teapot.obj")])
def test_the_shared_pairs_morph_with_default_settings_and_say_what_they_miss(shared_mesh, source, target):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", morph.MorphWarning)
        m = morph.Morph(shared_mesh(source), shared_mesh(target), grid=morph.Grid(16, 32, 4))
    vertices = m.vertices([0.0, 0.5, 1.0])
    assert np.isfinite(vertices).all()
    # Legs, horns, handles and through-holes are not seen from one axis: each is warned about.
    warned = {str(w.message).split(":")[0] for w in caught if issubclass(w.category, morph.SamplingWarning)}
    assert warned == {f"source ({source})", f"target ({target})"}


@pytest.mark.parametrize("option", ["--write-axis", "--image"])
def test_an_output_path_that_is_a_folder_says_so_with_or_without_overwrite(tmp_path, capsys, option):
    fish = morph.shapes.fish()
    fish.mesh.export(tmp_path / "fish.ply")
    (tmp_path / "folder").mkdir()
    for extra in ([], ["--overwrite"]):
        code = main(["info", str(tmp_path / "fish.ply"), option, str(tmp_path / "folder"), *GRID, *extra])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "it is a folder" in err[0]
