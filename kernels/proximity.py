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
def box_distance_squared(p: wp.vec3d, lower: wp.vec3d, upper: wp.vec3d):
    zero = wp.float64(0.0)
    d = wp.vec3d(wp.max(wp.max(lower[0] - p[0], p[0] - upper[0]), zero),
                 wp.max(wp.max(lower[1] - p[1], p[1] - upper[1]), zero),
                 wp.max(wp.max(lower[2] - p[2], p[2] - upper[2]), zero))
    return wp.dot(d, d)


@wp.func
def polyline_foot(
    p: wp.vec3d,
    polyline: wp.array(dtype=wp.vec3d),
    block_size: int,
    block_lower: wp.array(dtype=wp.vec3d),
    block_upper: wp.array(dtype=wp.vec3d),
    inverse_square_lengths: wp.array(dtype=wp.float64),
):
    """``(x, y, z, coordinate)``: the closest point on the polyline to p (the first segment
    wins ties) and its coordinate along the polyline, ``s + u`` on segment s at parameter u.

    Segments come in blocks of ``block_size`` with bounding boxes. The block under p's
    projection on the chord from the first point to the last is scanned first (the right
    one on a straight axis), then a block only when its box could hold a closer point than
    the best found so far; the result does not depend on that order.
    ``inverse_square_lengths[s]`` is ``1 / |segment s|²``.
    """
    segments = polyline.shape[0] - 1
    blocks = block_lower.shape[0]
    chord = polyline[segments] - polyline[0]
    along = wp.dot(p - polyline[0], chord) / wp.max(wp.dot(chord, chord), wp.float64(1.0e-300))
    along = wp.clamp(along, wp.float64(0.0), wp.float64(1.0))  # before it becomes an int
    start_block = wp.min(int(along * wp.float64(segments)) / block_size, blocks - 1)
    best = wp.float64(1.0e300)
    best_segment = int(0)
    best_u = wp.float64(0.0)
    foot = polyline[0]
    for step in range(blocks):
        k = (start_block + step) % blocks
        if step > 0 and box_distance_squared(p, block_lower[k], block_upper[k]) > best:
            continue
        for s in range(k * block_size, wp.min((k + 1) * block_size, segments)):
            a = polyline[s]
            ab = polyline[s + 1] - a
            u = wp.clamp(wp.dot(p - a, ab) * inverse_square_lengths[s], wp.float64(0.0), wp.float64(1.0))
            q = a + u * ab
            d = wp.dot(p - q, p - q)
            if d < best or (d == best and s < best_segment):
                best = d
                best_segment = s
                best_u = u
                foot = q
    return wp.vec4d(foot[0], foot[1], foot[2], wp.float64(best_segment) + best_u)


@wp.kernel
def closest_on_polyline(
    points: wp.array(dtype=wp.vec3d),
    polyline: wp.array(dtype=wp.vec3d),
    block_size: int,
    block_lower: wp.array(dtype=wp.vec3d),
    block_upper: wp.array(dtype=wp.vec3d),
    inverse_square_lengths: wp.array(dtype=wp.float64),
    out_foot: wp.array(dtype=wp.vec3d),
    out_coordinate: wp.array(dtype=wp.float64),
):
    """Closest point on the polyline to each point and its coordinate along it (see
    :func:`polyline_foot`)."""
    i = wp.tid()
    foot = polyline_foot(points[i], polyline, block_size, block_lower, block_upper, inverse_square_lengths)
    out_foot[i] = wp.vec3d(foot[0], foot[1], foot[2])
    out_coordinate[i] = foot[3]
