"""The conventions of a Python package: licence and metadata, version, type markers,
silence by default (no Warp start-up noise, a logger with no output until configured)."""

import logging
import os
import pathlib
import subprocess
import sys

import pytest

import morph
from morph import device, log
from morph.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: What Warp's native library writes on a machine without a CUDA driver (Warp 1.20).
NO_DRIVER = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be available.\n"


def pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 and later
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def python(*args, **env):
    """Run a fresh interpreter on ``args`` with the test environment plus ``env``, the
    library's own variable removed unless given; returns the completed process."""
    environ = {k: v for k, v in os.environ.items() if k != device.SHOW_WARP_MESSAGES}
    environ.update(env)
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=environ, timeout=300)


def test_licence_file_and_metadata_agree():
    meta = pyproject()
    project = meta["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License\n") and "Copyright (c) 2026 The axismorph authors" in text
    # setuptools takes SPDX expressions from 77 on, and refuses a licence classifier beside one.
    assert "setuptools>=77" in meta["build-system"]["requires"]
    assert not [c for c in project["classifiers"] if c.startswith("License ::")]
    assert any(c.startswith("Programming Language :: Python :: 3.") for c in project["classifiers"])
    assert project["keywords"]


def test_every_package_in_the_tree_is_installed():
    """A folder of code left out of pyproject's package list installs without it: a plain
    ``pip install .`` then fails on import."""
    listed = set(pyproject()["tool"]["setuptools"]["packages"])
    found = {".".join(path.parent.relative_to(ROOT).parts)
             for top in ("morph", "kernels", "viewer") for path in (ROOT / top).rglob("__init__.py")}
    assert found == listed


def test_type_markers_are_in_the_packages_and_shipped():
    package_data = pyproject()["tool"]["setuptools"]["package-data"]
    for package in ("morph", "viewer"):
        assert (ROOT / package / "py.typed").is_file()
        assert "py.typed" in package_data[package]


def test_version_comes_from_the_package_metadata():
    from importlib.metadata import version

    assert morph.__version__ == version("axismorph") == pyproject()["project"]["version"]


def test_the_command_line_prints_its_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"morph {morph.__version__}\n"


HEAVY = ("warp", "trimesh", "scipy")


def test_importing_the_package_loads_none_of_its_heavy_dependencies():
    result = python("-c", f"import sys, morph; print([m for m in {HEAVY!r} if m in sys.modules])")
    assert result.returncode == 0 and result.stdout == "[]\n", result.stderr


def test_public_names_load_on_first_use_and_stay_what_they_name():
    code = ("import sys, types, morph\n"
            "assert 'warp' not in sys.modules\n"
            "assert callable(morph.Morph) and 'warp' in sys.modules\n"
            "import morph.check, morph.export, morph.io\n"
            "assert not isinstance(morph.check, types.ModuleType) and morph.check.__module__ == 'morph.check'\n"
            "assert not isinstance(morph.export, types.ModuleType) and morph.export.__module__ == 'morph.export'\n"
            "assert isinstance(morph.io, types.ModuleType) and morph.io.__name__ == 'morph.io'\n"
            "from morph import *\n"
            "assert set(morph.__all__) <= set(dir(morph))\n"
            "try:\n"
            "    morph.no_such_name\n"
            "except AttributeError as exc:\n"
            "    print(exc)\n")
    result = python("-c", code)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "module 'morph' has no attribute 'no_such_name'\n"


def test_help_needs_none_of_the_heavy_imports():
    code = ("import sys\n"
            "sys.argv = ['morph', '--help']\n"
            "from morph import _entry\n"
            "status = _entry.run()\n"
            f"print(status, [m for m in {HEAVY!r} if m in sys.modules], file=sys.stderr)\n")
    result = python("-c", code)
    assert result.returncode == 0 and "usage: morph" in result.stdout
    assert result.stderr == "0 []\n"


@pytest.mark.parametrize("args, expected", [
    ([], True), (["--help"], True), (["run", "-h"], True), (["--version"], True),
    (["run", "a.ply", "b.ply", "--out", "x"], False), (["info", "--", "--help"], False),
])
def test_text_only_command_lines(args, expected):
    from morph._entry import only_text

    assert only_text(args) is expected


def test_the_library_writes_nothing_on_stderr_unasked():
    """Sampling, a morph and its in-betweens in a fresh interpreter: Warp starts there
    (saying on a CPU-only machine that it found no CUDA driver), the logger is not configured."""
    code = ("import morph\n"
            "box, cone = morph.shapes.box(), morph.shapes.cone()\n"
            "morph.sample(box.mesh, box.axis, grid=morph.Grid(7, 16, 3))\n"
            "m = morph.Morph(box.mesh, cone.mesh, box.axis, cone.axis, grid=morph.Grid(8, 16, 3))\n"
            "print(m.vertices([0.0, 1.0]).shape)\n")
    result = python("-c", code)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "(2, 226, 3)\n"  # a faithful morph: no SamplingWarning either
    assert result.stderr == ""


def test_warp_messages_show_when_asked():
    native = python("-c", "import warp; warp.init()")
    if NO_DRIVER not in native.stderr:
        pytest.skip("Warp finds a CUDA driver here: it has no start-up line to hide")
    shown = python("-c", "import morph; morph.device.resolve()", AXISMORPH_WARP_MESSAGES="1")
    assert shown.returncode == 0 and NO_DRIVER in shown.stderr
    quiet = python("-m", "morph", "info", "missing.ply")
    verbose = python("-m", "morph", "info", "missing.ply", "--verbose")
    assert NO_DRIVER not in quiet.stderr and NO_DRIVER in verbose.stderr


def test_warp_start_up_drops_only_the_no_driver_line(monkeypatch, capfd):
    def init():  # as Warp's native library does: straight to file descriptor 2
        os.write(2, (NO_DRIVER + "Warp CUDA error: Could not open libcuda.so.\n"
                     "Warp CUDA error: Warp requires CUDA driver 12.0 or higher\n").encode())

    monkeypatch.setattr(device.wp, "init", init)
    monkeypatch.delenv(device.SHOW_WARP_MESSAGES, raising=False)
    device._init.__wrapped__()
    assert capfd.readouterr().err == "Warp CUDA error: Warp requires CUDA driver 12.0 or higher\n"
    monkeypatch.setenv(device.SHOW_WARP_MESSAGES, "1")
    device._init.__wrapped__()
    assert capfd.readouterr().err.startswith(NO_DRIVER)


def test_timed_logs_the_step_its_fields_and_nothing_on_an_error(caplog):
    caplog.set_level(logging.DEBUG, logger="axismorph")
    with log.timed("adding", a=1) as fields:
        fields["b"] = 2
    with pytest.raises(ZeroDivisionError), log.timed("dividing"):
        1 / 0
    [record] = caplog.records
    assert record.name == "axismorph" and record.levelno == logging.DEBUG
    assert record.getMessage().startswith("adding took ") and record.getMessage().endswith(" s (a=1, b=2)")


def test_a_morph_logs_its_steps(caplog):
    caplog.set_level(logging.DEBUG, logger="axismorph")
    box, cone = morph.shapes.box(), morph.shapes.cone(sections=8)
    m = morph.Morph(box.mesh, cone.mesh, box.axis, cone.axis, grid=morph.Grid(4, 8, 1), device="cpu")
    m.vertices([0.0, 0.5, 1.0])
    messages = [r.getMessage() for r in caplog.records if r.name == "axismorph"]
    ours = ["sampling the source", "sampling the target", "common topology", "interpolation"]
    # The sampling logs steps of its own in between.
    assert [step for step in (message.split(" took ")[0] for message in messages) if step in ours] == ours
    assert "times=3, vertices=50" in messages[-1]


def test_the_logger_is_silent_until_configured():
    assert any(isinstance(h, logging.NullHandler) for h in log.logger.handlers)
    # With no handler of its own, Python's last resort would print warnings on stderr.
    result = python("-c", "from morph.log import logger; logger.warning('not for the user')")
    assert result.returncode == 0 and result.stderr == ""
