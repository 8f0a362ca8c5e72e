"""Property tests: random rigid motions, scales, axes inside convex shapes and grids.

Hypothesis runs derandomised with a bounded number of examples, so the suite is short and
gives the same cases every run."""

import numpy as np
import trimesh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import morph
from morph import Grid, Morph

from conftest import moved, random_rotation

PROPERTY = settings(max_examples=12, deadline=None, derandomize=True, phases=[Phase.generate],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

grids = st.builds(Grid, sections=st.integers(2, 10), angles=st.integers(3, 20), cap_rings=st.integers(0, 4))
unit = st.floats(-1.0, 1.0, allow_nan=False)


def inside_box(coords, half):
    """A point of the box [-half, half]^3 shrunk to 40%, from coordinates in [-1, 1]."""
    return 0.4 * np.asarray(half) * np.asarray(coords)


@st.composite
def scenes(draw):
    """A box and a convex prism, each with a random straight or bent axis inside."""
    half_a = np.array([draw(st.floats(0.6, 1.5)) for _ in range(3)])
    sides = draw(st.integers(3, 9))
    box = trimesh.creation.box(2 * half_a)
    prism = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=sides)
    points_a = [inside_box([draw(unit) for _ in range(3)], half_a) for _ in range(draw(st.integers(2, 3)))]
    points_b = [inside_box([draw(unit) for _ in range(3)], [0.5, 0.5, 1.0]) for _ in range(2)]
    for pts in (points_a, points_b):
        if np.linalg.norm(pts[-1] - pts[0]) < 0.1:
            pts[-1] = pts[0] + np.array([0.0, 0.0, 0.2])
    # An explicit up, across the first segment, so that the frames move with the scene.
    ups = []
    for pts in (points_a, points_b):
        across = np.cross(pts[1] - pts[0], [draw(unit), draw(unit), draw(unit) + 2.0])
        ups.append(across if np.linalg.norm(across) > 1e-6 else np.cross(pts[1] - pts[0], [1.0, 0.0, 0.0]))
    return box, prism, (np.array(points_a), ups[0]), (np.array(points_b), ups[1])


def make_axis(points_up, matrix=None):
    points, up = points_up
    if matrix is not None:
        points, up = points @ matrix[:3, :3].T + matrix[:3, 3], matrix[:3, :3] @ up
    return morph.Axis(points, up=up)


def safe_morph(box, prism, axis_a, axis_b, grid, **kwargs):
    try:
        return Morph(box, prism, make_axis(axis_a), make_axis(axis_b), grid=grid, **kwargs)
    except morph.InputError as exc:
        # A drawn bent axis may fold back on itself, or its up lie along it; that is refused.
        assert "reverses" in str(exc) or "zero length" in str(exc) or "parallel" in str(exc)
        return None


TIMES = np.linspace(0.0, 1.0, 6)


@PROPERTY
@given(scene=scenes(), grid=grids)
def test_no_nan_ends_reproduced_and_swap_symmetry(scene, grid):
    box, prism, axis_a, axis_b = scene
    ab = safe_morph(box, prism, axis_a, axis_b, grid)
    if ab is None:
        return
    v = ab.vertices(TIMES)
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(v[0], ab.source.vertices, atol=1e-9)
    np.testing.assert_allclose(v[-1], ab.target.vertices, atol=1e-9)
    ba = Morph(prism, box, make_axis(axis_b), make_axis(axis_a), grid=grid)
    np.testing.assert_array_equal(ba.faces, ab.faces)
    np.testing.assert_allclose(ba.vertices(1.0 - TIMES), v, atol=1e-9)
    _, frames = ab.axis_at(TIMES)
    eye = np.broadcast_to(np.eye(3), frames.shape)
    np.testing.assert_allclose(np.swapaxes(frames, -1, -2) @ frames, eye, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-9)


def test_a_vertex_pulled_back_inside_its_zone_follows_a_rigid_motion():
    # Grid vertex 73 (last section, angle 7) of a triangular prism moves onto the nearest
    # point of a rim edge; that point falls a hair outside its zone and is pulled back by
    # bisection, which placed it only to 1/256 of its bracket: 3e-4 away from where the
    # motion took it.
    box = trimesh.creation.box((2.705070233727838, 2.2, 2.3658670238027524))
    prism = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=3)
    axis_a = (np.array([[-0.3637937020500000, 0.0, -0.069806877430283062],
                        [-0.27050702337278382, 0.068872593906357513, 0.0]]),
              np.array([0.17384640095586604, -0.26784813298015214, 0.03194301805555756]))
    axis_b = (np.array([[0.070956172815296134, 0.0, -0.20023888227971118],
                        [0.0, 0.14187027632502200, 0.073882908800468619]]),
              np.array([0.23323527961689172, 0.16049966469725407, -0.02269301155898696]))
    matrix = np.eye(4)
    matrix[:3, :3] = [[0.06200187356452821, -0.4329158694147175, 2.862519931157079],
                      [-2.5262508125731724, 1.390365789855255, 0.26499158658661587],
                      [-1.4140344190422003, -2.502947773925218, -0.34790780582637454]]
    matrix[:3, 3] = [-3.470331084224724, -7.937953949004361, 5.908272404129518]
    grid = Grid(6, 13, 0)
    before = Morph(box, prism, make_axis(axis_a), make_axis(axis_b), grid=grid)
    after = Morph(moved(box, matrix), moved(prism, matrix), make_axis(axis_a, matrix), make_axis(axis_b, matrix),
                  grid=grid)
    assert before.target.moved[73]
    scale = np.cbrt(np.linalg.det(matrix[:3, :3]))
    expected = before.target.vertices @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(after.target.vertices, expected, atol=1e-6 * scale)


@PROPERTY
@given(scene=scenes(), grid=grids, seed=st.integers(0, 2**31 - 1), scale=st.floats(0.2, 5.0))
def test_similarity_covariance(scene, grid, seed, scale):
    box, prism, axis_a, axis_b = scene
    before = safe_morph(box, prism, axis_a, axis_b, grid)
    if before is None:
        return
    # Where a chain jumps across the parameter space (a reported gap: the axis bends so
    # much that the sampling folds), which zones it visits is decided at a discontinuity
    # and need not follow the motion; such scenes are held to covariance without features.
    features = not any(len(s.adjustment.gaps) for s in (before.source, before.target))
    if not features:
        before = safe_morph(box, prism, axis_a, axis_b, grid, features=False)
    rng = np.random.default_rng(seed)
    matrix = np.eye(4)
    matrix[:3, :3] = scale * random_rotation(rng)
    matrix[:3, 3] = rng.uniform(-10.0, 10.0, 3)
    after = Morph(moved(box, matrix), moved(prism, matrix), make_axis(axis_a, matrix), make_axis(axis_b, matrix),
                  grid=grid, features=features)
    np.testing.assert_array_equal(after.faces, before.faces)
    expected = before.vertices(TIMES) @ matrix[:3, :3].T + matrix[:3, 3]
    # Vertices clamped to a zone boundary are placed by an iterative search, to about 1e-9 of a cell.
    np.testing.assert_allclose(after.vertices(TIMES), expected, atol=1e-6 * scale)
