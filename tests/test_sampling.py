import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, SamplingError
from morph.metrics import surface_distance
from morph.sampling import half_lines

from conftest import assert_same_sampling, bumpy, moved, ray_triangle_parameters, rigid_motion, sampled_on_threads


def brute_force_first_hits(origins, directions, triangles, offset):
    """Float64 Möller–Trumbore of every ray against every triangle; nearest hit past ``offset``."""
    det, u, v, t = ray_triangle_parameters(origins, directions, triangles)
    ok = (np.abs(det) > 1e-300) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > offset)
    t = np.where(ok, t, np.inf)
    face = np.argmin(t, axis=1)
    dist = t[np.arange(len(t)), face]
    # How far the hit is from the triangle's border: a hit on an edge may pick either face.
    margin = np.minimum(np.minimum(u, v), 1 - u - v)[np.arange(len(t)), face]
    return face, dist, margin


def small_meshes():
    box = trimesh.creation.box((2.0, 1.6, 3.0))
    ball = trimesh.creation.icosphere(2, radius=1.3)
    bumpy = trimesh.creation.icosphere(2)
    bumpy.vertices *= (1.0 + 0.15 * np.sin(3 * bumpy.vertices[:, [0]]) * np.cos(2 * bumpy.vertices[:, [1]]))
    return {"box": box, "ball": ball, "bumpy": bumpy}


AXES = {
    "straight": [[0.05, -0.03, -0.4], [0.02, 0.04, 0.45]],
    "oblique": [[-0.2, -0.1, -0.3], [0.15, 0.2, 0.35]],
    "bent": [[0.0, 0.0, -0.35], [0.1, 0.05, 0.0], [0.0, 0.15, 0.3]],
}


@pytest.mark.parametrize("name", ["box", "ball", "bumpy"])
@pytest.mark.parametrize("axis", ["straight", "oblique", "bent"])
@pytest.mark.parametrize("method", ["bvh", "wide"])
def test_kernel_hits_equal_brute_force(name, axis, method, device):
    mesh = small_meshes()[name]
    grid = Grid(6, 13, 3)
    s = morph.sample(mesh, AXES[axis], grid, device=device, method=method)
    origins, directions = half_lines(s.axis_points, s.axis_frames, grid)
    offset = morph.constants.RAY_OFFSET * np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    face, dist, margin = brute_force_first_hits(origins, directions, mesh.triangles, offset)
    clear = margin > 1e-6
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(s.face_index[clear], face[clear])
    np.testing.assert_allclose(s.distance, dist, rtol=1e-9)
    np.testing.assert_allclose(s.vertices, origins + dist[:, None] * directions, rtol=0, atol=1e-9 * dist.max())


@pytest.mark.parametrize("name", ["box", "ball", "bumpy"])
def test_sampling_vertices_lie_on_the_input_surface(name):
    mesh = small_meshes()[name]
    s = morph.sample(mesh, AXES["oblique"], Grid(9, 20, 4))
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    assert surface_distance(s.vertices, mesh).max() < 1e-9 * diag
    # The barycentric weights rebuild each vertex on the triangle it hit.
    on_face = np.einsum("vc,vcd->vd", s.barycentric, mesh.triangles[s.face_index])
    np.testing.assert_allclose(on_face, s.vertices, atol=1e-9 * diag)


def test_sampling_layout_and_local_coordinates(cube):
    grid = Grid(7, 16, 3)
    s = morph.sample(cube, [[0, 0, -0.5], [0, 0, 0.5]], grid)
    V = grid.vertex_count
    assert s.vertices.shape == (V, 3) and s.vertices.dtype == np.float64
    assert s.local.shape == (V, 3) and s.attachment.shape == (V,)
    assert s.face_index.shape == (V,) and s.barycentric.shape == (V, 3)
    assert s.axis_points.shape == (7, 3) and s.axis_frames.shape == (7, 3, 3)
    assert s.faces.shape == (grid.triangle_count, 3) and s.faces.dtype == np.int64
    rebuilt = s.axis_points[s.attachment] + np.einsum("vij,vj->vi", s.axis_frames[s.attachment], s.local)
    np.testing.assert_allclose(rebuilt, s.vertices, atol=1e-12)
    # Cylinder vertices lie in their section's normal plane: no tangential local coordinate.
    cyl = grid.sheet == morph.grid.CYLINDER
    np.testing.assert_allclose(s.local[cyl, 0], 0.0, atol=1e-12)
    tm = s.to_trimesh()
    assert tm.is_watertight and tm.volume > 0  # faces wind outward
    assert len(tm.vertices) == V


def test_sampling_follows_a_rigid_motion(ball):
    axis = morph.Axis(AXES["bent"], up=[1, 0, 0])
    grid = Grid(8, 16, 3)
    matrix = rigid_motion(3)
    a = morph.sample(ball, axis, grid)
    b = morph.sample(moved(ball, matrix), axis.transformed(matrix), grid)
    np.testing.assert_allclose(b.vertices, a.vertices @ matrix[:3, :3].T + matrix[:3, 3], atol=1e-9)
    np.testing.assert_allclose(b.local, a.local, atol=1e-9)


def test_a_mesh_with_a_hole_reports_where_the_half_lines_miss(ball):
    holed = ball.copy()
    top = holed.triangles_center[:, 2] > 0.9
    holed.update_faces(~top)
    with pytest.raises(SamplingError) as info:
        morph.sample(holed, [[0, 0, -0.3], [0, 0, 0.3]], Grid(5, 16, 3))
    message = str(info.value)
    assert "missed the surface" in message and "end cap pole" in message and "holes" in message
    misses = info.value.misses
    assert misses.shape[1] == 3 and len(misses) == int(message.split()[0])
    sheets = set(misses.T[0].tolist())
    assert sheets == {morph.grid.END_CAP}


def test_an_axis_outside_the_mesh_is_reported(ball):
    with pytest.raises(SamplingError, match="the axis leaves the object: sections 0-4 of 0-4 lie outside"):
        morph.sample(ball, [[3, 0, 0], [3, 0, 1]], Grid(5, 8, 2))
    # Partly outside: sections 0..2 at z <= 0.75 are inside the unit ball, 3 and 4 are not.
    with pytest.raises(SamplingError, match="sections 3-4 of 0-4 lie outside"):
        morph.sample(ball, [[0, 0, 0], [0, 0, 1.5]], Grid(5, 8, 2))


def test_default_axis_is_inside_along_the_principal_direction():
    long_box = trimesh.creation.box((1.0, 1.5, 4.0))
    long_box.apply_transform(rigid_motion(7))
    axis = morph.default_axis(long_box)
    direction = np.diff(axis.points, axis=0)[0]
    direction /= np.linalg.norm(direction)
    long_side = rigid_motion(7)[:3, 2]
    assert abs(abs(direction @ long_side) - 1.0) < 1e-9
    np.testing.assert_allclose(axis.points.mean(axis=0), long_box.center_mass, atol=1e-9)
    assert axis.length == pytest.approx(0.6 * 4.0, rel=1e-9)
    morph.sample(long_box, axis, Grid(6, 12, 2))


def test_default_axis_refuses_a_centroid_outside():
    ring = trimesh.creation.torus(major_radius=2.0, minor_radius=0.5)
    with pytest.raises(morph.InputError, match="centroid"):
        morph.default_axis(ring)


def test_half_lines_of_some_vertices_are_those_rows_of_all():
    from morph.sampling import half_lines

    shape = morph.shapes.fish()
    grid = morph.Grid(9, 12, 3)
    s = morph.sample(shape.mesh, shape.axis, grid)
    origins, directions = half_lines(s.axis_points, s.axis_frames, grid)
    some = np.random.default_rng(4).permutation(grid.vertex_count)[:40]
    some = np.concatenate([some, [0, grid.vertex_count - 1]])
    o, d = half_lines(s.axis_points, s.axis_frames, grid, some)
    np.testing.assert_array_equal(o, origins[some])
    np.testing.assert_array_equal(d, directions[some])
    # Each sampling vertex lies on its own half-line, at its distance from the origin.
    np.testing.assert_allclose(origins + s.distance[:, None] * directions, s.vertices, atol=1e-12)


def test_misses_down_the_wide_tree_are_found_where_the_bvh_finds_them():
    ball = trimesh.creation.icosphere(3)
    ball.update_faces(ball.triangles_center[:, 2] < 0.8)  # a hole at the top
    grid = Grid(8, 24, 4)
    axis = [[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]]
    by_bvh = morph.sample(ball, axis, grid, method="bvh", on_miss="fill")
    by_wide = morph.sample(ball, axis, grid, method="wide", on_miss="fill")
    assert by_bvh.filled.any()
    np.testing.assert_array_equal(by_wide.filled, by_bvh.filled)
    with pytest.raises(SamplingError, match="end cap pole"):
        morph.sample(ball, axis, grid, method="wide")


@pytest.mark.parametrize("method", ["bvh", "wide"])
@pytest.mark.parametrize("threads", [2, 3])
def test_splitting_a_sampling_over_threads_changes_no_bit(monkeypatch, method, threads):
    monkeypatch.setattr(morph.device, "MIN_ITEMS_PER_THREAD", 64)  # split even small launches
    args = (bumpy(3), AXES["bent"], Grid(12, 40, 4))
    assert_same_sampling(sampled_on_threads(threads, *args, method=method), sampled_on_threads(1, *args, method=method))


@pytest.mark.parametrize("method", ["cells", "fans", "raster", None])
def test_unknown_sampling_methods_are_refused_naming_the_accepted_ones(method):
    with pytest.raises(morph.InputError, match="must be one of 'auto', 'bvh', 'wide'"):
        morph.sample(trimesh.creation.icosphere(2), AXES["straight"], Grid(6, 12, 2), method=method)


@pytest.mark.parametrize("method, search", [("auto", "wide"), ("bvh", "bvh"), ("wide", "wide")])
def test_a_sampling_logs_its_search_device_and_times(caplog, method, search):
    with caplog.at_level("DEBUG", logger="axismorph"):
        morph.sample(trimesh.creation.icosphere(2), AXES["straight"], Grid(6, 12, 2), device="cpu", method=method,
                     features=True)
    messages = [r.getMessage() for r in caplog.records if r.name == "axismorph"]
    cast = [m for m in messages if m.startswith("casting the half-lines took ")]
    assert len(cast) == 1 and f"search={search}" in cast[0] and "device=cpu" in cast[0]
    assert any(m.startswith("feature adjustment took ") for m in messages)


def test_one_mesh_shares_one_surface_bvh_while_it_lives_unchanged(monkeypatch):
    """Matching, sampling and the report of one object build its trees once: SurfaceBVH.of
    gives the same one for the same unchanged mesh, a new one once the mesh is changed in
    place, and forgets it with the mesh."""
    import gc

    from morph.search import SurfaceBVH, surface

    source, target = morph.shapes.box((2.0, 2.0, 2.0)).mesh.copy(), morph.shapes.box((1.0, 2.0, 3.0)).mesh.copy()
    built = []
    init = SurfaceBVH.__init__

    def counted(self, vertices, faces, device=None):
        built.append(next((name for name, m in (("source", source), ("target", target))
                           if np.array_equal(vertices, m.vertices) and np.array_equal(faces, m.faces)), "other"))
        init(self, vertices, faces, device)

    monkeypatch.setattr(SurfaceBVH, "__init__", counted)
    m = morph.Morph(source, target, grid=Grid(8, 16, 2), device="cpu")
    assert m.reports["source"].fidelity.hausdorff < 1e-9
    assert built.count("source") == 1 and built.count("target") == 1  # matching, sampling, report: one each
    first = SurfaceBVH.of(source, "cpu")
    assert SurfaceBVH.of(source, "cpu") is first
    assert SurfaceBVH.of(source.copy(), "cpu") is not first  # another mesh of the same data
    source.vertices[:, 0] *= 2.0
    changed = SurfaceBVH.of(source, "cpu")
    assert changed is not first and np.array_equal(changed.vertices, source.vertices)
    key = (id(source), "cpu")
    del source, m, first, changed
    gc.collect()
    assert key not in surface._shared
