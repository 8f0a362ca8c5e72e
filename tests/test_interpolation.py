import numpy as np
import pytest
import trimesh
import warp as wp

import morph
from kernels import interpolate as kernels_interpolate
from morph import Grid, InputError, Morph, quaternions
from morph.interpolation import axis_offsets, interpolate_axis, interpolate_vertices

from conftest import moved, random_rotation, rigid_motion

TIMES = np.linspace(0.0, 1.0, 11)


@pytest.fixture(scope="module")
def pair():
    """A box and a cone on different, bent and oblique axes: nothing special lines up."""
    box = trimesh.creation.box((2.0, 1.6, 2.4))
    cone = trimesh.creation.cone(radius=1.0, height=2.0, sections=24)
    box_axis = morph.Axis([[0.1, 0.0, -0.6], [0.0, 0.1, 0.0], [-0.1, 0.0, 0.6]], up=[1, 0, 0])
    cone_axis = morph.Axis([[0.0, 0.05, 0.3], [0.1, 0.0, 1.0]], up=[0, 1, 0])
    return box, cone, box_axis, cone_axis


@pytest.fixture(scope="module")
def box_to_cone(pair):
    box, cone, box_axis, cone_axis = pair
    return Morph(box, cone, box_axis, cone_axis, grid=Grid(9, 16, 3))


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    mats = np.stack([random_rotation(rng) for _ in range(200)])
    mats[0] = np.diag([1.0, -1.0, -1.0])  # a half-turn, where w = 0
    mats[1] = np.eye(3)
    np.testing.assert_allclose(quaternions.to_matrix(quaternions.from_matrix(mats)), mats, atol=1e-12)


def test_slerp_ends_and_midpoint():
    a = quaternions.from_matrix(np.eye(3))
    b = np.array([np.cos(0.4), np.sin(0.4), 0.0, 0.0])  # 0.8 rad about x
    out = quaternions.slerp(a, b, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(out[0], a, atol=1e-15)
    np.testing.assert_allclose(out[2], b, atol=1e-15)
    np.testing.assert_allclose(out[1], [np.cos(0.2), np.sin(0.2), 0, 0], atol=1e-15)


def test_vertices_kernel_matches_numpy(box_to_cone):
    m = box_to_cone
    points, frames = m.axis_at(TIMES)
    out = interpolate_vertices(points, frames, m.source.attachment, m.source.local, m.target.local, TIMES)
    f = m.source.attachment
    local = (1 - TIMES)[:, None, None] * m.source.local + TIMES[:, None, None] * m.target.local
    expected = points[:, f] + np.einsum("tvij,tvj->tvi", frames[:, f], local)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-13)


def _random_batch(rng, times, vertices, sections):
    """Interpolation inputs with attachments in no particular order: ``(points, frames,
    attachment, local_source, local_target, times)``."""
    q = np.linalg.qr(rng.normal(size=(times * sections, 3, 3)))[0]
    return (
        rng.normal(size=(times, sections, 3)),
        q.reshape(times, sections, 3, 3),
        rng.integers(0, sections, vertices),
        rng.normal(size=(vertices, 3)),
        rng.normal(size=(vertices, 3)),
        np.linspace(0.0, 1.0, times),
    )


@pytest.mark.parametrize("times, vertices", [(3, 1000), (1, 40_000), (2, 30_000), (5, 257), (8, 300)])
def test_cpu_vertex_blocks_equal_one_thread_per_vertex(times, vertices):
    """The CPU launch (blocks of vertices, split over cores by times or by blocks) writes the
    same float64 values as one thread per (time, vertex), block edges and all, to the
    rounding of a fused multiply-add (the compiler fuses each kernel its own way)."""
    rng = np.random.default_rng(7)
    points, frames, attachment, source, target, t = _random_batch(rng, times, vertices, 11)
    blocks = interpolate_vertices(points, frames, attachment, source, target, t, device="cpu")
    per_vertex = wp.empty((times, vertices), dtype=wp.vec3d, device="cpu")
    wp.launch(
        kernels_interpolate.interpolate_vertices, dim=(times, vertices),
        inputs=[wp.array(t, dtype=wp.float64), wp.array(points, dtype=wp.vec3d), wp.array(frames, dtype=wp.mat33d),
                wp.array(attachment.astype(np.int32), dtype=wp.int32), wp.array(source, dtype=wp.vec3d),
                wp.array(target, dtype=wp.vec3d), 0],
        outputs=[per_vertex], device="cpu",
    )
    scale = np.abs(points).max() + np.abs(source).max() + np.abs(target).max()
    np.testing.assert_allclose(blocks, per_vertex.numpy(), rtol=0, atol=8 * np.finfo(float).eps * scale)
    local = (1 - t)[:, None, None] * source + t[:, None, None] * target
    expected = points[:, attachment] + np.einsum("tvij,tvj->tvi", frames[:, attachment], local)
    np.testing.assert_allclose(blocks, expected, rtol=0, atol=1e-12)


def test_vertices_written_into_a_given_buffer(box_to_cone):
    m = box_to_cone
    buffer = np.full((len(TIMES), len(m.source.vertices), 3), np.nan)
    assert m.vertices(TIMES, out=buffer) is buffer
    np.testing.assert_array_equal(buffer, m.vertices(TIMES))
    one = np.full((len(m.source.vertices), 3), np.nan)
    m.vertices(0.25, out=one)
    np.testing.assert_array_equal(one, m.vertices(0.25))


@pytest.mark.parametrize("make", [
    lambda shape: np.empty(shape[:-1] + (4,)),
    lambda shape: np.empty(shape, dtype=np.float32),
    lambda shape: np.empty(shape[::-1]).T,
    lambda shape: [[0.0]],
])
def test_a_buffer_that_does_not_fit_is_refused(box_to_cone, make):
    m = box_to_cone
    with pytest.raises(InputError, match="out must be"):
        m.vertices(TIMES, out=make((len(TIMES), len(m.source.vertices), 3)))


def test_ends_give_back_the_two_samplings(box_to_cone):
    m = box_to_cone
    np.testing.assert_allclose(m.vertices(0.0), m.source.vertices, atol=1e-12)
    np.testing.assert_allclose(m.vertices(1.0), m.target.vertices, atol=1e-12)
    points, frames = m.axis_at([0.0, 1.0])
    np.testing.assert_allclose(points[0], m.source.axis_points, atol=1e-12)
    np.testing.assert_allclose(frames[1], m.target.axis_frames, atol=1e-12)


@pytest.mark.parametrize("anchor", ["start", "middle", "end"])
@pytest.mark.parametrize("turn", ["short", "long"])
def test_swapping_source_and_target_maps_t_to_1_minus_t(pair, anchor, turn):
    box, cone, box_axis, cone_axis = pair
    grid = Grid(9, 16, 3)
    ab = Morph(box, cone, box_axis, cone_axis, grid=grid, anchor=anchor, turn=turn)
    ba = Morph(cone, box, cone_axis, box_axis, grid=grid, anchor=anchor, turn=turn)
    np.testing.assert_array_equal(ab.faces, ba.faces)
    np.testing.assert_allclose(ba.vertices(1.0 - TIMES), ab.vertices(TIMES), atol=1e-12)


@pytest.mark.parametrize("anchor", ["start", "middle", "end"])
def test_one_rigid_motion_moves_every_in_between(pair, anchor):
    box, cone, box_axis, cone_axis = pair
    grid = Grid(9, 16, 3)
    matrix = rigid_motion(11)
    before = Morph(box, cone, box_axis, cone_axis, grid=grid, anchor=anchor).vertices(TIMES)
    after = Morph(moved(box, matrix), moved(cone, matrix), box_axis.transformed(matrix),
                  cone_axis.transformed(matrix), grid=grid, anchor=anchor).vertices(TIMES)
    np.testing.assert_allclose(after, before @ matrix[:3, :3].T + matrix[:3, 3], atol=1e-9)


def test_opposite_parallel_axes_keep_their_length():
    n = 9
    z = np.linspace(-1.0, 1.0, n)
    up = np.stack([z * 0, z * 0, z], axis=1)
    a_points = up + [1.0, 0.0, 0.0]
    b_points = up[::-1] - [1.0, 0.0, 0.0]
    a_frames = morph.rotation_minimizing_frames(a_points, up=[1, 0, 0])
    b_frames = morph.rotation_minimizing_frames(b_points, up=[1, 0, 0])
    points, _ = interpolate_axis(a_points, a_frames, b_points, b_frames, [0.5])
    length = np.linalg.norm(np.diff(points[0], axis=0), axis=1).sum()
    assert length == pytest.approx(2.0, rel=1e-12)
    # A plain lerp of the points collapses to one point.
    assert np.ptp(0.5 * (a_points + b_points), axis=0).max() == pytest.approx(0.0)


def test_long_turn_differs_and_still_ends_on_the_target(pair):
    box, cone, box_axis, cone_axis = pair
    grid = Grid(9, 16, 3)
    short = Morph(box, cone, box_axis, cone_axis, grid=grid, turn="short")
    long = Morph(box, cone, box_axis, cone_axis, grid=grid, turn="long")
    mid = np.abs(long.vertices(0.5) - short.vertices(0.5)).max()
    assert mid > 0.1
    np.testing.assert_allclose(long.vertices(1.0), long.target.vertices, atol=1e-12)
    np.testing.assert_allclose(long.vertices(0.0), short.vertices(0.0), atol=1e-12)
    # The anchor frame turns through 2π minus the short angle.
    _, fs = short.axis_at(TIMES)
    _, fl = long.axis_at(TIMES)
    angle = lambda f: np.arccos(np.clip((np.trace(f[0, 0].T @ f[-1, 0]) - 1) / 2, -1, 1))  # noqa: E731
    step = lambda f: sum(np.arccos(np.clip((np.trace(f[i, 0].T @ f[i + 1, 0]) - 1) / 2, -1, 1))  # noqa: E731
                         for i in range(len(f) - 1))
    assert step(fs) == pytest.approx(angle(fs), abs=1e-9)
    assert step(fl) == pytest.approx(2 * np.pi - angle(fs), abs=1e-9)


def test_offsets_are_local():
    rng = np.random.default_rng(5)
    points = np.cumsum(rng.normal(size=(12, 3)), axis=0)
    frames = morph.rotation_minimizing_frames(points)
    x, q = axis_offsets(points, frames)
    matrix = rigid_motion(2)
    x2, q2 = axis_offsets(points @ matrix[:3, :3].T + matrix[:3, 3], matrix[:3, :3] @ frames)
    np.testing.assert_allclose(x2, x, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=1)), 1.0, atol=1e-12)


def test_interpolated_frames_stay_rotations(box_to_cone):
    _, frames = box_to_cone.axis_at(np.linspace(0, 1, 7))
    eye = np.broadcast_to(np.eye(3), frames.shape)
    np.testing.assert_allclose(np.swapaxes(frames, -1, -2) @ frames, eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)


@pytest.mark.parametrize("bad", [-0.1, 1.5, np.nan, [0.2, 2.0], [], "x"])
def test_times_outside_0_1_are_refused(box_to_cone, bad):
    with pytest.raises(InputError):
        box_to_cone.vertices(bad)


def test_bad_options_are_refused(pair):
    box, cone, box_axis, cone_axis = pair
    with pytest.raises(InputError, match="anchor"):
        Morph(box, cone, box_axis, cone_axis, anchor="centre")
    with pytest.raises(InputError, match="turn"):
        Morph(box, cone, box_axis, cone_axis, turn="left")


def test_a_buffer_over_the_inputs_gets_the_same_values():
    """The CPU kernel reads its inputs in place; an ``out`` that overlaps them (here one
    vertex ahead of the source coordinates, so each write lands on a vertex not yet read)
    still gets what a fresh buffer gets."""
    rng = np.random.default_rng(3)
    points, frames, attachment, _, target, _ = _random_batch(rng, 1, 500, 4)
    memory = rng.normal(size=(501, 3))
    source = memory[:500]
    t = np.array([0.3])
    expected = interpolate_vertices(points, frames, attachment, source.copy(), target, t, device="cpu")
    overlap = memory[1:].reshape(1, 500, 3)
    assert interpolate_vertices(points, frames, attachment, source, target, t, device="cpu", out=overlap) is overlap
    np.testing.assert_array_equal(overlap, expected)


def test_extrapolated_far_times_stay_finite():
    """Nearly equal frames are interpolated as q0 + t (q1 - q0): at t = 1e20, (1 - t) q0 + t q1
    cancelled to nothing, and every vertex came out NaN."""
    q = np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.1), np.sin(0.1), 0.0, 0.0]])
    for t in (1e17, 1e20, -1e20):
        out = quaternions.slerp(q[0], q[0], [t])[0]
        np.testing.assert_array_equal(out, q[0])
        assert np.all(np.isfinite(quaternions.slerp(q[0], q[1], [t])))
        np.testing.assert_array_equal(quaternions.slerp_each(q[:1], q[:1], [t])[0], q[0])
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    m = Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=Grid(6, 12, 2), extrapolate=True, features=False)
    assert np.all(np.isfinite(m.vertices([1e20, -1e20])))
