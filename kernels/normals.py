"""Area-weighted vertex normals of a fixed triangulation: one thread per face for its cross
product, then one per vertex summing its faces in a fixed order (no float atomics), so that
the result does not depend on the split over threads."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def face_cross(
    points: wp.array(dtype=wp.vec3d),
    faces: wp.array(dtype=wp.vec3i),
    first: int,
    out_cross: wp.array(dtype=wp.vec3d),
):
    """``(b - a) × (c - a)`` of face ``first + tid``, in float64 (zero where it is not finite:
    a face at a non-finite corner adds nothing)."""
    f = first + wp.tid()
    tri = faces[f]
    a = points[tri[0]]
    n = wp.cross(points[tri[1]] - a, points[tri[2]] - a)
    if not wp.isfinite(n):
        n = wp.vec3d()
    out_cross[f] = n


@wp.kernel
def vertex_normals(
    cross: wp.array(dtype=wp.vec3d),
    start: wp.array(dtype=wp.int32),
    incident: wp.array(dtype=wp.int32),
    first: int,
    out_normal: wp.array(dtype=wp.vec3),
):
    """The unit sum of the crosses of vertex ``v = first + tid``'s faces
    (``incident[start[v] .. start[v + 1] - 1]``, in that order), +z where it has no area
    around it."""
    v = first + wp.tid()
    n = wp.vec3d()
    for k in range(start[v], start[v + 1]):
        n = n + cross[incident[k]]
    length = wp.length(n)
    if wp.isfinite(length) and length > wp.float64(0.0):
        out_normal[v] = wp.vec3(n / length)
    else:
        out_normal[v] = wp.vec3(0.0, 0.0, 1.0)
