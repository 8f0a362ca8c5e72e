"""Validity of in-betweens: :func:`check` (NaNs, degenerate and reversing triangles,
self-intersections, volume and area over time).

Self-intersections are found incrementally over time: between two times every vertex's
motion is bounded, and a pair of triangles whose bounding boxes are farther apart than the
two triangles can have moved since is not tested again (:class:`SelfIntersectionsOverTime`).
The result is the same as testing every time afresh (:func:`_exhaustive_check`, kept as
the reference the tests compare with).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from kernels import intersect, validity

from .api import check_times
from .search import bounding_box
from .log import timed
from .device import BVH_QUERY_ITEMS, cpu_parts, launch, launch_items, launch_split, resolve, run_parts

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


#: Triangles per thread of the per-time sums (one fixed order of summation per block).
SUM_BLOCK = 4096
#: A window of the incremental self-intersection test ends once a vertex may have moved this
#: many median edge lengths (of the first finite time) since it began, or after WINDOW_FRAMES
#: times: longer windows query the tree less often but find more candidate pairs (measured
#: best in benchmarks/bench_check.py among 0.1 to 2).
WINDOW_EDGES = 0.5
WINDOW_FRAMES = 64
#: Pairs whose boxes are within this fraction of the bounding-box diagonal (of the first
#: time), or FLOAT32_MARGIN of the farthest coordinate from its centre, are tested exactly:
#: far more than float32 rounding, so no pair the exhaustive test counts is skipped.
GAP_MARGIN = 1e-5
FLOAT32_MARGIN = 1e-6


@timed("checking the in-betweens")
def check(morph: Morph, times: Times, device: DeviceLike = None, progress: bool = False) -> CheckReport:
    """Check the in-betweens of ``morph`` at ``times`` (in [0, 1]); returns a CheckReport.

    Per-time sums run as one Warp kernel over (time, block of triangles). Self-intersections
    are tested incrementally over the times in the order given
    (:class:`SelfIntersectionsOverTime`); the counts are those of testing every time afresh.
    ``progress`` shows a tqdm bar on stderr (over the times) when the check runs long.
    """
    times = check_times(times, getattr(morph, "extrapolate", False))
    device = resolve(morph.device if device is None else device)
    faces = np.asarray(morph.faces)
    vertices = np.ascontiguousarray(morph.vertices(times), dtype=np.float64)
    finite = np.isfinite(vertices).all(axis=2)
    points = wp.array(vertices, dtype=wp.vec3d, device=device, copy=not device.is_cpu)  # on the CPU, shared
    degenerate, flips, volume, area = triangle_sums(points, faces, _diagonal(vertices, finite), device)
    crossings = SelfIntersectionsOverTime(faces, device).count(vertices, finite.all(axis=1), progress, points)
    return CheckReport(times, (~finite).sum(axis=1), degenerate, flips, crossings, volume, area)


def _diagonal(vertices, finite):
    """The bounding-box diagonal of all ``vertices (T, V, 3)`` over all times, 1.0 where any
    is not finite (degenerate areas are then judged against a unit size)."""
    if not finite.all():
        return 1.0
    lo, hi = bounding_box(vertices)
    return float(np.linalg.norm(hi - lo))


def triangle_sums(points, faces, diagonal, device):
    """Per time of ``points``, a Warp ``vec3d`` array of shape (T, V): degenerate triangles
    (area at or below 1e-12 ``diagonal``²), reversing triangles (normal turned by more than 90 degrees since the
    previous time, neither degenerate; 0 at the first), enclosed volume and area; ``(T,)``
    int64, int64, float64, float64."""
    count, blocks = points.shape[0], -(-len(faces) // SUM_BLOCK)
    triangles = wp.array(np.ascontiguousarray(faces, dtype=np.int32), dtype=wp.vec3i, device=device)
    outs = [wp.zeros((count, blocks), dtype=dtype, device=device)
            for dtype in (wp.int32, wp.int32, wp.float64, wp.float64)]
    launch_items(validity.triangle_sums, count * blocks, [points, triangles, SUM_BLOCK, 1e-12 * diagonal**2],
                 outs, device, items_per_unit=SUM_BLOCK)
    small, flips, volume, area = (out.numpy() for out in outs)
    return (small.sum(axis=1, dtype=np.int64), flips.sum(axis=1, dtype=np.int64), volume.sum(axis=1),
            area.sum(axis=1))


class SelfIntersectionsOverTime:
    """Counts crossing triangle pairs of one topology at a sequence of vertex positions,
    incrementally.

    Each vertex's motion from one time to the next is bounded by its displacement less a
    translation shared by all vertices (one translation of everything moves no triangle
    towards another), and summed over the times; a triangle can move no farther than its
    vertices' summed motions. The times are cut into windows in which no vertex moves more
    than WINDOW_EDGES median edge lengths. In each, a Warp BVH of the triangles' boxes at
    the window's first time, each grown by how far the triangle can move in the window
    (built once, refitted for the next windows), gives the candidate pairs; a pair whose
    bounding boxes (or, where those overlap, a separating axis) are ``gap`` apart at one time
    is not looked at again until the two triangles' motions since then reach the gap. Pairs are
    tested exactly as the exhaustive test does (float32 positions centred on the first
    finite time, :func:`kernels.intersect.triangles_cross`), so the counts are the same.
    """

    def __init__(self, faces, device):
        self.device = resolve(device)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.triangles = wp.array(self.faces, dtype=wp.vec3i, device=self.device)
        self.bvh = None

    def count(self, vertices, finite, progress=False, points=None):
        """``(T,) int64``: pairs of triangles sharing no vertex that cross at each time of
        ``vertices (T, V, 3) float64``; 0 at times whose ``finite (T,) bool`` is False.
        ``points`` is ``vertices`` as a Warp ``vec3d`` array on the device, if made already."""
        from tqdm import tqdm

        out = np.zeros(len(vertices), dtype=np.int64)
        if not finite.any() or not len(self.faces):
            return out
        start = int(np.flatnonzero(finite)[0])
        lo, hi = bounding_box(vertices[start])
        self.centre = 0.5 * (lo + hi)
        # Beyond float32 rounding of the points, however far from the centre they go.
        reach_lo, reach_hi = bounding_box(vertices[finite])
        extent = float(np.abs(np.concatenate([reach_lo, reach_hi]) - np.concatenate([self.centre, self.centre])).max())
        self.margin = max(GAP_MARGIN * float(np.linalg.norm(hi - lo)), FLOAT32_MARGIN * extent, 1e-30)
        edges = vertices[start][self.faces[:, 1]] - vertices[start][self.faces[:, 0]]
        delta = WINDOW_EDGES * float(np.median(np.linalg.norm(edges, axis=1)))
        summed = self._summed_motion(vertices, points)
        # Summed, each step's largest motion bounds any vertex's motion over the steps.
        largest = np.concatenate([[0.0], np.cumsum(np.diff(summed, axis=1).max(axis=0))])
        with tqdm(total=len(vertices), desc="checking", unit="frame", disable=None if progress else True,
                  delay=1.0, leave=False) as bar:
            for a, b in _runs(finite):
                first = a
                while first < b:
                    reached = largest[first + 1:min(first + WINDOW_FRAMES, b)] - largest[first]
                    stop = first + 1 + int(np.searchsorted(reached, delta, side="right"))
                    out[first:stop] = self._window(vertices[first:stop], summed[:, first:stop])
                    bar.update(stop - first)
                    first = stop
            bar.update(len(vertices) - bar.n)
        return out

    def _summed_motion(self, vertices, points):
        """``(V, T) float64``: each vertex's motion summed up to each time (kernels.intersect.summed_motion)."""
        device = self.device
        if points is None:
            points = wp.array(vertices, dtype=wp.vec3d, device=device)
        # The translation nearest (in the max norm) to the displacements of a sample of the vertices.
        sample = vertices[:, ::max(1, vertices.shape[1] // 512)]
        steps = np.diff(sample, axis=0)
        shared = np.zeros((len(vertices), 3))
        shared[1:] = 0.5 * (steps.min(axis=1) + steps.max(axis=1))
        out = wp.empty((vertices.shape[1], len(vertices)), dtype=wp.float64, device=device)
        launch_items(intersect.summed_motion, vertices.shape[1],
                     [points, wp.array(shared, dtype=wp.vec3d, device=device)], [out], device,
                     items_per_unit=len(vertices))
        return out.numpy()

    def _window(self, vertices, summed):
        """``(W,) int64`` crossing pairs at each time of one window, its ``vertices (W, V, 3)``
        and its vertices' ``summed (V, W)`` motions (from any origin)."""
        device = self.device
        points = (vertices - self.centre).astype(np.float32)
        motion = np.ascontiguousarray(summed - summed[:, :1])
        corners = points[0][self.faces]
        grow = (motion[:, -1][self.faces].max(axis=1) + self.margin).astype(np.float32)[:, None]
        lower, upper = corners.min(axis=1) - grow, corners.max(axis=1) + grow
        if self.bvh is None:
            self.lower = wp.array(lower, dtype=wp.vec3, device=device)
            self.upper = wp.array(upper, dtype=wp.vec3, device=device)
            self.bvh = wp.Bvh(self.lower, self.upper)
        else:  # the triangles stay near their neighbours: refitting keeps the tree good
            self.lower.assign(lower)
            self.upper.assign(upper)
            self.bvh.refit()
        bvh, lower, upper = self.bvh, self.lower, self.upper
        # Vertex-major: a pair is followed through the window's times, each vertex's in a row.
        points = wp.array(np.ascontiguousarray(points.transpose(1, 0, 2)), dtype=wp.vec3, device=device)
        motion = wp.array(motion, dtype=wp.float64, device=device)
        kernel = intersect.count_self_intersections_over_frames
        parts = cpu_parts(len(self.faces), device, items_per_unit=BVH_QUERY_ITEMS)
        # One row of counts per range of triangles: CPU ranges run at once, and their
        # atomic adds would race on one row.
        counts = wp.zeros((len(parts), points.shape[1]), dtype=wp.int32, device=device)

        def launch_part(index, a, b):
            launch(kernel, b - a, [bvh.id, lower, upper, points, motion, self.triangles, self.margin, a],
                   [counts[index]], device)

        run_parts(kernel, parts, launch_part, device)
        return counts.numpy().sum(axis=0, dtype=np.int64)


def _runs(finite):
    """``[(a, b), ...]``: the runs of consecutive True in ``finite (T,) bool``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def _exhaustive_check(morph: Morph, times: Times, device: DeviceLike = None) -> CheckReport:
    """:func:`check` as it was first made, every time tested afresh: the reference the
    incremental check is held to (in numpy, and a BVH refitted for each time)."""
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
