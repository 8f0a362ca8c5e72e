import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, InputError, Morph, SamplingError
from morph.check import SelfIntersections
from morph.cli import main
from morph.sampling import half_lines

AXIS = [[0, 0, -0.3], [0, 0, 0.3]]


def cube_quads():
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return v, quads


def test_quads_and_polygons_are_triangulated_not_refused():
    v, quads = cube_quads()
    s = morph.sample((v, quads), AXIS, Grid(5, 8, 2))
    assert len(s.mesh.faces) == 12 and s.mesh.is_watertight
    ragged = [quads[0], quads[1][:3], quads[1][:1] + quads[1][2:], *quads[2:]]
    assert len(morph.io.load_mesh((v, ragged)).faces) == 12
    with pytest.raises(InputError, match="at least 3 corners"):
        morph.io.load_mesh((v, [[0, 1], [0, 1, 2]]))


def test_degenerate_faces_are_dropped_and_counted(ball):
    faces = np.concatenate([ball.faces, [[0, 0, 1], [3, 3, 3]]])
    mesh = trimesh.Trimesh(ball.vertices, faces, process=False)
    s = morph.sample(mesh, AXIS, Grid(5, 8, 2))
    assert len(mesh.faces) == len(ball.faces) + 2  # the caller's mesh is untouched
    assert s.report.input_faces_dropped == 2
    with pytest.raises(InputError, match="every triangle is degenerate"):
        morph.io.load_mesh((np.zeros((3, 3)), [[0, 1, 2]]))


def test_several_parts_are_accepted_and_reported(ball):
    far = ball.copy()
    far.apply_translation([5.0, 0.0, 0.0])
    two = trimesh.util.concatenate([ball, far])
    s = morph.sample(two, AXIS, Grid(6, 12, 2))
    assert s.report.input_parts == 2
    assert s.report.reached_area == pytest.approx(0.5, abs=0.02)
    assert "of the surface not reached" in "; ".join(s.report.problems)


def test_times_outside_0_1_need_extrapolate(cube):
    cone = trimesh.creation.cone(1.0, 2.0)
    with pytest.raises(InputError, match="extrapolate"):
        Morph(cube, cone, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]]).vertices(1.2)
    m = Morph(cube, cone, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]], extrapolate=True)
    beyond = np.array([-0.2, 1.2])
    assert np.all(np.isfinite(m.vertices(beyond)))


def holed_ball(ball):
    holed = ball.copy()
    holed.update_faces(holed.triangles_center[:, 2] < 0.9)
    return holed


def test_fill_puts_missed_vertices_on_their_half_lines(ball):
    holed = holed_ball(ball)
    with pytest.raises(SamplingError):
        morph.sample(holed, AXIS, Grid(8, 16, 3))
    s = morph.sample(holed, AXIS, Grid(8, 16, 3), on_miss="fill")
    assert s.filled.sum() == s.report.misses > 0
    assert np.all(np.isfinite(s.vertices))
    origins, directions = half_lines(s.axis_points, s.axis_frames, s.grid)
    rel = s.vertices - origins
    np.testing.assert_allclose(np.cross(rel[s.filled], directions[s.filled]), 0.0, atol=1e-12)
    # The hole was a cap of the unit ball: the filled distances are near the ball's.
    radius = np.linalg.norm(s.vertices[s.filled], axis=1)
    assert np.all((radius > 0.85) & (radius < 1.1))
    assert np.all(s.face_index[s.filled] == -1)


def test_last_hit_reaches_the_outer_shell():
    inner = trimesh.creation.icosphere(3, radius=0.6)
    outer = trimesh.creation.icosphere(3, radius=1.0)
    nested = trimesh.util.concatenate([inner, outer])
    first = morph.sample(nested, AXIS, Grid(6, 12, 2))
    last = morph.sample(nested, AXIS, Grid(6, 12, 2), hit="last")
    r_first = np.linalg.norm(first.vertices, axis=1)
    r_last = np.linalg.norm(last.vertices, axis=1)
    assert r_first.max() < 0.61 and r_last.min() > 0.98
    assert first.report.multi_hits == first.grid.vertex_count
    with pytest.raises(InputError, match="hit must be"):
        morph.sample(nested, AXIS, Grid(6, 12, 2), hit="middle")


def test_report_counts_flipped_and_degenerate_faces():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 1]])  # the second is degenerate (collinear)
    degenerate, flipped = morph.report.face_problems(v, faces, np.array([[0.3, 0.3, 1.0]]), np.zeros(4, int))
    assert degenerate.tolist() == [False, True]
    assert flipped.tolist() == [True, False]  # its normal (+z) points at the axis point above it


def test_self_intersections_are_counted():
    a = trimesh.creation.icosphere(2)
    b = a.copy()
    b.apply_translation([1.0, 0.3, 0.2])
    both = trimesh.util.concatenate([a, b])
    assert SelfIntersections(both.faces, None).count(both.vertices) > 0
    b.apply_translation([2.0, 0.0, 0.0])
    apart = trimesh.util.concatenate([a, b])
    counter = SelfIntersections(apart.faces, None)
    assert counter.count(apart.vertices) == 0
    assert counter.count(both.vertices) > 0  # the same counter, refitted


def test_check_of_a_valid_morph(cube):
    cone = trimesh.creation.cone(1.0, 2.0, sections=32)
    m = Morph(cube, cone, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]], grid=Grid(7, 16, 3))
    report = morph.check(m, np.linspace(0, 1, 11))
    assert report.ok and report.self_intersections.sum() == 0 and report.reversed.sum() == 0
    assert report.volume[0] == pytest.approx(m.source.to_trimesh().volume)
    assert report.volume[-1] == pytest.approx(trimesh.Trimesh(m.target.vertices, m.faces).volume)
    assert "no problems" in report.summary()


# --- the real meshes -------------------------------------------------------------------------


def test_bunny_raises_with_raise_and_fills_with_fill(shared_mesh):
    bunny = trimesh.load(shared_mesh("stanford-bunny.obj"), process=True)
    axis = morph.default_axis(bunny)
    with pytest.raises(SamplingError, match="missed the surface"):
        morph.sample(bunny, axis, Grid(32, 64, 8), through="rays")
    s = morph.sample(bunny, axis, Grid(32, 64, 8), on_miss="fill", through="rays")
    assert s.report.misses > 0 and np.all(np.isfinite(s.vertices))
    assert s.report.input_boundary_edges > 0


# The rocker arm's centroid lies in its through-hole: its axis is a segment found inside the
# solid arm beside it.
AXES = {"rocker-arm.obj": [[-0.02, -0.1, -0.2], [-0.02, -0.1, 0.32]], "spot.obj": None}


@pytest.mark.parametrize("name", list(AXES))
def test_non_star_shaped_meshes_report_multi_hits_and_unreached_area(shared_mesh, name):
    mesh = trimesh.load(shared_mesh(name), process=True)
    axis = AXES[name] or morph.default_axis(mesh)
    s = morph.sample(mesh, axis, Grid(32, 64, 8), on_miss="fill")
    report = s.report
    assert report.multi_hits > 0
    assert 0.0 < report.reached_area < 0.99


def test_teapot_is_handled(shared_mesh):
    teapot = trimesh.load(shared_mesh("teapot.obj"), process=True)
    axis = morph.default_axis(teapot)
    s = morph.sample(teapot, axis, Grid(24, 48, 6), on_miss="fill")
    assert np.all(np.isfinite(s.vertices))
    assert s.report.half_lines == Grid(24, 48, 6).vertex_count


# --- the command line: nothing lost, exit codes ---------------------------------------------


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    return (code, *capsys.readouterr())


def demo_args(out, *extra):
    return ("demo", "--out", out, "--frames", "6", "--quiet", "--no-render", "--no-check", *extra)


def digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_an_existing_output_folder_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(capsys, *demo_args(out))[0] == 0
    before = digests(out)
    code, _, err = run(capsys, *demo_args(out))
    assert code == 2 and "already holds 7 files" in err and "--overwrite" in err
    assert digests(out) == before
    code = run(capsys, *demo_args(out, "--overwrite"))[0]
    assert code == 0


def test_an_interrupted_batch_keeps_complete_files_and_resumes(tmp_path, capsys, monkeypatch):
    clean = tmp_path / "clean"
    assert run(capsys, *demo_args(clean))[0] == 0
    from morph import output

    written = []
    real = output.write_mesh

    def flaky(mesh, path):
        if len(written) == 3:
            raise KeyboardInterrupt
        real(mesh, path)
        written.append(path)

    monkeypatch.setattr(output, "write_mesh", flaky)
    out = tmp_path / "out"
    code, _, err = run(capsys, *demo_args(out))
    assert code == 130
    assert err.strip() == f"morph: interrupted after 3 of 6 frames in {out}; run the same command with --resume to finish"
    assert sorted(p.name for p in out.iterdir()) == ["frame_0000.ply", "frame_0001.ply", "frame_0002.ply", "manifest.json"]
    assert json.loads((out / "manifest.json").read_text())["complete"] is False
    monkeypatch.setattr(output, "write_mesh", real)
    code = run(capsys, *demo_args(out, "--resume"))[0]
    assert code == 0
    assert digests(out) == digests(clean)
    # Resuming into a folder of another sequence is refused.
    code, _, err = run(capsys, "demo", "--out", out, "--frames", "4", "--quiet", "--resume")
    assert code == 2 and "different sequence" in err


def test_inputs_are_never_written(tmp_path, capsys):
    src, dst = tmp_path / "a.ply", tmp_path / "b.ply"
    trimesh.creation.box((2, 2, 2)).export(src)
    trimesh.creation.icosphere(2).export(dst)
    (tmp_path / "axis.json").write_text('{"points": [[0, 0, -0.3], [0, 0, 0.3]]}')
    before = digests(tmp_path)
    code, out, _ = run(capsys, "run", src, dst, "--source-axis", tmp_path / "axis.json", "--target-axis",
                       tmp_path / "axis.json", "--sections", "5", "--angles", "12", "--cap-rings", "2",
                       "--frames", "3", "--out", tmp_path / "out")
    assert code == 0 and "checked 3 in-betweens" in out
    after = digests(tmp_path)
    assert {k: after[k] for k in before} == before


def test_an_internal_error_is_status_1_and_one_line(tmp_path, capsys, monkeypatch):
    from morph import api

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(api.Morph, "__init__", broken)
    code, _, err = run(capsys, *demo_args(tmp_path / "o"))
    assert code == 1
    assert err.strip() == "morph: internal error: RuntimeError: boom (run with --verbose for the traceback)"


def test_the_same_morph_in_two_processes_gives_identical_files(tmp_path):
    outputs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        proc = subprocess.run([sys.executable, "-m", "morph", *demo_args(out)[:-1], "--format", "ply"],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        outputs.append(digests(out))
    assert outputs[0] == outputs[1]


def test_batches_that_will_not_fit_are_refused_with_the_estimate(cube, monkeypatch):
    cone = trimesh.creation.cone(1.0, 2.0)
    m = Morph(cube, cone, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]], grid=Grid(7, 16, 3))
    monkeypatch.setattr(morph.device, "available_memory", lambda: 10_000)
    with pytest.raises(InputError, match=r"11 in-betweens needs about .* GiB but .* GiB is free"):
        m.vertices(np.linspace(0, 1, 11))
    with pytest.raises(InputError, match="use a coarser grid"):
        morph.sample(cube, [[0, 0, -0.5], [0, 0, 0.5]], Grid(7, 16, 3))
