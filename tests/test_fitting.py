"""Fitted axes (morph.fit_axis) and axes matched to each other (morph.match_axes)."""

import functools

import numpy as np
import pytest
import trimesh

import morph
from morph import fitting
from morph.search import SurfaceBVH

from conftest import ray_triangle_parameters

FINE = morph.Grid(32, 64, 8)


def winding_numbers(mesh, points):
    """The generalized winding number of ``mesh`` at each of ``points (K, 3)``, brute force:
    the solid angles of all its triangles (Van Oosterom and Strackee) over 4π."""
    a, b, c = (mesh.triangles[None, :, i] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("kfd,kfd->kf", a, np.cross(b, c))
    dots = (la * lb * lc + np.einsum("kfd,kfd->kf", a, b) * lc + np.einsum("kfd,kfd->kf", b, c) * la
            + np.einsum("kfd,kfd->kf", c, a) * lb)
    return 2.0 * np.arctan2(det, dots).sum(axis=1) / (4.0 * np.pi)


def inside(mesh, axis, count=64):
    """Whether ``count`` points along ``axis`` lie inside ``mesh`` by their winding number
    (over two parts that overlap it is 2; inside a cavity, 0)."""
    mesh = morph.io.load_mesh(mesh)
    return bool(np.all(winding_numbers(mesh, axis.resample(count)) > 0.5))


def bent_tube(sweep_degrees=140.0, radius=2.0, tube=0.45):
    """A round tube swept along a circular arc: no straight axis sees it whole."""
    t = np.linspace(0.0, np.radians(sweep_degrees), 40)
    curve = np.stack([radius * np.cos(t), radius * np.sin(t), np.zeros_like(t)], axis=1)
    theta = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    profile = tube * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return morph.shapes.generalized_cylinder(curve, profile, samples=48).mesh


def lopsided():
    """A tapering tube with a lopsided profile: its ends differ and it has no rotational symmetry."""
    theta = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    profile = 0.4 * np.stack([np.cos(theta) * (1.0 + 0.35 * np.cos(theta) + 0.15 * np.sin(2.0 * theta)),
                              0.6 * np.sin(theta)], axis=1)
    curve = np.array([[0.0, 0.0, -1.2], [0.0, 0.0, 1.2]])
    return morph.shapes.generalized_cylinder(curve, profile, scale=lambda s: 1.0 - 0.5 * s, samples=32).mesh


def turn_about_tangent(a, b, tangent):
    """Angle in degrees between ``a`` and ``b`` projected onto the plane normal to ``tangent``."""
    t = tangent / np.linalg.norm(tangent)
    a, b = a - np.dot(a, t) * t, b - np.dot(b, t) * t
    cos = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def rotation(direction, degrees, point):
    return trimesh.transformations.rotation_matrix(np.radians(degrees), direction, point)


SHAPES = {
    "long box": lambda: morph.shapes.box((4.0, 1.0, 1.2)).mesh,
    "cylinder": lambda: morph.shapes.cylinder().mesh,
    "fish": lambda: morph.shapes.fish().mesh,
    "sickle": lambda: morph.shapes.sickle().mesh,
}


@pytest.mark.parametrize("name", SHAPES)
def test_fitted_axis_of_a_shape_lies_inside_and_its_probe_sampling_has_no_misses(name, device):
    mesh = SHAPES[name]()
    axis = morph.fit_axis(mesh, device=device)
    assert inside(mesh, axis)
    sampling = morph.sample(mesh, axis, fitting.PROBE_GRID, device, on_miss="fill")
    assert sampling.report.misses == 0
    assert axis.up is not None and abs(np.dot(axis.up, axis.points[1] - axis.points[0])) < 1e-9


def test_a_long_box_gets_its_axis_along_its_long_side():
    axis = morph.fit_axis(morph.shapes.box((4.0, 1.0, 1.2)).mesh)
    chord = axis.points[-1] - axis.points[0]
    assert len(axis.points) == 2
    assert abs(chord[0]) / np.linalg.norm(chord) > 0.999
    assert np.linalg.norm(chord) > 2.0  # it reaches well along the 4-unit side


def test_a_sickle_gets_a_curved_axis_along_its_handle_and_blade():
    axis = morph.fit_axis(morph.shapes.sickle().mesh)
    assert len(axis.points) == fitting.CURVE_POINTS
    handle_end, tip_end = axis.points[0], axis.points[-1]
    assert handle_end[0] < -0.4 and tip_end[2] > 1.0  # from the handle (-x) up the blade (+z)


def test_a_bent_tube_gets_its_curved_candidate_which_has_no_multi_hits_where_straight_ones_have_some():
    mesh = bent_tube()
    tried = fitting.fit_candidates(mesh)
    chosen = next(c for c in tried if c.chosen)
    assert chosen.curved
    assert chosen.sampling.report.multi_hits == 0
    straight = [c for c in tried if not c.curved]
    assert straight and all(c.sampling.report.multi_hits > 0 for c in straight)
    assert chosen.score < min(c.score for c in straight)
    # And on a finer grid than the probe's, the curved axis's rings still do not cross.
    report = morph.sample(mesh, chosen.axis, FINE).report
    assert report.multi_hits == 0 and report.flipped_faces == 0


@functools.cache
def fitted(path):
    mesh = morph.io.load_mesh(path)
    return mesh, morph.fit_axis(mesh)


#: The cow self-intersects (its tail sinks into its rump), so from inside it every axis's
#: half-lines meet an inward-facing surface first and hit="first" is refused: its
#: samplings keep the last crossing, as the refusal advises.
SHARED = {"cow.obj": "last", "spot.obj": "first", "teapot.obj": "first", "fandisk.obj": "first",
          "stanford-bunny.obj": "first"}


@pytest.mark.parametrize("name", SHARED)
def test_a_shared_mesh_samples_around_its_fitted_axis_at_least_as_well_as_around_the_default(shared_mesh, name):
    hit = SHARED[name]
    mesh, axis = fitted(shared_mesh(name))
    report = morph.sample(mesh, axis, FINE, on_miss="fill", hit=hit, through="rays").report
    try:
        default = morph.sample(mesh, morph.default_axis(mesh), FINE, on_miss="fill", hit=hit, through="rays").report
    except (morph.InputError, morph.SamplingError):
        return
    # Within the noise of where a grid's angles fall (the two axes' ups differ).
    assert report.misses <= default.misses
    assert report.reached_area >= default.reached_area - 0.01
    assert report.fidelity.hausdorff <= default.fidelity.hausdorff + 0.01


def test_the_cow_refuses_the_first_hit_around_every_axis_fitted_or_default(shared_mesh):
    mesh, axis = fitted(shared_mesh("cow.obj"))
    for around in (axis, morph.default_axis(mesh)):
        with pytest.raises(morph.SamplingError, match="self-intersects"):
            morph.sample(mesh, around, FINE, on_miss="fill", through="rays")


def test_the_teapot_gets_a_vertical_axis_where_the_default_runs_from_spout_to_handle(shared_mesh):
    mesh, axis = fitted(shared_mesh("teapot.obj"))  # y is up
    chord = axis.points[-1] - axis.points[0]
    assert abs(chord[1]) / np.linalg.norm(chord) > 0.99
    default = morph.default_axis(mesh)
    along = default.points[-1] - default.points[0]
    assert abs(along[1]) / np.linalg.norm(along) < 0.2


def test_fit_axis_gives_the_same_axis_on_every_call(shared_mesh):
    mesh = morph.io.load_mesh(shared_mesh("spot.obj"))
    a, b = morph.fit_axis(mesh), morph.fit_axis(mesh.copy())
    assert a.points.tobytes() == b.points.tobytes()
    assert a.up.tobytes() == b.up.tobytes()


def test_fit_axis_follows_a_translation_of_the_mesh():
    mesh = morph.shapes.fish().mesh
    moved = mesh.copy()
    moved.apply_translation((3.0, -2.0, 5.0))
    a, b = morph.fit_axis(mesh), morph.fit_axis(moved)
    assert a.points.shape == b.points.shape
    np.testing.assert_allclose(b.points, a.points + (3.0, -2.0, 5.0), atol=1e-6)
    np.testing.assert_allclose(b.up, a.up, atol=1e-6)


def test_kind_restricts_the_candidates():
    mesh = bent_tube()
    straight = fitting.fit_candidates(mesh, "straight")
    curved = fitting.fit_candidates(mesh, "curved")
    assert straight and not any(c.curved for c in straight)
    assert curved and all(c.curved for c in curved)
    assert len(morph.fit_axis(mesh, "straight").points) == 2
    assert len(morph.fit_axis(mesh, "curved").points) == fitting.CURVE_POINTS


@pytest.mark.parametrize("kind", ["bent", "", None, "Straight"])
def test_an_unknown_kind_is_refused_naming_the_accepted_ones(kind):
    with pytest.raises(morph.InputError) as info:
        morph.fit_axis(morph.shapes.box().mesh, kind)
    assert "'auto', 'straight', 'curved'" in str(info.value)


@pytest.mark.parametrize("kind", fitting.KINDS)
def test_a_mesh_with_no_inside_is_refused(kind):
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    with pytest.raises(morph.InputError, match="no candidate line lies inside the mesh .all its vertices lie in one plane"):
        morph.fit_axis(sheet, kind)


def test_an_open_mesh_around_nothing_is_refused_saying_so():
    """A box's bottom and one side, bent like a book cover: not flat, but with no inside."""
    box = morph.shapes.box().mesh
    keep = (box.face_normals[:, 2] < -0.9) | (box.face_normals[:, 0] > 0.9)
    cover = trimesh.Trimesh(box.vertices, box.faces[keep], process=False)
    with pytest.raises(morph.InputError, match="no candidate line lies inside the mesh .it encloses no volume"):
        morph.fit_axis(cover)


def test_a_bad_probe_grid_is_refused():
    with pytest.raises(morph.InputError, match="morph.Grid"):
        morph.fit_axis(morph.shapes.box().mesh, grid=(16, 32, 4))


def test_up_points_where_the_first_ring_is_widest():
    # An elliptic tube along z, wide along x: section 0's largest radius is along +-x.
    theta = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    profile = np.stack([0.8 * np.cos(theta), 0.3 * np.sin(theta)], axis=1)
    mesh = morph.shapes.generalized_cylinder([[0, 0, -1.5], [0, 0, 1.5]], profile, samples=16, up=(1, 0, 0)).mesh
    axis = morph.fit_axis(mesh)
    assert abs(axis.up[0]) / np.linalg.norm(axis.up) > np.cos(2.0 * np.pi / fitting.PROBE_GRID.angles)


@pytest.mark.parametrize("degrees", [40.0, 200.0])
def test_match_axes_turns_the_up_of_a_copy_turned_about_its_axis(degrees):
    mesh = lopsided()
    source = morph.fit_axis(mesh)
    middle = source.points.mean(axis=0)
    turn = rotation(source.points[-1] - source.points[0], degrees, middle)
    copy = mesh.copy()
    copy.apply_transform(turn)
    a, b = morph.match_axes(mesh, None, copy, None)
    np.testing.assert_allclose(a.points, source.points)
    step = 360.0 / fitting.PROBE_GRID.angles
    assert turn_about_tangent(turn[:3, :3] @ a.up, b.up, b.points[1] - b.points[0]) < step
    # Without matching, the copy's own fitted up need not follow the turn; matched, it does.
    moved_start = turn[:3, :3] @ a.points[0] + turn[:3, 3]
    assert np.linalg.norm(b.points[0] - moved_start) < 1e-6 * np.ptp(mesh.vertices, axis=0).max() + 1e-3


def test_match_axes_reverses_the_axis_of_a_copy_turned_end_over_end():
    mesh = lopsided()  # wide at z = -1.2, narrow at z = +1.2
    source = morph.fit_axis(mesh)
    middle = source.points.mean(axis=0)
    flip = rotation((1.0, 0.0, 0.0), 180.0, middle)
    copy = mesh.copy()
    copy.apply_transform(flip)
    fitted_copy = morph.fit_axis(copy)
    moved = source.transformed(flip)
    # Fitted alone, the copy's axis starts at the other end of the object ...
    start = fitted_copy.points[0]
    assert np.linalg.norm(start - moved.points[-1]) < np.linalg.norm(start - moved.points[0])
    a, b = morph.match_axes(mesh, None, copy, None)
    # ... matched, it starts where the source's does, with the up turned the same way.
    assert np.linalg.norm(b.points[0] - moved.points[0]) < 0.05
    step = 360.0 / fitting.PROBE_GRID.angles
    assert turn_about_tangent(flip[:3, :3] @ a.up, b.up, b.points[1] - b.points[0]) < step


def test_match_axes_keeps_given_axes_and_turns_only_a_fitted_one():
    mesh = lopsided()
    given = morph.Axis([[0.0, 0.0, 0.6], [0.0, 0.0, -0.6]], up=(0.0, 1.0, 0.0))
    a, b = morph.match_axes(mesh, given, mesh, given.points)
    assert a.points.tobytes() == given.points.tobytes() and a.up.tobytes() == given.up.tobytes()
    assert b.up is None
    # The target fitted and turned to the given source: reversed to start at z = +0.6 like it.
    a, b = morph.match_axes(mesh, given, mesh, None)
    assert a is given or a.points.tobytes() == given.points.tobytes()
    assert b.points[0][2] > b.points[-1][2]
    assert turn_about_tangent(given.up, b.up, b.points[1] - b.points[0]) < 360.0 / fitting.PROBE_GRID.angles


def test_a_self_intersecting_mesh_gets_an_axis_inside():
    bar = trimesh.creation.box((3.0, 1.0, 1.0))
    post = trimesh.creation.box((1.0, 1.0, 3.0))
    post.apply_translation((1.0, 0.0, 0.8))
    mesh = trimesh.util.concatenate([bar, post])  # two closed boxes overlapping, not merged
    axis = morph.fit_axis(mesh)
    assert inside(mesh, axis)
    morph.sample(mesh, axis, fitting.PROBE_GRID, on_miss="fill", hit="last")


@pytest.mark.parametrize("inverted", [True, False])
def test_a_mesh_with_an_inner_shell_gets_an_axis_inside(inverted):
    inner = trimesh.creation.icosphere(2, radius=0.5)
    if inverted:
        inner.invert()  # a cavity: the solid is the shell between the spheres
    mesh = trimesh.util.concatenate([trimesh.creation.icosphere(3, radius=1.0), inner])
    axis = morph.fit_axis(mesh)
    assert inside(mesh, axis)
    assert morph.sample(mesh, axis, fitting.PROBE_GRID, on_miss="fill").report.misses == 0


# ----------------------------------------------------------------------------------------
# The pieces
# ----------------------------------------------------------------------------------------


def test_crossings_agree_with_a_brute_force_ray_triangle_test():
    mesh = trimesh.creation.icosphere(2, radius=1.0)
    extra = trimesh.creation.icosphere(1, radius=0.4)
    extra.apply_translation((0.3, 0.1, 0.0))
    mesh = trimesh.util.concatenate([mesh, extra])
    bvh = SurfaceBVH(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(5)
    origins = rng.uniform(-2.0, 2.0, size=(40, 3)) + np.array([-4.0, 0.0, 0.0])
    directions = np.tile([1.0, 0.0, 0.0], (40, 1))
    directions[:, 1:] = rng.uniform(-0.2, 0.2, size=(40, 2))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    t, sign = fitting.crossings(bvh, origins, directions)
    det, u, v, dist = ray_triangle_parameters(origins, directions, mesh.triangles)
    hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (dist > 0)
    for r in range(len(origins)):
        expected = np.sort(dist[r][hit[r]])
        found = t[r][np.isfinite(t[r])]
        np.testing.assert_allclose(found, expected, atol=1e-9)
        entering = np.einsum("fd,d->f", mesh.face_normals[hit[r]], directions[r])[np.argsort(dist[r][hit[r]])] < 0
        np.testing.assert_array_equal(sign[r][np.isfinite(t[r])] > 0, entering)


@pytest.mark.parametrize("inverted", [True, False])
def test_the_inside_voxels_hold_the_volume_and_agree_with_winding_numbers(inverted):
    outer = trimesh.creation.icosphere(3, radius=1.0)
    inner = trimesh.creation.icosphere(2, radius=0.5)
    inner.apply_translation((0.2, 0.1, 0.0))
    if inverted:
        inner.invert()  # a cavity; not inverted, an inner shell, inside all the same
    mesh = trimesh.util.concatenate([outer, inner])
    bvh = SurfaceBVH(mesh.vertices, mesh.faces)
    body = fitting.solid(mesh, bvh)
    expected = outer.volume + (inner.volume if inverted else 0.0)  # an inverted mesh's volume is negative
    assert body.inside.sum() * body.spacing**3 == pytest.approx(expected, rel=0.03)
    rng = np.random.default_rng(2)
    points = rng.uniform(-1.0, 1.0, size=(400, 3))
    clear = bvh.distances(points) > body.spacing  # away from the surface, a voxel's centre says what its points are
    np.testing.assert_array_equal(body.contains(points[clear]), winding_numbers(mesh, points[clear]) > 0.5)


def test_tree_sums_and_paths_agree_with_walking_the_tree():
    rng = np.random.default_rng(7)
    count = 300
    parent = np.array([0] + [int(rng.integers(0, i)) for i in range(1, count)])
    edge = rng.random(count)
    edge[0] = 0.0
    sums = fitting._tree_sums(parent, edge, 0)
    for node in rng.integers(0, count, 20):
        walked, path, k = 0.0, [int(node)], int(node)
        while k != 0:
            walked += edge[k]
            k = int(parent[k])
            path.append(k)
        assert sums[node] == pytest.approx(walked)
        assert fitting._tree_path(parent, int(node), 0).tolist() == path


def test_the_skeleton_spine_of_a_bent_tube_follows_its_curve():
    mesh = bent_tube(radius=2.0, tube=0.45)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces)
    points, _depth = fitting.skeleton_path(fitting.solid(mesh, bvh))
    radial = np.linalg.norm(points[:, :2], axis=1)
    middle = slice(len(points) // 5, -len(points) // 5)
    assert np.all(np.abs(radial[middle] - 2.0) < 0.1)  # on the arc, within a couple of voxels
    assert np.all(np.abs(points[middle, 2]) < 0.1)
    angle = np.degrees(np.arctan2(points[:, 1], points[:, 0]))
    assert np.ptp(angle) > 120.0  # end to end of the 140-degree sweep
