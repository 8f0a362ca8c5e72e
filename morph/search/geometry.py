"""Float64 geometry on the host: boxes, ray-plane distances, barycentric weights, closest points.

The searches find *which* triangle a ray or a point meets; these recompute *where*, exactly,
in vectorised numpy, for the steps that work on the host (default axis, report, adjustment).
"""

import numpy as np


def bounding_box(points):
    """Lower and upper corners ``(3,), (3,)`` of ``points (K, 3)``, K >= 1.

    Reducing the transposed copy: numpy reduces a (K, 3) array along its first axis several
    times slower than three contiguous rows.
    """
    rows = np.ascontiguousarray(np.asarray(points).reshape(-1, 3).T)
    return rows.min(axis=1), rows.max(axis=1)


def ray_plane_distance(origins, directions, triangles):
    """Float64 distance ``(K,)`` along unit ``directions (K, 3)`` from ``origins (K, 3)`` to the
    planes of ``triangles (K, 3, 3)``."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(b - a, c - a)
    return np.einsum("ij,ij->i", normal, a - origins) / np.einsum("ij,ij->i", normal, directions)


def barycentric_of(points, a, b, c):
    """Barycentric weights ``(K, 3)`` of points in triangles ``a, b, c (K, 3)``, clipped to the
    triangle and renormalised (a float32 hit near an edge may land a hair outside)."""
    v0, v1, v2 = b - a, c - a, points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    denom = d00 * d11 - d01 * d01
    denom = np.where(denom == 0.0, 1.0, denom)
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    bary = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, 1.0)
    return bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)


def point_triangle_distance(points, triangles):
    """Exact float64 distance ``(K,)`` from ``points (K, 3)`` to ``triangles (K, 3, 3)``.

    The closest point is on the face, on one of its three edges, or at a corner: take the
    face's projection when it falls inside, else the best of the three edge segments.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(b - a, c - a)
    area2 = np.einsum("ij,ij->i", normal, normal)
    safe = np.where(area2 == 0.0, 1.0, area2)
    plane = np.einsum("ij,ij->i", points - a, normal) / safe
    proj = points - plane[:, None] * normal
    inside = area2 > 0.0
    for p, q in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(q - p, proj - p), normal) >= 0.0
    best = np.where(inside, np.linalg.norm(points - proj, axis=1), np.inf)
    for p, q in ((a, b), (b, c), (c, a)):
        best = np.minimum(best, _segment_distance(points, p, q))
    return best


def closest_point_barycentric(points, triangles):
    """Closest points on ``triangles (K, 3, 3)`` to ``points (K, 3)`` and their barycentric
    weights ``(K, 3)`` (Ericson, Real-Time Collision Detection, 5.1.5), float64."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, points - a
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = points - b, points - c
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0.0, vb / denom, 0.0)
        w = np.where(denom != 0.0, vc / denom, 0.0)
        weights = np.stack([1.0 - v - w, v, w], axis=1)  # inside the face
        t_ab = np.clip(d1 / (d1 - d3), 0.0, 1.0)
        t_ac = np.clip(d2 / (d2 - d6), 0.0, 1.0)
        t_bc = np.clip((d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0, 1.0)
    edge_ab = np.stack([1.0 - t_ab, t_ab, 0.0 * t_ab], axis=1)
    edge_ac = np.stack([1.0 - t_ac, 0.0 * t_ac, t_ac], axis=1)
    edge_bc = np.stack([0.0 * t_bc, 1.0 - t_bc, t_bc], axis=1)
    cases = [
        ((d1 <= 0) & (d2 <= 0), np.array([1.0, 0.0, 0.0])),
        ((d3 >= 0) & (d4 <= d3), np.array([0.0, 1.0, 0.0])),
        ((d6 >= 0) & (d5 <= d6), np.array([0.0, 0.0, 1.0])),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), edge_ab),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), edge_ac),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), edge_bc),
    ]
    done = np.zeros(len(points), dtype=bool)
    for mask, value in cases:
        pick = mask & ~done
        weights[pick] = value if value.ndim == 1 else value[pick]
        done |= pick
    weights = np.nan_to_num(weights)
    closest = np.einsum("kc,kcd->kd", weights, triangles)
    return closest, weights


def _segment_distance(points, p, q):
    seg = q - p
    length2 = np.einsum("ij,ij->i", seg, seg)
    s = np.einsum("ij,ij->i", points - p, seg) / np.where(length2 == 0.0, 1.0, length2)
    closest = p + np.clip(s, 0.0, 1.0)[:, None] * seg
    return np.linalg.norm(points - closest, axis=1)
