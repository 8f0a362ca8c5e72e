"""Rays against the plain sampled mesh, searched in the lattice near a first guess: one
thread per point.

The sampled mesh is a latitude-longitude net (DESIGN.md vertex order), so the triangles a
ray from the axis can meet are known in advance from the ray's direction: near the ring
and angle the axis parametrization gives. Each thread tests the triangles of a window of
quads around that guess in float64 and keeps the nearest hit; no BVH of the sampled mesh
is needed. A point whose ray meets none of them is reported (-1) for a global search.
"""

import warp as wp

from kernels.proximity import polyline_foot

wp.set_module_options({"enable_backward": False})

PI = wp.constant(wp.float64(3.141592653589793))
#: Barycentric slack of the ray-triangle test, so a ray through a shared edge meets a triangle.
EDGE_SLACK = wp.constant(wp.float64(1.0e-9))


@wp.func
def ray_triangle(origin: wp.vec3d, direction: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d):
    """``(t, u, v)``: distance along the ray to triangle abc and the barycentric weights of
    b and c at the hit (Möller–Trumbore, float64); t = -1 for none."""
    e1 = b - a
    e2 = c - a
    pv = wp.cross(direction, e2)
    det = wp.dot(e1, pv)
    miss = wp.vec3d(wp.float64(-1.0), wp.float64(0.0), wp.float64(0.0))
    if det == wp.float64(0.0):
        return miss
    inv = wp.float64(1.0) / det
    tv = origin - a
    u = wp.dot(tv, pv) * inv
    if u < -EDGE_SLACK or u > wp.float64(1.0) + EDGE_SLACK:
        return miss
    qv = wp.cross(tv, e1)
    v = wp.dot(direction, qv) * inv
    if v < -EDGE_SLACK or u + v > wp.float64(1.0) + EDGE_SLACK:
        return miss
    return wp.vec3d(wp.dot(e2, qv) * inv, u, v)


@wp.func
def net_vertex(r: int, j: int, angles: int):
    """Grid vertex at ring r and angle j (taken modulo ``angles``)."""
    return 1 + r * angles + j % angles


@wp.func
def net_triangle(f: int, rings: int, angles: int):
    """Corners of triangle f of the grid's face net (``Grid.faces``): quad ``q = r m + j``
    owns ``2q = ((r,j), (r,j+1), (r+1,j+1))`` and ``2q + 1 = ((r,j), (r+1,j+1), (r+1,j))``,
    then come the start pole's fan ``(pole, (0,j+1), (0,j))`` and the end pole's
    ``((last,j), (last,j+1), pole)``. Computed, not read: the net is the same for every grid."""
    quads = (rings - 1) * angles
    if f >= 2 * quads + angles:
        j = f - 2 * quads - angles
        return wp.vec3i(net_vertex(rings - 1, j, angles), net_vertex(rings - 1, j + 1, angles), rings * angles + 1)
    if f >= 2 * quads:
        j = f - 2 * quads
        return wp.vec3i(0, net_vertex(0, j + 1, angles), net_vertex(0, j, angles))
    q = f / 2
    r = q / angles
    j = q - r * angles
    if f % 2 == 0:
        return wp.vec3i(net_vertex(r, j, angles), net_vertex(r, j + 1, angles), net_vertex(r + 1, j + 1, angles))
    return wp.vec3i(net_vertex(r, j, angles), net_vertex(r + 1, j + 1, angles), net_vertex(r + 1, j, angles))


@wp.func
def net_lattice(f: int, weights: wp.vec3d, rings: int, angles: int):
    """Lattice coordinates ``(ρ, θ in angle cells)`` of the point with barycentric
    ``weights`` on triangle f of the net: its corners' rings and angles interpolated, θ
    unwrapped across the seam (angle m, not 0) and a pole at the mean angle of its
    triangle's other corners (:func:`morph.parameters.corner_lattice`)."""
    quads = (rings - 1) * angles
    ring = wp.vec3d()
    cell = wp.vec3d()
    if f >= 2 * quads:
        pole = 0
        if f >= 2 * quads + angles:
            pole = 1
        j = wp.float64(f - 2 * quads - pole * angles)
        mid = j + wp.float64(0.5)
        if pole == 0:
            ring = wp.vec3d(wp.float64(-1.0), wp.float64(0.0), wp.float64(0.0))
            cell = wp.vec3d(mid, j + wp.float64(1.0), j)
        else:
            last = wp.float64(rings - 1)
            ring = wp.vec3d(last, last, wp.float64(rings))
            cell = wp.vec3d(j, j + wp.float64(1.0), mid)
    else:
        q = f / 2
        r = wp.float64(q / angles)
        j = wp.float64(q - (q / angles) * angles)
        up = r + wp.float64(1.0)
        next = j + wp.float64(1.0)
        if f % 2 == 0:
            ring = wp.vec3d(r, r, up)
            cell = wp.vec3d(j, next, next)
        else:
            ring = wp.vec3d(r, up, up)
            cell = wp.vec3d(j, next, j)
    return wp.vec2d(wp.dot(weights, ring), wp.dot(weights, cell))


@wp.func
def nearer_hit(f: int, rings: int, angles: int, vertices: wp.array(dtype=wp.vec3d),
               origin: wp.vec3d, direction: wp.vec3d, offset: wp.float64, best: wp.vec4d):
    """``best`` ``(t, u, v, face)`` replaced by triangle f's hit where that is nearer and past
    ``offset`` (the face index is exact in a float64)."""
    tri = net_triangle(f, rings, angles)
    hit = ray_triangle(origin, direction, vertices[tri[0]], vertices[tri[1]], vertices[tri[2]])
    if hit[0] > offset and hit[0] < best[0]:
        return wp.vec4d(hit[0], hit[1], hit[2], wp.float64(f))
    return best


@wp.func
def clipped_weights(u: wp.float64, v: wp.float64):
    """Barycentric weights ``(1 - u - v, u, v)`` clipped to the triangle and renormalised."""
    zero = wp.float64(0.0)
    c = wp.vec3d(wp.max(wp.float64(1.0) - u - v, zero), wp.max(u, zero), wp.max(v, zero))
    return c / (c[0] + c[1] + c[2])


@wp.func
def guess_ring(p: wp.vec3d, foot: wp.vec3d, coordinate: wp.float64, frame: wp.mat33d, sections: int,
               cap_rings: int):
    """Continuous ring of the half-line through p from its foot: ``k + s`` on the cylinder,
    and on the caps the level of its polar angle (DESIGN.md; the inverse of the kernel's
    ``half_line_direction``)."""
    w = p - foot
    tangent = wp.vec3d(frame[0, 0], frame[1, 0], frame[2, 0])
    along = wp.dot(w, tangent)
    across = wp.length(w - along * tangent)
    ring = wp.float64(cap_rings) + coordinate
    levels = wp.float64(cap_rings + 1)
    if coordinate < wp.float64(0.5) and along < wp.float64(0.0):
        level = levels * (wp.float64(1.0) - wp.float64(2.0) * wp.atan2(across, -along) / PI)
        ring = wp.float64(cap_rings) - level
    if coordinate > wp.float64(sections) - wp.float64(1.5) and along > wp.float64(0.0):
        level = levels * (wp.float64(1.0) - wp.float64(2.0) * wp.atan2(across, along) / PI)
        ring = wp.float64(cap_rings + sections - 1) + level
    return ring


@wp.func
def zone_of(rho: wp.float64, cell: wp.float64, rings: int, angles: int, bias: wp.float64):
    """Grid vertex whose deformation zone holds lattice point (ρ, θ in angle cells): the
    rounding of ``ParameterMap.cells`` and ``vertex_of``, points within ``bias`` of a
    boundary going to the upper zone."""
    ring = wp.clamp(int(wp.floor(rho + wp.float64(0.5) + bias)), -1, rings)
    if ring < 0:
        return 0
    if ring >= rings:
        return rings * angles + 1
    m = wp.float64(angles)
    wrapped = wp.mod(cell, m)
    if wrapped < wp.float64(0.0):
        wrapped = wrapped + m
    theta = wrapped * (wp.float64(2.0) * PI / m)
    angle = int(wp.floor(theta * m / (wp.float64(2.0) * PI) + wp.float64(0.5) + bias))
    return 1 + ring * angles + ((angle % angles) + angles) % angles


@wp.func
def window_hit(p: wp.vec3d, foot: wp.vec3d, coordinate: wp.float64, frames: wp.array(dtype=wp.mat33d),
               vertices: wp.array(dtype=wp.vec3d), sections: int, angles: int, cap_rings: int, window: int,
               offset: wp.float64):
    """``(face, ρ, θ in angle cells)`` of the nearest net triangle met past ``offset`` by the
    ray from ``foot`` (at ``coordinate`` along the axis) through p, among the quads within
    ``window`` of the guess (see :func:`lattice_ray_hits`); face -1 for none."""
    none = wp.vec3d(wp.float64(-1.0), wp.float64(0.0), wp.float64(0.0))
    w = p - foot
    if wp.dot(w, w) == wp.float64(0.0):
        return none
    direction = wp.normalize(w)
    section = wp.clamp(int(wp.round(coordinate)), 0, sections - 1)
    frame = frames[section]
    rings = sections + 2 * cap_rings
    ring_at = guess_ring(p, foot, coordinate, frame, sections, cap_rings)
    x = wp.dot(w, wp.vec3d(frame[0, 1], frame[1, 1], frame[2, 1]))
    y = wp.dot(w, wp.vec3d(frame[0, 2], frame[1, 2], frame[2, 2]))
    cell_at = wp.atan2(y, x) * wp.float64(angles) / (wp.float64(2.0) * PI)
    ring = int(wp.round(ring_at))
    angle = int(wp.round(cell_at))
    quads = (rings - 1) * angles
    best = wp.vec4d(wp.float64(1.0e300), wp.float64(0.0), wp.float64(0.0), wp.float64(-1.0))
    # The triangles to test, in this order (the first of equally near hits wins): with
    # window 0 the guessed quad's two (a pole triangle's one); else the quads within
    # `window` rings and angles of the guess, then each pole's fan the window reaches. One
    # loop with one test in it: the test is long, and every copy of it compiles.
    first = int(0)
    guessed = int(0)
    if window == 0:
        r = int(wp.floor(ring_at))
        j = (int(wp.floor(cell_at)) % angles + angles) % angles
        first = 2 * (r * angles + j)
        guessed = 2
        if r < 0:
            first = 2 * quads + j
            guessed = 1
        if r >= rings - 1:
            first = 2 * quads + angles + j
            guessed = 1
    low_ring = wp.max(ring - window, 0)
    span = wp.max(2 * window, 0)
    in_quads = 2 * span * wp.max(wp.min(ring + window, rings - 1) - low_ring, 0)
    start_fan = int(0)
    end_fan = int(0)
    if window > 0 and ring - window <= 0:
        start_fan = angles
    if window > 0 and ring + window >= rings - 1:
        end_fan = angles
    for k in range(guessed + in_quads + start_fan + end_fan):
        f = first + k
        if k >= guessed:
            q = k - guessed
            if q < in_quads:
                cell = q / 2
                j = ((angle + cell % span - window) % angles + angles) % angles
                f = 2 * ((low_ring + cell / span) * angles + j) + q % 2
            elif q < in_quads + start_fan:
                f = 2 * quads + (q - in_quads)
            else:
                f = 2 * quads + angles + (q - in_quads - start_fan)
        best = nearer_hit(f, rings, angles, vertices, foot, direction, offset, best)
    face = int(best[3])
    if face < 0:
        return none
    at = net_lattice(face, clipped_weights(best[1], best[2]), rings, angles)
    return wp.vec3d(best[3], at[0], at[1])


@wp.kernel
def lattice_ray_hits(
    points: wp.array(dtype=wp.vec3d),
    feet: wp.array(dtype=wp.vec3d),
    coordinates: wp.array(dtype=wp.float64),
    given_feet: int,
    polyline: wp.array(dtype=wp.vec3d),
    block_size: int,
    block_lower: wp.array(dtype=wp.vec3d),
    block_upper: wp.array(dtype=wp.vec3d),
    inverse_square_lengths: wp.array(dtype=wp.float64),
    frames: wp.array(dtype=wp.mat33d),
    vertices: wp.array(dtype=wp.vec3d),
    sections: int,
    angles: int,
    cap_rings: int,
    window: int,
    offset: wp.float64,
    bias: wp.float64,
    out_face: wp.array(dtype=wp.int32),
    out_lattice: wp.array(dtype=wp.vec2d),
    out_zone: wp.array(dtype=wp.int32),
    out_foot: wp.array(dtype=wp.vec3d),
    out_coordinate: wp.array(dtype=wp.float64),
):
    """Nearest triangle of the sampled mesh met past ``offset`` by the ray from point i's foot
    on the axis through it, among the quads within ``window`` rings and angles of the guess
    (a pole's whole fan where the window reaches it; with ``window`` 0 only the quad the
    guess falls in, with a negative one none), -1 for none; the hit's lattice
    coordinates (ρ, θ in angle cells, not wrapped), its corners' interpolated by its
    barycentric weights; and the grid vertex whose zone holds it.

    The foot and its coordinate along the axis are ``feet[i]``, ``coordinates[i]`` where
    ``given_feet`` is 1, else found on ``polyline`` (:func:`kernels.proximity.polyline_foot`);
    either way they are written out. ``vertices`` are those of the grid's face net
    (:func:`net_triangle`), whose triangles and corner coordinates the kernel computes.
    """
    i = wp.tid()
    p = points[i]
    foot = wp.vec3d()
    coordinate = wp.float64(0.0)
    if given_feet != 0:
        foot = feet[i]
        coordinate = coordinates[i]
    else:
        found = polyline_foot(p, polyline, block_size, block_lower, block_upper, inverse_square_lengths)
        foot = wp.vec3d(found[0], found[1], found[2])
        coordinate = found[3]
    out_foot[i] = foot
    out_coordinate[i] = coordinate
    hit = window_hit(p, foot, coordinate, frames, vertices, sections, angles, cap_rings, window, offset)
    face = int(hit[0])
    out_face[i] = face
    out_lattice[i] = wp.vec2d(hit[1], hit[2])
    out_zone[i] = -1
    if face >= 0:
        out_zone[i] = zone_of(hit[1], hit[2], sections + 2 * cap_rings, angles, bias)


@wp.func
def zone_excess(rho: wp.float64, cell: wp.float64, ring: int, angle: int, rings: int, angles: int):
    """How far, in lattice cells, the point (ρ, θ in angle cells) lies outside the zone of
    the grid vertex at ``ring``, ``angle`` (negative inside): the larger of its ring and
    angle excesses; a pole's zone (ring -1 or ``rings``) by ρ alone (``adjustment._outside``)."""
    half = wp.float64(0.5)
    if ring < 0:
        return rho + half
    if ring >= rings:
        return wp.float64(rings) - half - rho
    m = wp.float64(angles)
    wrapped = wp.mod(cell, m)
    if wrapped < wp.float64(0.0):
        wrapped = wrapped + m
    gap = wp.abs(wrapped - wp.float64(angle))
    gap = wp.min(gap, m - gap) - half
    return wp.max(wp.abs(rho - wp.float64(ring)) - half, gap)


@wp.func
def excess_along(a: wp.vec3d, e: wp.vec3d, t: wp.float64, foot: wp.vec3d, coordinate: wp.float64, ring: int,
                 angle: int, frames: wp.array(dtype=wp.mat33d), vertices: wp.array(dtype=wp.vec3d), sections: int,
                 angles: int, cap_rings: int, offset: wp.float64):
    """``(excess, settled)`` at point ``a + t e``: its :func:`zone_excess` for the zone at
    ``ring``, ``angle``, located by the ray from ``foot`` through the guessed quad, then its
    neighbours (the ray leans from its normal plane when the foot is not the point's own);
    settled is 0 where they do not hold the hit (the excess is then meaningless)."""
    p = a + t * e
    hit = wp.vec3d(wp.float64(-1.0), wp.float64(0.0), wp.float64(0.0))
    for window in range(2):  # one call site: the search is long, and every copy compiles
        if hit[0] < wp.float64(0.0):
            hit = window_hit(p, foot, coordinate, frames, vertices, sections, angles, cap_rings, window, offset)
    settled = wp.float64(0.0)
    if hit[0] >= wp.float64(0.0):
        settled = wp.float64(1.0)
    return wp.vec2d(zone_excess(hit[1], hit[2], ring, angle, sections + 2 * cap_rings, angles), settled)


@wp.kernel
def zone_crossings(
    starts: wp.array(dtype=wp.vec3d),
    steps: wp.array(dtype=wp.vec3d),
    t_out: wp.array(dtype=wp.float64),
    t_in: wp.array(dtype=wp.float64),
    zone_ring: wp.array(dtype=wp.int32),
    zone_angle: wp.array(dtype=wp.int32),
    feet: wp.array(dtype=wp.vec3d),
    coordinates: wp.array(dtype=wp.float64),
    frames: wp.array(dtype=wp.mat33d),
    vertices: wp.array(dtype=wp.vec3d),
    sections: int,
    angles: int,
    cap_rings: int,
    offset: wp.float64,
    iterations: int,
    out_t: wp.array(dtype=wp.float64),
    out_settled: wp.array(dtype=wp.int32),
):
    """Where segment ``starts[i] + t steps[i]`` enters the zone of the grid vertex at
    (``zone_ring[i]``, ``zone_angle[i]``) between ``t_out[i]`` (outside) and ``t_in[i]``
    (inside): ``iterations`` steps of regula falsi, Illinois variant, on the zone excess, every
    ray from ``feet[i]``; the bracket's inside end is written. ``out_settled`` is 0 where a
    ray was not settled by the quads around its guess (the host then searches wider)."""
    i = wp.tid()
    a = starts[i]
    e = steps[i]
    foot = feet[i]
    coordinate = coordinates[i]
    ring = zone_ring[i]
    angle = zone_angle[i]
    lo = t_out[i]
    hi = t_in[i]
    f_lo = wp.float64(0.0)
    f_hi = wp.float64(0.0)
    settled = wp.float64(1.0)
    side = int(0)
    # Steps 0 and 1 evaluate the bracket's ends, the others regula falsi: one call site.
    for step in range(iterations + 2):
        t = lo
        if step == 1:
            t = hi
        if step >= 2:
            span = f_hi - f_lo
            if span == wp.float64(0.0):
                span = wp.float64(-1.0)
            t = wp.clamp((lo * f_hi - hi * f_lo) / span, wp.min(lo, hi), wp.max(lo, hi))
        at = excess_along(a, e, t, foot, coordinate, ring, angle, frames, vertices, sections, angles, cap_rings, offset)
        f = at[0]
        settled = wp.min(settled, at[1])
        if step == 0:
            f_lo = f
            if f_lo <= wp.float64(0.0):
                f_lo = wp.float64(1.0e-12)  # the outside end must count as outside
        elif step == 1:
            f_hi = wp.min(f, wp.float64(0.0))
        elif f <= wp.float64(0.0):
            if side == 1:  # Illinois: the kept end's value halves when it is kept twice running
                f_lo = wp.float64(0.5) * f_lo
            hi = t
            f_hi = f
            side = 1
        else:
            if side == -1:
                f_hi = wp.float64(0.5) * f_hi
            lo = t
            f_lo = f
            side = -1
    out_t[i] = hi
    out_settled[i] = int(settled)
