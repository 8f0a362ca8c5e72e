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


@wp.func
def closest_on_segment(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d):
    ab = b - a
    t = wp.clamp(wp.dot(p - a, ab) / wp.dot(ab, ab), wp.float64(0.0), wp.float64(1.0))
    return a + t * ab


@wp.kernel
def closest_on_polyline(
    points: wp.array(dtype=wp.vec3d),
    polyline: wp.array(dtype=wp.vec3d),
    block_size: int,
    block_center: wp.array(dtype=wp.vec3d),
    block_radius: wp.array(dtype=wp.float64),
    out_foot: wp.array(dtype=wp.vec3d),
):
    """Closest point on the polyline to each point (the first segment wins ties).

    Segments come in blocks of ``block_size`` with bounding spheres: a block is scanned only
    when its sphere could hold a closer point than the best found so far, starting from the
    block whose sphere's far side is nearest.
    """
    i = wp.tid()
    p = points[i]
    segments = polyline.shape[0] - 1
    blocks = block_center.shape[0]
    start_block = int(0)
    bound = wp.float64(1.0e300)
    for k in range(blocks):
        far = wp.length(p - block_center[k]) + block_radius[k]
        if far < bound:
            bound = far
            start_block = k
    best = wp.float64(1.0e300)
    best_segment = int(0)
    foot = polyline[0]
    for pass_ in range(2):
        for k in range(blocks):
            if (pass_ == 0 and k != start_block) or (pass_ == 1 and k == start_block):
                continue
            near = wp.max(wp.length(p - block_center[k]) - block_radius[k], wp.float64(0.0))
            if near * near > best:
                continue
            for s in range(k * block_size, wp.min((k + 1) * block_size, segments)):
                q = closest_on_segment(p, polyline[s], polyline[s + 1])
                d = wp.dot(p - q, p - q)
                if d < best or (d == best and s < best_segment):
                    best = d
                    best_segment = s
                    foot = q
    out_foot[i] = foot
