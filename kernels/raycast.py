"""Half-line casting against a Warp BVH mesh: one thread per half-line."""

import warp as wp

wp.set_module_options({"enable_backward": False})

START_CAP = wp.constant(0)
CYLINDER = wp.constant(1)
END_CAP = wp.constant(2)


@wp.func
def frame_column(frame: wp.mat33, c: int):
    return wp.vec3(frame[0, c], frame[1, c], frame[2, c])


@wp.func
def half_line_section(vertex: int, sections: int, angles: int, cap_rings: int):
    """The section whose frame the grid vertex is attached to (DESIGN.md, attachment)."""
    if vertex == 0:
        return 0
    rings = sections + 2 * cap_rings
    if vertex == rings * angles + 1:
        return sections - 1
    ring = (vertex - 1) / angles - cap_rings
    return wp.clamp(ring, 0, sections - 1)


@wp.func
def half_line_direction(vertex: int, frames: wp.array(dtype=wp.mat33), sections: int, angles: int, cap_rings: int):
    """Unit direction of the grid vertex's half-line, from the frames (DESIGN.md, Conventions)."""
    rings = sections + 2 * cap_rings
    ring = rings  # end pole
    j = 0
    if vertex == 0:
        ring = -1
    elif vertex <= rings * angles:
        ring = (vertex - 1) / angles
        j = (vertex - 1) - ring * angles
    theta = 2.0 * wp.pi * float(j) / float(angles)
    if ring >= cap_rings and ring < cap_rings + sections:
        frame = frames[ring - cap_rings]
        return wp.cos(theta) * frame_column(frame, 1) + wp.sin(theta) * frame_column(frame, 2)
    # A cap: polar angle alpha from the outward direction o; the pole has alpha = 0.
    level = 0
    frame = frames[0]
    outward = -frame_column(frame, 0)
    if ring < cap_rings:
        level = cap_rings - ring  # pole side first: ring 0 is l = k
        if ring < 0:
            level = cap_rings + 1
    else:
        level = ring - cap_rings - sections + 1
        if ring == rings:
            level = cap_rings + 1
        frame = frames[sections - 1]
        outward = frame_column(frame, 0)
    alpha = 0.5 * wp.pi * (1.0 - float(level) / float(cap_rings + 1))
    radial = wp.cos(theta) * frame_column(frame, 1) + wp.sin(theta) * frame_column(frame, 2)
    return wp.cos(alpha) * outward + wp.sin(alpha) * radial


@wp.kernel
def cast_half_lines(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    frames: wp.array(dtype=wp.mat33),
    sections: int,
    angles: int,
    cap_rings: int,
    offset: float,
    out_face: wp.array(dtype=wp.int32),
    out_t: wp.array(dtype=float),
):
    """First hit of every grid half-line past ``offset``; ``out_face = -1`` for a miss."""
    vertex = wp.tid()
    origin = points[half_line_section(vertex, sections, angles, cap_rings)]
    direction = half_line_direction(vertex, frames, sections, angles, cap_rings)
    hit = wp.mesh_query_ray(mesh, origin + offset * direction, direction, 1.0e30)
    if hit.result:
        out_face[vertex] = hit.face
        out_t[vertex] = hit.t + offset
    else:
        out_face[vertex] = -1
        out_t[vertex] = 0.0


@wp.kernel
def cast_rays(
    mesh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    directions: wp.array(dtype=wp.vec3),
    offset: float,
    out_face: wp.array(dtype=wp.int32),
    out_t: wp.array(dtype=float),
):
    """First hit of arbitrary rays (unit directions) past ``offset``; ``out_face = -1`` for a miss."""
    i = wp.tid()
    direction = directions[i]
    hit = wp.mesh_query_ray(mesh, origins[i] + offset * direction, direction, 1.0e30)
    if hit.result:
        out_face[i] = hit.face
        out_t[i] = hit.t + offset
    else:
        out_face[i] = -1
        out_t[i] = 0.0
