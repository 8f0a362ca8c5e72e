pytest_plugins = ["viewer.pytest_plugin"]

import pathlib

import numpy as np
import pytest
import trimesh
import warp as wp

import morph

SHARED_MESHES = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"


def devices():
    """Every Warp device present: the CPU always, CUDA where a GPU is visible."""
    morph.device.resolve()
    return ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=devices())
def device(request):
    return request.param


@pytest.fixture
def shared_mesh():
    """Path to a mesh in ../shared/meshes, skipping with the reason where it is absent."""

    def get(name):
        path = SHARED_MESHES / name
        if not path.exists():
            pytest.skip(f"{path} is absent: the shared test meshes are not beside this checkout")
        return path

    return get


def random_rotation(rng):
    q = rng.normal(size=4)
    return morph.quaternions.to_matrix(q / np.linalg.norm(q))


def rigid_motion(seed):
    """A seeded ``(4, 4)`` rigid transform with a sizeable translation."""
    rng = np.random.default_rng(seed)
    matrix = np.eye(4)
    matrix[:3, :3] = random_rotation(rng)
    matrix[:3, 3] = rng.uniform(-5.0, 5.0, size=3)
    return matrix


def moved(mesh, matrix):
    out = mesh.copy()
    out.apply_transform(matrix)
    return out


@pytest.fixture
def cube():
    return trimesh.creation.box((2.0, 2.0, 2.0))


@pytest.fixture
def ball():
    return trimesh.creation.icosphere(subdivisions=3, radius=1.0)


def ray_triangle_parameters(origins, directions, triangles):
    """Float64 Möller–Trumbore of every ray against every triangle: ``(det, u, v, t)``, each
    ``(R, F)``; a ray crosses a triangle where det != 0, u, v >= 0, u + v <= 1, t > 0."""
    a, b, c = (triangles[:, i][None] for i in range(3))
    d = directions[:, None]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("rfk,rfk->rf", np.broadcast_to(e1, p.shape), p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = origins[:, None] - a
        u = np.einsum("rfk,rfk->rf", s, p) * inv
        q = np.cross(s, np.broadcast_to(e1, s.shape))
        v = np.einsum("rfk,rfk->rf", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("rfk,rfk->rf", np.broadcast_to(e2, q.shape), q) * inv
    return det, u, v, t


def bumpy(subdivisions=3):
    """An icosphere with bumps: a star-shaped mesh with no symmetry for a grid to line up with."""
    mesh = trimesh.creation.icosphere(subdivisions)
    v = mesh.vertices
    mesh.vertices = v * (1.0 + 0.2 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]) + 0.1 * v[:, [2]] ** 2)
    return mesh


def sampled_on_threads(threads, *args, **kwargs):
    """``morph.sample(*args, **kwargs)`` with CPU launches split over ``threads`` threads."""
    before = morph.device.cpu_threads()
    try:
        morph.device.set_cpu_threads(threads)
        return morph.sample(*args, **kwargs)
    finally:
        morph.device.set_cpu_threads(before)


def assert_same_sampling(a, b):
    """The two samplings hit the same triangles at the same points, to the bit."""
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert np.array_equal(a.face_index, b.face_index)


def flat_capped(curve, points=96, waves=12, samples=24):
    """A wavy tube swept along ``curve`` whose flat caps are triangulated as fans around
    their centres (every cap triangle has a corner there), and its axis."""
    theta = np.linspace(0.0, 2.0 * np.pi, points, endpoint=False)
    profile = np.stack([np.cos(theta), np.sin(theta)], axis=1) * (1.0 + 0.1 * np.cos(waves * theta))[:, None]
    shape = morph.shapes.generalized_cylinder(curve, profile, samples=samples, caps="flat")
    return shape.mesh, shape.axis
