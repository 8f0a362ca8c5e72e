import numpy as np
import pytest

from morph import InputError, rotation_minimizing_frames
from morph.axis import Axis


def check_frames(frames, points):
    eye = np.broadcast_to(np.eye(3), frames.shape)
    np.testing.assert_allclose(np.swapaxes(frames, 1, 2) @ frames, eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    # Column 0 is the unit tangent: central differences inside, one-sided at the ends.
    chord = np.empty_like(points)
    chord[1:-1] = points[2:] - points[:-2]
    chord[0], chord[-1] = points[1] - points[0], points[-1] - points[-2]
    chord /= np.linalg.norm(chord, axis=1, keepdims=True)
    np.testing.assert_allclose(frames[:, :, 0], chord, atol=1e-12)


def helix(radius, pitch, turns, count):
    u = np.linspace(0.0, 2.0 * np.pi * turns, count)
    return np.stack([radius * np.cos(u), radius * np.sin(u), pitch * u / (2 * np.pi)], axis=1)


@pytest.mark.parametrize("seed", range(3))
def test_frames_are_orthonormal_right_handed_tangent_first(seed):
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(size=(40, 3)), axis=0)
    frames = rotation_minimizing_frames(points)
    assert frames.shape == (40, 3, 3)
    check_frames(frames, points)


def test_planar_curve_keeps_the_plane_normal_as_binormal():
    s = np.linspace(0, 3, 60)
    points = np.stack([s, np.sin(2 * s), np.zeros_like(s)], axis=1)  # in the plane z = 0
    frames = rotation_minimizing_frames(points, up=[0, 1, 0])
    check_frames(frames, points)
    np.testing.assert_allclose(frames[:, :, 2], np.tile([0.0, 0.0, 1.0], (60, 1)), atol=1e-12)


def test_up_sets_the_first_normal_and_default_is_documented():
    points = np.array([[0, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(rotation_minimizing_frames(points, up=[0, 3, 0.5])[0, :, 1], [0, 1, 0], atol=1e-12)
    # Tangent along z: the least-aligned world axis is x (ties go to x first).
    np.testing.assert_allclose(rotation_minimizing_frames(points)[0, :, 1], [1, 0, 0], atol=1e-12)
    with pytest.raises(InputError, match="parallel"):
        rotation_minimizing_frames(points, up=[0, 0, 1])


def rmf_reference(radius, pitch, u0, u1, normal0, steps):
    """Integrate the rotation-minimizing ODE dr/du = -(r · T'(u)) T(u) on the exact helix (RK4)."""
    c = pitch / (2 * np.pi)
    speed = np.hypot(radius, c)

    def tangent(u):
        return np.array([-radius * np.sin(u), radius * np.cos(u), c]) / speed

    def dtangent(u):
        return np.array([-radius * np.cos(u), -radius * np.sin(u), 0.0]) / speed

    def f(u, r):
        return -np.dot(r, dtangent(u)) * tangent(u)

    r, h = normal0.copy(), (u1 - u0) / steps
    u = u0
    for _ in range(steps):
        k1 = f(u, r)
        k2 = f(u + h / 2, r + h / 2 * k1)
        k3 = f(u + h / 2, r + h / 2 * k2)
        k4 = f(u + h, r + h * k3)
        r = r + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        u += h
    return r


def twist(normals, u):
    """Angle of each normal about the helix tangent, measured from the Frenet normal N towards B."""
    frenet_n = -np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], axis=1)
    frenet_b = np.cross(frenet_tangent(u), frenet_n)
    return np.arctan2(np.einsum("ij,ij->i", normals, frenet_b), np.einsum("ij,ij->i", normals, frenet_n))


def frenet_tangent(u, radius=1.0, pitch=1.5):
    c = pitch / (2 * np.pi)
    return np.stack([-radius * np.sin(u), radius * np.cos(u), np.full_like(u, c)], axis=1) / np.hypot(radius, c)


def test_helix_twist_matches_a_numerical_rotation_minimizing_reference():
    radius, pitch, turns, sections = 1.0, 1.5, 2.0, 400
    dense = helix(radius, pitch, turns, 200001)
    points = Axis(dense).resample(sections)
    frames = rotation_minimizing_frames(points)
    check_frames(frames, points)
    # Helix parameter of each section (uniform arc length <=> uniform parameter on a helix).
    u = np.linspace(0.0, 2 * np.pi * turns, sections)
    # The reference integrates the smooth curve's RMF from our normal at section 1 (section
    # 0's tangent is one-sided), put in the smooth curve's normal plane: the frames' tangents
    # are chords, a few 1e-6 off the smooth tangent, so the twist about it is compared.
    checked = np.array([50, 200, sections - 2])
    t1 = frenet_tangent(u[[1]])[0]
    start = frames[1, :, 1] - np.dot(frames[1, :, 1], t1) * t1
    start /= np.linalg.norm(start)
    reference = np.array([rmf_reference(radius, pitch, u[1], u[i], start, steps=4000) for i in checked])
    ours = twist(frames[checked, :, 1], u[checked]) - twist(frames[[1], :, 1], u[[1]])
    ref = twist(reference, u[checked]) - twist(frames[[1], :, 1], u[[1]])
    np.testing.assert_allclose(np.unwrap(ours), np.unwrap(ref), atol=1e-6)
    # The same in closed form: the normal turns against the Frenet frame at the rate -torsion.
    c = pitch / (2 * np.pi)
    torsion = c / (radius**2 + c**2)
    arc = np.hypot(radius, c) * (u - u[1])
    phi = np.unwrap(twist(frames[:, :, 1], u))
    np.testing.assert_allclose(phi[1:-1] - phi[1], -torsion * arc[1:-1], atol=1e-6)
