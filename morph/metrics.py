"""Fidelity of a sampled mesh to its input: distances relative to the input's size."""

from dataclasses import dataclass

import numpy as np
import trimesh

from .search import SurfaceBVH
from .edges import unique_edges
from .io import load_mesh


@dataclass(frozen=True)
class Fidelity:
    """Two-sided distances between two surfaces, divided by the reference's bounding-box diagonal.

    ``hausdorff`` is the largest, ``mean`` and ``rms`` the mean and root-mean-square of the
    point-to-surface distances of seeded samples taken on both surfaces.
    """

    hausdorff: float
    mean: float
    rms: float


def surface_samples(mesh, count, seed):
    """``(count, 3)`` points uniform by area on the mesh, the same for the same seed."""
    rng = np.random.default_rng(seed)
    area = mesh.area_faces
    face = rng.choice(len(area), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    weights = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    return np.einsum("kc,kcd->kd", weights, mesh.triangles[face])


def fidelity(sampled, reference, samples=20000, seed=0, device=None):
    """Two-sided Hausdorff, mean and RMS distance between ``sampled`` and ``reference``.

    Parameters
    ----------
    sampled, reference : trimesh.Trimesh, (vertices, faces), a path, or a :class:`morph.Sampling`
    samples : int, surface samples taken on each mesh (the vertices of each are added too)
    seed : int, for reproducible samples

    Returns
    -------
    Fidelity, each distance divided by ``reference``'s bounding-box diagonal.
    """
    if hasattr(sampled, "to_trimesh"):
        sampled = sampled.to_trimesh()
    a, b = load_mesh(sampled), load_mesh(reference)
    diag = float(np.linalg.norm(np.ptp(b.vertices, axis=0)))
    bvh_a = SurfaceBVH(a.vertices, a.faces, device)
    bvh_b = SurfaceBVH.of(b, device)
    on_a = np.concatenate([surface_samples(a, samples, seed), a.vertices])
    on_b = np.concatenate([surface_samples(b, samples, seed + 1), b.vertices])
    dist = np.concatenate([bvh_b.distances(on_a), bvh_a.distances(on_b)]) / diag
    return Fidelity(float(dist.max()), float(dist.mean()), float(np.sqrt(np.mean(dist**2))))


def surface_distance(points, mesh, device=None):
    """Distance ``(K,)`` from each point to the surface of ``mesh``, in the mesh's units."""
    mesh = load_mesh(mesh) if not isinstance(mesh, trimesh.Trimesh) else mesh
    return SurfaceBVH.of(mesh, device).distances(points)


@dataclass(frozen=True)
class FeatureCoverage:
    """How much of each sharp chain a sampling follows, in the mesh's units.

    ``length (C,)`` is each chain's length, ``reached (C,)`` the part the sampling reaches
    (seen first from the axis, so a star-shaped sampling can represent it), ``covered (C,)``
    the reached part along which the sampled mesh has a path of edges on the chain.
    """

    length: np.ndarray
    reached: np.ndarray
    covered: np.ndarray

    @property
    def fraction(self):
        """Covered share of the reached sharp-edge length (1.0 when nothing is reached)."""
        reached = float(self.reached.sum())
        return float(self.covered.sum()) / reached if reached > 0 else 1.0


def _arc_positions(points, chain_points):
    """Arc length along a polyline ``chain_points (L, 3)`` of the nearest point to each of ``points (K, 3)``."""
    a, b = chain_points[:-1], chain_points[1:]
    ab = b - a
    seg = np.linalg.norm(ab, axis=1)
    start = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    t = np.clip(np.einsum("ksd,sd->ks", points[:, None] - a[None], ab) / np.maximum(seg**2, 1e-300), 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    gap = np.linalg.norm(points[:, None] - foot, axis=2)
    best = np.argmin(gap, axis=1)
    rows = np.arange(len(points))
    return start[best] + t[rows, best] * seg[best], gap[rows, best]


def _in_intervals(x, lo, hi, wrap):
    """``(K,) bool``: sorted ``x`` inside any ``[lo, hi]``, or outside ``(lo, hi)`` where ``wrap``."""
    count = np.zeros(len(x) + 1, dtype=np.int64)
    first = np.searchsorted(x, lo, side="left")
    last = np.searchsorted(x, hi, side="right")
    plain = ~wrap
    np.add.at(count, first[plain], 1)
    np.add.at(count, last[plain], -1)
    np.add.at(count, np.zeros(int(wrap.sum()), dtype=np.int64), 1)  # [start, lo] of a wrapping stretch
    np.add.at(count, np.searchsorted(x, lo[wrap], side="right"), -1)
    np.add.at(count, np.searchsorted(x, hi[wrap], side="left"), 1)  # [hi, end]
    return np.cumsum(count)[:-1] > 0


def _on_chain(vertices, chain_points, tol, chunk=2048):
    """``(V,) bool``: vertices within ``tol`` of the polyline (only those in its box are tested)."""
    lo, hi = chain_points.min(axis=0) - tol, chain_points.max(axis=0) + tol
    near = np.flatnonzero(np.all((vertices >= lo) & (vertices <= hi), axis=1))
    out = np.zeros(len(vertices), dtype=bool)
    for start in range(0, len(near), chunk):
        idx = near[start:start + chunk]
        out[idx] = _arc_positions(vertices[idx], chain_points)[1] < tol
    return out


def feature_coverage(sampling, features, mesh, tol=1e-6, spacing=None, device=None):
    """Covered, reached and total length of every chain of ``features`` in ``sampling``.

    A sampled-mesh edge covers the stretch of a chain between its two endpoints when both
    lie on the chain (within ``tol`` times the mesh's bounding-box diagonal) and the edge is
    as long as that stretch (it follows the chain instead of cutting across). A chain point
    is reached when the ray from its closest point on the axis meets the surface first
    there; through the flow every point is (its half-lines are not the axis' rays). Chains
    are measured at points ``spacing`` apart (default diagonal / 4000).
    """
    from .search import ray_plane_distance
    from .parameters import closest_on_polyline

    mesh = load_mesh(mesh)
    diag = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    spacing = diag / 4000.0 if spacing is None else spacing
    bvh = SurfaceBVH.of(mesh, device)
    faces = sampling.faces
    edges = unique_edges(faces)[0]
    lengths, reached, covered = [], [], []
    for chain in features.chains:
        pts = features.points[chain]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        total = float(seg.sum())
        closed = chain[0] == chain[-1]
        # Measuring points: midpoints of equal steps along the chain, each standing for one step.
        steps = max(int(np.ceil(total / spacing)), 1)
        arc = (np.arange(steps) + 0.5) * total / steps
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(seg) - 1)
        probe = pts[k] + ((arc - cum[k]) / np.maximum(seg[k], 1e-300))[:, None] * (pts[k + 1] - pts[k])
        foot = closest_on_polyline(probe, sampling.axis_points)
        ray = probe - foot
        dist = np.linalg.norm(ray, axis=1)
        direction = ray / np.maximum(dist, 1e-300)[:, None]
        hit = bvh.cast(foot, direction)
        first = np.full(len(probe), np.inf)
        ok = hit >= 0
        first[ok] = ray_plane_distance(foot[ok], direction[ok], bvh.vertices[bvh.faces[hit[ok]]])
        seen = (first >= dist - tol * diag) | (getattr(sampling, "through", "rays") == "flow")
        on = _on_chain(sampling.vertices, pts, tol * diag)
        e = edges[on[edges[:, 0]] & on[edges[:, 1]]]
        inside = np.zeros(len(probe), dtype=bool)
        if len(e):
            s0 = _arc_positions(sampling.vertices[e[:, 0]], pts)[0]
            s1 = _arc_positions(sampling.vertices[e[:, 1]], pts)[0]
            lo, hi = np.minimum(s0, s1), np.maximum(s0, s1)
            span = hi - lo
            wrap = closed & (span > 0.5 * total)
            span = np.where(wrap, total - span, span)
            edge_len = np.linalg.norm(sampling.vertices[e[:, 0]] - sampling.vertices[e[:, 1]], axis=1)
            follows = (span > 0) & (edge_len >= 0.95 * span)
            inside = _in_intervals(arc, lo[follows], hi[follows], wrap[follows])
        step = total / steps
        lengths.append(total)
        reached.append(step * seen.sum())
        covered.append(step * (seen & inside).sum())
    return FeatureCoverage(np.array(lengths), np.array(reached), np.array(covered))
