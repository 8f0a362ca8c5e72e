"""Checks shared by the feature tests: does a sampling cover a mesh's features, and is it
free of the flipped, degenerate and crossing faces its plain sampling is free of?"""

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from morph.adjustment import triangles_cross
from morph.report import face_problems


def point_segment_distance(points, a, b):
    """Distance ``(K, S)`` from each point to each segment ``a, b (S, 3)``."""
    ab = b - a
    w = points[:, None, :] - a[None]
    t = np.clip(np.einsum("ksd,sd->ks", w, ab) / np.einsum("sd,sd->s", ab, ab), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * ab[None], axis=2)


def chain_arc(points, chain_points):
    """Arc-length parameter along a chain polyline of points lying on it ``(K,)``."""
    a, b = chain_points[:-1], chain_points[1:]
    seg_len = np.linalg.norm(b - a, axis=1)
    start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    d = point_segment_distance(points, a, b)
    s = np.argmin(d, axis=1)
    ab = b[s] - a[s]
    t = np.clip(np.einsum("kd,kd->k", points - a[s], ab) / seg_len[s] ** 2, 0.0, 1.0)
    return start[s] + t * seg_len[s]


def chain_coverage(sampling, features, tol):
    """For each chain: the length of sampled-mesh edges running along it, over its length.

    An edge counts when both its vertices lie on the chain (within ``tol``) and the edge's
    length matches their separation along the chain (it follows the chain rather than
    cutting across, e.g. a closed chain's interior); covered arc intervals are merged so
    nothing counts twice.
    """
    faces = sampling.faces
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    out = []
    for chain in features.chains:
        pts = features.points[chain]
        length = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
        on = point_segment_distance(sampling.vertices, pts[:-1], pts[1:]).min(axis=1) < tol
        e = edges[on[edges[:, 0]] & on[edges[:, 1]]]
        if len(e) == 0:
            out.append(0.0)
            continue
        s0 = chain_arc(sampling.vertices[e[:, 0]], pts)
        s1 = chain_arc(sampling.vertices[e[:, 1]], pts)
        closed = chain[0] == chain[-1]
        span = np.abs(s1 - s0)
        if closed:
            span = np.minimum(span, length - span)
        edge_len = np.linalg.norm(sampling.vertices[e[:, 0]] - sampling.vertices[e[:, 1]], axis=1)
        follows = (edge_len >= 0.95 * span) & (span > 0)
        lo, hi = np.minimum(s0, s1)[follows], np.maximum(s0, s1)[follows]
        if closed:
            wrap = (hi - lo) > 0.5 * length
            lo, hi = np.where(wrap, hi, lo), np.where(wrap, lo + length, hi)
        order = np.argsort(lo)
        covered, reach = 0.0, -np.inf
        for a, b in zip(lo[order], hi[order]):
            if b > reach:
                covered += b - max(a, reach)
                reach = b
        out.append(covered / length)
    return np.array(out)


def conic_distances(sampling, features):
    """Distance from each conic point to the nearest sampling vertex ``(C,)``."""
    conic = features.points[features.conic_points]
    if len(conic) == 0:
        return np.zeros(0)
    return np.min(np.linalg.norm(conic[:, None] - sampling.vertices[None], axis=2), axis=1)


def bumpy_ball(subdivisions=3, amplitude=0.04, seed=0):
    """An icosphere whose vertices are pushed in and out by seeded noise: a sculpted-looking
    surface with hundreds of edges sharper than 30 degrees and no feature."""
    ball = trimesh.creation.icosphere(subdivisions=subdivisions)
    rng = np.random.default_rng(seed)
    return trimesh.Trimesh(ball.vertices * (1.0 + amplitude * rng.standard_normal(len(ball.vertices)))[:, None],
                           ball.faces, process=False)


def crossing_pairs(vertices, faces):
    """Every pair of faces sharing no vertex that cross, in float64, by testing all pairs
    whose bounding boxes overlap: ``set`` of frozensets of the two faces' corners."""
    tri = vertices[faces]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    centre, radius = 0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo, axis=1)
    i, j = cKDTree(centre).query_pairs(2.0 * radius.max(), output_type="ndarray").T
    overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    i, j = i[overlap], j[overlap]
    apart = ~(faces[i][:, :, None] == faces[j][:, None, :]).any(axis=(1, 2))
    i, j = i[apart], j[apart]
    hit = triangles_cross(tri[i], tri[j])
    return {frozenset([tuple(sorted(faces[a])), tuple(sorted(faces[b]))]) for a, b in zip(i[hit], j[hit])}


def sampling_problems(sampling):
    """``(flipped, degenerate, crossing pairs)`` of a sampling."""
    degenerate, flipped = face_problems(sampling.vertices, sampling.faces, sampling.axis_points, sampling.attachment)
    return int(flipped.sum()), int(degenerate.sum()), crossing_pairs(sampling.vertices, sampling.faces)
