"""Half-lines cast against a Warp BVH mesh (``wp.Mesh``): one thread per half-line.

The BVH holds float32 points, so it only finds *which* triangle a half-line meets; the
hit is then recomputed in float64 on that triangle, in the same thread
(:func:`kernels.half_lines.write_hit`).
"""

import warp as wp

from .half_lines import half_line_direction, half_line_section, triangle_corners, write_hit

wp.set_module_options({"enable_backward": False})

#: Crossings a half-line is followed through, at most, when its last hit is asked for.
MAX_CROSSINGS = wp.constant(1024)


@wp.kernel
def sample_half_lines(
    mesh: wp.uint64,
    center: wp.vec3d,
    vertices: wp.array(dtype=wp.vec3d),
    indices: wp.array(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3d),
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    sections: int,
    angles: int,
    cap_rings: int,
    offset: float,
    last: int,
    first: int,
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """Sample grid half-lines ``first + tid``: the first hit past ``offset`` (with ``last`` = 1,
    the last one: the half-line is followed through every crossing), recomputed in float64
    on the triangle of ``vertices`` and ``indices`` (the BVH's own, float64) it found.

    ``out_face = -1`` marks a miss. ``out_facing`` is the dot product of the hit triangle's
    (unnormalised) normal with the direction: positive where the half-line leaves the surface.
    """
    vertex = first + wp.tid()
    section = half_line_section(vertex, sections, angles, cap_rings)
    origin = points[section]
    direction = half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    start = wp.vec3(origin - center)
    dir32 = wp.normalize(wp.vec3(direction))
    hit = wp.mesh_query_ray(mesh, start + offset * dir32, dir32, 1.0e30)
    face = int(-1)
    if hit.result:
        face = hit.face
    if hit.result and last != 0:
        reach = hit.t + offset
        for _ in range(MAX_CROSSINGS):
            more = wp.mesh_query_ray(mesh, start + (reach + offset) * dir32, dir32, 1.0e30)
            if not more.result:
                break
            reach = reach + offset + more.t
            face = more.face
    a = wp.vec3d()
    b = wp.vec3d()
    c = wp.vec3d()
    if face >= 0:
        # The BVH mesh's own index buffer: its entry for the hit triangle was just read.
        a, b, c = triangle_corners(vertices, indices, face)
    write_hit(vertex, face, a, b, c, origin, direction, frames[section], out_face, out_distance, out_barycentric,
              out_position, out_local, out_facing)


@wp.func
def crossings_along(mesh: wp.uint64, start: wp.vec3, direction: wp.vec3, offset: float):
    """The ray ``start + s direction`` (unit direction, s past ``offset``) followed from hit
    to hit, so that a crossing through a shared edge or vertex of two triangles counts once:
    how many times it crosses the surface, and the surfaces it leaves (+1, the face's normal
    along the ray) minus those it enters (-1)."""
    reach = offset
    count = int(0)
    winding = int(0)
    for _ in range(MAX_CROSSINGS):
        hit = wp.mesh_query_ray(mesh, start + reach * direction, direction, 1.0e30)
        if not hit.result:
            break
        count += 1
        if wp.dot(hit.normal, direction) > 0.0:
            winding += 1
        else:
            winding -= 1
        reach = reach + hit.t + offset
    return count, winding


@wp.kernel
def count_crossings(
    mesh: wp.uint64,
    center: wp.vec3d,
    points: wp.array(dtype=wp.vec3d),
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    sections: int,
    angles: int,
    cap_rings: int,
    offset: float,
    out_count: wp.array(dtype=wp.int32),
):
    """How many times each grid half-line crosses the surface past ``offset``.

    The half-line is followed from hit to hit, so a crossing through a shared edge or
    vertex of two triangles counts once.
    """
    vertex = wp.tid()
    origin = points[half_line_section(vertex, sections, angles, cap_rings)]
    direction = wp.normalize(wp.vec3(half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections,
                                                         angles, cap_rings)))
    count, winding = crossings_along(mesh, wp.vec3(origin - center), direction, offset)
    out_count[vertex] = count


@wp.kernel
def winding_along_rays(
    mesh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    directions: wp.array(dtype=wp.vec3),
    offset: float,
    out_winding: wp.array(dtype=wp.int32),
):
    """For each ray (unit directions, origins relative to the BVH's centre) past ``offset``:
    the surfaces it leaves minus those it enters (:func:`crossings_along`). From a point of
    a closed, outward-wound surface this is the point's winding number: 1 inside, 0
    outside, 2 where two parts overlap."""
    i = wp.tid()
    count, winding = crossings_along(mesh, origins[i], directions[i], offset)
    out_winding[i] = winding


@wp.kernel
def cast_rays(
    mesh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    directions: wp.array(dtype=wp.vec3),
    offset: float,
    out_face: wp.array(dtype=wp.int32),
):
    """Triangle first hit by each ray (unit directions) past ``offset``; -1 for a miss."""
    i = wp.tid()
    direction = directions[i]
    hit = wp.mesh_query_ray(mesh, origins[i] + offset * direction, direction, 1.0e30)
    if hit.result:
        out_face[i] = hit.face
    else:
        out_face[i] = -1
