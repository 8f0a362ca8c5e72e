import threading

import numpy as np
import pytest
import trimesh
import warp as wp

import morph
from morph import Grid, InputError
from morph.device import cpu_threads, set_cpu_threads


@pytest.fixture
def restore_threads():
    before = cpu_threads()
    yield
    set_cpu_threads(before)


@pytest.mark.parametrize("threads", [2, 3, 5])
def test_splitting_cpu_launches_does_not_change_a_bit(restore_threads, monkeypatch, threads):
    # Split even small launches, so sampling and both interpolation splits are exercised.
    monkeypatch.setattr(morph.device, "MIN_ITEMS_PER_THREAD", 64)
    ball = trimesh.creation.icosphere(3)
    box = trimesh.creation.box((1.8, 1.8, 1.8))
    axis = [[0, 0, -0.3], [0.05, 0, 0.3]]
    grid = Grid(12, 40, 4)
    times = np.linspace(0, 1, 7)

    def run():
        m = morph.Morph(ball, box, axis, axis, grid=grid, device="cpu")
        return m.source.vertices, m.source.local, m.vertices(times), m.vertices(0.3)

    set_cpu_threads(1)
    single = run()
    set_cpu_threads(threads)
    split = run()
    for a, b in zip(single, split):
        assert a.tobytes() == b.tobytes()


def test_thread_count_is_checked(restore_threads):
    with pytest.raises(InputError, match="at least 1"):
        set_cpu_threads(0)


def test_unknown_device_is_an_input_error():
    with pytest.raises(InputError, match="device"):
        morph.device.resolve("tpu:7")


def test_an_empty_launch_runs_nothing():
    calls = []
    morph.device.launch_split(None, 0, lambda a, b: calls.append((a, b)), morph.device.resolve("cpu"))
    assert calls == []


def test_large_host_arrays_are_zeroed_in_2mb_aligned_pages_and_small_ones_plain():
    import mmap

    import warp as wp

    from morph import device

    cpu = device.resolve("cpu")
    count = device.MIN_HUGE_BYTES // 24 + 1
    large = device.zeros(count, wp.vec3d, cpu)
    assert large.shape == (count,) and not large.numpy().any()
    if hasattr(mmap, "MADV_HUGEPAGE"):
        assert large.ptr % device.HUGE_PAGE == 0 and hasattr(large, "_pages")
    values = np.arange(3 * count, dtype=np.float64).reshape(count, 3)
    wp.copy(large, wp.array(values, dtype=wp.vec3d, device=cpu))  # kernels write into it
    np.testing.assert_array_equal(large.numpy(), values)
    small = device.zeros(100, wp.vec3d, cpu)
    assert small.shape == (100,) and not hasattr(small, "_pages") and not small.numpy().any()


def test_a_wide_tree_in_huge_pages_samples_the_same(monkeypatch):
    from conftest import bumpy

    from morph import device

    mesh = bumpy(4)
    axis = [[0, 0, -0.3], [0.05, 0, 0.3]]
    grid = Grid(12, 40, 4)
    plain = morph.sample(mesh, axis, grid, method="wide", device="cpu")
    monkeypatch.setattr(device, "MIN_HUGE_BYTES", 1)  # every tree array in its own pages
    paged = morph.sample(mesh, axis, grid, method="wide", device="cpu")
    np.testing.assert_array_equal(paged.face_index, plain.face_index)
    np.testing.assert_array_equal(paged.vertices, plain.vertices)


@wp.kernel
def write_thread_range(first: int, out: wp.array(dtype=wp.int32)):
    i = first + wp.tid()
    out[i] = i + 1


def test_parallel_ranges_are_packed_first_then_run_on_every_thread(restore_threads):
    set_cpu_threads(3)
    cpu = morph.device.resolve("cpu")
    out = wp.zeros(90, dtype=wp.int32, device=cpu)
    seen, threads = [], []

    def launch_part(index, a, b):
        morph.device.launch(write_thread_range, b - a, [a], [out], cpu)
        seen.append(int(out.numpy().sum()))  # packed, not run yet

    run = morph.device._run_commands

    def run_commands(commands):
        threads.append(threading.get_ident())
        run(commands)

    morph.device._run_commands = run_commands
    try:
        morph.device.run_parts(write_thread_range, [(0, 30), (30, 60), (60, 90)], launch_part, cpu)
    finally:
        morph.device._run_commands = run
    assert seen == [0, 0, 0]
    np.testing.assert_array_equal(out.numpy(), np.arange(1, 91))
    assert len(threads) == 3 and threads.count(threading.get_ident()) == 1  # the rest on the pool
    # Outside run_parts a launch runs at once.
    morph.device.launch(write_thread_range, 10, [0], [out], cpu)
    assert out.numpy()[:10].sum() == 55
