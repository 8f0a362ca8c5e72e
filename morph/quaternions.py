"""Unit quaternions ``(w, x, y, z)`` for rotation matrices, vectorised over leading axes."""

import numpy as np

from . import constants


def from_matrix(matrix):
    """Unit quaternions ``(..., 4)`` of rotation matrices ``(..., 3, 3)`` (Shepperd's method)."""
    m = np.asarray(matrix, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    trace = np.trace(m, axis1=1, axis2=2)
    diag = np.diagonal(m, axis1=1, axis2=2)
    # Pick the largest of 4w², 4x², 4y², 4z² to divide by: that is the stable branch.
    choice = np.argmax(np.concatenate([trace[:, None], diag], axis=1), axis=1)
    q = np.empty((len(m), 4))
    for c in range(4):
        sel = choice == c
        if not np.any(sel):
            continue
        r = m[sel]
        if c == 0:
            s = 2.0 * np.sqrt(1.0 + trace[sel])
            q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                               (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        else:
            i = c - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k])
            out = np.empty((len(r), 4))
            out[:, 0] = (r[:, k, j] - r[:, j, k]) / s
            out[:, 1 + i] = 0.25 * s
            out[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            out[:, 1 + k] = (r[:, k, i] + r[:, i, k]) / s
            q[sel] = out
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def to_matrix(quat):
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalised first)."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def slerp(q0, q1, t):
    """Spherical interpolation ``q0 (q0⁻¹ q1)^t`` along the arc from q0 to q1 as given.

    ``q0, q1 : (..., 4)``, ``t : (T,)``; returns ``(T, ..., 4)``. No sign is flipped here:
    the caller picks the arc by the sign of ``q1``. Nearly equal quaternions are
    interpolated linearly and renormalised.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape((-1,) + (1,) * q0.ndim)
    return _arc(q0, q1, t)


def shorter_arc(q0, q1):
    """``q1`` with its sign chosen so that ``q0 · q1 >= 0`` (the shorter rotation)."""
    sign = np.where(np.sum(q0 * q1, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    return q1 * sign


def multiply(p, q):
    """Hamilton products ``p q`` of quaternions ``(..., 4)`` (broadcast)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def conjugate(q):
    """``q*`` (the inverse of a unit quaternion), ``(..., 4)``."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def log(q):
    """``(..., 3)`` vectors ``v`` with ``exp(v) = q`` for unit quaternions ``(..., 4)``:
    ``|v|`` is half the rotation angle, in [0, π] (a quaternion with ``w < 0`` has ``|v| >
    π/2``: the longer way round, as its sign asks)."""
    q = np.asarray(q, dtype=np.float64)
    vector = q[..., 1:]
    sine = np.linalg.norm(vector, axis=-1, keepdims=True)
    angle = np.arctan2(sine, q[..., :1])
    # angle / sin(angle) tends to 1 as the rotation vanishes (and sine to 0 with it).
    scale = np.where(sine > 1e-300, angle / np.where(sine > 1e-300, sine, 1.0), 1.0)
    return vector * scale


def exp(v):
    """Unit quaternions ``(..., 4)`` ``(cos |v|, sin |v| v / |v|)`` of vectors ``(..., 3)``."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(x)/x, which np.sinc gives as sinc(x/π), is 1 at 0 without a division by zero.
    return np.concatenate([np.cos(angle), np.sinc(angle / np.pi) * v], axis=-1)


def slerp_each(q0, q1, u):
    """Spherical interpolation with one parameter per pair: ``q0, q1 : (..., 4)`` and
    ``u : (...)`` broadcast together, returning ``(..., 4)``; as :func:`slerp`, along the arc
    from q0 to q1 as given, nearly equal quaternions interpolated linearly and renormalised."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    return _arc(q0, q1, np.asarray(u, dtype=np.float64)[..., None])


def _arc(q0, q1, t):
    """``q0 (q0⁻¹ q1)^t`` for ``q0, q1 (..., 4)`` and ``t`` broadcast with them (a trailing
    axis of 1), renormalised; nearly equal quaternions as ``q0 + t (q1 - q0)``, which keeps
    q0 whole for any t (``(1 - t) q0 + t q1`` cancels to nothing at an extrapolated t of 1e20)."""
    cos = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    omega = np.arccos(cos)
    near = cos > constants.SLERP_LINEAR
    safe = np.where(near, 1.0, np.sin(omega))
    w0 = np.where(near, 0.0, np.sin((1.0 - t) * omega) / safe)
    w1 = np.where(near, t, np.sin(t * omega) / safe)
    out = np.where(near, q0, 0.0) + w0 * q0 + w1 * np.where(near, q1 - q0, q1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
