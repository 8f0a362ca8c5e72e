"""C1 splines through values at increasing key times, for a :class:`morph.Sequence`.

Vectors follow a Catmull-Rom spline (cubic Hermite segments whose tangent at a key is the
slope of the chord between its two neighbours, ``(P_{k+1} - P_{k-1}) / (t_{k+1} - t_{k-1})``,
and the one-sided slope at the first and last key). Unit quaternions follow its analogue on
the sphere: at each key an angular velocity (half-angle vectors per unit of time, in the
key's own frame) blended from the two neighbouring arcs as the Catmull-Rom slope blends its
chords, and between keys a spherical cubic Bezier (de Casteljau with slerp) whose inner
control points leave and reach the keys with those velocities.

Both are C1 in time at every key, also where keys are unevenly spaced (the tangents are per
unit of time, scaled by each segment's span), and pass through every key exactly. With two
keys both reduce to the straight line and the arc of :class:`morph.Morph` (a Hermite
segment with both tangents the chord is the chord; a Bezier with its control points at
thirds of one arc is that arc).
"""

import numpy as np

from . import quaternions


def segments(keys, times):
    """``(segment (T,) int64, u (T,) float64, span (T,) float64)``: the key interval ``[keys[s],
    keys[s + 1]]`` each time falls in (a time at a key opens the segment after it, the last
    key closes the last segment), the time's fraction ``u`` of it, and its length."""
    keys = np.asarray(keys, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    segment = np.clip(np.searchsorted(keys, times, side="right") - 1, 0, len(keys) - 2)
    span = keys[segment + 1] - keys[segment]
    return segment, (times - keys[segment]) / span, span


def _blended(one_sided, spans):
    """``(K, ...)`` tangents at the keys from the ``(K-1, ...)`` one-sided slopes of the
    segments: the span-weighted mean of the two at an inner key (the slope of the chord
    between its neighbours), the only one at the first and last key."""
    weights = spans.reshape((-1,) + (1,) * (one_sided.ndim - 1))
    out = np.empty((len(one_sided) + 1,) + one_sided.shape[1:])
    out[0], out[-1] = one_sided[0], one_sided[-1]
    out[1:-1] = (weights[1:] * one_sided[1:] + weights[:-1] * one_sided[:-1]) / (weights[1:] + weights[:-1])
    return out


def catmull_rom_tangents(values, keys):
    """``(K, ...)`` tangents (per unit of time) at the keys of ``values (K, ...)``."""
    values = np.asarray(values, dtype=np.float64)
    spans = np.diff(np.asarray(keys, dtype=np.float64))
    slopes = np.diff(values, axis=0) / spans.reshape((-1,) + (1,) * (values.ndim - 1))
    return _blended(slopes, spans)


def hermite_weights(u, span):
    """``(T, 4)`` weights of ``(P_s, M_s, P_{s+1}, M_{s+1})`` for a cubic Hermite segment at
    fractions ``u (T,)`` of segments of length ``span (T,)`` (tangents M per unit of time)."""
    u = np.asarray(u, dtype=np.float64)
    u2, u3 = u * u, u * u * u
    return np.stack([2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * span, -2 * u3 + 3 * u2, (u3 - u2) * span], axis=1)


def catmull_rom(values, keys, times, tangents=None):
    """The Catmull-Rom spline through ``values (K, ...)`` at ``keys (K,)``, at ``times (T,)``:
    ``(T, ...)`` float64. ``tangents`` (from :func:`catmull_rom_tangents`) may be passed to
    reuse them."""
    values = np.asarray(values, dtype=np.float64)
    if tangents is None:
        tangents = catmull_rom_tangents(values, keys)
    segment, u, span = segments(keys, times)
    w = hermite_weights(u, span).reshape((len(segment), 4) + (1,) * (values.ndim - 1))
    return (w[:, 0] * values[segment] + w[:, 1] * tangents[segment] + w[:, 2] * values[segment + 1]
            + w[:, 3] * tangents[segment + 1])


def angular_velocities(quats, keys):
    """``(K, ..., 3)`` velocities at the keys of unit quaternions ``quats (K, ..., 4)``: half-angle
    vectors per unit of time in each key's own frame, so that ``q(t) ≈ q_k exp((t - t_k) ω_k)``
    near key k. Each arc ``q_k* q_{k+1}`` is taken as given (the caller picks the signs)."""
    quats = np.asarray(quats, dtype=np.float64)
    spans = np.diff(np.asarray(keys, dtype=np.float64))
    arcs = quaternions.log(quaternions.multiply(quaternions.conjugate(quats[:-1]), quats[1:]))
    # An arc's half-angle vector lies on its own rotation axis, so it is the same vector in
    # the frames of both of its ends: the two slopes at a key can be blended as they are.
    return _blended(arcs / spans.reshape((-1,) + (1,) * (arcs.ndim - 1)), spans)


def quaternion_spline(quats, keys, times, velocities=None):
    """The C1 spherical spline through unit quaternions ``quats (K, ..., 4)`` at ``keys``, at
    ``times (T,)``: ``(T, ..., 4)``. Between keys k and k + 1 a spherical cubic Bezier with
    control points ``q_k``, ``q_k exp(ω_k Δ / 3)``, ``q_{k+1} exp(-ω_{k+1} Δ / 3)``, ``q_{k+1}``
    (Δ the segment's span, ω from :func:`angular_velocities`), evaluated by de Casteljau's
    construction with slerp; its velocity is ``ω_k`` leaving key k and ``ω_{k+1}`` reaching key
    k + 1, on either side of every key."""
    quats = np.asarray(quats, dtype=np.float64)
    if velocities is None:
        velocities = angular_velocities(quats, keys)
    segment, u, span = segments(keys, times)
    shape = (len(segment),) + (1,) * (quats.ndim - 1)
    third = (span / 3.0).reshape(shape)
    b0, b3 = quats[segment], quats[segment + 1]
    b1 = quaternions.multiply(b0, quaternions.exp(velocities[segment] * third))
    b2 = quaternions.multiply(b3, quaternions.exp(-velocities[segment + 1] * third))
    u = np.broadcast_to(u.reshape(shape[:-1]), b0.shape[:-1])
    a01, a12, a23 = (quaternions.slerp_each(p, q, u) for p, q in ((b0, b1), (b1, b2), (b2, b3)))
    return quaternions.slerp_each(quaternions.slerp_each(a01, a12, u), quaternions.slerp_each(a12, a23, u), u)
