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
def separating_direction(m: int, na: wp.vec3, nb: wp.vec3, a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3,
                         b1: wp.vec3, b2: wp.vec3):
    """The m-th (0-7) axis that may part two triangles with normals ``na``, ``nb``: the six
    directions in a triangle's plane across one of its edges first (the axes that part
    nearby triangles of one smooth surface), then the two normals (not unit)."""
    if m == 0:
        return wp.cross(na, a1 - a0)
    if m == 1:
        return wp.cross(na, a2 - a1)
    if m == 2:
        return wp.cross(na, a0 - a2)
    if m == 3:
        return wp.cross(nb, b1 - b0)
    if m == 4:
        return wp.cross(nb, b2 - b1)
    if m == 5:
        return wp.cross(nb, b0 - b2)
    if m == 6:
        return na
    return nb


@wp.func
def separation(a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """A lower bound on the distance between two triangles (<= 0 when none is found): the
    widest gap between their shadows on the axes of :func:`separating_direction`."""
    na = wp.cross(a1 - a0, a2 - a0)
    nb = wp.cross(b1 - b0, b2 - b0)
    gap = float(-1.0e30)
    for m in range(8):
        gap = wp.max(gap, axis_gap(separating_direction(m, na, nb, a0, a1, a2, b0, b1, b2), a0, a1, a2, b0, b1, b2))
    return gap


@wp.func
def next_reachable(bound: wp.array2d(dtype=wp.vec3d), group: int, k: int, frames: int, axis: wp.vec3d,
                   gap: wp.float64):
    """The first frame after k at which two triangles of cluster pair ``group``, ``gap`` apart
    along the unit ``axis`` at frame k, can have come close enough to meet (``frames`` if none
    of the window's frames can): a binary search, ``bound[group, m]`` growing with m. Along
    each of x, y and z, the gap between the two triangles' shadows closes by at most
    ``bound[group, m] - bound[group, k]`` from k to m, so along ``axis`` by at most the sum of
    those weighted by the axis' absolute components."""
    weights = wp.vec3d(wp.abs(axis[0]), wp.abs(axis[1]), wp.abs(axis[2]))
    lo = k  # frames in (k, lo] cannot meet
    hi = frames  # the answer lies in (lo, hi]
    base = bound[group, k]
    while hi - lo > 1:
        mid = (lo + hi) / 2
        if wp.dot(weights, bound[group, mid] - base) >= gap:
            hi = mid
        else:
            lo = mid
    return hi


@wp.func
def unit_axis_gap(axis: wp.vec3, a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """``(gap, unit axis)``: :func:`axis_gap` and the axis it was measured along, made unit
    (a zero vector, with a gap of -1e30, for a zero axis)."""
    n = wp.length(axis)
    if n <= 0.0:
        return float(-1.0e30), wp.vec3d()
    return axis_gap(axis, a0, a1, a2, b0, b1, b2), wp.vec3d(axis / n)


@wp.func
def reach(gap: float, axis: wp.vec3d, remaining: wp.vec3d):
    """How far ``gap`` along the unit ``axis`` is from closing in what is left of a window,
    whose motions close a gap along x, y and z by at most ``remaining``: the gap over what
    can close it (infinite where nothing can), at least 1 where it cannot close at all."""
    closing = wp.abs(axis[0]) * remaining[0] + wp.abs(axis[1]) * remaining[1] + wp.abs(axis[2]) * remaining[2]
    g = wp.float64(gap)
    if g >= closing:
        return wp.float64(1.0e300)
    return g / closing


@wp.func
def follow_pair(
    points: wp.array2d(dtype=wp.vec3),
    start: int,
    bound: wp.array2d(dtype=wp.vec3d),
    group: int,
    ti: wp.vec3i,
    tj: wp.vec3i,
    margin: float,
    out_count: wp.array(dtype=wp.int32),
):
    """Follow triangles ti and tj through the W frames of a window (``points[start + k, v]``,
    W the width of ``bound``), adding 1 to ``out_count[k]`` at each frame k where they cross
    (:func:`triangles_cross`, as in :func:`count_self_intersections`). They are tested only at
    frames where no axis parts them by more than ``margin``: the axes of their bounding boxes
    and, where those may close in the window, those of :func:`separating_direction`. A
    pair parted along an axis at frame k is next looked at once the relative motion of their
    pair of clusters ``group`` since k can close that gap (:func:`next_reachable`), along the
    axis that gap holds longest (largest over what can close it)."""
    frames = bound.shape[1]
    last = bound[group, frames - 1]
    zero = wp.float64(0.0)
    k = int(0)
    while k < frames:
        a0 = points[start + k, ti[0]]
        a1 = points[start + k, ti[1]]
        a2 = points[start + k, ti[2]]
        b0 = points[start + k, tj[0]]
        b1 = points[start + k, tj[1]]
        b2 = points[start + k, tj[2]]
        remaining = last - bound[group, k]
        # The bounding boxes' axes first, then the separating axes where those may close.
        lo_a = wp.min(wp.min(a0, a1), a2)
        hi_a = wp.max(wp.max(a0, a1), a2)
        lo_b = wp.min(wp.min(b0, b1), b2)
        hi_b = wp.max(wp.max(b0, b1), b2)
        best = zero
        best_gap = float(0.0)
        best_axis = wp.vec3d()
        for c in range(3):
            gap = wp.max(lo_b[c] - hi_a[c], lo_a[c] - hi_b[c]) - margin
            if gap > 0.0:
                axis = wp.vec3d()
                axis[c] = wp.float64(1.0)
                r = reach(gap, axis, remaining)
                if r > best:
                    best = r
                    best_gap = gap
                    best_axis = axis
        if best < wp.float64(1.0):
            na = wp.cross(a1 - a0, a2 - a0)
            nb = wp.cross(b1 - b0, b2 - b0)
            for m in range(8):
                direction = separating_direction(m, na, nb, a0, a1, a2, b0, b1, b2)
                gap_axis = unit_axis_gap(direction, a0, a1, a2, b0, b1, b2)
                gap = gap_axis[0] - margin
                if gap > 0.0:
                    r = reach(gap, gap_axis[1], remaining)
                    if r > best:
                        best = r
                        best_gap = gap
                        best_axis = gap_axis[1]
                        if best >= wp.float64(1.0):
                            break
        if best >= wp.float64(1.0):
            k = frames
        elif best > zero:
            k = next_reachable(bound, group, k, frames, best_axis, wp.float64(best_gap))
        else:
            if triangles_cross(a0, a1, a2, b0, b1, b2):
                wp.atomic_add(out_count, k, 1)
            k += 1


@wp.kernel
def count_self_intersections_over_frames(
    points: wp.array2d(dtype=wp.vec3),
    start: int,
    bound: wp.array2d(dtype=wp.vec3d),
    groups: wp.array(dtype=wp.vec2i),
    item_group: wp.array(dtype=wp.int32),
    item_start: wp.array(dtype=wp.int32),
    cluster_start: wp.array(dtype=wp.int32),
    triangles: wp.array(dtype=wp.vec3i),
    lower: wp.array(dtype=wp.vec3),
    upper: wp.array(dtype=wp.vec3),
    margin: float,
    first: int,
    out_count: wp.array(dtype=wp.int32),
):
    """For item ``first + tid`` = (pair of clusters g = (p, q), triangle i of cluster p), the
    crossings of i with the triangles j of cluster q (j after i where q = p) sharing no vertex
    with it, at each frame of a window, added to ``out_count`` (:func:`follow_pair`).

    ``triangles`` and their boxes at the window's first frame (``lower, upper``) are ordered
    by cluster, cluster c's from ``cluster_start[c]``; ``item_group[item]`` is g and
    ``item_start[g]`` g's first item. A pair is followed only where the two boxes, each grown
    along x, y and z by how far the two clusters' motions can close a gap along it in the
    window (``bound[g, W - 1]``), meet.
    """
    item = first + wp.tid()
    g = item_group[item]
    pq = groups[g]
    i = cluster_start[pq[0]] + item - item_start[g]
    ti = triangles[i]
    grow = wp.vec3(bound[g, bound.shape[1] - 1]) + wp.vec3(margin, margin, margin)
    lo = lower[i] - grow
    hi = upper[i] + grow
    j0 = cluster_start[pq[1]]
    if pq[1] == pq[0]:
        j0 = i + 1
    for j in range(j0, cluster_start[pq[1] + 1]):
        lj = lower[j]
        uj = upper[j]
        if lj[0] > hi[0] or lj[1] > hi[1] or lj[2] > hi[2] or uj[0] < lo[0] or uj[1] < lo[1] or uj[2] < lo[2]:
            continue
        tj = triangles[j]
        if shares_vertex(ti, tj):
            continue
        follow_pair(points, start, bound, g, ti, tj, margin, out_count)


@wp.kernel
def candidate_boxes(
    bvh: wp.uint64,
    swept_lower: wp.array(dtype=wp.vec3),
    swept_upper: wp.array(dtype=wp.vec3),
    first: int,
    out_count: wp.array(dtype=wp.int32),
):
    """For box ``i = first + tid``: how many boxes j >= i of ``bvh`` (``swept_lower/upper``) meet
    it (``out_count[i]``): the room :func:`meeting_boxes` needs for its partners."""
    i = first + wp.tid()
    query = wp.bvh_query_aabb(bvh, swept_lower[i], swept_upper[i])
    j = int(0)
    count = int(0)
    while wp.bvh_query_next(query, j):
        if j >= i:
            count += 1
    out_count[i] = count


@wp.kernel
def meeting_boxes(
    bvh: wp.uint64,
    swept_lower: wp.array(dtype=wp.vec3),
    swept_upper: wp.array(dtype=wp.vec3),
    lower: wp.array2d(dtype=wp.vec3d),
    upper: wp.array2d(dtype=wp.vec3d),
    margin: float,
    start: wp.array(dtype=wp.int32),
    first: int,
    out_count: wp.array(dtype=wp.int32),
    out_partner: wp.array(dtype=wp.int32),
):
    """For box ``i = first + tid``: the boxes j >= i that meet it, within ``margin``, at one of
    the W times of ``lower, upper [k, i]``, from ``out_partner[start[i]]`` on, in the order
    ``bvh`` gives them, and how many (``out_count[i]``). The candidates are those whose boxes
    over all W times (``swept_lower/upper``, in ``bvh``, at least as large) meet: from
    ``start[i]`` there is room for all of them (:func:`candidate_boxes`)."""
    i = first + wp.tid()
    query = wp.bvh_query_aabb(bvh, swept_lower[i], swept_upper[i])
    gap = wp.float64(margin)
    j = int(0)
    count = int(0)
    while wp.bvh_query_next(query, j):
        if j < i:
            continue
        meet = bool(False)
        for k in range(lower.shape[0]):
            a_lo = lower[k, i]
            a_hi = upper[k, i]
            b_lo = lower[k, j]
            b_hi = upper[k, j]
            if (a_lo[0] <= b_hi[0] + gap and b_lo[0] <= a_hi[0] + gap and a_lo[1] <= b_hi[1] + gap
                    and b_lo[1] <= a_hi[1] + gap and a_lo[2] <= b_hi[2] + gap and b_lo[2] <= a_hi[2] + gap):
                meet = True
                break
        if meet:
            out_partner[start[i] + count] = j
            count += 1
    out_count[i] = count


@wp.kernel
def cluster_boxes(
    points: wp.array2d(dtype=wp.vec3),
    members: wp.array(dtype=wp.int32),
    member_start: wp.array(dtype=wp.int32),
    first: int,
    out_lower: wp.array2d(dtype=wp.vec3d),
    out_upper: wp.array2d(dtype=wp.vec3d),
    out_step_lower: wp.array2d(dtype=wp.vec3d),
    out_step_upper: wp.array2d(dtype=wp.vec3d),
):
    """For item ``first + tid`` = (time k, cluster c) of ``points[k, v]``: the box of cluster c's
    vertices (``members[member_start[c] .. member_start[c + 1] - 1]``) at time k,
    and for k > 0 the box of their displacements from time k - 1 (row k - 1 of the step boxes),
    taken in float64, where the difference of two float32 points is exact."""
    item = first + wp.tid()
    clusters = member_start.shape[0] - 1
    k = item / clusters
    c = item - k * clusters
    big = wp.float32(1.0e30)
    lo = wp.vec3(big, big, big)
    hi = -lo
    huge = wp.float64(1.0e300)
    step_lo = wp.vec3d(huge, huge, huge)
    step_hi = -step_lo
    for m in range(member_start[c], member_start[c + 1]):
        v = members[m]
        p = points[k, v]
        lo = wp.min(lo, p)
        hi = wp.max(hi, p)
        if k > 0:
            d = wp.vec3d(p) - wp.vec3d(points[k - 1, v])
            step_lo = wp.min(step_lo, d)
            step_hi = wp.max(step_hi, d)
    out_lower[k, c] = wp.vec3d(lo)
    out_upper[k, c] = wp.vec3d(hi)
    if k > 0:
        out_step_lower[k - 1, c] = step_lo
        out_step_upper[k - 1, c] = step_hi


@wp.kernel
def cluster_pair_bounds(
    step_lower: wp.array2d(dtype=wp.vec3d),
    step_upper: wp.array2d(dtype=wp.vec3d),
    groups: wp.array(dtype=wp.vec2i),
    start: int,
    first: int,
    out_bound: wp.array2d(dtype=wp.vec3d),
):
    """For pair of clusters ``g = first + tid`` = (p, q) and a window of W frames (W the width
    of ``out_bound``), steps ``start .. start + W - 2`` of ``step_lower/upper[step, c]``:
    ``out_bound[g, k]``, the extents along x, y and z of the boxes holding both clusters'
    steps, summed over the window's first k steps (0 at k = 0). In a step, the shadows on any
    unit axis of two triangles of p and q move by amounts that differ by at most that box's
    extents weighted by the axis' absolute components: a bound on how far a gap between them
    can close."""
    g = first + wp.tid()
    p = groups[g][0]
    q = groups[g][1]
    total = wp.vec3d()
    out_bound[g, 0] = total
    for k in range(1, out_bound.shape[1]):
        s = start + k - 1
        total += wp.max(step_upper[s, p], step_upper[s, q]) - wp.min(step_lower[s, p], step_lower[s, q])
        out_bound[g, k] = total


@wp.kernel
def centred_float32(
    points: wp.array2d(dtype=wp.vec3d),
    centre: wp.vec3d,
    first: int,
    out_points: wp.array2d(dtype=wp.vec3),
):
    """``out_points[k, v] = points[k, v] - centre`` in float32, for vertex ``v = first + tid``
    at every time k."""
    v = first + wp.tid()
    for k in range(points.shape[0]):
        out_points[k, v] = wp.vec3(points[k, v] - centre)
