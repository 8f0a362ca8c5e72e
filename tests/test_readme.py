"""The README's examples run as written, in order, in an empty folder, and it stays short."""

import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 250
SETUP = "pip install . && morph demo"


def blocks(language):
    """The README's fenced blocks of ``language``, in order, as strings."""
    return re.findall(rf"^```{language}\n(.*?)^```", README.read_text(encoding="utf-8"), re.S | re.M)


def commands(block):
    """The lines of a shell block, backslash continuations joined."""
    return [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def ci_test_command():
    """The command ``.ci/run`` tests with, as the README spells it: ``pip install -e`` of the
    same target, then its pytest line without ``-q``."""
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    target = re.search(r"pip install .*-e (\S+)", script).group(1)
    test = re.search(r"^(python -m pytest)\b", script, re.M).group(1)
    return f"pip install -e {target} && {test}"


def env():
    # The child finds the project's packages whether or not it is installed.
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def egl_available():
    viewer = pytest.importorskip("viewer")
    return viewer.context_available()[0]


def run(args, cwd, timeout=300):
    proc = subprocess.run(args, cwd=cwd, env=env(), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def quick_start(tmp_path_factory):
    """An empty folder in which the README's Python blocks ran, concatenated in order, in a
    fresh interpreter; ``(folder, whether the image block ran)``."""
    folder = tmp_path_factory.mktemp("readme")
    code = blocks("python")
    images = egl_available()
    if not images:
        code = [block for block in code if "viewer" not in block]
    run([sys.executable, "-c", "\n".join(code)], folder)
    return folder, images


def test_readme_is_short_and_keeps_the_setup_commands():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= MAX_LINES
    shell = [command for block in blocks("bash") for command in commands(block)]
    assert SETUP in shell
    assert ci_test_command() == 'pip install -e ".[test]" && python -m pytest'
    assert ci_test_command() in shell


def test_readme_python_blocks_run_in_an_empty_folder(quick_start):
    folder, images = quick_start
    assert blocks("python")
    assert (folder / "half.ply").is_file()
    if not images:
        pytest.skip("no headless EGL context: the image block was left out")
    assert sorted(p.name for p in (folder / "frames").iterdir()) == [f"frame_{k:04d}.png" for k in range(5)]
    assert (folder / "sheet.png").is_file()


def test_readme_command_line_quick_start_runs(quick_start):
    folder, _ = quick_start
    lines = [c for block in blocks("bash") for c in commands(block) if c.startswith("morph ")]
    assert lines, "no morph command lines in the README's bash blocks"
    for line in lines:
        run([sys.executable, "-m", "morph", *shlex.split(line)[1:]], folder)
    assert (folder / "cube-to-cone" / "manifest.json").is_file()
    assert len(list((folder / "cube-to-cone").glob("frame_*.ply"))) == 5


def test_morph_demo_runs_as_the_readme_says(tmp_path):
    """``morph demo`` (the set-up command's second half): 11 meshes in morph-demo/, and with
    EGL frames, a contact sheet and a video in morph-demo/render/."""
    render = egl_available()
    run([sys.executable, "-m", "morph", "demo", *([] if render else ["--no-render"])], tmp_path)
    assert len(list((tmp_path / "morph-demo").glob("frame_*.ply"))) == 11
    if render:
        assert (tmp_path / "morph-demo" / "render" / "contact_sheet.png").is_file()
