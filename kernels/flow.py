"""Kernels of the sampling through the flow (``morph.flow``): one thread per point."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _bilinear_at(field: wp.array2d(dtype=wp.vec2d), u: wp.float64, v: wp.float64, row_scale: wp.float64,
                 col_scale: wp.float64):
    """``field[i, j]`` (cell-centred samples) bilinearly at the point ``(u, v)``: its row
    coordinate ``u row_scale - 1/2`` clamped to the rows, its column coordinate
    ``v col_scale - 1/2`` periodic over the columns."""
    rows = field.shape[0]
    cols = field.shape[1]
    half = wp.float64(0.5)
    x = wp.clamp(u * row_scale - half, wp.float64(0.0), wp.float64(rows - 1))
    i = wp.min(int(x), rows - 2)
    fx = x - wp.float64(i)
    y = v * col_scale - half
    jf = wp.floor(y)
    fy = y - jf
    j0 = int(jf)
    if j0 < 0 or j0 >= cols:  # (a point a little past the seam needs no division)
        j0 = ((j0 % cols) + cols) % cols
    j1 = j0 + 1
    if j1 == cols:
        j1 = 0
    one = wp.float64(1.0)
    return ((one - fx) * (one - fy)) * field[i, j0] + ((one - fx) * fy) * field[i, j1] \
        + (fx * (one - fy)) * field[i + 1, j0] + (fx * fy) * field[i + 1, j1]


@wp.kernel
def field_at(
    field: wp.array2d(dtype=wp.vec2d),
    points: wp.array(dtype=wp.vec2d),
    sign: wp.float64,
    row_scale: wp.float64,
    col_scale: wp.float64,
    first: int,
    out: wp.array(dtype=wp.vec2d),
):
    """``sign field`` at point ``k = first + tid`` of ``points`` (:func:`_bilinear_at`)."""
    k = first + wp.tid()
    p = points[k]
    out[k] = sign * _bilinear_at(field, p[0], p[1], row_scale, col_scale)


@wp.kernel
def heun_step(
    field: wp.array2d(dtype=wp.vec2d),
    points: wp.array(dtype=wp.vec2d),
    slope: wp.array(dtype=wp.vec2d),
    dt: wp.float64,
    sign: wp.float64,
    row_scale: wp.float64,
    col_scale: wp.float64,
    rows_extent: wp.float64,
    cols_extent: wp.float64,
    next_slope: int,
    first: int,
    moved: wp.array(dtype=wp.vec2d),
    moved_slope: wp.array(dtype=wp.vec2d),
    error: wp.array(dtype=wp.float64),
):
    """A Heun step of point ``k = first + tid`` from ``points[k]``, where the velocity is
    ``slope[k]``, with the velocity ``sign field`` at the step's end: the squared gap between
    the velocities at the Euler step's end and at the start (``error``, for the caller to
    accept the step or not), the point moved by their mean (its row coordinate clamped to
    ``[0, rows_extent]``, its column one wrapped into ``[0, cols_extent)``) and, with
    ``next_slope``, the velocity there (the next step's start)."""
    k = first + wp.tid()
    start = points[k]
    s = slope[k]
    euler = start + dt * s
    c = sign * _bilinear_at(field, euler[0], euler[1], row_scale, col_scale)
    d = c - s
    error[k] = d[0] * d[0] + d[1] * d[1]
    p = start + (wp.float64(0.5) * dt) * (s + c)
    u = wp.clamp(p[0], wp.float64(0.0), rows_extent)
    v = wp.mod(p[1], cols_extent)  # truncated: the sign of p[1]; wrapped into [0, cols) below
    if v < wp.float64(0.0):
        v = v + cols_extent
    moved[k] = wp.vec2d(u, v)
    if next_slope != 0:
        moved_slope[k] = sign * _bilinear_at(field, u, v, row_scale, col_scale)


@wp.func
def _safe_sin_product(a: wp.float64, b: wp.float64):
    return wp.max(a * b, wp.float64(1.0e-300))


@wp.kernel
def mean_value_face_weights(
    points: wp.array(dtype=wp.vec3d),
    vertices: wp.array(dtype=wp.vec3d),
    faces: wp.array(dtype=wp.vec3i),
    first: int,
    out: wp.array2d(dtype=wp.vec3d),
):
    """Item ``first + tid`` = (point p, face f): face f's share of the mean value weights of
    its three corners at point p (Ju, Schaefer and Warren 2005), unnormalised, in
    ``out[p, f]``; 0 where the face is seen edge-on from p (its terms are not defined)."""
    item = first + wp.tid()
    count = faces.shape[0]
    p = item / count
    f = item - p * count
    x = points[p]
    tri = faces[f]
    d0 = vertices[tri[0]] - x
    d1 = vertices[tri[1]] - x
    d2 = vertices[tri[2]] - x
    r0 = wp.length(d0)
    r1 = wp.length(d1)
    r2 = wp.length(d2)
    u0 = d0 / r0
    u1 = d1 / r1
    u2 = d2 / r2
    two = wp.float64(2.0)
    one = wp.float64(1.0)
    zero = wp.float64(0.0)
    t0 = two * wp.asin(wp.clamp(wp.length(u1 - u2) / two, zero, one))
    t1 = two * wp.asin(wp.clamp(wp.length(u2 - u0) / two, zero, one))
    t2 = two * wp.asin(wp.clamp(wp.length(u0 - u1) / two, zero, one))
    h = (t0 + t1 + t2) / two
    s0 = wp.sin(t0)
    s1 = wp.sin(t1)
    s2 = wp.sin(t2)
    sh = two * wp.sin(h)
    c0 = sh * wp.sin(h - t0) / _safe_sin_product(s1, s2) - one
    c1 = sh * wp.sin(h - t1) / _safe_sin_product(s2, s0) - one
    c2 = sh * wp.sin(h - t2) / _safe_sin_product(s0, s1) - one
    det = wp.dot(u0, wp.cross(u1, u2))
    sign = zero
    if det > zero:
        sign = one
    elif det < zero:
        sign = -one
    e0 = sign * wp.sqrt(wp.max(one - wp.clamp(c0, -one, one) * wp.clamp(c0, -one, one), zero))
    e1 = sign * wp.sqrt(wp.max(one - wp.clamp(c1, -one, one) * wp.clamp(c1, -one, one), zero))
    e2 = sign * wp.sqrt(wp.max(one - wp.clamp(c2, -one, one) * wp.clamp(c2, -one, one), zero))
    tiny = wp.float64(1.0e-12)
    if wp.abs(e0) <= tiny or wp.abs(e1) <= tiny or wp.abs(e2) <= tiny:
        out[p, f] = wp.vec3d(zero, zero, zero)
        return
    w0 = (t0 - c1 * t2 - c2 * t1) / (r0 * s1 * e2)
    w1 = (t1 - c2 * t0 - c0 * t2) / (r1 * s2 * e0)
    w2 = (t2 - c0 * t1 - c1 * t0) / (r2 * s0 * e1)
    out[p, f] = wp.vec3d(w0, w1, w2)
