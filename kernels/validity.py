"""Per-time sums over a mesh's triangles: area, enclosed volume, degenerate and reversing
triangles; one thread per (time, block of triangles), so that every sum is made in one
fixed order (no float atomics) and the result does not depend on the device or the split."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def triangle_normal(points: wp.array2d(dtype=wp.vec3d), t: int, tri: wp.vec3i):
    """Twice the area times the unit normal of triangle ``tri`` at time ``t``."""
    p0 = points[t, tri[0]]
    return wp.cross(points[t, tri[1]] - p0, points[t, tri[2]] - p0)


@wp.kernel
def triangle_sums(
    points: wp.array2d(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    block: int,
    small_area: wp.float64,
    first: int,
    out_degenerate: wp.array2d(dtype=wp.int32),
    out_reversed: wp.array2d(dtype=wp.int32),
    out_volume: wp.array2d(dtype=wp.float64),
    out_area: wp.array2d(dtype=wp.float64),
):
    """For time ``t`` and block ``b`` of ``block`` triangles (``first + tid = t * blocks + b``):
    how many have an area at or below ``small_area``, how many of those that are not small at
    t nor at t - 1 turn their normal by more than 90 degrees from t - 1, and the block's
    signed volume (divergence theorem) and area."""
    item = first + wp.tid()
    blocks = out_area.shape[1]
    t = item / blocks
    b = item - t * blocks
    count = triangles.shape[0]
    degenerate = int(0)
    flipped = int(0)
    volume = wp.float64(0.0)
    area = wp.float64(0.0)
    half = wp.float64(0.5)
    for f in range(b * block, wp.min((b + 1) * block, count)):
        tri = triangles[f]
        n = triangle_normal(points, t, tri)
        a = half * wp.length(n)
        area += a
        small = a <= small_area
        if small:
            degenerate += 1
        p0 = points[t, tri[0]]
        volume += wp.dot(p0, wp.cross(points[t, tri[1]], points[t, tri[2]]))
        if t > 0 and not small:
            m = triangle_normal(points, t - 1, tri)
            if not (half * wp.length(m) <= small_area) and wp.dot(n, m) < wp.float64(0.0):
                flipped += 1
    out_degenerate[t, b] = degenerate
    out_reversed[t, b] = flipped
    out_volume[t, b] = volume / wp.float64(6.0)
    out_area[t, b] = area


@wp.kernel
def vertex_sums(
    points: wp.array2d(dtype=wp.vec3d),
    block: int,
    first: int,
    out_nonfinite: wp.array2d(dtype=wp.int32),
    out_lower: wp.array2d(dtype=wp.vec3d),
    out_upper: wp.array2d(dtype=wp.vec3d),
):
    """For time ``t`` and block ``b`` of ``block`` vertices (``first + tid = t * blocks + b``):
    how many have a NaN or infinite coordinate, and the box of the others (lower above upper
    where there are none)."""
    item = first + wp.tid()
    blocks = out_nonfinite.shape[1]
    t = item / blocks
    b = item - t * blocks
    big = wp.float64(1.0e308)
    lo = wp.vec3d(big, big, big)
    hi = -lo
    nonfinite = int(0)
    for v in range(b * block, wp.min((b + 1) * block, points.shape[1])):
        p = points[t, v]
        if wp.isfinite(p):
            lo = wp.min(lo, p)
            hi = wp.max(hi, p)
        else:
            nonfinite += 1
    out_nonfinite[t, b] = nonfinite
    out_lower[t, b] = lo
    out_upper[t, b] = hi
