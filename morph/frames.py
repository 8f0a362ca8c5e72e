"""Rotation-minimizing frames along a resampled axis (double reflection method).

Wang, Jüttler, Zheng and Liu, "Computation of rotation minimizing frames", ACM TOG 27(1),
2008. The loop runs over sections, not vertices: it is sequential by nature and short.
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
    for i in range(len(pts) - 1):
        v1 = pts[i + 1] - pts[i]
        c1 = np.dot(v1, v1)
        r_l = r - (2.0 / c1) * np.dot(v1, r) * v1
        t_l = tan[i] - (2.0 / c1) * np.dot(v1, tan[i]) * v1
        v2 = tan[i + 1] - t_l
        c2 = np.dot(v2, v2)
        r = r_l if c2 <= 1e-30 else r_l - (2.0 / c2) * np.dot(v2, r_l) * v2
        # Re-orthogonalise against the tangent so rounding does not accumulate over sections.
        r = r - np.dot(r, tan[i + 1]) * tan[i + 1]
        normals[i + 1] = r / np.linalg.norm(r)
    frames = np.empty((len(pts), 3, 3))
    frames[:, :, 0] = tan
    frames[:, :, 1] = normals
    frames[:, :, 2] = np.cross(tan, normals)
    return frames
