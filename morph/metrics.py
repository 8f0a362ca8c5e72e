"""Fidelity of a sampled mesh to its input: distances relative to the input's size."""

from dataclasses import dataclass

import numpy as np
import trimesh

from .bvh import SurfaceBVH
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
    bvh_b = SurfaceBVH(b.vertices, b.faces, device)
    on_a = np.concatenate([surface_samples(a, samples, seed), a.vertices])
    on_b = np.concatenate([surface_samples(b, samples, seed + 1), b.vertices])
    dist = np.concatenate([bvh_b.distances(on_a), bvh_a.distances(on_b)]) / diag
    return Fidelity(float(dist.max()), float(dist.mean()), float(np.sqrt(np.mean(dist**2))))


def surface_distance(points, mesh, device=None):
    """Distance ``(K,)`` from each point to the surface of ``mesh``, in the mesh's units."""
    mesh = load_mesh(mesh) if not isinstance(mesh, trimesh.Trimesh) else mesh
    return SurfaceBVH(mesh.vertices, mesh.faces, device).distances(points)
