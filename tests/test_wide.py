"""Half-lines cast down the four-wide tree, one by one and four at a time (morph.search.wide, kernels.wide)."""

import numpy as np
import pytest
import trimesh
import warp as wp

import kernels.wide
import kernels.wide_build

import morph
from morph import Grid
from morph.device import resolve
from morph.sampling import half_lines
from morph.search import SurfaceBVH, wide
from morph.search.base import grid_half_lines, hit_arrays

from conftest import bumpy, flat_capped
from test_sampling import brute_force_first_hits

BENT = [[0.0, 0.0, -0.35], [0.1, 0.05, 0.0], [0.0, 0.15, 0.3]]


def tree_of(mesh):
    return SurfaceBVH(mesh.vertices, mesh.faces, "cpu").search("wide").tree


def test_morton_codes_interleave_the_coordinates_bits():
    rng = np.random.default_rng(3)
    cells = rng.integers(0, 1024, size=(200, 3))
    low = np.zeros(3)
    points = cells + 0.5  # cell centres, at one cell per unit

    @wp.kernel
    def codes(points: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)):
        i = wp.tid()
        out[i] = kernels.wide_build.morton_code(points[i], wp.vec3d(0.0, 0.0, 0.0), wp.vec3d(1.0, 1.0, 1.0))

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



@pytest.mark.parametrize("case", ["through the caps' centres", "beside them", "bent"])
def test_triangles_around_a_cap_centre_are_found_as_by_brute_force(case):
    # Every cap triangle has a corner at the cap's centre, on or near the axis's line.
    t = np.linspace(-1.0, 1.0, 5)
    curve = np.stack([0.3 * np.sin(1.5 * t), 0.1 * t, 2.0 * t], axis=1) if case == "bent" else \
        np.stack([0.0 * t, 0.0 * t, 2.0 * t], axis=1)
    mesh, axis = flat_capped(curve, points=40, waves=6, samples=10)
    if case != "bent":
        shift = [0.0, 0.0, 0.0] if case == "through the caps' centres" else [1e-3, -2e-3, 0.0]
        axis = morph.Axis([[0.0, 0.0, -1.2], [0.0, 0.0, 1.2]] + np.array(shift))
    grid = Grid(6, 48, 16)
    sampled = morph.sample(mesh, axis, grid, method="wide")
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


def box_of(tree, node, level):
    """Low and high corners ``(3,), (3,)`` of the box of ``node`` at ``level``, as the quad
    above it holds it; None at a level whose boxes the descent skips (odd, above the leaves)."""
    if level % 2 == 0 and level >= 2:
        parent, slot, parent_level = (node - 3) // 4, (node - 3) % 4, level - 2
    elif level == tree.depth:
        parent, slot, parent_level = (node - 1) // 2, (node - 1) % 2, level - 1
    else:
        return None
    first = 2**parent_level - 1
    q = wide.quad_boxes(tree)[first // 3 + parent - first]
    return q[0, :, slot], q[1, :, slot]


def step_of(tree, node, level):
    """The step ``(3,)`` the sides of ``node``'s box count in: its parent quad's."""
    parent_level = level - 2 if level % 2 == 0 else level - 1
    parent = (node - 3) // 4 if level % 2 == 0 else (node - 1) // 2
    first = 2**parent_level - 1
    return tree.quads.numpy()["step"][first // 3 + parent - first]


@pytest.mark.parametrize("faces", [1, 2, 3, 7, 8, 9, 1280])
def test_the_tree_holds_every_triangle_once_inside_every_box_above_it(faces):
    mesh = bumpy(3)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:faces], process=False)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    tree = bvh.search("wide").tree
    depth = wide.tree_depth(faces)
    assert tree.depth == depth and 2**depth <= faces < 2 ** (depth + 1)
    start = wide.leaf_slots(faces, depth)
    sizes = np.diff(start)
    assert start[0] == 0 and start[-1] == faces and sizes.min() >= 1 and sizes.max() <= 2
    entries = tree.entries.numpy()
    assert sorted(entries[:, 0].tolist()) == list(range(faces))
    # The corners index the tree's copy of the vertices, numbered as the leaves first use them.
    vertices = tree.vertices.numpy()
    np.testing.assert_array_equal(vertices[entries[:, 1:]], mesh.vertices[mesh.faces[entries[:, 0]]])
    used = entries[:, 1:].ravel()
    first_use = used[np.sort(np.unique(used, return_index=True)[1])]
    np.testing.assert_array_equal(first_use, np.arange(len(first_use)))
    assert len(tree.quads) == max(wide.quad_count(depth), 1)
    # Each triangle lies in the (float32, widened, rounded to steps) box of every node above
    # its leaf, as the quads hold them, and no further than the widening and a step outside it.
    corners = vertices[entries[:, 1:]] - bvh.center
    pad = wide.BOX_PAD * bvh.diagonal
    for leaf, (a, b) in enumerate(zip(start[:-1], start[1:])):
        node, level = 2**depth - 1 + leaf, depth
        lo_t, hi_t = corners[a:b].min(axis=(0, 1)), corners[a:b].max(axis=(0, 1))
        while level > 0:
            box = box_of(tree, node, level)
            if box is not None:
                lo, hi = box
                assert np.all(lo <= lo_t) and np.all(hi >= hi_t)
                if level == depth:
                    slack = 2 * pad + step_of(tree, node, level)
                    assert np.all(lo >= lo_t - slack) and np.all(hi <= hi_t + slack)
            node, level = (node - 1) // 2, level - 1
    # A tree of two levels or less has empty boxes beside its leaves: they hold nothing.
    if depth % 2 == 1:
        last = wide.quad_boxes(tree)[-(2 ** (depth - 1)):]
        assert np.all(last[:, 0, :, 2:] > last[:, 1, :, 2:])


def test_every_node_splits_its_triangles_at_a_median():
    mesh = bumpy(4)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    tree = bvh.search("wide").tree
    faces = tree.entries.numpy()[:, 0]
    centres = (mesh.vertices[mesh.faces[faces]].min(axis=1) + mesh.vertices[mesh.faces[faces]].max(axis=1)) / 2
    count = len(faces)
    for level in range(tree.depth):
        for node in range(2**level):
            a, m, b = (node * count) >> level, ((2 * node + 1) * count) >> (level + 1), ((node + 1) * count) >> level
            c = centres[a:b]
            axis = int(np.argmax(np.ptp(c, axis=0)))
            # float32 centres decide the split: allow their rounding
            assert c[:m - a, axis].max() <= c[m - a:, axis].min() + 1e-6 * bvh.diagonal


def test_the_tree_is_the_same_on_every_build():
    mesh = bumpy(3)
    first, second = (tree_of(mesh) for _ in range(2))
    for name in ("quads", "entries", "vertices"):
        assert getattr(first, name).numpy().tobytes() == getattr(second, name).numpy().tobytes()


FLAT_CAPS = ("flat caps", lambda: flat_capped(np.stack([0.3 * np.sin(np.linspace(-1.5, 1.5, 5)), np.zeros(5),
                                                          np.linspace(-2, 2, 5)], 1)))


@pytest.mark.parametrize("hit", ["first", "last"])
@pytest.mark.parametrize("make", [make for _, make in SCENES + [FLAT_CAPS]],
                         ids=[name for name, _ in SCENES + [FLAT_CAPS]])
def test_the_wide_tree_finds_the_points_the_bvh_finds(make, hit):
    mesh, axis = scene(make, hit)
    grid = Grid(12, 40, 5)
    by_wide = morph.sample(mesh, axis, grid, method="wide", hit=hit, on_miss="fill")
    by_bvh = morph.sample(mesh, axis, grid, method="bvh", hit=hit, on_miss="fill")
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    np.testing.assert_allclose(by_wide.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * diag)
    np.testing.assert_allclose(by_wide.local, by_bvh.local, rtol=0, atol=1e-12 * diag)
    np.testing.assert_array_equal(by_wide.filled, by_bvh.filled)
    same = by_wide.face_index == by_bvh.face_index
    # The rest met a shared edge or corner, where either triangle is right.
    assert same.mean() > 0.8
    np.testing.assert_allclose(by_wide.barycentric[same], by_bvh.barycentric[same], rtol=0, atol=1e-9)


def test_first_hits_down_the_wide_tree_are_those_of_brute_force():
    for name, make in SCENES + [FLAT_CAPS]:
        mesh, axis = make()
        grid = Grid(6, 24, 3)
        sampled = morph.sample(mesh, axis, grid, method="wide", on_miss="fill")
        origins, directions = half_lines(sampled.axis_points, sampled.axis_frames, grid)
        offset = morph.constants.RAY_OFFSET * np.linalg.norm(np.ptp(mesh.vertices, axis=0))
        with np.errstate(invalid="ignore", divide="ignore"):  # half-lines in a triangle's plane
            face, dist, margin = brute_force_first_hits(origins, directions, mesh.triangles, offset)
        clear = (margin > 1e-6) & np.isfinite(dist)
        assert clear.mean() > 0.7, name  # the flat caps: a corner of every cap triangle on the axis
        np.testing.assert_array_equal(sampled.face_index[clear], face[clear], err_msg=name)
        np.testing.assert_allclose(sampled.distance[clear], dist[clear], rtol=1e-12, err_msg=name)


def test_auto_takes_the_wide_tree_on_the_cpu_and_the_bvh_on_a_gpu(monkeypatch):
    mesh = bumpy(3)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    assert bvh.search("auto").name == "wide" and bvh.search("auto") is bvh.search("wide")
    monkeypatch.setattr(bvh, "device", type("Gpu", (), {"is_cuda": True})())
    assert bvh.search("auto").name == "bvh"


def test_a_mesh_sampled_down_the_wide_tree_needs_no_warp_bvh():
    mesh = bumpy(4)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    morph.sample(mesh, BENT, Grid(8, 16, 2), bvh=bvh)  # "auto": the wide tree on the CPU, for through="auto" too
    assert bvh._mesh is None and bvh.search("wide")._tree is not None
    morph.sample(mesh, BENT, Grid(8, 16, 2), bvh=bvh, method="bvh")
    assert bvh._mesh is not None


def test_a_mesh_too_large_for_the_tree_is_refused_or_left_to_the_bvh(monkeypatch):
    monkeypatch.setattr(wide, "MAX_DEPTH", 3)  # trees of at most 15 faces
    mesh = bumpy(3)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    grid = Grid(8, 16, 2)
    assert bvh.search("auto").name == "bvh"
    with pytest.raises(morph.InputError, match="wide tree takes at most 15 faces"):
        morph.sample(mesh, BENT, grid, bvh=bvh, method="wide")
    assert morph.sample(mesh, BENT, grid, bvh=bvh).face_index.min() >= 0


@wp.kernel
def packet_lanes(sections: int, angles: int, cap_rings: int, start: int, stop: int, first: int,
                 out_vertices: wp.array(dtype=wp.int32)):
    """Each lane's grid vertex of packet ``first + tid``, at ``4 tid + lane`` (-1 for none)."""
    tid = wp.tid()
    for lane in range(4):
        out_vertices[4 * tid + lane] = kernels.wide.packet_vertex(first + tid, lane, sections, angles, cap_rings,
                                                                   start, stop)


def lanes_of(grid, start, stop):
    """The grid vertices the packets of ``start .. stop - 1`` (:func:`morph.search.wide.packet_range`) give their lanes."""
    first, count = wide.packet_range(grid.sections, grid.angles, grid.cap_rings, start, stop)
    out = wp.full(4 * max(count, 1), -2, dtype=wp.int32, device="cpu")
    if count:
        wp.launch(packet_lanes, dim=count, inputs=[grid.sections, grid.angles, grid.cap_rings, start, stop, first],
                  outputs=[out], device="cpu")
    lanes = out.numpy()[: 4 * count]
    assert np.all(lanes >= -1)
    return lanes[lanes >= 0]


@pytest.mark.parametrize("sections, angles, cap_rings", [(2, 3, 0), (3, 4, 1), (5, 13, 3), (12, 40, 5)])
def test_every_grid_vertex_has_one_lane_of_one_packet(sections, angles, cap_rings):
    grid = Grid(sections, angles, cap_rings)
    count = grid.vertex_count
    assert wide.packet_range(sections, angles, cap_rings, 0, count) == (0, wide.packet_count(sections, angles,
                                                                                               cap_rings))
    np.testing.assert_array_equal(np.sort(lanes_of(grid, 0, count)), np.arange(count))
    # A range's packets hold each of its vertices once, and leave the others out.
    ring = angles * cap_rings + 1
    for start, stop in [(0, 1), (1, angles + 3), (ring, count - 1), (count - 1, count), (5, 6), (2, 2),
                        (ring - 1, ring + angles + 1)]:
        np.testing.assert_array_equal(np.sort(lanes_of(grid, start, stop)), np.arange(start, stop))


@pytest.mark.parametrize("hit", ["first", "last"])
def test_packets_of_half_lines_find_what_each_finds_alone(hit):
    mesh, grid = bumpy(3), Grid(7, 13, 3)  # odd rings and angles: packets short of lanes
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    points = morph.Axis(BENT).resample(grid.sections)
    lines = grid_half_lines(points, morph.rotation_minimizing_frames(points), grid, bvh.device)
    count, last, search = grid.vertex_count, hit == "last", bvh.search("wide")
    alone = hit_arrays(count, bvh.device)
    search.cast_ranges(lines, [(0, count)], last, alone, packets=False)
    assert (alone["face"].numpy() >= 0).all()
    # Runs of ranges that cut packets: the start cap's end inside a ring pair, a ring's
    # middle; the vertices between the runs and the end pole are left alone.
    packed = hit_arrays(count, bvh.device)
    packed["face"].fill_(-7)
    search.cast_ranges(lines, [(0, 1), (1, 3 * 13 + 1), (50, count - 1)], last, packed)
    written = np.r_[0:3 * 13 + 1, 50:count - 1]
    for name in alone:
        np.testing.assert_array_equal(packed[name].numpy()[written], alone[name].numpy()[written], err_msg=name)
    untouched = np.setdiff1d(np.arange(count), written)
    assert len(untouched) == 11 and np.all(packed["face"].numpy()[untouched] == -7)


def test_the_quads_above_the_last_subtrees_name_their_first_vertices():
    mesh = bumpy(6)  # 81920 faces: a tree deep enough to have them
    tree = tree_of(mesh)
    subtree = kernels.wide.subtree_level(tree.depth)
    assert tree.depth >= kernels.wide.PREFETCH_DEPTH and subtree == tree.depth - 4
    entries = tree.entries.numpy()
    face_count, vertex_count = len(entries), len(tree.vertices)
    # The slot where each vertex (in leaf order) is first used: ascending.
    first_slot = np.full(vertex_count, face_count)
    np.minimum.at(first_slot, entries[:, 1:].ravel(), np.repeat(np.arange(face_count), 3))
    assert np.all(np.diff(first_slot) >= 0)
    slots = wide.leaf_slots(face_count, tree.depth)
    parents = np.arange(2 ** (subtree - 2)) + 2 ** (subtree - 2) - 1
    first = 2 ** (subtree - 2) - 1
    hints = tree.quads.numpy()["sides"][first // 3 + parents - first, 24:40].copy().view(np.int32)
    roots = 4 * parents[:, None] + 3 + np.arange(4)
    leaves = (roots + 1) * 2 ** (tree.depth - subtree) - 2**tree.depth
    expected = np.minimum(np.searchsorted(first_slot, slots[leaves]), vertex_count - 1)
    np.testing.assert_array_equal(hints, expected)
    # Each subtree's first vertex is first used by one of its own triangles.
    ends = slots[leaves + 2 ** (tree.depth - subtree)]
    assert np.all((first_slot[hints] >= slots[leaves]) & (first_slot[hints] < ends))


@pytest.mark.parametrize("hit", ["first", "last"])
def test_packets_down_a_deep_tree_find_what_each_half_line_finds_alone(hit):
    mesh, grid = bumpy(6), Grid(9, 22, 3)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    points = morph.Axis(BENT).resample(grid.sections)
    lines = grid_half_lines(points, morph.rotation_minimizing_frames(points), grid, bvh.device)
    count, last, search = grid.vertex_count, hit == "last", bvh.search("wide")
    alone, packed = hit_arrays(count, bvh.device), hit_arrays(count, bvh.device)
    search.cast_ranges(lines, [(0, count)], last, alone, packets=False)
    search.cast_ranges(lines, [(0, count)], last, packed)
    assert search.tree.depth >= kernels.wide.PREFETCH_DEPTH and (alone["face"].numpy() >= 0).all()
    for name in alone:
        np.testing.assert_array_equal(packed[name].numpy(), alone[name].numpy(), err_msg=name)

