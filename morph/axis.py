"""The axis: a 3D polyline inside the object, from its start to its end extremity."""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from . import constants
from .errors import InputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .types import AxisLike


def arc_lengths(points):
    """``(segments (P-1,), arc (P,))``: the lengths of the polyline ``points (P, 3)``'s
    segments and the arc length at each of its points from the first."""
    segments = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return segments, np.concatenate([[0.0], np.cumsum(segments)])


def points_at_arc(points, segments, arc, s):
    """``(K, 3) float64`` points of the polyline ``points (P, 3)`` at arc lengths ``s (K,)``
    from its first point (``segments``, ``arc``: :func:`arc_lengths`)."""
    idx = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(segments) - 1)
    w = ((s - arc[idx]) / segments[idx])[:, None]
    return (1.0 - w) * points[idx] + w * points[idx + 1]


def _as_points(points):
    try:
        pts = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"axis points must be numbers, an (m, 3) array: {exc}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"axis points must be (m, 3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
        raise InputError(f"axis point {bad} is not finite ({pts[bad].tolist()}): give finite coordinates")
    return pts


def _as_up(up):
    if up is None:
        return None
    try:
        vec = np.array(up, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"axis up must be three numbers, got {up!r}") from None
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or not np.any(vec):
        raise InputError(f"axis up must be a finite, non-zero 3-vector, got {np.asarray(up).tolist()}")
    return vec


#: The widest span of an axis' points: its squared lengths and its frames' products stay
#: far inside float64 (the largest is about 1.8e308).
AXIS_LARGEST = 1e100


class Axis:
    """A validated polyline the object is star-shaped around.

    Parameters
    ----------
    points : (m, 3) array_like of float
        The polyline from its start to its end extremity, m >= 2 distinct points.
        Consecutive duplicates are removed.
    up : (3,) array_like of float, optional
        Fixes ``e2`` of the first frame (projected onto the first normal plane); without it
        the world axis least aligned with the first tangent is used
        (see :func:`morph.rotation_minimizing_frames`).

    Raises
    ------
    InputError
        Wrong shape, non-finite points, fewer than two distinct points, zero length, a
        segment that exactly reverses the previous one, or an ``up`` along the first tangent.
    """

    def __init__(self, points: ArrayLike, up: ArrayLike | None = None) -> None:
        pts = _as_points(points)
        if len(pts) < 2:
            raise InputError(f"an axis needs at least 2 points, got {len(pts)}")
        with np.errstate(over="ignore", invalid="ignore"):
            scale = max(float(np.ptp(pts, axis=0).max()), 0.0)
            step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        # The coordinates' differences and squares must stay finite for lengths and frames.
        if not (np.isfinite(scale) and np.all(np.isfinite(step)) and scale < AXIS_LARGEST):
            raise InputError(f"the axis' points span {np.ptp(pts, axis=0).max():.3g}: too large for its lengths "
                             f"to be computed (at most {AXIS_LARGEST:g}); scale the mesh and its axis down")
        keep = np.concatenate([[True], step > constants.AXIS_DUPLICATE * max(scale, 1e-300)])
        pts = pts[keep]
        if len(pts) < 2:
            raise InputError("the axis has zero length: all its points coincide; give two distinct points")
        seg = np.diff(pts, axis=0)
        unit = seg / np.linalg.norm(seg, axis=1, keepdims=True)
        cos = np.einsum("ij,ij->i", unit[:-1], unit[1:])
        folds = np.flatnonzero(cos < -1.0 + constants.AXIS_REVERSAL)
        if len(folds):
            raise InputError(
                f"the axis reverses on itself at point {int(folds[0]) + 1}: consecutive segments point "
                "in opposite directions, so it has no normal plane there; remove the fold"
            )
        self.points = pts
        self.up = _as_up(up)
        if self.up is not None:
            t0 = unit[0]
            if np.linalg.norm(np.cross(t0, self.up / np.linalg.norm(self.up))) < 1e-9:
                raise InputError("axis up is parallel to the axis's first segment: choose an up across it")

    @property
    def length(self) -> float:
        """Arc length of the polyline, in the mesh's units."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    def resample(self, n: int) -> np.ndarray:
        """Return ``(n, 3) float64`` points uniform in arc length, both extremities included.

        Raises InputError when n < 2.
        """
        n = int(n)
        if n < 2:
            raise InputError(f"an axis is resampled to at least 2 sections, got {n}")
        segments, arc = arc_lengths(self.points)
        out = points_at_arc(self.points, segments, arc, np.linspace(0.0, arc[-1], n))
        out[0], out[-1] = self.points[0], self.points[-1]
        return out

    def transformed(self, matrix: ArrayLike) -> Axis:
        """This axis moved by a ``(4, 4)`` rigid (or similarity) transform."""
        matrix = np.asarray(matrix, dtype=np.float64)
        pts = self.points @ matrix[:3, :3].T + matrix[:3, 3]
        up = None if self.up is None else matrix[:3, :3] @ self.up
        return Axis(pts, up)

    def to_json(self) -> dict[str, Any]:
        """The axis-file form: ``{"points": [[x, y, z], ...], "up": [x, y, z]}``."""
        data = {"points": self.points.tolist()}
        if self.up is not None:
            data["up"] = self.up.tolist()
        return data

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write this axis as a JSON axis file, under a temporary name first, then renamed.

        Raises InputError where the file cannot be written (a missing or read-only folder)."""
        tmp = f"{os.fspath(path)}.part"
        try:
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(self.to_json(), fh, indent=1)
            os.replace(tmp, path)
        except OSError as exc:
            raise InputError(f"cannot write axis file {path}: {exc.strerror or exc}") from None
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Axis:
        """Read an axis file: JSON ``{"points": [[x, y, z], ...], "up": [x, y, z]}``, up optional.

        Raises InputError naming the file and the key that is wrong.
        """
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except FileNotFoundError:
            raise InputError(f"axis file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read axis file {path}: {exc}") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"axis file {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
        if not isinstance(data, dict):
            raise InputError(f'axis file {path} must hold a JSON object {{"points": [[x, y, z], ...]}}')
        unknown = sorted(set(data) - {"points", "up"})
        if unknown:
            raise InputError(f"axis file {path}: unknown key {unknown[0]!r}; expected 'points' and optionally 'up'")
        if "points" not in data:
            raise InputError(f"axis file {path}: missing key 'points', a list of [x, y, z]")
        try:
            return cls(data["points"], data.get("up"))
        except InputError as exc:
            raise InputError(f"axis file {path}: {exc}") from None

    def __repr__(self) -> str:
        return f"Axis({len(self.points)} points, length {self.length:.6g})"


def as_axis(axis: AxisLike) -> Axis:
    """Coerce an Axis, an (m, 3) array or an axis-file path into an :class:`Axis`."""
    if isinstance(axis, Axis):
        return axis
    if isinstance(axis, (str, os.PathLike)):
        return Axis.load(axis)
    return Axis(axis)
