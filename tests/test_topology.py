import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, Morph, shapes
from morph.metrics import feature_coverage, fidelity
from morph.topology import common_faces, common_topology, reconcile

TIMES = np.linspace(0.0, 1.0, 101)


def test_reconcile_rules():
    a = np.array([0, 1, 0, 2, 1, 2, 1], dtype=np.int8)
    b = np.array([0, 0, 2, 2, 1, 1, 2], dtype=np.int8)
    split, centred = reconcile(a, b)
    assert split[:5].tolist() == [1, 1, 2, 2, 1]
    assert centred.tolist() == [5, 6]
    split_ba, centred_ba = reconcile(b, a)
    np.testing.assert_array_equal(centred_ba, centred)
    np.testing.assert_array_equal(split_ba[:5], split[:5])


def hand_diagonals(sampling, quads, which):
    """A copy of ``sampling`` with diagonals set by hand (for quads with no feature)."""
    from dataclasses import replace

    diagonals = np.zeros(sampling.grid.quad_count, dtype=np.int8)
    diagonals[quads] = which
    return replace(sampling, diagonals=diagonals, faces=sampling.grid.triangulate(diagonals))


def test_different_diagonals_get_a_centre_vertex(ball):
    grid = Grid(6, 12, 2)
    a = morph.sample(ball, [[0, 0, -0.3], [0, 0, 0.3]], grid)
    b = morph.sample(ball.copy().apply_scale(1.3), [[0, 0, -0.4], [0, 0, 0.4]], grid)
    a = hand_diagonals(a, [5, 30, 31], [1, 2, 1])
    b = hand_diagonals(b, [5, 30, 40], [2, 2, 2])
    sa, sb = common_topology(a, b)
    V = grid.vertex_count
    assert len(sa.vertices) == len(sb.vertices) == V + 1  # only quad 5 has two different diagonals
    np.testing.assert_array_equal(sa.faces, sb.faces)
    assert len(sa.faces) == grid.triangle_count + 2
    q = grid.quads[5]
    np.testing.assert_allclose(sa.vertices[V], 0.5 * (a.vertices[q[0]] + a.vertices[q[2]]))  # A's own diagonal
    np.testing.assert_allclose(sb.vertices[V], 0.5 * (b.vertices[q[1]] + b.vertices[q[3]]))  # B's own diagonal
    mesh = trimesh.Trimesh(sa.vertices, sa.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # The union decides: the other object's diagonal is used where one object has none.
    faces = {tuple(sorted(f)) for f in sa.faces.tolist()}
    q40 = grid.quads[40]
    assert tuple(sorted([q40[0], q40[1], q40[3]])) in faces  # split along (r,j+1)-(r+1,j) from B
    sb2, sa2 = common_topology(b, a)
    np.testing.assert_array_equal(sb2.faces, sa.faces)
    # Local coordinates give back every vertex, centres included.
    f = sa.attachment
    np.testing.assert_allclose(sa.axis_points[f] + np.einsum("vij,vj->vi", sa.axis_frames[f], sa.local), sa.vertices,
                               atol=1e-12)


def test_common_faces_without_centres_is_the_triangulation():
    grid = Grid(4, 8, 2)
    split = np.random.default_rng(0).integers(1, 3, grid.quad_count).astype(np.int8)
    np.testing.assert_array_equal(common_faces(grid, split, np.zeros(0, np.int64)), grid.triangulate(split))


def triangle_normals(vertices, faces):
    tri = vertices[:, faces]
    return np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])


def cube_and_cone():
    cube, cone = shapes.box(), shapes.cone()
    return cube.mesh, cone.mesh, cube.axis, cone.axis


def box_and_prism():
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    prism = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=6)
    return box, prism, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, -0.5], [0.05, 0.02, 0.5]]


@pytest.mark.parametrize("pair", [cube_and_cone, box_and_prism])
@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(16, 32, 6)])
def test_the_morph_stays_valid(pair, grid):
    a, b, axis_a, axis_b = pair()
    m = Morph(a, b, axis_a, axis_b, grid=grid)
    assert m.source.moved.any() and m.target.moved.any()
    vertices = m.vertices(TIMES)
    assert np.all(np.isfinite(vertices))
    np.testing.assert_array_equal(m.source.faces, m.faces)
    np.testing.assert_array_equal(m.target.faces, m.faces)
    for t in (0.0, 0.37, 1.0):
        np.testing.assert_array_equal(m.at(t).faces, m.faces)
    np.testing.assert_allclose(vertices[0], m.source.vertices, atol=1e-12)
    np.testing.assert_allclose(vertices[-1], m.target.vertices, atol=1e-12)
    normals = triangle_normals(vertices, m.faces)
    diag = np.linalg.norm(np.ptp(vertices.reshape(-1, 3), axis=0))
    area = 0.5 * np.linalg.norm(normals, axis=2)
    big = (area[:-1] > 1e-12 * diag**2) & (area[1:] > 1e-12 * diag**2)
    flipped = np.einsum("tfk,tfk->tf", normals[:-1], normals[1:]) < 0
    assert not np.any(flipped & big)


@pytest.mark.parametrize("pair", [cube_and_cone, box_and_prism])
def test_swap_symmetry_with_features(pair):
    a, b, axis_a, axis_b = pair()
    grid = Grid(16, 32, 6)
    ab = Morph(a, b, axis_a, axis_b, grid=grid)
    ba = Morph(b, a, axis_b, axis_a, grid=grid)
    np.testing.assert_array_equal(ab.faces, ba.faces)
    np.testing.assert_allclose(ba.vertices(1.0 - TIMES), ab.vertices(TIMES), atol=1e-12)


def test_features_can_be_switched_off_or_given():
    a, b, axis_a, axis_b = cube_and_cone()
    grid = Grid(7, 16, 3)
    plain = Morph(a, b, axis_a, axis_b, grid=grid, features=False)
    assert not plain.source.moved.any()
    np.testing.assert_array_equal(plain.faces, grid.faces)
    given = Morph(a, b, axis_a, axis_b, grid=grid, features=(morph.detect_features(a), morph.detect_features(b)))
    default = Morph(a, b, axis_a, axis_b, grid=grid)
    np.testing.assert_array_equal(given.vertices(0.5), default.vertices(0.5))
    with pytest.raises(morph.InputError, match="features"):
        Morph(a, b, axis_a, axis_b, grid=grid, features="yes")


def test_fandisk(shared_mesh):
    """A real CAD part: the default axis (principal direction through the centroid, 60% of
    the way to the surface each side) at 64 sections x 128 angles."""
    mesh = trimesh.load(shared_mesh("fandisk.obj"), process=True)
    axis = morph.default_axis(mesh)
    features = morph.detect_features(mesh)
    grid = Grid(64, 128, 16)
    plain = morph.sample(mesh, axis, grid, through="rays")
    adjusted = morph.sample(mesh, axis, grid, features=features)
    coverage = feature_coverage(adjusted, features, mesh)
    print(f"fandisk: {coverage.fraction:.1%} of the {coverage.reached.sum():.2f} reached sharp-edge length "
          f"(of {coverage.length.sum():.2f}) covered; Hausdorff {fidelity(plain, mesh).hausdorff:.4f} plain, "
          f"{fidelity(adjusted, mesh).hausdorff:.4f} adjusted")
    assert coverage.fraction >= 0.95
    assert feature_coverage(plain, features, mesh).fraction < 0.05
    assert fidelity(adjusted, mesh).rms < fidelity(plain, mesh).rms
