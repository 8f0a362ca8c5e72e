import numpy as np
import pytest
import trimesh

from morph import Features, InputError, detect_features
from morph.features import join_chains

from conftest import moved, random_rotation, rigid_motion


def chain_sets(features):
    """Chains as sets of undirected edges, for comparisons that ignore order and direction."""
    return sorted(sorted(tuple(sorted(e)) for e in zip(c[:-1], c[1:])) for c in features.chains)


@pytest.mark.parametrize("subdivisions", [0, 1, 2])
def test_a_box_has_12_chains_and_8_corners(subdivisions):
    box = trimesh.creation.box((2.0, 1.0, 3.0))
    for _ in range(subdivisions):
        box = box.subdivide()
    f = detect_features(box)
    assert len(f.chains) == 12
    assert len(f.conic_points) == 8
    assert len(f.sharp_edges) == 12 * 2**subdivisions
    corners = np.abs(f.points[f.conic_points])
    np.testing.assert_allclose(corners, np.tile([1.0, 0.5, 1.5], (8, 1)))
    # Every chain runs from corner to corner along one box edge.
    for c in f.chains:
        assert c[0] in f.conic_points and c[-1] in f.conic_points and c[0] != c[-1]


def test_a_cone_has_its_rim_as_one_closed_chain_and_its_apex():
    cone = trimesh.creation.cone(radius=1.0, height=2.0, sections=32)
    f = detect_features(cone)
    assert len(f.chains) == 1
    rim = f.chains[0]
    assert rim[0] == rim[-1] and len(rim) == 33
    np.testing.assert_allclose(f.points[rim][:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(f.points[rim][:, :2], axis=1), 1.0, atol=1e-12)
    assert f.conic_points.tolist() == [int(np.argmax(cone.vertices[:, 2]))]
    assert f.chain_lengths[0] == pytest.approx(32 * 2 * np.sin(np.pi / 32))


def test_an_icosphere_has_no_features():
    f = detect_features(trimesh.creation.icosphere(2))
    assert len(f.sharp_edges) == 0 and len(f.chains) == 0 and len(f.conic_points) == 0


def test_features_do_not_change_under_rotation_or_scale():
    box = trimesh.creation.box((2.0, 1.0, 3.0)).subdivide()
    cone = trimesh.creation.cone(radius=1.0, height=2.0)
    for mesh in (box, cone):
        f = detect_features(mesh)
        matrix = rigid_motion(4)
        matrix[:3, :3] *= 3.7
        g = detect_features(moved(mesh, matrix))
        assert chain_sets(g) == chain_sets(f)
        assert g.conic_points.tolist() == f.conic_points.tolist()


def test_thresholds():
    box = trimesh.creation.box()
    assert len(detect_features(box, angle=89.0).chains) == 12
    assert len(detect_features(box, angle=91.0).chains) == 0
    with pytest.raises(InputError, match="angle"):
        detect_features(box, angle=0.0)


def test_open_edges_are_not_sharp_and_open_chains_end_in_conic_points():
    box = trimesh.creation.box()
    box.update_faces(box.face_normals[:, 2] < 0.5)  # remove the top: an open box
    f = detect_features(box)
    # The four top rim edges are boundary edges; the four vertical edges now end there.
    assert len(f.chains) == 8
    assert len(f.conic_points) == 8


def test_join_chains_splits_at_junctions_and_closes_loops():
    edges = np.array([[0, 1], [1, 2], [2, 3], [2, 4], [5, 6], [6, 7], [7, 5]])
    chains = [c.tolist() for c in join_chains(edges)]
    for expected in ([0, 1, 2], [2, 3], [2, 4], [5, 6, 7, 5]):
        assert expected in chains


def test_features_given_by_hand_keep_their_order_and_are_checked(cube):
    f = Features.from_lists(cube, sharp_edges=[[0, 1], [1, 3]], conic_points=[5])
    assert f.sharp_edges.tolist() == [[0, 1], [1, 3]]
    assert f.conic_points.tolist() == [5]
    with pytest.raises(InputError, match="indices"):
        Features.from_lists(cube, sharp_edges=[[0, 99]])
    with pytest.raises(InputError, match="itself"):
        Features.from_lists(cube, sharp_edges=[[2, 2]])


def test_join_chains_uses_every_edge_once_and_breaks_only_where_edges_do_not_pair():
    rng = np.random.default_rng(2)
    for _ in range(30):
        n = int(rng.integers(4, 40))
        edges = rng.integers(0, n, size=(int(rng.integers(1, 3 * n)), 2))
        edges = np.unique(np.sort(edges[edges[:, 0] != edges[:, 1]], axis=1), axis=0)
        if len(edges) == 0:
            continue
        rng.shuffle(edges)
        degree = np.bincount(edges.ravel(), minlength=n)
        chains = join_chains(edges)
        steps = np.concatenate([np.sort(np.stack([c[:-1], c[1:]], axis=1), axis=1) for c in chains])
        assert sorted(map(tuple, steps.tolist())) == sorted(map(tuple, edges.tolist()))  # each edge once
        for c in chains:
            closed = c[0] == c[-1]
            assert np.all(degree[c[1:-1]] == 2)  # a chain passes only through vertices of degree 2
            assert closed or (degree[c[0]] != 2 and degree[c[-1]] != 2)


def test_chains_of_equal_length_keep_their_order_under_a_rigid_motion():
    # A prism's vertical edges are chains of one length; rounded after a motion, their
    # lengths differ in the last bits, which must not reorder them (the later chain wins a
    # vertex two chains claim).
    prism = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=7)
    reference = detect_features(prism).chains
    assert len({len(c) for c in reference}) < len(reference)  # some chains have one length
    rng = np.random.default_rng(3)
    for _ in range(20):
        matrix = np.eye(4)
        matrix[:3, :3] = random_rotation(rng) * rng.uniform(0.2, 5.0)
        matrix[:3, 3] = rng.uniform(-10.0, 10.0, 3)
        chains = detect_features(moved(prism, matrix)).chains
        assert [c.tolist() for c in chains] == [c.tolist() for c in reference]
