"""Surface attributes through the morph: vertex colours, textures and UVs (morph.attributes)."""

import shutil
from dataclasses import replace

import numpy as np
import pytest
import trimesh

import morph
from morph.attributes import GREY, carried_pair, lookup
from morph.edges import unique_edges
from morph.errors import InputError
from morph.io import load_mesh
from morph.topology import common_topology

pytestmark = pytest.mark.filterwarnings("ignore::morph.SamplingWarning")

GRID = morph.Grid(7, 16, 3)
#: One step of an 8-bit colour channel, and a little for float rounding.
STEP = 1.0 / 255.0 + 1e-9


def colour_of(points):
    """``(N, 4)`` RGBA: an affine function of position (so barycentric interpolation is exact)."""
    p = np.asarray(points, dtype=np.float64)
    rgb = np.clip(0.5 + 0.45 * p / np.array([1.0, 1.0, 2.0]), 0.0, 1.0)
    return np.concatenate([rgb, np.ones((len(p), 1))], axis=1)


def ellipsoid():
    """A closed ellipsoid, long along z (so its default axis is z)."""
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.apply_scale((1.0, 1.0, 2.0))
    return mesh


def coloured(mesh):
    mesh = mesh.copy()
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.round(colour_of(mesh.vertices) * 255).astype(np.uint8))
    return mesh


def hits(sampling):
    return (np.asarray(sampling.face_index) >= 0) & ~np.asarray(sampling.filled)


def test_per_vertex_colours_are_carried_to_the_sampled_points():
    source, target = coloured(ellipsoid()), ellipsoid()
    target.apply_translation((0.3, 0.0, 0.0))
    m = morph.Morph(source, target, grid=GRID, attributes=True)
    colors = m.colors(0.0)
    assert colors.shape == (len(m.source.vertices), 4) and colors.dtype == np.float64
    np.testing.assert_allclose(colors, colour_of(m.source.vertices), atol=STEP)
    # The target has no colours: grey, and no UVs on either.
    np.testing.assert_array_equal(m.colors(1.0), np.tile(GREY, (len(m.target.vertices), 1)))
    assert m.uvs == (None, None)


@pytest.mark.parametrize("ext", ["ply", "obj"])
def test_vertex_colours_of_a_file_come_through_the_loader(tmp_path, ext):
    path = tmp_path / f"coloured.{ext}"
    coloured(ellipsoid()).export(path)
    loaded = load_mesh(str(path))
    assert "morph_corner_color" in loaded.metadata
    m = morph.Morph(str(path), ellipsoid(), grid=GRID, attributes=True)
    np.testing.assert_allclose(m.colors(0.0), colour_of(m.source.vertices), atol=STEP)


def test_colours_are_linear_in_time():
    moved = ellipsoid()
    moved.apply_translation((0.0, 0.5, 0.0))
    source, target = coloured(ellipsoid()), coloured(moved)  # other colours at the same grid vertices
    m = morph.Morph(source, target, grid=GRID, attributes=True)
    times = np.array([0.0, 0.25, 0.5, 1.0])
    many = m.colors(times)
    assert many.shape == (4, len(m.source.vertices), 4)
    first, last = m.colors(0.0), m.colors(1.0)
    assert np.abs(first - last).max() > 0.05
    for t, c in zip(times, many):
        np.testing.assert_allclose(c, (1.0 - t) * first + t * last, atol=1e-12)
    np.testing.assert_allclose(last, colour_of(m.target.vertices), atol=STEP)


def test_without_attributes_nothing_is_carried():
    plain = morph.Morph(ellipsoid(), ellipsoid(), grid=GRID)
    with pytest.raises(InputError, match="attributes=True"):
        plain.colors(0.0)
    with pytest.raises(InputError, match="attributes=True"):
        plain.uvs  # noqa: B018
    grey = morph.Morph(ellipsoid(), ellipsoid(), grid=GRID, attributes=True)
    np.testing.assert_array_equal(grey.colors([0.0, 0.7]), np.tile(GREY, (2, len(grey.source.vertices), 1)))
    with pytest.raises(InputError, match="outside"):
        grey.colors(1.5)


def test_filled_vertices_take_their_grid_neighbours_mean():
    mesh = coloured(ellipsoid())
    top = mesh.triangles_center[:, 2] > 1.6
    mesh.update_faces(~top)
    mesh.remove_unreferenced_vertices()
    m = morph.Morph(mesh, ellipsoid(), grid=GRID, attributes=True, on_miss="fill")
    filled = np.flatnonzero(m.source.filled)
    assert len(filled) > 0
    colors = m.colors(0.0)
    edges = unique_edges(GRID.faces)[0]
    for v in filled:
        neighbours = np.concatenate([edges[edges[:, 0] == v, 1], edges[edges[:, 1] == v, 0]])
        np.testing.assert_allclose(colors[v], colors[neighbours].mean(axis=0), atol=1e-9)
    hit = hits(m.source)
    np.testing.assert_allclose(colors[hit], colour_of(m.source.vertices[hit]), atol=STEP)


def test_centre_vertices_follow_their_positions():
    sampling = morph.sample(coloured(ellipsoid()), grid=GRID, features=False)
    a, b = np.zeros(GRID.quad_count, np.int8), np.zeros(GRID.quad_count, np.int8)
    a[[3, 40]], b[[3, 40]] = 1, 2  # two diagonals that differ: a centre vertex each
    source, target = replace(sampling, diagonals=a), replace(sampling, diagonals=b)
    common, _ = common_topology(source, target)
    carried, _ = carried_pair(source, target)
    assert len(carried.colors) == len(common.vertices) == GRID.vertex_count + 2
    # The colour is affine in position and a centre is the midpoint of its own diagonal.
    np.testing.assert_allclose(carried.colors, colour_of(common.vertices), atol=STEP)


W = 64


def uv_texture():
    """``(W, W, 4) uint8``: red is u and green is v at each texel's centre (row 0 is v = 1)."""
    centre = (np.arange(W) + 0.5) / W
    image = np.full((W, W, 4), 255, np.uint8)
    image[..., 0] = np.round(255 * centre)[None, :]
    image[..., 1] = np.round(255 * centre[::-1])[:, None]
    image[..., 2] = 40
    return image


def textured_obj(shared_mesh, folder):
    """A copy of spot.obj in ``folder`` with an .mtl whose map_Kd is :func:`uv_texture`."""
    from PIL import Image

    Image.fromarray(uv_texture()).save(folder / "uv.png")
    (folder / "spot.mtl").write_text("newmtl uv\nKd 1 1 1\nmap_Kd uv.png\n")
    path = folder / "spot.obj"
    path.write_text("mtllib spot.mtl\nusemtl uv\n" + shared_mesh("spot.obj").read_text())
    return path


def test_lookup_reads_texel_centres():
    texture = uv_texture()
    uv = np.array([[0.5 / W, 1 - 0.5 / W], [0.3, 0.7], [1.0, 0.0]])
    np.testing.assert_allclose(lookup(texture, uv)[:, :2], [[0.5 / W, 1 - 0.5 / W], [0.3, 0.7],
                                                            [1 - 0.5 / W, 0.5 / W]], atol=STEP)


def assert_keeps_its_texture(colors, uvs, sampling):
    hit = hits(sampling)
    assert hit.mean() > 0.9
    np.testing.assert_allclose(colors[hit], lookup(uv_texture(), uvs[hit]), atol=1e-12)
    # The true texture coordinates of each hit: its barycentric weights on the corner UVs.
    corner_uv = sampling.mesh.metadata["morph_corner_uv"]
    true_uv = np.einsum("vc,vck->vk", sampling.barycentric[hit], corner_uv[sampling.face_index[hit]])
    np.testing.assert_allclose(uvs[hit], true_uv, atol=1e-9)
    # Red and green decode u and v: equal to the true UV within one texel.
    assert np.abs(colors[hit, :2] - true_uv).max() <= 1.0 / W
    assert colors[hit, 0].std() > 0.1 and colors[hit, 1].std() > 0.1


def test_a_textured_input_keeps_its_look_at_both_ends(shared_mesh, tmp_path):
    from PIL import Image

    path = textured_obj(shared_mesh, tmp_path)
    mesh = trimesh.load(shared_mesh("spot.obj"), process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=mesh.visual.uv, image=Image.fromarray(uv_texture()))
    m = morph.Morph(str(path), mesh, grid=morph.Grid(10, 24, 3), attributes=True)
    assert [a.kind for a in m._carried()] == ["texture", "texture"]
    source_uv, target_uv = m.uvs
    assert source_uv.shape == target_uv.shape == (len(m.source.vertices), 2)
    assert_keeps_its_texture(m.colors(0.0), source_uv, m.source)
    assert_keeps_its_texture(m.colors(1.0), target_uv, m.target)


def test_an_obj_texture_is_read_only_when_asked(shared_mesh, tmp_path):
    path = textured_obj(shared_mesh, tmp_path)
    (tmp_path / "uv.png").write_bytes(b"not an image")
    m = morph.Morph(str(path), str(path), grid=GRID, attributes=True)  # unreadable: no texture, UVs kept
    assert m._carried()[0].kind == "none" and m.uvs[0] is not None
    shutil.rmtree(tmp_path)
    assert morph.Morph(ellipsoid(), ellipsoid(), grid=GRID).attributes is False


def _read_glb(path):
    import pygltflib

    doc = pygltflib.GLTF2.load(str(path))
    blob = doc.binary_blob()

    def array(index):
        accessor = doc.accessors[index]
        view = doc.bufferViews[accessor.bufferView]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[accessor.type]
        dtype = np.uint32 if accessor.componentType == 5125 else np.float32
        data = np.frombuffer(blob, dtype, accessor.count * width, view.byteOffset + (accessor.byteOffset or 0))
        return data.reshape(accessor.count, width) if width > 1 else data

    return doc.meshes[0].primitives[0], array


def test_glb_export_writes_colours_and_uvs(shared_mesh, tmp_path):
    pytest.importorskip("pygltflib")
    path = textured_obj(shared_mesh, tmp_path)
    m = morph.Morph(str(path), coloured(ellipsoid()), grid=GRID, attributes=True)
    out = tmp_path / "morph.glb"
    morph.export(m, out, [0.0, 0.5, 1.0])
    primitive, array = _read_glb(out)
    assert primitive.attributes.COLOR_0 is not None and primitive.attributes.TEXCOORD_0 is not None
    faces = array(primitive.indices).reshape(-1, 3)
    origin = np.full(len(array(primitive.attributes.POSITION)), -1)
    origin[faces.ravel()] = np.asarray(m.faces).ravel()
    color, uv = array(primitive.attributes.COLOR_0), array(primitive.attributes.TEXCOORD_0)
    np.testing.assert_allclose(color, m.colors(0.0)[origin, :3], atol=1e-6)  # the source's colours
    np.testing.assert_allclose(uv, m.uvs[0][origin] * (1, -1) + (0, 1), atol=1e-6)  # glTF's v runs down
    plain = morph.Morph(ellipsoid(), ellipsoid(), grid=GRID, attributes=True)
    morph.export(plain, tmp_path / "plain.glb", [0.0, 1.0])
    primitive, _ = _read_glb(tmp_path / "plain.glb")
    assert primitive.attributes.COLOR_0 is None and primitive.attributes.TEXCOORD_0 is None


@pytest.fixture(scope="module")
def egl():
    import viewer

    ok, reason = viewer.context_available("egl")
    if not ok:
        pytest.skip(f"no EGL context: {reason}")


def red_blue_morph():
    red, blue = ellipsoid(), ellipsoid()
    red.visual = trimesh.visual.ColorVisuals(red, vertex_colors=np.tile([230, 20, 20, 255], (len(red.vertices), 1)))
    blue.visual = trimesh.visual.ColorVisuals(blue, vertex_colors=np.tile([20, 20, 230, 255], (len(blue.vertices), 1)))
    return morph.Morph(red, blue, grid=GRID, attributes=True)


def test_a_coloured_morph_renders_in_its_colours(egl, tmp_path):
    import viewer

    m = red_blue_morph()
    camera = viewer.Camera.fit(m.source.to_trimesh().bounds, (1.0, 1.0, -0.5), aspect=64 / 48)
    with viewer.Renderer(64, 48, samples=0) as renderer:
        color = renderer.render_color(m, camera).astype(int)
        scene = renderer.upload(m)
        scene.set_vertices(m.vertices(1.0))
        scene.set_colors(m.colors(1.0))
        blue = renderer.render_color(scene, camera).astype(int)
        plain = renderer.render_color(m.source, camera).astype(int)
    drawn = np.any(color != color[0, 0], axis=2)
    assert drawn.sum() > 200
    assert np.all(color[drawn, 0] >= color[drawn, 2]) and (color[drawn, 0] - color[drawn, 2]).mean() > 60
    assert (blue[drawn, 2] - blue[drawn, 0]).mean() > 60
    assert np.abs(plain[drawn, 0] - plain[drawn, 2]).mean() < (color[drawn, 0] - color[drawn, 2]).mean() / 2
    frames = viewer.render_sequence(m, [0.0, 1.0], tmp_path, size=(64, 48), samples=0, progress=False, camera=camera)
    first, last = (viewer.read_png(p).astype(int) for p in frames)
    np.testing.assert_array_equal(first, color)
    np.testing.assert_allclose(last, blue, atol=2)


@pytest.mark.parametrize("flag", [True, False])
def test_morph_run_attributes_writes_the_colours(tmp_path, flag):
    pytest.importorskip("pygltflib")
    from morph.cli import main

    source, target = tmp_path / "a.ply", tmp_path / "b.ply"
    coloured(ellipsoid()).export(source)
    ellipsoid().export(target)
    out = tmp_path / "out"
    args = ["run", str(source), str(target), "--sections", "7", "--angles", "16", "--cap-rings", "3", "--frames", "3",
            "--format", "none", "--animation", str(out / "m.glb"), "--out", str(out), "--quiet"]
    assert main(args + (["--attributes"] if flag else [])) == 0
    primitive, array = _read_glb(out / "m.glb")
    assert (primitive.attributes.COLOR_0 is not None) == flag
    if flag:
        assert array(primitive.attributes.COLOR_0).std(axis=0).min() > 0.05  # coloured by position, not grey


def test_usd_export_writes_display_colour_and_st(shared_mesh, tmp_path):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    m = morph.Morph(str(textured_obj(shared_mesh, tmp_path)), coloured(ellipsoid()), grid=GRID, attributes=True)
    morph.export(m, tmp_path / "morph.usda", [0.0, 1.0])
    stage = Usd.Stage.Open(str(tmp_path / "morph.usda"))
    api = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Morph/Mesh"))
    # The two objects' colours differ, so displayColor is sampled at every frame.
    display = api.GetPrimvar("displayColor")
    assert display.GetAttr().GetTimeSamples() == [0.0, 1.0]
    for k, t in enumerate([0.0, 1.0]):
        np.testing.assert_allclose(np.array(display.Get(k)), m.colors(t)[:, :3], atol=1e-6)
    np.testing.assert_allclose(np.array(api.GetPrimvar("st").Get()), m.uvs[0], atol=1e-6)
