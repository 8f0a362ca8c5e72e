"""Half-lines cast down a four-wide tree of the triangles, on the CPU: one thread per half-line.

The tree (:class:`WideTree`, built by :mod:`morph.wide`) is a complete binary tree whose
every node splits its triangles at their median along the longest side of their centres'
box; its leaves hold one or two triangles. A half-line descends it two levels at a time:
the four grandchildren's boxes, kept side by side in one cache line (:class:`Quad`, a
byte a side, in 255 steps across the box of the quad's node), are tested at once, and the
nearest one met is entered next. The boxes are widened by far more than float32 rounding,
so they only decide where to look; each triangle met is then tested exactly, in float64,
as the cells and the fans test theirs (ties to the lower triangle index), on corners the
tree keeps in the order its leaves use them.
"""

import warp as wp

from .raycast import half_line_direction, half_line_section, write_hit

wp.set_module_options({"enable_backward": False})

#: Steps across a node's box that its quad's sides count in (a byte's largest value):
#: read in bytes, a quad fits one cache line, where four float32 boxes took 96 bytes,
#: and on the 1.3M-face benchmark mesh the descents took 0.9 of the time.
STEPS = wp.constant(255)

Sides = wp.types.vector(length=40, dtype=wp.uint8)


@wp.struct
class Quad:
    """A node's four grandchildren's boxes, in 64 bytes (one cache line): the frame of the
    node's own box (widened), its low corner ``base`` and ``step`` (its sides over 255),
    float32 relative to the tree's centre; then, in ``sides``, for axis a at ``8 a`` the
    four boxes' low sides and at ``8 a + 4`` their high sides, in steps, rounded outward:
    side ``base[a] + byte step[a]`` (bytes 24 to 39 are left empty, to fill the line)."""

    base: wp.vec3f
    step: wp.vec3f
    sides: Sides


@wp.struct
class WideTree:
    """Quads of boxes and leaves of triangles.

    Node k at an even level L below the root (L < depth) has quad ``quads[quad_index(k, L)]``
    (:class:`Quad`): the boxes of its four grandchildren 4k + 3 .. 4k + 6 (of its two
    children 2k + 1, 2k + 2 and two empty boxes, low 255 and high 0, when L + 1 = depth).
    Leaf l (node ``2^depth - 1 + l``) holds ``entries[(l F) >> depth : ((l + 1) F) >> depth]``
    of the F entries: (face, three corner indices into ``vertices``, a float64 copy of the
    mesh's vertices in the order the leaves first use them, so that a leaf's corners
    mostly share a cache line or two)."""

    quads: wp.array(dtype=Quad)
    entries: wp.array(dtype=wp.vec4i)
    vertices: wp.array(dtype=wp.vec3d)
    center: wp.vec3d
    depth: int


@wp.func
def quad_index(node: int, level: int):
    """The quad of ``node`` at even ``level``: quads are stored level after level (1, 4,
    16, ... of them), so those above ``level`` number (4^(level/2) - 1) / 3."""
    first = (1 << level) - 1
    return first / 3 + node - first


# The descent, in C++: Warp's kernel language keeps small arrays indexed at run time (the
# stack, the boxes met) in memory, which took 1.3 to 1.85 times as long. The triangles are tested
# with Warp's own vector functions, in the order the cells and the fans test theirs, so
# that all three keep the same triangles to the bit. (Warp's headers define ``float(x)`` as a
# macro: casts here are spelled ``static_cast``.)
DESCENT = r"""
const int STACK = 48;
int stack_node[STACK];
float stack_key[STACK];
int count = 0;
const float far_key = 3.0e38f;
const unsigned char* q8 = reinterpret_cast<const unsigned char*>(quads.data);
const wp::vec4i* items = entries.data;
const wp::vec3d* points = vertices.data;
const long long faces = entries.shape[0];
float o[3] = {static_cast<float>(origin[0] - center[0]), static_cast<float>(origin[1] - center[1]),
             static_cast<float>(origin[2] - center[2])};
float inv[3];
for (int axis = 0; axis < 3; ++axis) {
    float d = static_cast<float>(direction[axis]);
    if (d == 0.0f) d = 1.0e-20f;  // a finite inverse: no 0 * inf in the slabs
    inv[axis] = 1.0f / d;
}
int best = -1;
int best_slot = -1;
double reach = 0.0;
float limit = last ? -far_key : far_key;
int node = 0;
int level = 0;
const int first_leaf = (1 << depth) - 1;
while (true) {
    bool descended = false;
    if (level == depth) {
        const long long leaf = node - first_leaf;
        const int stop = static_cast<int>(((leaf + 1) * faces) >> depth);
        for (int slot = static_cast<int>((leaf * faces) >> depth); slot < stop; ++slot) {
            const wp::vec4i item = items[slot];
            const int face = item[0];
            const wp::vec3d a = points[item[1]];
            const wp::vec3d b = points[item[2]];
            const wp::vec3d c = points[item[3]];
            const wp::vec3d normal = wp::cross(wp::sub(b, a), wp::sub(c, a));
            const double across = wp::dot(normal, direction);
            if (across == 0.0) continue;
            const double dist = wp::div(wp::dot(normal, wp::sub(a, origin)), across);
            if (dist < offset) continue;
            if (best >= 0) {
                if (dist == reach) { if (face >= best) continue; }
                else if (last ? dist < reach : dist > reach) continue;
            }
            const wp::vec3d p = wp::add(origin, wp::mul(dist, direction));
            const double area = wp::dot(normal, normal);
            const double wb = wp::div(wp::dot(wp::cross(wp::sub(p, a), wp::sub(c, a)), normal), area);
            const double wc = wp::div(wp::dot(wp::cross(wp::sub(b, a), wp::sub(p, a)), normal), area);
            if (wb < -tolerance || wc < -tolerance || 1.0 - wb - wc < -tolerance) continue;
            best = face;
            best_slot = slot;
            reach = dist;
        }
        if (best >= 0) limit = static_cast<float>(reach);
    } else {
        const int first_at_level = (1 << level) - 1;
        const unsigned char* q = q8 + 64 * (first_at_level / 3 + node - first_at_level);
        const float* frame = reinterpret_cast<const float*>(q);  // base x, y, z, then step
        const float* base = frame;
        const float* step = frame + 3;
        q += 24;
        int child = 4 * node + 3;
        int child_level = level + 2;
        if (child_level > depth) { child = 2 * node + 1; child_level = depth; }
        // The four boxes' entries and exits: side base + k step is met at
        // (base - o) inv + k (step inv).
        float enter[4], leave[4];
        float start[3], stride[3];
        for (int axis = 0; axis < 3; ++axis) {
            start[axis] = (base[axis] - o[axis]) * inv[axis];
            stride[axis] = step[axis] * inv[axis];
        }
#if !defined(__CUDA_ARCH__)
        // The four children's quads lie side by side: ask for them now, so that whichever is
        // entered next (or later, from the stack) is on its way while these boxes are tested.
        if (child_level < depth) {
            const int first_child = (1 << child_level) - 1;
            const char* next = reinterpret_cast<const char*>(q8 + 64 * (first_child / 3 + child - first_child));
            for (int line = 0; line < 4 * 64; line += 64) __builtin_prefetch(next + line);
        }
        // An axis's eight sides at once, then its four entries and exits (clang's vector
        // extension: SSE or AVX registers).
        typedef float lanes8 __attribute__((vector_size(32)));
        typedef float lanes __attribute__((vector_size(16)));
        typedef unsigned char bytes8 __attribute__((vector_size(8)));
        lanes in = {0.0f, 0.0f, 0.0f, 0.0f};
        lanes out = {far_key, far_key, far_key, far_key};
        for (int axis = 0; axis < 3; ++axis) {
            bytes8 sides;
            __builtin_memcpy(&sides, q + 8 * axis, sizeof(sides));
            const lanes8 t = start[axis] + __builtin_convertvector(sides, lanes8) * stride[axis];
            const lanes t_lo = __builtin_shufflevector(t, t, 0, 1, 2, 3);
            const lanes t_hi = __builtin_shufflevector(t, t, 4, 5, 6, 7);
            const bool positive = inv[axis] >= 0.0f;
            const lanes t0 = positive ? t_lo : t_hi;
            const lanes t1 = positive ? t_hi : t_lo;
            in = t0 > in ? t0 : in;
            out = t1 < out ? t1 : out;
        }
        for (int i = 0; i < 4; ++i) { enter[i] = in[i]; leave[i] = out[i]; }
#else
        for (int i = 0; i < 4; ++i) { enter[i] = 0.0f; leave[i] = far_key; }
        for (int axis = 0; axis < 3; ++axis) {
            const bool positive = inv[axis] >= 0.0f;
            for (int i = 0; i < 4; ++i) {
                const float t_lo = start[axis] + static_cast<float>(q[8 * axis + i]) * stride[axis];
                const float t_hi = start[axis] + static_cast<float>(q[8 * axis + 4 + i]) * stride[axis];
                const float t0 = positive ? t_lo : t_hi;
                const float t1 = positive ? t_hi : t_lo;
                enter[i] = t0 > enter[i] ? t0 : enter[i];
                leave[i] = t1 < leave[i] ? t1 : leave[i];
            }
        }
#endif
        // The boxes met, keyed so that the one to enter first has the smallest key
        // (its entry; with last, minus its exit), sorted largest key first.
        int met = 0;
        int met_slot[4];
        float met_key[4];
        for (int i = 0; i < 4; ++i) {
            const bool ok = enter[i] <= leave[i] && (last ? leave[i] >= limit : enter[i] <= limit);
            if (!ok) continue;
            const float key = last ? -leave[i] : enter[i];
            int j = met;
            while (j > 0 && met_key[j - 1] < key) { met_key[j] = met_key[j - 1]; met_slot[j] = met_slot[j - 1]; --j; }
            met_key[j] = key;
            met_slot[j] = i;
            ++met;
        }
#if !defined(__CUDA_ARCH__)
        // The leaves met: ask for their entries now.
        if (child_level == depth) {
            for (int j = 0; j < met; ++j) {
                const long long leaf = child + met_slot[j] - first_leaf;
                __builtin_prefetch(items + ((leaf * faces) >> depth));
            }
        }
#endif
        if (met > 0) {
            for (int j = 0; j < met - 1; ++j) {
                const int i = met_slot[j];
                stack_node[count] = child + i;
                stack_key[count] = met_key[j];
                ++count;
            }
            node = child + met_slot[met - 1];
            level = child_level;
            descended = true;
        }
    }
    if (!descended) {
        bool found = false;
        while (count > 0) {
            --count;
            const float key = stack_key[count];
            if (last ? -key >= limit : key <= limit) { node = stack_node[count]; found = true; break; }
        }
        if (!found) break;
#if defined(__CUDA_ARCH__)
        level = 31 - __clz(node + 1);
#else
        level = 31 - __builtin_clz(static_cast<unsigned>(node + 1));
#endif
    }
}
return best_slot;
"""


@wp.func_native(DESCENT)
def wide_cast(quads: wp.array(dtype=Quad), entries: wp.array(dtype=wp.vec4i), vertices: wp.array(dtype=wp.vec3d),
              center: wp.vec3d, depth: int, origin: wp.vec3d, direction: wp.vec3d, offset: wp.float64,
              tolerance: wp.float64, last: int) -> int:
    """The slot in ``entries`` of the triangle of the half-line ``origin + s direction``
    (s >= ``offset``, unit ``direction``, float64) nearest along it (with ``last``,
    farthest), -1 for a miss:
    crossed where it meets the plane with every weight at least ``-tolerance``, ties to
    the lower triangle index. Boxes are entered nearest first (with ``last``, farthest
    exit first); one whose entry lies past the best crossing (with ``last``, whose exit
    lies before it) is skipped. The tree's arrays must be contiguous."""
    ...


@wp.kernel
def sample_wide(
    tree: WideTree,
    points: wp.array(dtype=wp.vec3d),
    frames: wp.array(dtype=wp.mat33d),
    angle_cos_sin: wp.array(dtype=wp.vec2d),
    level_cos_sin: wp.array(dtype=wp.vec2d),
    sections: int,
    angles: int,
    cap_rings: int,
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
    """Grid half-line ``first + tid`` down the tree: its nearest crossing past ``offset``
    (with ``last`` = 1 its farthest), written as :func:`kernels.raycast.sample_half_lines`
    writes it; ``out_face = -1`` for a miss."""
    vertex = first + wp.tid()
    section = half_line_section(vertex, sections, angles, cap_rings)
    origin = points[section]
    direction = half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    slot = wide_cast(tree.quads, tree.entries, tree.vertices, tree.center, tree.depth, origin, direction, offset,
                     tolerance, last)
    face = int(-1)
    a = wp.vec3d()
    b = wp.vec3d()
    c = wp.vec3d()
    if slot >= 0:
        # the corners the descent has just read, still in cache
        entry = tree.entries[slot]
        face = entry[0]
        a = tree.vertices[entry[1]]
        b = tree.vertices[entry[2]]
        c = tree.vertices[entry[3]]
    write_hit(vertex, face, a, b, c, origin, direction, frames[section], out_face, out_distance, out_barycentric,
              out_position, out_local, out_facing)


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
def first_use(order: wp.array(dtype=wp.int32), indices: wp.array(dtype=wp.int32),
              out_keys: wp.array(dtype=wp.int32)):
    """Slot ``tid`` of the leaves (triangle ``order[tid]``): each corner's key lowered to
    its place ``3 tid + k`` among the leaves' corners, so that a vertex keeps its first."""
    slot = wp.tid()
    face = order[slot]
    for k in range(3):
        wp.atomic_min(out_keys, indices[3 * face + k], 3 * slot + k)

