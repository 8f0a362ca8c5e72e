"""Tests of morph.export: every format read back and compared with Morph.vertices, the
glTF animation's weights, the validator and Blender where present, streaming, errors and
the command line's --animation."""

import importlib
import json
import os
import pathlib
import shutil
import struct
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

import morph
from morph import output, shapes
from morph.cli import main
from morph.errors import InputError
from morph.export import turned_to_y

from conftest import devices

export_module = importlib.import_module("morph.export")
ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Where .ci/run installs the Khronos glTF-Validator (npm install --prefix .ci gltf-validator).
VALIDATOR = ROOT / ".ci" / "node_modules" / "gltf-validator"
TIMES = np.linspace(0.0, 1.0, 6)
FPS = 24


def needs(ext):
    """Skip unless the optional package that writes ``ext`` is installed."""
    module = export_module.FORMATS[f".{ext}"][1]
    if module is not None:
        pytest.importorskip(module)


@pytest.fixture(scope="module", params=devices())
def m(request):
    """The paper's cube into its cone on a small grid (162 vertices), on every device."""
    cube, cone = shapes.box(), shapes.cone()
    return morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=morph.Grid(6, 16, 2), device=request.param)


def float32_close(actual, expected):
    """Equal to float32 rounding: a few ulps of the largest coordinate."""
    scale = float(np.abs(expected).max())
    np.testing.assert_allclose(actual, expected, rtol=0, atol=4 * np.finfo(np.float32).eps * scale)


class Gltf:
    """A glTF file read back with pygltflib: accessors as numpy arrays."""

    def __init__(self, path):
        import pygltflib

        self.doc = pygltflib.GLTF2.load(str(path))
        if str(path).endswith(".glb"):
            self.blob = self.doc.binary_blob()
        else:
            self.blob = (pathlib.Path(path).parent / self.doc.buffers[0].uri).read_bytes()
        assert len(self.blob) == self.doc.buffers[0].byteLength
        self.primitive = self.doc.meshes[0].primitives[0]

    def array(self, index):
        accessor = self.doc.accessors[index]
        view = self.doc.bufferViews[accessor.bufferView]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[accessor.type]
        dtype = np.uint32 if accessor.componentType == 5125 else np.float32
        assert view.byteLength == accessor.count * width * 4
        data = np.frombuffer(self.blob, dtype, accessor.count * width, view.byteOffset + (accessor.byteOffset or 0))
        return data.reshape(accessor.count, width) if width > 1 else data

    def faces(self):
        return self.array(self.primitive.indices).reshape(-1, 3)

    def target(self, k, name="POSITION"):
        return self.array(self.primitive.targets[k][name])

    def animation(self):
        sampler = self.doc.animations[0].samplers[0]
        seconds = self.array(sampler.input)
        return seconds, self.array(sampler.output).reshape(len(seconds), -1), sampler.interpolation


def origin_of(faces, glb_faces, count):
    """Each split vertex's morph vertex, from the corners of the same triangles (the glTF
    keeps m.faces' order); asserts that a split vertex comes from one morph vertex only."""
    origin = np.full(count, -1)
    origin[glb_faces.ravel()] = faces.ravel()
    assert np.all(origin >= 0)
    np.testing.assert_array_equal(origin[glb_faces], faces)
    return origin


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_gltf_base_plus_each_target_is_its_frame(m, tmp_path, ext):
    needs("glb")
    path = morph.export(m, tmp_path / f"morph.{ext}", TIMES, fps=FPS)
    assert path == str(tmp_path / f"morph.{ext}")
    g = Gltf(path)
    glb_faces = g.faces()
    base = g.array(g.primitive.attributes.POSITION)
    origin = origin_of(np.asarray(m.faces), glb_faces, len(base))
    assert len(g.primitive.targets) == len(TIMES)
    for k, t in enumerate(TIMES):
        float32_close(base + g.target(k), turned_to_y(m.vertices(t), "z")[origin])
    assert np.all(g.target(0) == 0.0)  # the base is the first frame
    # min and max of every position accessor are those of its data.
    for index in [g.primitive.attributes.POSITION] + [t["POSITION"] for t in g.primitive.targets]:
        values, accessor = g.array(index), g.doc.accessors[index]
        assert accessor.min == values.min(axis=0).tolist() and accessor.max == values.max(axis=0).tolist()
    mesh = g.doc.meshes[0]
    assert mesh.extras["targetNames"] == [f"frame_{k:04d}" for k in range(len(TIMES))]
    assert mesh.extras["times"] == TIMES.tolist()
    assert mesh.weights == [1.0] + [0.0] * (len(TIMES) - 1)
    assert g.primitive.attributes.COLOR_0 is None and g.primitive.attributes.TEXCOORD_0 is None
    if ext == "gltf":
        assert g.doc.buffers[0].uri == "morph.bin" and (tmp_path / "morph.bin").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == (["morph.glb"] if ext == "glb" else ["morph.bin", "morph.gltf"])


def test_gltf_weights_are_one_hot_at_the_keys_and_two_at_most_between(m, tmp_path):
    needs("glb")
    g = Gltf(morph.export(m, tmp_path / "morph.glb", TIMES, fps=FPS))
    seconds, weights, interpolation = g.animation()
    assert interpolation == "LINEAR"
    np.testing.assert_array_equal(seconds, np.arange(len(TIMES), dtype=np.float32) / np.float32(FPS))
    np.testing.assert_array_equal(weights, np.eye(len(TIMES)))
    channel = g.doc.animations[0].channels[0]
    assert channel.target.path == "weights" and g.doc.nodes[channel.target.node].mesh == 0
    # Sampled as a player samples it (LINEAR between neighbouring keys).
    sampled = np.linspace(seconds[0], seconds[-1], 97)
    at = np.stack([np.interp(sampled, seconds, weights[:, j]) for j in range(len(TIMES))], axis=1)
    assert np.count_nonzero(at, axis=1).max() <= 2
    np.testing.assert_allclose(at.sum(axis=1), 1.0, atol=1e-6)
    # Midway between two keys, the shape is the mean of theirs.
    base = g.array(g.primitive.attributes.POSITION)
    middle = base + 0.5 * (g.target(2) + g.target(3))
    origin = origin_of(np.asarray(m.faces), g.faces(), len(base))
    float32_close(middle, turned_to_y(0.5 * (m.vertices(TIMES[2]) + m.vertices(TIMES[3])), "z")[origin])


def test_gltf_normals_are_unit_and_keep_the_cube_sharp(m, tmp_path):
    """Vertices are split along sharp edges: at the base (the cube) every corner's normal is
    its face's, which smooth normals (one per morph vertex) are not along the edges; every
    frame's normals are unit and face outwards."""
    needs("glb")
    g = Gltf(morph.export(m, tmp_path / "morph.glb", TIMES, fps=FPS))
    faces = g.faces()
    base_p, base_n = g.array(g.primitive.attributes.POSITION), g.array(g.primitive.attributes.NORMAL)
    # Split along the edges, yet not per face: the cone's side stays smooth.
    assert len(m.source.vertices) < len(base_p) < 2 * len(m.source.vertices) < 3 * len(faces) / 2
    for k in range(len(TIMES)):
        p, n = base_p + g.target(k), base_n + g.target(k, "NORMAL")
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
        face = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
        area = np.linalg.norm(face, axis=1)
        big = area > 1e-6 * area.max()
        face = face[big] / area[big, None]
        dots = np.einsum("fkj,fj->fk", n[faces[big]], face)
        assert dots.min() > 0.0
        if k == 0:
            np.testing.assert_allclose(dots, 1.0, atol=1e-5)
    smooth = export_module._Normals(np.asarray(m.faces), np.asarray(m.faces), len(m.source.vertices))(m.source.vertices)
    assert np.mean(np.abs(smooth).max(axis=1) > 0.999) < 0.9 < np.mean(np.abs(base_n).max(axis=1) > 0.999)


def test_sharp_corners_split_a_cube_into_its_faces_and_not_a_sphere():
    import trimesh

    box = trimesh.creation.box()
    groups, origin = export_module.sharp_corners(box.faces, [box.vertices])
    assert len(origin) == 24  # 8 corners, each on 3 faces
    np.testing.assert_array_equal(origin[groups], box.faces)
    ball = trimesh.creation.icosphere(2)
    groups, origin = export_module.sharp_corners(ball.faces, [ball.vertices])
    np.testing.assert_array_equal(origin, np.arange(len(ball.vertices)))
    np.testing.assert_array_equal(groups, ball.faces)


def test_an_edge_sharp_in_any_frame_is_split():
    """Two triangles flat in one frame and folded by 60 degrees in another."""
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    folded = flat.copy()
    folded[3] = [0.5, 0.5, 0.0] + np.array([0.5, 0.5, 0.0]) * np.cos(np.radians(60)) \
        + np.array([0, 0, np.sqrt(0.5)]) * np.sin(np.radians(60))
    assert len(export_module.sharp_corners(faces, [flat])[1]) == 4
    assert len(export_module.sharp_corners(faces, [folded])[1]) == 6
    groups, origin = export_module.sharp_corners(faces, [flat, folded])
    np.testing.assert_array_equal(origin, [0, 1, 1, 2, 2, 3])
    np.testing.assert_array_equal(origin[groups], faces)
    assert len(export_module.sharp_corners(faces, [flat, folded], angle=75.0)[1]) == 4


def node_validate(path):
    """The Khronos glTF-Validator's issues for ``path``, run with node; skips where absent."""
    if shutil.which("node") is None:
        pytest.skip("node is not installed (the glTF-Validator runs on node)")
    if not VALIDATOR.exists():
        pytest.skip(f"the glTF-Validator is not installed in {VALIDATOR.parent} "
                    "(npm install --prefix .ci gltf-validator --no-save; .ci/run does it)")
    script = """
const fs = require("fs"), path = require("path");
const validator = require(process.argv[1]), file = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
  uri: path.basename(file),
  externalResourceFunction: (uri) =>
    Promise.resolve(new Uint8Array(fs.readFileSync(path.join(path.dirname(file), decodeURIComponent(uri))))),
}).then((report) => console.log(JSON.stringify(report.issues)), (error) => { console.error(error); process.exit(3); });
"""
    proc = subprocess.run(["node", "-e", script, str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_gltf_passes_the_khronos_validator(m, tmp_path, ext):
    needs("glb")
    issues = node_validate(morph.export(m, tmp_path / f"morph.{ext}", TIMES, fps=FPS))
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_the_validator_finds_errors(m, tmp_path):
    """The validator, as run here, does report a broken file: a POSITION max that lies."""
    needs("glb")
    path = morph.export(m, tmp_path / "morph.gltf", TIMES, fps=FPS)
    doc = json.loads(pathlib.Path(path).read_text())
    doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["max"][0] += 1.0
    pathlib.Path(path).write_text(json.dumps(doc))
    assert node_validate(path)["numErrors"] > 0


def test_vertex_attribute_hook_adds_color_and_uv(m, tmp_path, monkeypatch):
    """Where the morph exposes colours and texture coordinates, glTF gets COLOR_0 and
    TEXCOORD_0 (split like the positions), USD displayColor and st."""
    needs("glb")
    count = len(m.source.vertices)
    rng = np.random.default_rng(3)
    color, uv = rng.uniform(size=(count, 3)), rng.uniform(size=(count, 2))
    monkeypatch.setattr(export_module, "_vertex_attributes", lambda morph: {"color": color, "uv": uv})
    g = Gltf(morph.export(m, tmp_path / "morph.glb", TIMES, fps=FPS))
    origin = origin_of(np.asarray(m.faces), g.faces(), len(g.array(g.primitive.attributes.POSITION)))
    np.testing.assert_array_equal(g.array(g.primitive.attributes.COLOR_0), color.astype(np.float32)[origin])
    uv32 = uv.astype(np.float32)
    gltf_uv = np.stack([uv32[:, 0], np.float32(1.0) - uv32[:, 1]], axis=1)  # glTF's v runs down the image
    np.testing.assert_array_equal(g.array(g.primitive.attributes.TEXCOORD_0), gltf_uv[origin])
    if shutil.which("node") and VALIDATOR.exists():
        issues = node_validate(tmp_path / "morph.glb")
        assert issues["numErrors"] == 0, issues["messages"]
    needs("usd")
    from pxr import Usd, UsdGeom

    morph.export(m, tmp_path / "morph.usd", TIMES, fps=FPS)
    stage = Usd.Stage.Open(str(tmp_path / "morph.usd"))
    api = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Morph/Mesh"))
    np.testing.assert_array_equal(np.array(api.GetPrimvar("displayColor").Get()), color.astype(np.float32))
    np.testing.assert_array_equal(np.array(api.GetPrimvar("st").Get()), uv.astype(np.float32))


def test_glb_imports_into_blender(m, tmp_path):
    """Blender's glTF importer makes one shape key a frame and an action that animates them."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("blender is not installed (Debian: apt-get install blender)")
    needs("glb")
    path = morph.export(m, tmp_path / "morph.glb", TIMES, fps=FPS)
    # Blender 3.4's glTF importer (Debian 12) still reads numpy.bool, which numpy 1.24 removed.
    script = f"""
import numpy
if not hasattr(numpy, "bool"):
    numpy.bool = bool
import bpy, json
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath={str(path)!r})
mesh = [o for o in bpy.data.objects if o.type == "MESH"][0]
keys = mesh.data.shape_keys
last = [list(mesh.matrix_world @ p.co) for p in keys.key_blocks[-1].data]
print("RESULT" + json.dumps({{"keys": [k.name for k in keys.key_blocks], "actions": len(bpy.data.actions),
                             "animated": keys.animation_data is not None and keys.animation_data.action is not None,
                             "last": last}}))
"""
    # Blender's own Python takes its standard library from the first python3.x on PATH: keep
    # this interpreter's (a pyenv or a venv) off it, so that Blender finds the system's.
    python = f"python{sys.version_info.major}.{sys.version_info.minor}"
    path = [d for d in os.environ.get("PATH", "").split(os.pathsep)
            if d in ("/usr/bin", "/bin") or not os.path.exists(os.path.join(d, python))]
    proc = subprocess.run([blender, "-b", "--factory-startup", "--python-expr", script], capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PATH": os.pathsep.join(path)})
    if "No module named 'numpy'" in proc.stdout + proc.stderr:
        pytest.skip("Blender's Python has no numpy, which its glTF importer needs (Debian: apt-get install python3-numpy)")
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT")]
    assert lines, proc.stdout[-2000:]
    line = lines[0]
    result = json.loads(line[len("RESULT"):])
    # Blender adds its "Basis" key before the targets.
    assert result["keys"][-len(TIMES):] == [f"frame_{k:04d}" for k in range(len(TIMES))]
    assert result["actions"] >= 1 and result["animated"]
    # Standing: Blender is z-up, like the morph, so the last key in Blender's world is the
    # cone as the morph has it (its apex up), not lying on its side.
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(m.vertices(TIMES[-1])).query(np.asarray(result["last"]))
    assert distance.max() < 1e-5


@pytest.mark.parametrize("ext", ["usd", "usda", "usdc"])
def test_usd_points_are_sampled_at_every_frame(m, tmp_path, ext):
    needs(ext)
    from pxr import Usd, UsdGeom

    path = morph.export(m, tmp_path / f"morph.{ext}", TIMES, fps=FPS)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"morph.{ext}"]
    stage = Usd.Stage.Open(path)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, len(TIMES) - 1)
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert stage.GetDefaultPrim().GetPath() == "/Morph"
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Morph/Mesh"))
    np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()), np.asarray(m.faces).ravel())
    assert set(mesh.GetFaceVertexCountsAttr().Get()) == {3}
    assert mesh.GetPointsAttr().GetTimeSamples() == list(range(len(TIMES)))
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    for k, t in enumerate(TIMES):
        points = np.array(mesh.GetPointsAttr().Get(k))
        expected = m.vertices(t)
        float32_close(points, expected)
        np.testing.assert_array_equal(np.array(mesh.GetExtentAttr().Get(k)), [points.min(axis=0), points.max(axis=0)])
        normals = np.array(mesh.GetNormalsAttr().Get(k))
        assert normals.shape == expected.shape
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    assert list(stage.GetDefaultPrim().GetCustomDataByKey("axismorph:times")) == TIMES.tolist()
    assert not UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").HasAuthoredValue()
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z


@pytest.mark.parametrize("up", ["y", "z", "x", "-z"])
def test_every_format_is_written_standing(m, tmp_path, up):
    """glTF (+y up by its specification) gets the morph's up on +y; USD names it as the stage's
    up axis, turning an up other than y or z onto y by /Morph's transform."""
    needs("glb")
    vertices = m.vertices(TIMES[-1])
    axis = {"x": 0, "y": 1, "z": 2}[up[-1]]
    sign = -1.0 if up.startswith("-") else 1.0
    g = Gltf(morph.export(m, tmp_path / "morph.glb", TIMES, fps=FPS, up=up))
    base = g.array(g.primitive.attributes.POSITION)
    top = base + g.target(len(TIMES) - 1)
    # The height along the morph's up is glTF's y, and the turn is a proper rotation.
    origin = origin_of(np.asarray(m.faces), g.faces(), len(base))
    float32_close(top[:, 1], sign * vertices[origin, axis])
    assert np.isclose(np.linalg.det(turned_to_y(np.eye(3), up)), 1.0)
    needs("usd")
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(morph.export(m, tmp_path / "morph.usda", TIMES, fps=FPS, up=up))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Morph/Mesh"))
    world = np.array(mesh.ComputeLocalToWorldTransform(len(TIMES) - 1))
    points = np.array(mesh.GetPointsAttr().Get(len(TIMES) - 1), dtype=np.float64)
    placed = points @ world[:3, :3] + world[3, :3]
    stage_up = UsdGeom.GetStageUpAxis(stage)
    assert stage_up == (UsdGeom.Tokens.z if up == "z" else UsdGeom.Tokens.y)
    height = placed[:, {"Y": 1, "Z": 2}[str(stage_up)]]
    np.testing.assert_allclose(height, sign * vertices[:, axis], atol=1e-5)


def read_pc2(path):
    data = pathlib.Path(path).read_bytes()
    assert data[:12] == b"POINTCACHE2\0"
    version, points, start, rate, samples = struct.unpack("<iiffi", data[12:32])
    assert version == 1
    return points, start, rate, samples, np.frombuffer(data, "<f4", offset=32).reshape(samples, points, 3)


def test_pc2_header_and_samples(m, tmp_path):
    points, start, rate, samples, frames = read_pc2(morph.export(m, tmp_path / "morph.pc2", TIMES, fps=FPS))
    assert (points, start, rate, samples) == (len(m.source.vertices), 0.0, 1.0, len(TIMES))
    float32_close(frames, m.vertices(TIMES))


@pytest.mark.parametrize("ext", ["glb", "gltf", "pc2", "usd"])
def test_small_chunks_write_the_same_file(m, tmp_path, monkeypatch, ext):
    """FRAME_CHUNK frames are computed at a time: chunks of 1 and 4 write what one chunk does."""
    needs(ext)
    times = np.linspace(0.0, 1.0, 9)
    written = {}
    for chunk in (1, 4, 64):
        monkeypatch.setattr(output, "FRAME_CHUNK", chunk)
        folder = tmp_path / str(chunk)
        morph.export(m, folder / f"morph.{ext}", times, fps=FPS)
        if ext == "usd":
            from pxr import Usd, UsdGeom

            stage = Usd.Stage.Open(str(folder / "morph.usd"))
            mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Morph/Mesh"))
            written[chunk] = [np.array(a.Get(k)) for k in range(len(times))
                              for a in (mesh.GetPointsAttr(), mesh.GetNormalsAttr(), mesh.GetExtentAttr())]
        else:
            written[chunk] = [p.read_bytes() for p in sorted(folder.iterdir())]
    for chunk in (1, 4):
        assert len(written[chunk]) == len(written[64])
        for a, b in zip(written[chunk], written[64]):
            assert np.array_equal(a, b) if ext == "usd" else a == b


@pytest.mark.parametrize("ext", ["glb", "pc2"])
def test_memory_is_bounded_by_a_chunk_of_frames(tmp_path, monkeypatch, ext):
    """With chunks of 4 frames, the export of 300 frames of 6146 vertices holds far less
    than the sequence (numpy's allocations and Python's, traced; glTF's document, a few kB
    a frame, among them)."""
    needs(ext)
    cube, cone = shapes.box(), shapes.cone()
    m = morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=morph.Grid(32, 128, 8))
    monkeypatch.setattr(output, "FRAME_CHUNK", 4)
    morph.export(m, tmp_path / f"warm.{ext}", TIMES)  # imports and kernel compilation out of the count
    times = np.linspace(0.0, 1.0, 300)
    sequence = len(times) * len(m.source.vertices) * 3 * 8  # the (T, V, 3) float64 in-betweens
    tracemalloc.start()
    try:
        morph.export(m, tmp_path / f"morph.{ext}", times, fps=FPS)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert os.path.getsize(tmp_path / f"morph.{ext}") > sequence / 2  # float32 positions at least
    assert peak < sequence / 8, (peak, sequence)


def test_unknown_extension_names_the_accepted_ones(m, tmp_path):
    with pytest.raises(InputError) as info:
        morph.export(m, tmp_path / "morph.fbx", TIMES)
    for ext in (".glb", ".gltf", ".usd", ".usda", ".usdc", ".pc2", "'.fbx'"):
        assert ext in str(info.value)
    with pytest.raises(InputError, match="no extension"):
        morph.export(m, tmp_path / "morph", TIMES)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("ext, module, extra", [("glb", "pygltflib", "gltf"), ("usda", "pxr", "usd")])
def test_a_missing_dependency_names_the_extra_to_install(m, tmp_path, monkeypatch, ext, module, extra):
    monkeypatch.setitem(__import__("sys").modules, module, None)  # import then raises ImportError
    with pytest.raises(InputError, match=f'pip install "axismorph\\[{extra}\\]"'):
        morph.export(m, tmp_path / f"morph.{ext}", TIMES)


def test_bad_times_and_fps_are_refused(m, tmp_path):
    with pytest.raises(InputError, match="outside"):
        morph.export(m, tmp_path / "morph.pc2", [0.0, 1.5])
    for fps in (0, -24, float("nan"), "fast"):
        with pytest.raises(InputError, match="fps"):
            morph.export(m, tmp_path / "morph.pc2", TIMES, fps=fps)
    assert list(tmp_path.iterdir()) == []


def test_existing_file_is_kept_without_overwrite(m, tmp_path):
    path = tmp_path / "morph.pc2"
    path.write_bytes(b"precious")
    with pytest.raises(InputError, match="already exists"):
        morph.export(m, path, TIMES, overwrite=False)
    assert path.read_bytes() == b"precious"
    (tmp_path / "morph.bin").write_bytes(b"precious")  # a .gltf's buffer counts too
    with pytest.raises(InputError, match="morph.bin already exists"):
        morph.export(m, tmp_path / "morph.gltf", TIMES, overwrite=False)
    (tmp_path / "folder.glb").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        morph.export(m, tmp_path / "folder.glb", TIMES)
    morph.export(m, path, TIMES)  # a library call replaces by default
    assert read_pc2(path)[3] == len(TIMES)


@pytest.mark.parametrize("ext", ["glb", "gltf", "usd", "usda", "pc2"])
def test_an_interrupted_export_leaves_nothing(m, tmp_path, monkeypatch, ext):
    """Interrupted after the first chunk: neither the file nor any temporary is left, and a
    file already there is kept as it was."""
    needs(ext)
    monkeypatch.setattr(output, "FRAME_CHUNK", 2)
    calls = []

    def interrupted(times, out=None):
        calls.append(len(times))
        if len(calls) > 1:
            raise KeyboardInterrupt
        return type(m).vertices(m, times, out=out)

    monkeypatch.setattr(m, "vertices", interrupted)
    (tmp_path / "kept").mkdir()
    kept = tmp_path / "kept" / f"morph.{ext}"
    kept.write_bytes(b"before")
    for path in (tmp_path / f"morph.{ext}", kept):
        with pytest.raises(KeyboardInterrupt):
            morph.export(m, path, TIMES)
        calls.clear()
    assert list(p.name for p in tmp_path.iterdir()) == ["kept"]
    assert [p.name for p in (tmp_path / "kept").iterdir()] == [f"morph.{ext}"] and kept.read_bytes() == b"before"


DEMO = ["demo", "--frames", "3", "--sections", "6", "--angles", "16", "--cap-rings", "2", "--no-render", "--no-check"]


def test_cli_animation_beside_the_frames_and_instead_of_them(tmp_path, capsys):
    animation = tmp_path / "morph.pc2"
    assert main([*DEMO, "--out", str(tmp_path / "frames"), "--animation", str(animation)]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {animation} (3 frames at 24 fps)" in stdout and "wrote 3 in-betweens" in stdout
    assert sorted(p.name for p in (tmp_path / "frames").iterdir())[:3] == [f"frame_{k:04d}.ply" for k in range(3)]
    points, _, _, samples, frames = read_pc2(animation)
    assert samples == 3 and points == 16 * (6 + 4) + 2
    # The frames and the animation hold the same in-betweens.
    import trimesh

    last = trimesh.load(tmp_path / "frames" / "frame_0002.ply", process=False)
    float32_close(frames[2], np.asarray(last.vertices))
    # --format none: the animation only.
    glb = tmp_path / "only" / "morph.glb"
    assert main([*DEMO, "--out", str(tmp_path / "none"), "--format", "none", "--animation", str(glb), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    assert glb.exists() and not (tmp_path / "none").exists()


def test_cli_refuses_an_existing_animation_without_overwrite(tmp_path, capsys):
    animation = tmp_path / "morph.glb"
    animation.write_bytes(b"before")
    argv = [*DEMO, "--out", str(tmp_path / "frames"), "--animation", str(animation), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("morph: error: animation file") and "--overwrite" in err and len(err.splitlines()) == 1
    assert animation.read_bytes() == b"before" and not (tmp_path / "frames").exists()
    assert main([*argv, "--overwrite"]) == 0
    assert animation.read_bytes()[:4] == b"glTF"
    assert main([*DEMO, "--out", str(tmp_path / "x"), "--format", "none"]) == 2
    assert "pass --animation" in capsys.readouterr().err
    assert main([*DEMO, "--out", str(tmp_path / "x"), "--animation", str(tmp_path / "a.fbx")]) == 2
    assert ".glb" in capsys.readouterr().err


@pytest.fixture(scope="module")
def sequence():
    """The cube, the cone and a ball, each in its own colour, on a small grid."""
    import warnings

    shapes_ = [shapes.box(), shapes.cone(), shapes.sphere()]
    meshes = []
    for i, shape in enumerate(shapes_):
        mesh = shape.mesh.copy()
        rgba = np.full((len(mesh.vertices), 4), 255, np.uint8)
        rgba[:, [j for j in range(3) if j != i]] = 0
        mesh.visual.vertex_colors = rgba
        meshes.append(mesh)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        return morph.Sequence(meshes, [s.axis for s in shapes_], keys=[0.0, 0.4, 1.0], grid=morph.Grid(6, 16, 2),
                              attributes=True)


SEQUENCE_TIMES = np.linspace(0.0, 1.0, 7)


def test_sequence_round_trips_through_every_format(sequence, tmp_path):
    """A Sequence exports as a Morph: glTF (valid, every frame base + target, y up), USD (every
    point sample and its colours, time-sampled because the keys' colours differ) and PC2."""
    expected = sequence.vertices(SEQUENCE_TIMES)
    _, _, _, samples, frames = read_pc2(morph.export(sequence, tmp_path / "s.pc2", SEQUENCE_TIMES))
    assert samples == len(SEQUENCE_TIMES)
    float32_close(frames, expected)
    needs("glb")
    g = Gltf(morph.export(sequence, tmp_path / "s.glb", SEQUENCE_TIMES))
    base = g.array(g.primitive.attributes.POSITION)
    origin = origin_of(np.asarray(sequence.faces), g.faces(), len(base))
    for k in range(len(SEQUENCE_TIMES)):
        float32_close(base + g.target(k), turned_to_y(expected[k], "z")[origin])
    np.testing.assert_array_equal(g.array(g.primitive.attributes.COLOR_0),
                                  sequence.colors(0.0)[:, :3].astype(np.float32)[origin])
    if shutil.which("node") and VALIDATOR.exists():
        issues = node_validate(tmp_path / "s.glb")
        assert issues["numErrors"] == 0, issues["messages"]
    needs("usd")
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(morph.export(sequence, tmp_path / "s.usdc", SEQUENCE_TIMES))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Morph/Mesh"))
    display = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor")
    assert display.GetAttr().GetTimeSamples() == list(range(len(SEQUENCE_TIMES)))
    colors = sequence.colors(SEQUENCE_TIMES)[:, :, :3]
    for k in range(len(SEQUENCE_TIMES)):
        float32_close(np.array(mesh.GetPointsAttr().Get(k)), expected[k])
        np.testing.assert_array_equal(np.array(display.Get(k)), colors[k].astype(np.float32))
    # The key in the middle is the cone, all green.
    assert np.allclose(np.array(display.Get(int(np.argmin(np.abs(SEQUENCE_TIMES - 0.4))))).mean(axis=0)[1], 1.0,
                       atol=0.3)


def test_usd_colors_that_do_not_change_are_one_value(tmp_path):
    """displayColor is sampled over time only where the colours change."""
    needs("usd")
    from pxr import Usd, UsdGeom

    cube, cone = shapes.box(), shapes.cone()
    meshes = []
    for shape in (cube, cone):
        mesh = shape.mesh.copy()
        mesh.visual.vertex_colors = np.tile([200, 30, 30, 255], (len(mesh.vertices), 1)).astype(np.uint8)
        meshes.append(mesh)
    m = morph.Morph(*meshes, cube.axis, cone.axis, grid=morph.Grid(6, 16, 2), attributes=True, correspond="none")
    stage = Usd.Stage.Open(morph.export(m, tmp_path / "m.usda", TIMES))
    display = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Morph/Mesh")).GetPrimvar("displayColor")
    assert display.GetAttr().GetTimeSamples() == []
    np.testing.assert_allclose(np.array(display.Get()), np.tile([200 / 255, 30 / 255, 30 / 255], (len(m.source.vertices), 1)),
                               atol=1e-6)
