"""The memory estimate of a sampling against its measured peak, and the limits it is held to."""

import json
import os
import resource
import subprocess
import sys
import time

import pytest
import trimesh

from morph import device

#: Run in a fresh process: the peak of anonymous resident memory that a sampling and its
#: report add (:func:`morph.device.peak_memory`), and the estimate sample() checks before it.
MEASURE = """
import json, sys, warnings
import trimesh
import morph
import morph.sampling
from morph.device import peak_memory

warnings.simplefilter("ignore")
estimates = []
check = morph.sampling.ensure_fits
morph.sampling.ensure_fits = lambda nbytes, *args: (estimates.append(nbytes), check(nbytes, *args))
mesh, axis = trimesh.creation.icosphere(3), [[0, 0, -0.3], [0, 0, 0.3]]
morph.sample(mesh, axis, morph.Grid(4, 8, 1), "cpu", on_miss="fill", hit="auto").report  # kernels loaded
grid = morph.Grid(*map(int, sys.argv[1:4]))
_, peak = peak_memory(lambda: morph.sample(mesh, axis, grid, "cpu", on_miss="fill", hit="auto").report)
print(json.dumps({"estimate": estimates[-1], "peak": peak}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ru_maxrss in KiB, /proc")
def test_the_sampling_estimate_is_within_1_5x_of_the_measured_peak():
    proc = subprocess.run([sys.executable, "-c", MEASURE, "200", "1000", "4"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout.splitlines()[-1])  # 208002 half-lines
    assert found["peak"] / 1.5 <= found["estimate"] <= 1.5 * found["peak"], found


#: The peak of a whole morph, measured as MEASURE does: both objects sampled with their
#: features, a chunk of in-betweens and a glb export of two chunks.
MEASURE_MORPH = """
import json, sys, threading, time, warnings
import numpy as np, trimesh
import morph
from morph import device, output

def anon():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) * 1024 for line in fh if line.startswith("RssAnon:"))

warnings.simplefilter("ignore")
a, b = trimesh.creation.icosphere(3), trimesh.creation.box((1.2, 1.2, 1.6))
axis, out = [[0, 0, -0.3], [0, 0, 0.3]], sys.argv[4]
small = morph.Morph(a, b, axis, axis, grid=(4, 8, 1), device="cpu", features=True)  # kernels loaded
morph.export(small, out, np.linspace(0, 1, 3))
before, peak, done = anon(), [0], threading.Event()

def watch():
    while not done.is_set():
        peak[0] = max(peak[0], anon())
        time.sleep(0.0005)

watcher = threading.Thread(target=watch)
watcher.start()
grid = morph.Grid(*map(int, sys.argv[1:4]))
m = morph.Morph(a, b, axis, axis, grid=grid, device="cpu", features=True)
m.vertices(np.linspace(0, 1, output.FRAME_CHUNK))
morph.export(m, out, np.linspace(0, 1, 2 * output.FRAME_CHUNK))
done.set()
watcher.join()
print(json.dumps({"estimate": device.morph_bytes(grid.vertex_count, 2, output.FRAME_CHUNK), "peak": peak[0] - before}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
def test_the_whole_morph_estimate_is_within_1_5x_of_its_measured_peak(tmp_path):
    """Sampling, adjustment, the in-betweens and their export together (43202 vertices)."""
    pytest.importorskip("pygltflib")
    proc = subprocess.run([sys.executable, "-c", MEASURE_MORPH, "100", "400", "4", str(tmp_path / "m.glb")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout.splitlines()[-1])
    assert found["peak"] / 1.5 <= found["estimate"] <= 1.5 * found["peak"], found


def test_a_morph_that_cannot_fit_is_refused_before_sampling(monkeypatch):
    import morph

    monkeypatch.setattr(device, "available_memory", lambda: 1 << 30)
    sampled = []
    monkeypatch.setattr(morph.api, "sampled", lambda *args, **kwargs: sampled.append(args))
    with pytest.raises(morph.InputError, match=r"a morph of 2 objects on a grid of 2000002 half-lines .* needs about"):
        morph.Morph(trimesh.creation.icosphere(2), trimesh.creation.box(), [[0, 0, -0.3], [0, 0, 0.3]],
                    [[0, 0, -0.3], [0, 0, 0.3]], grid=(1000, 2000, 0))
    with pytest.raises(morph.InputError, match=r"a morph of 3 objects"):
        morph.Sequence([trimesh.creation.icosphere(2)] * 3, grid=(1000, 2000, 0))
    assert sampled == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS, /proc")
def test_a_lowered_address_space_limit_refuses_before_allocating(tmp_path):
    mesh, axis = tmp_path / "ball.ply", tmp_path / "axis.json"
    trimesh.creation.icosphere(3).export(mesh)
    axis.write_text(json.dumps({"points": [[0, 0, -0.3], [0, 0, 0.3]]}))
    limit = 3 << 30

    def lowered():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    # 4M half-lines: about 3.8 GiB, more than a 3 GiB address space leaves.
    command = [sys.executable, "-m", "morph", "info", str(mesh), "--axis", str(axis), "--sections", "2000",
               "--angles", "2000", "--cap-rings", "4"]
    proc = subprocess.Popen(command, preexec_fn=lowered, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert err.startswith("morph: error: sampling on a grid of 4016002 half-lines needs about 3.8 GiB but"), err
    assert len(err.splitlines()) == 1


def test_available_memory_is_the_least_of_the_three_limits(monkeypatch):
    monkeypatch.setattr(device, "free_physical_memory", lambda: 8 << 30)
    monkeypatch.setattr(device, "address_space_headroom", lambda: None)
    monkeypatch.setattr(device, "cgroup_headroom", lambda: 3 << 30)
    assert device.available_memory() == 3 << 30
    monkeypatch.setattr(device, "address_space_headroom", lambda: 1 << 30)
    assert device.available_memory() == 1 << 30
    for name in ("free_physical_memory", "address_space_headroom", "cgroup_headroom"):
        monkeypatch.setattr(device, name, lambda: None)
    assert device.available_memory() is None


def test_cgroup_headroom_reads_v2_then_v1_files(tmp_path):
    def files(limit, usage):
        paths = tmp_path / f"{limit}.limit", tmp_path / f"{limit}.usage"
        paths[0].write_text(f"{limit}\n")
        paths[1].write_text(f"{usage}\n")
        return tuple(map(str, paths))

    v2_unlimited, v1 = files("max", 5), files(4 << 30, 1 << 30)
    assert device.cgroup_headroom((v2_unlimited, v1)) == 3 << 30
    assert device.cgroup_headroom((files(2**63 - 4096, 7),)) is None  # v1's "no limit"
    assert device.cgroup_headroom(((str(tmp_path / "none"), str(tmp_path / "none")),)) is None
    assert device.cgroup_headroom((files(1 << 30, 2 << 30),)) == 0


@pytest.mark.skipif(not hasattr(resource, "RLIMIT_AS") or not os.path.exists("/proc/self/status"), reason="Linux")
def test_address_space_headroom_follows_the_soft_limit():
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        assert device.address_space_headroom() <= soft
    else:
        assert device.address_space_headroom() is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/status")
def test_peak_memory_sees_an_array_made_and_freed():
    import numpy as np

    def make():
        a = np.ones(64 << 20, dtype=np.uint8)  # 64 MiB, touched
        # Held a while without the interpreter's lock, so that the watching thread polls
        # while it lives however busy the machine (a bare allocation can come and go
        # before that thread is scheduled).
        time.sleep(0.05)
        return int(a[::4096].sum())

    result, peak = device.peak_memory(make)
    assert result == 16384 and peak >= 48 << 20
