"""A broken entry of Warp's kernel cache: repaired where it can be seen, else one line naming
the folder to clear."""

import json
import os
import shutil
import subprocess
import sys

import pytest
import trimesh

import morph.cli
from morph import device

GRID = ["--sections", "6", "--angles", "12", "--cap-rings", "2"]


@pytest.fixture
def cache(tmp_path):
    """A kernel cache of its own (WARP_CACHE_PATH) holding this project's compiled modules,
    copied from the one in use so that nothing needs compiling but what a test breaks."""
    device.resolve("cpu")
    root = tmp_path / "warp-cache"
    version = root / os.path.basename(device.wp.config.kernel_cache_dir)
    version.mkdir(parents=True)
    for entry in device.project_cache_entries():
        shutil.copytree(entry, version / os.path.basename(entry))
    return root, version


def run_info(tmp_path, root):
    mesh, axis = tmp_path / "ball.ply", tmp_path / "axis.json"
    trimesh.creation.icosphere(2).export(mesh)
    axis.write_text(json.dumps({"points": [[0, 0, -0.3], [0, 0, 0.3]]}))
    env = {**os.environ, "WARP_CACHE_PATH": str(root)}
    return subprocess.run([sys.executable, "-m", "morph", "info", str(mesh), "--axis", str(axis), *GRID],
                          capture_output=True, text=True, env=env, timeout=300)


def raycast_objects(version):
    return [os.path.join(d, n) for d in version.glob("wp_kernels.raycast_*") for n in os.listdir(d)
            if n.endswith(".o")]


def test_a_broken_entry_is_removed_and_compiled_again(tmp_path, cache):
    root, version = cache
    assert run_info(tmp_path, root).returncode == 0  # the entries the run needs are there now
    objects = raycast_objects(version)
    assert objects
    for path in objects:
        with open(path, "wb") as fh:
            fh.write(b"garbage\n")
    proc = run_info(tmp_path, root)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert all(not device._broken_object(p) for p in raycast_objects(version))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ELF object files")
def test_an_object_file_cut_short_is_seen_as_broken(tmp_path, cache):
    root, version = cache
    objects = [p for d in version.iterdir() for p in d.glob("*.o")]
    if not objects:
        pytest.skip("no compiled module in the cache yet")
    data = objects[0].read_bytes()
    assert not device._broken_object(objects[0])
    for size in (0, 3, 64, len(data) - 1):
        cut = tmp_path / f"cut{size}.o"
        cut.write_bytes(data[:size])
        assert device._broken_object(cut), size


def test_a_module_warp_cannot_load_is_one_line_naming_the_cache(monkeypatch, capsys):
    def fails(args):
        raise Exception("Failed to load CPU module 'kernels.raycast' (device='cpu', block_dim=1, module_hash=1d265c0)")

    monkeypatch.setitem(morph.cli.COMMANDS, "info", fails)
    assert morph.cli.main(["info", "mesh.ply"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("morph: error: Warp could not load")
    assert f"delete the folder {device.wp.config.kernel_cache_dir}" in err


def test_other_errors_are_not_taken_for_a_broken_cache():
    assert device.cache_failure(RuntimeError("something else")) is None
