"""The demo shapes: closed, outward-wound meshes, star-shaped around axes that lie inside them."""

import math

import numpy as np
import pytest
import trimesh

import morph
from morph import shapes
from morph.frames import rotation_minimizing_frames
from morph.sampling import half_lines

NAMES = sorted(shapes.SHAPES)

#: Two-sided Hausdorff distance (over the diagonal) of a Grid(32, 64, 8) sampling. Shapes
#: with sharp edges are rounded off there, since no feature adjustment is made.
HAUSDORFF = {"box": 0.06, "cone": 0.06, "cylinder": 0.06, "sphere": 0.02, "fish": 0.02, "sickle": 0.02}


@pytest.fixture(scope="module", params=NAMES)
def shape(request):
    return request.param, shapes.SHAPES[request.param]()


def _circle(count, a=1.0, b=1.0, start=0.0):
    t = start + 2.0 * np.pi * np.arange(count) / count
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def _crossings(origins, directions, triangles, chunk=32):
    """Distinct surface crossings of each ray ``(K,)``: a brute-force Möller–Trumbore count in
    float64, hits on shared edges and corners counted once."""
    v0 = triangles[:, 0]
    e1, e2 = triangles[:, 1] - v0, triangles[:, 2] - v0
    scale = float(np.linalg.norm(np.ptp(triangles.reshape(-1, 3), axis=0)))
    out = np.zeros(len(origins), dtype=np.int64)
    for k in range(0, len(origins), chunk):
        o, d = origins[k:k + chunk, None], directions[k:k + chunk, None]
        p = np.cross(d, e2[None])
        det = np.einsum("rfi,fi->rf", p, e1)
        good = np.abs(det) > 1e-300
        inv = 1.0 / np.where(good, det, 1.0)
        s = o - v0[None]
        u = np.einsum("rfi,rfi->rf", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("rfi,rfi->rf", d, q) * inv
        t = np.einsum("fi,rfi->rf", e2, q) * inv
        eps = 1e-10
        hit = good & (u >= -eps) & (v >= -eps) & (u + v <= 1.0 + eps) & (t > 1e-9 * scale)
        dist = np.sort(np.where(hit, t, np.inf), axis=1)
        first = np.ones((len(dist), 1), dtype=bool)
        with np.errstate(invalid="ignore"):
            fresh = np.concatenate([first, np.diff(dist, axis=1) > 1e-9 * scale], axis=1)
        out[k:k + chunk] = (fresh & np.isfinite(dist)).sum(axis=1)
    return out


def _inside(points, mesh):
    """Ray parity along three generic directions, all of which must agree."""
    dirs = np.array([[0.3, 0.5, 0.81], [-0.7, 0.2, -0.4], [0.11, -0.9, 0.3]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.repeat(points, len(dirs), axis=0)
    count = _crossings(origins, np.tile(dirs, (len(points), 1)), mesh.triangles).reshape(len(points), -1)
    odd = count % 2 == 1
    assert np.all(odd == odd[:, :1]), f"ray parity disagrees between directions: {count}"
    return odd[:, 0]


def _diagonal(mesh):
    return float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))


def test_registry_holds_every_shape():
    assert set(shapes.SHAPES) == {"box", "cone", "cylinder", "sphere", "fish", "sickle"}
    for name, make in shapes.SHAPES.items():
        assert callable(make), name


def test_mesh_is_closed_and_outward(shape):
    name, sh = shape
    mesh, axis = sh
    assert isinstance(sh, shapes.Shape) and isinstance(axis, morph.Axis)
    assert isinstance(mesh, trimesh.Trimesh)
    assert mesh.vertices.dtype == np.float64
    assert mesh.is_watertight, name
    assert mesh.is_winding_consistent, name
    assert mesh.volume > 0.0, name
    assert np.all(mesh.area_faces > 0.0), f"{name} has degenerate triangles"
    # Outward: the normals point away from the volume centroid on average, face by face weighted.
    out = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - mesh.center_mass)
    assert (out * mesh.area_faces).sum() > 0.0


def test_axis_extremities_are_strictly_inside(shape):
    name, (mesh, axis) = shape
    ends = axis.points[[0, -1]]
    assert np.all(_inside(ends, mesh)), name
    gap = morph.metrics.surface_distance(ends, mesh)
    assert np.all(gap > 1e-4 * _diagonal(mesh)), f"{name}: an extremity is on the surface ({gap})"


@pytest.mark.parametrize("grid", [morph.Grid(16, 32, 4), morph.Grid(7, 16, 3)], ids=["16x32x4", "7x16x3"])
def test_samples_onto_the_surface(shape, grid):
    name, (mesh, axis) = shape
    s = morph.sample(mesh, axis, grid)
    assert s.vertices.shape == (grid.vertex_count, 3)
    assert np.all(np.isfinite(s.vertices))
    assert np.all(s.distance > 0.0)
    gap = morph.metrics.surface_distance(s.vertices, mesh)
    assert gap.max() < 1e-9 * _diagonal(mesh), name


def test_every_half_line_meets_the_surface_once(shape):
    name, (mesh, axis) = shape
    grid = morph.Grid(10, 24, 3)
    points = axis.resample(grid.sections)
    origins, directions = half_lines(points, rotation_minimizing_frames(points, axis.up), grid)
    count = _crossings(origins, directions, mesh.triangles)
    bad = np.flatnonzero(count != 1)
    assert len(bad) == 0, f"{name}: half-lines {grid.locate(bad)[:5].tolist()} cross the surface {count[bad][:5]} times"


def test_fine_sampling_is_close_to_the_mesh(shape):
    name, (mesh, axis) = shape
    fid = morph.metrics.fidelity(morph.sample(mesh, axis, morph.Grid(32, 64, 8)), mesh, samples=5000)
    assert fid.hausdorff < HAUSDORFF[name], f"{name}: {fid}"


def test_primitive_axes_and_sizes():
    b = shapes.box(extents=(2.0, 3.0, 4.0))
    assert np.allclose(b.mesh.extents, [2.0, 3.0, 4.0]) and len(b.mesh.faces) == 12
    assert np.allclose(b.axis.points, [[0, 0, -1.0], [0, 0, 1.0]])
    c = shapes.cone(radius=1.5, height=3.0)
    assert np.allclose(c.mesh.bounds, [[-1.5, -1.5, 0.0], [1.5, 1.5, 3.0]])
    assert np.allclose(c.axis.points, [[0, 0, 0.45], [0, 0, 1.65]])
    cyl = shapes.cylinder(radius=0.5, height=4.0)
    assert np.allclose(cyl.mesh.bounds, [[-0.5, -0.5, -2.0], [0.5, 0.5, 2.0]])
    assert np.allclose(cyl.axis.points, [[0, 0, -1.0], [0, 0, 1.0]])
    sph = shapes.sphere(radius=2.0)
    assert np.allclose(np.linalg.norm(sph.mesh.vertices, axis=1), 2.0)
    with pytest.raises(morph.InputError):
        shapes.box(extents=(1.0, -1.0, 1.0))
    with pytest.raises(morph.InputError):
        shapes.cone(sections=2)


def test_fish_and_sickle_layout():
    f = shapes.fish(length=2.0, height=0.6, thickness=0.3)
    lo, hi = f.mesh.bounds
    assert np.allclose([lo[0], hi[0]], [-1.0, 1.0], atol=1e-9)
    assert hi[2] == pytest.approx(0.3, rel=1e-3) and hi[1] == pytest.approx(0.15, rel=1e-3)
    assert np.allclose(f.axis.points[:, 1:], 0.0)  # straight, along x
    assert f.axis.points[0, 0] < -0.8 and f.axis.points[-1, 0] > 0.9
    s = shapes.sickle(radius=1.0, sweep=140.0, handle=0.6)
    # The axis bends along the blade: its tangent turns by about the sweep.
    t = np.diff(s.axis.points, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    turn = math.degrees(math.acos(np.clip(t[0] @ t[-1], -1.0, 1.0)))
    assert 120.0 < turn <= 140.0
    assert s.mesh.bounds[0, 0] == pytest.approx(-0.6, abs=1e-9)
    with pytest.raises(morph.InputError):
        shapes.sickle(sweep=175.0)


def test_straight_circular_sweep_is_an_analytic_cylinder():
    r, length, p = 0.5, 2.0, 240
    sh = shapes.generalized_cylinder([[0, 0, 0], [0, 0, length]], _circle(p, r, r), samples=9, caps="flat",
                                     up=(1.0, 0.0, 0.0))
    mesh = sh.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(0.5 * p * r * r * math.sin(2 * math.pi / p) * length, rel=1e-12)
    assert np.allclose(mesh.bounds, [[-r, -r, 0.0], [r, r, length]])
    assert np.allclose(sh.axis.points[:, :2], 0.0)
    assert 0.0 < sh.axis.points[0, 2] < sh.axis.points[-1, 2] < length
    facet = r * (1.0 - math.cos(math.pi / p))
    # 24 angles divide the 240 profile points, so every cylinder half-line runs along an edge of
    # the mesh: exact radius. 7 angles do not: within the faceting.
    for angles, slack in ((24, 0.0), (7, facet)):
        grid = morph.Grid(8, angles, 3)
        s = morph.sample(mesh, sh.axis, grid)
        v = s.vertices
        rho = np.linalg.norm(v[:, :2], axis=1)
        ring = grid.sheet == 1
        assert np.all(np.abs(v[ring, 2] - s.axis_points[grid.attachment[ring], 2]) < 1e-12)
        assert np.all(rho[ring] <= r * (1 + 1e-9)) and np.all(rho[ring] >= r - slack - 1e-6 * r)
        # Cap half-lines end on the flat ends or on the side wall.
        on_end = (np.abs(v[:, 2]) < 1e-12) | (np.abs(v[:, 2] - length) < 1e-12)
        on_wall = rho >= r - slack - 1e-6 * r
        assert np.all(on_end | on_wall)
        assert np.all(rho <= r * (1 + 1e-9))


def test_scale_is_honoured():
    r, length = 0.5, 2.0
    sh = shapes.generalized_cylinder([[0, 0, 0], [0, 0, length]], _circle(240, r, r), scale=lambda s: 1.0 + s,
                                     samples=33, caps="flat", up=(1.0, 0.0, 0.0))
    v = sh.mesh.vertices
    rho = np.linalg.norm(v[:, :2], axis=1)
    start, end = np.abs(v[:, 2]) < 1e-12, np.abs(v[:, 2] - length) < 1e-12
    assert rho[start].max() == pytest.approx(r, rel=1e-12)
    assert rho[end].max() == pytest.approx(2.0 * rho[start].max(), rel=1e-12)
    grid = morph.Grid(9, 24, 2)
    s = morph.sample(sh.mesh, sh.axis, grid)
    ring = grid.sheet == 1
    z = s.vertices[ring, 2]
    assert np.allclose(np.linalg.norm(s.vertices[ring, :2], axis=1), r * (1.0 + z / length), rtol=1e-9)
    # A callable that only takes one float at a time gives the same mesh.
    scalar = shapes.generalized_cylinder([[0, 0, 0], [0, 0, length]], _circle(240, r, r),
                                         scale=lambda s: 1.0 + float(s), samples=33, caps="flat",
                                         up=(1.0, 0.0, 0.0))
    assert np.array_equal(scalar.mesh.vertices, sh.mesh.vertices)


def test_anisotropic_scale_and_twist_are_honoured():
    a, b, length = 0.5, 0.25, 2.0
    quarter = 0.5 * math.pi
    sh = shapes.generalized_cylinder([[0, 0, 0], [0, 0, length]], _circle(240), scale=lambda s: (a, b),
                                     twist=lambda s: quarter * s, samples=65, caps="flat", up=(1.0, 0.0, 0.0))
    v = sh.mesh.vertices
    start, end = np.abs(v[:, 2]) < 1e-12, np.abs(v[:, 2] - length) < 1e-12
    # e2 = x, e3 = y: the major axis turns from x at the start to y at the end.
    assert np.abs(v[start]).max(axis=0)[:2] == pytest.approx([a, b], rel=1e-9)
    assert np.abs(v[end]).max(axis=0)[:2] == pytest.approx([b, a], rel=1e-9)
    grid = morph.Grid(9, 24, 2)
    s = morph.sample(sh.mesh, sh.axis, grid)
    ring = grid.sheet == 1
    p = s.vertices[ring]
    psi = np.arctan2(p[:, 1], p[:, 0]) - quarter * p[:, 2] / length
    expected = a * b / np.sqrt((b * np.cos(psi)) ** 2 + (a * np.sin(psi)) ** 2)
    assert np.allclose(np.linalg.norm(p[:, :2], axis=1), expected, rtol=2e-3)
    untwisted = a * b / np.sqrt((b * np.cos(psi + quarter * p[:, 2] / length)) ** 2
                                + (a * np.sin(psi + quarter * p[:, 2] / length)) ** 2)
    assert not np.allclose(np.linalg.norm(p[:, :2], axis=1), untwisted, rtol=2e-3)


def test_pointed_end_and_domes():
    curve = [[0, 0, 0], [0, 0, 2.0]]
    sh = shapes.generalized_cylinder(curve, _circle(32, 0.4, 0.4), scale=lambda s: 1.0 - s, samples=17)
    mesh = sh.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.bounds[1, 2] == pytest.approx(2.0) and np.isclose(mesh.vertices[:, 2], 2.0).sum() == 1
    assert mesh.bounds[0, 2] < -0.3  # the start is domed, beyond the curve
    assert 0.0 < sh.axis.points[-1, 2] < 2.0
    morph.sample(mesh, sh.axis, morph.Grid(8, 16, 3))


def test_curved_sweep_follows_its_frames():
    phi = np.linspace(0.0, math.pi, 200)
    arc = np.stack([2.0 * np.cos(phi), 2.0 * np.sin(phi), np.zeros_like(phi)], axis=1)
    sh = shapes.generalized_cylinder(arc, _circle(48, 0.3, 0.3), samples=48, up=(0.0, 0.0, 1.0))
    mesh = sh.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # A torus sector: every ring point sits 0.3 from the arc of radius 2 (the domes within it).
    rho = np.linalg.norm(mesh.vertices[:, :2], axis=1)
    tube = np.hypot(rho - 2.0, mesh.vertices[:, 2])
    assert tube.max() == pytest.approx(0.3, rel=1e-3)
    assert np.allclose(sh.axis.up, [0.0, 0.0, 1.0], atol=1e-6)
    morph.sample(mesh, sh.axis, morph.Grid(16, 32, 4))


def test_clockwise_profile_is_reoriented():
    curve = [[0, 0, 0], [1.0, 0, 0]]
    ccw = shapes.generalized_cylinder(curve, _circle(16, 0.2, 0.1), samples=5)
    cw = shapes.generalized_cylinder(curve, _circle(16, 0.2, 0.1)[::-1], samples=5)
    assert cw.mesh.is_winding_consistent and cw.mesh.volume == pytest.approx(ccw.mesh.volume, rel=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"profile": _circle(16) + [2.0, 0.0]},  # does not surround the curve
        {"profile": [[1, 0], [-1, 0], [0, 1]]},  # seen from (0, 0) it does not turn around once
        {"profile": _circle(16), "scale": lambda s: 1.0 - 2.0 * s},  # negative scale
        {"profile": _circle(16), "scale": lambda s: (1.0, 1.0 - s)},  # an end collapsed to a segment
        {"profile": _circle(16), "caps": "round"},
        {"profile": _circle(16), "samples": 2},
        {"profile": _circle(16), "trim": 10.0},
        {"profile": _circle(16), "scale": lambda s: np.ones((3, 3))},
    ],
)
def test_bad_sweeps_are_refused(kwargs):
    with pytest.raises(morph.InputError):
        shapes.generalized_cylinder([[0, 0, 0], [0, 0, 1.0]], **kwargs)


def test_sweep_that_folds_is_refused():
    phi = np.linspace(0.0, math.pi, 100)
    arc = np.stack([0.5 * np.cos(phi), 0.5 * np.sin(phi), np.zeros_like(phi)], axis=1)
    with pytest.raises(morph.InputError, match="bends too tightly"):
        shapes.generalized_cylinder(arc, _circle(16, 0.6, 0.6), samples=64)


@pytest.mark.parametrize("make", [lambda: shapes.slanted_prism(), lambda: shapes.slanted_prism(0.6, 0.4, 0.3),
                                  lambda: shapes.kinked_prism(), lambda: shapes.kinked_prism(0.75, -0.15, 6)])
def test_slanted_and_kinked_prisms_are_closed_with_their_axis_inside(make):
    mesh, axis = make()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0.0
    assert np.all(mesh.area_faces > 0.0)
    assert np.all(_inside(axis.points[[0, -1]], mesh))


@pytest.mark.parametrize("make, message", [(lambda: shapes.slanted_prism(reach=1.2), "axis must stay inside"),
                                           (lambda: shapes.slanted_prism(top=3.0), "faces apart"),
                                           (lambda: shapes.kinked_prism(slant=0.4), "slant must be at most"),
                                           (lambda: shapes.kinked_prism(sides=2), "at least 3")])
def test_slanted_and_kinked_prisms_refuse_what_they_cannot_make(make, message):
    with pytest.raises(morph.InputError, match=message):
        make()
