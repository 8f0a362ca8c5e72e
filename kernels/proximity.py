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


@wp.func
def segment_distance(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d):
    """Distance from p to the segment ab (a point where a = b)."""
    seg = b - a
    length2 = wp.dot(seg, seg)
    s = wp.float64(0.0)
    if length2 > wp.float64(0.0):
        s = wp.clamp(wp.dot(p - a, seg) / length2, wp.float64(0.0), wp.float64(1.0))
    return wp.length(p - (a + s * seg))


@wp.func
def point_triangle_distance(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d):
    """Exact float64 distance from p to triangle abc, as the host's
    ``morph.search.geometry.point_triangle_distance``: the face's projection when it falls
    inside, else the nearest of the three edges (a degenerate triangle: its edges)."""
    normal = wp.cross(b - a, c - a)
    area2 = wp.dot(normal, normal)
    best = wp.min(wp.min(segment_distance(p, a, b), segment_distance(p, b, c)), segment_distance(p, c, a))
    if area2 > wp.float64(0.0):
        proj = p - (wp.dot(p - a, normal) / area2) * normal
        zero = wp.float64(0.0)
        if (wp.dot(wp.cross(b - a, proj - a), normal) >= zero and wp.dot(wp.cross(c - b, proj - b), normal) >= zero
                and wp.dot(wp.cross(a - c, proj - c), normal) >= zero):
            best = wp.min(best, wp.length(p - proj))
    return best


@wp.kernel
def surface_distances(
    mesh: wp.uint64,
    queries: wp.array(dtype=wp.vec3),
    points: wp.array(dtype=wp.vec3d),
    vertices: wp.array(dtype=wp.vec3d),
    indices: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
):
    """Distance from each point to the surface: the triangle nearest its float32 ``query``
    (the point relative to the BVH's centre), then the exact float64 distance to it from the
    point (world coordinates, as ``vertices``)."""
    i = wp.tid()
    found = wp.mesh_query_point_no_sign(mesh, queries[i], 1.0e30)
    if not found.result:  # no face within reach (a query of infinite coordinates)
        out_distance[i] = wp.float64(wp.inf)
        return
    f = found.face * 3
    out_distance[i] = point_triangle_distance(points[i], vertices[indices[f]], vertices[indices[f + 1]],
                                              vertices[indices[f + 2]])
