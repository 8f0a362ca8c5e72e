"""Half-lines cast down a four-wide tree of the triangles, on the CPU: one thread per half-line.

The tree (:class:`WideTree`, built by :mod:`morph.wide`) is a complete binary tree whose
every node splits its triangles at their median along the longest side of their centres'
box; its leaves hold one or two triangles. A half-line descends it two levels at a time:
the four grandchildren's float32 boxes, kept side by side in one quad, are tested at once,
and the nearest one met is entered next. The boxes are widened by far more than float32
rounding, so they only decide where to look; each triangle met is then tested exactly, in
float64, as the cells and the fans test theirs (ties to the lower triangle index).
"""

import warp as wp

from .raycast import half_line_direction, half_line_section, triangle_corners, write_hit

wp.set_module_options({"enable_backward": False})

FAR = wp.constant(wp.float32(3.0e38))


@wp.struct
class WideTree:
    """Quads of boxes and leaves of triangles.

    Node k at an even level L below the root (L < depth) has quad ``quad_index(k, L)``:
    six ``vec4f`` in ``quads`` from ``6 q``, the low x, y, z and high x, y, z corners of its
    four grandchildren 4k + 3 .. 4k + 6 (of its two children 2k + 1, 2k + 2 and two empty
    boxes when L + 1 = depth), in float32 relative to ``center``. Leaf l (node
    ``2^depth - 1 + l``) holds ``entries[leaf_start[l]:leaf_start[l + 1]]``: (face, three
    corner indices into ``vertices``, the mesh's float64 vertices)."""

    quads: wp.array(dtype=wp.vec4f)
    leaf_start: wp.array(dtype=wp.int32)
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
const wp::vec4f* q4 = quads.data;
const int* starts = leaf_start.data;
const wp::vec4i* items = entries.data;
const wp::vec3d* points = vertices.data;
float o[3] = {static_cast<float>(origin[0] - center[0]), static_cast<float>(origin[1] - center[1]),
             static_cast<float>(origin[2] - center[2])};
float inv[3];
int near_side[3];
for (int axis = 0; axis < 3; ++axis) {
    float d = static_cast<float>(direction[axis]);
    if (d == 0.0f) d = 1.0e-20f;  // a finite inverse: no 0 * inf in the slabs
    inv[axis] = 1.0f / d;
    near_side[axis] = inv[axis] >= 0.0f ? 0 : 3;
}
int best = -1;
double reach = 0.0;
float limit = last ? -far_key : far_key;
int node = 0;
int level = 0;
const int first_leaf = (1 << depth) - 1;
while (true) {
    bool descended = false;
    if (level == depth) {
        const int leaf = node - first_leaf;
        for (int slot = starts[leaf]; slot < starts[leaf + 1]; ++slot) {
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
            reach = dist;
        }
        if (best >= 0) limit = static_cast<float>(reach);
    } else {
        const int first_at_level = (1 << level) - 1;
        const wp::vec4f* q = q4 + 6 * (first_at_level / 3 + node - first_at_level);
        int child = 4 * node + 3;
        int child_level = level + 2;
        if (child_level > depth) { child = 2 * node + 1; child_level = depth; }
#if !defined(__CUDA_ARCH__)
        // The four children's quads lie side by side: ask for them now, so that whichever is
        // entered next (or later, from the stack) is on its way while these boxes are tested.
        if (child_level < depth) {
            const int first_child = (1 << child_level) - 1;
            const char* next = reinterpret_cast<const char*>(q4 + 6 * (first_child / 3 + child - first_child));
            for (int line = 0; line < 6 * 4 * 16; line += 64) __builtin_prefetch(next + line);
        }
#endif
        // The four boxes' entries and exits, each slab's nearer plane first.
        float enter[4], leave[4];
#if defined(__CUDA_ARCH__)
        for (int i = 0; i < 4; ++i) { enter[i] = 0.0f; leave[i] = far_key; }
        for (int axis = 0; axis < 3; ++axis) {
            const wp::vec4f lo = q[near_side[axis] + axis];
            const wp::vec4f hi = q[3 - near_side[axis] + axis];
            for (int i = 0; i < 4; ++i) {
                const float t0 = (lo[i] - o[axis]) * inv[axis];
                const float t1 = (hi[i] - o[axis]) * inv[axis];
                enter[i] = t0 > enter[i] ? t0 : enter[i];
                leave[i] = t1 < leave[i] ? t1 : leave[i];
            }
        }
#else
        // Four lanes at once (clang's vector extension, one SSE register).
        typedef float lanes __attribute__((vector_size(16)));
        lanes in = {0.0f, 0.0f, 0.0f, 0.0f};
        lanes out = {far_key, far_key, far_key, far_key};
        for (int axis = 0; axis < 3; ++axis) {
            lanes lo, hi;
            __builtin_memcpy(&lo, &q[near_side[axis] + axis], sizeof(lo));
            __builtin_memcpy(&hi, &q[3 - near_side[axis] + axis], sizeof(hi));
            const lanes t0 = (lo - o[axis]) * inv[axis];
            const lanes t1 = (hi - o[axis]) * inv[axis];
            in = t0 > in ? t0 : in;
            out = t1 < out ? t1 : out;
        }
        for (int i = 0; i < 4; ++i) { enter[i] = in[i]; leave[i] = out[i]; }
#endif
        // The boxes met, keyed so that the one to enter first has the smallest key
        // (its entry; with last, minus its exit), sorted largest key first.
        int met = 0;
        int met_node[4];
        float met_key[4];
        for (int i = 0; i < 4; ++i) {
            const bool ok = enter[i] <= leave[i] && (last ? leave[i] >= limit : enter[i] <= limit);
            if (!ok) continue;
            const float key = last ? -leave[i] : enter[i];
            int j = met;
            while (j > 0 && met_key[j - 1] < key) { met_key[j] = met_key[j - 1]; met_node[j] = met_node[j - 1]; --j; }
            met_key[j] = key;
            met_node[j] = child + i;
            ++met;
        }
        if (met > 0) {
            for (int i = 0; i < met - 1; ++i) { stack_node[count] = met_node[i]; stack_key[count] = met_key[i]; ++count; }
            node = met_node[met - 1];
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
        level = 0;
        for (int k = node + 1; k > 1; k >>= 1) ++level;
    }
}
return best;
"""


@wp.func_native(DESCENT)
def wide_cast(quads: wp.array(dtype=wp.vec4f), leaf_start: wp.array(dtype=wp.int32), entries: wp.array(dtype=wp.vec4i),
              vertices: wp.array(dtype=wp.vec3d), center: wp.vec3d, depth: int, origin: wp.vec3d, direction: wp.vec3d,
              offset: wp.float64, tolerance: wp.float64, last: int) -> int:
    """The triangle of the half-line ``origin + s direction`` (s >= ``offset``, unit
    ``direction``, float64) nearest along it (with ``last``, farthest), -1 for a miss:
    crossed where it meets the plane with every weight at least ``-tolerance``, ties to
    the lower triangle index. Boxes are entered nearest first (with ``last``, farthest
    exit first); one whose entry lies past the best crossing (with ``last``, whose exit
    lies before it) is skipped. The tree's arrays must be contiguous."""
    ...


@wp.kernel
def sample_wide(
    tree: WideTree,
    indices: wp.array(dtype=wp.int32),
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
    writes it; ``out_face = -1`` for a miss. ``indices`` is the mesh's flat (3 F,) index
    buffer, into the tree's vertices (the mesh's own)."""
    vertex = first + wp.tid()
    section = half_line_section(vertex, sections, angles, cap_rings)
    origin = points[section]
    direction = half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    face = wide_cast(tree.quads, tree.leaf_start, tree.entries, tree.vertices, tree.center, tree.depth, origin,
                     direction, offset, tolerance, last)
    a = wp.vec3d()
    b = wp.vec3d()
    c = wp.vec3d()
    if face >= 0:
        a, b, c = triangle_corners(tree.vertices, indices, face)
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
def outward(value: wp.float64, pad: wp.float64):
    return wp.float32(value + pad)


@wp.kernel
def pack_quads(low: wp.array(dtype=wp.vec3d), high: wp.array(dtype=wp.vec3d), center: wp.vec3d, pad: wp.float64,
               depth: int, level: int, first: int, out_quads: wp.array(dtype=wp.vec4f)):
    """The quad of node ``2^level - 1 + first + tid`` (``level`` even, below ``depth``):
    its grandchildren's boxes (children's, and two empty boxes, when ``level + 1 = depth``),
    relative to ``center`` and widened by ``pad`` on every side, in float32."""
    node = (1 << level) - 1 + first + wp.tid()
    child = 4 * node + 3
    children = 4
    if level + 1 == depth:
        child = 2 * node + 1
        children = 2
    q = 6 * quad_index(node, level)
    for axis in range(3):
        lo = wp.vec4f(FAR, FAR, FAR, FAR)
        hi = wp.vec4f(-FAR, -FAR, -FAR, -FAR)
        for i in range(children):
            lo[i] = outward(low[child + i][axis] - center[axis], -pad)
            hi[i] = outward(high[child + i][axis] - center[axis], pad)
        out_quads[q + axis] = lo
        out_quads[q + 3 + axis] = hi

