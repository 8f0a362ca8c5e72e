"""Creased shading: smooth normals split at a sampling's feature edges, and the gallery's
figure of corresponding features off and on."""

import pathlib

import numpy as np
import pytest
import trimesh

import morph
import viewer
from morph import Grid, shapes
from viewer import testing
from viewer.figures import figure_14
from viewer.model import crease_corners, sampling_model
from viewer.renderer import VertexNormals
from viewer.sheet import contact_sheet

GOLDENS = pathlib.Path(__file__).resolve().parent / "goldens"


@pytest.fixture(scope="module")
def egl():
    ok, reason = viewer.context_available("egl")
    if not ok:
        pytest.skip(f"no EGL context: {reason}")


def test_crease_corners_split_a_box_at_its_edges():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    sharp = morph.detect_features(box).sharp_edges
    groups, origin = crease_corners(box.faces, sharp)
    # Every corner of a box is where three faces meet: three split vertices each.
    assert np.array_equal(np.bincount(origin), np.full(8, 3))
    assert np.array_equal(origin[groups], box.faces)
    # Without creases each vertex keeps one (its corners are joined around it).
    groups, origin = crease_corners(box.faces, None)
    assert np.array_equal(origin, np.arange(8))


def test_creased_normals_are_the_face_normals_on_flat_faces():
    """A box's sampling: quads split either way on its faces all get the face's own normal at
    every split vertex off the edges, so split quads shade as one flat face (no sawtooth)."""
    cube, tall = shapes.box(), shapes.box((1.0, 2.0, 3.0))
    m = morph.Morph(cube.mesh, tall.mesh, cube.axis, tall.axis, grid=Grid(7, 16, 3))
    model = viewer.model.morph_model(m, viewer.SHADED)
    groups, origin = crease_corners(model.faces, model.creases)
    for t in (0.0, 0.5, 1.0):
        v = m.vertices(t)
        normals = VertexNormals(model.faces, len(origin), groups)(v)
        face = np.cross(v[model.faces[:, 1]] - v[model.faces[:, 0]], v[model.faces[:, 2]] - v[model.faces[:, 0]])
        face /= np.linalg.norm(face, axis=1, keepdims=True)
        # Each corner's split-vertex normal is its face's normal: every fan lies in one face plane.
        assert np.abs(np.einsum("fkd,fd->fk", normals[groups], face) - 1.0).max() < 1e-5


def test_creases_follow_the_sampling_features():
    cube = shapes.box()
    s = morph.sample(cube.mesh, cube.axis, Grid(7, 16, 3), features=True)
    model = sampling_model(s, viewer.SHADED)
    assert model.creases is not None and len(model.creases) > 0
    assert model.feature_edges is None  # shading asks for the creases, not for the overlay
    plain = sampling_model(morph.sample(shapes.fish().mesh, shapes.fish().axis, Grid(7, 16, 3)), viewer.SHADED)
    assert plain.creases is not None and len(plain.creases) == 0


def test_creased_shading_lights_an_upward_face_below_white(egl):
    """The top light does not wash the upward faces out: a box's top stays a colour."""
    box = trimesh.creation.box((1.6, 1.6, 1.6))
    camera = viewer.Camera.look_at((2.0, -4.0, 4.5), (0.0, 0.0, 0.0), fov_y=35.0)
    with viewer.Renderer(96, 72, samples=0) as r:
        color = r.render_color(box, camera)
    surface = color[(color < 250).any(axis=2)]
    assert len(surface) > 500
    assert surface.max() <= 240


def test_golden_figure_14(egl):
    with viewer.Renderer(48, 36, samples=0) as r:  # goldens are at most 256 px a side
        images, _, columns, _ = figure_14(r)
    assert len(images) == 6 * columns
    sheet = contact_sheet(images, columns, labels=None, pad=2)
    testing.assert_matches_golden(sheet, GOLDENS / "figure_14.png")
