"""The parameter map: closest points on the axis and rays through the sampled mesh."""

import numpy as np
import pytest
import warp as wp

import morph
from kernels import lattice as lattice_kernels
from morph import Grid, parameters, shapes
from morph.parameters import ParameterMap, closest_on_polyline


def brute_force_closest(p, polyline):
    """Closest points and coordinates along a polyline, every segment tried, first wins ties."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    u = np.clip(np.einsum("ksd,sd->ks", p[:, None] - a, ab) / np.einsum("sd,sd->s", ab, ab), 0.0, 1.0)
    q = a + u[..., None] * ab
    d = np.einsum("ksd,ksd->ks", p[:, None] - q, p[:, None] - q)
    s = np.argmin(d, axis=1)
    k = np.arange(len(p))
    return q[k, s], s + u[k, s]


def test_closest_points_on_a_polyline_match_brute_force():
    rng = np.random.default_rng(3)
    angle = np.linspace(0.0, 3.0 * np.pi, 70)  # a helix: the blocks' boxes overlap in x and y
    polyline = np.stack([np.cos(angle), np.sin(angle), 0.2 * angle], axis=1)
    p = rng.normal(size=(2000, 3)) * [1.5, 1.5, 1.0] + [0.0, 0.0, 1.0]
    foot, coordinate = closest_on_polyline(p, polyline, coordinate=True)
    expected_foot, expected_coordinate = brute_force_closest(p, polyline)
    np.testing.assert_allclose(foot, expected_foot, atol=1e-12)
    np.testing.assert_allclose(coordinate, expected_coordinate, atol=1e-9)


def scenes():
    """(name, mesh, axis): a straight axis, a curved one and a sphere whose caps reach the poles."""
    fish = shapes.fish()
    tube = shapes.generalized_cylinder(
        np.stack([np.linspace(-1.0, 1.0, 9), 0.25 * np.linspace(-1.0, 1.0, 9) ** 2, np.zeros(9)], axis=1),
        np.stack([0.4 * np.cos(np.linspace(0, 2 * np.pi, 7)[:-1]), 0.4 * np.sin(np.linspace(0, 2 * np.pi, 7)[:-1])], 1),
    )
    ball = shapes.sphere()
    return [("fish", fish.mesh, fish.axis), ("bent hexagonal tube", tube.mesh, tube.axis), ("sphere", ball.mesh, ball.axis)]


@pytest.fixture(scope="module", params=scenes(), ids=lambda s: s[0])
def parameter_map(request):
    _, mesh, axis = request.param
    grid = Grid(12, 24, 4)
    sampling = morph.sample(mesh, axis, grid)
    points = np.concatenate([mesh.sample(3000, seed=5) if hasattr(mesh, "sample") else mesh.vertices,
                             sampling.vertices])
    return ParameterMap(sampling.vertices, sampling.axis_points, sampling.axis_frames, grid), sampling, points


def _same_lattice(pmap, at, at_global):
    """Whether lattice coordinates agree (θ modulo the seam, and not at a pole, where θ is arbitrary)."""
    m = pmap.grid.angles
    cell_gap = np.abs(np.mod(at[:, 1] - at_global[:, 1] + m / 2, m) - m / 2)
    away_from_poles = (at[:, 0] > -0.999) & (at[:, 0] < pmap.grid.rings - 0.001)
    return np.all(np.abs(at[:, 0] - at_global[:, 0]) < 1e-6) and np.all(cell_gap[away_from_poles] < 1e-6)


def test_window_search_finds_what_a_global_search_finds(parameter_map):
    """The lattice windows settle every ray of these scenes, and their hits' lattice
    coordinates equal those of rays cast against a BVH of the whole sampled mesh (whose
    float32 test lets a ray through a shared vertex, such as a pole, slip between triangles),
    for the search as a whole and for each window on the rays it settles alone."""
    pmap, _, points = parameter_map
    foot, coordinate = pmap.feet(points)
    face_global, at_global = pmap._cast_globally(points, foot)
    reached = face_global >= 0
    assert reached.mean() > 0.99
    face, at, zone = pmap.search(points)  # the windows in turn, from the guessed quad alone
    assert np.all(face >= 0)
    np.testing.assert_array_equal(zone, pmap._zone_of(at))  # the kernel rounds as the host does
    assert _same_lattice(pmap, at[reached], at_global[reached])
    for window in parameters.LATTICE_WINDOWS:
        face, at, _, _, _ = pmap._search_in_window(points, (foot, coordinate), window)
        settled = reached & (face >= 0)
        assert settled.mean() > 0.5
        assert _same_lattice(pmap, at[settled], at_global[settled])


def test_grid_vertices_map_to_their_own_cells(parameter_map):
    pmap, sampling, _ = parameter_map
    g = pmap.grid
    rings = np.arange(1, g.vertex_count - 1)
    rho, theta = pmap.locate(sampling.vertices[rings])
    np.testing.assert_allclose(rho, g.vertex_ring[rings], atol=1e-9)
    gap = np.angle(np.exp(1j * (theta - 2 * np.pi * g.vertex_angle[rings] / g.angles)))
    assert np.abs(gap).max() < 1e-9
    np.testing.assert_array_equal(pmap.zone(sampling.vertices), np.arange(g.vertex_count))


def test_rays_no_window_settles_are_cast_globally(parameter_map, monkeypatch):
    pmap, _, points = parameter_map
    rho, theta = pmap.locate(points)
    monkeypatch.setattr(parameters, "LATTICE_WINDOWS", (-1,))  # an empty window settles nothing
    rho_global, theta_global = pmap.locate(points)
    np.testing.assert_allclose(rho_global, rho, atol=1e-6)
    away_from_poles = (rho > -0.999) & (rho < pmap.grid.rings - 0.001)
    gap = np.angle(np.exp(1j * (theta_global - theta)))
    assert np.abs(gap[away_from_poles]).max() < 1e-6


def test_no_points_locate_to_nothing(parameter_map):
    pmap, _, _ = parameter_map
    nothing = np.zeros((0, 3))
    rho, theta = pmap.locate(nothing)
    assert rho.shape == theta.shape == (0,)
    assert pmap.zone(nothing).shape == (0,)


def test_feet_found_in_the_search_kernel_are_the_closest_points(parameter_map):
    pmap, _, points = parameter_map
    _, _, _, foot, coordinate = pmap._search_in_window(points, None, parameters.LATTICE_WINDOWS[0])
    expected_foot, expected_coordinate = pmap.feet(points)
    np.testing.assert_array_equal(foot, expected_foot)
    np.testing.assert_array_equal(coordinate, expected_coordinate)


@wp.kernel
def _net_of_every_face(rings: int, angles: int, corners: wp.array(dtype=wp.vec3i),
                       lattice: wp.array2d(dtype=wp.vec2d)):
    f = wp.tid()
    corners[f] = lattice_kernels.net_triangle(f, rings, angles)
    for c in range(3):
        weights = wp.vec3d()
        weights[c] = wp.float64(1.0)
        lattice[f, c] = lattice_kernels.net_lattice(f, weights, rings, angles)


@pytest.mark.parametrize("grid", [Grid(2, 3, 0), Grid(5, 8, 2), Grid(7, 16, 3)])
def test_the_kernels_net_is_the_grids(grid):
    """The lattice kernel computes the face net and its corners' lattice coordinates from
    the face index: they equal ``Grid.faces`` and ``corner_lattice`` on every face."""
    count = len(grid.faces)
    corners = wp.empty(count, dtype=wp.vec3i, device="cpu")
    lattice = wp.empty((count, 3), dtype=wp.vec2d, device="cpu")
    wp.launch(_net_of_every_face, dim=count, inputs=[grid.rings, grid.angles], outputs=[corners, lattice], device="cpu")
    np.testing.assert_array_equal(corners.numpy(), grid.faces)
    np.testing.assert_array_equal(lattice.numpy(), parameters.corner_lattice(grid))
