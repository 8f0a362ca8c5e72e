"""The public entry point: :class:`Morph`, the shape transformation between two objects."""

from __future__ import annotations

import contextlib
import warnings
from typing import TYPE_CHECKING, Literal

import numpy as np
import trimesh

from . import constants
from .attributes import carried_pair, interpolated, texture_of
from .axis import as_axis
from .device import ensure_fits, ensure_morph_fits, resolve
from .errors import InputError, SamplingError, SamplingWarning
from .grid import Grid, as_grid
from .interpolation import TURNS, anchor_section, interpolate_axis, interpolate_vertices
from .io import ensure_searchable, load_mesh
from .log import timed
from .correspondence import as_correspond, features_of
from .correspondence import correspond as match_features
from .fitting import match_axes
from .registration import Registration, as_register, register_all
from .sampling import THROUGH, sample, would_flow
from .search import bounding_box
from .topology import common_topology

if TYPE_CHECKING:
    import warp as wp

    from .features import Features
    from .report import SamplingReport
    from .sampling import Sampling
    from .types import AxisLike, DeviceLike, MeshLike, Times


def check_times(times: Times, extrapolate: bool = False) -> np.ndarray:
    """``(T,) float64`` times from a number or a 1-D sequence of numbers; raises InputError
    for anything else (None, strings, booleans, 2-D arrays), non-finite times, and times
    outside [0, 1] unless ``extrapolate``."""
    expected = "times must be a number or a 1-D sequence of numbers in [0, 1]"
    if times is None or isinstance(times, (str, bytes)):
        raise InputError(f"{expected}, got {times!r}")
    try:
        arr = np.asarray(times)
    except (TypeError, ValueError):  # ragged nested sequences
        raise InputError(f"{expected}, got {times!r}") from None
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{expected}, got {times!r}")
    if arr.ndim > 1:
        raise InputError(f"{expected}, got an array of shape {arr.shape}")
    arr = arr.astype(np.float64)
    flat = arr.reshape(-1)
    if flat.size == 0:
        raise InputError("no times given: pass a number or a non-empty sequence in [0, 1]")
    if not np.all(np.isfinite(flat)):
        raise InputError(f"time {flat[~np.isfinite(flat)][0]} is not a number in [0, 1]")
    if not extrapolate and (flat.min() < 0.0 or flat.max() > 1.0):
        bad = flat[(flat < 0.0) | (flat > 1.0)][0]
        raise InputError(f"time {bad} is outside [0, 1]: t = 0 is the source, t = 1 the target "
                         "(pass extrapolate=True to go beyond)")
    return flat


def _feature_pair(features):
    if features is True or features is False or features is None or (isinstance(features, str) and features == "auto"):
        return (features or None), (features or None)
    try:
        source, target = features
    except (TypeError, ValueError):
        raise InputError("features must be 'auto', True, False or a pair (source Features, target Features)") from None
    return source, target


def normalizing_transform(mesh: trimesh.Trimesh) -> np.ndarray:
    """The ``(4, 4)`` matrix that moves ``mesh``'s bounding-box centre to the origin and
    scales it to a unit bounding-box diagonal."""
    lo, hi = bounding_box(mesh.vertices)
    with np.errstate(over="ignore"):
        diagonal, centre = float(np.linalg.norm(hi - lo)), 0.5 * (lo + hi)
    if not (np.isfinite(diagonal) and np.all(np.isfinite(centre))):
        # Beyond 1e154 the squares overflow: the halved extent, scaled to its largest part.
        extent = 0.5 * hi - 0.5 * lo
        largest = float(np.abs(extent).max())
        diagonal, centre = 2.0 * largest * float(np.linalg.norm(extent / largest)), 0.5 * lo + 0.5 * hi
    if not diagonal > 0.0:
        raise InputError("cannot normalize a mesh whose vertices all coincide")
    matrix = np.eye(4)
    matrix[:3, :3] /= diagonal
    matrix[:3, 3] = -centre / diagonal
    return matrix


@contextlib.contextmanager
def _prefixed(role):
    """Errors raised on purpose within the block, prefixed with the object's ``role``."""
    try:
        yield
    except SamplingError as exc:
        raise SamplingError(f"{role}: {exc}", misses=exc.misses) from None
    except InputError as exc:
        raise InputError(f"{role}: {exc}") from None


def _warn_if_unfaithful(role, sampling):
    """A :class:`SamplingWarning` naming ``role`` when its sampling misrepresents its object,
    with what is likely the cause and what to try."""
    advice = unfaithful_advice(sampling)
    if advice is None:
        return
    report = sampling.report
    name = sampling.mesh.metadata.get("file_name") if sampling.mesh is not None else None
    warnings.warn(
        f"{role}{f' ({name})' if name else ''}: its sampling misrepresents the object: Hausdorff distance "
        f"{report.fidelity.hausdorff:.1%} of its diagonal (faithful: {constants.FAITHFUL_HAUSDORFF:.0%} or less), "
        f"{report.reached_area:.1%} of its surface reached (faithful: {constants.FAITHFUL_REACHED:.0%} or more), "
        f"{report.flipped_faces} flipped faces: {advice}",
        SamplingWarning, stacklevel=3)


def _finer(grid):
    """``"a finer grid (...)"`` naming the grid of twice ``grid``'s sections, angles and cap
    rings, as Python and the command line spell it."""
    n, m, k = 2 * grid.sections, 2 * grid.angles, 2 * grid.cap_rings
    return f"a finer grid (Grid({n}, {m}, {k}); --sections {n} --angles {m} --cap-rings {k})"


#: Where at least this share of a sampling's half-lines went out through holes and were
#: filled, its distance from its object is blamed on them, not on the grid.
FILLED_SHARE = 0.01


def matched_through_rays(meshes, axes, grid, through, correspond, device=None, hit="first"):
    """Whether the features of ``meshes`` are matched (``correspond``, not "none"): their
    lattice warps place half-lines, so only where every object keeps its rays (through
    "rays", or "auto" where :func:`morph.sampling.would_flow` says no); through the flow the
    grid's vertices are the flow's, and matching is left out. Raises InputError for pairs a
    user gave (``correspond`` a list) that then could not be placed."""
    flowed = [] if through == "rays" else [i for i, (mesh, axis) in enumerate(zip(meshes, axes))
                                            if through == "flow" or would_flow(mesh, axis, grid, device, hit)]
    if flowed and isinstance(correspond, list):
        raise InputError(f"correspond pairs are placed on the grid's half-lines, but object {flowed[0]} is sampled "
                         "through the flow (its half-lines cross it more than once): pass through='rays' "
                         "(--through rays) to place them, or leave correspond as 'auto'")
    return not flowed


def unfaithful_advice(sampling):
    """Where ``sampling`` misrepresents its object (Hausdorff distance or reach short of
    faithful, or flipped faces), what is likely the cause and what to try, in a phrase; else
    None."""
    report = sampling.report
    hausdorff, reached, flipped = report.fidelity.hausdorff, report.reached_area, report.flipped_faces
    far, blind = hausdorff > constants.FAITHFUL_HAUSDORFF, reached < constants.FAITHFUL_REACHED
    if not (far or blind or flipped):
        return None
    flowed = sampling.through == "flow"
    finer = _finer(sampling.grid)
    # Why the flow was refused, as the report words it ("..., but it cannot be flowed: it has ...").
    refused = sampling.flow_refused.split(", but ")[-1].removeprefix("it cannot be flowed: ")
    if blind and not flowed and "separate parts" in refused:
        # One axis and one net sample one surface: no axis or hit rule brings the other parts in.
        advice = (f"{refused}, and one axis samples one surface: morph each part on its own (trimesh's "
                  "Trimesh.split) or join them into one closed surface, which the flow then samples whole")
    elif blind and not flowed:
        advice = ("the half-lines from its axis do not see all of it, so parts of it (legs, ears, handles) come "
                  "out as blades; a finer grid does not bring them back, a better axis (morph.fit_axis) or "
                  'hit="last" (--hit last) may')
        if refused:
            advice += f"; it was not flowed: {refused}"
    elif (far or blind) and flowed and report.flow_collapsed:
        advice = (f"the flow collapsed thin parts holding {report.flow_collapsed:.1%} of its surface (a tail, a "
                  "thin horn) below what the grid can tell apart, so few or no half-lines reach them; a finer grid "
                  "does not bring them back")
        if 1.0 - reached > report.flow_collapsed + 0.01:
            advice += f"; the rest of what is not reached needs {finer}"
    elif (far or blind) and flowed and report.flow_parts_left:
        advice = (f"its {report.flow_parts_left + 1} separate parts cannot be flowed as one surface, so only the "
                  f"largest was; the rest ({report.flow_share_left:.1%} of its surface) has no half-lines: join "
                  "the parts into one closed surface to sample them all")
    elif far and report.misses >= FILLED_SHARE * len(sampling.vertices) and not flowed:
        # Filled half-lines span the holes they went through: no grid brings the surface there.
        advice = (f"{report.misses} of its {len(sampling.vertices)} half-lines went out through its holes and were "
                  "filled across them, far from any of its surface: close the holes (trimesh's fill_holes, or a "
                  "modeller) to sample it whole")
    elif far or blind:
        advice = (f"the grid is coarse for its shape: {finer} follows it more closely" if flowed else
                  f"the grid is coarse for its shape: {finer}, or features=True, follows it more closely")
    elif 2 * report.flipped_at_input_crossings >= flipped:
        return _crossing_clause(report)
    else:
        advice = ("triangles facing against its surface where the grid spans its folds" if flowed else
                  "triangles wound inside out where the surface folds back as seen from the axis")
    clause = _crossing_clause(report)
    return f"{advice}; {clause}" if clause else advice


def _crossing_clause(report):
    """Where the input crosses itself and the sampling's flipped faces or crossing pairs lie
    there, a clause saying so, where, and what mends it (``""`` otherwise)."""
    flipped, pairs = report.flipped_at_input_crossings, report.self_intersections_at_input_crossings
    if not report.input_self_intersections or not (flipped or pairs):
        return ""
    lo, hi = np.reshape(report.input_crossings_box, (2, 3))
    where = ", ".join(f"{a:.0%}-{b:.0%} in {axis}" for axis, a, b in zip("xyz", lo, hi))
    return (f"its input crosses itself ({report.input_self_intersections} pairs of its triangles, within {where} "
            "of its bounding box): "
            f"{flipped} of the {report.flipped_faces} flipped faces and {pairs} of the {report.self_intersections} "
            "crossing triangle pairs lie there, where no grid mends them: part the crossing surfaces in a modeller")


def prepared(mesh, axis, role, normalize):
    """One object's mesh, loaded, its axis (None where it is to be fitted), both moved and
    scaled where ``normalize``, and the ``(4, 4)`` matrix applied (the identity without it);
    errors prefixed with the object's ``role``."""
    with _prefixed(role), timed(f"loading the {role}"):
        mesh = load_mesh(mesh)
        axis = None if axis is None else as_axis(axis)
        transform = normalizing_transform(mesh) if normalize else np.eye(4)
        if normalize:
            mesh = mesh.copy()
            mesh.apply_transform(transform)
            axis = None if axis is None else axis.transformed(transform)
        ensure_searchable(mesh, None)  # here, where the error is prefixed with the object's role
        return mesh, axis, transform


def sampled(mesh, axis, role, grid, device, features, on_miss, hit, warp=None, through="auto"):
    """One object sampled (:func:`morph.sample`, its half-lines moved by a lattice ``warp``
    where given, through rays or the flow as ``through`` says); errors prefixed with its
    ``role``."""
    with _prefixed(role), timed(f"sampling the {role}", grid=grid, device=device, faces=len(mesh.faces)):
        return sample(mesh, axis, grid, device, features=features, on_miss=on_miss, hit=hit, warp=warp,
                      through=through)


def fitted_axes(meshes, axes, roles, sample_one, device):
    """The axes of objects morphed one into the next: those given kept, the others fitted and
    turned to their neighbour's (:func:`morph.match_axes` on each consecutive pair, so each
    fitted axis is turned to the one before it, the first to the second).

    ``sample_one(mesh, axis, role, features)`` samples one object: where fitting fails, the
    given axes are sampled first, so that one that cannot be sampled says why.
    """
    axes = list(axes)
    if all(axis is not None for axis in axes):
        return axes
    with timed("fitting the axes"):
        try:
            for i in range(1, len(meshes)):
                if axes[i - 1] is None or axes[i] is None:
                    axes[i - 1], axes[i] = match_axes(meshes[i - 1], axes[i - 1], meshes[i], axes[i],
                                                      device=device)
        except InputError:
            for role, mesh, axis in zip(roles, meshes, axes):
                if axis is not None:
                    sample_one(mesh, axis, role, None)
            raise
    return axes


class Morph:
    """The shape transformation between two objects star-shaped around their axes.

    Both objects are sampled on one grid at construction; in-betweens are then cheap.

    Parameters
    ----------
    source_mesh, target_mesh : trimesh.Trimesh, (vertices, faces) or a mesh file path
    source_axis, target_axis : Axis, (m, 3) array, axis-file path, or None: fitted to the
        object (:func:`morph.fit_axis`) and turned to the other's (:func:`morph.match_axes`)
    grid : Grid or a tuple ``(sections, angles, cap_rings)`` of three whole numbers, default
        ``Grid(7, 16, 3)`` (the paper's 7 sections and 16 angles)
    anchor : "start" (default), "middle" or "end", the section whose point and frame are
        interpolated directly; the rest of the axis is rebuilt from it
    turn : "short" (default) or "long", the arc the anchor frame turns along
    device : Warp device name; None picks CUDA when available, else the CPU
    features : "auto" (default) adjusts each sampling to the sharp edges and conic points of
        a CAD-like object and leaves a scanned or sculpted one plain (its noise is no
        feature), True to every feature detected, False samples plainly, or a pair
        ``(Features, Features)`` for the source and the target; the two are then put in one
        common topology (:mod:`morph.topology`)
    correspond : "auto" (default) matches the two objects' features (rims by their order
        along the axes, edges by their order around them, tips by their nearest) and warps
        each sampling's lattice so that matched features lie on the same grid vertices,
        edges and rings in both (:mod:`morph.correspondence`); "none" samples each on the
        grid's own half-lines (the report's method); or a list of ``(source feature, target
        feature)`` pairs, feature numbers counting the chains of the Features each object is
        adjusted to first, then their conic points (with ``features="auto"``, those of
        ``morph.detect_features(mesh, mode="auto")``). :attr:`correspondence` says what was
        matched and placed. The warps place half-lines: where either object is sampled
        through the flow nothing is matched (its grid's vertices are the flow's), and pairs
        given are refused
    on_miss, hit : how half-lines that miss, or cross the surface several times, are
        treated (see :func:`morph.sample`); the default "auto" fills misses through the
        holes of an open mesh, and keeps the outermost crossing where an input that
        self-intersects or holds inner shells is met entering first
    through : "rays" (the report's sampling), "flow" (each object flowed to a star shape
        and its points carried back: legs and ears get half-lines of their own) or "auto"
        (default): the flow only for an object that plain rays do not see whole and that
        can be flowed (see :func:`morph.sample`); :attr:`reports` say which was used
    register : "auto" (default): where both objects are sampled through the flow, their tips
        (legs, ears, horns, tails: :func:`morph.registration.tips`) are matched and both grids
        spread again so that matched tips lie on the same grid vertices, and legs morph into
        legs (:mod:`morph.registration`; :attr:`registration` says what was matched); "none"
        keeps each object's own spread
    extrapolate : accept times outside [0, 1] (the equations extend beyond the two objects)
    normalize : move each object (and its axis) to the origin and scale it to a unit
        bounding-box diagonal before the morph, so that objects of any size and place morph
        into each other at one scale; the in-betweens are then in those coordinates, and
        :attr:`transforms` holds the two ``(4, 4)`` matrices applied
    attributes : carry each object's surface attributes through the morph
        (:mod:`morph.attributes`): its vertex colours, or its texture's colour (an OBJ's
        ``map_Kd`` image, a Trimesh's material image), and its texture coordinates at the
        sampled points; see :meth:`colors` and :attr:`uvs`

    Warnings
    --------
    SamplingWarning, for each object whose sampling misrepresents it (Hausdorff distance
    above :data:`morph.constants.FAITHFUL_HAUSDORFF` of its diagonal, less than
    :data:`morph.constants.FAITHFUL_REACHED` of its surface reached, or any flipped face):
    the morph is made, but parts of the object (legs, ears, handles) are missing from it.
    :attr:`reports` holds both samplings' reports.

    Raises
    ------
    InputError for bad meshes, axes, grid or options; SamplingError when an object is not
    star-shaped around its axis.
    """

    grid: Grid
    device: wp.Device
    #: The two samplings in their common topology (equal ``faces``).
    source: Sampling
    target: Sampling
    #: ``{"source": SamplingReport, "target": SamplingReport}`` of the two samplings.
    reports: dict[str, SamplingReport]
    #: ``{"source": (4, 4), "target": (4, 4)}``: the motion and scale each input was given
    #: before the morph (the identity without ``normalize``).
    transforms: dict[str, np.ndarray]
    #: How the two objects' flowed grids were registered by their tips
    #: (:class:`morph.registration.Registration`; None with ``register="none"``).
    registration: Registration | None

    def __init__(self, source_mesh: MeshLike, target_mesh: MeshLike, source_axis: AxisLike | None = None,
                 target_axis: AxisLike | None = None, grid: Grid | tuple[int, int, int] | None = None,
                 anchor: Literal["start", "middle", "end"] = "start", turn: Literal["short", "long"] = "short",
                 device: DeviceLike = None,
                 features: bool | str | tuple[Features | None, Features | None] = "auto",
                 on_miss: Literal["raise", "fill", "auto"] = "auto", hit: Literal["first", "last", "auto"] = "auto",
                 extrapolate: bool = False, normalize: bool = False, attributes: bool = False,
                 correspond: str | list[tuple[int, int]] = "auto",
                 through: Literal["rays", "flow", "auto"] = "auto", register: Literal["auto", "none"] = "auto") -> None:
        self.grid = as_grid(grid)
        ensure_morph_fits(self.grid, 2)
        if through not in THROUGH:
            raise InputError(f"through must be 'rays', 'flow' or 'auto', got {through!r}")
        self.through = through
        register = as_register(register)
        correspond = as_correspond(correspond)
        if turn not in TURNS:
            raise InputError(f"turn must be 'short' or 'long', got {turn!r}")
        anchor_section(anchor, self.grid.sections)
        self.anchor, self.turn = anchor, turn
        self.on_miss, self.hit, self.extrapolate = on_miss, hit, extrapolate
        self.device = resolve(device)
        source_features, target_features = _feature_pair(features)
        self.transforms = {}
        self.attributes = bool(attributes)
        textures = (texture_of(source_mesh), texture_of(target_mesh)) if attributes else (None, None)
        source_mesh, source_axis, self.transforms["source"] = prepared(source_mesh, source_axis, "source", normalize)
        target_mesh, target_axis, self.transforms["target"] = prepared(target_mesh, target_axis, "target", normalize)
        source_axis, target_axis = fitted_axes([source_mesh, target_mesh], [source_axis, target_axis],
                                               ["source", "target"], self._sample,
                                               self.device)
        #: The features matched between the two objects (None with ``correspond="none"``, or
        #: where either is sampled through the flow: see :func:`matched_through_rays`).
        self.correspondence = None
        warps = {"source": None, "target": None}
        if correspond != "none" and matched_through_rays([source_mesh, target_mesh], [source_axis, target_axis],
                                                         self.grid, through, correspond, self.device, hit):
            source_features, target_features = (features_of(mesh, f) for mesh, f in
                                                ((source_mesh, source_features), (target_mesh, target_features)))
            with timed("matching features"):
                self.correspondence = match_features(source_mesh, source_axis, source_features, target_mesh,
                                                     target_axis, target_features, self.grid, correspond, self.device)
            warps = self.correspondence.warps
        source = self._sample(source_mesh, source_axis, "source", source_features, warps["source"])
        target = self._sample(target_mesh, target_axis, "target", target_features, warps["target"])
        #: How the two flowed grids were registered by their tips (None with ``register="none"``).
        self.registration = None
        if register == "auto":
            with timed("registering tips"):
                (source, target), self.registration = register_all([source, target])
        with timed("sampling reports"):
            self.reports = {"source": source.report, "target": target.report}
        for role, sampling in (("source", source), ("target", target)):
            _warn_if_unfaithful(role, sampling)
        with timed("common topology", faces=len(source.faces)) as step:
            self.source, self.target = common_topology(source, target)
            step["common_faces"] = len(self.source.faces)
        if attributes:
            with timed("surface attributes"):
                self._attributes = carried_pair(source, target, textures)

    def _sample(self, mesh, axis, role, features, warp=None):
        """Sample one object; errors are prefixed with its role ("source" or "target")."""
        return sampled(mesh, axis, role, self.grid, self.device, features, self.on_miss, self.hit, warp,
                       self.through)

    #: The names of the two objects, as keys of :attr:`reports` and :attr:`transforms`.
    roles = ("source", "target")

    @property
    def samplings(self) -> list[Sampling]:
        """``[source, target]``: the samplings in key order, as :attr:`morph.Sequence.samplings`."""
        return [self.source, self.target]

    @property
    def faces(self) -> np.ndarray:
        """``(F, 3) int64`` triangles shared by every in-between."""
        return self.source.faces

    def axis_at(self, t: Times) -> tuple[np.ndarray, np.ndarray]:
        """The in-between axis at time t: ``(points (n, 3), frames (n, 3, 3))``; for a sequence
        of T times, ``(T, n, 3)`` and ``(T, n, 3, 3)``."""
        times = check_times(t, self.extrapolate)
        points, frames = interpolate_axis(
            self.source.axis_points, self.source.axis_frames, self.target.axis_points, self.target.axis_frames,
            times, self.anchor, self.turn,
        )
        return (points[0], frames[0]) if np.ndim(t) == 0 else (points, frames)

    def vertices(self, t: Times, out: np.ndarray | None = None) -> np.ndarray:
        """In-between vertices: ``(V, 3) float64`` for a scalar t, ``(T, V, 3)`` for T times.

        A batch of times is one kernel launch. ``out``, a float64 C-contiguous array of the
        result's shape, is written in place and returned (to reuse one buffer over many
        batches). Raises InputError for times outside [0, 1] or an ``out`` that does not fit.
        """
        times = check_times(t, self.extrapolate)
        count = len(self.source.vertices)
        if out is None:
            # The (T, V, 3) float64 result, twice while it comes back from the device.
            ensure_fits(2 * len(times) * count * 24, f"{len(times)} in-betweens",
                        "ask for fewer times per call (the command line writes long sequences in chunks)")
        elif np.ndim(t) == 0 and isinstance(out, np.ndarray):
            out = out[None]  # always a view, so the caller's array is the one written
        points, frames = self.axis_at(times)
        with timed("interpolation", times=len(times), vertices=count, device=self.device):
            result = interpolate_vertices(
                points, frames, self.source.attachment, self.source.local, self.target.local, times, self.device,
                out=out,
            )
        return result[0] if np.ndim(t) == 0 else result

    def _carried(self):
        if not self.attributes:
            raise InputError("this morph carries no surface attributes: make it with attributes=True (--attributes)")
        return self._attributes

    def colors(self, t: Times) -> np.ndarray:
        """In-between vertex colours: ``(V, 4) float64`` RGBA in [0, 1] for a scalar t,
        ``(T, V, 4)`` for T times; the two objects' colours (:class:`morph.attributes.SurfaceAttributes`)
        blended linearly in time. An object with neither vertex colours nor a texture is
        :data:`morph.attributes.GREY`. Raises InputError for a morph made without
        ``attributes=True`` or times outside [0, 1]."""
        source, target = self._carried()
        times = check_times(t, self.extrapolate)
        result = interpolated(source.colors, target.colors, times)
        return result[0] if np.ndim(t) == 0 else result

    @property
    def uvs(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The two objects' texture coordinates at their sampling vertices: ``(source, target)``,
        each ``(V, 2) float64`` or None for an object without UVs. Raises InputError for a
        morph made without ``attributes=True``."""
        source, target = self._carried()
        return source.uvs, target.uvs

    def at(self, t: float) -> trimesh.Trimesh:
        """The in-between at a scalar time t as a ``trimesh.Trimesh``."""
        if np.ndim(t) != 0:
            raise InputError("Morph.at takes one time; use Morph.vertices for a batch")
        return trimesh.Trimesh(self.vertices(t), np.array(self.faces), process=False)

    def __repr__(self) -> str:
        g = self.grid
        return (f"Morph(grid=Grid({g.sections}, {g.angles}, {g.cap_rings}), V={g.vertex_count}, "
                f"anchor={self.anchor!r}, turn={self.turn!r}, device={str(self.device)!r})")
