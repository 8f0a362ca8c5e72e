"""Half-lines of a straight axis, by binning triangles into the grid's cells.

Around a straight axis the cylinder half-lines of section i lie in one plane across the
axis and start on it, and the caps' half-lines start at the axis's extremities: every
half-line is fixed by where it starts along the axis and by two angles. A triangle can
only meet the half-lines whose cells its own span of those coordinates reaches. Each
vertex gets its lattice coordinates once; each triangle is first tested on its corners'
lattice intervals (most of a fine mesh's triangles lie inside one and stop there), then
listed in the cells of its spans (one thread per triangle, counted, then written); each
half-line tests only its cell's triangles, exactly, in float64 (one thread per half-line).

Cells, one per grid vertex: cylinder cell ``i m + j`` for section i and angle j, then
for each cap (start, end) its rings ``l = 1..k`` from the cylinder side, cell
``n m + cap (k m + 1) + (l - 1) m + j``, and its pole after them. The triangle passes take
a range of triangles and a part index: counters are kept per (part, cell), part-major so
that parts running on several CPU threads share neither a counter nor a cache line, and
reading each cell's triangles part after part keeps them in index order whatever the split.
"""

import warp as wp

from .raycast import half_line_direction, half_line_section, plane_weights, write_hit

wp.set_module_options({"enable_backward": False})

TWO_PI = wp.constant(wp.float64(6.283185307179586))
HALF_PI = wp.constant(wp.float64(1.5707963267948966))
TWO_OVER_PI = wp.constant(wp.float64(0.6366197723675814))
#: Radians by which :func:`polar_angle` may miss atan2 (its error bound is 1e-5), added
#: to the span of polar angles a triangle is listed for.
ATAN_ERROR = wp.constant(wp.float64(2.0e-5))
#: Angle coordinate of a point too near the axis to have an angle.
ON_AXIS = wp.constant(wp.float64(1.0e30))
#: Its wedge code, and the offsets of the two caps' level intervals in band codes
#: (:func:`lattice_coordinates`).
ON_AXIS_WEDGE = wp.constant(-(2**30))
START_BAND = wp.constant(2**28)
END_BAND = wp.constant(2**29)


@wp.struct
class AxisBins:
    """The straight axis and the cell lattice: origin γ_0, frame columns e1 e2 e3, section
    spacing, the grid's sizes, and the margins (in lattice units: sections and levels,
    angle steps; and a length near the axis) by which each triangle's cells are widened."""

    origin: wp.vec3d
    e1: wp.vec3d
    e2: wp.vec3d
    e3: wp.vec3d
    spacing: wp.float64
    sections: int
    angles: int
    cap_rings: int
    cells: int
    margin: wp.float64
    turn_margin: wp.float64
    level_margin: wp.float64
    cap_reach: wp.float64
    radius_margin: wp.float64


@wp.func
def polar_angle(r: wp.float64, h: wp.float64):
    """atan2(r, h) for r, h >= 0 to within ATAN_ERROR radians, several times faster than
    atan2 (Abramowitz and Stegun 4.4.49 on [0, 1], reflected about π/4 beyond); one division."""
    flip = r > h
    x = wp.min(r, h) / wp.max(wp.max(r, h), wp.float64(1.0e-300))
    x2 = x * x
    a = x * (wp.float64(0.9998660) + x2 * (wp.float64(-0.3302995) + x2 * (wp.float64(0.1801410)
         + x2 * (wp.float64(-0.0851330) + x2 * wp.float64(0.0208351)))))
    if flip:
        a = HALF_PI - a
    return a


@wp.func
def azimuth(x: wp.float64, y: wp.float64):
    """atan2(y, x) in (-π, π] to within ATAN_ERROR radians, from :func:`polar_angle`."""
    a = polar_angle(wp.abs(y), wp.abs(x))
    if x < wp.float64(0.0):
        a = wp.float64(2.0) * HALF_PI - a
    if y < wp.float64(0.0):
        a = -a
    return a


@wp.func
def interval(x: wp.float64, margin: wp.float64, high: wp.float64):
    """floor(x) where x lies more than ``margin`` inside an interval between consecutive
    integers (and more than ``high`` below its top); else -1."""
    k = wp.floor(x)
    if x - k <= margin or k + wp.float64(1.0) - x <= margin + high:
        return -1
    return int(k)


@wp.kernel
def lattice_coordinates(vertices: wp.array(dtype=wp.vec3d), bins: AxisBins, first: int,
                        out: wp.array(dtype=wp.vec4d), out_codes: wp.array(dtype=wp.vec2i)):
    """Vertex ``first + tid`` in lattice units: (distance along the axis from γ_0 in section
    spacings, angle around it in angle steps in [-m/2, m/2), and its coordinates x, y across
    the axis); the angle is ON_AXIS within ``radius_margin`` of the axis.

    ``out_codes`` says which open interval of the lattice holds the vertex, for
    :func:`out_of_reach`: (band, wedge). The band is the section interval i for
    i < z < i + 1 inside the cylinder; beyond an extremity it is the interval of the cap
    level coordinate λ = (k + 1)(1 - φ / (π/2)) of the vertex's polar angle φ seen from
    that extremity, plus START_BAND or END_BAND; -1 within a margin of any bound. The wedge
    is the angle interval j for j < angle < j + 1, plus m; within a margin of j or j + 1
    it is -1 - (j + m); on the axis ON_AXIS_WEDGE."""
    v = first + wp.tid()
    p = vertices[v] - bins.origin
    x = wp.dot(p, bins.e2)
    y = wp.dot(p, bins.e3)
    turn = ON_AXIS
    wedge = ON_AXIS_WEDGE
    if x * x + y * y > bins.radius_margin * bins.radius_margin:
        turn = azimuth(x, y) * wp.float64(bins.angles) / TWO_PI
        shifted = turn + wp.float64(bins.angles)  # positive, so that -1 only means near
        wedge = interval(shifted, bins.turn_margin, wp.float64(0.0))
        if wedge < 0:
            wedge = -1 - int(wp.floor(shifted))
    z = wp.dot(p, bins.e1) / bins.spacing
    out[v] = wp.vec4d(z, turn, x, y)
    last = wp.float64(bins.sections - 1)
    band = int(-1)
    if z > bins.margin and z < last - bins.margin:
        band = interval(z, bins.margin, wp.float64(0.0))
    elif z < -bins.margin or z > last + bins.margin:
        h = -z
        base = START_BAND
        if z > last:
            h = z - last
            base = END_BAND
        level = wp.float64(bins.cap_rings + 1) * (wp.float64(1.0) - polar_angle(wp.sqrt(x * x + y * y), h * bins.spacing)
                                                   * TWO_OVER_PI)
        band = interval(level, bins.level_margin, bins.cap_reach)
        if band >= 0:
            band = band + base
    out_codes[v] = wp.vec2i(band, wedge)


@wp.func
def wedge_of(code: int):
    """The angle interval (plus m) of a wedge code that is not ON_AXIS_WEDGE."""
    if code < 0:
        return -1 - code
    return code


@wp.func
def out_of_reach(a: wp.vec2i, b: wp.vec2i, c: wp.vec2i):
    """Whether a triangle whose corners have lattice codes ``a, b, c`` (band, wedge;
    :func:`lattice_coordinates`) surely meets no half-line: a cheap test on 24 bytes per
    triangle that most triangles of a fine mesh pass.

    - All corners inside one wedge between consecutive angles: a wedge narrower than a
      half-turn is convex, so the triangle lies inside it, off the axis, and every cell
      needs an angle.
    - All corners inside one section interval of the cylinder: so is the triangle, and the
      caps' half-lines only reach beyond the extremities.
    - All corners beyond one extremity, inside one interval between its cap's levels, and
      within two consecutive wedges (an angle span Δθ of at most two steps). Seen from the
      extremity, a cap half-line is a point at radius tan α_l of the plane one unit out,
      and the triangle's image there is the triangle of its corners' images: its farthest
      point is a corner, and its nearest is at least cos(Δθ / 2) times the nearest
      corner's radius (project onto the wedge's bisector), which raises the level
      coordinate by at most ``cap_reach`` (kept clear of the interval's top).
    """
    if a[1] >= 0 and a[1] == b[1] and b[1] == c[1]:
        return True
    if a[0] < 0 or a[0] != b[0] or b[0] != c[0]:
        return False
    if a[0] < START_BAND:
        return True
    if a[1] == ON_AXIS_WEDGE or b[1] == ON_AXIS_WEDGE or c[1] == ON_AXIS_WEDGE:
        return False
    wa = wedge_of(a[1])
    wb = wedge_of(b[1])
    wc = wedge_of(c[1])
    return wp.max(wp.max(wa, wb), wc) - wp.min(wp.min(wa, wb), wc) <= 1


@wp.func
def turn_difference(a: wp.float64, b: wp.float64, angles: wp.float64):
    """``b - a`` in angle steps, wrapped into [-m/2, m/2) (both in [-m/2, m/2))."""
    d = b - a
    half = wp.float64(0.5) * angles
    if d >= half:
        d = d - angles
    elif d < -half:
        d = d + angles
    return d


@wp.func
def wrapped(j: int, angles: int):
    """Angle index j in [-m, 2m) taken modulo m, without an integer division."""
    if j < 0:
        return j + angles
    if j >= angles:
        return j - angles
    return j


@wp.func
def angle_span(a: wp.vec4d, b: wp.vec4d, c: wp.vec4d, angles: int, turn_margin: wp.float64):
    """Angles ``(j0, j1)`` (j modulo m) between the corners' angles around the axis (in
    ``a[1], b[1], c[1]``, angle steps in [-m/2, m/2], ON_AXIS near it), widened by ``turn_margin``.

    They bound the angle of every point of a triangle that lies within a half-plane
    through the axis; a triangle that does not, or comes near the axis, gets every angle.
    """
    m = wp.float64(angles)
    if a[1] == ON_AXIS or b[1] == ON_AXIS or c[1] == ON_AXIS:
        return 0, angles - 1
    db = turn_difference(a[1], b[1], m)
    dc = turn_difference(a[1], c[1], m)
    lo = wp.min(wp.min(db, dc), wp.float64(0.0))
    hi = wp.max(wp.max(db, dc), wp.float64(0.0))
    if hi - lo >= wp.float64(0.5) * m - turn_margin:
        return 0, angles - 1
    j0 = int(wp.ceil(a[1] + lo - turn_margin))
    j1 = int(wp.floor(a[1] + hi + turn_margin))
    if j1 - j0 >= angles:
        return 0, angles - 1
    return j0, j1


@wp.func
def section_span(a: wp.vec4d, b: wp.vec4d, c: wp.vec4d, bins: AxisBins):
    """Sections ``(i0, i1)`` whose planes the triangle's span along the axis reaches (i0 > i1: none)."""
    low = wp.min(wp.min(a[0], b[0]), c[0]) - bins.margin
    high = wp.max(wp.max(a[0], b[0]), c[0]) + bins.margin
    i0 = wp.max(int(wp.ceil(wp.max(low, wp.float64(-1.0)))), 0)
    i1 = wp.min(int(wp.floor(wp.min(high, wp.float64(bins.sections)))), bins.sections - 1)
    return i0, i1


@wp.func
def segment_reach2(p: wp.vec2d, q: wp.vec2d):
    """Squared distance from the origin to the segment pq (2D); it divides only where the
    nearest point lies inside the segment."""
    d = q - p
    s = -wp.dot(p, d)
    if s <= wp.float64(0.0):
        return wp.dot(p, p)
    length2 = wp.dot(d, d)
    if s >= length2:
        return wp.dot(q, q)
    e = p + (s / length2) * d  # the nearest point itself: |p|² - s²/|d|² would cancel near the axis
    return wp.dot(e, e)


@wp.func
def axis_reach(a: wp.vec4d, b: wp.vec4d, c: wp.vec4d):
    """Least distance from the axis to the triangle: to its shadow across the axis, 0 where
    the shadow covers the axis."""
    pa = wp.vec2d(a[2], a[3])
    pb = wp.vec2d(b[2], b[3])
    pc = wp.vec2d(c[2], c[3])
    sa = pb[0] * pc[1] - pb[1] * pc[0]
    sb = pc[0] * pa[1] - pc[1] * pa[0]
    sc = pa[0] * pb[1] - pa[1] * pb[0]
    zero = wp.float64(0.0)
    if (sa >= zero and sb >= zero and sc >= zero) or (sa <= zero and sb <= zero and sc <= zero):
        return zero
    return wp.sqrt(wp.min(wp.min(segment_reach2(pa, pb), segment_reach2(pb, pc)), segment_reach2(pc, pa)))


@wp.func
def cap_levels(a: wp.vec4d, b: wp.vec4d, c: wp.vec4d, cap: int, bins: AxisBins):
    """Cap levels ``(l0, l1)`` of ``cap`` (0 start, 1 end) whose half-lines may meet the
    triangle: rings l = 1..k and the pole l = k + 1 (l0 > l1: none).

    A point at height h beyond the extremity (along the cap's outward direction) and
    distance r from the axis has polar angle atan2(r, h): over the triangle it lies between
    atan2(least r, greatest h) and atan2(greatest r, least h), r's least from
    :func:`axis_reach`, the others at the corners.
    """
    sign = wp.float64(-1.0)
    base = wp.float64(0.0)
    if cap == 1:
        sign = wp.float64(1.0)
        base = wp.float64(bins.sections - 1)
    ha = sign * (a[0] - base)
    hb = sign * (b[0] - base)
    hc = sign * (c[0] - base)
    top = (wp.max(wp.max(ha, hb), hc) + bins.margin) * bins.spacing
    if top <= wp.float64(0.0):
        return 1, 0
    bottom = (wp.min(wp.min(ha, hb), hc) - bins.margin) * bins.spacing
    far = wp.sqrt(wp.max(wp.max(a[2] * a[2] + a[3] * a[3], b[2] * b[2] + b[3] * b[3]), c[2] * c[2] + c[3] * c[3]))
    steepest = HALF_PI
    if bottom > wp.float64(0.0):
        steepest = polar_angle(far, bottom) + ATAN_ERROR
    flattest = polar_angle(wp.max(axis_reach(a, b, c) - bins.radius_margin, wp.float64(0.0)), top) - ATAN_ERROR
    # Level l has polar angle (π/2)(1 - l/(k+1)).
    levels = wp.float64(bins.cap_rings + 1)
    l0 = wp.max(int(wp.ceil(levels * (wp.float64(1.0) - steepest * TWO_OVER_PI) - bins.margin)), 1)
    l1 = wp.min(int(wp.floor(levels * (wp.float64(1.0) - flattest * TWO_OVER_PI) + bins.margin)), bins.cap_rings + 1)
    return l0, l1


@wp.func
def tally(cell: int, part: int, entry: wp.vec4i, listing: int, bins: AxisBins, cursor: wp.array(dtype=wp.int32),
          out_entries: wp.array(dtype=wp.vec4i)):
    """Count a triangle in ``cell`` of ``part`` (``listing`` = 0) or write its ``entry``
    (face, corner indices) at the cell's cursor."""
    k = part * bins.cells + cell
    slot = cursor[k]
    cursor[k] = slot + 1
    if listing != 0:
        out_entries[slot] = entry


@wp.func
def tally_spans(entry: wp.vec4i, spans: wp.vec4i, levels: wp.vec4i, bins: AxisBins, part: int, listing: int,
                caps: int, cursor: wp.array(dtype=wp.int32), out_entries: wp.array(dtype=wp.vec4i)):
    """:func:`tally` a triangle in every cell of its spans: sections × angles ``spans = (i0, i1,
    j0, j1)`` and, unless ``caps`` is 0, cap levels × angles ``levels = (start l0, l1, end l0,
    l1)``; return how many."""
    m = bins.angles
    k = bins.cap_rings
    tallied = int(0)
    for i in range(spans[0], spans[1] + 1):
        for j in range(spans[2], spans[3] + 1):
            tally(i * m + wrapped(j, m), part, entry, listing, bins, cursor, out_entries)
            tallied += 1
    for cap in range(2 * caps):
        l0 = levels[2 * cap]
        l1 = levels[2 * cap + 1]
        base = bins.sections * m + cap * (k * m + 1)
        if l0 <= l1 and l1 == k + 1:
            tally(base + k * m, part, entry, listing, bins, cursor, out_entries)
            tallied += 1
        for level in range(l0, wp.min(l1, k) + 1):
            for j in range(spans[2], spans[3] + 1):
                tally(base + (level - 1) * m + wrapped(j, m), part, entry, listing, bins, cursor, out_entries)
                tallied += 1
    return tallied


@wp.kernel
def count_triangles(
    lattice: wp.array(dtype=wp.vec4d),
    codes: wp.array(dtype=wp.vec2i),
    indices: wp.array(dtype=wp.int32),
    bins: AxisBins,
    first: int,
    part: int,
    counts: wp.array(dtype=wp.int32),
    listed: wp.array(dtype=wp.int32),
    out_faces: wp.array(dtype=wp.int32),
    out_spans: wp.array(dtype=wp.vec4i),
):
    """Triangle ``first + tid``: add one to ``counts[part * cells + cell]`` of every cell it may
    meet and, where there is any, append it to its part's list for :func:`list_triangles`:
    the part's ``listed[part]``-th entry, at ``first + listed[part]``, is the face in
    ``out_faces`` and its spans (:func:`tally_spans`) in ``out_spans`` at twice that and one
    more.

    One thread runs a part's triangles in order (the CPU backend), so each list keeps
    index order and the counters need no atomics.
    """
    face = first + wp.tid()
    ia = indices[3 * face]
    ib = indices[3 * face + 1]
    ic = indices[3 * face + 2]
    if out_of_reach(codes[ia], codes[ib], codes[ic]):
        return
    a = lattice[ia]
    b = lattice[ib]
    c = lattice[ic]
    j0, j1 = angle_span(a, b, c, bins.angles, bins.turn_margin)
    if j0 > j1:
        return
    i0, i1 = section_span(a, b, c, bins)
    s0, s1 = cap_levels(a, b, c, 0, bins)
    e0, e1 = cap_levels(a, b, c, 1, bins)
    spans = wp.vec4i(i0, i1, j0, j1)
    levels = wp.vec4i(s0, s1, e0, e1)
    # Counting writes no entries: the spans' array stands in for them.
    if tally_spans(wp.vec4i(face, ia, ib, ic), spans, levels, bins, part, 0, 1, counts, out_spans) == 0:
        return
    slot = first + listed[part]
    listed[part] = listed[part] + 1
    out_faces[slot] = face
    out_spans[2 * slot] = spans
    out_spans[2 * slot + 1] = levels


@wp.kernel
def list_triangles(
    faces: wp.array(dtype=wp.int32),
    spans: wp.array(dtype=wp.vec4i),
    indices: wp.array(dtype=wp.int32),
    bins: AxisBins,
    first: int,
    part: int,
    caps: int,
    cursor: wp.array(dtype=wp.int32),
    out_entries: wp.array(dtype=wp.vec4i),
):
    """Write the ``tid``-th listed triangle of the part that starts at ``first`` (from
    :func:`count_triangles`) at the cursor of every cell of its spans (the cylinder's only
    where ``caps`` is 0), and advance the cursors (the counts' exclusive scan).

    Each entry is the face and its three corner indices: a half-line then reads its cell's
    corners straight from the vertices, where fetching the indices by face first, in cell
    order, costs one more cache miss per triangle on a large mesh (a third of the cell
    search's time on 1.3M faces); here, in face order, the indices are read in sequence."""
    slot = first + wp.tid()
    face = faces[slot]
    entry = wp.vec4i(face, indices[3 * face], indices[3 * face + 1], indices[3 * face + 2])
    tally_spans(entry, spans[2 * slot], spans[2 * slot + 1], bins, part, 1, caps, cursor, out_entries)


@wp.func
def cell_vertex(cell: int, sections: int, angles: int, cap_rings: int):
    """The grid vertex of a cell (see the module's cell order)."""
    m = angles
    k = cap_rings
    if cell < sections * m:
        return 1 + (k + cell / m) * m + cell % m
    q = cell - sections * m
    cap = q / (k * m + 1)
    u = q - cap * (k * m + 1)
    if u == k * m:
        if cap == 0:
            return 0
        return (sections + 2 * k) * m + 1
    level = u / m + 1
    ring = k - level
    if cap == 1:
        ring = k + sections - 1 + level
    return 1 + ring * m + u % m


@wp.kernel
def sample_cells(
    points: wp.array(dtype=wp.vec3d),
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    vertices: wp.array(dtype=wp.vec3d),
    cell_start: wp.array(dtype=wp.int32),
    cell_entries: wp.array(dtype=wp.vec4i),
    sections: int,
    angles: int,
    cap_rings: int,
    parts: int,
    offset: wp.float64,
    tolerance: wp.float64,
    last: int,
    first: int,
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """The half-line of cell ``first + tid``: its nearest crossing past ``offset`` among the
    cell's triangles (with ``last`` = 1 its farthest), written as
    :func:`kernels.raycast.sample_half_lines` writes it; ``out_face = -1`` for a miss.

    ``cell_start`` is the exclusive scan of the (part, cell) counts, so cell c's triangles
    from part p are at ``cell_start[p C + c] : cell_start[p C + c + 1]`` for C cells (one
    entry more at the end: the total), taken part after part, in ``cell_entries`` (face,
    corner indices into ``vertices``). A triangle is
    crossed where the half-line meets its plane with all three barycentric weights at least
    ``-tolerance``, so that a half-line through a shared edge cannot slip between its two
    triangles. Ties keep the lower triangle index.
    """
    cell = first + wp.tid()
    vertex = cell_vertex(cell, sections, angles, cap_rings)
    section = half_line_section(vertex, sections, angles, cap_rings)
    origin = points[section]
    direction = half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    cells = (sections + 2 * cap_rings) * angles + 2
    best = int(-1)
    reach = wp.float64(0.0)
    best_a = wp.vec3d()
    best_b = wp.vec3d()
    best_c = wp.vec3d()
    for part in range(parts):
        for slot in range(cell_start[part * cells + cell], cell_start[part * cells + cell + 1]):
            entry = cell_entries[slot]
            face = entry[0]
            a = vertices[entry[1]]
            b = vertices[entry[2]]
            c = vertices[entry[3]]
            normal = wp.cross(b - a, c - a)
            across = wp.dot(normal, direction)
            if across == wp.float64(0.0):
                continue
            dist = wp.dot(normal, a - origin) / across
            if dist < offset:
                continue
            if best >= 0 and ((last == 0 and dist >= reach) or (last != 0 and dist <= reach)):
                continue
            wb, wc = plane_weights(origin + dist * direction, a, b, c, normal)
            if wb < -tolerance or wc < -tolerance or wp.float64(1.0) - wb - wc < -tolerance:
                continue
            best = face
            reach = dist
            best_a = a
            best_b = b
            best_c = c
    write_hit(vertex, best, best_a, best_b, best_c, origin, direction, frames[section], out_face, out_distance,
              out_barycentric, out_position, out_local, out_facing)
