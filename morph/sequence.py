"""A shape transformation through several objects: :class:`Sequence`, the many-key
counterpart of :class:`morph.Morph` (the report's conclusion: sequences of shapes with
spline interpolation).

Every object is sampled on one grid as :class:`morph.Morph` samples its two, and all are put
in one common topology (:func:`morph.topology.common_topology_all`: every diagonal of every
object reported in all). Key ``i`` is the ``i``-th object, reached at time ``keys[i]``;
between keys the axes' anchor point, offsets and relative rotations and every vertex's
local coordinates follow C1 splines through all keys (:mod:`morph.splines`), so the motion
has no kink at a key.

A Sequence offers what exports, renders, checks and the command line's output read from a
:class:`morph.Morph`, so each takes either: ``samplings`` (the keys' samplings in the common
topology; a Morph's source and target) and ``roles`` (their names in ``reports`` and
``transforms``), ``faces``, ``vertices(t, out=)``, ``axis_at(t)``, ``attributes``,
``colors(t)`` and ``uvs``, ``grid``, ``device``, ``anchor``, ``turn`` and ``extrapolate``;
``keys`` where holds and fingerprints need a sequence's key times.
"""

from __future__ import annotations

from collections.abc import Sequence as _Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np
import trimesh

from .api import _warn_if_unfaithful, check_times, fitted_axes, matched_through_rays, prepared, sampled
from .attributes import carried, texture_of
from .correspondence import as_correspond, features_of
from .correspondence import correspond as match_features
from .correspondence import correspond_all
from .device import ensure_fits, ensure_morph_fits, resolve
from .errors import InputError
from .grid import Grid, as_grid
from .interpolation import TURNS, anchor_section, interpolate_axis_keys, interpolate_vertices_keys
from .log import timed
from .registration import as_register, register_all
from .sampling import THROUGH
from .splines import catmull_rom_tangents, segments
from .topology import common_topology_all, reconcile_all

if TYPE_CHECKING:
    import warp as wp

    from .attributes import SurfaceAttributes
    from .features import Features
    from .report import SamplingReport
    from .sampling import Sampling
    from .types import AxisLike, DeviceLike, MeshLike, Times


def check_keys(keys, count: int) -> np.ndarray:
    """``(count,) float64`` key times: evenly spaced over [0, 1] for None, else ``keys``
    checked: one number per object, finite, strictly increasing, from 0 to 1. Raises
    InputError naming what is wrong."""
    if keys is None:
        return np.linspace(0.0, 1.0, count)
    if isinstance(keys, (str, bytes)):
        raise InputError(f"keys must be a sequence of {count} increasing times from 0 to 1, got {keys!r}")
    try:
        arr = np.asarray(keys, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"keys must be a sequence of {count} increasing times from 0 to 1, got {keys!r}") from None
    if arr.ndim != 1 or len(arr) != count:
        raise InputError(f"keys must give one time per object: {count} objects, got keys of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"keys must be finite numbers, got {arr.tolist()}")
    if np.any(np.diff(arr) <= 0.0):
        k = int(np.flatnonzero(np.diff(arr) <= 0.0)[0])
        raise InputError(f"keys must be strictly increasing: key {k + 1} ({arr[k + 1]}) does not come after key {k} "
                         f"({arr[k]})")
    if arr[0] != 0.0 or arr[-1] != 1.0:
        raise InputError(f"keys must run from 0 (the first object) to 1 (the last), got {arr[0]} to {arr[-1]}")
    return arr


def _per_object(value, count, what):
    """``value`` as a list of ``count`` entries: None as ``count`` Nones, else a list or tuple
    of that length (InputError otherwise)."""
    if value is None:
        return [None] * count
    if isinstance(value, (str, bytes)) or not isinstance(value, _Sequence):
        raise InputError(f"{what} must be None or a list with one entry per object ({count}), got {value!r}")
    if len(value) != count:
        raise InputError(f"{what} must have one entry per object: {count} objects, got {len(value)}")
    return list(value)


def _features_per_object(features, count):
    if features is True or features is False or features is None or (isinstance(features, str)
                                                                      and features == "auto"):
        return [features or None] * count
    try:
        items = list(features)
    except TypeError:
        raise InputError("features must be 'auto', True, False or a list of Features, one per object") from None
    if len(items) != count:
        raise InputError(f"features must have one entry per object: {count} objects, got {len(items)}")
    return items


class Sequence:
    """The shape transformation through several objects, each star-shaped around its axis.

    Parameters
    ----------
    meshes : list of two or more meshes (trimesh.Trimesh, (vertices, faces) or a file path),
        in the order they are passed through
    axes : None (all fitted) or a list with one entry per mesh: an Axis, (m, 3) array,
        axis-file path, or None for one fitted (:func:`morph.fit_axis`) and turned to its
        neighbour's (:func:`morph.match_axes` on each consecutive pair: each fitted axis to the
        one before it, the first to the second)
    keys : (K,) times at which each mesh is reached, strictly increasing from 0 to 1
        (default evenly spaced)
    grid, anchor, turn, device, on_miss, hit, normalize, attributes, through, register : as
        for :class:`morph.Morph`; ``turn`` applies to the anchor frame's turn between each
        pair of consecutive keys; through three or more objects, tips are matched each with
        the next one's, and a run of matched tips lies on one grid vertex in all of them
    features : "auto" (default), True or False for every object, or a list of Features (or
        None), one per mesh
    correspond : as for :class:`morph.Morph` with two meshes; through three or more, "auto"
        (default) matches each object's features with the next one's
        (:func:`morph.correspondence.correspond_all`): a feature matched through consecutive
        objects lies on one grid place in all of them, and vanishes or appears where its
        partners end; "none" samples each on the grid's own half-lines; pairs are refused

    With two meshes the in-betweens are :class:`morph.Morph`'s (the splines through two keys
    are its lines and arcs), to rounding.

    Warnings and errors as for :class:`morph.Morph`, naming the object ("shape 2", counted
    from 0); InputError also for fewer than two meshes, keys that are not one increasing time
    per mesh from 0 to 1, and axes or features lists of the wrong length.
    """

    grid: Grid
    device: wp.Device
    #: Key times, ``(K,) float64``.
    keys: np.ndarray
    #: The K samplings in their common topology (equal ``faces``), in key order.
    samplings: list[Sampling]
    #: ``{"shape_0": SamplingReport, ...}``.
    reports: dict[str, SamplingReport]
    #: ``{"shape_0": (4, 4), ...}``: what each input was moved and scaled by (normalize).
    transforms: dict[str, np.ndarray]
    #: Times beyond the keys are not defined for a sequence.
    extrapolate = False

    def __init__(self, meshes: list[MeshLike], axes: list[AxisLike | None] | None = None,
                 keys: _Sequence[float] | np.ndarray | None = None, grid: Grid | tuple[int, int, int] | None = None,
                 anchor: Literal["start", "middle", "end"] = "start", turn: Literal["short", "long"] = "short",
                 device: DeviceLike = None, features: bool | str | list[Features | None] = "auto",
                 on_miss: Literal["raise", "fill", "auto"] = "auto", hit: Literal["first", "last", "auto"] = "auto",
                 normalize: bool = False, attributes: bool = False,
                 correspond: str | list[tuple[int, int]] = "auto",
                 through: Literal["rays", "flow", "auto"] = "auto", register: Literal["auto", "none"] = "auto") -> None:
        if isinstance(meshes, (str, bytes, trimesh.Trimesh)) or not isinstance(meshes, _Sequence):
            raise InputError(f"meshes must be a list of two or more meshes, got {type(meshes).__name__}")
        count = len(meshes)
        if count < 2:
            raise InputError(f"a Sequence passes through two or more meshes, got {count}")
        self.keys = check_keys(keys, count)
        axes = _per_object(axes, count, "axes")
        per_features = _features_per_object(features, count)
        correspond = as_correspond(correspond)
        register = as_register(register)
        if not isinstance(correspond, str) and count > 2:
            raise InputError(f"correspond pairs match the features of two objects; a sequence through {count} "
                             "takes correspond='auto' or 'none'")
        self.grid = as_grid(grid)
        ensure_morph_fits(self.grid, count)
        if turn not in TURNS:
            raise InputError(f"turn must be 'short' or 'long', got {turn!r}")
        anchor_section(anchor, self.grid.sections)
        self.anchor, self.turn, self.on_miss, self.hit = anchor, turn, on_miss, hit
        if through not in THROUGH:
            raise InputError(f"through must be 'rays', 'flow' or 'auto', got {through!r}")
        self.through = through
        self.device = resolve(device)
        self.attributes = bool(attributes)
        self.roles = [f"shape_{i}" for i in range(count)]
        names = [f"shape {i}" for i in range(count)]
        textures = [texture_of(m) if attributes else None for m in meshes]
        loaded, self.transforms = [], {}
        for i, (mesh, axis) in enumerate(zip(meshes, axes)):
            mesh, axes[i], self.transforms[self.roles[i]] = prepared(mesh, axis, names[i], normalize)
            loaded.append(mesh)
        axes = fitted_axes(loaded, axes, names, self._sample, self.device)
        warps, per_features = self._corresponded(loaded, axes, per_features, correspond)
        plain = [self._sample(m, a, name, f, w) for m, a, name, f, w in zip(loaded, axes, names, per_features, warps)]
        #: How the flowed grids were registered by their tips (None with ``register="none"``).
        self.registration = None
        if register == "auto":
            with timed("registering tips"):
                plain, self.registration = register_all(plain)
        self.reports = {role: s.report for role, s in zip(self.roles, plain)}
        for name, sampling in zip(names, plain):
            _warn_if_unfaithful(name, sampling)
        with timed("common topology", faces=len(plain[0].faces)) as step:
            self.samplings = common_topology_all(plain)
            step["common_faces"] = len(self.samplings[0].faces)
        self._key_points = np.stack([s.axis_points for s in self.samplings])
        self._key_frames = np.stack([s.axis_frames for s in self.samplings])
        self._key_local = np.stack([s.local for s in self.samplings])
        self._key_tangents = catmull_rom_tangents(self._key_local, self.keys)
        if attributes:
            with timed("surface attributes"):
                _, centred = reconcile_all([s.diagonals for s in plain])
                self._attributes = tuple(carried(s, centred, t) for s, t in zip(plain, textures))

    def _corresponded(self, meshes, axes, features, correspond):
        """``(warps, features)``: each object's lattice warp (None: the grid's own half-lines)
        and what its sampling adjusts to, and :attr:`correspondence`: the features of two
        objects matched as :class:`morph.Morph` matches them (``correspond`` checked by
        :func:`morph.correspondence.as_correspond`), of three or more each with the next."""
        #: The features matched (None with ``correspond="none"``): roles "source" and
        #: "target" between two objects, "shape_0", "shape_1", ... through more.
        self.correspondence = None
        if correspond == "none" or not matched_through_rays(meshes, axes, self.grid, self.through, correspond,
                                                           self.device, self.hit):
            return [None] * len(meshes), features
        found = [features_of(mesh, f) for mesh, f in zip(meshes, features)]
        with timed("matching features"):
            if len(meshes) == 2:
                self.correspondence = match_features(meshes[0], axes[0], found[0], meshes[1], axes[1], found[1],
                                                     self.grid, correspond, self.device)
            else:
                self.correspondence = correspond_all(meshes, axes, found, self.grid, self.device)
        return list(self.correspondence.warps.values()), found

    def _sample(self, mesh, axis, role, features, warp=None):
        return sampled(mesh, axis, role, self.grid, self.device, features, self.on_miss, self.hit, warp,
                       self.through)

    @property
    def faces(self) -> np.ndarray:
        """``(F, 3) int64`` triangles shared by every in-between."""
        return self.samplings[0].faces

    @property
    def source(self) -> Sampling:
        """The first key's sampling (where t = 0), as :attr:`morph.Morph.source`."""
        return self.samplings[0]

    @property
    def target(self) -> Sampling:
        """The last key's sampling (where t = 1), as :attr:`morph.Morph.target`."""
        return self.samplings[-1]

    def axis_at(self, t: Times) -> tuple[np.ndarray, np.ndarray]:
        """The in-between axis at time t: ``(points (n, 3), frames (n, 3, 3))``; for T times,
        ``(T, n, 3)`` and ``(T, n, 3, 3)``."""
        times = check_times(t)
        points, frames = interpolate_axis_keys(self._key_points, self._key_frames, self.keys, times, self.anchor,
                                               self.turn)
        return (points[0], frames[0]) if np.ndim(t) == 0 else (points, frames)

    def vertices(self, t: Times, out: np.ndarray | None = None) -> np.ndarray:
        """In-between vertices: ``(V, 3) float64`` for a scalar t, ``(T, V, 3)`` for T times;
        key i exactly at ``keys[i]``. ``out`` as for :meth:`morph.Morph.vertices`. Raises
        InputError for times outside [0, 1] or an ``out`` that does not fit."""
        times = check_times(t)
        count = self._key_local.shape[1]
        if out is None:
            ensure_fits(2 * len(times) * count * 24, f"{len(times)} in-betweens",
                        "ask for fewer times per call (the command line writes long sequences in chunks)")
        elif np.ndim(t) == 0 and isinstance(out, np.ndarray):
            out = out[None]
        points, frames = self.axis_at(times)
        with timed("interpolation", times=len(times), vertices=count, device=self.device):
            result = interpolate_vertices_keys(points, frames, self.samplings[0].attachment, self._key_local,
                                               self._key_tangents, self.keys, times, self.device, out=out)
        return result[0] if np.ndim(t) == 0 else result

    def _carried(self) -> tuple[SurfaceAttributes, ...]:
        if not self.attributes:
            raise InputError("this sequence carries no surface attributes: make it with attributes=True "
                             "(--attributes)")
        return self._attributes

    def colors(self, t: Times) -> np.ndarray:
        """In-between vertex colours: ``(V, 4) float64`` RGBA in [0, 1] for a scalar t, ``(T, V,
        4)`` for T times: linear between the two keys around t (a spline could leave [0, 1]).
        Raises InputError for a sequence made without ``attributes=True``."""
        carried_ = self._carried()
        times = check_times(t)
        segment, u, _ = segments(self.keys, times)
        stacked = np.stack([a.colors for a in carried_])
        w = u[:, None, None]
        result = np.clip((1.0 - w) * stacked[segment] + w * stacked[segment + 1], 0.0, 1.0)
        return result[0] if np.ndim(t) == 0 else result

    @property
    def uvs(self) -> tuple[np.ndarray | None, ...]:
        """Each key's texture coordinates at its sampling vertices, ``(V, 2)`` or None, in key
        order. Raises InputError for a sequence made without ``attributes=True``."""
        return tuple(a.uvs for a in self._carried())

    def at(self, t: float) -> trimesh.Trimesh:
        """The in-between at a scalar time t as a ``trimesh.Trimesh``."""
        if np.ndim(t) != 0:
            raise InputError("Sequence.at takes one time; use Sequence.vertices for a batch")
        return trimesh.Trimesh(self.vertices(t), np.array(self.faces), process=False)

    def __repr__(self) -> str:
        g = self.grid
        return (f"Sequence({len(self.samplings)} keys at {np.round(self.keys, 4).tolist()}, grid=Grid({g.sections}, "
                f"{g.angles}, {g.cap_rings}), V={len(self._key_local[0])}, anchor={self.anchor!r}, turn={self.turn!r}, "
                f"device={str(self.device)!r})")
