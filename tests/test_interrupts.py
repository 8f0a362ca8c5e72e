"""Ctrl-C and SIGTERM sent to a real ``morph`` process at any moment: one line, exit 130
(143 for SIGTERM), no traceback, only complete files left."""

import os
import signal
import subprocess
import sys
import time

import pytest
import trimesh

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

#: A grid and frames enough that a whole run lasts about 10 s on a CPU (the tests stop it sooner).
GRID = ["--sections", "128", "--angles", "192", "--cap-rings", "8", "--frames", "101"]


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    source, target = folder / "ball.ply", folder / "box.ply"
    trimesh.creation.icosphere(3).export(source)
    trimesh.creation.box().export(target)
    return str(source), str(target)


def start(meshes, out, *extra):
    command = [sys.executable, "-m", "morph", "run", *meshes, "--out", str(out), "--quiet", *GRID, *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def handlers_installed(process, timeout=20):
    """Wait until ``process`` catches SIGTERM: morph's handlers are in (its first code after
    Python's own start-up, where a signal is still Python's to handle), then True."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        try:
            with open(f"/proc/{process.pid}/status") as fh:
                caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
        except (OSError, StopIteration):
            return True  # no /proc: the delay counts from the start
        if caught & (1 << (signal.SIGTERM - 1)):
            return True
        time.sleep(0.002)
    return False


def leftovers(folder):
    """Partial files: the ``.part`` and ``.tmp`` names files are written under before their rename."""
    return [name for _, _, names in os.walk(folder) for name in names if name.endswith((".part", ".tmp"))]


def assert_interrupted(process, out, status=130):
    _, err = process.communicate(timeout=30)
    lines = err.strip().splitlines()
    assert process.returncode == status, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("morph: interrupted") and lines[0] != "morph: interrupted", err
    assert leftovers(out) == []
    return lines[0]


@pytest.mark.parametrize("delay", [0.05, 0.5, 1.5, 3.0])
def test_ctrl_c_at_any_moment_ends_with_one_line(meshes, tmp_path, delay):
    process = start(meshes, tmp_path / "out")
    assert handlers_installed(process)
    time.sleep(delay)
    if process.poll() is not None:
        pytest.fail(f"the run ended before the signal: {process.communicate()}")
    process.send_signal(signal.SIGINT)
    line = assert_interrupted(process, tmp_path / "out")
    if delay < 0.5:
        assert line == "morph: interrupted while starting up"


def test_sigterm_ends_with_one_line(meshes, tmp_path):
    process = start(meshes, tmp_path / "out")
    assert handlers_installed(process)
    time.sleep(2.0)
    process.send_signal(signal.SIGTERM)
    assert_interrupted(process, tmp_path / "out", status=143)


def test_ctrl_c_while_writing_says_how_many_frames(meshes, tmp_path):
    out = tmp_path / "out"
    process = start(meshes, out, "--frames", "400", "--no-check")
    deadline = time.monotonic() + 25
    while not (out / "frame_0001.ply").exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.01)
    process.send_signal(signal.SIGINT)
    line = assert_interrupted(process, out)
    assert " of 400 frames" in line and "--resume" in line
    written = [name for name in os.listdir(out) if name.startswith("frame_")]
    assert all(trimesh.load(out / name).vertices.shape[0] > 0 for name in written[:3])


@pytest.mark.parametrize("argv, expected", [
    (["python", "-m", "morph", "run", "a", "b"], True),
    (["python", "-X", "dev", "-u", "-m", "morph"], True),
    (["python", "-mmorph"], True),
    (["python", "/usr/local/bin/morph", "run"], True),
    (["python", "-m", "other_tool", "-m", "morph"], False),
    (["python", "-c", "import morph"], False),
    (["python", "script.py", "morph"], False),
    (["python", "-m", "pytest"], False),
])
def test_handlers_are_installed_only_for_the_morph_command(argv, expected):
    from morph._entry import is_command_line

    assert is_command_line(argv) is expected


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_manifest_write_leaves_it_whole(tmp_path, monkeypatch, signum):
    """A signal that comes while the manifest is written (here: in the middle of json.dump)
    is handled once it is in place: the manifest is complete and no ``.part`` is left."""
    import json

    from morph import _entry, output

    real_dump = json.dump
    sent = []

    def dump_with_a_signal(data, fh, **kwargs):
        fh.write("{")  # half a file on disk, then the signal
        fh.flush()
        os.kill(os.getpid(), signum)
        sent.append(signum)
        fh.seek(0)
        real_dump(data, fh, **kwargs)

    monkeypatch.setattr(output.json, "dump", dump_with_a_signal)
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _entry.arm()  # the morph command's handlers: a signal raises KeyboardInterrupt
    try:
        with pytest.raises(KeyboardInterrupt):
            output._write_json(str(tmp_path / "manifest.json"), {"frames": [{"file": "frame_0000.ply"}] * 100})
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _entry._received["signal"] = None
    assert sent == [signum]
    monkeypatch.setattr(output.json, "dump", real_dump)
    assert json.loads((tmp_path / "manifest.json").read_text())["frames"][99] == {"file": "frame_0000.ply"}
    assert leftovers(tmp_path) == []


def test_a_signal_in_a_destructor_is_not_printed_as_ignored(monkeypatch):
    """A KeyboardInterrupt raised by the signal handler inside a destructor (Warp's Mesh.__del__
    when the collector runs) cannot propagate; it is recorded and raised again by the next
    step, so it is not printed; any other unraisable exception still is."""
    import types

    from morph import _entry

    seen = []
    monkeypatch.setitem(_entry._hooks, "previous", seen.append)
    monkeypatch.setitem(_entry._received, "signal", signal.SIGINT)
    interrupt = types.SimpleNamespace(exc_value=KeyboardInterrupt())
    other = types.SimpleNamespace(exc_value=ValueError("a real fault"))
    _entry._quiet_unraisable(interrupt)
    _entry._quiet_unraisable(other)
    assert seen == [other]
    monkeypatch.setitem(_entry._received, "signal", None)
    _entry._quiet_unraisable(interrupt)  # no signal came: a KeyboardInterrupt of its own is shown
    assert seen == [other, interrupt]
