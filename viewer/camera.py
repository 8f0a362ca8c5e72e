"""Perspective cameras: looking at a point, or fitted to a box so a whole sequence shares one."""

from dataclasses import dataclass

import numpy as np

from . import constants


def _vector(name, value):
    try:
        out = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be three numbers, got {value!r}") from None
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be three finite numbers, got {np.asarray(value).tolist()}")
    return out


def _unit(name, value):
    v = _vector(name, value)
    norm = np.linalg.norm(v)
    if norm == 0.0:
        raise ValueError(f"{name} must not be the zero vector")
    return v / norm


def _fov(fov_y):
    fov_y = float(fov_y)
    if not 0.0 < fov_y < 180.0:
        raise ValueError(f"fov_y must lie in (0, 180) degrees, got {fov_y}")
    return fov_y


def _fitting(direction, fov_y, up, aspect, margin):
    """``(forward, up, right, fov_y, tan_x, tan_y)`` of a fitted camera: its unit basis, and
    the tangents of its half-angles across and up the image shrunk by ``margin``."""
    forward = _unit("direction", direction)
    fov_y, aspect, margin = _fov(fov_y), float(aspect), float(margin)
    if not (aspect > 0.0 and margin >= 1.0):
        raise ValueError(f"aspect must be positive and margin at least 1, got {aspect} and {margin}")
    up_v = _up_for(forward, _unit("up", up))
    tan_y = np.tan(np.radians(fov_y) / 2.0) / margin
    return forward, up_v, np.cross(forward, up_v), fov_y, tan_y * aspect, tan_y


#: World up directions by name, as ``morph run --up`` takes them.
UP_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
           "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}


def view_for_up(up="z", direction=constants.DEFAULT_VIEW):
    """``(direction (3,), up (3,))``: the view ``direction``, given as for a world whose up is
    +z, turned with the world so that +z goes to ``up`` (a name of :data:`UP_AXES` or a
    vector), by the least rotation (half a turn about x for -z). A y-up mesh (most OBJ files)
    is then seen as a z-up one is with ``up="z"``.

    Raises ValueError for an unknown name or a zero vector."""
    if isinstance(up, str):
        if up not in UP_AXES:
            raise ValueError(f"up must be one of {', '.join(UP_AXES)} or a vector, got {up!r}")
        up = UP_AXES[up]
    target = _unit("up", up)
    z = np.array([0.0, 0.0, 1.0])
    axis, cos = np.cross(z, target), float(np.dot(z, target))
    if np.linalg.norm(axis) < 1e-12:
        turn = np.eye(3) if cos > 0.0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        turn = np.eye(3) + k + k @ k / (1.0 + cos)  # Rodrigues, for the rotation taking z to target
    return turn @ _unit("direction", direction), target


def _up_for(forward, up):
    """``up`` made orthogonal to ``forward``; when they are parallel, world y (or x) instead."""
    for candidate in (up, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        ortho = candidate - np.dot(candidate, forward) * forward
        if np.linalg.norm(ortho) > 1e-6 * np.linalg.norm(candidate):
            return ortho / np.linalg.norm(ortho)
    raise AssertionError("unreachable: world y and x cannot both be parallel to one direction")


def as_bounds(bounds):
    """``(2, 3) float64`` ``[min corner, max corner]`` (as ``trimesh.Trimesh.bounds``).

    Raises ValueError for another shape, non-finite values or min above max.
    """
    try:
        b = np.asarray(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be a (2, 3) array [min, max], got {bounds!r}") from None
    if b.shape != (2, 3):
        raise ValueError(f"bounds must be a (2, 3) array [min, max], got shape {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b[0] > b[1]):
        raise ValueError(f"bounds must be finite with min <= max, got {b.tolist()}")
    return b


def _corners(bounds):
    lo, hi = bounds
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@dataclass(frozen=True)
class Camera:
    """A perspective camera.

    Attributes
    ----------
    eye, target : (3,) float tuples, the camera position and the point it looks at
    up : (3,) float tuple, the world direction that appears upwards in the image
    fov_y : float, vertical field of view in degrees
    near, far : float or None, clipping distances along the view direction; None lets the
        renderer choose them from the bounds of what it draws (:meth:`planes`)

    Make one with :meth:`look_at` or :meth:`fit`.
    """

    eye: tuple
    target: tuple
    up: tuple = (0.0, 0.0, 1.0)
    fov_y: float = constants.DEFAULT_FOV_Y
    near: float = None
    far: float = None

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), fov_y=constants.DEFAULT_FOV_Y, near=None, far=None):
        """A camera at ``eye`` looking at ``target``; ``up`` need not be orthogonal to the view.

        Raises ValueError when eye equals target, ``up`` is zero or parallel to the view
        direction, the field of view is outside (0, 180) degrees, or ``0 < near < far`` fails.
        """
        eye, target, up_v = _vector("eye", eye), _vector("target", target), _unit("up", up)
        forward = target - eye
        if np.linalg.norm(forward) == 0.0:
            raise ValueError("eye and target must differ")
        forward = forward / np.linalg.norm(forward)
        if np.linalg.norm(np.cross(forward, up_v)) < 1e-9:
            raise ValueError(f"up {up_v.tolist()} is parallel to the view direction {forward.tolist()}")
        if (near is None) != (far is None):
            raise ValueError("give both near and far, or neither")
        if near is not None and not 0.0 < float(near) < float(far):
            raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
        return cls(tuple(eye.tolist()), tuple(target.tolist()), tuple(up_v.tolist()), _fov(fov_y),
                   None if near is None else float(near), None if far is None else float(far))

    @classmethod
    def fit(cls, bounds, direction, fov_y=constants.DEFAULT_FOV_Y, up=(0.0, 0.0, 1.0), aspect=1.0,
            margin=constants.FIT_MARGIN):
        """A camera looking along ``direction`` (from the eye towards the box) that frames the
        whole box ``bounds`` (2, 3) in an image of width/height ``aspect``.

        The camera looks at the box's centre from the nearest distance at which all eight
        corners fall inside the image, shrunk by ``margin``; near and far enclose the box.
        ``up`` parallel to ``direction`` is replaced by world y (or x). Raises ValueError for
        malformed bounds, a box of zero size, or a zero direction.
        """
        bounds = as_bounds(bounds)
        forward, up_v, right, fov_y, tan_x, tan_y = _fitting(direction, fov_y, up, aspect, margin)
        centre = bounds.mean(axis=0)
        rel = _corners(bounds) - centre
        if not np.any(np.ptp(rel, axis=0) > 0.0):
            raise ValueError(f"bounds {bounds.tolist()} enclose a single point; nothing to frame")
        x, y, z = rel @ right, rel @ up_v, rel @ forward
        distance = max(np.max(np.abs(x) / tan_x - z), np.max(np.abs(y) / tan_y - z))
        distance = max(distance, 1e-9 + np.max(-z))  # the eye stays outside the box
        return cls._looking(centre, forward, up_v, fov_y, distance, distance + z)

    @classmethod
    def fit_points(cls, points, direction, fov_y=constants.DEFAULT_FOV_Y, up=(0.0, 0.0, 1.0), aspect=1.0,
                   margin=constants.FIT_MARGIN):
        """A camera looking along ``direction`` that frames every one of ``points``, centred on
        them: as :meth:`fit`, but closer where a box's corners would lie far outside what is
        drawn (a rounded or slanted object seen corner-on fills the image, not a box around it).

        ``points`` is an ``(N, 3)`` array or an iterable of such chunks (the in-betweens of a
        long sequence, a few times at a time). The eye is at the nearest distance that keeps
        every point within the image shrunk by ``margin``; across the image's width or height,
        whichever binds, the points' extents subtend equal angles either side of its centre,
        and across the other they would from where that one binds (one pass of six linear
        functions over the points, however many chunks). Raises ValueError for no points,
        non-finite ones, points that are all one, or a zero direction.
        """
        forward, up_v, right, fov_y, tan_x, tan_y = _fitting(direction, fov_y, up, aspect, margin)
        # A point (x, y, z) in the camera's basis is in view from an eye d before the target c
        # when |x - cx| <= tan_x (d + z - cz), and alike in y: the maxima of x / tan_x - z,
        # -x / tan_x - z, y / tan_y - z and -y / tan_y - z over the points decide cx, cy and d.
        functions = np.stack([right / tan_x - forward, -right / tan_x - forward,
                              up_v / tan_y - forward, -up_v / tan_y - forward, forward, -forward], axis=1)
        chunks = [points] if isinstance(points, np.ndarray) else points
        top, lo, hi = np.full(6, -np.inf), np.full(3, np.inf), np.full(3, -np.inf)
        for chunk in chunks:
            chunk = np.asarray(chunk, dtype=np.float64).reshape(-1, 3)
            if not len(chunk):
                continue
            if not np.all(np.isfinite(chunk)):
                raise ValueError("points to frame must be finite")
            top = np.maximum(top, (chunk @ functions).max(axis=0))
            lo, hi = np.minimum(lo, chunk.min(axis=0)), np.maximum(hi, chunk.max(axis=0))
        if not np.isfinite(top).all():
            raise ValueError("no points to frame")
        if not np.any(hi - lo > 0.0):
            raise ValueError(f"the points are all one, {lo.tolist()}; nothing to frame")
        z_far, z_near = top[4], -top[5]
        cz = 0.5 * (z_near + z_far)
        cx, cy = 0.5 * tan_x * (top[0] - top[1]), 0.5 * tan_y * (top[2] - top[3])
        distance = max(0.5 * (top[0] + top[1]), 0.5 * (top[2] + top[3])) + cz
        distance = max(distance, 1e-9 + cz - z_near)  # the eye stays before every point
        centre = cx * right + cy * up_v + cz * forward
        return cls._looking(centre, forward, up_v, fov_y, distance, np.array([z_near, z_far]) - cz + distance)

    @classmethod
    def _looking(cls, centre, forward, up, fov_y, distance, depth):
        """The camera ``distance`` before ``centre`` along ``forward``, its near and far planes
        padded around the depths ``depth`` of what it frames."""
        pad = constants.PLANE_PADDING * max(np.ptp(depth), 1e-6 * distance)
        far = depth.max() + pad
        near = max(depth.min() - pad, constants.MIN_NEAR_FRACTION * far)
        eye = centre - distance * forward
        return cls(tuple(eye.tolist()), tuple(centre.tolist()), tuple(up.tolist()), fov_y, float(near), float(far))

    @property
    def direction(self):
        """``(3,) float64`` unit view direction, from the eye towards the target."""
        d = np.subtract(self.target, self.eye)
        return d / np.linalg.norm(d)

    def view_matrix(self):
        """``(4, 4) float64`` world to eye coordinates (OpenGL: the camera looks along -z)."""
        forward = self.direction
        up = _up_for(forward, np.asarray(self.up, dtype=np.float64))
        right = np.cross(forward, up)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = right, up, -forward
        m[:3, 3] = -m[:3, :3] @ np.asarray(self.eye)
        return m

    def planes(self, bounds=None):
        """``(near, far)``: the camera's own, else enclosing ``bounds`` (2, 3) as seen from the eye.

        Raises ValueError when the camera has none and no bounds are given, or the whole
        box lies behind the eye.
        """
        if self.near is not None:
            return self.near, self.far
        if bounds is None:
            raise ValueError("this camera has no near and far planes: give the bounds of what is drawn")
        depth = (_corners(as_bounds(bounds)) - np.asarray(self.eye)) @ self.direction
        if depth.max() <= 0.0:
            raise ValueError("everything to draw lies behind the camera")
        pad = constants.PLANE_PADDING * max(np.ptp(depth), 1e-3 * depth.max())
        far = depth.max() + pad
        return max(depth.min() - pad, constants.MIN_NEAR_FRACTION * far), far

    def projection_matrix(self, aspect, near, far):
        """``(4, 4) float64`` OpenGL perspective projection for an image of width/height ``aspect``."""
        f = 1.0 / np.tan(np.radians(self.fov_y) / 2.0)
        m = np.zeros((4, 4))
        m[0, 0], m[1, 1] = f / aspect, f
        m[2, 2], m[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
        m[3, 2] = -1.0
        return m
