"""Axis and vertex interpolation with moving frames (paper, section 4; DESIGN.md)."""

import numpy as np
import warp as wp

from kernels import interpolate

from . import quaternions, splines
from .device import cpu_threads, launch, launch_split, resolve
from .errors import InputError

ANCHORS = ("start", "middle", "end")
TURNS = ("short", "long")


def anchor_section(anchor, sections):
    """Section index of ``anchor`` ("start", "middle" or "end") on an axis of ``sections`` points."""
    if anchor not in ANCHORS:
        raise InputError(f"anchor must be one of {', '.join(ANCHORS)}, got {anchor!r}")
    return {"start": 0, "middle": (sections - 1) // 2, "end": sections - 1}[anchor]


def axis_offsets(points, frames):
    """Local offsets ``X_i = R_{i-1}^T (γ_i - γ_{i-1})`` ``(n-1, 3)`` and relative rotations
    ``r_i = R_{i-1}^T R_i`` as unit quaternions ``(n-1, 4)``, for i = 1..n-1."""
    offsets = np.einsum("nji,nj->ni", frames[:-1], np.diff(points, axis=0))
    relative = np.einsum("nji,njk->nik", frames[:-1], frames[1:])
    return offsets, quaternions.from_matrix(relative)


def interpolate_axis(source_points, source_frames, target_points, target_frames, times, anchor="start", turn="short"):
    """The in-between axes at ``times``, as moving frames.

    Offsets are lerped and relative rotations slerped on their shorter arc; the anchor
    section's point is lerped and its frame slerped on the shorter arc (``turn="short"``)
    or the longer one (``turn="long"``); the polyline is then rebuilt outward from the
    anchor with ``γ_i = γ_{i-1} + R_{i-1} X_i`` and ``R_i = R_{i-1} r_i``.

    Parameters
    ----------
    source_points, target_points : (n, 3) float64
    source_frames, target_frames : (n, 3, 3) float64, tangent in column 0
    times : (T,) float
    anchor : "start", "middle" or "end"
    turn : "short" or "long"

    Returns
    -------
    points : (T, n, 3) float64
    frames : (T, n, 3, 3) float64
    """
    if turn not in TURNS:
        raise InputError(f"turn must be 'short' or 'long', got {turn!r}")
    n = len(source_points)
    if len(target_points) != n:
        raise InputError(f"both axes must have the same number of sections, got {n} and {len(target_points)}")
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    a = anchor_section(anchor, n)
    x_a, q_a = axis_offsets(source_points, source_frames)
    x_b, q_b = axis_offsets(target_points, target_frames)
    w = times[:, None, None]
    offsets = (1.0 - w) * x_a + w * x_b  # (T, n-1, 3)
    relative = quaternions.to_matrix(quaternions.slerp(q_a, quaternions.shorter_arc(q_a, q_b), times))

    anchor_a = quaternions.from_matrix(source_frames[a])
    anchor_b = quaternions.shorter_arc(anchor_a, quaternions.from_matrix(target_frames[a]))
    if turn == "long":
        anchor_b = -anchor_b
    anchor_points = (1.0 - times[:, None]) * source_points[a] + times[:, None] * target_points[a]
    anchor_frames = quaternions.to_matrix(quaternions.slerp(anchor_a, anchor_b, times))
    return rebuilt_axis(anchor_points, anchor_frames, offsets, relative, a)


def rebuilt_axis(anchor_points, anchor_frames, offsets, relative, a):
    """The axes rebuilt outward from section ``a``: ``γ_i = γ_{i-1} + R_{i-1} X_i``,
    ``R_i = R_{i-1} r_i`` after it and the inverse steps before it.

    anchor_points : (T, 3), anchor_frames : (T, 3, 3), the anchor section's point and frame
    offsets : (T, n-1, 3) the X_i; relative : (T, n-1, 3, 3) the r_i as matrices
    Returns ``(points (T, n, 3), frames (T, n, 3, 3))``.
    """
    count, n = len(anchor_points), offsets.shape[1] + 1
    points = np.empty((count, n, 3))
    frames = np.empty((count, n, 3, 3))
    points[:, a] = anchor_points
    frames[:, a] = anchor_frames
    for i in range(a + 1, n):
        points[:, i] = points[:, i - 1] + np.einsum("tij,tj->ti", frames[:, i - 1], offsets[:, i - 1])
        frames[:, i] = frames[:, i - 1] @ relative[:, i - 1]
    for i in range(a - 1, -1, -1):
        frames[:, i] = frames[:, i + 1] @ np.swapaxes(relative[:, i], 1, 2)
        points[:, i] = points[:, i + 1] - np.einsum("tij,tj->ti", frames[:, i], offsets[:, i])
    return points, frames


def interpolate_vertices(axis_points, axis_frames, attachment, local_source, local_target, times, device=None,
                         out=None):
    """Every vertex at every time, ``p(t) = γ_f(t) + R_f(t) ((1 - t) l_A + t l_B)``.

    One Warp launch over the whole batch: on CUDA one thread per (time, vertex); on the CPU
    one thread per (pair of times, block of vertices), split into one launch per core (see
    :mod:`kernels.interpolate` and :func:`morph.device.launch_split`). Both give the same
    float64 values.

    Parameters
    ----------
    axis_points : (T, n, 3) float64 and axis_frames : (T, n, 3, 3) float64, from :func:`interpolate_axis`
    attachment : (V,) int, section of each vertex
    local_source, local_target : (V, 3) float64, local coordinates in each object
    times : (T,) float64
    out : (T, V, 3) float64 C-contiguous numpy array, optional
        Written in place and returned, so a caller that streams batches reuses one buffer
        (on the CPU the kernel writes straight into it).

    Returns
    -------
    (T, V, 3) float64

    Raises
    ------
    InputError
        If ``out`` has the wrong shape, type or layout.
    """
    device = resolve(device)
    times = np.ascontiguousarray(times, dtype=np.float64).reshape(-1)
    count, frames = len(attachment), len(times)
    result = _output(out, (frames, count, 3))
    if device.is_cpu:
        target = wp.array(result.reshape(frames, count, 3), dtype=wp.vec3d, device=device, copy=False)
    else:
        target = wp.empty((frames, count), dtype=wp.vec3d, device=device)
    # On the CPU the kernel reads the host arrays in place (copying them would cost about a
    # tenth of the kernel's own time at 100k vertices), unless it would write over them.
    inputs = (times, axis_points, axis_frames, local_source, local_target)
    copy = not device.is_cpu or any(np.may_share_memory(result, x) for x in inputs)
    by_time = [
        wp.array(times, dtype=wp.float64, device=device, copy=copy),
        wp.array(np.ascontiguousarray(axis_points, dtype=np.float64), dtype=wp.vec3d, device=device, copy=copy),
        wp.array(np.ascontiguousarray(axis_frames, dtype=np.float64), dtype=wp.mat33d, device=device, copy=copy),
    ]
    by_vertex = [
        wp.array(np.ascontiguousarray(attachment, dtype=np.int32), dtype=wp.int32, device=device, copy=copy),
        wp.array(np.ascontiguousarray(local_source, dtype=np.float64), dtype=wp.vec3d, device=device, copy=copy),
        wp.array(np.ascontiguousarray(local_target, dtype=np.float64), dtype=wp.vec3d, device=device, copy=copy),
    ]
    launch_interpolation(by_time, by_vertex, target, device)
    if device.is_cuda:
        wp.copy(wp.array(result, dtype=wp.vec3d, device="cpu", copy=False), target)
    return result


def launch_interpolation(by_time, by_vertex, target, device):
    """Queue the interpolation of arrays already on ``device``: ``by_time`` = (times (T,),
    axis points (T, n) vec3d, axis frames (T, n) mat33d), ``by_vertex`` = (attachment (V,)
    int32, local source (V,) vec3d, local target (V,) vec3d), into ``target (T, V)`` vec3d.
    On CUDA one launch, one thread per (time, vertex); on the CPU one launch per core."""
    if device.is_cuda:
        frames, count = target.shape
        wp.launch(interpolate.interpolate_vertices, dim=(frames, count), inputs=[*by_time, *by_vertex, 0],
                  outputs=[target], device=device)
        return
    _launch_blocks(by_time, by_vertex, target, device)


def _output(out, shape):
    """``out`` checked against ``shape``, or a new float64 array of that shape."""
    if out is None:
        return np.empty(shape, dtype=np.float64)
    if not isinstance(out, np.ndarray) or out.dtype != np.float64 or out.shape != shape:
        got = f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}"
        raise InputError(f"out must be a float64 array of shape {shape}, got {got}")
    if not out.flags.c_contiguous or not out.flags.writeable:
        raise InputError("out must be a writeable C-contiguous array; pass np.empty(shape) or leave it out")
    return out


def _launch_blocks(by_time, by_vertex, target, device):
    """The CPU launch: one thread per (pair of times, block of vertices), split over the
    cores by pairs of times where there are enough of them, else by blocks."""
    kernel = interpolate.interpolate_vertex_blocks
    frames, count = target.shape
    block = interpolate.VERTEX_BLOCK
    blocks, pairs = -(-count // block), -(-frames // 2)

    def pairs_range(a, b):
        times = slice(2 * a, min(2 * b, frames))
        launch(kernel, (b - a, blocks), [*(x[times] for x in by_time), *by_vertex, 0], [target[times]], device)

    def blocks_range(a, b):
        launch(kernel, (pairs, b - a), [*by_time, *by_vertex, a], [target], device)

    if pairs >= cpu_threads():
        launch_split(kernel, pairs, pairs_range, device, items_per_unit=2 * count)
    else:
        launch_split(kernel, blocks, blocks_range, device, items_per_unit=frames * block)


def chained_quaternions(matrices, turn="short"):
    """``(K, ..., 4)`` unit quaternions of rotation matrices ``(K, ..., 3, 3)``, each key's
    sign chosen so that it turns from the previous key on the shorter arc (``turn="short"``)
    or the longer one (``"long"``): what :func:`interpolate_axis` does for two keys."""
    raw = quaternions.from_matrix(matrices)
    out = np.empty_like(raw)
    out[0] = raw[0]
    for k in range(1, len(raw)):
        out[k] = quaternions.shorter_arc(out[k - 1], raw[k]) * (-1.0 if turn == "long" else 1.0)
    return out


def interpolate_axis_keys(key_points, key_frames, keys, times, anchor="start", turn="short"):
    """The in-between axes at ``times`` of a sequence through K keyed axes, as moving frames.

    As :func:`interpolate_axis`, with the two-key lerps and slerps replaced by C1 splines
    through all keys (:mod:`morph.splines`): Catmull-Rom on the offsets ``X_i`` and the anchor
    section's point, the spherical spline on the relative rotations ``r_i`` (each on the
    shorter arc from the previous key) and on the anchor frame (shorter or longer arc from
    key to key, as ``turn`` says); the polyline is then rebuilt from the anchor
    (:func:`rebuilt_axis`).

    Parameters
    ----------
    key_points : (K, n, 3) float64; key_frames : (K, n, 3, 3) float64, tangent in column 0
    keys : (K,) strictly increasing times of the keys; times : (T,) float in [keys[0], keys[-1]]
    anchor : "start", "middle" or "end"; turn : "short" or "long"

    Returns ``points (T, n, 3)`` and ``frames (T, n, 3, 3)`` float64.
    """
    if turn not in TURNS:
        raise InputError(f"turn must be 'short' or 'long', got {turn!r}")
    key_points = np.asarray(key_points, dtype=np.float64)
    key_frames = np.asarray(key_frames, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    a = anchor_section(anchor, key_points.shape[1])
    pairs = [axis_offsets(p, f) for p, f in zip(key_points, key_frames)]
    offsets = np.stack([x for x, _ in pairs])
    relative = np.stack([q for _, q in pairs])
    for k in range(1, len(relative)):
        relative[k] = quaternions.shorter_arc(relative[k - 1], relative[k])
    anchor_frames = quaternions.to_matrix(splines.quaternion_spline(chained_quaternions(key_frames[:, a], turn),
                                                                    keys, times))
    return rebuilt_axis(splines.catmull_rom(key_points[:, a], keys, times), anchor_frames,
                        splines.catmull_rom(offsets, keys, times),
                        quaternions.to_matrix(splines.quaternion_spline(relative, keys, times)), a)


def interpolate_vertices_keys(axis_points, axis_frames, attachment, key_local, key_tangents, keys, times, device=None,
                              out=None):
    """Every vertex at every time of a sequence through K keys: ``p(t) = γ_f(t) + R_f(t) l(t)``,
    ``l(t)`` the Catmull-Rom spline through the vertex's local coordinates at the keys.

    One Warp launch over the batch, one thread per (time, vertex) (on the CPU split over the
    cores by vertices).

    Parameters
    ----------
    axis_points : (T, n, 3) and axis_frames : (T, n, 3, 3), from :func:`interpolate_axis_keys`
    attachment : (V,) int; key_local : (K, V, 3) float64 the local coordinates at each key;
    key_tangents : (K, V, 3) their Catmull-Rom tangents (:func:`morph.splines.catmull_rom_tangents`)
    keys : (K,) strictly increasing; times : (T,) float64
    out : (T, V, 3) float64 C-contiguous array, optional, written in place and returned

    Returns ``(T, V, 3) float64``. Raises InputError for an ``out`` that does not fit.
    """
    device = resolve(device)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    count, frames = len(attachment), len(times)
    result = _output(out, (frames, count, 3))
    segment, u, span = splines.segments(keys, times)
    weights = splines.hermite_weights(u, span)
    copy = not device.is_cpu
    inputs = [
        wp.array(segment.astype(np.int32), dtype=wp.int32, device=device),
        wp.array(np.ascontiguousarray(weights), dtype=wp.vec4d, device=device),
        wp.array(np.ascontiguousarray(axis_points, dtype=np.float64), dtype=wp.vec3d, device=device),
        wp.array(np.ascontiguousarray(axis_frames, dtype=np.float64), dtype=wp.mat33d, device=device),
        wp.array(np.ascontiguousarray(attachment, dtype=np.int32), dtype=wp.int32, device=device),
        wp.array(np.ascontiguousarray(key_local, dtype=np.float64), dtype=wp.vec3d, device=device, copy=copy),
        wp.array(np.ascontiguousarray(key_tangents, dtype=np.float64), dtype=wp.vec3d, device=device, copy=copy),
    ]
    if device.is_cpu:
        target = wp.array(result, dtype=wp.vec3d, device=device, copy=False)
    else:
        target = wp.empty((frames, count), dtype=wp.vec3d, device=device)
    kernel = interpolate.interpolate_keyed_vertices

    def vertex_range(a, b):
        launch(kernel, (frames, b - a), [*inputs, a], [target], device)

    launch_split(kernel, count, vertex_range, device, items_per_unit=frames)
    if device.is_cuda:
        wp.copy(wp.array(result, dtype=wp.vec3d, device="cpu", copy=False), target)
    return result
