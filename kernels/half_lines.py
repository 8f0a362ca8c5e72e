"""The grid's half-lines and the float64 sample of a hit, shared by every search.

Each search (Warp's BVH in :mod:`kernels.raycast`, the wide tree in :mod:`kernels.wide`)
builds a grid vertex's half-line with :func:`half_line_direction` and, once it knows which
triangle the half-line crosses, writes the sample with :func:`write_hit`: the crossing
recomputed in float64 on that triangle, so that every search gives the same point for the
same triangle.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def frame_column(frame: wp.mat33d, c: int):
    return wp.vec3d(frame[0, c], frame[1, c], frame[2, c])


@wp.func
def half_line_section(vertex: int, sections: int, angles: int, cap_rings: int):
    """The section whose frame the grid vertex is attached to (DESIGN.md, attachment)."""
    if vertex == 0:
        return 0
    if vertex == (sections + 2 * cap_rings) * angles + 1:
        return sections - 1
    return wp.clamp((vertex - 1) / angles - cap_rings, 0, sections - 1)


@wp.func
def half_line_direction(
    vertex: int,
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    sections: int,
    angles: int,
    cap_rings: int,
):
    """Unit direction of the grid vertex's half-line, from the frames (DESIGN.md, Conventions).

    ``angle_cos_sin[j]`` is (cos θ_j, sin θ_j); ``level_cos_sin[l]`` is (cos α_l, sin α_l) for
    the cap levels l = 0..k+1 (the host's own values, so host and kernel directions agree
    to the bit, and no thread evaluates a trigonometric function). A lattice warp
    (:mod:`morph.lattice_warp`) passes tables of one entry per grid vertex instead, longer
    than ``angles`` and ``cap_rings + 2``: each vertex then reads its own angle and level,
    and a cylinder vertex its angle from the forward tangent ``e1`` (square to the axis at
    (cos, sin) = (0, 1)).
    """
    rings = sections + 2 * cap_rings
    ring = rings  # the end pole
    j = 0
    if vertex == 0:
        ring = -1
    elif vertex <= rings * angles:
        ring = (vertex - 1) / angles
        j = (vertex - 1) - ring * angles
    theta = angle_cos_sin[j]
    if angle_cos_sin.shape[0] > angles:
        theta = angle_cos_sin[vertex]
    if ring >= cap_rings and ring < cap_rings + sections:
        frame = frames[ring - cap_rings]
        radial = theta[0] * frame_column(frame, 1) + theta[1] * frame_column(frame, 2)
        if level_cos_sin.shape[0] > cap_rings + 2:
            # A warp's vertex angle from the forward tangent: (0, 1) square to the axis.
            tilt = level_cos_sin[vertex]
            return tilt[0] * frame_column(frame, 0) + tilt[1] * radial
        return radial
    # A cap ring l = 1..k has polar angle (π/2)(1 - l/(k+1)) from the outward direction; the pole l = k+1.
    level = cap_rings + 1
    frame = frames[0]
    outward = -frame_column(frame, 0)
    if ring >= 0 and ring < cap_rings:
        level = cap_rings - ring  # the start cap lists its rings from the pole side
    if ring >= cap_rings + sections:
        frame = frames[sections - 1]
        outward = frame_column(frame, 0)
        if ring < rings:
            level = ring - cap_rings - sections + 1
    alpha = level_cos_sin[level]
    if level_cos_sin.shape[0] > cap_rings + 2:
        alpha = level_cos_sin[vertex]
    radial = theta[0] * frame_column(frame, 1) + theta[1] * frame_column(frame, 2)
    return alpha[0] * outward + alpha[1] * radial


@wp.func
def clip_barycentric(b: wp.vec3d):
    """Weights clipped to the triangle and renormalised (hits on an edge may fall a hair outside)."""
    zero = wp.float64(0.0)
    c = wp.vec3d(wp.max(b[0], zero), wp.max(b[1], zero), wp.max(b[2], zero))
    return c / (c[0] + c[1] + c[2])


@wp.func
def plane_weights(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, normal: wp.vec3d):
    """Barycentric weights (of b, of c) of ``p`` in the plane of triangle abc, from the
    sub-triangle areas signed by ``normal = (b - a) × (c - a)``."""
    area = wp.dot(normal, normal)
    wb = wp.dot(wp.cross(p - a, c - a), normal) / area
    wc = wp.dot(wp.cross(b - a, p - a), normal) / area
    return wb, wc


@wp.func
def triangle_corners(vertices: wp.array(dtype=wp.vec3d), indices: wp.array(dtype=wp.int32), face: int):
    """The float64 corners of triangle ``face`` of a flat (3 F,) index buffer."""
    return vertices[indices[3 * face]], vertices[indices[3 * face + 1]], vertices[indices[3 * face + 2]]


@wp.func
def write_hit(
    vertex: int,
    face: int,
    a: wp.vec3d,
    b: wp.vec3d,
    c: wp.vec3d,
    origin: wp.vec3d,
    direction: wp.vec3d,
    frame: wp.mat33d,
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """Write grid vertex ``vertex``'s sample: its half-line ``origin + s direction`` met
    triangle ``face`` with corners ``a, b, c`` (float64; ``face`` -1: a miss, corners
    unused), recomputed on that triangle, with its local coordinates in ``frame``."""
    if face < 0:
        out_face[vertex] = -1
        out_distance[vertex] = wp.float64(0.0)
        out_barycentric[vertex] = wp.vec3d()
        out_position[vertex] = origin
        out_local[vertex] = wp.vec3d()
        out_facing[vertex] = wp.float64(0.0)
        return
    normal = wp.cross(b - a, c - a)
    dist = wp.dot(normal, a - origin) / wp.dot(normal, direction)
    p = origin + dist * direction
    wb, wc = plane_weights(p, a, b, c, normal)
    out_face[vertex] = face
    out_distance[vertex] = dist
    out_barycentric[vertex] = clip_barycentric(wp.vec3d(wp.float64(1.0) - wb - wc, wb, wc))
    out_position[vertex] = p
    out_local[vertex] = wp.transpose(frame) * (p - origin)
    out_facing[vertex] = wp.dot(normal, direction)


