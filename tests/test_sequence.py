"""morph.Sequence: keys reached, C1 at the keys, Morph reproduced with two keys, one common
topology for all, and clear errors for bad input."""

import warnings

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, InputError, Morph, Sequence, quaternions, shapes, splines
from morph.topology import common_topology, common_topology_all

from conftest import moved, random_rotation, rigid_motion

GRID = Grid(7, 16, 3)


def _placed(shape, angle, shift):
    """``shape``'s mesh and axis turned by ``angle`` degrees about x and moved by ``shift``."""
    matrix = trimesh.transformations.rotation_matrix(np.radians(angle), [1.0, 0.0, 0.0])
    matrix[:3, 3] = shift
    # With an up vector the frames move with the object (without one they follow the world's axes).
    axis = morph.Axis(shape.axis.points, up=[1.0, 0.0, 0.0])
    return moved(shape.mesh, matrix), axis.transformed(matrix)


def _three():
    """A cube, a cone and a ball, each turned and moved differently, so that axes move and turn."""
    placed = [_placed(shapes.box(), 0.0, [0.0, 0.0, 0.0]), _placed(shapes.cone(), 40.0, [1.0, 0.5, 0.0]),
              _placed(shapes.sphere(), -30.0, [2.0, -0.5, 1.0])]
    return [m for m, _ in placed], [a for _, a in placed]


@pytest.fixture(scope="module")
def sequence():
    meshes, axes = _three()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)  # the coarse report grid
        return Sequence(meshes, axes, keys=[0.0, 0.3, 1.0], grid=GRID, features=True)


def _jumps(f, k, h):
    """Largest difference between the second-order one-sided derivatives of ``f`` left and
    right of ``k`` (finite differences of step ``h``)."""
    v = f(np.array([k - 2 * h, k - h, k, k + h, k + 2 * h]))
    left = (3 * v[2] - 4 * v[1] + v[0]) / (2 * h)
    right = (-3 * v[2] + 4 * v[3] - v[4]) / (2 * h)
    return float(np.abs(left - right).max()), float(np.abs(left).max())


def test_keys_are_reached_exactly(sequence):
    for key, sampling in zip(sequence.keys, sequence.samplings):
        np.testing.assert_allclose(sequence.vertices(key), sampling.vertices, rtol=0, atol=1e-12)
        points, frames = sequence.axis_at(key)
        np.testing.assert_allclose(points, sampling.axis_points, rtol=0, atol=1e-12)
        np.testing.assert_allclose(frames, sampling.axis_frames, rtol=0, atol=1e-12)


@pytest.mark.parametrize("anchor", ["start", "middle"])
def test_motion_is_c1_at_the_inner_key(anchor):
    meshes, axes = _three()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        s = Sequence(meshes, axes, keys=[0.0, 0.3, 1.0], grid=GRID, anchor=anchor, features=False)
    for f in (s.vertices, lambda t: s.axis_at(t)[0], lambda t: s.axis_at(t)[1]):
        coarse, speed = _jumps(f, 0.3, 1e-3)
        fine, _ = _jumps(f, 0.3, 1e-4)
        # C1: the derivatives' jump is the finite differences' own error, O(h^2), so it
        # shrinks 100-fold with h; at a kink it would stay the size of the speed.
        assert speed > 0.05
        assert coarse < 1e-3 * speed
        assert fine < 0.03 * coarse


def test_a_polyline_through_the_keys_is_not_c1(sequence):
    """The check above can fail: the same finite differences on a piecewise-linear blend of
    the keys see its kink."""
    stack = np.stack([s.vertices for s in sequence.samplings])

    def linear(times):
        seg, u, _ = splines.segments(sequence.keys, times)
        return (1 - u)[:, None, None] * stack[seg] + u[:, None, None] * stack[seg + 1]

    coarse, speed = _jumps(linear, 0.3, 1e-3)
    assert coarse > 0.1 * speed


def test_two_keys_reproduce_morph():
    cube, cone = shapes.box(), shapes.cone()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        m = Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=GRID, anchor="middle", features=True)
        s = Sequence([cube.mesh, cone.mesh], [cube.axis, cone.axis], grid=GRID, anchor="middle", features=True)
    times = np.linspace(0.0, 1.0, 13)
    np.testing.assert_array_equal(s.faces, m.faces)
    np.testing.assert_allclose(s.vertices(times), m.vertices(times), rtol=0, atol=1e-12)
    for a, b in zip(s.axis_at(times), m.axis_at(times)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_long_turn_follows_morph_with_two_keys():
    cube, cone = shapes.box(), shapes.cone()
    axis = morph.Axis(np.asarray(cone.axis.points)[::-1])  # upside down: the anchor turns by a half-turn
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        m = Morph(cube.mesh, cone.mesh, cube.axis, axis, grid=GRID, turn="long", features=False)
        s = Sequence([cube.mesh, cone.mesh], [cube.axis, axis], grid=GRID, turn="long", features=False)
    times = np.linspace(0.0, 1.0, 7)
    np.testing.assert_allclose(s.vertices(times), m.vertices(times), rtol=0, atol=1e-10)


def test_rigid_motion_of_every_key_moves_the_in_betweens(sequence):
    meshes, axes = _three()
    matrix = rigid_motion(3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        s = Sequence([moved(m, matrix) for m in meshes], [a.transformed(matrix) for a in axes], keys=[0.0, 0.3, 1.0],
                     grid=GRID, features=True)
    times = np.linspace(0.0, 1.0, 9)
    expected = sequence.vertices(times) @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(s.vertices(times), expected, atol=1e-9)


def test_one_common_topology_for_all(sequence):
    faces = sequence.faces
    assert all(np.array_equal(s.faces, faces) for s in sequence.samplings)
    assert sequence.vertices(0.5).shape == (len(sequence.samplings[0].vertices), 3)
    # Every object's own diagonals are kept: each one's grid edges are edges of the common faces.
    edges = {tuple(sorted(e)) for f in faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    grid = sequence.grid
    for s in sequence.reports:
        assert s.startswith("shape_")
    quads = grid.quads
    for plain_diagonals in [s.diagonals for s in sequence.samplings]:
        for q, d in zip(quads, plain_diagonals):
            if d == 1:
                assert tuple(sorted((q[0], q[2]))) in edges
            elif d == 2:
                assert tuple(sorted((q[1], q[3]))) in edges
    mesh = sequence.at(0.65)
    assert isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) == len(faces)


def test_common_topology_all_of_two_is_common_topology():
    cube, cone = shapes.box(), shapes.cone()
    a = morph.sample(cube.mesh, cube.axis, GRID, features=True)
    b = morph.sample(cone.mesh, cone.axis, GRID, features=True)
    pair = common_topology(a, b)
    both = common_topology_all([a, b])
    for x, y in zip(pair, both):
        np.testing.assert_array_equal(x.faces, y.faces)
        np.testing.assert_array_equal(x.vertices, y.vertices)
        np.testing.assert_array_equal(x.diagonals, y.diagonals)


def test_quaternion_spline_passes_keys_and_is_c1():
    rng = np.random.default_rng(1)
    mats = np.stack([random_rotation(rng) for _ in range(4)])
    q = morph.interpolation.chained_quaternions(mats)
    keys = np.array([0.0, 0.2, 0.7, 1.0])
    np.testing.assert_allclose(quaternions.to_matrix(splines.quaternion_spline(q, keys, keys)), mats, atol=1e-12)
    for k in keys[1:-1]:
        coarse, speed = _jumps(lambda t: splines.quaternion_spline(q, keys, t), k, 1e-3)
        fine, _ = _jumps(lambda t: splines.quaternion_spline(q, keys, t), k, 1e-4)
        assert coarse < 1e-3 * speed and fine < 0.03 * coarse
    # Two keys: the spline is slerp.
    np.testing.assert_allclose(splines.quaternion_spline(q[:2], [0.0, 1.0], np.linspace(0, 1, 5)),
                               quaternions.slerp(q[0], q[1], np.linspace(0, 1, 5)), atol=1e-12)


def test_colors_are_linear_between_keys():
    cube, cone, ball = shapes.box(), shapes.cone(), shapes.sphere()
    meshes = []
    for i, shape in enumerate((cube, cone, ball)):
        mesh = shape.mesh.copy()
        rgba = np.zeros((len(mesh.vertices), 4), np.uint8)
        rgba[:, i] = 255
        rgba[:, 3] = 255
        mesh.visual.vertex_colors = rgba
        meshes.append(mesh)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        s = Sequence(meshes, [cube.axis, cone.axis, ball.axis], grid=GRID, features=False, attributes=True)
    middle = s.colors(0.5)  # the cone's key: all green
    np.testing.assert_allclose(middle[:, :3], np.broadcast_to([0.0, 1.0, 0.0], (len(middle), 3)), atol=1e-9)
    np.testing.assert_allclose(s.colors(0.75)[:, :3].mean(axis=0), [0.0, 0.5, 0.5], atol=1e-9)
    assert s.colors([0.0, 1.0]).shape == (2, len(s.samplings[0].vertices), 4)
    assert len(s.uvs) == 3


@pytest.mark.parametrize("meshes, kwargs, message", [
    ("one", {}, "list of two or more meshes"),
    (1, {}, "list of two or more meshes"),
    ("single", {}, "two or more meshes, got 1"),
    ("three", {"keys": [0.0, 1.0]}, "one time per object: 3 objects"),
    ("three", {"keys": [0.0, 0.6, 0.4]}, "strictly increasing"),
    ("three", {"keys": [0.0, 0.0, 1.0]}, "strictly increasing"),
    ("three", {"keys": [0.0, 0.5, 2.0]}, "from 0"),
    ("three", {"keys": [0.0, float("nan"), 1.0]}, "finite"),
    ("three", {"keys": "0 0.5 1"}, "increasing times"),
    ("three", {"axes": [None, None]}, "one entry per object: 3 objects, got 2"),
    ("three", {"features": [None]}, "one entry per object"),
    ("three", {"turn": "sideways"}, "turn must be"),
])
def test_bad_input_is_a_clear_error(meshes, kwargs, message):
    three, axes = _three()
    given = {"one": three[0], "single": [three[0]], "three": three}.get(meshes, meshes)
    if meshes == "three" and "axes" not in kwargs:
        kwargs = {"axes": axes, **kwargs}
    with pytest.raises(InputError, match=message):
        Sequence(given, grid=GRID, **kwargs)


def test_times_outside_the_keys_are_refused(sequence):
    with pytest.raises(InputError, match="outside"):
        sequence.vertices(1.5)
    with pytest.raises(InputError, match="no surface attributes"):
        sequence.colors(0.5)


def test_an_object_that_fails_is_named():
    meshes, axes = _three()
    far = morph.Axis([[10.0, 10.0, 10.0], [10.0, 10.0, 11.0]])
    with pytest.raises(morph.MorphError, match="shape 1"):
        Sequence(meshes, [axes[0], far, axes[2]], grid=GRID, on_miss="raise", features=False)


def test_keyed_kernel_matches_numpy_on_every_device(device):
    """The Warp launch against its numpy twin: p = γ_f(t) + R_f(t) l(t), l the Catmull-Rom
    spline of the local coordinates through the keys."""
    meshes, axes = _three()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        s = Sequence(meshes, axes, keys=[0.0, 0.3, 1.0], grid=GRID, features=False, device=device)
    times = np.linspace(0.0, 1.0, 9)
    points, frames = s.axis_at(times)
    local = splines.catmull_rom(np.stack([k.local for k in s.samplings]), s.keys, times)
    f = s.samplings[0].attachment
    expected = points[:, f] + np.einsum("tvij,tvj->tvi", frames[:, f], local)
    np.testing.assert_allclose(s.vertices(times), expected, rtol=0, atol=1e-12)
    out = np.empty((len(times), len(s.samplings[0].vertices), 3))
    assert s.vertices(times, out=out) is out


def test_render_sequence_draws_a_sequence(sequence, tmp_path):
    """viewer.render_sequence takes a Sequence as it takes a Morph: one camera, every key drawn
    (the cube's frame and the ball's differ)."""
    import viewer

    ok, reason = viewer.context_available("egl")
    if not ok:
        pytest.skip(f"no EGL context: {reason}")
    paths = viewer.render_sequence(sequence, [0.0, 0.3, 1.0], tmp_path, size=(64, 48), samples=0, progress=False)
    images = [viewer.read_png(p) for p in paths]
    assert all(image.shape == (48, 64, 3) for image in images)
    assert all((image < 250).any() for image in images)  # something drawn on the white background
    assert not np.array_equal(images[0], images[2])


def test_correspond_pairs_are_for_two_objects():
    meshes, axes = _three()
    with pytest.raises(InputError, match="correspond pairs match the features of two objects"):
        Sequence(meshes, axes, grid=GRID, correspond=[(0, 0)])
    with pytest.raises(InputError, match="correspond must be"):
        Sequence(meshes, axes, grid=GRID, correspond="sometimes")
