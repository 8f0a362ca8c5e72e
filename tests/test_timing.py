"""Frame times (easing, holds, fps, seconds) and ``morph run`` through several meshes."""

import json
import pathlib

import numpy as np
import pytest
import trimesh

import morph
from morph import timing
from morph.cli import main
from morph.errors import InputError


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_defaults_are_the_plain_evenly_spaced_times():
    np.testing.assert_array_equal(timing.frame_times(), np.linspace(0.0, 1.0, 11))
    np.testing.assert_array_equal(timing.frame_times(7), np.linspace(0.0, 1.0, 7))
    np.testing.assert_array_equal(timing.frame_times(1), [0.0])


def test_seconds_at_fps():
    times = timing.frame_times(seconds=2.0, fps=12)
    assert len(times) == 25 and times[0] == 0.0 and times[-1] == 1.0
    np.testing.assert_allclose(np.diff(times), 1.0 / 24)
    assert timing.frame_count(seconds=2.0, fps=12, hold=3) == 25 + 6


@pytest.mark.parametrize("ease, start_speed, end_speed", [("linear", 1, 1), ("smooth", 0, 0), ("in", 0, 2),
                                                          ("out", 2, 0)])
def test_eases_start_and_stop_as_named(ease, start_speed, end_speed):
    times = timing.frame_times(1001, ease=ease)
    assert times[0] == 0.0 and times[-1] == 1.0 and np.all(np.diff(times) >= 0)
    speed = np.diff(times) * 1000
    assert speed[0] == pytest.approx(start_speed, abs=0.01)
    assert speed[-1] == pytest.approx(end_speed, abs=0.01)


def test_holds_rest_on_every_key():
    times = timing.frame_times(5, hold=2, keys=(0.0, 0.4, 1.0))
    assert len(times) == 5 + 3 * 2
    np.testing.assert_array_equal(times, [0, 0, 0, 0.25, 0.4, 0.4, 0.5, 0.75, 1, 1, 1])


def test_bad_timing_is_refused():
    with pytest.raises(InputError, match="not both"):
        timing.frame_times(5, seconds=1.0)
    with pytest.raises(InputError, match="ease must be one of linear, smooth, in, out"):
        timing.frame_times(5, ease="bounce")
    with pytest.raises(InputError, match="hold must be a whole number"):
        timing.frame_times(5, hold=-1)
    with pytest.raises(InputError, match="fps must be a positive"):
        timing.frame_times(seconds=1.0, fps=0)
    with pytest.raises(InputError, match="seconds must be a positive"):
        timing.frame_times(seconds=-1.0)
    with pytest.raises(InputError, match="never go back"):
        timing.held([0.0, 0.5, 0.2], hold=1)


def test_export_eases_and_holds_as_frame_times_do(tmp_path):
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    m = morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=(5, 8, 2), features=False, correspond="none")
    path = morph.export(m, tmp_path / "m.pc2", np.linspace(0.0, 1.0, 5), ease="smooth", hold=1)
    data = np.frombuffer(pathlib.Path(path).read_bytes()[32:], "<f4").reshape(-1, len(m.source.vertices), 3)
    expected = m.vertices(timing.frame_times(5, ease="smooth", hold=1)).astype(np.float32)
    np.testing.assert_array_equal(data, expected)


def _meshes(folder):
    paths = []
    for name, mesh in (("box", trimesh.creation.box((2, 2, 2))), ("ball", trimesh.creation.icosphere(2)),
                       ("tall", trimesh.creation.box((1.0, 1.0, 3.0)))):
        paths.append(folder / f"{name}.stl")
        mesh.export(paths[-1])
    axis = folder / "axis.json"
    axis.write_text(json.dumps({"points": [[0, 0, -0.4], [0, 0, 0.4]]}))
    return [str(p) for p in paths], str(axis)


GRID = ["--sections", "5", "--angles", "12", "--cap-rings", "2", "--features", "none"]


def test_run_through_three_meshes(tmp_path, capsys):
    meshes, axis = _meshes(tmp_path)
    out = tmp_path / "out"
    code, stdout, err = run(capsys, "run", *meshes, *GRID, "--axis", axis, "--axis", "fit", "--axis", axis,
                            "--keys", "0,0.25,1", "--frames", "9", "--hold", "1", "--ease", "smooth",
                            "--animation", str(tmp_path / "seq.pc2"), "--out", str(out))
    assert code == 0, err
    assert "wrote 12 in-betweens" in stdout and "12 frames at 24 fps" in stdout
    manifest = json.loads((out / "manifest.json").read_text())
    times = [f["t"] for f in manifest["frames"]]
    np.testing.assert_allclose(times, timing.frame_times(9, ease="smooth", hold=1, keys=(0.0, 0.25, 1.0)))
    assert times.count(0.25) == 1  # held once at the middle key
    # The middle key is the ball, reached exactly; the first and last are the boxes.
    frames = [trimesh.load(out / f["file"], process=False) for f in manifest["frames"]]
    middle = frames[times.index(0.25)]
    radius = np.linalg.norm(middle.vertices - middle.vertices.mean(axis=0), axis=1)
    assert np.ptp(radius) < 0.05 * radius.mean()
    np.testing.assert_allclose(np.ptp(frames[-1].vertices, axis=0), [1.0, 1.0, 3.0], atol=1e-6)
    assert len({len(f.vertices) for f in frames}) == 1


def test_two_inputs_with_axis_twice_are_a_morph(tmp_path, capsys):
    meshes, axis = _meshes(tmp_path)
    first, second = tmp_path / "a", tmp_path / "b"
    assert run(capsys, "run", *meshes[:2], *GRID, "--axis", axis, "--axis", axis, "--frames", "3", "--quiet",
               "--out", str(first))[0] == 0
    assert run(capsys, "run", *meshes[:2], *GRID, "--source-axis", axis, "--target-axis", axis, "--frames", "3",
               "--quiet", "--out", str(second))[0] == 0
    for name in ("frame_0000.ply", "frame_0001.ply", "frame_0002.ply", "manifest.json"):
        assert (first / name).read_bytes() == (second / name).read_bytes()


@pytest.mark.parametrize("argv, words", [
    (["MESH0"], ["two or more meshes, got 1"]),
    (["MESH0", "MESH1", "MESH2", "--axis", "AXIS"], ["--axis given 1 times for 3 meshes"]),
    (["MESH0", "MESH1", "MESH2", "--source-axis", "AXIS"], ["--axis once per mesh"]),
    (["MESH0", "MESH1", "MESH2", "--keys", "0,0.7,0.5"], ["strictly increasing"]),
    (["MESH0", "MESH1", "MESH2", "--keys", "0,1"], ["one time per object: 3 objects"]),
    (["MESH0", "MESH1", "--frames", "3", "--seconds", "1"], ["not both"]),
    (["MESH0", "MESH1", "--hold", "-2"], ["hold must be"]),
])
def test_bad_runs_are_one_line_errors(tmp_path, capsys, argv, words):
    meshes, axis = _meshes(tmp_path)
    names = {"MESH0": meshes[0], "MESH1": meshes[1], "MESH2": meshes[2], "AXIS": axis}
    code, _, err = run(capsys, "run", *[names.get(a, a) for a in argv], *GRID, "--out", str(tmp_path / "out"))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("morph: error: "), err
    for word in words:
        assert word in lines[0]
