import numpy as np
import pytest
import trimesh

import morph
from morph import Features, Grid, detect_features, shapes
from morph.metrics import fidelity, surface_distance
from morph.report import face_problems

from feature_checks import (bumpy_ball, chain_coverage, conic_distances, crossing_pairs, point_segment_distance,
                            sampling_problems)

GRIDS = [Grid(7, 16, 3), Grid(16, 32, 6), Grid(24, 64, 8), Grid(33, 47, 5)]


def arc(radius, lo, hi, count=21):
    """A gently bent axis in the xz plane from z = lo to z = hi, bulging by radius - sqrt(radius² - z²)."""
    z = np.linspace(lo, hi, count)
    return np.stack([radius - np.sqrt(radius**2 - z**2), 0.09 * (z - lo) / (hi - lo), z], axis=1)


def square_sweep():
    t = np.linspace(0.0, 1.0, 100)
    curve = np.stack([2 - 2 * np.cos(0.8 * t), 0.3 * t, 2 * np.sin(0.8 * t)], axis=1)
    profile = 0.3 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
    return shapes.generalized_cylinder(curve, profile, caps="flat")


def hex_prism():
    return trimesh.creation.cylinder(radius=1.0, height=2.0, sections=6)


CASES = {
    "box straight": (lambda: trimesh.creation.box((2, 2, 2)), [[0, 0, -0.5], [0, 0, 0.5]], GRIDS),
    "box oblique": (lambda: trimesh.creation.box((2, 2, 2)), [[-0.2, -0.1, -0.5], [0.2, 0.15, 0.5]], GRIDS),
    "box curved": (lambda: trimesh.creation.box((2, 2, 2)), arc(3.0, -0.5, 0.5), GRIDS),
    "subdivided box": (lambda: trimesh.creation.box((2, 1.5, 2.5)).subdivide(), [[0, 0, -0.6], [0, 0, 0.6]], GRIDS),
    "cone straight": (lambda: trimesh.creation.cone(1.0, 2.0, sections=32), [[0, 0, 0.3], [0, 0, 1.1]], GRIDS),
    "cone oblique": (lambda: trimesh.creation.cone(1.0, 2.0, sections=32), [[0.1, 0, 0.3], [-0.1, 0.05, 1.0]], GRIDS),
    "cone curved": (lambda: trimesh.creation.cone(1.0, 2.0, sections=32), arc(1.5, 0.3, 1.0), GRIDS),
    "prism straight": (hex_prism, [[0, 0, -0.5], [0, 0, 0.5]], GRIDS),
    "prism curved": (hex_prism, arc(3.0, -0.5, 0.5), GRIDS[1:]),
    "square sweep": (lambda: square_sweep().mesh, None, GRIDS),
}


@pytest.mark.parametrize("case", list(CASES))
def test_features_are_covered_by_grid_edges_and_diagonals(case):
    make, axis, grids = CASES[case]
    mesh = make()
    axis = square_sweep().axis if axis is None else axis
    features = detect_features(mesh)
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    for grid in grids:
        s = morph.sample(mesh, axis, grid, features=features)
        assert np.all(conic_distances(s, features) < 1e-6 * diag), grid
        coverage = chain_coverage(s, features, 1e-6 * diag)
        assert np.all(coverage >= 0.99), (grid, coverage.round(3))
        # Every moved vertex lies on the input surface, on a sharp edge or a conic point.
        moved = s.vertices[s.moved]
        assert surface_distance(moved, mesh).max() < 1e-9 * diag
        edges = features.points[features.sharp_edges]
        on_edge = point_segment_distance(moved, edges[:, 0], edges[:, 1]).min(axis=1) < 1e-9 * diag
        conic = features.points[features.conic_points]
        on_conic = np.zeros(len(moved), dtype=bool)
        if len(conic):
            on_conic = np.linalg.norm(moved[:, None] - conic[None], axis=2).min(axis=1) < 1e-9 * diag
        assert np.all(on_edge | on_conic)
        # Local coordinates are those of the moved positions.
        f = s.attachment
        rebuilt = s.axis_points[f] + np.einsum("vij,vj->vi", s.axis_frames[f], s.local)
        np.testing.assert_allclose(rebuilt, s.vertices, atol=1e-12)
        np.testing.assert_array_equal(s.faces, grid.triangulate(s.diagonals))


def test_a_grid_too_coarse_for_two_features_says_so():
    mesh = hex_prism()
    features = detect_features(mesh)
    s = morph.sample(mesh, arc(3.0, -0.5, 0.5), Grid(7, 16, 3), features=features)
    report = s.adjustment
    coverage = chain_coverage(s, features, 1e-6 * np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    assert len(report.conflicts) > 0
    losers = set(report.conflicts[:, 2]) | set(report.gaps[:, 0])
    short = set(np.flatnonzero(coverage < 0.99))
    assert len(short) > 0  # this grid is too coarse for every chain
    assert short <= losers  # every chain left uncovered is named in the report
    vertex, winner, loser = report.conflicts[0]
    assert report.owner[vertex] == winner != loser


@pytest.mark.parametrize("grid", [Grid(7, 16, 3), Grid(14, 32, 6), Grid(21, 48, 9), Grid(28, 64, 12)])
def test_the_cube_comes_back(grid):
    cube = shapes.box()
    plain = morph.sample(cube.mesh, cube.axis, grid)
    adjusted = morph.sample(cube.mesh, cube.axis, grid, features=True)
    before = fidelity(plain, cube.mesh).hausdorff
    after = fidelity(adjusted, cube.mesh).hausdorff
    assert after < 1e-5
    assert after * 100 < before
    tm = adjusted.to_trimesh()
    assert tm.is_watertight and tm.volume == pytest.approx(8.0, rel=1e-9)


def test_later_features_win_a_contested_vertex(cube):
    # Two box edges given by hand, on a grid so coarse that they claim the same vertices.
    f = detect_features(cube)
    grid = Grid(3, 4, 1)
    axis = [[0.1, 0.05, -0.4], [-0.05, 0.1, 0.4]]
    for order in ([f.chains[0], f.chains[8]], [f.chains[8], f.chains[0]]):
        edges = np.concatenate([np.stack([c[:-1], c[1:]], axis=1) for c in order])
        s = morph.sample(cube, axis, grid, features=Features.from_lists(cube, edges))
        conflicts = s.adjustment.conflicts
        assert len(conflicts) > 0
        assert np.all(conflicts[:, 1] == 1) and np.all(conflicts[:, 2] == 0)  # the later edge won
        later = f.points[order[1]]
        on_later = point_segment_distance(s.vertices[conflicts[:, 0]], later[:-1], later[1:]).min(axis=1)
        assert np.all(on_later < 1e-12)


def test_no_features_leaves_the_plain_sampling(ball):
    axis = [[0, 0, -0.3], [0, 0, 0.3]]
    plain = morph.sample(ball, axis, Grid(8, 16, 3))
    adjusted = morph.sample(ball, axis, Grid(8, 16, 3), features=True)
    np.testing.assert_array_equal(adjusted.vertices, plain.vertices)
    assert not adjusted.moved.any() and not adjusted.diagonals.any()
    assert plain.adjustment is None and adjusted.adjustment is not None


def test_features_of_another_mesh_are_refused(cube, ball):
    with pytest.raises(morph.InputError, match="same mesh"):
        morph.sample(ball, [[0, 0, -0.3], [0, 0, 0.3]], Grid(5, 8, 2), features=detect_features(cube))


def test_vertices_moved_onto_edges_take_a_triangle_beside_the_edge(monkeypatch):
    """With detected features the input triangle under a vertex moved onto a sharp edge is
    one of the edge's two faces, found without a search; given as lists, the features make
    the same sampling through the input's BVH."""
    from morph.search import SurfaceBVH

    shape = morph.shapes.cylinder()
    mesh, grid = shape.mesh, morph.Grid(10, 24, 3)
    detected = morph.detect_features(mesh)
    assert len(detected.conic_points) == 0 and len(detected.chains) == 2  # the two rims
    bvh = SurfaceBVH(mesh.vertices, mesh.faces)
    monkeypatch.setattr(bvh, "closest_faces", lambda p: pytest.fail("searched the BVH for a moved vertex"))
    s = morph.sample(mesh, shape.axis, grid, bvh=bvh, features=detected)
    moved = np.flatnonzero(s.moved)
    assert len(moved) >= 2 * grid.angles
    corners = mesh.faces[s.face_index[moved]]
    # On an edge of its face: the weight of the corner off the edge is exactly zero.
    assert np.all(np.count_nonzero(s.barycentric[moved] > 0, axis=1) <= 2)
    on_input = np.einsum("kc,kcd->kd", s.barycentric[moved], mesh.vertices[corners])
    np.testing.assert_allclose(on_input, s.vertices[moved], atol=1e-12)
    listed = morph.sample(mesh, shape.axis, grid, features=morph.Features.from_lists(mesh, detected.sharp_edges))
    np.testing.assert_array_equal(listed.vertices, s.vertices)
    on_input = np.einsum("kc,kcd->kd", listed.barycentric[moved], mesh.vertices[mesh.faces[listed.face_index[moved]]])
    np.testing.assert_allclose(on_input, listed.vertices[moved], atol=1e-12)


@pytest.mark.parametrize("cylinder", [True, False])
def test_nearest_point_on_a_segment_beats_a_dense_scan(cylinder):
    """The closed-form search of the half-line metric finds, on every segment, a point at
    least as near as the best of 2001 evenly spaced ones (within rounding)."""
    from morph.adjustment import _half_line_metric, _nearest_on_segment

    rng = np.random.default_rng(11)
    k = 400
    a, b = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    half_line = (rng.normal(size=(k, 3)) * 0.3, d, np.full(k, cylinder))
    lo, hi = rng.uniform(0.0, 0.5, k), rng.uniform(0.5, 1.0, k)
    seg = np.arange(k)
    best = _nearest_on_segment(a, b, seg, lo, hi, half_line)
    assert np.all((best >= lo) & (best <= hi))
    found = _half_line_metric(a + best[:, None] * (b - a), half_line)
    scan = np.linspace(0.0, 1.0, 2001)
    dense = np.stack([_half_line_metric(a + (lo + s * (hi - lo))[:, None] * (b - a), half_line) for s in scan])
    assert np.all(found <= dense.min(axis=0) + 1e-12)


@pytest.mark.parametrize("name, axis, grid", [("gear", None, Grid(40, 96, 10)),
                                              ("box curved", arc(3.0, -0.5, 0.5), Grid(12, 32, 4))])
def test_short_segments_need_no_inner_samples(monkeypatch, name, axis, grid):
    """Sharp edges tessellated finer than the grid: leaving out the inner samples of short
    segments whose ends' zones are one or side neighbours changes nothing (same vertices,
    diagonals and owners as sampling every segment densely), and does leave most out."""
    import morph.adjustment as adjustment

    if name == "gear":
        angle = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        r = np.where(np.arange(24) % 2 == 0, 1.0, 0.85)
        profile = np.stack([r * np.cos(angle), r * np.sin(angle)], axis=1)
        curve = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
        shape = shapes.generalized_cylinder(curve, profile, samples=120, caps="flat")
        mesh, axis = shape.mesh, shape.axis
    else:
        mesh = trimesh.creation.box((2, 2, 2)).subdivide_to_size(0.06)
    features = detect_features(mesh)
    calls = []
    real = adjustment._initial_samples
    monkeypatch.setattr(adjustment, "_initial_samples", lambda *a: calls.append(real(*a)) or calls[-1])
    fast = morph.sample(mesh, axis, grid, features=features)
    monkeypatch.setattr(adjustment, "DIRECT_CELLS", -1.0)
    dense = morph.sample(mesh, axis, grid, features=features)
    (_, t_fast), (_, t_dense) = calls
    inner = lambda t: np.count_nonzero((t > 0.0) & (t < 1.0))  # noqa: E731
    assert inner(t_fast) < 0.5 * inner(t_dense)
    np.testing.assert_array_equal(fast.vertices, dense.vertices)
    np.testing.assert_array_equal(fast.diagonals, dense.diagonals)
    np.testing.assert_array_equal(fast.moved, dense.moved)


def test_moved_vertices_stay_in_their_zones(shared_mesh, monkeypatch):
    """Every vertex moved onto a feature lies in its own deformation zone, also where the
    nearest point of an edge fell a hair outside it and was pulled back in; a pulled point
    is at least as near the vertex's half-line as the run's first sample (inside), and
    nearly always nearer."""
    import morph.adjustment as adjustment
    from morph.parameters import ParameterMap

    mesh = trimesh.load(shared_mesh("fandisk.obj"), process=True)
    grid = Grid(64, 128, 16)
    pulled = []
    real = adjustment._pull_inside

    def recording(pmap, a, b, seg, t, t_in, zone):
        out = real(pmap, a, b, seg, t, t_in, zone)
        pulled.append((a, b, seg, t_in, out, out != t, zone))
        return out

    monkeypatch.setattr(adjustment, "_pull_inside", recording)
    s = morph.sample(mesh, None, grid, features=True, through="rays")
    moved = np.flatnonzero(s.moved)
    pmap = ParameterMap(morph.sample(mesh, None, grid, through="rays").vertices, s.axis_points, s.axis_frames, grid)
    np.testing.assert_array_equal(pmap.zone(s.vertices[moved]), moved)
    (a, b, seg, t_in, t, changed, zone), = pulled
    assert changed.sum() >= 10  # the case arises on this mesh at this grid
    half_line = adjustment._half_lines_of((s.axis_points, s.axis_frames), grid, zone[changed])
    at = lambda u: a[seg[changed]] + u[changed, None] * (b[seg[changed]] - a[seg[changed]])  # noqa: E731
    pulled_metric = adjustment._half_line_metric(at(t), half_line)
    first_metric = adjustment._half_line_metric(at(t_in), half_line)
    assert np.all(pulled_metric <= first_metric + 1e-12)
    assert np.mean(pulled_metric < first_metric) > 0.9


def test_zone_crossings_in_one_launch_match_the_host_search(monkeypatch):
    """The Warp kernel that runs every zone-crossing search at once finds the same
    crossings as the numpy search that locates each step with every window, and settles
    nearly all of them in the quads its guesses fall in; the unsettled ones take the host's."""
    import morph.adjustment as adjustment

    calls = []
    real = adjustment._crossings
    monkeypatch.setattr(adjustment, "_crossings", lambda *args: calls.append(args) or real(*args))
    mesh = trimesh.creation.box((2, 2, 2))
    morph.sample(mesh, arc(3.0, -0.5, 0.5), Grid(16, 32, 6), features=True)
    (pmap, a, b, seg, t_out, t_in, zone), = calls
    assert len(seg) >= 50
    mid = a[seg] + (0.5 * (t_out + t_in))[:, None] * (b[seg] - a[seg])
    foot = pmap.feet(mid)
    t, settled = pmap.crossings(a[seg], b[seg] - a[seg], t_out, t_in, zone, foot, adjustment.CROSSING_STEPS)
    host = adjustment._crossings_on_host(pmap, a, b, seg, t_out, t_in, zone, foot)
    assert settled.mean() > 0.9
    np.testing.assert_allclose(t[settled], host[settled], rtol=0, atol=1e-9)
    lo, hi = np.minimum(t_out, t_in), np.maximum(t_out, t_in)
    assert np.all((t >= lo) & (t <= hi))
    monkeypatch.setattr(type(pmap), "crossings", lambda self, *args: (np.zeros(len(args[0])), np.zeros(len(args[0]), bool)))
    np.testing.assert_array_equal(real(pmap, a, b, seg, t_out, t_in, zone), host)


# -- the guard: adjustment adds no flipped, degenerate or crossing faces -------------------------


def _unguarded(mesh, axis, grid, features):
    """The plain sampling, and the adjustment's vertices and faces with the guard off."""
    from morph.adjustment import adjust
    from morph.search import SurfaceBVH

    plain = morph.sample(mesh, axis, grid)
    vertices, _, _, report = adjust(plain, features, SurfaceBVH(mesh.vertices, mesh.faces), guard=False)
    return plain, vertices, grid.triangulate(report.split)


def test_forced_on_a_noisy_surface_the_guard_keeps_the_plain_samplings_quality():
    """Every sharp edge of a noisy ball (features=True): without the guard the adjusted
    sampling has flipped, degenerate and crossing faces the plain one lacks; with it, none."""
    mesh, axis, grid = bumpy_ball(), [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], Grid(24, 48, 6)
    features = detect_features(mesh)
    plain, vertices, faces = _unguarded(mesh, axis, grid, features)
    degenerate, flipped = face_problems(vertices, faces, plain.axis_points, plain.attachment)
    assert flipped.sum() > 5 and degenerate.sum() > 5 and len(crossing_pairs(vertices, faces)) > 0
    s = morph.sample(mesh, axis, grid, features=features)
    flipped, degenerate, crossing = sampling_problems(s)
    assert sampling_problems(plain) == (0, 0, set())
    assert (flipped, degenerate, crossing) == (0, 0, set())
    assert s.moved.sum() > 1000  # it got there by splitting quads the other way, undoing few moves
    assert len(s.adjustment.resplit) > 10 and len(s.adjustment.undone) < 20


@pytest.mark.parametrize("name", ["cow.obj", "suzanne.obj"])
def test_forced_on_a_sculpted_mesh_no_face_flips_that_did_not_in_the_plain_sampling(shared_mesh, name):
    mesh = morph.io.load_mesh(shared_mesh(name))
    grid = Grid(32, 64, 8)
    plain = morph.sample(mesh, None, grid, on_miss="fill", hit="last", through="rays")
    s = morph.sample(mesh, None, grid, features=True, on_miss="fill", hit="last", through="rays")
    assert s.moved.sum() > 200
    flipped, degenerate, crossing = sampling_problems(s)
    plain_flipped, _, plain_crossing = sampling_problems(plain)
    assert flipped <= plain_flipped and crossing <= plain_crossing
    assert degenerate <= 10  # in line along a chain, in quads a chain's diagonal holds


@pytest.mark.parametrize("name", ["cow.obj", "fandisk.obj"])
def test_through_the_flow_the_guard_adds_no_face_facing_against_the_input(shared_mesh, name):
    """Forced features on the cow, the fandisk's own: adjusted through the flow, the sampling
    has no more flipped faces (facing against the input, not degenerate: three vertices
    moved in line along a chain have no normal) than the plain flowed one (the guard reads
    the flow's flips, not the rays', and of the faces the plain sampling has: its quads split
    its own way)."""
    mesh = morph.io.load_mesh(shared_mesh(name))
    grid = Grid(32, 64, 8)
    plain = morph.sample(mesh, None, grid, through="flow")
    s = morph.sample(mesh, None, grid, features=True, through="flow")
    assert s.through == "flow" and s.moved.sum() > 100
    assert s.report.flipped_faces <= plain.report.flipped_faces
    # The guard started from the plain sampling's own split, and turned quads away from it.
    report = s.adjustment
    np.testing.assert_array_equal(report.base, plain.diagonals)
    assert np.all((report.split[report.resplit] == 2) != (plain.diagonals[report.resplit] == 2))


def test_what_the_guard_undid_is_in_the_report():
    mesh, axis, grid = bumpy_ball(amplitude=0.08, seed=3), [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], Grid(24, 48, 6)
    plain = morph.sample(mesh, axis, grid, through="rays")
    s = morph.sample(mesh, axis, grid, features=True, through="rays")
    report = s.adjustment
    assert len(report.undone) > 0 and np.all(np.diff(report.undone) > 0)
    assert len(report.undone_owner) == len(report.undone) and np.all(report.undone_owner >= 0)
    # An undone vertex is back on its half-line's hit, with the plain sampling's hit and coordinates.
    u = report.undone
    assert not s.moved[u].any() and np.all(report.owner[u] == -1)
    np.testing.assert_array_equal(s.vertices[u], plain.vertices[u])
    np.testing.assert_array_equal(s.face_index[u], plain.face_index[u])
    np.testing.assert_array_equal(s.local[u], plain.local[u])
    # Quads split the other way are the sampling's own splits, not the chains' diagonals.
    assert np.all(report.diagonals[report.resplit] == 0) and np.all(s.diagonals[report.resplit] == 2)
    np.testing.assert_array_equal(s.faces, grid.triangulate(s.diagonals))


@pytest.mark.parametrize("make", [shapes.box, shapes.cone], ids=["cube", "cone"])
def test_the_guard_leaves_the_papers_cube_and_cone_alone(make):
    shape = make()
    s = morph.sample(shape.mesh, shape.axis, Grid(7, 16, 3), features=True)
    assert len(s.adjustment.undone) == 0 and len(s.adjustment.resplit) == 0
    assert sampling_problems(s) == (0, 0, set())


def test_a_chain_turning_through_a_quad_leaves_no_degenerate_face():
    """A cube turned so that its edges cross the grid obliquely: where a chain passes three
    corners of a quad, the guard splits the quad through the middle one (the other split
    would hold a zero-area face along the edge); the chains stay covered."""
    cube = shapes.box()
    mesh = cube.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(35.0), [1.0, 1.0, 0.0]))
    features = detect_features(mesh)
    plain, vertices, faces = _unguarded(mesh, cube.axis, Grid(7, 16, 3), features)
    assert face_problems(vertices, faces, plain.axis_points, plain.attachment)[0].sum() > 5
    s = morph.sample(mesh, cube.axis, Grid(7, 16, 3), features=features)
    assert sampling_problems(s) == (0, 0, set()) and len(s.adjustment.resplit) > 0
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    assert np.all(chain_coverage(s, features, 1e-6 * diag) >= 0.99)


def test_float64_crossing_test_agrees_with_the_warp_kernel():
    """The guard's float64 triangle-pair test and morph.check's Warp kernel agree on random
    pairs of triangles (each pair far from the others, so the kernel sees only its own)."""
    import warp as wp

    from kernels import intersect
    from morph.adjustment import triangles_cross

    rng = np.random.default_rng(8)
    k = 3000
    first, second = rng.normal(size=(k, 3, 3)), rng.normal(size=(k, 3, 3)) * 0.8 + 0.3
    apart = 20.0 * np.arange(k)[:, None, None] * np.array([1.0, 0.0, 0.0])
    points = np.stack([first + apart, second + apart], axis=1).reshape(-1, 3)
    tri = np.arange(len(points), dtype=np.int32).reshape(-1, 3)
    device = morph.device.resolve("cpu")
    mesh = wp.Mesh(points=wp.array(points.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(tri.ravel(), dtype=wp.int32, device=device))
    out = wp.zeros(len(tri), dtype=wp.int32, device=device)
    wp.launch(intersect.count_self_intersections, dim=len(tri),
              inputs=[mesh.id, mesh.points, wp.array(tri, dtype=wp.vec3i, device=device), 0], outputs=[out],
              device=device)
    kernel = out.numpy()[0::2] > 0  # triangle 2i counts 2i + 1, the only later one near it
    ours = triangles_cross(first, second)
    assert 0.1 < ours.mean() < 0.9
    assert np.mean(kernel == ours) > 0.999  # float32 and float64 may part on a grazing pair
