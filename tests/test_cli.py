import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from morph.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *words):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("morph: error: "), err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0]


def test_demo_writes_the_in_betweens(tmp_path, capsys):
    out = tmp_path / "demo"
    code, stdout, _ = run(capsys, "demo", "--out", str(out), "--frames", "3", "--quiet", "--no-render")
    assert code == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == ["frame_0000.ply", "frame_0001.ply", "frame_0002.ply", "manifest.json"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert [f["t"] for f in manifest["frames"]] == [0.0, 0.5, 1.0]
    assert manifest["grid"] == {"sections": 7, "angles": 16, "cap_rings": 3}
    first, last = (trimesh.load(out / f, process=False) for f in ("frame_0000.ply", "frame_0002.ply"))
    assert len(first.vertices) == 16 * (7 + 6) + 2
    np.testing.assert_array_equal(first.faces, last.faces)
    assert first.is_watertight and first.volume > 0
    # The source is the cube (extent 2 on every side), the target the cone (2 tall, 2 wide).
    np.testing.assert_allclose(np.ptp(first.vertices, axis=0), [2, 2, 2], atol=0.05)
    assert not np.allclose(first.vertices, last.vertices)


def test_a_first_run_says_the_kernels_are_being_compiled(tmp_path, capsys, monkeypatch):
    """Where Warp's cache holds none of the package's kernels, a command on a terminal says,
    before its first kernel launch, that it compiles them (a first run spends tens of seconds
    there before any other line); otherwise, piped, quiet, or ended by bad input before any
    launch, not."""
    from morph import device

    said = "compiling the Warp kernels for this machine"
    assert run(capsys, "demo", "--out", str(tmp_path / "first"), "--frames", "2", "--no-render")[0] == 0
    assert device.project_cache_entries()  # compiled by now, if not before
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "warm"), "--frames", "2", "--no-render")
    assert code == 0 and said not in err
    monkeypatch.setattr(device, "project_cache_entries", lambda: [])
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "piped"), "--frames", "2", "--no-render")
    assert code == 0 and said not in err  # stderr is not a terminal: the command's own lines only
    monkeypatch.setattr(device, "_on_terminal", lambda stream: True)
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "cold"), "--frames", "2", "--no-render")
    assert code == 0 and err.startswith(f"morph: {said}") and err.count(said) == 1
    # Bad input ends before any kernel runs: its one line only.
    code, _, err = run(capsys, "run", str(tmp_path / "nowhere.obj"), str(tmp_path / "nowhere.obj"), "--out",
                       str(tmp_path / "bad"))
    assert_one_line_error(code, err, "nowhere.obj")
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "quiet"), "--frames", "2", "--no-render", "--quiet")
    assert code == 0 and said not in err


def test_run_with_axis_files_and_formats(tmp_path, capsys):
    box = trimesh.creation.box((2, 2, 2))
    ball = trimesh.creation.icosphere(3)
    box.export(tmp_path / "box.stl")
    ball.export(tmp_path / "ball.off")
    (tmp_path / "axis.json").write_text(json.dumps({"points": [[0, 0, -0.4], [0, 0, 0.4]]}))
    code, stdout, _ = run(capsys, "run", str(tmp_path / "box.stl"), str(tmp_path / "ball.off"),
                          "--source-axis", str(tmp_path / "axis.json"), "--target-axis", str(tmp_path / "axis.json"),
                          "--sections", "5", "--angles", "12", "--cap-rings", "2", "--frames", "4",
                          "--format", "obj", "--out", str(tmp_path / "out"))
    assert code == 0
    assert "wrote 4 in-betweens (110 vertices" in stdout
    assert len(list((tmp_path / "out").glob("frame_*.obj"))) == 4


def test_info_reports_vertices_misses_and_fidelity(tmp_path, capsys):
    trimesh.creation.icosphere(3).export(tmp_path / "ball.ply")
    code, stdout, _ = run(capsys, "info", str(tmp_path / "ball.ply"), "--sections", "8", "--angles", "16",
                          "--cap-rings", "3")
    assert code == 0
    table = dict(re.split(r"\s{2,}", line.strip(), maxsplit=1) for line in stdout.strip().splitlines())
    assert table["sampling vertices"] == "226"
    assert table["misses"] == "0"
    hausdorff = float(re.search(r"Hausdorff ([0-9.e-]+)", table["fidelity (/ diagonal)"]).group(1))
    assert 0 < hausdorff < 0.05


def test_info_says_what_to_try_where_the_sampling_misrepresents_the_object(tmp_path, capsys):
    """A ball on a coarse grid is told which finer grid to try, as Python and the command
    line spell it; on a fine enough one there is nothing to try."""
    trimesh.creation.icosphere(3).export(tmp_path / "ball.ply")
    code, stdout, _ = run(capsys, "info", str(tmp_path / "ball.ply"), "--sections", "3", "--angles", "6",
                          "--cap-rings", "1")
    table = dict(re.split(r"\s{2,}", line.strip(), maxsplit=1) for line in stdout.strip().splitlines())
    assert code == 0 and float(re.search(r"Hausdorff ([0-9.e-]+)", table["fidelity (/ diagonal)"]).group(1)) > 0.01
    assert "a finer grid (Grid(6, 12, 2); --sections 6 --angles 12 --cap-rings 2)" in table["what to try"]
    code, stdout, _ = run(capsys, "info", str(tmp_path / "ball.ply"), "--sections", "32", "--angles", "64",
                          "--cap-rings", "8")
    table = dict(re.split(r"\s{2,}", line.strip(), maxsplit=1) for line in stdout.strip().splitlines())
    assert code == 0 and table["verdict"] == "clean" and "what to try" not in table


def test_missing_file_is_one_line_and_status_2(tmp_path, capsys):
    code, _, err = run(capsys, "run", str(tmp_path / "nope.obj"), str(tmp_path / "nope2.obj"), "--out", str(tmp_path))
    assert_one_line_error(code, err, "mesh file not found", "nope.obj")


def test_malformed_axis_json_is_one_line_and_status_2(tmp_path, capsys):
    trimesh.creation.icosphere(2).export(tmp_path / "ball.ply")
    (tmp_path / "axis.json").write_text('{"points": [[0, 0, 0], [0, 0]]}')
    code, _, err = run(capsys, "run", str(tmp_path / "ball.ply"), str(tmp_path / "ball.ply"),
                       "--source-axis", str(tmp_path / "axis.json"), "--out", str(tmp_path / "o"))
    assert_one_line_error(code, err, "axis file", "axis.json")


def test_axis_outside_the_mesh_is_one_line_and_status_2(tmp_path, capsys):
    trimesh.creation.icosphere(2).export(tmp_path / "ball.ply")
    (tmp_path / "axis.json").write_text('{"points": [[3, 0, 0], [3, 0, 1]]}')
    code, _, err = run(capsys, "run", str(tmp_path / "ball.ply"), str(tmp_path / "ball.ply"),
                       "--target-axis", str(tmp_path / "axis.json"), "--out", str(tmp_path / "o"))
    assert_one_line_error(code, err, "target:", "the axis leaves the object")
    assert not (tmp_path / "o").exists()


def test_bad_arguments_are_one_line(capsys):
    code, _, err = run(capsys, "demo", "--sections", "many")
    assert_one_line_error(code, err, "--sections")
    code, _, err = run(capsys, "demo", "--sections", "1")
    assert_one_line_error(code, err, "sections must be at least 2")


def test_the_console_script_runs_as_a_module(tmp_path):
    env = dict(os.environ)
    result = subprocess.run([sys.executable, "-m", "morph", "info", str(tmp_path / "missing.ply")],
                            capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"morph: error: mesh file not found: {tmp_path / 'missing.ply'}"]


EGL, EGL_REASON = __import__("viewer").context_available()
needs_egl = pytest.mark.skipif(not EGL, reason=f"no headless EGL context can be created here: {EGL_REASON}")


#: MP4 where imageio-ffmpeg is installed, else a GIF.
VIDEOS = {"morph.mp4", "morph.gif"}


@needs_egl
def test_demo_renders_frames_a_contact_sheet_and_a_video(tmp_path, capsys):
    out = tmp_path / "demo"
    code, stdout, _ = run(capsys, "demo", "--out", str(out), "--frames", "3", "--size", "160x90")
    assert code == 0
    render = sorted(p.name for p in (out / "render").iterdir())
    assert render[:4] == ["contact_sheet.png", "frame_0000.png", "frame_0001.png", "frame_0002.png"]
    assert render[-1] in VIDEOS
    assert "rendered 3 frames at 160x90" in stdout and "checked 3 in-betweens: no problems" in stdout


@needs_egl
def test_gallery_and_info_image(tmp_path, capsys):
    """The gallery command writes the figures asked for (every one: tests/test_viewer.py)."""
    code, stdout, _ = run(capsys, "gallery", "--out", str(tmp_path / "g"), "--size", "96x72", "--figures", "13", "3")
    assert code == 0 and "wrote 2 figures" in stdout
    assert sorted(p.name for p in (tmp_path / "g").glob("figure_*.png")) == ["figure_03.png", "figure_13.png"]
    code, _, err = run(capsys, "gallery", "--out", str(tmp_path / "h"), "--figures", "3", "4", "99")
    assert_one_line_error(code, err, "there is no figure 4, 99; the figures are 3, 7")
    assert not (tmp_path / "h").exists()
    trimesh.creation.icosphere(3).export(tmp_path / "ball.ply")
    code, stdout, _ = run(capsys, "info", str(tmp_path / "ball.ply"), "--sections", "6", "--angles", "12",
                          "--cap-rings", "2", "--image", str(tmp_path / "ball.png"))
    assert code == 0 and (tmp_path / "ball.png").stat().st_size > 1000
    assert "verdict" in stdout and "clean" in stdout


def test_bad_size_is_one_line(capsys):
    code, _, err = run(capsys, "demo", "--size", "big")
    assert_one_line_error(code, err, "expected a size like 1920x1080")


@needs_egl
def test_info_image_shows_the_problems_in_their_colours(tmp_path, capsys):
    import viewer

    ball = trimesh.creation.icosphere(3)
    holed = ball.copy()
    holed.update_faces(holed.triangles_center[:, 2] < 0.9)
    blue = np.array([round(255 * c) for c in (0.10, 0.35, 0.95)])
    counts = {}
    for name, mesh in (("ball", ball), ("holed", holed)):
        mesh.export(tmp_path / f"{name}.ply")
        code, _, _ = run(capsys, "info", str(tmp_path / f"{name}.ply"), "--axis", str(_axis_file(tmp_path)),
                         "--sections", "6", "--angles", "16", "--cap-rings", "3", "--image", str(tmp_path / f"{name}.png"))
        assert code == 0
        image = viewer.read_png(tmp_path / f"{name}.png")
        counts[name] = int((np.abs(image.astype(int) - blue).max(axis=2) <= 12).sum())
    assert counts["ball"] == 0 and counts["holed"] > 20  # filled (missed) vertices are drawn blue


def _axis_file(folder):
    path = folder / "axis.json"
    path.write_text('{"points": [[0, 0, -0.3], [0, 0, 0.3]]}')
    return path


@pytest.mark.parametrize("command", [["demo"], ["run", "a.ply", "b.ply", "--out", "o"], ["info", "a.ply"],
                                     ["gallery", "--out", "g"]])
def test_verbose_and_quiet_before_or_after_the_subcommand(command):
    from morph.cli import build_parser

    def parsed(*argv):
        args = build_parser().parse_args(list(argv))
        return args.verbose, args.quiet

    assert parsed(*command) == (False, False)
    assert parsed("--verbose", *command) == (True, False)
    assert parsed(*command, "--verbose") == (True, False)
    assert parsed("--quiet", *command) == (False, True)
    assert parsed(*command, "--quiet") == (False, True)
    # Given before the subcommand, an option is not reset by the subcommand's default.
    assert parsed("--verbose", *command, "--quiet") == (True, True)


def test_quiet_before_the_subcommand_silences_it(tmp_path, capsys):
    argv = ["demo", "--frames", "2", "--no-render", "--no-check"]
    code, stdout, _ = run(capsys, *argv, "--out", str(tmp_path / "a"))
    assert code == 0 and "wrote 2 in-betweens" in stdout
    code, stdout, _ = run(capsys, "--quiet", *argv, "--out", str(tmp_path / "b"))
    assert code == 0 and stdout == ""
    assert len(list((tmp_path / "b").glob("frame_*.ply"))) == 2


@pytest.mark.parametrize("where", ["before", "after"])
def test_verbose_shows_the_library_log_on_stderr(tmp_path, capsys, where):
    from morph.log import logger

    def demo(out, *verbose):
        argv = ["demo", "--out", str(tmp_path / out), "--frames", "2", "--no-render", "--no-check", "--quiet"]
        return run(capsys, *(verbose + tuple(argv) if where == "before" else tuple(argv) + verbose))

    handlers, level = list(logger.handlers), logger.level
    code, stdout, err = demo("verbose", "--verbose")
    assert code == 0 and stdout == ""
    assert "morph: sampling the source took " in err and "morph: interpolation took " in err
    # The handler is the command's own: gone, with the logger's level, once it returns.
    assert logger.handlers == handlers and logger.level == level
    code, _, err = demo("plain")
    assert code == 0 and "took" not in err
