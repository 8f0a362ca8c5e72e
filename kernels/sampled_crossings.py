"""Crossing triangles of one sampled mesh, tested in float64: one thread per triangle.

The BVH (float32, over the vertices relative to a centre) only proposes candidates: each
triangle's box, widened by a margin well above float32 rounding, is queried, and every
candidate sharing no vertex with it is tested exactly on the float64 vertices, with the
tolerance of :mod:`kernels.intersect` (touching is not crossing), so that the slivers
adjustment leaves along sharp edges do not read as crossings.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Hits this close to a triangle's border or a segment's ends do not count (as kernels.intersect).
EPS = wp.constant(wp.float64(1.0e-6))
#: Partners of a triangle recorded at most (the count goes on beyond them).
PARTNERS = wp.constant(4)


@wp.func
def segment_crosses64(p: wp.vec3d, q: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d):
    """Whether segment pq passes through the interior of triangle abc (Möller–Trumbore, float64)."""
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
    if u <= EPS or u >= wp.float64(1.0) - EPS:
        return False
    k = wp.cross(s, e1)
    v = wp.dot(d, k) * inv
    if v <= EPS or u + v >= wp.float64(1.0) - EPS:
        return False
    t = wp.dot(e2, k) * inv
    return t > EPS and t < wp.float64(1.0) - EPS


@wp.func
def triangles_cross64(a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d):
    """Two non-coplanar triangles cross iff an edge of one crosses the other."""
    return (segment_crosses64(a0, a1, b0, b1, b2) or segment_crosses64(a1, a2, b0, b1, b2)
            or segment_crosses64(a2, a0, b0, b1, b2) or segment_crosses64(b0, b1, a0, a1, a2)
            or segment_crosses64(b1, b2, a0, a1, a2) or segment_crosses64(b2, b0, a0, a1, a2))


@wp.kernel
def crossing_partners(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    vertices: wp.array(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    margin: float,
    first: int,
    out_count: wp.array(dtype=wp.int32),
    out_partner: wp.array2d(dtype=wp.int32),
):
    """For triangle ``i = first + tid``: how many triangles j > i sharing no vertex with it
    cross it (``out_count[i]``), and the first :data:`PARTNERS` of them (``out_partner[i]``,
    -1 past the count). ``points`` are the BVH's float32 points, ``vertices`` the float64 ones."""
    i = first + wp.tid()
    ti = triangles[i]
    lo = wp.min(wp.min(points[ti[0]], points[ti[1]]), points[ti[2]]) - wp.vec3(margin, margin, margin)
    hi = wp.max(wp.max(points[ti[0]], points[ti[1]]), points[ti[2]]) + wp.vec3(margin, margin, margin)
    a0 = vertices[ti[0]]
    a1 = vertices[ti[1]]
    a2 = vertices[ti[2]]
    for k in range(PARTNERS):
        out_partner[i, k] = -1
    query = wp.mesh_query_aabb(mesh, lo, hi)
    j = int(0)
    count = int(0)
    while wp.mesh_query_aabb_next(query, j):
        if j <= i:
            continue
        tj = triangles[j]
        shared = False
        for m in range(3):
            if tj[m] == ti[0] or tj[m] == ti[1] or tj[m] == ti[2]:
                shared = True
        if shared:
            continue
        if triangles_cross64(a0, a1, a2, vertices[tj[0]], vertices[tj[1]], vertices[tj[2]]):
            if count < PARTNERS:
                out_partner[i, count] = j
            count += 1
    out_count[i] = count
