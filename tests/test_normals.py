"""Every normal the library computes is finite, zero-area triangles included, at any scale."""

import numpy as np
import pytest
import trimesh

from morph import detect_features
from morph.features import angle_defects, dihedral_angles, face_normals
from viewer.renderer import VertexNormals


def tetrahedron_with_a_sliver():
    """A closed tetrahedron (base 0, 1, 2 in z = 0, apex 3) whose edge 0-1 is split at 4 on
    the base's side and at 5 and 4 on the side face's: the triangle (0, 4, 5) between them
    has its three corners on that edge, and no area. Face 7 is that sliver."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.0, 0.0],
                  [0.25, 0.0, 0.0]])
    f = np.array([[0, 2, 4], [4, 2, 1], [0, 5, 3], [5, 4, 3], [4, 1, 3], [0, 3, 2], [1, 2, 3], [0, 4, 5]])
    return v, f


def test_a_zero_area_face_borrows_its_neighbours_normal():
    v, f = tetrahedron_with_a_sliver()
    adjacency = trimesh.graph.face_adjacency(f)
    normals = face_normals(v, f, adjacency)
    assert np.all(np.isfinite(normals))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = np.linalg.norm(cross, axis=1)
    assert area[7] == 0.0  # the sliver
    np.testing.assert_allclose(normals[:7], cross[:7] / area[:7, None])
    # Its neighbours face -z (the base, across 0-4) and -y (the side, across 4-5 and 5-0):
    # it takes their normalised sum.
    np.testing.assert_allclose(normals[7], np.array([0.0, -2.0, -1.0]) / np.sqrt(5.0))
    # So its edges do not all read as 90 degree creases, as a zero normal would make them:
    # the base's edge is still sharper than 30 degrees, the side's are not.
    angles = np.degrees(dihedral_angles(v, f, adjacency))
    beside = {tuple(sorted(set(f[a]) & set(f[b]))): angle for (a, b), angle in zip(adjacency, angles) if 7 in (a, b)}
    assert beside[(0, 4)] == pytest.approx(np.degrees(np.arccos(1.0 / np.sqrt(5.0))))
    assert beside[(4, 5)] == beside[(0, 5)] == pytest.approx(np.degrees(np.arccos(2.0 / np.sqrt(5.0))))


def test_an_isolated_zero_area_face_gets_plus_z():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 1, 2], [0, 3, 4]])
    normals = face_normals(v, f)
    np.testing.assert_array_equal(normals[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(normals[1], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e9])
def test_normals_and_defects_do_not_depend_on_the_units(scale):
    v, f = tetrahedron_with_a_sliver()
    adjacency = trimesh.graph.face_adjacency(f)
    np.testing.assert_allclose(face_normals(v * scale, f, adjacency), face_normals(v, f, adjacency), atol=1e-12)
    defects = angle_defects(v * scale, f)
    assert np.all(np.isfinite(defects))
    np.testing.assert_allclose(defects, angle_defects(v, f), atol=1e-12)
    # A closed surface: the defects add up to 4π (Gauss-Bonnet), the sliver's corners included.
    assert defects.sum() == pytest.approx(4.0 * np.pi)


def test_a_tiny_ball_has_no_sharp_edges():
    # trimesh zeroes the normals of triangles smaller than its absolute tolerance; a ball a
    # ten-millionth of a unit across then read as all creases (every edge at 90 degrees).
    ball = trimesh.creation.icosphere(subdivisions=2)
    ball.apply_scale(1e-7)
    f = detect_features(ball)
    assert len(f.sharp_edges) == 0 and len(f.conic_points) == 0


@pytest.mark.parametrize("scale", [1e-30, 1.0, 1e30])
def test_vertex_normals_are_finite_unit_vectors(scale):
    v, f = tetrahedron_with_a_sliver()
    # Two more vertices on one zero-area triangle of their own, and one with no triangle.
    v = np.concatenate([v, [[3.0, 0.0, 0.0], [4.0, 0.0, 0.0], [9.0, 9.0, 9.0]]]) * scale
    f = np.concatenate([f, [[1, 6, 7]]])
    normals = VertexNormals(f, len(v))(v)
    assert normals.dtype == np.float32 and np.all(np.isfinite(normals))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(normals[[6, 7, 8]], np.tile([0.0, 0.0, 1.0], (3, 1)))  # no area around them
    # The tetrahedron's apex faces away from the base, whatever the units.
    assert normals[3] @ np.array([1.0, 1.0, 1.0]) > 0.0


def test_vertex_normals_skip_the_triangles_of_a_non_finite_vertex():
    v, f = tetrahedron_with_a_sliver()
    v = v.copy()
    v[2] = np.nan
    normals = VertexNormals(f, len(v))(v)
    assert np.all(np.isfinite(normals))
    np.testing.assert_array_equal(normals[2], [0.0, 0.0, 1.0])
    # The apex keeps the faces without vertex 2: the side y = 0, facing -y.
    np.testing.assert_allclose(normals[3], [0.0, -1.0, 0.0], atol=1e-6)
