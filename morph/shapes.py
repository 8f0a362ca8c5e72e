"""Shapes for demos and tests, each a closed mesh with an axis it is star-shaped around.

Every public function returns a :class:`Shape`: a watertight, outward-wound
``trimesh.Trimesh`` (float64 vertices, positive volume) and a :class:`morph.Axis` whose
two extremities lie strictly inside the mesh. Every half-line of a sampling around that
axis (cylinder rings in the sections' normal planes, caps radiating from the extremities
into the half-spaces beyond them, DESIGN.md) meets the surface once, so
``morph.sample(shape.mesh, shape.axis, grid)`` succeeds for ordinary grids.

All lengths are in the mesh's units (the defaults give objects about 2 units across);
angles are in radians unless a parameter says degrees.

The exceptions, made to be *not* star-shaped (for sampling through the flow,
:mod:`morph.flow`), are :func:`quadruped`, :func:`elbow`, :func:`bracket` and
:func:`mushroom`: closed, genus-0 blocks of voxels (rounded, but for the bracket's sharp
edges), with a straight axis through their bodies that some half-lines leave and re-enter.
"""

from typing import NamedTuple

import numpy as np
import trimesh

from .axis import Axis
from .errors import InputError
from .frames import rotation_minimizing_frames

#: Rings of a rounded end cap (the apex included).
_DOME_LEVELS = 6

#: End-cap kinds of :func:`generalized_cylinder`.
CAPS = ("dome", "flat")


class Shape(NamedTuple):
    """A closed mesh and an axis it is star-shaped around.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Watertight, consistently wound with outward normals (positive volume), float64 vertices.
    axis : Axis
        A polyline strictly inside ``mesh``, from its start to its end extremity.
    """

    mesh: trimesh.Trimesh
    axis: Axis


def _positive(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(value) or value <= 0.0:
        raise InputError(f"{name} must be a positive, finite number, got {value}")
    return value


def _count(name, value, low):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be a whole number, got {value!r}")
    if value < low:
        raise InputError(f"{name} must be at least {low}, got {value}")
    return int(value)


def _shape(mesh, axis_points, up=None):
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
                           process=False)
    return Shape(mesh, Axis(axis_points, up))


def _vertical(z0, z1):
    return np.array([[0.0, 0.0, z0], [0.0, 0.0, z1]])


def box(extents=(2.0, 2.0, 2.0)):
    """A box centred at the origin, 12 triangles.

    Parameters
    ----------
    extents : (3,) float, the side lengths along x, y and z.

    The axis is the vertical segment from ``z = -h/2`` to ``z = +h/2``, h being half the z
    extent (so it spans the middle half of the box's height).
    """
    try:
        ext = np.array(extents, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"box extents must be three positive numbers, got {extents!r}") from None
    if ext.shape != (3,):
        raise InputError(f"box extents must be three positive numbers, got {np.asarray(extents).tolist()}")
    for name, value in zip("xyz", ext):
        _positive(f"box {name} extent", value)
    h = 0.5 * ext[2]
    return _shape(trimesh.creation.box(extents=ext), _vertical(-0.5 * h, 0.5 * h))


def cone(radius=1.0, height=2.0, sections=32):
    """A cone with its base disc of ``radius`` in the plane z = 0 and its apex at z = ``height``.

    ``sections`` is the number of sides of the base polygon. The axis is vertical from
    ``z = 0.15 height`` to ``z = 0.55 height``.
    """
    radius, height = _positive("cone radius", radius), _positive("cone height", height)
    sections = _count("cone sections", sections, 3)
    mesh = trimesh.creation.cone(radius=radius, height=height, sections=sections)
    return _shape(mesh, _vertical(0.15 * height, 0.55 * height))


def cylinder(radius=1.0, height=2.0, sections=32):
    """A cylinder of ``radius`` along z, centred at the origin (from ``-height/2`` to ``+height/2``).

    ``sections`` is the number of sides of its polygon. The axis is vertical from
    ``z = -height/4`` to ``z = +height/4``.
    """
    radius, height = _positive("cylinder radius", radius), _positive("cylinder height", height)
    sections = _count("cylinder sections", sections, 3)
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    return _shape(mesh, _vertical(-0.25 * height, 0.25 * height))


def _prism_faces(sides, rings):
    """Triangles of a closed prism-like mesh: a bottom centre (vertex 0), ``rings`` rings of
    ``sides`` vertices from the bottom up (ring i from ``1 + i sides``), a top centre last;
    wound outwards for rings that turn counter-clockwise seen from above."""
    faces = []
    top = 1 + rings * sides
    for j in range(sides):
        k = (j + 1) % sides
        faces.append([0, 1 + k, 1 + j])
        for i in range(rings - 1):
            a, b = 1 + i * sides, 1 + (i + 1) * sides
            faces += [[a + j, a + k, b + k], [a + j, b + k, b + j]]
        faces.append([1 + (rings - 1) * sides + j, 1 + (rings - 1) * sides + k, top])
    return np.array(faces, dtype=np.int64)


def slanted_prism(radius=1.0, top=0.3, bottom=0.0, sides=8, reach=0.9):
    """A regular prism of circumradius ``radius`` about z, its top face cut by the plane
    ``z = 1 + top x`` and its bottom by ``z = -1 + bottom y`` (flat for 0): a machined part's
    slanted faces. The axis is vertical from ``z = -reach`` to ``z = +reach`` (below the
    lowest point of each face): for the default reach the slanted rims cross from the
    cylinder of a sampling onto its caps (:mod:`morph.correspondence` moves the caps' start)."""
    radius, reach = _positive("slanted prism radius", radius), _positive("slanted prism reach", reach)
    sides = _count("slanted prism sides", sides, 3)
    phi = 2.0 * np.pi * np.arange(sides) / sides  # a corner on +x, as :func:`cylinder`'s
    x, y = radius * np.cos(phi), radius * np.sin(phi)
    low, high = -1.0 + bottom * y, 1.0 + top * x
    if reach >= 1.0 or not np.all(high > low):
        raise InputError(f"a slanted prism's axis must stay inside it, its faces apart: reach {reach} (below 1), "
                         f"top {top}, bottom {bottom}")
    v = np.concatenate([[[0.0, 0.0, -1.0]], np.stack([x, y, low], axis=1), np.stack([x, y, high], axis=1),
                        [[0.0, 0.0, 1.0]]])
    return _shape(trimesh.Trimesh(v, _prism_faces(sides, 2), process=False), _vertical(-reach, reach))


def kinked_prism(scale=1.0, slant=0.3, sides=8):
    """A regular prism of circumradius 1 about z from ``z = -1`` up to the slanted loop
    ``z = slant x``, then the pyramid towards ``(0, 0, 0.8)`` cut at 0.7 of the way there:
    every face planar, the sides kinked (by 35 degrees or more) along a loop that is not
    square to the axis; scaled by ``scale`` across the axis (x and y). The axis is vertical
    from ``z = -0.9`` to ``z = 0.36``: the kink lies on the cylinder of a sampling, the
    slanted top on its cap."""
    scale, slant = _positive("kinked prism scale", scale), float(slant)
    sides = _count("kinked prism sides", sides, 3)
    if not abs(slant) <= 0.3:
        raise InputError(f"a kinked prism's slant must be at most 0.3 in size (its kink below the axis' end), "
                         f"got {slant}")
    phi = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    c, s = np.cos(phi), np.sin(phi)
    kink = np.stack([c, s, slant * c], axis=1)
    top = 0.3 * kink + 0.7 * np.array([0.0, 0.0, 0.8])
    v = np.concatenate([[[0.0, 0.0, -1.0]], np.stack([c, s, -np.ones(sides)], axis=1), kink, top, [top.mean(axis=0)]])
    v[:, :2] *= scale
    return _shape(trimesh.Trimesh(v, _prism_faces(sides, 3), process=False), _vertical(-0.9, 0.36))


def sphere(radius=1.0, subdivisions=3):
    """An icosphere of ``radius`` centred at the origin (``subdivisions`` of the icosahedron).

    The axis is the vertical segment from ``z = -radius/4`` to ``z = +radius/4``.
    """
    radius = _positive("sphere radius", radius)
    subdivisions = _count("sphere subdivisions", subdivisions, 0)
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return _shape(mesh, _vertical(-0.25 * radius, 0.25 * radius))


# ----------------------------------------------------------------------------------------
# Generalized cylinders
# ----------------------------------------------------------------------------------------


def _profile(profile):
    """The profile as ``(p, 2) float64``, counter-clockwise, checked star-shaped about (0, 0)."""
    try:
        prof = np.array(profile, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("profile must be a (p, 2) array of numbers") from None
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 3:
        raise InputError(f"profile must be (p, 2) with p >= 3 points, got shape {prof.shape}")
    if not np.all(np.isfinite(prof)):
        raise InputError("profile points must be finite")
    if np.allclose(prof[0], prof[-1]):
        prof = prof[:-1]  # a closing duplicate of the first point
    nxt = np.roll(prof, -1, axis=0)
    cross = prof[:, 0] * nxt[:, 1] - prof[:, 1] * nxt[:, 0]
    dot = np.einsum("ij,ij->i", prof, nxt)
    turn = np.arctan2(cross, dot)
    total = turn.sum()
    if total < 0.0:
        prof, turn, total = prof[::-1].copy(), -turn[::-1], -total
    if not (np.all(turn > 0.0) and abs(total - 2.0 * np.pi) < 1e-6):
        raise InputError(
            "profile must be a closed polygon star-shaped about (0, 0): seen from the origin its "
            "points must turn once around, each one further counter-clockwise than the last"
        )
    return prof


def _evaluate(name, func, s, width):
    """``func(s)`` for every arc-length fraction: ``(len(s), width)``; scalars broadcast."""
    try:
        values = np.asarray(func(s), dtype=np.float64)
    except (TypeError, ValueError):
        values = None
    if values is None or values.shape not in ((), (len(s),), (len(s), width)):
        values = np.array([np.asarray(func(float(x)), dtype=np.float64) for x in s])
    if values.shape == ():
        values = np.full(len(s), float(values))
    if values.ndim == 1 and values.shape[0] == len(s):
        values = np.repeat(values[:, None], width, axis=1)
    if values.shape != (len(s), width):
        what = "a number" if width == 1 else "a number or a pair (x, y)"
        raise InputError(f"{name}(s) must return {what} for each s, got shape {values.shape[1:]}")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{name}(s) must be finite for s in [0, 1]")
    return values


def _inradius(points):
    """Distance from (0, 0) to the closed polygon ``points (..., p, 2)``: ``(...)``."""
    a = points
    b = np.roll(points, -1, axis=-2)
    e = b - a
    ee = np.einsum("...i,...i->...", e, e)
    t = np.clip(-np.einsum("...i,...i->...", a, e) / np.where(ee > 0.0, ee, 1.0), 0.0, 1.0)
    closest = a + t[..., None] * e
    return np.linalg.norm(closest, axis=-1).min(axis=-1)


def _caps(caps):
    pair = (caps, caps) if isinstance(caps, str) else tuple(caps)
    if len(pair) != 2 or any(c not in CAPS for c in pair):
        raise InputError(f"caps must be 'dome', 'flat' or a pair of them (start, end), got {caps!r}")
    return pair


def _trimmed(points, frames, start, stop):
    """The polyline ``points`` between arc lengths ``start`` and ``stop``, and ``e2`` at ``start``."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])

    def at(a, values):
        i = int(np.clip(np.searchsorted(arc, a, side="right") - 1, 0, len(seg) - 1))
        w = (a - arc[i]) / seg[i]
        return (1.0 - w) * values[i] + w * values[i + 1]

    inner = (arc > start + 1e-9 * arc[-1]) & (arc < stop - 1e-9 * arc[-1])
    axis_points = np.concatenate([[at(start, points)], points[inner], [at(stop, points)]])
    up = at(start, frames[:, :, 1])
    return axis_points, up / np.linalg.norm(up)


def generalized_cylinder(curve, profile, scale=None, twist=None, samples=64, caps="dome", up=None, trim=0.5):
    """Sweep a closed 2D profile along a 3D curve with rotation-minimizing frames.

    Parameters
    ----------
    curve : (c, 3) array_like of float
        The sweep's spine, resampled to ``samples`` points uniform in arc length.
    profile : (p, 2) array_like of float
        A closed polygon star-shaped about (0, 0), counter-clockwise (a clockwise one is
        reversed; a repeated closing point is dropped). Point ``(x, y)`` is placed at
        ``γ + x e2 + y e3`` in the frame of each curve point.
    scale : callable, optional
        ``scale(s)`` of the arc-length fraction s in [0, 1] multiplies the profile: a number
        (uniform) or a pair ``(sx, sy)`` multiplying x and y separately. It may take the
        whole ``(samples,)`` array of s or one float at a time. It must be positive, except
        that 0 at s = 0 or s = 1 closes that end in a point (both factors must vanish there).
    twist : callable, optional
        ``twist(s)`` in radians turns the profile counter-clockwise (from ``e2`` towards ``e3``).
    samples : int, points the curve is resampled to (rings of the sweep), at least 3.
    caps : "dome" (default) or "flat", or a pair (start, end)
        How a blunt end is closed: a flat fan to the end's centre, or a rounded dome whose
        height is the end's inradius (the distance from the end's centre to its profile).
    up : (3,) array_like, optional
        ``e2`` at the first curve point is ``up`` projected onto its normal plane (the world
        axis least aligned with the first tangent by default; see
        :func:`morph.rotation_minimizing_frames`).
    trim : float
        The returned axis is the resampled curve shortened at each end, by ``trim`` times
        the end's inradius at a blunt end and by ``trim`` times the largest inradius of the
        sweep at a pointed end, so its extremities lie strictly inside the mesh. Its ``up``
        is the sweep's ``e2`` there, so a sampling's angle θ = 0 points along the profile's x.

    Returns
    -------
    Shape

    Raises
    ------
    InputError
        For a malformed curve or profile, non-positive scale, a curve bent so tightly that
        the swept profile folds onto itself (curvature times profile radius reaching 1), or
        a ``trim`` that leaves no axis.

    The mesh is star-shaped around its axis when the profile is star-shaped about (0, 0)
    and the curve's curvature radius stays well above the profile's size, so that the
    normal planes of the axis do not meet inside the mesh.
    """
    samples = _count("samples", samples, 3)
    trim = _positive("trim", trim)
    prof = _profile(profile)
    points = Axis(curve).resample(samples)
    frames = rotation_minimizing_frames(points, up)
    s = np.linspace(0.0, 1.0, samples)
    sc = np.ones((samples, 2)) if scale is None else _evaluate("scale", scale, s, 2)
    tw = np.zeros(samples) if twist is None else _evaluate("twist", twist, s, 1)[:, 0]
    cap_kind = _caps(caps)

    length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    size = max(length, float(np.abs(sc).max() * np.abs(prof).max()))
    zero = np.all(np.abs(sc) <= 1e-12 * size, axis=1)
    pointed = (bool(zero[0]), bool(zero[-1]))
    for end, at in ((0, 0), (1, -1)):
        if np.any(np.abs(sc[at]) <= 1e-12 * size) and not pointed[end]:
            raise InputError("scale at an end must be zero in both x and y (a point) or in neither")
    if np.any(sc[1:-1] <= 0.0) or np.any(sc[[i for i in (0, -1) if not pointed[i]]] <= 0.0):
        raise InputError("scale(s) must be positive along the sweep (0 is allowed only at s = 0 or s = 1)")

    # Ring offsets: profile scaled, twisted, then placed in each frame.
    cos, sin = np.cos(tw)[:, None], np.sin(tw)[:, None]
    x = prof[None, :, 0] * sc[:, :1]
    y = prof[None, :, 1] * sc[:, 1:]
    local = np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)  # (samples, p, 2)
    offsets = np.einsum("spk,sdk->spd", local, frames[:, :, 1:])  # (samples, p, 3)

    spacing = length / (samples - 1)
    tangent = frames[:, :, 0]
    bend = np.arccos(np.clip(np.einsum("ij,ij->i", tangent[:-1], tangent[1:]), -1.0, 1.0)) / spacing
    reach = np.linalg.norm(local, axis=-1).max(axis=1)
    fold = bend * np.maximum(reach[:-1], reach[1:])
    if np.any(fold >= 1.0):
        i = int(np.argmax(fold))
        raise InputError(
            f"the curve bends too tightly near s = {s[i]:.3g}: curvature {bend[i]:.3g} times profile "
            f"radius {max(reach[i], reach[i + 1]):.3g} is {fold[i]:.3g} >= 1, so the sweep folds onto "
            "itself; straighten the curve or shrink the profile there"
        )
    inradius = _inradius(local)

    # Rings from the start to the end along e1: start dome, sweep, end dome; a pole at each end.
    rings = [points[:, None, :] + offsets]
    poles = []
    levels = np.arange(1, _DOME_LEVELS) * (0.5 * np.pi / _DOME_LEVELS)
    for end, at, sign in ((0, 0, -1.0), (1, -1, 1.0)):
        centre, normal = points[at], sign * tangent[at]
        if pointed[end] or cap_kind[end] == "flat":
            poles.append(centre)  # the apex, or the centre of a flat fan
            continue
        h = inradius[at]
        dome = (centre + np.cos(levels)[:, None, None] * offsets[at][None]
                + (np.sin(levels) * h)[:, None, None] * normal)
        poles.append(centre + h * normal)
        rings = [dome[::-1]] + rings if end == 0 else rings + [dome]
    ring_points = np.concatenate(rings)
    if pointed[0]:
        ring_points = ring_points[1:]
    if pointed[1]:
        ring_points = ring_points[:-1]
    r, p = len(ring_points), len(prof)
    vertices = np.concatenate([poles[0][None], ring_points.reshape(-1, 3), poles[1][None]])

    index = 1 + np.arange(r * p).reshape(r, p)
    nxt = np.roll(index, -1, axis=1)
    a, b, c, d = index[:-1], nxt[:-1], nxt[1:], index[1:]
    quads = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    last = len(vertices) - 1
    start_fan = np.stack([np.zeros(p, dtype=np.int64), nxt[0], index[0]], axis=1)
    end_fan = np.stack([index[-1], nxt[-1], np.full(p, last)], axis=1)
    faces = np.concatenate([start_fan, quads, end_fan]).astype(np.int64)
    mesh = trimesh.Trimesh(vertices, faces, process=False)

    largest = float(inradius.max())
    cut = [trim * (largest if pointed[e] else inradius[i]) for e, i in ((0, 0), (1, -1))]
    if cut[0] + cut[1] >= 0.99 * length:
        raise InputError(f"trim {trim} shortens the curve (length {length:.6g}) to nothing; use a smaller trim")
    axis_points, axis_up = _trimmed(points, frames, cut[0], length - cut[1])
    return Shape(mesh, Axis(axis_points, axis_up))


def _circle(points, a=1.0, b=1.0):
    t = 2.0 * np.pi * np.arange(points) / points
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def _lens(points, thickness):
    """A lens of half-width 1 along x and half-thickness ``thickness`` along y: two circular arcs
    meeting at the sharp points (±1, 0), ``points`` (even) points counter-clockwise from (1, 0)."""
    rho = (1.0 + thickness**2) / (2.0 * thickness)  # radius of each arc
    half = np.arcsin(1.0 / rho)  # half the angle each arc spans
    count = points // 2
    phi = np.linspace(-half, half, count, endpoint=False)
    upper = np.stack([rho * np.sin(-phi), rho * np.cos(phi) - (rho - thickness)], axis=1)
    return np.concatenate([upper, -upper])


def _smooth(knots, values):
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(np.asarray(knots, dtype=np.float64), np.asarray(values, dtype=np.float64))


def fish(length=2.0, height=0.6, thickness=0.3, fin=0.6, samples=96, points=48):
    """The paper's fish (figures 10 and 12): a nearly cylindrical body from mouth to tail fin.

    A generalized cylinder along the x axis, mouth at ``x = -length/2``, tail at
    ``x = +length/2``, with an elliptical profile: height along z, thickness along y. The
    body grows from a rounded mouth to its largest section (``height`` by ``thickness``) a
    third of the way back, thins to a narrow tail stalk, then flares into a flat tail fin
    ``fin`` tall and a tenth of ``thickness`` thick; both ends are rounded.

    Parameters
    ----------
    length, height, thickness, fin : float, in the mesh's units
    samples : int, rings along the body; points : int, points of the elliptical profile

    The axis is the straight body line, from just behind the mouth to just before the end
    of the fin, with ``up = +z`` (θ = 0 of a sampling points up).
    """
    length = _positive("fish length", length)
    height = _positive("fish height", height)
    thickness = _positive("fish thickness", thickness)
    fin = _positive("fish fin", fin)
    points = _count("fish points", points, 8)
    knots = [0.0, 0.12, 0.35, 0.6, 0.8, 1.0]
    tall = _smooth(knots, [0.45 * height, 0.82 * height, height, 0.7 * height, 0.22 * height, fin])
    wide = _smooth(knots, [0.5 * thickness, 0.85 * thickness, thickness, 0.65 * thickness,
                           0.28 * thickness, 0.1 * thickness])

    def scale(s):
        return np.stack([0.5 * tall(s), 0.5 * wide(s)], axis=-1)

    profile = _circle(points)
    mouth, tail = (_inradius(profile * scale(s)) for s in (0.0, 1.0))  # the domes' heights
    if mouth + tail >= 0.5 * length:
        raise InputError(f"fish length {length} is too short for its height and thickness")
    curve = np.array([[-0.5 * length + mouth, 0.0, 0.0], [0.5 * length - tail, 0.0, 0.0]])
    return generalized_cylinder(curve, profile, scale=scale, samples=samples, up=(0.0, 0.0, 1.0))


def sickle(radius=1.0, sweep=140.0, handle=0.6, width=0.3, thickness=0.04, handle_width=0.12,
           samples=96, points=48):
    """A sickle: a straight handle, then a flat blade bent along a circular arc to a sharp tip.

    The handle runs along +x from ``x = -handle`` to the origin; the blade continues
    tangentially on a circular arc of ``radius`` turning ``sweep`` degrees upwards (towards
    +z) in the xz plane, centre ``(0, 0, radius)``. The profile is a lens whose sharp edges
    lie in the plane of the arc: the blade is ``width`` wide in that plane and ``thickness``
    thick across it (along y) at its widest, and tapers to a point at the tip; the handle
    is about ``handle_width`` across, with a rounded end.

    Parameters
    ----------
    radius, handle, width, thickness, handle_width : float, in the mesh's units
    sweep : float, degrees, from 90 to ``180 - atan(handle / radius)`` (149 for the defaults):
        beyond that, half-lines from the inner side of the blade near the tip would cross the
        handle
    samples : int, rings along the sickle; points : int (even), points of the lens profile

    The axis follows the handle and bends along the blade, from just inside the handle's
    end to just short of the tip, with ``up = +z`` (θ = 0 of a sampling points towards the
    arc's centre at the handle).
    """
    radius = _positive("sickle radius", radius)
    handle = _positive("sickle handle", handle)
    width = _positive("sickle width", width)
    thickness = _positive("sickle thickness", thickness)
    handle_width = _positive("sickle handle_width", handle_width)
    sweep = float(sweep)
    limit = 180.0 - np.degrees(np.arctan2(handle, radius))
    if not 90.0 <= sweep <= limit:
        raise InputError(
            f"sickle sweep must be between 90 and {limit:.4g} degrees for a handle {handle} long on a "
            f"blade of radius {radius}, got {sweep}: further, the blade's inner half-lines cross the "
            "handle; shorten the handle or the sweep"
        )
    points = _count("sickle points", points, 8)
    samples = _count("sickle samples", samples, 16)
    if width >= radius:
        raise InputError(f"sickle width {width} must be smaller than its radius {radius}")

    lens = 0.25  # half-thickness of the unit lens profile
    profile = _lens(points - points % 2, lens)
    knob = _inradius(profile * [0.45 * handle_width, 0.45 * handle_width / lens])  # the end dome's height
    if knob >= 0.5 * handle:
        raise InputError(f"sickle handle {handle} is too short for its width {handle_width}")
    phi = np.linspace(0.0, np.radians(sweep), 4 * samples)
    arc = np.stack([radius * np.sin(phi), np.zeros_like(phi), radius * (1.0 - np.cos(phi))], axis=1)
    curve = np.concatenate([[[knob - handle, 0.0, 0.0]], arc])
    total = handle - knob + radius * np.radians(sweep)
    j = (handle - knob) / total  # the arc-length fraction where the blade starts
    b = 1.0 - j
    wide = _smooth([0.0, 0.9 * j, j + 0.06 * b, j + 0.35 * b, j + 0.7 * b, 1.0],
                   [0.9 * handle_width, handle_width, 0.7 * width, width, 0.55 * width, 0.0])
    thick = _smooth([0.0, 0.9 * j, j + 0.06 * b, j + 0.35 * b, 1.0],
                    [0.9 * handle_width, handle_width, 1.2 * thickness, thickness, 0.0])

    def scale(s):
        return np.stack([0.5 * wide(s), 0.5 * thick(s) / lens], axis=-1)

    return generalized_cylinder(curve, profile, scale=scale, samples=samples, up=(0.0, 0.0, 1.0))


#: Shapes by name, each callable without arguments (for the command line).
SHAPES = {
    "box": box,
    "cone": cone,
    "cylinder": cylinder,
    "sphere": sphere,
    "fish": fish,
    "sickle": sickle,
}


def voxel_surface(occupied: np.ndarray, pitch: float = 1.0, smoothing: int = 10) -> trimesh.Trimesh:
    """The closed surface around the occupied voxels of ``occupied (X, Y, Z) bool``, two
    triangles per exposed voxel face, outward-wound, rounded by ``smoothing`` Taubin passes
    (which keep its volume). The voxels must meet face to face, never only along an edge or
    at a corner, for the surface to be a manifold."""
    grid = np.pad(np.asarray(occupied, dtype=bool), 1)
    quads = []
    corner = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    for axis in range(3):
        for side in (0, 1):
            step = np.zeros(3, dtype=int)
            step[axis] = 1
            neighbour = np.roll(grid, -1 if side else 1, axis=axis)
            cells = np.argwhere(grid & ~neighbour)
            # The face's four corners, counter-clockwise seen from outside.
            local = np.roll(corner, axis + 1, axis=1) if axis != 2 else corner
            local = local[:, [(axis + 1) % 3, (axis + 2) % 3, axis]] if False else np.roll(corner, (axis + 1) % 3, axis=1)
            local = local + step * side
            if side == 0:
                local = local[::-1]
            quads.append(cells[:, None, :] + local[None])
    quads = np.concatenate(quads).reshape(-1, 3)
    vertices, index = np.unique(quads, axis=0, return_inverse=True)
    index = index.reshape(-1, 4)
    faces = np.concatenate([index[:, [0, 1, 2]], index[:, [0, 2, 3]]])
    mesh = trimesh.Trimesh(vertices * float(pitch), faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    if smoothing:
        trimesh.smoothing.filter_taubin(mesh, iterations=smoothing)
    return mesh


def _blocks(shape, boxes):
    occupied = np.zeros(shape, dtype=bool)
    for (x0, x1), (y0, y1), (z0, z1) in boxes:
        occupied[x0:x1, y0:y1, z0:z1] = True
    return occupied


def _voxel_shape(shape, boxes, axis_cells, size, smoothing=10):
    """A :func:`voxel_surface` of boxes of cells, scaled to ``size`` across its longest side,
    centred, with a straight axis between two cell positions."""
    pitch = size / max(shape)
    mesh = voxel_surface(_blocks(shape, boxes), pitch, smoothing)
    centre = np.asarray(shape, dtype=np.float64) * pitch / 2.0 + pitch
    mesh.apply_translation(-centre)
    axis = (np.asarray(axis_cells, dtype=np.float64) + 1.0) * pitch - centre
    return _shape(mesh, axis)


def quadruped(size: float = 2.0, legs: int = 12, neck: int = 6, fore: int = 24) -> Shape:
    """A body on four legs with a neck and head: not star-shaped around the axis along its
    body and up its neck (the legs hang below it), genus 0. ``legs`` and ``neck`` are
    lengths in voxels (the body is 24 x 8 x 8, the head 6 x 6 x 5); ``fore`` is where the
    fore legs stand along the body, in voxels from its back end's (9 to 24, at its front)."""
    legs, neck = _count("legs", legs, 1), _count("neck", neck, 1)
    fore = _count("fore", fore, 9)
    if fore > 24:
        raise InputError(f"fore must be 24 or less (the fore legs under the body), got {fore}")
    top = legs + 8  # the body's top
    crown = top - 2 + neck  # the neck's top
    boxes = [((4, 28), (6, 14), (legs, top)),  # body
             ((5, 8), (6, 9), (0, legs)), ((5, 8), (11, 14), (0, legs)),  # hind legs
             ((fore, fore + 3), (6, 9), (0, legs)), ((fore, fore + 3), (11, 14), (0, legs)),  # fore legs
             ((26, 30), (8, 12), (top - 2, crown)), ((28, 34), (7, 13), (crown - 2, crown + 3))]  # neck, head
    middle = legs + 4
    axis = [[5.5, 10, middle], [24, 10, middle], [28, 10, middle + 5], [28, 10, crown - 1], [31, 10, crown + 0.5]]
    return _voxel_shape((34, 20, crown + 4), boxes, axis, size)


def elbow(size: float = 2.0) -> Shape:
    """An L-shaped tube, sampled around a straight axis along one arm: the other arm is not
    star-shaped around it."""
    boxes = [((0, 24), (0, 6), (0, 6)), ((18, 24), (0, 6), (0, 24))]
    return _voxel_shape((24, 6, 24), boxes, [[2, 3, 3], [21, 3, 3]], size)


def bracket(size: float = 2.0) -> Shape:
    """The :func:`elbow` unrounded: an L-shaped bar with sharp edges and corners, as a
    machined bracket has, sampled around a straight axis along one arm (the other arm is not
    star-shaped around it)."""
    boxes = [((0, 24), (0, 6), (0, 6)), ((18, 24), (0, 6), (0, 24))]
    return _voxel_shape((24, 6, 24), boxes, [[2, 3, 3], [21, 3, 3]], size, smoothing=0)


def mushroom(size: float = 2.0, rounded: bool = True) -> Shape:
    """A stem under a wide cap whose rim curls down: half-lines from the stem's axis meet the
    rim, leave it and meet the cap again. Not ``rounded``, its edges and corners are sharp."""
    boxes = [((10, 16), (10, 16), (0, 18)), ((2, 24), (2, 24), (18, 22)),
             ((2, 4), (2, 24), (13, 18)), ((22, 24), (2, 24), (13, 18)),
             ((4, 22), (2, 4), (13, 18)), ((4, 22), (22, 24), (13, 18))]
    return _voxel_shape((26, 26, 22), boxes, [[13, 13, 2], [13, 13, 20]], size, smoothing=10 if rounded else 0)
