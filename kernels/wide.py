"""Half-lines cast down a four-wide tree of the triangles, on the CPU: one thread per half-line.

The tree (:class:`WideTree`, built by :mod:`morph.search.wide`) is a complete binary tree whose
every node splits its triangles at their median along the longest side of their centres'
box; its leaves hold one or two triangles. A half-line descends it two levels at a time:
the four grandchildren's boxes, kept side by side in one cache line (:class:`Quad`, a
byte a side, in 255 steps across the box of the quad's node), are tested at once, and the
nearest one met is entered next. The boxes are widened by far more than float32 rounding,
so they only decide where to look; each triangle met is then tested exactly, in float64
(ties to the lower triangle index), on corners the tree keeps in the order its leaves use
them.

On the CPU the half-lines descend it four at a time (:func:`sample_wide_packets`): a packet
of two neighbouring angles on two neighbouring rings, whose paths down the tree are mostly
the same, tests each box for all four at once and enters it where any of them meets it.
On a GPU each half-line descends alone, one thread each (:func:`sample_wide`).
"""

import warp as wp

from .half_lines import half_line_direction, half_line_section, write_hit

wp.set_module_options({"enable_backward": False})

#: Steps across a node's box that its quad's sides count in (a byte's largest value):
#: read in bytes, a quad's four boxes fit one cache line with its frame.
STEPS = wp.constant(255)

Sides = wp.types.vector(length=40, dtype=wp.uint8)

#: Trees this deep or deeper (64k faces or more, some 3 MB: more than a core's L2 holds
#: with the rest of a sampling) have their last subtrees asked for whole (:func:`subtree_level`).
PREFETCH_DEPTH = 16


@wp.struct
class Quad:
    """A node's four grandchildren's boxes, in 64 bytes (one cache line): the frame of the
    node's own box (widened), its low corner ``base`` and ``step`` (its sides over 255),
    float32 relative to the tree's centre; then, in ``sides``, for axis a at ``8 a`` the
    four boxes' low sides and at ``8 a + 4`` their high sides, in steps, rounded outward:
    side ``base[a] + byte step[a]``. Bytes 24 to 39 of a quad two levels above
    :func:`subtree_level` hold, for grandchild i at ``24 + 4 i``, the first vertex its
    subtree's leaves use first (int32, little-endian); elsewhere they are left empty."""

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


def subtree_level(depth):
    """The level of the roots of the subtrees a descent asks for whole, their two quad levels,
    entries and vertices at once, on reaching the quad above them: the even level two quad
    levels above the leaves; -1 on trees shallower than :data:`PREFETCH_DEPTH`."""
    if depth < PREFETCH_DEPTH:
        return -1
    return depth - 4 if depth % 2 == 0 else depth - 3


@wp.func
def quad_index(node: int, level: int):
    """The quad of ``node`` at even ``level``: quads are stored level after level (1, 4,
    16, ... of them), so those above ``level`` number (4^(level/2) - 1) / 3."""
    first = (1 << level) - 1
    return first / 3 + node - first


# The triangle of entry ``slot`` of a leaf, read for its tests: its index, corners, normal
# and the normal's squared length.
TRIANGLE = r"""
const wp::vec4i item = items[slot];
const int face = item[0];
const wp::vec3d a = points[item[1]];
const wp::vec3d b = points[item[2]];
const wp::vec3d c = points[item[3]];
const wp::vec3d normal = wp::cross(wp::sub(b, a), wp::sub(c, a));
const double area = wp::dot(normal, normal);
"""

# The exact test of triangle ``face`` (entry ``slot``, corners a, b, c, ``normal`` and its
# squared length ``area``) against one half-line, in a loop over triangles: where it is
# crossed at least ``offset`` along and nearer than the best crossing so far (with last,
# farther; ties to the lower index), that best is replaced. Written once, for the lone
# descent and for each lane of a packet, so that both find the same triangles.
CROSSING = r"""
const double across = wp::dot(normal, DIRECTION);
if (across == 0.0) continue;
const double dist = wp::div(wp::dot(normal, wp::sub(a, ORIGIN)), across);
if (dist < offset) continue;
if (BEST >= 0) {
    if (dist == REACH) { if (face >= BEST) continue; }
    else if (last ? dist < REACH : dist > REACH) continue;
}
const wp::vec3d p = wp::add(ORIGIN, wp::mul(dist, DIRECTION));
const double wb = wp::div(wp::dot(wp::cross(wp::sub(p, a), wp::sub(c, a)), normal), area);
const double wc = wp::div(wp::dot(wp::cross(wp::sub(b, a), wp::sub(p, a)), normal), area);
if (wb < -tolerance || wc < -tolerance || 1.0 - wb - wc < -tolerance) continue;
BEST_SLOT = slot;
BEST = face;
REACH = dist;
"""


def crossing(suffix=""):
    """:data:`CROSSING` for the half-line ``origin``, ``direction`` and its best crossing
    ``best``, ``best_slot``, ``reach``, each name followed by ``suffix`` (``"[r]"``: lane r's)."""
    names = {"BEST_SLOT": "best_slot", "BEST": "best", "REACH": "reach", "ORIGIN": "origin", "DIRECTION": "direction"}
    text = CROSSING
    for token, name in names.items():  # BEST_SLOT before BEST
        text = text.replace(token, name + suffix)
    return text


# The descent, in C++: Warp's kernel language keeps small arrays indexed at run time (the
# stack, the boxes met) in memory, which is far slower on the CPU. The triangles are tested
# with Warp's own vector functions (:data:`CROSSING`). (Warp's headers define ``float(x)``
# as a macro: casts here are spelled ``static_cast``.)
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
LEAF_TRIANGLE
CROSSING_ALONE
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
""".replace("LEAF_TRIANGLE", TRIANGLE).replace("CROSSING_ALONE", crossing())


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


# Four half-lines at once, on the CPU: each quad's boxes are tested for all four in one
# pass, in 16 lanes (lane 4 b + r: box b, half-line r), and a box is entered with the mask
# of the half-lines that meet it (entry at most their own best crossing so far). Stack
# entries keep each half-line's key, so that a half-line whose best crossing has since
# come nearer drops out of a box on the way back up. Each half-line ends with the crossing
# it finds alone: the same triangles are tested exactly, only in another order. On a GPU
# (never launched there: it keeps one thread per half-line) it runs the descent lane by lane.
PACKET = r"""
#if defined(__CUDA_ARCH__)
wp::vec4i slots(-1, -1, -1, -1);
const wp::vec3d lane_origin[4] = {o0, o1, o2, o3};
const wp::vec3d lane_direction[4] = {d0, d1, d2, d3};
for (int lane = 0; lane < 4; ++lane) {
    if (!((rays >> lane) & 1)) continue;
    const wp::vec3d origin = lane_origin[lane];
    const wp::vec3d direction = lane_direction[lane];
    auto descend = [&]() -> int {
DESCENT_BODY
    };
    slots[lane] = descend();
}
return slots;
#else
const int STACK = 48;
const float far_key = 3.0e38f;
typedef float lanes16 __attribute__((vector_size(64)));
typedef int ints16 __attribute__((vector_size(64)));
typedef float lanes8 __attribute__((vector_size(32)));
typedef int ints8 __attribute__((vector_size(32)));
typedef float lanes4 __attribute__((vector_size(16)));
typedef int ints4 __attribute__((vector_size(16)));
typedef unsigned char bytes8 __attribute__((vector_size(8)));
const unsigned char* q8 = reinterpret_cast<const unsigned char*>(quads.data);
const wp::vec4i* items = entries.data;
const wp::vec3d* points = vertices.data;
const long long faces = entries.shape[0];
const int first_leaf = (1 << depth) - 1;
// as subtree_level(depth)
const int subtree = depth < PREFETCH_DEPTH ? -1 : (depth % 2 == 0 ? depth - 4 : depth - 3);
const wp::vec3d origin[4] = {o0, o1, o2, o3};
const wp::vec3d direction[4] = {d0, d1, d2, d3};
// Each half-line's origin and inverse direction, repeated for the four boxes.
lanes16 o16[3], inv16[3];
ints16 positive16[3];
for (int axis = 0; axis < 3; ++axis) {
    lanes4 o4, inv4;
    for (int r = 0; r < 4; ++r) {
        o4[r] = static_cast<float>(origin[r][axis] - center[axis]);
        float d = static_cast<float>(direction[r][axis]);
        if (d == 0.0f) d = 1.0e-20f;  // a finite inverse: no 0 * inf in the slabs
        inv4[r] = 1.0f / d;
    }
    o16[axis] = __builtin_shufflevector(o4, o4, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
    inv16[axis] = __builtin_shufflevector(inv4, inv4, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
    positive16[axis] = inv16[axis] >= 0.0f;
}
int best[4], best_slot[4];
double reach[4];
float limit[4];
for (int r = 0; r < 4; ++r) { best[r] = -1; best_slot[r] = -1; reach[r] = 0.0; limit[r] = last ? -far_key : far_key; }
lanes4 limit4 = {limit[0], limit[1], limit[2], limit[3]};
lanes16 limit16 = __builtin_shufflevector(limit4, limit4, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
int stack_node[STACK];
unsigned stack_mask[STACK];
lanes4 stack_key[STACK];
int count = 0;
int node = 0;
int level = 0;
unsigned mask = static_cast<unsigned>(rays) & 15u;
while (mask) {
    bool descended = false;
    if (level == depth) {
        const long long leaf = node - first_leaf;
        const int stop = static_cast<int>(((leaf + 1) * faces) >> depth);
        for (int slot = static_cast<int>((leaf * faces) >> depth); slot < stop; ++slot) {
LEAF_TRIANGLE
            for (unsigned m = mask; m; m &= m - 1) {
                const int r = __builtin_ctz(m);
CROSSING_LANE
                limit[r] = static_cast<float>(dist);
            }
        }
        limit4 = (lanes4){limit[0], limit[1], limit[2], limit[3]};
        limit16 = __builtin_shufflevector(limit4, limit4, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
    } else {
        const int first_at_level = (1 << level) - 1;
        const unsigned char* q = q8 + 64 * (first_at_level / 3 + node - first_at_level);
        const float* frame = reinterpret_cast<const float*>(q);  // base x, y, z, then step
        q += 24;
        int child = 4 * node + 3;
        int child_level = level + 2;
        if (child_level > depth) { child = 2 * node + 1; child_level = depth; }
        // The children's quads, side by side: on their way while these boxes are tested.
        if (child_level < depth) {
            const int first_child = (1 << child_level) - 1;
            const char* next = reinterpret_cast<const char*>(q8 + 64 * (first_child / 3 + child - first_child));
            for (int line = 0; line < 4 * 64; line += 64) __builtin_prefetch(next + line);
        }
        lanes16 in = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
        lanes16 out = in + far_key;
        for (int axis = 0; axis < 3; ++axis) {
            bytes8 sides;
            __builtin_memcpy(&sides, q + 8 * axis, sizeof(sides));
            const lanes8 steps = __builtin_convertvector(sides, lanes8);
            const lanes16 lo = __builtin_shufflevector(steps, steps, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3);
            const lanes16 hi = __builtin_shufflevector(steps, steps, 4, 4, 4, 4, 5, 5, 5, 5, 6, 6, 6, 6, 7, 7, 7, 7);
            const lanes16 start = (frame[axis] - o16[axis]) * inv16[axis];
            const lanes16 stride = frame[3 + axis] * inv16[axis];
            const lanes16 t_lo = start + lo * stride;
            const lanes16 t_hi = start + hi * stride;
            const lanes16 t0 = positive16[axis] ? t_lo : t_hi;
            const lanes16 t1 = positive16[axis] ? t_hi : t_lo;
            in = t0 > in ? t0 : in;
            out = t1 < out ? t1 : out;
        }
        const ints16 ok = last ? ((in <= out) & (out >= limit16)) : ((in <= out) & (in <= limit16));
        const lanes16 key16 = last ? -out : in;
        // Each box's key: the least of the keys of the half-lines that meet it.
        const lanes16 met_keys = ok ? key16 : in + far_key;
        const lanes16 pairs = __builtin_shufflevector(met_keys, met_keys, 1, 0, 3, 2, 5, 4, 7, 6, 9, 8, 11, 10, 13, 12, 15, 14);
        const lanes16 least2 = pairs < met_keys ? pairs : met_keys;
        const lanes16 halves = __builtin_shufflevector(least2, least2, 2, 3, 0, 1, 6, 7, 4, 5, 10, 11, 8, 9, 14, 15, 12, 13);
        const lanes16 least = halves < least2 ? halves : least2;
        unsigned bits = 0;
#if defined(__AVX__)
        const ints8 ok_lo = __builtin_shufflevector(ok, ok, 0, 1, 2, 3, 4, 5, 6, 7);
        const ints8 ok_hi = __builtin_shufflevector(ok, ok, 8, 9, 10, 11, 12, 13, 14, 15);
        bits = static_cast<unsigned>(__builtin_ia32_movmskps256(reinterpret_cast<lanes8>(ok_lo))) |
               (static_cast<unsigned>(__builtin_ia32_movmskps256(reinterpret_cast<lanes8>(ok_hi))) << 8);
#else
        for (int l = 0; l < 16; ++l) bits |= (ok[l] ? 1u : 0u) << l;
#endif
        // The boxes met, sorted largest key first: the one to enter next comes last.
        int met = 0;
        int met_box[4];
        float met_key[4];
        unsigned box_mask[4];
        for (int b = 0; b < 4; ++b) {
            const unsigned m = (bits >> (4 * b)) & mask;
            box_mask[b] = m;
            if (!m) continue;
            const float key = least[4 * b];
            int j = met;
            while (j > 0 && met_key[j - 1] < key) { met_key[j] = met_key[j - 1]; met_box[j] = met_box[j - 1]; --j; }
            met_key[j] = key;
            met_box[j] = b;
            ++met;
        }
        if (child_level == depth) {
            for (int j = 0; j < met; ++j) {
                const long long leaf = child + met_box[j] - first_leaf;
                __builtin_prefetch(items + ((leaf * faces) >> depth));
            }
        }
        if (child_level == subtree) {
            // The boxes met root the last subtrees of two quad levels: ask for their quads,
            // entries and vertices at once, not one level after the other: on a tree far
            // larger than the caches, each level would otherwise wait for memory.
            const int first_below = (1 << (subtree + 2)) - 1;
            const int leaves = 1 << (depth - subtree);
            for (int j = 0; j < met; ++j) {
                const int root = child + met_box[j];
                const char* below = reinterpret_cast<const char*>(q8 + 64 * (first_below / 3 + 4 * root + 3 - first_below));
                for (int line = 0; line < 4 * 64; line += 64) __builtin_prefetch(below + line);
                const long long leaf = static_cast<long long>(root + 1) * leaves - 1 - first_leaf;
                const char* entry = reinterpret_cast<const char*>(items + ((leaf * faces) >> depth));
                const char* entries_end = reinterpret_cast<const char*>(items + (((leaf + leaves) * faces) >> depth));
                for (const char* e = entry; e < entries_end + 63; e += 64) __builtin_prefetch(e);
                int first_vertex;
                __builtin_memcpy(&first_vertex, q + 24 + 4 * met_box[j], sizeof(first_vertex));
                // about half a new vertex per triangle
                const char* vertex = reinterpret_cast<const char*>(points + first_vertex);
                const char* vertices_end = vertex + 12 * (entries_end - entry) / 16 + 64;
                for (const char* v = vertex; v < vertices_end; v += 64) __builtin_prefetch(v);
            }
        }
        if (met > 0) {
            for (int j = 0; j < met - 1; ++j) {
                const int b = met_box[j];
                stack_node[count] = child + b;
                stack_mask[count] = box_mask[b];
                lanes4 keys;
                __builtin_memcpy(&keys, reinterpret_cast<const float*>(&key16) + 4 * b, sizeof(keys));
                stack_key[count] = keys;
                ++count;
            }
            const int b = met_box[met - 1];
            node = child + b;
            mask = box_mask[b];
            level = child_level;
            descended = true;
        }
    }
    if (!descended) {
        bool found = false;
        while (count > 0) {
            --count;
            const lanes4 key = stack_key[count];
            const ints4 keep = last ? (-key >= limit4) : (key <= limit4);
            unsigned m = stack_mask[count];
            for (int r = 0; r < 4; ++r) if (!keep[r]) m &= ~(1u << r);
            if (m) { node = stack_node[count]; mask = m; found = true; break; }
        }
        if (!found) break;
        level = 31 - __builtin_clz(static_cast<unsigned>(node + 1));
    }
}
return wp::vec4i(best_slot[0], best_slot[1], best_slot[2], best_slot[3]);
#endif
""".replace("DESCENT_BODY", DESCENT).replace("LEAF_TRIANGLE", TRIANGLE).replace("CROSSING_LANE", crossing("[r]"))
PACKET = PACKET.replace("PREFETCH_DEPTH", str(PREFETCH_DEPTH))


@wp.func_native(PACKET)
def wide_cast_packet(quads: wp.array(dtype=Quad), entries: wp.array(dtype=wp.vec4i), vertices: wp.array(dtype=wp.vec3d),
                     center: wp.vec3d, depth: int, o0: wp.vec3d, o1: wp.vec3d, o2: wp.vec3d, o3: wp.vec3d,
                     d0: wp.vec3d, d1: wp.vec3d, d2: wp.vec3d, d3: wp.vec3d, rays: int, offset: wp.float64,
                     tolerance: wp.float64, last: int) -> wp.vec4i:
    """:func:`wide_cast` for the half-lines ``o_r + s d_r`` of the set bits r of ``rays``
    (0 to 15), at once: their four slots in ``entries`` (-1 for a miss or an unset bit)."""
    ...


@wp.func
def packet_vertex(packet: int, lane: int, sections: int, angles: int, cap_rings: int, start: int, stop: int):
    """The grid vertex of lane ``lane`` (0 to 3) of ``packet``, -1 for none or one outside
    ``start .. stop - 1``. Packet 0 holds the start pole, the last the end pole; packet
    ``1 + R ceil(m / 2) + J`` the vertices of rings 2R, 2R + 1 (of the rings of all three
    sheets, in vertex order) and angles 2J, 2J + 1, lane ``2 dr + dj`` ring 2R + dr, angle 2J + dj."""
    rings = sections + 2 * cap_rings
    pairs = (angles + 1) / 2
    blocks = ((rings + 1) / 2) * pairs
    vertex = int(-1)
    if packet == 0:
        if lane == 0:
            vertex = 0
    elif packet == blocks + 1:
        if lane == 0:
            vertex = rings * angles + 1
    else:
        block = packet - 1
        ring = 2 * (block / pairs) + lane / 2
        j = 2 * (block % pairs) + lane % 2
        if ring < rings and j < angles:
            vertex = 1 + ring * angles + j
    if vertex < start or vertex >= stop:
        vertex = -1
    return vertex


@wp.func
def write_slot(
    tree: WideTree,
    vertex: int,
    slot: int,
    origin: wp.vec3d,
    direction: wp.vec3d,
    frame: wp.mat33d,
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """Write grid vertex ``vertex``'s sample from the entry ``slot`` its descent found (-1: a miss)."""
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
    write_hit(vertex, face, a, b, c, origin, direction, frame, out_face, out_distance, out_barycentric, out_position,
              out_local, out_facing)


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
    write_slot(tree, vertex, slot, origin, direction, frames[section], out_face, out_distance, out_barycentric,
               out_position, out_local, out_facing)


@wp.kernel
def sample_wide_packets(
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
    start: int,
    stop: int,
    first: int,
    out_face: wp.array(dtype=wp.int32),
    out_distance: wp.array(dtype=wp.float64),
    out_barycentric: wp.array(dtype=wp.vec3d),
    out_position: wp.array(dtype=wp.vec3d),
    out_local: wp.array(dtype=wp.vec3d),
    out_facing: wp.array(dtype=wp.float64),
):
    """The half-lines of packet ``first + tid`` (:func:`packet_vertex`) that lie in grid
    vertices ``start .. stop - 1``, down the tree at once (:func:`wide_cast_packet`), each
    written as :func:`sample_wide` writes it."""
    packet = first + wp.tid()
    v0 = packet_vertex(packet, 0, sections, angles, cap_rings, start, stop)
    v1 = packet_vertex(packet, 1, sections, angles, cap_rings, start, stop)
    v2 = packet_vertex(packet, 2, sections, angles, cap_rings, start, stop)
    v3 = packet_vertex(packet, 3, sections, angles, cap_rings, start, stop)
    rays = int(0)
    spare = int(-1)  # a lane's vertex, given to the empty lanes (their bits stay unset)
    if v3 >= 0:
        rays = rays | 8
        spare = v3
    if v2 >= 0:
        rays = rays | 4
        spare = v2
    if v1 >= 0:
        rays = rays | 2
        spare = v1
    if v0 >= 0:
        rays = rays | 1
        spare = v0
    if rays == 0:
        return
    if v0 < 0:
        v0 = spare
    if v1 < 0:
        v1 = spare
    if v2 < 0:
        v2 = spare
    if v3 < 0:
        v3 = spare
    o0 = points[half_line_section(v0, sections, angles, cap_rings)]
    o1 = points[half_line_section(v1, sections, angles, cap_rings)]
    o2 = points[half_line_section(v2, sections, angles, cap_rings)]
    o3 = points[half_line_section(v3, sections, angles, cap_rings)]
    d0 = half_line_direction(v0, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    d1 = half_line_direction(v1, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    d2 = half_line_direction(v2, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    d3 = half_line_direction(v3, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
    slots = wide_cast_packet(tree.quads, tree.entries, tree.vertices, tree.center, tree.depth, o0, o1, o2, o3, d0, d1,
                             d2, d3, rays, offset, tolerance, last)
    for lane in range(4):
        if (rays >> lane) & 1:
            vertex = packet_vertex(packet, lane, sections, angles, cap_rings, start, stop)
            section = half_line_section(vertex, sections, angles, cap_rings)
            origin = points[section]
            direction = half_line_direction(vertex, frames, angle_cos_sin, level_cos_sin, sections, angles, cap_rings)
            write_slot(tree, vertex, slots[lane], origin, direction, frames[section], out_face, out_distance,
                       out_barycentric, out_position, out_local, out_facing)
