"""Half-lines by fans: every ring of the grid searched at once down a tree of triangles.

The half-lines of one ring share their origin and sweep one surface: a cylinder ring's
lie in the plane across the axis at its section, a cap ring's on the cone of its polar
angle around the extremity's outward direction, a pole's is a single line. Only triangles
that meet that surface can be hit, and of those only by the half-lines within their span
of angles around the ring. One thread takes a whole ring: it walks a tree of the mesh's
triangles down the boxes that meet the ring's surface, tests each triangle there once
against the surface and then against the few half-lines of its angles, exactly, in
float64, and keeps each half-line's nearest crossing.

The tree is a complete binary tree over the triangles in Morton order (``morph.fans``):
node k has children 2k + 1 and 2k + 2, the leaves are the last level, each a run of a
few triangles, and it is walked without a stack, in index order. A box is entered only
where it meets the ring's surface and, seen around the outward direction, spans one of
the ring's angles, so the walk follows the ring's half-lines down to their triangles and
shares the boxes they have in common. The ring's thread writes only its own half-lines,
so the rings may run on any number of threads.
"""

import warp as wp

from .raycast import frame_column, plane_weights, write_hit
from .slices import ON_AXIS, angle_span, axis_reach, azimuth, turn_difference, wrapped

wp.set_module_options({"enable_backward": False})

#: 1 / (2π): angles are turned into angle steps by multiplying, not dividing (a division
#: costs as much as a dozen multiplications, and a node test would take several).
INV_TWO_PI = wp.constant(wp.float64(0.15915494309189535))


@wp.struct
class FanTree:
    """A complete binary tree of the mesh's triangles: per node its box's ``center`` and
    ``half`` extent and the ``radius`` of the sphere around it; leaf l (node
    ``first_leaf + l``) holds ``entries[leaf_start[l]:leaf_start[l + 1]]``, each a triangle's
    (face, three corner indices into ``vertices``, the tree's own copy of the mesh's)."""

    center: wp.array(dtype=wp.vec3d)
    half: wp.array(dtype=wp.vec3d)
    radius: wp.array(dtype=wp.float64)
    leaf_start: wp.array(dtype=wp.int32)
    entries: wp.array(dtype=wp.vec4i)
    vertices: wp.array(dtype=wp.vec3d)
    first_leaf: int


@wp.struct
class Fan:
    """One ring's surface: half-lines from ``apex`` at polar angle α (cos, sin) from
    ``outward``, at angles around it measured in the frame (e2, e3); α = π/2 on the
    cylinder (a plane), 0 at a pole (a line). Its half-lines are grid vertices
    ``first .. first + count - 1``, angle j at ``first + j``."""

    apex: wp.vec3d
    outward: wp.vec3d
    e2: wp.vec3d
    e3: wp.vec3d
    cos_alpha: wp.float64
    sin_alpha: wp.float64
    first: int
    count: int
    section: int


@wp.func
def ring_fan(fan: int, points: wp.array(dtype=wp.vec3d), frames: wp.array(dtype=wp.mat33d),
             level_cos_sin: wp.array(dtype=wp.vec2d), sections: int, angles: int, cap_rings: int):
    """Fan ``fan`` of the grid, in grid order: the start pole, the rings from the start
    cap's pole side to the end cap's, the end pole (DESIGN.md, grid layout)."""
    rings = sections + 2 * cap_rings
    ring = fan - 1
    f = Fan()
    f.first = 1 + ring * angles
    f.count = angles
    f.section = wp.clamp(ring - cap_rings, 0, sections - 1)
    level = int(0)  # the cap level, 0 on the cylinder
    if fan == 0:
        f.first = 0
        f.count = 1
        level = cap_rings + 1
    elif fan == rings + 1:
        f.first = rings * angles + 1
        f.count = 1
        level = cap_rings + 1
    elif ring < cap_rings:
        level = cap_rings - ring  # the start cap lists its rings from the pole side
    elif ring >= cap_rings + sections:
        level = ring - cap_rings - sections + 1
    frame = frames[f.section]
    f.apex = points[f.section]
    f.outward = frame_column(frame, 0)
    if level > 0 and ring < cap_rings:
        f.outward = -f.outward
    f.e2 = frame_column(frame, 1)
    f.e3 = frame_column(frame, 2)
    f.cos_alpha = wp.float64(0.0)
    f.sin_alpha = wp.float64(1.0)
    if level > 0:
        alpha = level_cos_sin[level]
        f.cos_alpha = alpha[0]
        f.sin_alpha = alpha[1]
    return f


@wp.func
def fan_direction(f: Fan, theta: wp.vec2d):
    """The direction of the fan's half-line at angle (cos θ, sin θ), computed as
    :func:`kernels.raycast.half_line_direction` computes it, to the bit."""
    radial = theta[0] * f.e2 + theta[1] * f.e3
    if f.cos_alpha == wp.float64(0.0):
        return radial
    return f.cos_alpha * f.outward + f.sin_alpha * radial


@wp.func
def box_meets(f: Fan, center: wp.vec3d, half: wp.vec3d, radius: wp.float64, angles: int, margin: wp.float64,
              turn_margin: wp.float64):
    """Whether a node's box may meet one of the fan's half-lines: its surface, the plane
    against the box itself, a cone or line against the box's sphere (the sphere's angle
    from the outward direction, seen from the apex, within its angular radius of α); then
    its angles around the outward direction (:func:`reaches_an_angle`)."""
    v = center - f.apex
    h = wp.dot(v, f.outward)
    if f.cos_alpha == wp.float64(0.0):
        n = f.outward
        reach = wp.abs(n[0]) * half[0] + wp.abs(n[1]) * half[1] + wp.abs(n[2]) * half[2]
        if wp.abs(h) > reach + margin:
            return False
    else:
        d2 = wp.dot(v, v)
        if d2 <= (radius + margin) * (radius + margin):
            return True
        across = wp.sqrt(wp.max(d2 - h * h, wp.float64(0.0)))
        # cos(angle - α) >= cos(angular radius), both sides times the distance.
        if h * f.cos_alpha + across * f.sin_alpha < wp.sqrt(d2 - radius * radius) - margin:
            return False
    return f.count == 1 or reaches_an_angle(wp.dot(v, f.e2), wp.dot(v, f.e3), radius + margin, angles, turn_margin)


@wp.func
def reaches_an_angle(x: wp.float64, y: wp.float64, radius: wp.float64, angles: int, turn_margin: wp.float64):
    """Whether a sphere of ``radius`` whose centre lies at (x, y) across the outward
    direction spans one of the angles θ_j = 2πj/m around it: its shadow across the
    direction is a disc, seen within asin(r/d) <= r / sqrt(d² - r²) of its centre's angle."""
    d2 = x * x + y * y
    if d2 <= radius * radius:
        return True
    # The angular radius in steps is ``reach / root``, kept as a fraction to spare a division.
    steps = wp.float64(angles) * INV_TWO_PI
    root = wp.sqrt(d2 - radius * radius)
    reach = radius * steps
    if reach >= (wp.float64(0.5) - turn_margin) * root:
        return True
    turn = azimuth(x, y) * steps
    t = turn - wp.floor(turn)
    return (wp.min(t, wp.float64(1.0) - t) - turn_margin) * root <= reach


@wp.func
def best_so_far(dist: wp.float64, face: int, reach: wp.float64, best_face: int, last: int):
    """Whether a crossing at ``dist`` on ``face`` beats the best one kept (none: -1): the
    nearest (with ``last``, the farthest), ties to the lower triangle index, as the cells
    search and a scan in index order keep them."""
    if best_face < 0:
        return True
    if dist == reach:
        return face < best_face
    if last == 0:
        return dist < reach
    return dist > reach


@wp.func
def visit_triangle(
    f: Fan,
    slot: int,
    entry: wp.vec4i,
    vertices: wp.array(dtype=wp.vec3d),
    angles: int,
    offset: wp.float64,
    tolerance: wp.float64,
    margin: wp.float64,
    turn_margin: wp.float64,
    last: int,
    directions: wp.array(dtype=wp.vec3d),
    reach: wp.array(dtype=wp.float64),
    best: wp.array(dtype=wp.int32),
    best_slot: wp.array(dtype=wp.int32),
):
    """Test one triangle against the fan: its surface, then the half-lines of its angles."""
    a = vertices[entry[1]]
    b = vertices[entry[2]]
    c = vertices[entry[3]]
    pa = a - f.apex
    pb = b - f.apex
    pc = c - f.apex
    ha = wp.dot(pa, f.outward)
    hb = wp.dot(pb, f.outward)
    hc = wp.dot(pc, f.outward)
    high = wp.max(wp.max(ha, hb), hc)
    if f.cos_alpha == wp.float64(0.0):
        # The plane: the corners must not all lie on one side.
        if high < -margin or wp.min(wp.min(ha, hb), hc) > margin:
            return
    xa = wp.dot(pa, f.e2)
    ya = wp.dot(pa, f.e3)
    xb = wp.dot(pb, f.e2)
    yb = wp.dot(pb, f.e3)
    xc = wp.dot(pc, f.e2)
    yc = wp.dot(pc, f.e3)
    qa = wp.vec4d(ha, wp.float64(0.0), xa, ya)
    qb = wp.vec4d(hb, wp.float64(0.0), xb, yb)
    qc = wp.vec4d(hc, wp.float64(0.0), xc, yc)
    if f.cos_alpha != wp.float64(0.0):
        # A cone or line: some corner at or beyond α (the solid cone of a smaller angle is
        # convex), and the triangle's least polar angle, at least atan2(least distance to
        # the line, greatest height), at most α.
        ra = wp.sqrt(xa * xa + ya * ya)
        rb = wp.sqrt(xb * xb + yb * yb)
        rc = wp.sqrt(xc * xc + yc * yc)
        beyond = wp.max(wp.max(f.cos_alpha * ra - f.sin_alpha * ha, f.cos_alpha * rb - f.sin_alpha * hb),
                        f.cos_alpha * rc - f.sin_alpha * hc)
        if beyond < -margin:
            return
        if f.cos_alpha * axis_reach(qa, qb, qc) - f.sin_alpha * high > margin:
            return
    j0 = int(0)
    j1 = int(0)
    if f.count > 1:
        m = wp.float64(angles)
        qa = wp.vec4d(ha, rounds(xa, ya, margin, m), xa, ya)
        qb = wp.vec4d(hb, rounds(xb, yb, margin, m), xb, yb)
        qc = wp.vec4d(hc, rounds(xc, yc, margin, m), xc, yc)
        j0, j1 = angle_span(qa, qb, qc, angles, turn_margin)
        if j1 - j0 > 1:
            # A wide span: a corner near the axis may be what widens it. Hits lie at least
            # ``floor`` from the axis: past the offset, and on a cone at least at the height
            # of the lowest corner.
            floor = wp.float64(0.5) * offset * f.sin_alpha
            low = wp.min(wp.min(ha, hb), hc) - margin
            if f.cos_alpha != wp.float64(0.0) and low > wp.float64(0.0):
                floor = wp.max(floor, low * f.sin_alpha / f.cos_alpha)
            k0, k1 = span_past_a_near_corner(qa, qb, qc, floor, angles, turn_margin)
            if k1 - k0 < j1 - j0:
                j0 = k0
                j1 = k1
    normal = wp.cross(b - a, c - a)
    for j in range(j0, j1 + 1):
        vertex = f.first + wrapped(j, angles)
        direction = directions[vertex]
        across = wp.dot(normal, direction)
        if across == wp.float64(0.0):
            continue
        dist = wp.dot(normal, pa) / across
        if dist < offset:
            continue
        if not best_so_far(dist, entry[0], reach[vertex], best[vertex], last):
            continue
        wb, wc = plane_weights(f.apex + dist * direction, a, b, c, normal)
        if wb < -tolerance or wc < -tolerance or wp.float64(1.0) - wb - wc < -tolerance:
            continue
        reach[vertex] = dist
        best[vertex] = entry[0]
        best_slot[vertex] = slot


@wp.func
def span_past_a_near_corner(a: wp.vec4d, b: wp.vec4d, c: wp.vec4d, floor: wp.float64, angles: int,
                            turn_margin: wp.float64):
    """Angles ``(j0, j1)`` (j modulo m) of the points of a triangle at least ``floor`` from
    the axis, its corners at (x, y) = ``[2], [3]`` across it with their angles in ``[1]``
    (:func:`rounds`); every angle where this does not narrow them.

    Put the corner p nearest the axis first: every point of the triangle lies within |p|
    of the wedge spanned by the other two corners (drop p's share of it), so a point at
    least ``floor`` out lies within asin(|p| / floor) <= s / sqrt(1 - s²), s = |p| / floor,
    of the wedge's angles. That holds the fan triangles of a cap around the axis, whose
    corner on it would otherwise give them every angle.
    """
    everything = wp.vec2i(0, angles - 1)
    ra = a[2] * a[2] + a[3] * a[3]
    rb = b[2] * b[2] + b[3] * b[3]
    rc = c[2] * c[2] + c[3] * c[3]
    near = ra
    u = b
    v = c
    if rb < near and rb <= rc:
        near = rb
        u = a
    elif rc < near:
        near = rc
        u = a
        v = b
    if u[1] == ON_AXIS or v[1] == ON_AXIS or floor <= wp.float64(0.0):
        return everything[0], everything[1]
    s = wp.sqrt(near) / floor
    if s >= wp.float64(0.5):
        return everything[0], everything[1]
    m = wp.float64(angles)
    d = turn_difference(u[1], v[1], m)
    if wp.abs(d) >= wp.float64(0.5) * m - turn_margin:
        return everything[0], everything[1]
    widen = s / wp.sqrt(wp.float64(1.0) - s * s) * m * INV_TWO_PI + turn_margin
    lo = wp.min(u[1], u[1] + d) - widen
    hi = wp.max(u[1], u[1] + d) + widen
    j0 = int(wp.ceil(lo))
    j1 = int(wp.floor(hi))
    if j1 - j0 >= angles:
        return everything[0], everything[1]
    return j0, j1


@wp.func
def rounds(x: wp.float64, y: wp.float64, margin: wp.float64, angles: wp.float64):
    """Angle of (x, y) around the fan in angle steps, in [-m/2, m/2]; ON_AXIS within
    ``margin`` of the axis."""
    if x * x + y * y <= margin * margin:
        return ON_AXIS
    return azimuth(x, y) * angles * INV_TWO_PI


@wp.kernel
def sample_fans(
    points: wp.array(dtype=wp.vec3d),
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    tree: FanTree,
    sections: int,
    angles: int,
    cap_rings: int,
    offset: wp.float64,
    tolerance: wp.float64,
    margin: wp.float64,
    turn_margin: wp.float64,
    last: int,
    first: int,
    directions: wp.array(dtype=wp.vec3d),
    reach: wp.array(dtype=wp.float64),
    best: wp.array(dtype=wp.int32),
    best_slot: wp.array(dtype=wp.int32),
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """Sample the half-lines of fan ``first + tid`` (:func:`ring_fan`) as
    :func:`kernels.slices.sample_cells` does, their triangles found down ``tree``.

    ``directions``, ``reach``, ``best`` and ``best_slot`` are work arrays over the grid
    vertices, each written only by the thread of the vertex's fan. ``margin`` is a length
    (surfaces and the axis), ``turn_margin`` in angle steps (:func:`kernels.slices.angle_span`).
    """
    f = ring_fan(first + wp.tid(), points, frames, level_cos_sin, sections, angles, cap_rings)
    for j in range(f.count):
        vertex = f.first + j
        directions[vertex] = fan_direction(f, angle_cos_sin[j])
        best[vertex] = -1
        reach[vertex] = wp.float64(0.0)
    k = int(0)
    while True:
        if box_meets(f, tree.center[k], tree.half[k], tree.radius[k], angles, margin, turn_margin):
            if k < tree.first_leaf:
                k = 2 * k + 1
                continue
            leaf = k - tree.first_leaf
            for slot in range(tree.leaf_start[leaf], tree.leaf_start[leaf + 1]):
                visit_triangle(f, slot, tree.entries[slot], tree.vertices, angles, offset, tolerance, margin,
                               turn_margin, last, directions, reach, best, best_slot)
        # On to the next node in index order: up past every right child, then across.
        while k > 0 and k % 2 == 0:
            k = (k - 1) / 2
        if k == 0:
            break
        k = k + 1
    frame = frames[f.section]
    for j in range(f.count):
        vertex = f.first + j
        face = best[vertex]
        a = wp.vec3d()
        b = wp.vec3d()
        c = wp.vec3d()
        if face >= 0:
            entry = tree.entries[best_slot[vertex]]
            a = tree.vertices[entry[1]]
            b = tree.vertices[entry[2]]
            c = tree.vertices[entry[3]]
        write_hit(vertex, face, a, b, c, f.apex, directions[vertex], frame, out_face, out_distance, out_barycentric,
                  out_position, out_local, out_facing)


# Building the tree (morph.fans.build_tree): boxes and Morton codes, leaves, levels, entries.

#: Bits per coordinate of the Morton codes that order triangles and vertices (30 in all,
#: so that they sort as int32 keys).
MORTON_BITS = wp.constant(10)


@wp.func
def spread_bits(x: int):
    """The 10 low bits of ``x`` moved to every third bit."""
    x = (x | (x << 16)) & 0x030000FF
    x = (x | (x << 8)) & 0x0300F00F
    x = (x | (x << 4)) & 0x030C30C3
    return (x | (x << 2)) & 0x09249249


@wp.func
def morton_code(p: wp.vec3d, low: wp.vec3d, scale: wp.vec3d):
    """Morton code of ``p`` in the box from ``low`` at ``scale`` cells per unit (1023 across)."""
    code = int(0)
    for axis in range(3):
        cell = wp.clamp(int((p[axis] - low[axis]) * scale[axis]), 0, (1 << MORTON_BITS) - 1)
        code = code | (spread_bits(cell) << axis)
    return code


@wp.kernel
def triangle_boxes(vertices: wp.array(dtype=wp.vec3d), indices: wp.array(dtype=wp.int32), low: wp.vec3d,
                   scale: wp.vec3d, first: int, out_low: wp.array(dtype=wp.vec3d), out_high: wp.array(dtype=wp.vec3d),
                   out_code: wp.array(dtype=wp.int32), out_face: wp.array(dtype=wp.int32)):
    """Triangle ``first + tid``'s box and the Morton code of its centre, and its index (the
    values the codes are sorted with)."""
    face = first + wp.tid()
    a = vertices[indices[3 * face]]
    b = vertices[indices[3 * face + 1]]
    c = vertices[indices[3 * face + 2]]
    lo = wp.min(wp.min(a, b), c)
    hi = wp.max(wp.max(a, b), c)
    out_low[face] = lo
    out_high[face] = hi
    out_code[face] = morton_code(wp.float64(0.5) * (lo + hi), low, scale)
    out_face[face] = face


@wp.kernel
def vertex_codes(vertices: wp.array(dtype=wp.vec3d), low: wp.vec3d, scale: wp.vec3d, first: int,
                 out_code: wp.array(dtype=wp.int32), out_vertex: wp.array(dtype=wp.int32)):
    """Vertex ``first + tid``'s Morton code and index."""
    v = first + wp.tid()
    out_code[v] = morton_code(vertices[v], low, scale)
    out_vertex[v] = v


@wp.kernel
def reorder_vertices(vertices: wp.array(dtype=wp.vec3d), order: wp.array(dtype=wp.int32), first: int,
                     out_vertices: wp.array(dtype=wp.vec3d), out_renumber: wp.array(dtype=wp.int32)):
    """Slot ``first + tid`` of the vertices in sorted ``order``: its copy, and the old
    index's new number."""
    i = first + wp.tid()
    v = order[i]
    out_vertices[i] = vertices[v]
    out_renumber[v] = i


@wp.kernel
def leaf_boxes(order: wp.array(dtype=wp.int32), low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d),
               indices: wp.array(dtype=wp.int32), renumber: wp.array(dtype=wp.int32),
               leaf_start: wp.array(dtype=wp.int32), first_leaf: int, first: int,
               out_low: wp.array(dtype=wp.vec3d), out_high: wp.array(dtype=wp.vec3d),
               out_entries: wp.array(dtype=wp.vec4i)):
    """Leaf ``first + tid``: the union of its triangles' boxes, and their entries (face and
    corners renumbered into the tree's vertices)."""
    leaf = first + wp.tid()
    lo = wp.vec3d(wp.float64(1.0e300), wp.float64(1.0e300), wp.float64(1.0e300))
    hi = -lo
    for slot in range(leaf_start[leaf], leaf_start[leaf + 1]):
        face = order[slot]
        lo = wp.min(lo, low[face])
        hi = wp.max(hi, high[face])
        out_entries[slot] = wp.vec4i(face, renumber[indices[3 * face]], renumber[indices[3 * face + 1]],
                                     renumber[indices[3 * face + 2]])
    out_low[first_leaf + leaf] = lo
    out_high[first_leaf + leaf] = hi


@wp.kernel
def parent_boxes(low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d), first: int):
    """Node ``first + tid`` of one level: the union of its two children's boxes, in place."""
    k = first + wp.tid()
    low[k] = wp.min(low[2 * k + 1], low[2 * k + 2])
    high[k] = wp.max(high[2 * k + 1], high[2 * k + 2])


@wp.kernel
def node_spheres(low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d), first: int,
                 out_center: wp.array(dtype=wp.vec3d), out_half: wp.array(dtype=wp.vec3d),
                 out_radius: wp.array(dtype=wp.float64)):
    """Node ``first + tid``'s box as centre and half extent, and its sphere's radius, rounded
    up (by far more than its rounding) so that no point of the box lies outside it."""
    k = first + wp.tid()
    half = wp.float64(0.5) * (high[k] - low[k])
    out_center[k] = wp.float64(0.5) * (low[k] + high[k])
    out_half[k] = half
    out_radius[k] = wp.length(half) * wp.float64(1.0 + 1.0e-12)
