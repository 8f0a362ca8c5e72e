"""Half-lines cast down the four-wide tree, one by one and four at a time (morph.wide, kernels.wide)."""

import numpy as np
import pytest
import trimesh
import warp as wp

import kernels.wide

import morph
from morph import Grid, wide
from morph.bvh import SurfaceBVH

from conftest import assert_same_sampling, bumpy, flat_capped
from test_fans import BENT, SCENES, scene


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
    tree = bvh.wide_tree()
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
    tree = bvh.wide_tree()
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
    first, second = (SurfaceBVH(mesh.vertices, mesh.faces, "cpu").wide_tree() for _ in range(2))
    for name in ("quads", "entries", "vertices"):
        assert getattr(first, name).numpy().tobytes() == getattr(second, name).numpy().tobytes()


FLAT_CAPS = ("flat caps", lambda: flat_capped(np.stack([0.3 * np.sin(np.linspace(-1.5, 1.5, 5)), np.zeros(5),
                                                          np.linspace(-2, 2, 5)], 1)))


@pytest.mark.parametrize("hit", ["first", "last"])
@pytest.mark.parametrize("make", [make for _, make in SCENES + [FLAT_CAPS]],
                         ids=[name for name, _ in SCENES + [FLAT_CAPS]])
def test_the_wide_tree_finds_the_triangles_the_fans_find(make, hit):
    mesh, axis = scene(make, hit)
    grid = Grid(12, 40, 5)
    by_wide = morph.sample(mesh, axis, grid, method="wide", hit=hit, on_miss="fill")
    by_fans = morph.sample(mesh, axis, grid, method="fans", hit=hit, on_miss="fill")
    # Both test their triangles exactly, in the same order of operations, ties to the lower index.
    assert_same_sampling(by_wide, by_fans)
    by_bvh = morph.sample(mesh, axis, grid, method="bvh", hit=hit, on_miss="fill")
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    np.testing.assert_allclose(by_wide.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * diag)
    np.testing.assert_array_equal(by_wide.filled, by_bvh.filled)


def test_a_mesh_sampled_down_the_wide_tree_needs_no_warp_bvh():
    mesh = bumpy(4)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    morph.sample(mesh, BENT, Grid(8, 16, 2), bvh=bvh)  # 5120 faces on 162 half-lines: the wide tree
    assert bvh._mesh is None and bvh._wide_tree is not None
    morph.sample(mesh, BENT, Grid(8, 16, 2), bvh=bvh, method="bvh")
    assert bvh._mesh is not None


def test_a_mesh_too_large_for_the_tree_is_refused_or_left_to_the_bvh(monkeypatch):
    monkeypatch.setattr(wide, "MAX_DEPTH", 3)  # trees of at most 15 faces
    mesh = bumpy(3)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    grid = Grid(8, 16, 2)
    points = morph.Axis(BENT).resample(grid.sections)
    assert bvh.auto_method(points, morph.rotation_minimizing_frames(points), grid) == "bvh"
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
    """The grid vertices the packets of ``start .. stop - 1`` (:func:`morph.wide.packet_range`) give their lanes."""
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
    axis, lattice = bvh._grid_inputs(points, morph.rotation_minimizing_frames(points), grid)
    count, last = grid.vertex_count, hit == "last"
    alone = bvh._cast("wide", [(0, count)], axis, lattice, last, bvh.outputs(count), alone=True)
    assert (alone["face"].numpy() >= 0).all()
    # Runs of ranges that cut packets: the start cap's end inside a ring pair, a ring's
    # middle; the vertices between the runs and the end pole are left alone.
    packed = bvh.outputs(count)
    packed["face"].fill_(-7)
    bvh._cast("wide", [(0, 1), (1, 3 * 13 + 1), (50, count - 1)], axis, lattice, last, packed)
    written = np.r_[0:3 * 13 + 1, 50:count - 1]
    for name in alone:
        np.testing.assert_array_equal(packed[name].numpy()[written], alone[name].numpy()[written], err_msg=name)
    untouched = np.setdiff1d(np.arange(count), written)
    assert len(untouched) == 11 and np.all(packed["face"].numpy()[untouched] == -7)


def test_the_quads_above_the_last_subtrees_name_their_first_vertices():
    mesh = bumpy(6)  # 81920 faces: a tree deep enough to have them
    tree = SurfaceBVH(mesh.vertices, mesh.faces, "cpu").wide_tree()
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
    axis, lattice = bvh._grid_inputs(points, morph.rotation_minimizing_frames(points), grid)
    count, last = grid.vertex_count, hit == "last"
    alone = bvh._cast("wide", [(0, count)], axis, lattice, last, bvh.outputs(count), alone=True)
    packed = bvh._cast("wide", [(0, count)], axis, lattice, last, bvh.outputs(count))
    assert bvh.wide_tree().depth >= kernels.wide.PREFETCH_DEPTH and (alone["face"].numpy() >= 0).all()
    for name in alone:
        np.testing.assert_array_equal(packed[name].numpy(), alone[name].numpy(), err_msg=name)

