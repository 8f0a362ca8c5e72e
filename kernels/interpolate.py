"""Frame-composed vertex interpolation: one thread per (time, vertex)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def interpolate_vertices(
    times: wp.array(dtype=wp.float64),
    axis_points: wp.array2d(dtype=wp.vec3d),
    axis_frames: wp.array2d(dtype=wp.mat33d),
    attachment: wp.array(dtype=wp.int32),
    local_source: wp.array(dtype=wp.vec3d),
    local_target: wp.array(dtype=wp.vec3d),
    first_vertex: int,
    out_vertices: wp.array2d(dtype=wp.vec3d),
):
    """``p(t) = γ_f(t) + R_f(t) ((1 - t) l_A + t l_B)`` for time i and vertex ``first_vertex + j``.

    The time-indexed arrays may be slices of a larger batch; ``out_vertices`` holds every vertex.
    """
    i, j = wp.tid()
    v = first_vertex + j
    t = times[i]
    f = attachment[v]
    local = (wp.float64(1.0) - t) * local_source[v] + t * local_target[v]
    out_vertices[i, v] = axis_points[i, f] + axis_frames[i, f] * local
