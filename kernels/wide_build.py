"""Building the wide tree of :mod:`kernels.wide` (driven by :func:`morph.search.wide.build_tree`).

The triangles are put in Morton order, split level by level at the median of the longest
side of their centres' box, then each leaf's box and entries are written, the boxes are
merged upwards, and every even level's quads packed.
"""

import warp as wp

from .wide import STEPS, Quad, quad_index

wp.set_module_options({"enable_backward": False})

#: Bits per coordinate of the Morton codes that order the triangles (30 in all, so that
#: they sort as int32 keys).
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
    """Morton code of ``p`` in the box from ``low``, ``scale`` steps per unit (1023 across)."""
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


@wp.func
def range_start(node: int, level: int, count: int):
    """First item of node ``node`` (index within its level) at ``level``: items are split
    evenly, (node count) >> level, in 64 bits (2^25 nodes of 2^25 items overflow 32)."""
    return int((wp.int64(node) * wp.int64(count)) >> wp.int64(level))


@wp.func
def select(centres: wp.array(dtype=wp.vec3f), order: wp.array(dtype=wp.int32), start: int, stop: int, nth: int,
           axis: int):
    """Reorder items ``start .. stop - 1`` of ``centres`` and ``order`` (together) so that
    item ``nth`` holds the centre it would hold sorted along ``axis``, none before it
    greater and none after it smaller (Hoare's selection, median-of-three pivots)."""
    lo = start
    hi = stop - 1
    while hi > lo:
        mid = lo + (hi - lo) / 2
        a = centres[lo][axis]
        b = centres[mid][axis]
        c = centres[hi][axis]
        pivot = wp.max(wp.min(a, b), wp.min(wp.max(a, b), c))
        i = lo
        j = hi
        while i <= j:
            while centres[i][axis] < pivot:
                i += 1
            while centres[j][axis] > pivot:
                j -= 1
            if i <= j:
                swap_c = centres[i]
                centres[i] = centres[j]
                centres[j] = swap_c
                swap_o = order[i]
                order[i] = order[j]
                order[j] = swap_o
                i += 1
                j -= 1
        # [lo, j] <= pivot <= [i, hi], and j < i
        if nth <= j:
            hi = j
        elif nth >= i:
            lo = i
        else:
            return


@wp.kernel
def split_level(centres: wp.array(dtype=wp.vec3f), order: wp.array(dtype=wp.int32), count: int, level: int,
                first: int):
    """Node ``first + tid`` of ``level``: its items split at their median along the longest
    side of their centres' box, the lower half first (its two children's items)."""
    node = first + wp.tid()
    start = range_start(node, level, count)
    stop = range_start(node + 1, level, count)
    if stop - start < 2:
        return
    lo = centres[start]
    hi = lo
    for k in range(start + 1, stop):
        lo = wp.min(lo, centres[k])
        hi = wp.max(hi, centres[k])
    extent = hi - lo
    axis = int(0)
    if extent[1] > extent[axis]:
        axis = 1
    if extent[2] > extent[axis]:
        axis = 2
    select(centres, order, start, stop, range_start(2 * node + 1, level + 1, count), axis)


@wp.kernel
def gather_centres(low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d), order: wp.array(dtype=wp.int32),
                   first: int, out_centres: wp.array(dtype=wp.vec3f)):
    """The box centre of triangle ``order[first + tid]``, at ``first + tid``, in float32
    (enough to split on: any split gives a valid tree)."""
    k = first + wp.tid()
    face = order[k]
    out_centres[k] = wp.vec3f(wp.float64(0.5) * (low[face] + high[face]))


@wp.func
def side_steps(value: wp.float64, base: wp.float64, step: wp.float64, up: int):
    """``value`` in steps of ``step`` from ``base``, rounded down (``up``: up), kept in 0 .. 255."""
    steps = wp.floor((value - base) / step)
    if up:
        steps = wp.ceil((value - base) / step)
    return int(wp.clamp(steps, wp.float64(0.0), wp.float64(STEPS)))


@wp.kernel
def pack_quads(low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d), center: wp.vec3d, pad: wp.float64,
               depth: int, level: int, first: int, out_quads: wp.array(dtype=Quad)):
    """The quad of node ``k = 2^level - 1 + first + tid`` (``level`` even, below ``depth``):
    the frame of its box and its grandchildren's boxes (children's, and two empty boxes,
    when ``level + 1 = depth``) in the frame's steps, all relative to ``center``, widened
    by ``pad`` on every side and rounded outward."""
    node = (1 << level) - 1 + first + wp.tid()
    child = 4 * node + 3
    children = 4
    if level + 1 == depth:
        child = 2 * node + 1
        children = 2
    quad = Quad()
    # float32 rounding of the frame moves it by far less than the widening
    quad.base = wp.vec3f(low[node] - center - wp.vec3d(pad, pad, pad))
    extent = high[node] - low[node] + wp.vec3d(pad, pad, pad) * wp.float64(2.0)
    tiny = wp.float64(1.0e-30)  # a point-like mesh (no pad): no division by zero below
    quad.step = wp.vec3f(wp.max(extent / wp.float64(STEPS), wp.vec3d(tiny, tiny, tiny)))
    base = wp.vec3d(quad.base)
    step = wp.vec3d(quad.step)
    for i in range(4):
        for axis in range(3):
            lo_steps = int(STEPS)
            hi_steps = int(0)
            if i < children:
                lo_steps = side_steps(low[child + i][axis] - center[axis] - pad, base[axis], step[axis], 0)
                hi_steps = side_steps(high[child + i][axis] - center[axis] + pad, base[axis], step[axis], 1)
            quad.sides[8 * axis + i] = wp.uint8(lo_steps)
            quad.sides[8 * axis + 4 + i] = wp.uint8(hi_steps)
    out_quads[quad_index(node, level)] = quad


@wp.kernel
def write_first_vertices(keys: wp.array(dtype=wp.int32), vertex_count: int, face_count: int, depth: int,
                         level: int, first: int, out_quads: wp.array(dtype=Quad)):
    """In the quad of node ``2^(level - 2) - 1 + first + tid``, the first vertex in leaf order
    that the subtree of each of its grandchildren (at ``level``) uses first: the first whose
    first use (``keys``, sorted, those of :func:`first_use`) lies in the subtree's slots."""
    node = (1 << (level - 2)) - 1 + first + wp.tid()
    index = quad_index(node, level - 2)
    quad = out_quads[index]
    for i in range(4):
        leaf = ((4 * node + 4 + i) << (depth - level)) - (1 << depth)
        key = 3 * range_start(leaf, depth, face_count)
        lo = int(0)
        hi = vertex_count
        while lo < hi:
            mid = (lo + hi) / 2
            if keys[mid] < key:
                lo = mid + 1
            else:
                hi = mid
        vertex = wp.min(lo, vertex_count - 1)
        for b in range(4):
            quad.sides[24 + 4 * i + b] = wp.uint8((vertex >> (8 * b)) & 255)
    out_quads[index] = quad


@wp.kernel
def first_use(order: wp.array(dtype=wp.int32), indices: wp.array(dtype=wp.int32),
              out_keys: wp.array(dtype=wp.int32)):
    """Slot ``tid`` of the leaves (triangle ``order[tid]``): each corner's key lowered to
    its place ``3 tid + k`` among the leaves' corners, so that a vertex keeps its first."""
    slot = wp.tid()
    face = order[slot]
    for k in range(3):
        wp.atomic_min(out_keys, indices[3 * face + k], 3 * slot + k)

