"""Sampling ring by ring down a tree of the triangles (morph.fans, kernels.fans)."""

import numpy as np
import pytest
import trimesh
import warp as wp

import morph
from morph import Grid, fans
from morph.bvh import SurfaceBVH
from morph.device import resolve
from morph.sampling import half_lines
from kernels import fans as fan_kernels

from conftest import assert_work_arrays_reused_faithfully, bumpy, flat_capped
from test_sampling import brute_force_first_hits

BENT = [[0.0, 0.0, -0.35], [0.1, 0.05, 0.0], [0.0, 0.15, 0.3]]
STRAIGHT = [[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]]


def tree_of(mesh):
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    return bvh, bvh.fan_tree()


@pytest.mark.parametrize("faces", [1, 7, 8, 9, 1280])
def test_the_tree_holds_every_triangle_once_inside_boxes_that_nest(faces):
    mesh = bumpy(3)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:faces], process=False)
    bvh, tree = tree_of(mesh)
    depth = fans.tree_depth(faces)
    assert tree.first_leaf == 2**depth - 1
    start = tree.leaf_start.numpy()
    sizes = np.diff(start)
    assert start[0] == 0 and start[-1] == faces and sizes.min() >= min(faces, fans.LEAF_SIZE)
    assert sizes.max() < 2 * fans.LEAF_SIZE or depth == 0
    entries = tree.entries.numpy()
    assert sorted(entries[:, 0].tolist()) == list(range(faces))
    # The tree's vertices are exact copies, its entries' corners the faces' own.
    corners = tree.vertices.numpy()[entries[:, 1:]]
    assert corners.tobytes() == mesh.vertices[mesh.faces[entries[:, 0]]].tobytes()
    center, half, radius = tree.center.numpy(), tree.half.numpy(), tree.radius.numpy()
    lo, hi = center - half, center + half
    slack = 1e-12 * bvh.diagonal
    leaf = tree.first_leaf + np.repeat(np.arange(len(sizes)), sizes)
    assert np.all(corners.min(axis=1) >= lo[leaf] - slack) and np.all(corners.max(axis=1) <= hi[leaf] + slack)
    parents = np.arange(tree.first_leaf)
    for child in (2 * parents + 1, 2 * parents + 2):
        assert np.all(lo[child] >= lo[parents] - slack) and np.all(hi[child] <= hi[parents] + slack)
    assert np.all(radius >= np.linalg.norm(half, axis=1))


def test_the_tree_is_the_same_on_every_build():
    mesh = bumpy(3)
    first, second = tree_of(mesh)[1], tree_of(mesh)[1]
    for name in ("center", "half", "radius", "leaf_start", "entries", "vertices"):
        assert getattr(first, name).numpy().tobytes() == getattr(second, name).numpy().tobytes()


def test_morton_codes_interleave_the_coordinates_bits():
    rng = np.random.default_rng(3)
    cells = rng.integers(0, 1024, size=(200, 3))
    low = np.zeros(3)
    points = cells + 0.5  # cell centres, at one cell per unit

    @wp.kernel
    def codes(points: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)):
        i = wp.tid()
        out[i] = fan_kernels.morton_code(points[i], wp.vec3d(0.0, 0.0, 0.0), wp.vec3d(1.0, 1.0, 1.0))

    device = resolve("cpu")
    out = wp.empty(len(points), dtype=wp.int32, device=device)
    wp.launch(codes, dim=len(points), inputs=[wp.array(points - low, dtype=wp.vec3d, device=device)], outputs=[out],
              device=device)
    expected = np.zeros(len(cells), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            expected |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    np.testing.assert_array_equal(out.numpy(), expected)


#: Meshes and axes the searches are held to the BVH's points on: ``(name, make)``.
SCENES = [
    ("fish", lambda: morph.shapes.fish()),
    ("sickle", lambda: morph.shapes.sickle()),
    ("bumpy", lambda: (bumpy(4), morph.Axis(BENT))),
    ("box", lambda: (trimesh.creation.box((1.6, 1.2, 2.0)), morph.Axis(BENT))),
    ("cone", lambda: (trimesh.creation.cone(0.8, 1.6, sections=11), morph.Axis([[0.0, 0.0, 0.2], [0.0, 0.05, 0.6]]))),
]


def scene(make, hit):
    """``make()``'s mesh and axis; for last hits with a second, inner surface, so that
    half-lines cross three times or more."""
    mesh, axis = make()
    if hit == "last":
        inner = trimesh.creation.icosphere(2, radius=0.02)
        inner.vertices += axis.points[len(axis.points) // 2]
        inner.invert()
        mesh = trimesh.util.concatenate([mesh, inner])
    return mesh, axis


@pytest.mark.parametrize("hit", ["first", "last"])
@pytest.mark.parametrize("make", [make for _, make in SCENES], ids=[name for name, _ in SCENES])
def test_fans_and_the_bvh_find_the_same_points(make, hit):
    mesh, axis = scene(make, hit)
    grid = Grid(12, 40, 5)
    by_bvh = morph.sample(mesh, axis, grid, method="bvh", hit=hit, on_miss="fill")
    by_fans = morph.sample(mesh, axis, grid, method="fans", hit=hit, on_miss="fill")
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    np.testing.assert_allclose(by_fans.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * diag)
    np.testing.assert_allclose(by_fans.local, by_bvh.local, rtol=0, atol=1e-12 * diag)
    same = by_fans.face_index == by_bvh.face_index
    # The rest met a shared edge or corner, where either triangle is right.
    assert same.mean() > 0.8
    np.testing.assert_allclose(by_fans.barycentric[same], by_bvh.barycentric[same], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(by_fans.filled, by_bvh.filled)


def test_work_arrays_kept_on_the_bvh_give_the_same_samplings_on_any_grid_order():
    assert_work_arrays_reused_faithfully(bumpy(3), BENT, "fans")


def test_fans_are_chosen_on_the_cpu_where_they_beat_a_descent_per_half_line():
    cpu = resolve("cpu")
    gpu = type("Gpu", (), {"is_cuda": True})()
    half_lines = Grid(64, 128, 16).vertex_count  # 12290
    assert fans.worth_fans(1_280, half_lines, cpu)
    assert not fans.worth_fans(5_120, half_lines, cpu)
    assert fans.worth_fans(81_920, Grid(512, 1024, 128).vertex_count, cpu)
    assert not fans.worth_fans(327_680, Grid(512, 1024, 128).vertex_count, cpu)
    assert not fans.worth_fans(1_000, half_lines, gpu)


@pytest.mark.parametrize("faces, axis, grid, expected", [
    (1_280, STRAIGHT, Grid(64, 128, 16), "fans"),  # small meshes: fans beat the cells too
    (1_280, STRAIGHT, Grid(32, 64, 8), "wide"),  # 0.42 faces per half-line
    (20_480, STRAIGHT, Grid(128, 256, 32), "cells"),
    (20_480, STRAIGHT, Grid(64, 128, 16), "wide"),  # few half-lines: the cells' passes cost more
    (20_480, BENT, Grid(16, 32, 4), "wide"),  # 20480 faces on 770 half-lines
    (20_480, BENT, Grid(64, 128, 16), "wide"),  # on 12290: 1.7 faces per half-line
    (5_120, BENT, Grid(128, 256, 32), "fans"),
    (5_120, BENT, Grid(64, 128, 16), "wide"),
    (5_120, BENT, Grid(5, 8, 1), "wide"),
])
def test_auto_takes_cells_then_fans_then_the_wide_tree(faces, axis, grid, expected):
    mesh = bumpy({1_280: 3, 5_120: 4, 20_480: 5}[faces])
    assert len(mesh.faces) == faces
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    axis = morph.Axis(axis)
    points = axis.resample(grid.sections)
    assert bvh.auto_method(points, morph.rotation_minimizing_frames(points, axis.up), grid) == expected


def test_auto_descends_the_bvh_on_a_gpu(monkeypatch):
    mesh = bumpy(3)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    monkeypatch.setattr(bvh, "device", type("Gpu", (), {"is_cuda": True})())
    axis = morph.Axis(STRAIGHT)
    grid = Grid(64, 128, 16)
    points = axis.resample(grid.sections)
    assert bvh.auto_method(points, morph.rotation_minimizing_frames(points, axis.up), grid) == "bvh"


@pytest.mark.parametrize("case", ["through the caps' centres", "beside them", "bent"])
def test_fan_triangles_around_a_cap_centre_are_found_as_by_brute_force(case):
    # Every cap triangle has a corner at the cap's centre, on or near the axis's line.
    t = np.linspace(-1.0, 1.0, 5)
    curve = np.stack([0.3 * np.sin(1.5 * t), 0.1 * t, 2.0 * t], axis=1) if case == "bent" else \
        np.stack([0.0 * t, 0.0 * t, 2.0 * t], axis=1)
    mesh, axis = flat_capped(curve, points=40, waves=6, samples=10)
    if case != "bent":
        shift = [0.0, 0.0, 0.0] if case == "through the caps' centres" else [1e-3, -2e-3, 0.0]
        axis = morph.Axis([[0.0, 0.0, -1.2], [0.0, 0.0, 1.2]] + np.array(shift))
    grid = Grid(6, 48, 16)
    sampled = morph.sample(mesh, axis, grid, method="fans")
    origins, directions = half_lines(sampled.axis_points, sampled.axis_frames, grid)
    offset = morph.constants.RAY_OFFSET * np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    with np.errstate(invalid="ignore"):  # half-lines in a triangle's plane
        face, dist, margin = brute_force_first_hits(origins, directions, mesh.triangles, offset)
    clear = margin > 1e-6
    assert clear.mean() > 0.8
    np.testing.assert_array_equal(sampled.face_index[clear], face[clear])
    np.testing.assert_allclose(sampled.distance[clear], dist[clear], rtol=1e-12)
    # Through an edge or a corner, where brute force in float64 may slip between two
    # triangles, the BVH's points stand in for it.
    by_bvh = morph.sample(mesh, axis, grid, method="bvh")
    np.testing.assert_allclose(sampled.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * np.ptp(mesh.vertices).max())


def test_the_span_past_a_near_corner_holds_every_point_that_far_out():
    rng = np.random.default_rng(11)
    angles = 64
    count = 400
    near = rng.uniform(0.0, 0.2, count)[:, None] * _unit(rng.uniform(0, 2 * np.pi, count))
    # The two far corners within a quarter turn of each other, 1 to 2 out.
    start = rng.uniform(-np.pi, np.pi, count)
    far = [rng.uniform(1.0, 2.0, count)[:, None] * _unit(start + rng.uniform(0, 0.5 * np.pi, count) * k)
           for k in (0.0, 1.0)]
    floor = rng.uniform(0.5, 1.0, count)
    corners = np.stack([near, *far], axis=1)  # (count, 3, 2); the near corner first or not
    corners = corners[np.arange(count)[:, None], np.argsort(rng.uniform(size=(count, 3)), axis=1)]
    turns = np.arctan2(corners[..., 1], corners[..., 0]) * angles / (2 * np.pi)
    device = resolve("cpu")

    @wp.kernel
    def spans(corners: wp.array(dtype=wp.vec4d, ndim=2), floor: wp.array(dtype=wp.float64),
              out: wp.array(dtype=wp.vec2i)):
        i = wp.tid()
        j0, j1 = fan_kernels.span_past_a_near_corner(corners[i, 0], corners[i, 1], corners[i, 2], floor[i], 64,
                                                     wp.float64(1e-6))
        out[i] = wp.vec2i(j0, j1)

    packed = np.concatenate([np.zeros((count, 3, 1)), turns[..., None], corners], axis=2)
    out = wp.empty(count, dtype=wp.vec2i, device=device)
    wp.launch(spans, dim=count, inputs=[wp.array(packed, dtype=wp.vec4d, device=device),
                                        wp.array(floor, dtype=wp.float64, device=device)], outputs=[out], device=device)
    span = out.numpy()
    narrowed = span[:, 1] - span[:, 0] < angles - 1
    assert narrowed.mean() > 0.5
    # Points all over each triangle: those at least ``floor`` out lie within the span.
    w = rng.dirichlet(np.ones(3), size=(count, 2000))
    points = np.einsum("nsk,nkd->nsd", w, corners)
    out_far = np.linalg.norm(points, axis=2) >= floor[:, None]
    turn = np.arctan2(points[..., 1], points[..., 0]) * angles / (2 * np.pi)
    for i in np.flatnonzero(narrowed):
        t = turn[i][out_far[i]]
        # Wrap each point's turn into the span's neighbourhood before comparing.
        t = t + angles * np.round((0.5 * (span[i, 0] + span[i, 1]) - t) / angles)
        # No half-line outside the span meets such a point: none lies at or past an angle
        # step beyond either end.
        assert np.floor(t.max()) <= span[i, 1] and np.ceil(t.min()) >= span[i, 0]


def _unit(angle):
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def test_auto_gives_dense_caps_cells_up_for_the_fans_where_they_pay(monkeypatch):
    # A prism with flat fans at both ends around a straight axis: the cells are tried first
    # (over 8k faces), their caps come out dense, and the fans take the whole grid.
    mesh, axis = flat_capped([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]], points=240)
    grid = Grid(160, 320, 40)  # 11520 faces on 76802 half-lines
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    points = axis.resample(grid.sections)
    assert len(mesh.faces) > fans.MAX_FACES_OVER_CELLS
    assert bvh.auto_method(points, morph.rotation_minimizing_frames(points, axis.up), grid) == "cells"
    calls = []
    sample_fans = fans.sample
    monkeypatch.setattr(fans, "sample", lambda *args: calls.append(args) or sample_fans(*args))
    by_auto = morph.sample(mesh, axis, grid, bvh=bvh)
    assert len(calls) == 1
    by_bvh = morph.sample(mesh, axis, grid, bvh=bvh, method="bvh")
    np.testing.assert_allclose(by_auto.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * bvh.diagonal)
