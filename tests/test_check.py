"""morph.check: the incremental self-intersection test and the per-time sums against the
exhaustive check they replace (every time tested afresh, in numpy and a refitted BVH)."""

import importlib

import numpy as np
import pytest
import trimesh
import warp as wp

import morph
from morph import Grid, Morph

checking = importlib.import_module("morph.check")  # the module, not the function morph.check


class Moving:
    """A stand-in for a Morph: fixed faces, vertices given by a function of time."""

    def __init__(self, faces, at, device="cpu"):
        self.faces, self._at, self.device = np.asarray(faces), at, device

    def vertices(self, times):
        return np.stack([self._at(float(t)) for t in np.atleast_1d(times)])


def passing_spheres():
    """Two icospheres; the second passes through the first and out, turning as it goes."""
    a = trimesh.creation.icosphere(2)
    faces = np.concatenate([a.faces, a.faces + len(a.vertices)])

    def at(t):
        angle = 3.0 * t
        turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
        return np.concatenate([a.vertices, a.vertices @ turn.T + [4.0 * t - 2.0, 0.3, 0.1]])

    return Moving(faces, at)


def rolling_strip():
    """A strip rolled round a circle ever further, until its end overlaps its start; its width
    tilts one way at the start and the other way at the end, so the two layers cross."""
    n, m = 160, 4
    s, w = np.meshgrid(np.linspace(0, 1, n), np.linspace(-0.2, 0.2, m), indexing="ij")
    quads = [(i * m + j, (i + 1) * m + j, (i + 1) * m + j + 1, i * m + j + 1) for i in range(n - 1) for j in range(m - 1)]
    faces = np.array([f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))])

    def at(t):
        theta = 2 * np.pi * (0.7 + 0.6 * t) * s
        tilt = np.radians(40.0) * (1 - 2 * s)
        radial = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=-1)
        across = np.sin(tilt)[..., None] * radial + np.cos(tilt)[..., None] * [0.0, 0.0, 1.0]
        return (radial + w[..., None] * across).reshape(-1, 3)

    return Moving(faces, at)


def crumpling_sphere():
    """An icosphere sheared by waves that grow and travel with time: once the shear's slope
    passes 1 the map folds and the surface crosses itself. Nearby triangles move unlike
    each other, and the relative motion cuts the windows short."""
    a = trimesh.creation.icosphere(3)
    p = a.vertices

    def at(t):
        phase = 4.0 * t
        wave = np.stack([np.sin(6.0 * p[:, 1] + phase), np.sin(6.0 * p[:, 2] - phase), np.sin(6.0 * p[:, 0])], axis=1)
        return p + 0.4 * t * wave

    return Moving(a.faces, at)


def assert_same(new, old):
    for name in ("nonfinite", "degenerate", "reversed", "self_intersections"):
        assert np.array_equal(getattr(new, name), getattr(old, name)), name
    np.testing.assert_allclose(new.volume, old.volume, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(new.area, old.area, rtol=1e-12)


@pytest.mark.parametrize("make", [passing_spheres, rolling_strip, crumpling_sphere])
def test_incremental_check_equals_the_exhaustive_one(make):
    moving = make()
    times = np.linspace(0.0, 1.0, 41)
    new, old = morph.check(moving, times), checking._exhaustive_check(moving, times)
    assert old.self_intersections.sum() > 0 and (old.self_intersections == 0).any()  # both kinds of time
    assert_same(new, old)


def test_incremental_check_in_any_order_of_times():
    moving = passing_spheres()
    times = np.random.default_rng(3).permutation(np.linspace(0.0, 1.0, 23))
    assert_same(morph.check(moving, times), checking._exhaustive_check(moving, times))


@pytest.mark.parametrize("anchor", ["start", "middle"])
def test_check_of_morphs_equals_the_exhaustive_one(anchor):
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    m = Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=Grid(12, 32, 4), anchor=anchor)
    times = np.linspace(0.0, 1.0, 30)
    assert_same(morph.check(m, times), checking._exhaustive_check(m, times))


def test_check_of_the_fish_and_sickle_equals_the_exhaustive_one():
    fish, sickle = morph.shapes.fish(), morph.shapes.sickle()
    m = Morph(fish.mesh, sickle.mesh, fish.axis, sickle.axis, grid=Grid(16, 24, 3))
    times = np.linspace(0.0, 1.0, 25)
    assert_same(morph.check(m, times), checking._exhaustive_check(m, times))


def test_times_with_non_finite_vertices_split_the_windows():
    moving = passing_spheres()
    inner = moving._at
    moving._at = lambda t: inner(t) * (np.nan if 0.45 < t < 0.55 else 1.0)
    times = np.linspace(0.0, 1.0, 31)
    new, old = morph.check(moving, times), checking._exhaustive_check(moving, times)
    assert new.nonfinite.sum() > 0 and new.self_intersections.sum() > 0
    assert_same(new, old)


def test_nearly_coplanar_neighbours_are_not_a_crossing():
    """Two thin triangles of a flat region, 0.006 apart in their plane (from a cube-to-cone
    morph): the float32 segment test took them for crossing; the float64 one does not."""
    a = [[0.18893440067768097, 0.20845699310302734, 1.4352843761444092],
         [0.1836574822664261, 0.21291007101535797, 1.4350942373275757],
         [0.15713346004486084, 0.182161346077919, 1.5166785717010498]]
    b = [[0.17834337055683136, 0.2173120230436325, 1.4350309371948242],
         [0.14800594747066498, 0.18965210020542145, 1.5166785717010498],
         [0.15259099006652832, 0.18593265116214752, 1.5166112184524536]]
    counter = checking.SelfIntersections(np.arange(6).reshape(2, 3), "cpu")
    assert counter.count(np.array(a + b)) == 0
    from morph.adjustment import triangles_cross

    assert not triangles_cross(np.array([a]), np.array([b]))[0]


def test_separation_is_a_lower_bound_on_the_distance():
    """kernels.intersect.separation never exceeds the distance of random triangle pairs
    (sampled points of each triangle)."""
    from kernels import intersect

    @wp.kernel
    def separations(a: wp.array(dtype=wp.vec3), b: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = intersect.separation(a[3 * i], a[3 * i + 1], a[3 * i + 2], b[3 * i], b[3 * i + 1], b[3 * i + 2])

    rng = np.random.default_rng(5)
    k = 400
    first = rng.normal(size=(k, 3, 3)).astype(np.float32)
    second = (first + rng.normal(size=(k, 3, 3)) * 0.4 + rng.normal(size=(k, 1, 3)) * 1.5).astype(np.float32)
    out = wp.zeros(k, dtype=float, device="cpu")
    wp.launch(separations, k, [wp.array(first.reshape(-1, 3), dtype=wp.vec3, device="cpu"),
                               wp.array(second.reshape(-1, 3), dtype=wp.vec3, device="cpu")], [out], device="cpu")
    w = rng.dirichlet(np.ones(3), size=120)  # barycentric samples: distances from above
    pa, pb = np.einsum("sj,kjc->ksc", w, first), np.einsum("sj,kjc->ksc", w, second)
    upper = np.linalg.norm(pa[:, :, None] - pb[:, None], axis=3).min(axis=(1, 2))
    sep = out.numpy()
    assert (sep > 0).mean() > 0.3
    assert np.all(sep <= upper + 1e-5)


def test_progress_bar_only_when_asked(capsys):
    moving = passing_spheres()
    morph.check(moving, np.linspace(0, 1, 5), progress=False)
    assert "checking" not in capsys.readouterr().err


def test_far_from_the_origin_the_counts_are_the_same():
    """Float32 rounding grows with the coordinates: the margin follows them."""
    moving = passing_spheres()
    inner = moving._at
    moving._at = lambda t: inner(t) + [1500.0, -800.0, 300.0 * t]
    times = np.linspace(0.0, 1.0, 21)
    new, old = morph.check(moving, times), checking._exhaustive_check(moving, times)
    assert old.self_intersections.sum() > 0
    assert np.array_equal(new.self_intersections, old.self_intersections)


def test_windows_longer_than_the_longest_agree_with_the_exhaustive_check():
    """More times than one window holds (WINDOW_FRAMES): the windows follow each other."""
    moving = crumpling_sphere()
    times = np.linspace(0.0, 1.0, checking.WINDOW_FRAMES + 37)
    new, old = morph.check(moving, times), checking._exhaustive_check(moving, times)
    assert old.self_intersections.sum() > 0
    assert_same(new, old)


def test_window_length_by_search_equals_every_frames_quantile():
    """The binary search for where a window ends finds what the quantile of every frame's
    bounds at once finds (the bounds of each pair of clusters grow over the frames)."""
    rng = np.random.default_rng(5)
    for trial in range(200):
        pairs, frames = rng.integers(1, 40), rng.integers(1, 70)
        bound = np.cumsum(rng.random((pairs, frames, 3)) * (rng.random((pairs, frames, 1)) < 0.7), axis=1)
        bound[:, 0] = 0.0
        moved = 0.5 * np.linalg.norm(bound, axis=2)
        limit = moved[rng.integers(pairs), rng.integers(frames)] if trial % 3 == 0 else rng.random() * (moved.max() + 1)
        every = np.quantile(np.ascontiguousarray(moved.T), checking.WINDOW_SHARE, axis=1)
        assert checking._frames_within(bound, limit) == np.searchsorted(every, limit, side="right")


def test_vertex_sums_count_non_finite_vertices_and_give_the_diagonal():
    rng = np.random.default_rng(2)
    vertices = rng.normal(size=(5, 9000, 3))  # more than one block of vertices
    points = wp.array(vertices, dtype=wp.vec3d, device="cpu")
    nonfinite, diagonal = checking.vertex_sums(points, wp.get_device("cpu"))
    assert np.array_equal(nonfinite, np.zeros(5))
    assert diagonal == np.linalg.norm(np.ptp(vertices.reshape(-1, 3), axis=0))
    vertices[1, 8500, 2], vertices[3, [3, 4], 0] = np.inf, np.nan
    nonfinite, diagonal = checking.vertex_sums(wp.array(vertices, dtype=wp.vec3d, device="cpu"), wp.get_device("cpu"))
    assert np.array_equal(nonfinite, [0, 1, 0, 2, 0]) and diagonal == 1.0


@pytest.mark.parametrize("frames_per_chunk", [2, 5])
def test_in_chunks_of_times_the_counts_are_the_same(monkeypatch, frames_per_chunk):
    """A sequence longer than a chunk is checked a chunk at a time, with the report of the
    exhaustive check: reversing triangles across a chunk's first time, non-finite times
    inside a chunk and at its border, and crossings in several chunks."""
    moving = passing_spheres()
    inner = moving._at
    moving._at = lambda t: inner(t) * (np.nan if 0.45 < t < 0.55 else 1.0)
    times = np.linspace(0.0, 1.0, 23)
    bytes_per_time = moving.vertices(times[:1])[0].nbytes
    monkeypatch.setattr(checking, "CHUNK_BYTES", frames_per_chunk * bytes_per_time)
    new, old = morph.check(moving, times), checking._exhaustive_check(moving, times)
    assert new.nonfinite.sum() > 0 and new.self_intersections.sum() > 0
    assert_same(new, old)
    flipping = crumpling_sphere()
    assert_same(morph.check(flipping, times), checking._exhaustive_check(flipping, times))
