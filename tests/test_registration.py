"""Registration of flowed grids by their tips: legs morph into legs."""

import numpy as np
import pytest

import morph
from morph import registration, shapes
from morph.errors import InputError
from morph.flow import grid_lattice
from morph.sampling import spread_again

GRID = morph.Grid(32, 64, 8)


def feet(vertices, share=0.05):
    """``(V,) bool``: vertices within ``share`` of the height above the lowest (z up)."""
    z = vertices[:, 2]
    return z <= z.min() + share * np.ptp(z)


def overlap(a, b):
    return (a & b).sum() / (a | b).sum()


V = GRID.vertex_count


@pytest.fixture(scope="module")
def quadrupeds():
    """A quadruped into one whose fore legs stand under the middle of its body, features
    left out (so both are sampled through the flow), without and with registration; and
    the two plain samplings."""
    a, b = shapes.quadruped(), shapes.quadruped(fore=14)
    out = {register: morph.Morph(a.mesh, b.mesh, a.axis, b.axis, grid=GRID, features=False, register=register)
           for register in ("none", "auto")}
    out["plain"] = [morph.sample(x.mesh, x.axis, GRID) for x in (a, b)]
    return out


def test_the_tips_of_a_quadruped_are_its_feet_and_head(quadrupeds):
    sampling = quadrupeds["plain"][0]
    assert sampling.through == "flow"
    found = registration.tips(sampling)
    points = sampling.vertices[found]
    z = sampling.vertices[:, 2]
    low = points[:, 2] <= z.min() + 0.05 * np.ptp(z)
    # One tip under each of the four legs, told apart by which side and end of the body it is.
    centre = sampling.vertices.mean(axis=0)
    quadrants = {(bool(p[0] > centre[0]), bool(p[1] > centre[1])) for p in points[low]}
    assert low.sum() == 4 and len(quadrants) == 4
    # The head, on top, is a tip too.
    assert points[:, 2].max() >= z.max() - 0.05 * np.ptp(z)


def test_registration_puts_matched_tips_on_one_grid_vertex(quadrupeds):
    registered = quadrupeds["auto"]
    assert quadrupeds["none"].registration is None
    done = registered.registration
    assert done.why == "" and done.warped == [True, True] and len(done.tracks) >= 4
    assert all(registration.LEAST_JACOBIAN <= low <= high <= registration.MOST_JACOBIAN for low, high in done.jacobians)
    u, v = grid_lattice(GRID)
    for k, (before, after) in enumerate(zip(quadrupeds["plain"], registered.samplings)):
        assert after.registered and not before.registered
        diagonal = np.linalg.norm(np.ptp(before.vertices, axis=0))
        for track, place in zip(done.tracks, done.places):
            if track[k] is None:
                continue
            # The grid vertex at the track's place now samples this object's own tip.
            at = np.argmin(np.hypot(u - place[0], (v - place[1] + 32) % 64 - 32))
            assert np.linalg.norm(after.vertices[at] - before.vertices[track[k]]) < 0.03 * diagonal


def test_registered_legs_stay_legs(quadrupeds):
    """The feet of the two quadrupeds share grid vertices once registered, and the in-between
    is as tall as both: unregistered, the fore legs of one shrink into the belly of the
    other."""
    ends = {}
    for register in ("none", "auto"):
        first, last = quadrupeds[register].vertices([0.0, 1.0])
        ends[register] = overlap(feet(first[:V]), feet(last[:V]))
    assert ends["auto"] >= 0.5 and ends["none"] <= 0.3
    height = [np.ptp(x[:, 2]) for x in quadrupeds["auto"].vertices([0.0, 0.5, 1.0])]
    assert height[1] >= min(height[0], height[2]) - 1e-3 * height[0]


def test_registration_is_the_same_every_run(quadrupeds):
    first, done = registration.register_all(quadrupeds["plain"])
    again, done_again = registration.register_all(quadrupeds["plain"])
    assert done.tracks == done_again.tracks == quadrupeds["auto"].registration.tracks
    for a, b, c in zip(first, again, quadrupeds["auto"].samplings):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.vertices, c.vertices[:V])


def test_spreading_again_at_the_grids_own_places_gives_the_same_sampling(quadrupeds):
    sampling = quadrupeds["plain"][1]
    again = spread_again(sampling, grid_lattice(GRID))
    np.testing.assert_array_equal(again.vertices, sampling.vertices)
    np.testing.assert_array_equal(again.face_index, sampling.face_index)
    np.testing.assert_array_equal(again.faces, sampling.faces)


def test_the_warp_is_one_to_one_reaches_its_targets_and_keeps_the_poles():
    grid = morph.Grid(16, 32, 4)
    places = np.array([[6.0, 4.0], [17.0, 20.0], [11.0, 30.0]])
    targets = places + np.array([[2.0, 1.5], [-2.5, 1.0], [1.0, -2.0]])
    u, v = registration._warped(places[:, 0], places[:, 1], places, targets, grid)
    np.testing.assert_allclose(np.column_stack([u, v]), targets, atol=1e-6)
    low, high = registration.jacobians(places, targets, grid)
    assert 0.0 < low < 1.0 < high
    wu, wv = registration.tip_warp(grid, places, targets)
    u0, v0 = grid_lattice(grid)
    poles = [0, grid.vertex_count - 1]
    np.testing.assert_array_equal(wu[poles], u0[poles])
    # Tips made to cross each other would fold the lattice between them: such a warp is refused.
    crossed = np.array([[8.0, 10.0], [8.0, 12.0]])
    assert registration.jacobians(crossed, crossed[::-1], grid)[0] < registration.LEAST_JACOBIAN


def test_objects_through_rays_are_left_as_they_are():
    box = shapes.box()
    grid = morph.Grid(7, 16, 3)
    samplings = [morph.sample(box.mesh, box.axis, grid, through="rays") for _ in range(2)]
    out, done = registration.register_all(samplings)
    assert all(a is b for a, b in zip(out, samplings))
    assert done.tracks == [] and done.warped == [False, False] and "through the flow" in done.why
    m = morph.Morph(box.mesh, box.mesh, box.axis, box.axis, grid=grid)
    assert m.registration.why and m.registration.warped == [False, False]


def test_bad_register_values_are_refused():
    box = shapes.box()
    with pytest.raises(InputError, match="register must be 'auto' or 'none'"):
        morph.Morph(box.mesh, box.mesh, box.axis, box.axis, register="yes")
    with pytest.raises(InputError, match="register must be 'auto' or 'none'"):
        morph.Sequence([box.mesh, box.mesh], [box.axis, box.axis], register=True)
    rays = morph.sample(box.mesh, box.axis, morph.Grid(7, 16, 3), through="rays")
    with pytest.raises(InputError, match="only a sampling through the flow"):
        spread_again(rays, grid_lattice(rays.grid))


def test_spreading_again_refuses_points_of_another_count(quadrupeds):
    sampling = quadrupeds["plain"][0]
    u, v = grid_lattice(GRID)
    with pytest.raises(InputError, match="one per grid vertex"):
        spread_again(sampling, (u[:-1], v[:-1]))


def test_a_sequence_registers_as_a_morph_does(quadrupeds):
    a, b = shapes.quadruped(), shapes.quadruped(fore=14)
    sequence = morph.Sequence([a.mesh, b.mesh], [a.axis, b.axis], grid=GRID, features=False)
    assert sequence.registration.tracks == quadrupeds["auto"].registration.tracks
    np.testing.assert_allclose(sequence.vertices([0.5])[0], quadrupeds["auto"].vertices([0.5])[0], atol=1e-9)


def test_the_command_line_refuses_a_bad_register(capsys):
    from morph.cli import main

    code = main(["run", "a.obj", "b.obj", "--register", "maybe"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("morph: error: ")
    assert "--register" in err[0] and "maybe" in err[0]


def test_morph_run_says_what_it_registered(tmp_path, capsys):
    from morph.cli import main

    files = []
    for name, shape in (("a", shapes.quadruped()), ("b", shapes.quadruped(fore=14))):
        shape.mesh.export(tmp_path / f"{name}.ply")
        shape.axis.save(tmp_path / f"{name}.json")
        files += [tmp_path / f"{name}.ply", tmp_path / f"{name}.json"]
    common = ["run", str(files[0]), str(files[2]), "--source-axis", str(files[1]), "--target-axis", str(files[3]),
              "--frames", "2", "--features", "none", "--no-check"]
    assert main([*common, "--out", str(tmp_path / "auto")]) == 0
    out = capsys.readouterr().out
    assert "tips (feet, horns, ...) registered on shared grid vertices" in out
    assert main([*common, "--out", str(tmp_path / "none"), "--register", "none"]) == 0
    assert "registered" not in capsys.readouterr().out


def test_an_object_into_itself_is_left_as_it_is(quadrupeds):
    sampling = quadrupeds["plain"][0]
    out, done = registration.register_all([sampling, sampling])
    assert len(done.tracks) >= 4 and done.warped == [False, False]
    assert out[0] is sampling and out[1] is sampling


def test_registration_is_undone_where_it_would_thin_a_sampling(quadrupeds, monkeypatch):
    """The target's sampling registered is a little farther from it (the fore legs moved its
    cells): with no growth allowed at all, registration is undone and says why."""
    plain = quadrupeds["plain"]
    monkeypatch.setattr(registration, "HAUSDORFF_GROWTH", 1.0)
    out, done = registration.register_all(plain)
    assert all(a is b for a, b in zip(out, plain))
    assert done.tracks == [] and done.matched >= 4 and "registering would take object" in done.why


def test_a_sequence_through_three_objects_registers_runs_of_tips():
    """Through three quadrupeds whose fore legs stand ever further back, a track of matched
    tips reaches all three, and each lies on the track's grid vertex in its object."""
    shapes_ = [shapes.quadruped(), shapes.quadruped(fore=14), shapes.quadruped(fore=19)]
    plain = [morph.sample(x.mesh, x.axis, GRID) for x in shapes_]
    out, done = registration.register_all(plain)
    whole = [t for t in done.tracks if None not in t]
    assert len(whole) >= 4 and done.warped == [True, True, True]
    u, v = grid_lattice(GRID)
    for track, place in zip(done.tracks, done.places):
        at = np.argmin(np.hypot(u - place[0], (v - place[1] + 32) % 64 - 32))
        for k, vertex in enumerate(track):
            if vertex is not None:
                diagonal = np.linalg.norm(np.ptp(plain[k].vertices, axis=0))
                assert np.linalg.norm(out[k].vertices[at] - plain[k].vertices[vertex]) < 0.03 * diagonal


def test_fore_feet_on_rings_of_the_neck_and_of_the_head_are_matched():
    """Figure 15's quadrupeds: through the flow the fore feet of the two lie on rings attached
    to sections of their axes five apart (ten and more before the layout kept the tall one's
    end pole on its head). Seen from the sections they hang on (the nearest along the axis),
    each fore foot matches the other's on its own side, and the hind feet theirs."""
    short, tall = shapes.quadruped(), shapes.quadruped(legs=18, neck=12)
    grid = morph.Grid(64, 128, 16)
    a, b = (morph.sample(x.mesh, x.axis, grid, through="flow") for x in (short, tall))
    tips_a, tips_b = registration.tips(a), registration.tips(b)
    pairs = registration.match_tips(a, tips_a, b, tips_b)
    pa, pb = a.vertices[tips_a], b.vertices[tips_b]
    low_a, low_b = (np.flatnonzero(feet(s.vertices)[t]) for s, t in ((a, tips_a), (b, tips_b)))
    assert len(low_a) == len(low_b) == 4
    matched = [(i, j) for i, j in pairs if i in low_a]
    assert len(matched) == 4 and all(j in low_b for _, j in matched)
    # Fore with fore, hind with hind, each on its own side.
    for i, j in matched:
        assert np.sign(pa[i, 0]) == np.sign(pb[j, 0]) and np.sign(pa[i, 1]) == np.sign(pb[j, 1])
    # The rings of the fore feet are attached to other parts of the two axes.
    fore_a, fore_b = (t[low][p[low, 0] > 0] for t, p, low in ((tips_a, pa, low_a), (tips_b, pb, low_b)))
    assert abs(int(np.median(a.attachment[fore_a])) - int(np.median(b.attachment[fore_b]))) > 3
