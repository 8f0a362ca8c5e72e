"""Rotation-minimizing frames along a resampled axis (double reflection method).

Wang, Jüttler, Zheng and Liu, "Computation of rotation minimizing frames", ACM TOG 27(1),
2008. The recurrence runs over sections, not vertices: it is sequential by nature and short.
"""

import numpy as np

from .errors import InputError


def section_tangents(points):
    """Unit tangents ``(n, 3)``: central differences, one-sided at the two ends.

    Where a central difference vanishes (a symmetric hairpin) the forward difference is used.
    """
    pts = np.asarray(points, dtype=np.float64)
    tan = np.empty_like(pts)
    tan[1:-1] = pts[2:] - pts[:-2]
    tan[0] = pts[1] - pts[0]
    tan[-1] = pts[-1] - pts[-2]
    norm = np.linalg.norm(tan, axis=1)
    flat = norm <= 1e-14 * max(np.ptp(pts, axis=0).max(), 1e-300)
    if np.any(flat[1:-1]):
        inner = np.flatnonzero(flat)
        inner = inner[(inner > 0) & (inner < len(pts) - 1)]
        tan[inner] = pts[inner + 1] - pts[inner]
        norm = np.linalg.norm(tan, axis=1)
    if np.any(norm == 0.0):
        raise InputError("the axis has coincident sections: it has zero length somewhere; remove duplicate points")
    return tan / norm[:, None]


def default_up(tangent):
    """The world axis least aligned with ``tangent`` (ties go to x, then y, then z)."""
    return np.eye(3)[int(np.argmin(np.abs(tangent)))]


def _reflected_normals(pts, tan, r):
    """Unit normals ``(n - 1, 3)`` at sections 1..n-1 by double reflection from ``r`` at 0.

    What does not depend on the normal (the reflection vectors and their scales) is computed
    for every section at once; the normal's own recurrence runs on Python floats, which is
    several times faster than numpy on 3-vectors. The normal is re-orthogonalised against
    each tangent so that rounding does not accumulate over sections.
    """
    v1 = np.diff(pts, axis=0)
    k1 = 2.0 / np.einsum("ij,ij->i", v1, v1)
    t_l = tan[:-1] - (k1 * np.einsum("ij,ij->i", v1, tan[:-1]))[:, None] * v1
    v2 = tan[1:] - t_l
    c2 = np.einsum("ij,ij->i", v2, v2)
    k2 = np.where(c2 <= 1e-30, 0.0, 2.0 / np.where(c2 <= 1e-30, 1.0, c2))  # no second reflection
    rx, ry, rz = r.tolist()
    out = []
    for a, ka, b, kb, t in zip(v1.tolist(), k1.tolist(), v2.tolist(), k2.tolist(), tan[1:].tolist()):
        s = ka * (a[0] * rx + a[1] * ry + a[2] * rz)
        rx, ry, rz = rx - s * a[0], ry - s * a[1], rz - s * a[2]
        s = kb * (b[0] * rx + b[1] * ry + b[2] * rz)
        rx, ry, rz = rx - s * b[0], ry - s * b[1], rz - s * b[2]
        s = rx * t[0] + ry * t[1] + rz * t[2]
        rx, ry, rz = rx - s * t[0], ry - s * t[1], rz - s * t[2]
        out.append((rx, ry, rz))
    normals = np.array(out).reshape(-1, 3)
    return normals / np.linalg.norm(normals, axis=1)[:, None]


def rotation_minimizing_frames(points, up=None):
    """Frames ``(n, 3, 3) float64`` along ``points (n, 3)``, tangent in column 0.

    Columns are ``e1`` (unit tangent), ``e2`` and ``e3 = e1 × e2``: right-handed rotation
    matrices. ``e2`` at section 0 is ``up`` projected onto the first normal plane; with
    ``up=None`` it is the projection of the world axis least aligned with the first tangent
    (x, then y, then z on ties). Later frames follow by double reflection, which minimises
    rotation about the tangent.

    Raises InputError when fewer than 2 points are given or ``up`` is along the first tangent.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise InputError(f"frames need (n, 3) points with n >= 2, got shape {pts.shape}")
    tan = section_tangents(pts)
    ref = default_up(tan[0]) if up is None else np.asarray(up, dtype=np.float64)
    r = ref - np.dot(ref, tan[0]) * tan[0]
    if np.linalg.norm(r) < 1e-9 * max(np.linalg.norm(ref), 1e-300):
        raise InputError("up is parallel to the axis's first tangent: choose an up across the axis")
    r /= np.linalg.norm(r)
    normals = np.empty_like(pts)
    normals[0] = r
    normals[1:] = _reflected_normals(pts, tan, r)
    frames = np.empty((len(pts), 3, 3))
    frames[:, :, 0] = tan
    frames[:, :, 1] = normals
    frames[:, :, 2] = np.cross(tan, normals)
    return frames
