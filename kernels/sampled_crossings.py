"""Crossing triangles of one sampled mesh, tested in float64: one thread per triangle.

The BVH (float32, over the vertices relative to a centre) only proposes candidates: each
triangle's box, widened by a margin well above float32 rounding, is queried, and every
candidate sharing no vertex with it is tested exactly on the float64 vertices, with the
tolerance of :mod:`kernels.intersect` (touching is not crossing), so that the slivers
adjustment leaves along sharp edges do not read as crossings.
"""

import warp as wp

from .intersect import shares_vertex, triangles_cross64

wp.set_module_options({"enable_backward": False})

#: Partners of a triangle recorded at most (the count goes on beyond them).
PARTNERS = wp.constant(4)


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
        if shares_vertex(ti, tj):
            continue
        if triangles_cross64(a0, a1, a2, vertices[tj[0]], vertices[tj[1]], vertices[tj[2]]):
            if count < PARTNERS:
                out_partner[i, count] = j
            count += 1
    out_count[i] = count


@wp.kernel
def crossings_of(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    vertices: wp.array(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    corners: wp.array2d(dtype=wp.vec3d),
    corners_of: wp.array(dtype=wp.int32),
    centre: wp.vec3d,
    margin: float,
    first: int,
    out_count: wp.array(dtype=wp.int32),
):
    """For query ``k = first + tid``: how many triangles of the mesh sharing no vertex with
    its triangle ``triangles[corners_of[k]]`` cross the triangle of float64 corners
    ``corners[k]`` (that triangle moved: a vertex of it elsewhere). The BVH's ``points`` are
    the float32 ``vertices - centre``."""
    k = first + wp.tid()
    ti = triangles[corners_of[k]]
    a0 = corners[k, 0]
    a1 = corners[k, 1]
    a2 = corners[k, 2]
    p0 = wp.vec3(a0 - centre)
    p1 = wp.vec3(a1 - centre)
    p2 = wp.vec3(a2 - centre)
    lo = wp.min(wp.min(p0, p1), p2) - wp.vec3(margin, margin, margin)
    hi = wp.max(wp.max(p0, p1), p2) + wp.vec3(margin, margin, margin)
    query = wp.mesh_query_aabb(mesh, lo, hi)
    j = int(0)
    count = int(0)
    while wp.mesh_query_aabb_next(query, j):
        tj = triangles[j]
        if shares_vertex(ti, tj):
            continue
        if triangles_cross64(a0, a1, a2, vertices[tj[0]], vertices[tj[1]], vertices[tj[2]]):
            count += 1
    out_count[k] = count
