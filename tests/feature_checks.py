"""Checks shared by the feature tests: does a sampling cover a mesh's features?"""

import numpy as np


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
