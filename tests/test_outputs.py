"""The output folder of ``morph demo`` and ``morph run``: resume only the same sequence, overwrite
only what an earlier run wrote, one run at a time, and the user's file-system faults as exit 2."""

import errno
import fcntl
import gc
import hashlib
import json
import os
import subprocess
import time

import numpy as np
import pytest
import trimesh

import morph
import viewer
from morph import output
from morph.cli import main

EGL, EGL_REASON = viewer.context_available()


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    return (code, *capsys.readouterr())


def demo_args(out, *extra, frames=4):
    return ("demo", "--out", out, "--frames", frames, "--quiet", "--no-render", "--no-check", *extra)


def digests(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one_line_error(code, err, *words):
    lines = [line for line in err.strip().splitlines() if not line.startswith("morph: warning: ")]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("morph: error: "), err
    for word in words:
        assert word in lines[0], lines[0]


def stop_after(monkeypatch, count, error):
    """Make output.write_mesh raise ``error`` once ``count`` frames are written."""
    written, real = [], output.write_mesh

    def flaky(mesh, path):
        if len(written) == count:
            raise error
        real(mesh, path)
        written.append(path)

    monkeypatch.setattr(output, "write_mesh", flaky)
    return real


@pytest.fixture
def inputs(tmp_path):
    """A box, a ball and an axis file, and the ``morph run`` arguments on them (small grid)."""
    trimesh.creation.box((2, 2, 2)).export(tmp_path / "a.ply")
    trimesh.creation.icosphere(2).export(tmp_path / "b.ply")
    (tmp_path / "axis.json").write_text('{"points": [[0, 0, -0.3], [0, 0, 0.3]]}')

    def args(out, *extra):
        return ("run", tmp_path / "a.ply", tmp_path / "b.ply", "--source-axis", tmp_path / "axis.json",
                "--target-axis", tmp_path / "axis.json", "--sections", "5", "--angles", "12", "--cap-rings", "2",
                "--frames", "5", "--quiet", "--no-check", "--out", out, *extra)

    return args


# --- 1. --resume continues only the same sequence ---------------------------------------------


@pytest.mark.parametrize("change", ["target file", "axis file", "anchor", "features", "through"])
def test_resume_refuses_a_sequence_whose_inputs_or_options_changed(tmp_path, capsys, monkeypatch, inputs, change):
    out = tmp_path / "out"
    real = stop_after(monkeypatch, 2, KeyboardInterrupt)
    assert run(capsys, *inputs(out))[0] == 130
    monkeypatch.setattr(output, "write_mesh", real)
    before = digests(out)
    extra = ()
    if change == "target file":
        trimesh.creation.icosphere(3).export(tmp_path / "b.ply")
    elif change == "axis file":
        (tmp_path / "axis.json").write_text('{"points": [[0, 0, -0.2], [0, 0, 0.3]]}')
    else:
        extra = {"anchor": ("--anchor", "middle"), "features": ("--features", "none"),
                 "through": ("--through", "flow")}[change]
    code, _, err = run(capsys, *inputs(out, "--resume", *extra))
    one_line_error(code, err, "different sequence", "--overwrite")
    assert digests(out) == before


def test_the_fingerprint_covers_in_memory_inputs_and_times(cube):
    m = morph.Morph(cube, trimesh.creation.cone(1.0, 2.0), [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]],
                    grid=morph.Grid(7, 16, 3))
    times = np.linspace(0, 1, 3)
    base = output.fingerprint(m, times, "ply", {"source": np.zeros((4, 3))})
    assert base == output.fingerprint(m, times, "ply", {"source": np.zeros((4, 3))})
    assert base["inputs"] != output.fingerprint(m, times, "ply", {"source": np.ones((4, 3))})["inputs"]
    assert base["times"] != output.fingerprint(m, times ** 2, "ply", {"source": np.zeros((4, 3))})["times"]
    assert base["format"] != output.fingerprint(m, times, "obj", {"source": np.zeros((4, 3))})["format"]


def test_resume_after_the_same_inputs_finishes_the_sequence(tmp_path, capsys, monkeypatch, inputs):
    clean = tmp_path / "clean"
    assert run(capsys, *inputs(clean))[0] == 0
    out = tmp_path / "out"
    real = stop_after(monkeypatch, 2, KeyboardInterrupt)
    assert run(capsys, *inputs(out))[0] == 130
    monkeypatch.setattr(output, "write_mesh", real)
    assert run(capsys, *inputs(out, "--resume"))[0] == 0
    assert digests(out) == digests(clean)


# --- 2. --overwrite removes what the earlier run wrote, and only that ----------------------------


def test_overwrite_with_fewer_frames_leaves_nothing_of_the_earlier_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(capsys, *demo_args(out, "--animation", out / "morph.glb", frames=5))[0] == 0
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "frame_0009.ply").write_text("also mine")
    assert run(capsys, *demo_args(out, "--overwrite", frames=2))[0] == 0
    assert sorted(digests(out)) == ["frame_0000.ply", "frame_0001.ply", "manifest.json", "mine/frame_0009.ply",
                                    "notes.txt"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["written"] == ["frame_0000.ply", "frame_0001.ply"]


def test_a_resumed_run_keeps_the_record_of_what_the_first_run_wrote(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(capsys, *demo_args(out, "--animation", out / "morph.glb", frames=3))[0] == 0
    (out / "frame_0001.ply").write_bytes(b"")
    assert run(capsys, *demo_args(out, "--resume", frames=3))[0] == 0
    assert "morph.glb" in json.loads((out / "manifest.json").read_text())["written"]
    # Resumed with the same --animation, the run writes it again; a file it did not write stays refused.
    assert run(capsys, *demo_args(out, "--resume", "--animation", out / "morph.glb", frames=3))[0] == 0
    (tmp_path / "mine.glb").write_bytes(b"mine")
    code, _, err = run(capsys, *demo_args(out, "--resume", "--animation", tmp_path / "mine.glb", frames=3))
    one_line_error(code, err, "already exists")
    assert (tmp_path / "mine.glb").read_bytes() == b"mine"
    assert run(capsys, *demo_args(out, "--overwrite", frames=2))[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["frame_0000.ply", "frame_0001.ply", "manifest.json"]


@pytest.mark.skipif(not EGL, reason=f"no headless EGL context can be created here: {EGL_REASON}")
def test_overwrite_removes_the_earlier_renders(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, _ = run(capsys, "demo", "--out", out, "--frames", "3", "--quiet", "--no-check", "--size", "32x24")
    assert code == 0 and (out / "render" / "contact_sheet.png").exists()
    assert "render/" in json.loads((out / "manifest.json").read_text())["written"]
    assert run(capsys, *demo_args(out, "--overwrite", frames=2))[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["frame_0000.ply", "frame_0001.ply", "manifest.json"]


# --- 3. a damaged frame is rewritten by --resume ------------------------------------------------


def test_resume_rewrites_a_frame_truncated_after_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(capsys, *demo_args(out))[0] == 0
    before = digests(out)
    frames = json.loads((out / "manifest.json").read_text())["frames"]
    assert all(f["size"] == (out / f["file"]).stat().st_size and len(f["xxh3"]) == 16 for f in frames)
    damaged = out / "frame_0002.ply"
    damaged.write_bytes(damaged.read_bytes()[:100])
    assert run(capsys, *demo_args(out, "--resume"))[0] == 0
    assert digests(out) == before
    # The same size with other bytes is caught by the hash.
    data = bytearray(damaged.read_bytes())
    data[-1] ^= 0xFF
    damaged.write_bytes(bytes(data))
    assert run(capsys, *demo_args(out, "--resume"))[0] == 0
    assert digests(out) == before


# --- 4. gallery and info --image never replace the user's files silently ------------------------


def test_gallery_refuses_a_folder_that_holds_files(tmp_path, capsys):
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "figure_03.png").write_bytes(b"mine")
    code, _, err = run(capsys, "gallery", "--out", tmp_path / "g", "--size", "32x24")
    one_line_error(code, err, "already holds 1 files", "--overwrite")
    assert (tmp_path / "g" / "figure_03.png").read_bytes() == b"mine"
    (tmp_path / "file").write_text("mine")
    code, _, err = run(capsys, "gallery", "--out", tmp_path / "file")
    one_line_error(code, err, "is a file")
    code, _, err = run(capsys, "gallery", "--out", tmp_path / "file" / "g")
    one_line_error(code, err, "is a file")
    assert (tmp_path / "file").read_text() == "mine"


def test_info_image_in_a_missing_or_unwritable_folder(tmp_path, capsys, monkeypatch):
    from morph import cli

    trimesh.creation.icosphere(2).export(tmp_path / "ball.ply")
    info = ("info", tmp_path / "ball.ply", "--sections", "5", "--angles", "8", "--cap-rings", "2")
    code, _, err = run(capsys, *info, "--image", tmp_path / "missing" / "ball.png")
    one_line_error(code, err, "does not exist")

    def refused(sampling, path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(cli, "_problem_image", refused)
    code, _, err = run(capsys, *info, "--image", tmp_path / "ball.png")
    one_line_error(code, err, "Permission denied", "ball.png")


# --- 5. one run at a time in a folder -----------------------------------------------------------


def test_a_folder_in_use_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    with open(out / output.LOCK, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        code, _, err = run(capsys, *demo_args(out))
        one_line_error(code, err, "in use by another morph run")
        assert sorted(p.name for p in out.iterdir()) == [output.LOCK]
    assert run(capsys, *demo_args(out))[0] == 0
    assert not (out / output.LOCK).exists()


def test_a_lock_held_by_another_process_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(["python", "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'w'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(out / output.LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code, _, err = run(capsys, *demo_args(out))
        one_line_error(code, err, "in use")
    finally:
        holder.kill()
        holder.wait()
    assert run(capsys, *demo_args(out))[0] == 0


# --- 6. the user's file-system faults are exit 2, one line ---------------------------------------


def test_output_paths_that_cannot_be_folders(tmp_path, capsys):
    code, _, err = run(capsys, *demo_args(""))
    one_line_error(code, err, "--out")
    (tmp_path / "file").write_text("mine")
    code, _, err = run(capsys, *demo_args(tmp_path / "file" / "out"))
    one_line_error(code, err, "is a file")
    code, _, err = run(capsys, *demo_args(tmp_path / "file"))
    one_line_error(code, err, "is a file")
    assert (tmp_path / "file").read_text() == "mine"


@pytest.mark.parametrize("code_", [errno.EACCES, errno.EROFS])
def test_an_unwritable_folder_is_exit_2(tmp_path, capsys, monkeypatch, code_):
    real = os.replace

    def refused(src, dst):
        raise OSError(code_, os.strerror(code_), str(dst))

    monkeypatch.setattr(os, "replace", refused)
    out = tmp_path / "out"
    code, _, err = run(capsys, *demo_args(out))
    monkeypatch.setattr(os, "replace", real)
    one_line_error(code, err, os.strerror(code_), "after 0 of 4 frames")
    assert not list(out.glob("*.part"))


def test_a_disk_that_fills_during_the_run_then_resume(tmp_path, capsys, monkeypatch):
    clean = tmp_path / "clean"
    assert run(capsys, *demo_args(clean, frames=6))[0] == 0
    out = tmp_path / "out"
    real = stop_after(monkeypatch, 3, OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))
    code, _, err = run(capsys, *demo_args(out, frames=6))
    one_line_error(code, err, "No space left on device", "after 3 of 6 frames", "--resume")
    assert not list(out.glob("*.part"))
    monkeypatch.setattr(output, "write_mesh", real)
    assert run(capsys, *demo_args(out, "--resume", frames=6))[0] == 0
    assert digests(out) == digests(clean)


def test_a_full_disk_up_front_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(output.shutil, "disk_usage", lambda path: type("U", (), {"free": 10_000})())
    code, _, err = run(capsys, *demo_args(tmp_path / "out"))
    one_line_error(code, err, "4 frames need about", "on disk")
    assert not (tmp_path / "out").exists()


@pytest.fixture
def tiny_disk(tmp_path):
    """A 48 KiB tmpfs at ``tmp_path / "disk"``; skipped where mounting is not allowed."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    yield disk
    # A file of the run just ended may still be closing (a descriptor its traceback held):
    # "target is busy" for a moment, which a few tries outlast.
    for _ in range(20):
        if subprocess.run(["umount", str(disk)], capture_output=True, check=False).returncode == 0:
            return
        gc.collect()
        time.sleep(0.1)
    subprocess.run(["umount", str(disk)], check=True)


def test_a_real_full_disk_stops_cleanly_and_resume_finishes(tmp_path, capsys, monkeypatch, tiny_disk):
    clean = tmp_path / "clean"
    assert run(capsys, *demo_args(clean, frames=8))[0] == 0
    out = tiny_disk / "out"
    code, _, err = run(capsys, *demo_args(out, frames=8))
    one_line_error(code, err, "on disk")  # refused up front by the estimate
    monkeypatch.setattr(output, "check_room", lambda *args: None)
    code, _, err = run(capsys, *demo_args(out, frames=8))
    one_line_error(code, err, "No space left on device", "--resume")
    assert "after 8 of 8" not in err
    assert not list(out.glob("*.part"))
    subprocess.run(["mount", "-o", "remount,size=4m", str(tiny_disk)], check=True)
    assert run(capsys, *demo_args(out, "--resume", frames=8))[0] == 0
    assert digests(out) == digests(clean)


@pytest.mark.parametrize("text", ["[1, 2]", '"manifest"', "{not json"])
def test_a_manifest_that_is_not_a_json_object(tmp_path, capsys, text):
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text(text)
    code, _, err = run(capsys, *demo_args(out, "--resume"))
    one_line_error(code, err, "manifest.json")
    assert (out / "manifest.json").read_text() == text
    assert run(capsys, *demo_args(out, "--overwrite"))[0] == 0


# --- 7, 8. options that exclude each other, sequences that cannot fit ---------------------------


def test_overwrite_and_resume_exclude_each_other(tmp_path, capsys):
    code, _, err = run(capsys, *demo_args(tmp_path / "out", "--overwrite", "--resume"))
    one_line_error(code, err, "exclude each other")
    assert not (tmp_path / "out").exists()


def test_a_hundred_million_frames_are_refused_up_front(tmp_path, capsys, monkeypatch):
    code, _, err = run(capsys, *demo_args(tmp_path / "out", frames=100_000_000))
    one_line_error(code, err, "100000000 frames need about", "GiB on disk")
    assert not (tmp_path / "out").exists()
    # With disk enough, the memory their bookkeeping needs is checked too.
    monkeypatch.setattr(output.shutil, "disk_usage", lambda path: type("U", (), {"free": 2 ** 60})())
    monkeypatch.setattr(morph.device, "available_memory", lambda: 2 ** 30)
    code, _, err = run(capsys, *demo_args(tmp_path / "out", frames=100_000_000))
    one_line_error(code, err, "writing 100000000 frames needs about", "GiB is free")
