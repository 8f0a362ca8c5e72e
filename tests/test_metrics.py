import numpy as np
import pytest
import trimesh

import morph
from morph.search import point_triangle_distance
from morph.metrics import fidelity, surface_distance


def brute_point_triangle(points, tri, steps=400):
    """Distance to a dense sampling of the triangle: an upper bound that converges from above."""
    u, v = np.meshgrid(np.linspace(0, 1, steps), np.linspace(0, 1, steps))
    keep = u + v <= 1
    u, v = u[keep], v[keep]
    grid = tri[0] + u[:, None] * (tri[1] - tri[0]) + v[:, None] * (tri[2] - tri[0])
    return np.min(np.linalg.norm(points[:, None] - grid[None], axis=2), axis=1)


def test_point_triangle_distance_against_dense_sampling():
    rng = np.random.default_rng(1)
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 0.9, 0.3]])
    points = rng.uniform(-1, 2, size=(60, 3))
    exact = point_triangle_distance(points, np.broadcast_to(tri, (60, 3, 3)))
    approx = brute_point_triangle(points, tri)
    assert np.all(exact <= approx + 1e-12)
    np.testing.assert_allclose(exact, approx, atol=5e-3)


def test_surface_distances_on_the_device_are_the_hosts_exact_ones():
    """SurfaceBVH.distances measures on the device to the triangle the BVH finds, in float64:
    the host's point_triangle_distance to that triangle, to rounding, for points off, on and
    at the corners of the surface, and of a mesh with a degenerate (zero-area) triangle."""
    from morph.search import SurfaceBVH

    rng = np.random.default_rng(3)
    box = morph.shapes.box((1.0, 2.0, 3.0)).mesh
    sliver = trimesh.Trimesh(np.vstack([box.vertices, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]]),
                             np.vstack([box.faces, [[8, 9, 9]]]), process=False)
    for mesh in (trimesh.creation.icosphere(3), box, sliver):
        bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
        points = np.concatenate([rng.uniform(-2.0, 2.0, (400, 3)), mesh.vertices, morph.metrics.surface_samples(mesh, 200, 0)])
        faces = bvh.closest_faces(points)
        host = point_triangle_distance(points, bvh.vertices[bvh.faces[faces]])
        np.testing.assert_allclose(bvh.distances(points), host, rtol=0.0, atol=1e-14)
        if mesh is not sliver:
            assert np.all(bvh.distances(mesh.vertices) == 0.0)


def test_surface_distance_on_a_sphere_is_radial():
    ball = trimesh.creation.icosphere(4, radius=1.0)
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radii = rng.uniform(1.2, 2.0, size=500)
    dist = surface_distance(dirs * radii[:, None], ball)
    # The icosphere is inscribed in the unit sphere, at most ~1e-3 inside it at this level.
    assert np.all(dist >= radii - 1.0 - 1e-12)
    np.testing.assert_allclose(dist, radii - 1.0, atol=2e-3)


def test_fidelity_of_a_mesh_to_itself_is_zero_and_to_a_scaled_copy_is_the_gap():
    ball = trimesh.creation.icosphere(3)
    same = fidelity(ball, ball, samples=5000)
    assert same.hausdorff < 1e-9
    bigger = ball.copy()
    bigger.vertices *= 1.1
    gap = fidelity(bigger, ball, samples=5000)
    diag = np.linalg.norm(np.ptp(ball.vertices, axis=0))
    assert gap.hausdorff == pytest.approx(0.1 / diag, rel=0.05)
    assert gap.rms >= gap.mean > 0.05 / diag
    assert gap.hausdorff >= gap.rms


def test_fidelity_is_reproducible_and_improves_with_the_grid():
    ball = trimesh.creation.icosphere(4)
    axis = [[0, 0, -0.3], [0, 0, 0.3]]
    coarse = morph.sample(ball, axis, morph.Grid(6, 12, 2))
    fine = morph.sample(ball, axis, morph.Grid(24, 48, 8))
    assert fidelity(coarse, ball) == fidelity(coarse, ball)
    assert fidelity(fine, ball).hausdorff < 0.5 * fidelity(coarse, ball).hausdorff
