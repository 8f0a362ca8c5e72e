"""Self-intersection of a triangle mesh: one thread per triangle, candidates from the BVH."""

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Hits this close to a triangle's border or a segment's ends (in barycentric / segment
#: parameter) do not count: touching is not crossing.
EPS = wp.constant(1.0e-6)


@wp.func
def segment_crosses(p: wp.vec3, q: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Whether segment pq passes through the interior of triangle abc (Möller–Trumbore)."""
    d = q - p
    e1 = b - a
    e2 = c - a
    h = wp.cross(d, e2)
    det = wp.dot(e1, h)
    scale = wp.length(e1) * wp.length(e2) * wp.length(d)
    if wp.abs(det) <= 1.0e-12 * scale:
        return False
    inv = 1.0 / det
    s = p - a
    u = wp.dot(s, h) * inv
    if u <= EPS or u >= 1.0 - EPS:
        return False
    k = wp.cross(s, e1)
    v = wp.dot(d, k) * inv
    if v <= EPS or u + v >= 1.0 - EPS:
        return False
    t = wp.dot(e2, k) * inv
    return t > EPS and t < 1.0 - EPS


@wp.func
def triangles_cross(a0: wp.vec3, a1: wp.vec3, a2: wp.vec3, b0: wp.vec3, b1: wp.vec3, b2: wp.vec3):
    """Two non-coplanar triangles intersect iff an edge of one crosses the other."""
    return (segment_crosses(a0, a1, b0, b1, b2) or segment_crosses(a1, a2, b0, b1, b2)
            or segment_crosses(a2, a0, b0, b1, b2) or segment_crosses(b0, b1, a0, a1, a2)
            or segment_crosses(b1, b2, a0, a1, a2) or segment_crosses(b2, b0, a0, a1, a2))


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
        shared = False
        for m in range(3):
            if tj[m] == ti[0] or tj[m] == ti[1] or tj[m] == ti[2]:
                shared = True
        if shared:
            continue
        if triangles_cross(a0, a1, a2, points[tj[0]], points[tj[1]], points[tj[2]]):
            count += 1
    out_count[i] = count
