"""Closest points on a Warp BVH mesh: one thread per query point."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def closest_faces(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    out_face: wp.array(dtype=wp.int32),
):
    """Index of the triangle closest to each point, -1 where none lies within ``max_dist``."""
    i = wp.tid()
    query = wp.mesh_query_point_no_sign(mesh, points[i], max_dist)
    if query.result:
        out_face[i] = query.face
    else:
        out_face[i] = -1


@wp.kernel
def closest_on_polyline(
    points: wp.array(dtype=wp.vec3d),
    polyline: wp.array(dtype=wp.vec3d),
    out_foot: wp.array(dtype=wp.vec3d),
):
    """Closest point on the polyline to each point (the first segment wins ties)."""
    i = wp.tid()
    p = points[i]
    best = wp.float64(1.0e300)
    foot = polyline[0]
    for s in range(polyline.shape[0] - 1):
        a = polyline[s]
        ab = polyline[s + 1] - a
        t = wp.clamp(wp.dot(p - a, ab) / wp.dot(ab, ab), wp.float64(0.0), wp.float64(1.0))
        q = a + t * ab
        d = wp.dot(p - q, p - q)
        if d < best:
            best = d
            foot = q
    out_foot[i] = foot
