"""Self-intersection of a triangle mesh: one thread per triangle, candidates from the BVH."""

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Hits this close to a triangle's border or a segment's ends (in barycentric / segment
#: parameter) do not count: touching is not crossing.
EPS = wp.constant(1.0e-6)


@wp.func
def segment_crosses(p: wp.vec3d, q: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d):
    """Whether segment pq passes through the interior of triangle abc (Möller–Trumbore)."""
    d = q - p
    e1 = b - a
    e2 = c - a
    h = wp.cross(d, e2)
    det = wp.dot(e1, h)
    scale = wp.length(e1) * wp.length(e2) * wp.length(d)
    if wp.abs(det) <= wp.float64(1.0e-12) * scale:
        return False
    inv = wp.float64(1.0) / det
    s = p - a
    u = wp.dot(s, h) * inv
    eps = wp.float64(EPS)
    one = wp.float64(1.0)
    if u <= eps or u >= one - eps:
        return False
    k = wp.cross(s, e1)
    v = wp.dot(d, k) * inv
    if v <= eps or u + v >= one - eps:
        return False
    t = wp.dot(e2, k) * inv
    return t > eps and t < one - eps


@wp.func
def triangles_cross64(a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d):
    """Two non-coplanar triangles intersect iff an edge of one crosses the other (float64)."""
    return (segment_crosses(a0, a1, b0, b1, b2) or segment_crosses(a1, a2, b0, b1, b2)
            or segment_crosses(a2, a0, b0, b1, b2) or segment_crosses(b0, b1, a0, a1, a2)
            or segment_crosses(b1, b2, a0, a1, a2) or segment_crosses(b2, b0, a0, a1, a2))


@wp.func
def triangles_cross(a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """:func:`triangles_cross64` of float32 points (the BVH's): in float32 the parallel test
    cannot tell nearly coplanar neighbours of a flat region apart from a crossing, and such
    pairs were counted."""
    return triangles_cross64(wp.vec3d(a0), wp.vec3d(a1), wp.vec3d(a2), wp.vec3d(b0), wp.vec3d(b1), wp.vec3d(b2))


@wp.func
def shares_vertex(ti: wp.vec3i, tj: wp.vec3i):
    """Whether two triangles have a corner in common (neighbours touch; they do not cross)."""
    for m in range(3):
        if tj[m] == ti[0] or tj[m] == ti[1] or tj[m] == ti[2]:
            return True
    return False


@wp.kernel
def count_self_intersections(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    triangles: wp.array(dtype=wp.vec3i),
    first: int,
    out_count: wp.array(dtype=wp.int32),
):
    """For triangle ``i = first + tid``, how many triangles j > i sharing no vertex with it cross it."""
    i = first + wp.tid()
    ti = triangles[i]
    a0 = points[ti[0]]
    a1 = points[ti[1]]
    a2 = points[ti[2]]
    lo = wp.min(wp.min(a0, a1), a2)
    hi = wp.max(wp.max(a0, a1), a2)
    query = wp.mesh_query_aabb(mesh, lo, hi)
    j = int(0)
    count = int(0)
    while wp.mesh_query_aabb_next(query, j):
        if j <= i:
            continue
        tj = triangles[j]
        if shares_vertex(ti, tj):
            continue
        if triangles_cross(a0, a1, a2, points[tj[0]], points[tj[1]], points[tj[2]]):
            count += 1
    out_count[i] = count


@wp.func
def box_gap(a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """The widest gap, along x, y or z, between the bounding boxes of two triangles (<= 0
    where the boxes overlap): a lower bound on the triangles' distance."""
    lo_a = wp.min(wp.min(a0, a1), a2)
    hi_a = wp.max(wp.max(a0, a1), a2)
    lo_b = wp.min(wp.min(b0, b1), b2)
    hi_b = wp.max(wp.max(b0, b1), b2)
    gap = float(-1.0e30)
    for k in range(3):
        gap = wp.max(gap, wp.max(lo_b[k] - hi_a[k], lo_a[k] - hi_b[k]))
    return gap


@wp.func
def axis_gap(axis: wp.vec3, a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """The gap between the two triangles' shadows on ``axis`` over its length (<= 0 where
    they overlap; -1e30 for a zero axis)."""
    n = wp.length(axis)
    if n <= 0.0:
        return float(-1.0e30)
    pa0 = wp.dot(axis, a0)
    pa1 = wp.dot(axis, a1)
    pa2 = wp.dot(axis, a2)
    pb0 = wp.dot(axis, b0)
    pb1 = wp.dot(axis, b1)
    pb2 = wp.dot(axis, b2)
    lo_a = wp.min(wp.min(pa0, pa1), pa2)
    hi_a = wp.max(wp.max(pa0, pa1), pa2)
    lo_b = wp.min(wp.min(pb0, pb1), pb2)
    hi_b = wp.max(wp.max(pb0, pb1), pb2)
    return wp.max(lo_b - hi_a, lo_a - hi_b) / n


@wp.func
def separation(a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """A lower bound on the distance between two triangles (<= 0 when none is found): the
    widest gap between their shadows on the two normals and on the six directions in a
    triangle's plane across one of its edges, the axes that part nearby triangles of one
    smooth surface."""
    na = wp.cross(a1 - a0, a2 - a0)
    nb = wp.cross(b1 - b0, b2 - b0)
    gap = wp.max(axis_gap(na, a0, a1, a2, b0, b1, b2), axis_gap(nb, a0, a1, a2, b0, b1, b2))
    gap = wp.max(gap, axis_gap(wp.cross(na, a1 - a0), a0, a1, a2, b0, b1, b2))
    gap = wp.max(gap, axis_gap(wp.cross(na, a2 - a1), a0, a1, a2, b0, b1, b2))
    gap = wp.max(gap, axis_gap(wp.cross(na, a0 - a2), a0, a1, a2, b0, b1, b2))
    gap = wp.max(gap, axis_gap(wp.cross(nb, b1 - b0), a0, a1, a2, b0, b1, b2))
    gap = wp.max(gap, axis_gap(wp.cross(nb, b2 - b1), a0, a1, a2, b0, b1, b2))
    return wp.max(gap, axis_gap(wp.cross(nb, b0 - b2), a0, a1, a2, b0, b1, b2))


@wp.func
def reach(motion: wp.array2d(dtype=wp.float64), t: wp.vec3i, a: int, b: int):
    """How far triangle t can have moved from frame a to frame b: its vertices' largest
    summed motion between them (``motion[v, k]``: vertex v's summed motion up to frame k)."""
    r = motion[t[0], b] - motion[t[0], a]
    r = wp.max(r, motion[t[1], b] - motion[t[1], a])
    return wp.max(r, motion[t[2], b] - motion[t[2], a])


@wp.func
def next_reachable(motion: wp.array2d(dtype=wp.float64), ti: wp.vec3i, tj: wp.vec3i, k: int, frames: int,
                   gap: float):
    """The first frame after k at which triangles ti and tj, ``gap`` apart at frame k, can
    have moved far enough to meet (``frames`` if none of the window's frames can): a binary
    search, the summed motions growing with the frame."""
    need = wp.float64(gap)
    lo = k  # frames in (k, lo] cannot meet
    hi = frames  # the answer lies in (lo, hi]
    while hi - lo > 1:
        mid = (lo + hi) / 2
        if reach(motion, ti, k, mid) + reach(motion, tj, k, mid) >= need:
            hi = mid
        else:
            lo = mid
    return hi


@wp.kernel
def count_self_intersections_over_frames(
    bvh: wp.uint64,
    reach_lower: wp.array(dtype=wp.vec3),
    reach_upper: wp.array(dtype=wp.vec3),
    points: wp.array2d(dtype=wp.vec3),
    motion: wp.array2d(dtype=wp.float64),
    triangles: wp.array(dtype=wp.vec3i),
    margin: float,
    first: int,
    out_count: wp.array(dtype=wp.int32),
):
    """For triangle ``i = first + tid`` and each frame k of a window (``points[v, k]``: vertex v at the window's time k), how
    many triangles j > i sharing no vertex with it cross it, added to ``out_count[k]``.

    Candidates j are those whose boxes over the window (``reach_lower/upper``: the box at the
    window's first frame grown by how far the triangle can move in it, kept in ``bvh``) meet
    i's. A pair is tested (:func:`triangles_cross`, as in :func:`count_self_intersections`)
    only at frames where its bounding boxes are within ``margin``; a pair ``gap`` apart at
    frame k (by their boxes, or where they overlap and the pair does not cross, by
    :func:`separation`) is next looked at once the two triangles' summed motions since k
    reach the gap.
    """
    i = first + wp.tid()
    ti = triangles[i]
    frames = points.shape[1]
    query = wp.bvh_query_aabb(bvh, reach_lower[i], reach_upper[i])
    j = int(0)
    while wp.bvh_query_next(query, j):
        if j <= i:
            continue
        tj = triangles[j]
        if shares_vertex(ti, tj):
            continue
        k = int(0)
        while k < frames:
            a0 = points[ti[0], k]
            a1 = points[ti[1], k]
            a2 = points[ti[2], k]
            b0 = points[tj[0], k]
            b1 = points[tj[1], k]
            b2 = points[tj[2], k]
            gap = box_gap(a0, a1, a2, b0, b1, b2) - margin
            if gap <= 0.0:
                if triangles_cross(a0, a1, a2, b0, b1, b2):
                    wp.atomic_add(out_count, k, 1)
                    gap = float(0.0)
                else:
                    gap = separation(a0, a1, a2, b0, b1, b2) - margin
            if gap > 0.0:
                k = next_reachable(motion, ti, tj, k, frames, gap)
            else:
                k += 1


@wp.kernel
def summed_motion(
    points: wp.array2d(dtype=wp.vec3d),
    shared: wp.array(dtype=wp.vec3d),
    first: int,
    out_summed: wp.array2d(dtype=wp.float64),
):
    """``out_summed[v, k]``: vertex v's motion summed over the times up to k (0 at k = 0),
    each step's displacement taken less the translation ``shared[k]`` (any translation
    leaves the triangles' distances as they are). A step from or to a time with a
    non-finite vertex counts as 0: no window of the test spans one. Vertex ``v = first + tid``."""
    v = first + wp.tid()
    total = wp.float64(0.0)
    out_summed[v, 0] = total
    for k in range(1, points.shape[0]):
        step = wp.length(points[k, v] - points[k - 1, v] - shared[k])
        if wp.isfinite(step):
            total += step
        out_summed[v, k] = total
