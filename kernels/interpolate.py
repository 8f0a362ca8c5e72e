"""Frame-composed vertex interpolation.

Two launches of the same equation, ``p(t) = γ_f(t) + R_f(t) ((1 - t) l_A + t l_B)``:

- ``interpolate_vertices``: one thread per (time, vertex), for CUDA, where neighbouring
  threads write neighbouring vertices and the writes coalesce;
- ``interpolate_vertex_blocks``: one thread per (pair of times, block of consecutive
  vertices), for the CPU backend, which runs a launch's threads one after another: a thread
  per vertex there pays the per-thread dispatch on every output. Consecutive grid vertices
  share their section, so a block loads each frame once per run of equal attachments, and
  the two times share each vertex's local coordinates.

Both evaluate the same float64 expression in the same order, multiplies fused with adds
where the compiler chooses (on CUDA by default, on the CPU by this module's flags).
"""

import warp as wp

# The CPU build may fuse a multiply with the add that follows it, as CUDA builds do by
# default: the CPU kernel is bound by its arithmetic, which fusing shortens. Where the
# compiler fuses is its choice, so the two kernels agree to rounding, not to the bit. The
# rest of Warp's CPU flags are kept.
CPU_COMPILER_FLAGS = (getattr(wp.config, "cpu_compiler_flags", None) or "-march=native") + " -ffp-contract=fast"
wp.set_module_options({"enable_backward": False, "cpu_compiler_flags": CPU_COMPILER_FLAGS})

#: Vertices one thread of ``interpolate_vertex_blocks`` writes.
VERTEX_BLOCK = wp.constant(256)


@wp.func
def frame_composed(point: wp.vec3d, frame: wp.mat33d, t: wp.float64, source: wp.vec3d, target: wp.vec3d):
    return point + frame * ((wp.float64(1.0) - t) * source + t * target)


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
    """Time i, vertex ``first_vertex + j``. The time-indexed arrays may be slices of a
    larger batch; ``out_vertices`` holds every vertex."""
    i, j = wp.tid()
    v = first_vertex + j
    f = attachment[v]
    out_vertices[i, v] = frame_composed(axis_points[i, f], axis_frames[i, f], times[i], local_source[v], local_target[v])


@wp.kernel
def interpolate_vertex_blocks(
    times: wp.array(dtype=wp.float64),
    axis_points: wp.array2d(dtype=wp.vec3d),
    axis_frames: wp.array2d(dtype=wp.mat33d),
    attachment: wp.array(dtype=wp.int32),
    local_source: wp.array(dtype=wp.vec3d),
    local_target: wp.array(dtype=wp.vec3d),
    first_block: int,
    out_vertices: wp.array2d(dtype=wp.vec3d),
):
    """Times ``2 i`` and ``2 i + 1``, vertices ``[VERTEX_BLOCK (first_block + j),
    VERTEX_BLOCK (first_block + j + 1))`` (the last block stops at the vertex count). A pair
    of times shares each vertex's loads. With an odd number of times the last pair is the
    last time twice: the same value written twice, so the loop has no branch."""
    pair, j = wp.tid()
    i = 2 * pair
    k = wp.min(i + 1, times.shape[0] - 1)
    t0 = times[i]
    t1 = times[k]
    start = (first_block + j) * VERTEX_BLOCK
    stop = wp.min(start + VERTEX_BLOCK, attachment.shape[0])
    section = int(-1)
    point0 = wp.vec3d()
    frame0 = wp.mat33d()
    point1 = wp.vec3d()
    frame1 = wp.mat33d()
    for v in range(start, stop):
        f = attachment[v]
        if f != section:
            section = f
            point0 = axis_points[i, f]
            frame0 = axis_frames[i, f]
            point1 = axis_points[k, f]
            frame1 = axis_frames[k, f]
        source = local_source[v]
        target = local_target[v]
        out_vertices[i, v] = frame_composed(point0, frame0, t0, source, target)
        out_vertices[k, v] = frame_composed(point1, frame1, t1, source, target)


@wp.kernel
def interpolate_keyed_vertices(
    segment: wp.array(dtype=wp.int32),
    weights: wp.array(dtype=wp.vec4d),
    axis_points: wp.array2d(dtype=wp.vec3d),
    axis_frames: wp.array2d(dtype=wp.mat33d),
    attachment: wp.array(dtype=wp.int32),
    key_local: wp.array2d(dtype=wp.vec3d),
    key_tangent: wp.array2d(dtype=wp.vec3d),
    first_vertex: int,
    out_vertices: wp.array2d(dtype=wp.vec3d),
):
    """Time i, vertex ``first_vertex + j`` of a sequence through several keys: the local
    coordinates on the cubic Hermite segment ``segment[i]`` between two keys (values
    ``key_local[s]``, ``key_local[s + 1]``, tangents ``key_tangent[s]``, ``key_tangent[s + 1]``,
    weighted by ``weights[i]``), then placed in the vertex's in-between frame."""
    i, j = wp.tid()
    v = first_vertex + j
    f = attachment[v]
    s = segment[i]
    w = weights[i]
    local = w[0] * key_local[s, v] + w[1] * key_tangent[s, v] + w[2] * key_local[s + 1, v] + w[3] * key_tangent[s + 1, v]
    out_vertices[i, v] = axis_points[i, f] + axis_frames[i, f] * local
