import json

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, InputError, Morph


@pytest.fixture
def files(tmp_path, cube):
    cone = trimesh.creation.cone(radius=1.0, height=2.0, sections=20)
    paths = {"cube": tmp_path / "cube.ply", "cone": tmp_path / "cone.obj"}
    cube.export(paths["cube"])
    cone.export(paths["cone"])
    paths["cube_axis"] = tmp_path / "cube_axis.json"
    paths["cube_axis"].write_text(json.dumps({"points": [[0, 0, -0.5], [0, 0, 0.5]], "up": [1, 0, 0]}))
    return paths


def test_the_documented_api(files, device):
    grid = Grid(7, 16, 3)
    m = Morph(files["cube"], files["cone"], files["cube_axis"], [[0, 0, 0.3], [0, 0, 1.1]], grid=grid, device=device)
    V = grid.vertex_count
    one = m.vertices(0.5)
    many = m.vertices([0, 0.5, 1])
    assert one.shape == (V, 3) and one.dtype == np.float64
    assert many.shape == (3, V, 3)
    np.testing.assert_allclose(many[1], one, atol=1e-14)
    assert m.faces.shape == (grid.triangle_count, 3) and m.faces.dtype == np.int64
    mesh = m.at(0.5)
    assert isinstance(mesh, trimesh.Trimesh) and mesh.is_watertight
    np.testing.assert_allclose(mesh.vertices, one)
    points, frames = m.axis_at(0.5)
    assert points.shape == (7, 3) and frames.shape == (7, 3, 3)
    assert isinstance(m.source, morph.Sampling) and isinstance(m.target, morph.Sampling)
    assert "Morph(grid=Grid(7, 16, 3)" in repr(m)


def test_default_axes_are_used_when_none_given(cube):
    tall = trimesh.creation.cylinder(radius=0.5, height=3.0, sections=24)
    m = Morph(cube, tall, grid=Grid(5, 12, 2))
    direction = np.diff(m.target.axis_points[[0, -1]], axis=0)[0]
    np.testing.assert_allclose(np.abs(direction / np.linalg.norm(direction)), [0, 0, 1], atol=1e-9)
    assert m.vertices(0.5).shape == (Grid(5, 12, 2).vertex_count, 3)


def test_the_same_inputs_give_the_same_outputs(cube):
    cone = trimesh.creation.cone(radius=1.0, height=2.0)
    runs = [Morph(cube, cone, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0.3], [0, 0, 1.1]]).vertices(np.linspace(0, 1, 5))
            for _ in range(2)]
    assert runs[0].tobytes() == runs[1].tobytes()


@pytest.mark.parametrize(
    "mesh, message",
    [
        ("/nonexistent/mesh.obj", "mesh file not found"),
        ((np.zeros((0, 3)), np.zeros((0, 3), int)), "non-empty"),
        ((np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]])), "not finite"),
        ((np.eye(3), np.array([[0, 1, 3]])), "face indices"),
        (42, "must be a trimesh.Trimesh"),
    ],
)
def test_bad_meshes_are_refused(cube, mesh, message):
    with pytest.raises(InputError, match=message):
        Morph(mesh, cube, [[0, 0, 0], [0, 0, 1]], [[0, 0, -0.5], [0, 0, 0.5]])


def test_unknown_format_and_unreadable_files(tmp_path, cube):
    odd = tmp_path / "mesh.xyz123"
    odd.write_text("hello")
    with pytest.raises(InputError, match="unknown mesh format"):
        morph.sample(odd)
    broken = tmp_path / "mesh.ply"
    broken.write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(InputError, match="cannot read mesh file|holds no triangles"):
        morph.sample(broken)


def test_an_axis_error_names_which_object(cube):
    with pytest.raises(InputError, match="^target: "):
        Morph(cube, cube, [[0, 0, -0.5], [0, 0, 0.5]], [[0, 0, 0]])
