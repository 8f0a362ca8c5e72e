"""Validity of in-betweens: :func:`check` (NaNs, degenerate and reversing triangles,
self-intersections, volume and area over time).

Self-intersections are found incrementally over time: how far nearby triangles can move
relative to each other between two times is bounded cluster by cluster, and a pair of
triangles farther apart than that is not tested again until the bound has grown as large
(:class:`SelfIntersectionsOverTime`).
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
from .device import BVH_QUERY_ITEMS, cpu_parts, launch, launch_items, launch_split, resolve, run_parts, zeros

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
#: The incremental self-intersection test bounds how triangles move relative to each other
#: by clusters: cubes of CLUSTER_EDGES median edge lengths (of the first finite time), each
#: triangle in the one holding its centroid. Smaller clusters bound the motion of nearby
#: triangles more tightly but list more pairs of clusters (measured in benchmarks/bench_check.py).
CLUSTER_EDGES = 2.0
#: A window of the test spans at most WINDOW_FRAMES times, and ends sooner once the triangles
#: of most pairs of clusters that meet (WINDOW_SHARE of them) may have moved WINDOW_EDGES
#: median edge lengths relative to each other: longer windows look at each nearby pair of
#: triangles less often, but find more candidate pairs.
WINDOW_FRAMES = 64
WINDOW_EDGES = 2.0
WINDOW_SHARE = 0.9
#: The share is judged on at most this many pairs of clusters (evenly strided over them).
QUANTILE_PAIRS = 4096
#: Pairs whose boxes are within this fraction of the bounding-box diagonal (of the first
#: time), or FLOAT32_MARGIN of the farthest coordinate from its centre, are tested exactly:
#: far more than float32 rounding, so no pair the exhaustive test counts is skipped.
GAP_MARGIN = 1e-5
FLOAT32_MARGIN = 1e-6


#: The in-betweens the check holds at once, in bytes of float64 positions: a longer
#: sequence is checked in chunks of times (with the same counts), so that its memory does
#: not grow with the number of frames.
CHUNK_BYTES = 512 << 20


@timed("checking the in-betweens")
def check(morph: Morph, times: Times, device: DeviceLike = None, progress: bool = False) -> CheckReport:
    """Check the in-betweens of ``morph`` at ``times`` (in [0, 1]); returns a CheckReport.

    Per-time sums run as one Warp kernel over (time, block of triangles). Self-intersections
    are tested incrementally over the times in the order given
    (:class:`SelfIntersectionsOverTime`); the counts are those of testing every time afresh.
    ``progress`` shows a tqdm bar on stderr (over the times) when the check runs long.
    In-betweens of more than :data:`CHUNK_BYTES` are computed and checked a chunk of times
    at a time (twice: the box of all of them comes first).
    """
    from tqdm import tqdm

    times = check_times(times, getattr(morph, "extrapolate", False))
    device = resolve(morph.device if device is None else device)
    faces = np.asarray(morph.faces)
    count = int(faces.max()) + 1 if faces.size else 1  # the vertices of a time, for the size of a chunk
    chunk = max(2, CHUNK_BYTES // (24 * count))
    spans = [(a, min(a + chunk, len(times))) for a in range(0, len(times), chunk)]
    at = [None] * len(spans)  # the in-betweens of each span, kept where there is only one

    def points_of(a, b):
        vertices = np.ascontiguousarray(morph.vertices(times[a:b]), dtype=np.float64)
        return vertices, wp.array(vertices, dtype=wp.vec3d, device=device, copy=not device.is_cpu)  # CPU: shared

    nonfinite, lower, upper, reference = [], [], [], None
    for index, (a, b) in enumerate(spans):
        vertices, points = points_of(a, b)
        counts, low, high = vertex_boxes(points, device)
        nonfinite.append(counts)
        lower.append(low)
        upper.append(high)
        if reference is None and np.any(counts == 0):
            reference = vertices[int(np.flatnonzero(counts == 0)[0])].copy()
        if len(spans) == 1:
            at[index] = vertices, points
    nonfinite = np.concatenate(nonfinite)
    diagonal = _diagonal(nonfinite, np.min(lower, axis=0), np.max(upper, axis=0))
    centre = None if reference is None else 0.5 * np.add(*bounding_box(reference))
    sums = [np.zeros(len(times), dtype=dtype) for dtype in (np.int64, np.int64, np.float64, np.float64)]
    crossings = np.zeros(len(times), dtype=np.int64)
    with tqdm(total=len(times), desc="checking", unit="frame", disable=None if progress else True, delay=1.0,
              leave=False) as bar:
        for index, (a, b) in enumerate(spans):
            # A chunk after the first starts a time early: reversing triangles compare with it.
            lead = 1 if a > 0 else 0
            vertices, points = at[index] if at[index] is not None else points_of(a - lead, b)
            for total, part in zip(sums, triangle_sums(points, faces, diagonal, device)):
                total[a:b] = part[lead:]
            crossings[a:b] = SelfIntersectionsOverTime(faces, device).count(
                vertices[lead:], nonfinite[a:b] == 0, points=points[lead:], centre=centre, bar=bar)
    degenerate, flips, volume, area = sums
    return CheckReport(times, nonfinite, degenerate, flips, crossings, volume, area)


def vertex_boxes(points, device):
    """Of ``points``, a Warp ``vec3d`` array of shape (T, V): per time the vertices with a NaN
    or infinite coordinate, ``(T,) int64``, and the box ``(lower (3,), upper (3,))`` of the
    finite ones over all times (lower above upper where there are none). One pass over the
    points, in place of numpy's several (a mask as large as them, then a copy)."""
    count, blocks = points.shape[0], -(-points.shape[1] // SUM_BLOCK)
    outs = [wp.zeros((count, blocks), dtype=dtype, device=device) for dtype in (wp.int32, wp.vec3d, wp.vec3d)]
    launch_items(validity.vertex_sums, count * blocks, [points, SUM_BLOCK], outs, device, items_per_unit=SUM_BLOCK)
    nonfinite, lower, upper = (out.numpy() for out in outs)
    lower, upper = lower.reshape(-1, 3), upper.reshape(-1, 3)
    if not len(lower):
        return nonfinite.sum(axis=1, dtype=np.int64), np.full(3, 1e308), np.full(3, -1e308)
    return nonfinite.sum(axis=1, dtype=np.int64), lower.min(axis=0), upper.max(axis=0)


def vertex_sums(points, device):
    """Of ``points``, a Warp ``vec3d`` array of shape (T, V): per time the vertices with a NaN
    or infinite coordinate, ``(T,) int64``, and the bounding-box diagonal over all times, 1.0
    where any is not finite (degenerate areas are then judged against a unit size)."""
    nonfinite, lower, upper = vertex_boxes(points, device)
    return nonfinite, _diagonal(nonfinite, lower, upper)


def _diagonal(nonfinite, lower, upper):
    """The diagonal of the box ``lower, upper (3,)`` of every time's vertices, 1.0 where any
    of them is not finite (``nonfinite (T,)``) or there are none."""
    if nonfinite.any() or np.any(upper < lower):
        return 1.0
    return float(np.linalg.norm(upper - lower))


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

    Two nearby triangles of one in-between move almost alike from one time to the next:
    what can bring them together is how they move relative to each other, a small fraction
    of how far they move. The triangles are grouped in clusters (cubes of CLUSTER_EDGES
    median edge lengths at the first finite time). Within a window of times, two triangles
    can only meet where their clusters' boxes meet at one of its times; for such a pair of
    clusters, each step's displacements of all their vertices lie within a box, so along a
    unit axis the shadows of two of their triangles move by amounts at most that box's
    extents (weighted by the axis' absolute components) apart: summed over the steps, a
    bound along x, y and z on how far a gap between them can close.

    In each window the pairs of clusters that meet come from a Warp BVH of the clusters'
    boxes over the window; within each such pair of clusters, the candidate pairs of
    triangles are those whose boxes at the window's first time, grown by that bound, meet.
    A pair parted along an axis (of their bounding boxes, or a separating axis) at one time
    is not looked at again until the bound along that axis has grown as large as the gap.
    Pairs are tested exactly as the exhaustive test does (float32 positions centred on the
    first finite time, :func:`kernels.intersect.triangles_cross`), so the counts are the same.
    """

    def __init__(self, faces, device):
        self.device = resolve(device)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.cluster_bvh = None
        self._bound_buffer = None  # see _bound_rows

    def count(self, vertices, finite, progress=False, points=None, centre=None, bar=None):
        """``(T,) int64``: pairs of triangles sharing no vertex that cross at each time of
        ``vertices (T, V, 3) float64``; 0 at times whose ``finite (T,) bool`` is False.
        ``points`` is ``vertices`` as a Warp ``vec3d`` array on the device, where the caller
        has made it already (on a GPU, one copy of every time fewer). The float32 positions
        are centred on ``centre`` (3,), by default the centre of the first finite time's box
        (the exhaustive test's, where these are all its times). ``bar``, a tqdm bar, is
        updated as the times are done, in place of one of its own (``progress``)."""
        from tqdm import tqdm

        out = np.zeros(len(vertices), dtype=np.int64)
        if not finite.any() or not len(self.faces):
            if bar is not None:
                bar.update(len(vertices))
            return out
        start = int(np.flatnonzero(finite)[0])
        lo, hi = bounding_box(vertices[start])
        edges = vertices[start][self.faces[:, 1]] - vertices[start][self.faces[:, 0]]
        edge = float(np.median(np.linalg.norm(edges, axis=1)))
        size = CLUSTER_EDGES * edge if edge > 0 else float(np.linalg.norm(hi - lo))
        self._cluster(vertices[start], size if size > 0 else 1.0)
        device = self.device
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        # Every time at once, on the CPU without a copy.
        self.points = points if points is not None else wp.array(self.vertices, dtype=wp.vec3d, device=device,
                                                                  copy=not device.is_cpu)
        self.centre = 0.5 * (lo + hi) if centre is None else np.asarray(centre, dtype=np.float64)
        self.cluster_bvh = None  # the clusters are this call's
        # Read at random (a pair at the times it is looked at): in large pages where the system
        # offers them. The boxes and motions of the clusters are those of these very points.
        self.points32 = zeros(vertices.shape[:2], wp.vec3, device)
        launch_items(intersect.centred_float32, vertices.shape[1], [self.points, wp.vec3d(*self.centre)],
                     [self.points32], device, items_per_unit=len(vertices))
        self.boxes = self._cluster_boxes()
        # Beyond float32 rounding of the points, however far from the centre they go.
        # (The largest magnitude of each time's rows of boxes: contiguous, so quick to reduce.)
        extent = float(max(np.abs(box.numpy().reshape(len(vertices), -1)).max(axis=1)[finite].max()
                           for box in self.boxes[:2]))
        self.margin = max(GAP_MARGIN * float(np.linalg.norm(hi - lo)), FLOAT32_MARGIN * extent, 1e-30)
        if bar is not None:
            self._windows(finite, edge, out, bar)
            return out
        with tqdm(total=len(vertices), desc="checking", unit="frame", disable=None if progress else True,
                  delay=1.0, leave=False) as own:
            self._windows(finite, edge, out, own)
        return out

    def _windows(self, finite, edge, out, bar):
        """Count the crossings of every run of finite times into ``out``, a window at a time,
        updating ``bar`` by the times done (the non-finite ones too)."""
        done = 0
        for a, b in _runs(finite):
            bar.update(a - done)
            first = a
            while first < b:
                stop, groups, bound = self._relative_motion(first, min(first + WINDOW_FRAMES, b), WINDOW_EDGES * edge)
                out[first:stop] = self._window(first, groups, bound)
                bar.update(stop - first)
                first = stop
            done = b
        bar.update(len(finite) - done)

    def _cluster(self, vertices, size):
        """Each triangle's cluster by its centroid in ``vertices (V, 3)`` in cubes of ``size``
        (clusters numbered 0 .. C-1): the triangles ordered by cluster (``self.sorted``, Warp
        ``vec3i``, cluster c's from ``self.cluster_start[c]``, ``(C + 1,)`` with the end), and
        each cluster's vertices (``self.members``, Warp int32, one cluster after the other,
        cluster c's from ``self.member_start[c]``, ``(C + 1,)``)."""
        device = self.device
        centroids = vertices[self.faces].mean(axis=1)
        cells = np.floor((centroids - centroids.min(axis=0)) / size).astype(np.int64)
        span = cells.max(axis=0) + 1
        _, cluster = np.unique((cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2], return_inverse=True)
        self.clusters = int(cluster.max()) + 1
        order = np.argsort(cluster, kind="stable")
        self.cluster_start = np.searchsorted(cluster[order], np.arange(self.clusters + 1)).astype(np.int32)
        self.sorted_faces = self.faces[order]
        self.sorted = wp.array(self.sorted_faces, dtype=wp.vec3i, device=device)
        self.cluster_start_wp = wp.array(self.cluster_start, dtype=wp.int32, device=device)
        count = len(vertices)
        pairs = np.unique(np.repeat(cluster.ravel().astype(np.int64), 3) * count + self.faces.ravel())
        self.members = wp.array((pairs % count).astype(np.int32), dtype=wp.int32, device=device)
        self.member_start = wp.array(np.searchsorted(pairs // count, np.arange(self.clusters + 1)).astype(np.int32),
                                     dtype=wp.int32, device=device)

    def _cluster_boxes(self):
        """Warp ``vec3d`` arrays ``(lower, upper)`` of shape (T, C), the box of each cluster's
        vertices (float32, centred) at each time, and ``(step_lower, step_upper)`` of shape (T - 1, C), the box
        of their displacements from each time to the next (NaN at non-finite times)."""
        device = self.device
        count = self.points32.shape[0]
        outs = [wp.empty((count, self.clusters), dtype=wp.vec3d, device=device) for _ in range(2)]
        outs += [wp.empty((max(count - 1, 0), self.clusters), dtype=wp.vec3d, device=device) for _ in range(2)]
        launch_items(intersect.cluster_boxes, count * self.clusters, [self.points32, self.members, self.member_start],
                     outs, device, items_per_unit=len(self.faces) / self.clusters)
        return outs

    def _relative_motion(self, first, last, limit):
        """The window from time ``first``: ``(stop, groups, bound)``. ``stop`` (at most
        ``last``) ends it; ``groups (G, 2) int64`` are the pairs of clusters (p <= q) whose
        boxes meet (within the margin) at one of its times, sorted; ``bound``, a Warp ``vec3d``
        array of shape (G, W) (W = stop - first), bounds, along x, y and z, how far the motions of a pair of clusters
        from the window's first time to each can close a gap between two of their triangles."""
        device = self.device
        lower, upper, step_lower, step_upper = self.boxes
        groups = self._meeting_clusters(lower[first:last], upper[first:last])
        bound = self._bound_rows(len(groups))[:, :last - first]
        launch_items(intersect.cluster_pair_bounds, len(groups),
                     [step_lower, step_upper, wp.array(groups.astype(np.int32), dtype=wp.vec2i, device=device), first],
                     [bound], device, items_per_unit=last - first)
        # The window ends once the triangles of most pairs of clusters may have moved
        # ``limit`` relative to each other (the first step always counts).
        stop = max(2, _frames_within(bound.numpy(), limit)) if last - first > 1 else 1
        return first + stop, groups, bound[:, :stop]

    def _bound_rows(self, count):
        """A Warp ``vec3d`` array of ``count`` rows of WINDOW_FRAMES, a view of one kept from
        window to window (made anew only to grow): the bounds of a window are tens of
        megabytes, and memory fresh from the system costs a page fault a page."""
        rows = self._bound_buffer
        if rows is None or rows.shape[0] < count:
            size = max(count, int(1.25 * rows.shape[0]) if rows is not None else count)
            self._bound_buffer = rows = wp.empty((size, WINDOW_FRAMES), dtype=wp.vec3d, device=self.device)
        return rows[:count]

    def _meeting_clusters(self, lower, upper):
        """``(G, 2) int64``, sorted: the pairs of clusters (p <= q) whose boxes ``lower, upper``
        (Warp ``vec3d``, (W, C)) meet within the margin at one of the W times (a tree of the
        boxes over all W times finds the candidates; each is then checked time by time)."""
        device = self.device
        # Grown by the margin once more: the float32 boxes hold the float64 ones.
        swept_lower = wp.array((lower.numpy().min(axis=0) - 2 * self.margin).astype(np.float32), dtype=wp.vec3,
                               device=device)
        swept_upper = wp.array((upper.numpy().max(axis=0) + 2 * self.margin).astype(np.float32), dtype=wp.vec3,
                               device=device)
        if self.cluster_bvh is None:
            self.cluster_bvh = wp.Bvh(swept_lower, swept_upper)
        else:
            self.cluster_bvh.lowers.assign(swept_lower)
            self.cluster_bvh.uppers.assign(swept_upper)
            self.cluster_bvh.refit()
        bvh = self.cluster_bvh
        # The tree's candidates are counted first, for the room each cluster's partners may
        # take; they are then tested time by time once, into that room.
        room = wp.zeros(self.clusters, dtype=wp.int32, device=device)
        launch_items(intersect.candidate_boxes, self.clusters, [bvh.id, bvh.lowers, bvh.uppers], [room], device,
                     items_per_unit=BVH_QUERY_ITEMS)
        room = room.numpy()
        start = np.concatenate([[0], np.cumsum(room)[:-1]]).astype(np.int32)
        starts = wp.array(start, dtype=wp.int32, device=device)
        inputs = [bvh.id, bvh.lowers, bvh.uppers, lower, upper, self.margin, starts]
        counts = wp.zeros(self.clusters, dtype=wp.int32, device=device)
        partner = wp.zeros(int(room.sum()), dtype=wp.int32, device=device)
        launch_items(intersect.meeting_boxes, self.clusters, inputs, [counts, partner], device,
                     items_per_unit=BVH_QUERY_ITEMS * lower.shape[0])
        count = counts.numpy()
        kept = np.arange(len(partner)) - np.repeat(start, room) < np.repeat(count, room)
        keys = np.sort(np.repeat(np.arange(self.clusters, dtype=np.int64), count) * self.clusters
                       + partner.numpy()[kept])
        return np.stack([keys // self.clusters, keys % self.clusters], axis=1)

    def _window(self, first, groups, bound):
        """``(W,) int64`` crossing pairs at each time of the window from time ``first``, with
        the pairs of clusters that may meet in it and their ``bound`` (Warp ``vec3d``, (G, W), as
        :meth:`_relative_motion` gives them): one kernel item per pair of clusters and
        triangle of the first (:func:`kernels.intersect.count_self_intersections_over_frames`)."""
        device = self.device
        # The float32 positions the kernel reads, made on the host as centred_float32 makes them.
        points = (self.vertices[first] - self.centre).astype(np.float32)
        corners = [points[self.sorted_faces[:, c]] for c in range(3)]
        sizes = np.diff(self.cluster_start)[groups[:, 0]]
        item_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)
        items = int(item_start[-1])
        arrays = [self.points32, first, bound,
                  wp.array(groups.astype(np.int32), dtype=wp.vec2i, device=device),
                  wp.array(np.repeat(np.arange(len(groups), dtype=np.int32), sizes), dtype=wp.int32, device=device),
                  wp.array(item_start[:-1], dtype=wp.int32, device=device), self.cluster_start_wp, self.sorted,
                  wp.array(np.minimum(np.minimum(*corners[:2]), corners[2]), dtype=wp.vec3, device=device),
                  wp.array(np.maximum(np.maximum(*corners[:2]), corners[2]), dtype=wp.vec3, device=device), self.margin]
        kernel = intersect.count_self_intersections_over_frames
        parts = cpu_parts(items, device, items_per_unit=BVH_QUERY_ITEMS)
        # One row of counts per range of items: CPU ranges run at once, and their atomic
        # adds would race on one row.
        counts = wp.zeros((len(parts), bound.shape[1]), dtype=wp.int32, device=device)

        def launch_part(index, a, b):
            launch(kernel, b - a, [*arrays, a], [counts[index]], device)

        run_parts(kernel, parts, launch_part, device)
        return counts.numpy().sum(axis=0, dtype=np.int64)


def _frames_within(bound, limit):
    """How many frames k of ``bound (G, W, 3)`` (each pair of clusters' closing along x, y
    and z, nondecreasing in k) have the WINDOW_SHARE quantile over the pairs of how far
    their triangles may have moved relative to each other (half the length of the closing)
    at most ``limit``: those quantiles grow with k. They are taken over at most
    QUANTILE_PAIRS pairs, evenly strided: the window's length is a matter of speed only."""
    sample = bound[::max(1, -(-len(bound) // QUANTILE_PAIRS))]
    moved = 0.5 * np.sqrt(np.einsum("gkd,gkd->gk", sample, sample))
    return int(np.count_nonzero(np.quantile(moved, WINDOW_SHARE, axis=0) <= limit))


def _runs(finite):
    """``[(a, b), ...]``: the runs of consecutive True in ``finite (T,) bool``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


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
