"""Validity of in-betweens: :func:`check` (NaNs, degenerate and reversing triangles,
self-intersections, volume and area over time)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from kernels import intersect

from .api import check_times
from .search import bounding_box
from .log import timed
from .device import BVH_QUERY_ITEMS, launch, launch_split, resolve

if TYPE_CHECKING:
    from .api import Morph
    from .types import DeviceLike, Times


@dataclass(frozen=True)
class CheckReport:
    """Per time (arrays of length T, in the order of ``times``).

    Attributes
    ----------
    times : (T,) float64
    nonfinite : (T,) int64, vertices with a NaN or infinite coordinate
    degenerate : (T,) int64, triangles of area below 1e-12 squared diagonal
    reversed : (T,) int64, triangles whose normal reverses since the previous time (0 at the first)
    self_intersections : (T,) int64, pairs of triangles sharing no vertex that cross
    volume, area : (T,) float64, enclosed volume and surface area
    """

    times: np.ndarray
    nonfinite: np.ndarray
    degenerate: np.ndarray
    reversed: np.ndarray
    self_intersections: np.ndarray
    volume: np.ndarray
    area: np.ndarray

    @property
    def ok(self) -> bool:
        """True when no time has NaNs, reversing triangles or self-intersections."""
        return not (self.nonfinite.any() or self.reversed.any() or self.self_intersections.any())

    def summary(self) -> str:
        """One line: what was checked and what is wrong, with the first time it happens."""
        parts = []
        for name, counts in (("non-finite vertices", self.nonfinite), ("reversing triangles", self.reversed),
                             ("self-intersecting triangle pairs", self.self_intersections),
                             ("degenerate triangles", self.degenerate)):
            if counts.any():
                first = int(np.flatnonzero(counts)[0])
                parts.append(f"{name} at {int((counts > 0).sum())} times (max {int(counts.max())}, "
                             f"first at t={self.times[first]:.3g})")
        vol = f"volume {self.volume.min():.4g}..{self.volume.max():.4g}"
        head = f"checked {len(self.times)} in-betweens: "
        return head + ("; ".join(parts) if parts else "no problems") + f"; {vol}"


@timed("checking the in-betweens")
def check(morph: Morph, times: Times, device: DeviceLike = None) -> CheckReport:
    """Check the in-betweens of ``morph`` at ``times`` (in [0, 1]); returns a CheckReport.

    Self-intersections are found by a Warp kernel, one thread per triangle, over candidates
    from a BVH that is refitted, not rebuilt, for every time.
    """
    times = check_times(times, getattr(morph, "extrapolate", False))
    device = morph.device if device is None else device
    faces = np.asarray(morph.faces)
    vertices = morph.vertices(times)
    tri = vertices[:, faces]
    normal = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    finite = np.all(np.isfinite(vertices), axis=2)
    diag = float(np.linalg.norm(np.ptp(vertices[np.all(finite, axis=1)].reshape(-1, 3), axis=0))) if finite.all() else 1.0
    area = 0.5 * np.linalg.norm(normal, axis=2)
    small = area <= 1e-12 * diag**2
    flips = np.zeros(len(times), dtype=np.int64)
    both = ~small[1:] & ~small[:-1]
    flips[1:] = (both & (np.einsum("tfk,tfk->tf", normal[1:], normal[:-1]) < 0.0)).sum(axis=1)
    volume = np.einsum("tfk,tfk->t", tri[:, :, 0], np.cross(tri[:, :, 1], tri[:, :, 2])) / 6.0
    counter = SelfIntersections(faces, device)
    crossings = np.array([counter.count(v) if np.all(np.isfinite(v)) else 0 for v in vertices])
    return CheckReport(times, (~finite).sum(axis=1), small.sum(axis=1), flips, crossings, volume, area.sum(axis=1))


class SelfIntersections:
    """Counts crossing triangle pairs of one topology at many vertex positions: the BVH is
    built once and refitted for each new set of positions (float32, centred on the first)."""

    def __init__(self, faces, device):
        self.device = resolve(device)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.triangles = wp.array(self.faces, dtype=wp.vec3i, device=self.device)
        self.mesh = None

    def count(self, vertices):
        """Pairs of triangles sharing no vertex that cross, at ``vertices (V, 3)``."""
        if self.mesh is None:
            self.centre = 0.5 * np.add(*bounding_box(vertices))
            points = wp.array((vertices - self.centre).astype(np.float32), dtype=wp.vec3, device=self.device)
            self.mesh = wp.Mesh(points=points, indices=wp.array(self.faces.ravel(), dtype=wp.int32, device=self.device))
        else:
            self.mesh.points.assign((vertices - self.centre).astype(np.float32))
            self.mesh.refit()
        out = wp.zeros(len(self.faces), dtype=wp.int32, device=self.device)
        kernel = intersect.count_self_intersections

        def launch_range(a, b):
            launch(kernel, b - a, [self.mesh.id, self.mesh.points, self.triangles, a], [out], self.device)

        launch_split(kernel, len(self.faces), launch_range, self.device, items_per_unit=BVH_QUERY_ITEMS)
        return int(out.numpy().sum())
