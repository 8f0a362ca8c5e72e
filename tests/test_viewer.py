"""The viewer: camera and model data, then the renderer's data before its pixels, goldens,
the golden harness itself, frame sequences, the gallery and the demo renders.

GL tests skip, with the reason, only where no EGL context can be created. Goldens are
written only by ``pytest --update-golden`` (tests/goldens, MSAA off, fixed cameras)."""

import dataclasses
import os
import pathlib

import numpy as np
import pytest
import trimesh

import morph
import viewer
from morph import shapes
from viewer import testing
from viewer.figures import COLUMNS
from viewer.model import diagonal_edges, grid_edges, sampled_feature_paths, sampling_model, triangle_edges
from viewer.sheet import sheet_columns

GOLDENS = pathlib.Path(__file__).resolve().parent / "goldens"
GRID = morph.Grid(7, 16, 3)

#: The centre pixel (row, column) of the 256 x 192 depth tests.
CENTRE_PIXEL = (96, 128)


# -- fixtures ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def egl():
    """Skip the module's GL tests, with the reason, where no EGL context can be created (tried once)."""
    ok, reason = viewer.context_available("egl")
    if not ok:
        pytest.skip(f"no EGL context: {reason}")


@pytest.fixture
def make_renderer(egl):
    """Renderers that fail the test when OpenGL has recorded an error by its end."""
    made = []

    def make(width, height, samples=0):
        r = viewer.Renderer(width, height, samples=samples)
        made.append(r)
        return r

    yield make
    errors = []
    for r in made:
        if r.ctx is not None:
            with r._current():
                error = r.ctx.error
            if error != "GL_NO_ERROR":
                errors.append(error)
            r.release()
    if errors:
        pytest.fail(f"OpenGL errors after the test: {errors}")


@pytest.fixture(scope="module")
def tilted_cube_sampling():
    """A cube turned 35 degrees about (1, 1, 0), sampled and adjusted: its sharp edges cross
    the grid obliquely, so adjustment adds diagonals."""
    cube = shapes.box()
    mesh = cube.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(35.0), [1.0, 1.0, 0.0]))
    return morph.sample(mesh, cube.axis, GRID, features=True)


@pytest.fixture(scope="module")
def cube_cone():
    return viewer.demo_morph()


# -- camera -------------------------------------------------------------------------------


def test_look_at_puts_the_eye_at_the_origin_looking_down_minus_z():
    cam = viewer.Camera.look_at((1.0, 2.0, 3.0), (1.0, 2.0, -1.0), up=(0, 1, 0))
    view = cam.view_matrix()
    np.testing.assert_allclose(view @ [1.0, 2.0, 3.0, 1.0], [0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(view @ [1.0, 2.0, -1.0, 1.0], [0, 0, -4, 1], atol=1e-12)
    np.testing.assert_allclose(view[:3, :3] @ view[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(view @ [1.0, 3.0, 3.0, 1.0], [0, 1, 0, 1], atol=1e-12)  # up stays up


@pytest.mark.parametrize("bad", [
    dict(eye=(0, 0, 0), target=(0, 0, 0)),
    dict(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 0, 1)),
    dict(eye=(0, 0, 5), target=(0, 0, 0), fov_y=180.0),
    dict(eye=(0, 0, 5), target=(0, 0, 0), near=2.0, far=1.0),
    dict(eye=(0, 0), target=(0, 0, 0)),
])
def test_look_at_rejects_bad_input(bad):
    with pytest.raises(ValueError):
        viewer.Camera.look_at(**{"up": (0, 1, 0), **bad})


@pytest.mark.parametrize("direction, aspect", [((-0.55, 1.0, -0.45), 16 / 9), ((0, 0, -1), 0.5), ((1, 0, 0), 1.0)])
def test_fit_frames_every_corner_of_the_box(direction, aspect):
    bounds = np.array([[-1.0, -0.5, 0.0], [2.0, 0.5, 3.0]])
    cam = viewer.Camera.fit(bounds, direction, fov_y=30.0, aspect=aspect)
    corners = np.array([[x, y, z] for x in bounds[:, 0] for y in bounds[:, 1] for z in bounds[:, 2]])
    eye = cam.view_matrix() @ np.c_[corners, np.ones(8)].T
    clip = cam.projection_matrix(aspect, cam.near, cam.far) @ eye
    ndc = clip[:3] / clip[3]
    assert np.all(np.abs(ndc) <= 1.0)  # inside the image and between near and far
    tight = 1.0 / viewer.constants.FIT_MARGIN
    assert abs(np.abs(ndc[:2]).max() - tight) <= 1e-3 * tight  # and tight
    depth = -eye[2]
    assert cam.near < depth.min() and depth.max() < cam.far


@pytest.mark.parametrize("direction, aspect", [((-0.55, 1.0, -0.45), 16 / 9), ((0, 0, -1), 0.5), ((1, 0.2, 0), 1.0)])
def test_fit_points_frames_every_point_centred_and_closer_than_their_box(direction, aspect):
    rng = np.random.default_rng(3)
    ball = rng.normal(size=(500, 3))
    points = ball / np.linalg.norm(ball, axis=1, keepdims=True) * [2.0, 1.0, 0.5] + [3.0, -1.0, 2.0]
    cam = viewer.Camera.fit_points(points, direction, fov_y=30.0, aspect=aspect)
    eye = cam.view_matrix() @ np.c_[points, np.ones(len(points))].T
    clip = cam.projection_matrix(aspect, cam.near, cam.far) @ eye
    ndc = clip[:3] / clip[3]
    assert np.all(np.abs(ndc) <= 1.0)  # every point in the image, between near and far
    tight = 1.0 / viewer.constants.FIT_MARGIN
    assert abs(np.abs(ndc[:2]).max() - tight) <= 1e-9  # as close as the margin allows
    binding = int(np.argmax(np.abs(ndc[:2]).max(axis=1)))
    assert abs(ndc[binding].max() + ndc[binding].min()) <= 1e-9  # centred across the way that binds
    other = ndc[1 - binding]
    assert other.max() > 0.0 > other.min()  # and about the middle across the other
    box = viewer.Camera.fit(np.stack([points.min(axis=0), points.max(axis=0)]), direction, fov_y=30.0, aspect=aspect)
    to = lambda c: np.linalg.norm(np.subtract(c.target, c.eye))  # noqa: E731
    assert to(cam) < to(box)
    chunked = viewer.Camera.fit_points(iter(np.array_split(points, 7)), direction, fov_y=30.0, aspect=aspect)
    assert chunked == cam


def test_fit_points_rejects_no_points_one_point_and_non_finite_ones():
    with pytest.raises(ValueError, match="no points"):
        viewer.Camera.fit_points(np.zeros((0, 3)), (0, 0, -1))
    with pytest.raises(ValueError, match="all one"):
        viewer.Camera.fit_points(np.ones((4, 3)), (0, 0, -1))
    with pytest.raises(ValueError, match="finite"):
        viewer.Camera.fit_points([[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]], (0, 0, -1))


def test_fit_rejects_a_point_and_bad_bounds():
    with pytest.raises(ValueError, match="single point"):
        viewer.Camera.fit([[1, 1, 1], [1, 1, 1]], (0, 0, -1))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        viewer.Camera.fit(np.zeros((3, 3)), (0, 0, -1))
    with pytest.raises(ValueError, match="zero vector"):
        viewer.Camera.fit([[0, 0, 0], [1, 1, 1]], (0, 0, 0))


def test_style_validates():
    with pytest.raises(ValueError, match="shading"):
        viewer.Style(shading="phong")
    with pytest.raises(ValueError, match="color"):
        viewer.Style(color=(1.0, 2.0, 0.0))
    with pytest.raises(ValueError, match="wire_width"):
        viewer.Style(wire_width=0)
    assert viewer.Style(background=(0.2, 0.4, 0.6)).background_u8.tolist() == [51, 102, 153]


# -- models -------------------------------------------------------------------------------


def test_grid_edges_with_the_fixed_split_are_the_triangle_edges():
    edges = np.concatenate([grid_edges(GRID), diagonal_edges(GRID, np.ones(GRID.quad_count, np.int8))])
    assert len(np.unique(np.sort(grid_edges(GRID), axis=1), axis=0)) == len(grid_edges(GRID))
    np.testing.assert_array_equal(np.unique(np.sort(edges, axis=1), axis=0), triangle_edges(GRID.faces))


def test_feature_paths_of_an_adjusted_cube_cover_its_twelve_edges():
    cube = shapes.box()
    sampling = morph.sample(cube.mesh, cube.axis, GRID, features=True)
    model = sampling_model(sampling, viewer.WIREFRAME)
    a, b = model.vertices[model.feature_edges[:, 0]], model.vertices[model.feature_edges[:, 1]]
    # every bold edge lies on a cube edge (two coordinates at +-1) ...
    for p in (a, b, 0.5 * (a + b)):
        on_two_faces = np.isclose(np.abs(p), 1.0, atol=1e-9).sum(axis=1)
        assert np.all(on_two_faces >= 2)
    # ... and together they are the twelve edges of length 2
    assert np.isclose(np.linalg.norm(a - b, axis=1).sum(), 24.0, rtol=1e-9)
    assert model.edges is not None and len(model.diagonals) == 0  # this grid meets the edges square on
    assert set(model.points.tolist()) == set(np.flatnonzero(sampling.moved).tolist())


def _paths_every_point_against_every_segment(vertices, candidates, features, edges, tol):
    """The feature paths the slow way: each candidate against every segment of each chain."""
    count, out = len(vertices), []
    known = set((np.sort(edges, axis=1) @ np.array([count, 1])).tolist())
    for chain in features.chains:
        a, b = features.points[chain[:-1]], features.points[chain[1:]]
        ab = b - a
        ap = vertices[candidates][:, None] - a[None]
        t = np.clip(np.einsum("ksj,sj->ks", ap, ab) / np.maximum(np.einsum("sj,sj->s", ab, ab), 1e-300), 0, 1)
        d = np.linalg.norm(ap - t[..., None] * ab, axis=2)
        best = np.argmin(d, axis=1)
        rows = np.flatnonzero(d[np.arange(len(d)), best] <= tol)
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(ab, axis=1))])[best[rows]]
        on = candidates[rows][np.argsort(arc + t[rows, best[rows]] * np.linalg.norm(ab, axis=1)[best[rows]],
                                         kind="stable")]
        pairs = list(zip(on[:-1], on[1:])) + ([(on[-1], on[0])] if chain[0] == chain[-1] and len(on) > 2 else [])
        out += [tuple(sorted(p)) for p in pairs if p[0] != p[1] and min(p) * count + max(p) in known]
    return np.array(sorted(set(out)), dtype=np.int64).reshape(-1, 2)


@pytest.mark.parametrize("name, grid", [("box", morph.Grid(7, 16, 2)), ("box", morph.Grid(32, 64, 8)),
                                        ("cone", morph.Grid(16, 32, 4)), ("fandisk", morph.Grid(32, 64, 8))])
def test_feature_paths_are_those_of_every_point_against_every_segment(name, grid, shared_mesh):
    if name == "fandisk":
        mesh = morph.io.load_mesh(shared_mesh("fandisk.obj"))
        sampling = morph.sample(mesh, morph.fit_axis(mesh), grid, features=True)
    else:
        shape = getattr(shapes, name)()
        sampling = morph.sample(shape.mesh, shape.axis, grid, features=True)
    edges = np.concatenate([grid_edges(grid), diagonal_edges(grid, sampling.adjustment.diagonals)])
    moved = np.flatnonzero(sampling.moved)
    tol = 1e-7 * float(np.linalg.norm(np.ptp(sampling.vertices, axis=0)))
    paths = sampled_feature_paths(sampling.vertices, moved, sampling.features, edges, tol)
    assert len(paths) >= len(moved) - 2 * len(sampling.features.chains)  # the chains' paths are there
    np.testing.assert_array_equal(paths, _paths_every_point_against_every_segment(
        sampling.vertices, moved, sampling.features, edges, tol))
    # Vertices on no chain (the grid's others) make no path.
    assert len(sampled_feature_paths(sampling.vertices, np.flatnonzero(~sampling.moved)[:50], sampling.features,
                                     edges, tol)) == 0


def test_sampling_diagonals_are_its_own_not_the_common_split(tilted_cube_sampling, cube_cone):
    model = sampling_model(tilted_cube_sampling, viewer.WIREFRAME)
    assert len(model.diagonals) == np.count_nonzero(tilted_cube_sampling.adjustment.diagonals) > 0
    # after the common topology every quad has a split, but only adjustment's diagonals are drawn
    assert np.all(cube_cone.source.diagonals > 0)
    a, b = cube_cone.source.adjustment.diagonals, cube_cone.target.adjustment.diagonals
    centred = np.count_nonzero((a > 0) & (b > 0) & (a != b))
    drawn = viewer.morph_model(cube_cone, viewer.WIREFRAME).diagonals
    assert len(drawn) == np.count_nonzero((a > 0) | (b > 0)) - centred + 4 * centred  # spokes where they differ


# -- PNG --------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(7, 5), (7, 5, 3), (7, 5, 4), (1, 1, 3)])
def test_png_round_trip(tmp_path, shape):
    image = np.random.default_rng(1).integers(0, 256, size=shape, dtype=np.uint8)
    path = viewer.write_png(tmp_path / "a.png", image)
    from PIL import Image

    np.testing.assert_array_equal(np.asarray(Image.open(path)), image)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]  # no temporary file left


# -- the renderer's data ---------------------------------------------------------------------


def _cube_view(make_renderer, samples):
    r = make_renderer(256, 192, samples)
    cube = trimesh.creation.box((2.0, 2.0, 2.0))
    camera = viewer.Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_y=30.0)
    style = viewer.Style(background=(0.2, 0.4, 0.6))
    color, depth = r.render(cube, camera, style)
    return r, color, depth, style


def test_cube_depth_coverage_and_background(make_renderer):
    r, color, depth, style = _cube_view(make_renderer, samples=0)
    assert color.shape == (192, 256, 3) and color.dtype == np.uint8
    assert depth.shape == (192, 256) and depth.dtype == np.float32
    centre = depth[CENTRE_PIXEL]
    assert abs(centre - 4.0) < 1e-3  # the front face is 4 from the eye
    drawn = np.isfinite(depth)
    assert np.all(np.abs(depth[drawn] - 4.0) < 1e-3)  # only the front face shows, all of it at 4
    # its projection: half-side 1 at distance 4 over tan(15 degrees), in pixels of the height
    side = 192 * (1.0 / 4.0) / np.tan(np.radians(15.0))
    predicted = side * side / (256 * 192)
    assert abs(drawn.mean() / predicted - 1.0) < 0.01
    background = ~drawn
    assert np.all(color[background] == style.background_u8)  # exactly the background colour
    assert not np.any(np.all(color[drawn] == style.background_u8, axis=1))
    assert np.all(np.isinf(depth[background]))


def test_cube_with_msaa_keeps_depth_and_background(make_renderer):
    r, color, depth, style = _cube_view(make_renderer, samples=4)
    centre = depth[CENTRE_PIXEL]
    assert abs(centre - 4.0) < 1e-3
    corner = (slice(0, 10), slice(0, 10))
    assert np.all(color[corner] == style.background_u8) and np.all(np.isinf(depth[corner]))
    side = 192 * 0.25 / np.tan(np.radians(15.0))
    assert abs(np.isfinite(depth).mean() / (side * side / (256 * 192)) - 1.0) < 0.01


def test_gl_errors_raise(make_renderer):
    r = make_renderer(8, 8)
    with r._current():
        r.ctx.enable_direct(0x1234)  # not a capability: GL_INVALID_ENUM
    with pytest.raises(viewer.GLError, match="GL_INVALID_ENUM"):
        r.check("enabling a bad capability")


def test_renderer_life_cycle(egl):
    with pytest.raises(ValueError, match="samples"):
        viewer.Renderer(8, 8, samples=64)
    with pytest.raises(ValueError, match="backend"):
        viewer.Renderer(8, 8, backend="x11-please")
    with viewer.Renderer(8, 8, samples=0) as r:
        pass
    r.release()  # twice is fine
    with pytest.raises(RuntimeError, match="released"):
        r.render((np.eye(3), [[0, 1, 2]]), viewer.Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0)))


def _morph_at(m, t):
    """The Model of morph ``m`` (its creases, its overlays) with the in-between at t as vertices."""
    return dataclasses.replace(viewer.model.morph_model(m), vertices=m.vertices(t))


def test_scene_updates_positions_only(make_renderer, cube_cone):
    r = make_renderer(64, 48)
    camera = viewer.sequence_camera(cube_cone, [0.0, 1.0], (64, 48))
    scene = r.upload(cube_cone)
    first = r.render_color(scene, camera)
    scene.set_vertices(cube_cone.vertices(1.0))
    last = r.render_color(scene, camera)
    np.testing.assert_array_equal(last, r.render_color(_morph_at(cube_cone, 1.0), camera))
    assert np.any(first != last)
    with pytest.raises(ValueError, match="vertices must be"):
        scene.set_vertices(np.zeros((3, 3)))


@pytest.mark.parametrize("samples", [0, 4])
def test_drawing_only_where_the_scene_can_reach_changes_no_pixel(make_renderer, cube_cone, samples, monkeypatch):
    """The renderer clears, draws and resolves only the rectangle the scene's box projects to
    (grown by its lines' reach): every colour and depth pixel is as drawing the whole image
    gives, frame after frame, with the object moving across the image (what a frame leaves
    behind is cleared), its axis, frames, wireframe and points overlaid, and colour-only
    frames between full ones."""
    style = viewer.Style(axis=True, frames=True, wireframe=True, points=True)
    cameras = [viewer.Camera.look_at(eye, (0.0, 0.0, 0.0), fov_y=40.0)
               for eye in ((3.0, -5.0, 1.0), (-1.0, -4.0, 2.5), (0.5, -2.5, 0.4), (6.0, -9.0, 3.0))]
    cameras.append(viewer.Camera.look_at((0.0, -6.0, 0.0), (4.0, 0.0, 0.0), fov_y=30.0))  # the object off the image

    def frames(r):
        scene = r.upload(cube_cone, style)
        out, regions = [], []
        for k, camera in enumerate(cameras):
            scene.set_vertices(cube_cone.vertices(k / (len(cameras) - 1)))
            out.append(r.render(scene, camera) if k % 2 == 0 else (r.render_color(scene, camera),))
            regions.append(r._drawn)
        return out, regions

    limited, regions = frames(make_renderer(96, 72, samples))
    whole = (0, 0, 96, 72)
    assert any(0 < w * h < 0.5 * 96 * 72 for _, _, w, h in regions)  # some frames are drawn in part
    assert regions[-1][2] * regions[-1][3] == 0  # nothing to draw in the last
    monkeypatch.setattr(viewer.Renderer, "_region", lambda self, *args: whole)
    reference, _ = frames(make_renderer(96, 72, samples))
    for got, want in zip(limited, reference):
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)


# -- goldens ------------------------------------------------------------------------------------

GOLDEN_SIZE = (192, 144)
GOLDEN_CAMERA = viewer.Camera.look_at((1.6, -6.4, 1.4), (0.0, 0.0, 0.0), fov_y=30.0)


def test_golden_shaded(make_renderer):
    r = make_renderer(*GOLDEN_SIZE)
    cube = trimesh.creation.box((1.6, 1.6, 1.6))
    cube.apply_translation((-1.0, 0.0, 0.0))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.9)
    ball.apply_translation((1.1, 0.0, 0.0))
    styles = [viewer.Style(), viewer.Style(shading="smooth", color=(0.9, 0.6, 0.3))]
    color, _ = r.render([cube, ball], GOLDEN_CAMERA, styles)
    testing.assert_matches_golden(color, GOLDENS / "shaded.png")


def test_golden_wireframe_with_diagonals(make_renderer, tilted_cube_sampling):
    r = make_renderer(*GOLDEN_SIZE)
    color, _ = r.render(tilted_cube_sampling, GOLDEN_CAMERA, viewer.Style(wireframe=True))
    testing.assert_matches_golden(color, GOLDENS / "wireframe.png")


def test_golden_features(make_renderer, tilted_cube_sampling):
    r = make_renderer(*GOLDEN_SIZE)
    color, _ = r.render(tilted_cube_sampling, GOLDEN_CAMERA, viewer.WIREFRAME)
    testing.assert_matches_golden(color, GOLDENS / "features.png")


def test_golden_axis_with_frames(make_renderer):
    r = make_renderer(*GOLDEN_SIZE)
    fish = shapes.fish()
    sampling = morph.sample(fish.mesh, fish.axis, morph.Grid(9, 16, 2))
    camera = viewer.Camera.fit(sampling.to_trimesh().bounds, (0.2, 1.0, -0.4), aspect=GOLDEN_SIZE[0] / GOLDEN_SIZE[1])
    style = viewer.Style(axis=True, frame_size=0.06, color=(0.86, 0.88, 0.92))
    color, _ = r.render(sampling, camera, style)
    testing.assert_matches_golden(color, GOLDENS / "axis.png")


def _sheet():
    cells = []
    for k, c in enumerate([(230, 80, 60), (60, 160, 90), (60, 100, 220), (240, 200, 40)]):
        cell = np.full((40, 56, 3), 250, np.uint8)
        cell[6 + 2 * k:34, 8:48] = c
        cells.append(cell)
    return viewer.contact_sheet(cells, 3, labels=[f"t = {t:.2f}" for t in (0, 1 / 3, 2 / 3, 1)], title="sheet")


@pytest.mark.parametrize("count", range(1, 31))
def test_sheet_columns_fill_the_last_row_at_least_half(count):
    columns = sheet_columns(count, 16 / 9)
    rows = -(-count // columns)
    assert 1 <= columns <= min(6, count)
    assert rows == 1 or 2 * (count - (rows - 1) * columns) >= columns


def test_sheet_columns_lay_frames_out_nearest_a_screen():
    assert sheet_columns(9, 16 / 9) == 3  # 3 x 3, not 6 and 3
    assert sheet_columns(11, 16 / 9) == 4  # 4, 4 and 3
    assert sheet_columns(4, 1.0) == 2  # square cells: 2 x 2
    assert sheet_columns(40, 16 / 9, most=6) == 6
    with pytest.raises(ValueError, match="count"):
        sheet_columns(0, 1.0)
    with pytest.raises(ValueError, match="cell_aspect"):
        sheet_columns(3, 0.0)


def test_contact_sheet_auto_columns():
    cells = [np.full((18, 32, 3), 30 * k, np.uint8) for k in range(9)]
    sheet = viewer.contact_sheet(cells, "auto", pad=0)
    assert sheet.shape == (3 * 18, 3 * 32, 3)
    with pytest.raises(ValueError, match="columns"):
        viewer.contact_sheet(cells, "many")


def test_golden_contact_sheet():
    sheet = _sheet()
    assert sheet.shape == (2 * 40 + 3 * 8 + 2 * (11 + 4) + 11 + 8, 3 * 56 + 4 * 8, 3)
    testing.assert_matches_golden(sheet, GOLDENS / "contact_sheet.png")


# -- the harness ------------------------------------------------------------------------------


def test_compare_in_plain_units():
    a = np.zeros((10, 10, 3), np.uint8)
    b = a.copy()
    b[0, 0] = (10, 0, 0)
    b[1, 1] = (0, 2, 0)
    d = testing.compare(b, a, atol=3)
    assert (d.max_channel, d.fraction_over, d.atol) == (10, 0.01, 3)
    expected_mean = 12 / 300
    assert np.isclose(d.mean, expected_mean)
    assert d.within(0.01) and not d.within(0.005)
    with pytest.raises(ValueError, match="golden is"):
        testing.compare(a, a[:5])


def test_a_changed_image_fails_and_leaves_actual_and_diff(tmp_path, monkeypatch):
    monkeypatch.setattr(testing, "_update_goldens", False)  # the harness itself, even under --update-golden
    golden = GOLDENS / "contact_sheet.png"
    if not golden.exists():
        pytest.fail(f"{golden} is missing: run pytest --update-golden")
    changed = _sheet()
    changed[20:30, 20:30] = (255, 0, 255)
    out = tmp_path / "out"
    with pytest.raises(AssertionError, match="differs from golden") as info:
        testing.assert_matches_golden(changed, golden, out_dir=out)
    message = str(info.value)
    for name in ("contact_sheet.actual.png", "contact_sheet.diff.png"):
        assert str(out / name) in message and (out / name).exists()
    np.testing.assert_array_equal(viewer.read_png(out / "contact_sheet.actual.png"), changed)
    testing.assert_matches_golden(_sheet(), golden, out_dir=out)  # the unchanged one passes


def test_a_missing_golden_fails_and_writes_nothing_beside_it(tmp_path, monkeypatch):
    monkeypatch.setattr(testing, "_update_goldens", False)
    goldens = tmp_path / "goldens"
    goldens.mkdir()
    with pytest.raises(AssertionError, match="missing.*--update-golden") as info:
        testing.assert_matches_golden(_sheet(), goldens / "new.png")
    assert list(goldens.iterdir()) == []
    actual = pathlib.Path(str(info.value).split("the actual image is ")[1].split(". ")[0])
    assert actual.exists() and actual.parent != goldens


# -- sequences, gallery, demo -----------------------------------------------------------------


def test_the_sequence_camera_frames_every_vertex_of_every_in_between(cube_cone):
    times = np.linspace(0.0, 1.0, 7)
    size = (160, 90)
    camera = viewer.sequence_camera(cube_cone, times, size)
    points = cube_cone.vertices(times).reshape(-1, 3)
    eye = camera.view_matrix() @ np.c_[points, np.ones(len(points))].T
    ndc = (camera.projection_matrix(size[0] / size[1], camera.near, camera.far) @ eye)
    ndc = ndc[:3] / ndc[3]
    assert np.all(np.abs(ndc) <= 1.0)
    assert abs(np.abs(ndc[:2]).max() - 1.0 / viewer.constants.FIT_MARGIN) <= 1e-9  # tight
    box = viewer.Camera.fit(viewer.sequence_bounds(cube_cone, times), viewer.constants.DEFAULT_VIEW,
                            aspect=size[0] / size[1])
    assert np.linalg.norm(np.subtract(camera.target, camera.eye)) < np.linalg.norm(np.subtract(box.target, box.eye))


def test_render_sequence_writes_frames_with_one_camera(egl, tmp_path, cube_cone, capsys):
    times = [0.0, 0.3, 0.6, 1.0]
    size = (64, 48)
    paths = viewer.render_sequence(cube_cone, times, tmp_path, size=size, samples=0, progress=False, chunk=3)
    assert [p.name for p in paths] == [f"frame_{i:04d}.png" for i in range(4)]
    assert sorted(p.name for p in tmp_path.iterdir()) == [p.name for p in paths]  # no temporary files
    assert capsys.readouterr().err == ""
    camera = viewer.sequence_camera(cube_cone, times, size)
    frames = [viewer.read_png(p) for p in paths]
    with viewer.Renderer(*size, samples=0) as r:
        for t, frame in zip(times, frames):
            np.testing.assert_array_equal(frame, r.render_color(_morph_at(cube_cone, t), camera))
    assert np.any(frames[0] != frames[-1])


def test_render_sequence_progress_bar_and_bad_times(egl, tmp_path, cube_cone, capsys):
    viewer.render_sequence(cube_cone, [0.0, 1.0], tmp_path, size=(32, 24), samples=0, progress=True)
    assert "2/2" in capsys.readouterr().err
    with pytest.raises(morph.InputError):
        viewer.render_sequence(cube_cone, [0.5, 2.0], tmp_path, size=(32, 24), progress=False)


def test_render_sequence_with_overlays_and_msaa(egl, tmp_path, cube_cone):
    style = viewer.WIREFRAME.replace(axis=True, shading="smooth")
    paths = viewer.render_sequence(cube_cone, [0.0, 0.5], tmp_path, size=(48, 32), samples=4, style=style,
                                   progress=False)
    assert all(viewer.read_png(p).shape == (32, 48, 3) for p in paths)


def test_gallery_writes_every_figure(egl, tmp_path):
    paths = viewer.gallery(tmp_path, size=(48, 36), samples=0)
    assert [p.name for p in paths] == [f"figure_{n:02d}.png" for n in sorted(viewer.FIGURES)]
    for path in paths:
        number = int(path.stem.split("_")[1])
        columns = COLUMNS[number]
        assert viewer.read_png(path).shape[1] == columns * 48 + (columns + 1) * 8
    with pytest.raises(ValueError, match="no figure"):
        viewer.gallery(tmp_path, figures=[4])


def test_demo_render_writes_frames_sheet_and_video(egl, tmp_path, cube_cone):
    out = viewer.demo_render(cube_cone, tmp_path, size=(48, 32), frames=3, samples=0, progress=False)
    assert [p.name for p in out.frames] == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    assert out.contact_sheet.exists() and out.video.exists() and out.video.stat().st_size > 0
    import importlib.util

    assert out.video.suffix == (".mp4" if importlib.util.find_spec("imageio_ffmpeg") else ".gif")


VIDEO_IN_ONE_PROCESS = """
import os, sys
import numpy as np
import viewer
if sys.argv[2] == "one core":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
rng = np.random.default_rng(1)
frames = [np.clip(rng.normal(128, 40, (120, 160, 3)) + 4 * k, 0, 255).astype(np.uint8) for k in range(24)]
viewer.write_video(frames, sys.argv[1], fps=24)
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two cores to hold one process to one")
def test_a_video_is_the_same_bytes_on_one_core_as_on_all(tmp_path):
    """A batch worker is held to its share of the cores; x264 splits its work by its thread
    count, so the video must not take that count from the cores it sees."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("imageio_ffmpeg") is None:
        pytest.skip("imageio-ffmpeg is not installed: videos are GIFs")
    paths = [tmp_path / "one.mp4", tmp_path / "all.mp4"]
    for path, cores in zip(paths, ("one core", "all cores")):
        subprocess.run([sys.executable, "-c", VIDEO_IN_ONE_PROCESS, str(path), cores], check=True)
    assert paths[0].stat().st_size > 0 and paths[0].read_bytes() == paths[1].read_bytes()


def test_write_video_falls_back_to_gif(tmp_path, monkeypatch):
    frames = [np.full((20, 30, 3), 40 * k, np.uint8) for k in range(3)]
    monkeypatch.setattr(viewer.video, "_ffmpeg", lambda: None)
    with pytest.warns(RuntimeWarning, match="GIF"):
        path = viewer.write_video(frames, tmp_path / "clip.mp4", fps=5)
    assert path == tmp_path / "clip.gif" and path.exists()
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 3
    with pytest.raises(ValueError, match="same size"):
        viewer.write_video([frames[0], np.zeros((10, 10, 3), np.uint8)], tmp_path / "bad.gif")


def test_flow_morph_picture_shows_both_samplings_of_meshes_a_user_brings(egl, tmp_path):
    from viewer.figures import flow_morph_picture

    path = flow_morph_picture(shapes.elbow().mesh, shapes.mushroom().mesh, tmp_path / "elbow_mushroom.png",
                              grid=morph.Grid(16, 32, 4), size=(48, 36), samples=0)
    image = viewer.read_png(path)
    assert image.shape[1] == 5 * 48 + 6 * 8
    assert image[..., :3].std() > 10  # shaded objects on the background, not an empty sheet


def test_registration_picture_shows_the_morph_without_and_with_registration(egl, tmp_path):
    from viewer.figures import registration_picture

    a, b = shapes.quadruped(), shapes.quadruped(fore=14)
    path = registration_picture(a.mesh, b.mesh, tmp_path / "quadrupeds.png", grid=morph.Grid(16, 32, 4),
                                size=(48, 36), samples=0, axes=(a.axis, b.axis))
    image = viewer.read_png(path)
    assert image.shape[1] == 5 * 48 + 6 * 8
    assert image[..., :3].std() > 10  # shaded objects on the background, not an empty sheet
