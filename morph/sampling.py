"""Half-line sampling of a mesh around its axis (paper, section 3.1)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from . import constants, diagnosis
from .axis import Axis, as_axis
from .search import SurfaceBVH, hits_to_numpy, ray_plane_distance

if TYPE_CHECKING:
    from .adjustment import Adjustment
    from .features import Features
    from .flow import FlowInfo
    from .lattice_warp import LatticeWarp
    from .report import SamplingReport
from .device import ensure_fits
from .edges import unique_edges
from .errors import InputError, SamplingError
from .frames import rotation_minimizing_frames
from .grid import SHEET_NAMES, Grid, as_grid
from .io import ensure_searchable, load_mesh
from .log import timed
from .types import AxisLike, DeviceLike, MeshLike


def half_lines(points, frames, grid, vertex=None, warp=None):
    """Origins and unit directions ``(K, 3) float64`` of the half-lines of grid vertices
    ``vertex (K,)`` (default: every vertex, in grid order).

    The same construction the sampling kernel runs: cylinder ring i starts at ``γ_i`` with
    direction ``cos θ_j e2 + sin θ_j e3``; cap rings start at an extremity with
    ``cos α o + sin α (cos θ_j e2 + sin θ_j e3)``, ``o = -e1`` at the start, ``+e1`` at the
    end, and α the ring's polar angle (0 at the pole). A lattice ``warp``
    (:class:`morph.lattice_warp.LatticeWarp`) gives each vertex its own θ and α, and tilts
    a cylinder vertex's half-line to ``cos α e1 + sin α (cos θ e2 + sin θ e3)``.
    """
    vertex = np.arange(grid.vertex_count) if vertex is None else np.asarray(vertex, dtype=np.int64)
    ring, section = grid.vertex_ring[vertex], grid.attachment[vertex]
    theta, alpha = grid.half_line_angles
    j = grid.vertex_angle[vertex]
    frame = frames[section]
    k = grid.cap_rings
    start, end = ring < k, ring >= k + grid.sections
    level = np.where(start, k - ring, np.clip(ring - k - grid.sections + 1, 0, k + 1))  # 1..k, k+1 at a pole
    (cos_t, sin_t), (cos_a, sin_a) = ((np.cos(theta)[j], np.sin(theta)[j]), (np.cos(alpha)[level], np.sin(alpha)[level]))
    if warp is not None:
        (cos_t, sin_t), (cos_a, sin_a) = ((c[vertex], s[vertex]) for c, s in warp.cos_sin())
    radial = cos_t[:, None] * frame[:, :, 1] + sin_t[:, None] * frame[:, :, 2]
    outward = np.where(start[:, None], -frame[:, :, 0], frame[:, :, 0])
    cap = cos_a[:, None] * outward + sin_a[:, None] * radial
    side = radial if warp is None else cos_a[:, None] * frame[:, :, 0] + sin_a[:, None] * radial  # tilted
    directions = np.where((start | end)[:, None], cap, side)
    return points[section], directions


@dataclass
class Sampling:
    """One object sampled on a grid: the sampled mesh and how each vertex hangs on the axis.

    Attributes
    ----------
    vertices : (V, 3) float64, the sampling vertices (first hit of each half-line)
    faces : (F, 3) int64, triangles, counter-clockwise seen from outside (read-only where it
        is the grid's own net, shared by every sampling on the grid)
    local : (V, 3) float64, ``R_f^T (p - γ_f)``, coordinates in the attached frame
    attachment : (V,) int64, the section f each vertex is attached to (read-only, the grid's)
    face_index : (V,) int64, the input triangle each half-line hit
    barycentric : (V, 3) float64, the hit's weights on that triangle's corners
    distance : (V,) float64, distance from the half-line's origin to its vertex
    axis_points : (n, 3) float64, the sections γ_i
    axis_frames : (n, 3, 3) float64, the frames R_i, tangent in column 0
    grid : Grid
    axis : Axis, the axis before resampling
    diagonals : (Q,) int8 per grid quad: 0 none, 1 ``(r,j)–(r+1,j+1)``, 2 ``(r,j+1)–(r+1,j)``
    moved : (V,) bool, vertices moved onto a feature by adjustment
    features : Features or None, what the sampling was adjusted to
    adjustment : Adjustment or None, what adjustment did and could not do (conflicts)
    filled : (V,) bool, missed half-lines whose vertices were interpolated (``on_miss="fill"``)
    mesh : trimesh.Trimesh, the input that was sampled
    through : "rays" (the half-lines met the input itself) or "flow" (they met the input
        flowed to a star shape, and each point was carried back: :mod:`morph.flow`)
    flow : FlowInfo or None, the flow's steps and time (``through="flow"``)
    flow_refused : why ``through="auto"`` kept the rays of an object they do not see whole
        ("" where it did not have to choose)
    hit : "first", "last" or "auto", which crossing each half-line kept (see :func:`sample`)
    report : SamplingReport, see :func:`morph.report.sampling_report`
    warp : LatticeWarp or None, how the half-lines' angles and rings were moved so that
        features matched with another object's lie on grid vertices (:mod:`morph.correspondence`)
    flow_lattice : the flowed object and cartograms a sampling through the flow was spread
        with (:class:`morph.flow.FlowLattice`; None through rays), so that
        :mod:`morph.registration` spreads it again without flowing it again
    registered : whether the grid's vertices were moved over the flowed object so that its
        tips lie on the grid vertices of another object's matched tips (:mod:`morph.registration`)
    """

    vertices: np.ndarray
    faces: np.ndarray
    local: np.ndarray
    attachment: np.ndarray
    face_index: np.ndarray
    barycentric: np.ndarray
    distance: np.ndarray
    axis_points: np.ndarray
    axis_frames: np.ndarray
    grid: Grid
    axis: Axis = field(repr=False)
    diagonals: np.ndarray | None = None
    moved: np.ndarray | None = None
    features: Features | None = field(default=None, repr=False)
    adjustment: Adjustment | None = field(default=None, repr=False)
    filled: np.ndarray | None = None
    mesh: trimesh.Trimesh | None = field(default=None, repr=False)
    hit: str = "first"
    warp: LatticeWarp | None = field(default=None, repr=False)
    through: str = "rays"
    flow: FlowInfo | None = None
    flow_refused: str = ""
    flow_lattice: object = field(default=None, repr=False, compare=False)
    registered: bool = False

    def __post_init__(self):
        if self.diagonals is None:
            self.diagonals = np.zeros(self.grid.quad_count, dtype=np.int8)
        if self.moved is None:
            self.moved = np.zeros(len(self.vertices), dtype=bool)
        if self.filled is None:
            self.filled = np.zeros(len(self.vertices), dtype=bool)

    @property
    def report(self) -> SamplingReport:
        """A :class:`morph.SamplingReport` of this sampling: misses, multi-hit half-lines,
        degenerate and flipped faces, fidelity, reached area (computed on first use)."""
        cached = self.__dict__.get("_report")
        if cached is None:
            from .report import sampling_report

            cached = self.__dict__["_report"] = sampling_report(self)
        return cached

    def to_trimesh(self) -> trimesh.Trimesh:
        """The sampled mesh as a ``trimesh.Trimesh`` (vertices kept in grid order)."""
        return trimesh.Trimesh(self.vertices.copy(), np.array(self.faces), process=False)


def local_coordinates(vertices, attachment, points, frames):
    """``l = R_f^T (p - γ_f)`` for every vertex: ``(V, 3) float64``."""
    return np.einsum("vji,vj->vi", frames[attachment], vertices - points[attachment])


ON_MISS = ("raise", "fill", "auto")
HITS = ("first", "last", "auto")
THROUGH = ("rays", "flow", "auto")


def sample(mesh: MeshLike, axis: AxisLike | None = None, grid: Grid | None = None, device: DeviceLike = None,
           bvh: SurfaceBVH | None = None, features: Features | bool | str | None = None, on_miss: str = "raise",
           hit: str = "first", method: str = "auto", warp: LatticeWarp | None = None,
           through: str = "auto") -> Sampling:
    """Sample ``mesh`` with the half-lines of ``grid`` around ``axis``.

    Every half-line of the three sheets is cast at once, in Warp kernels, one thread per
    half-line (on the CPU, one per four), by one search of the mesh
    (:mod:`morph.search`); the triangle it finds, the hit is recomputed on in float64, with
    its local coordinates.

    Parameters
    ----------
    mesh : trimesh.Trimesh, (vertices, faces) or a mesh file path
    axis : Axis, (m, 3) array, axis file path, or None for :func:`morph.default_axis`
    grid : Grid or (sections, angles, cap_rings), default ``Grid(7, 16, 3)``
    device : Warp device name, default CUDA when available, else CPU
    bvh : morph.search.SurfaceBVH of this mesh, to reuse its searches across samplings
    features : None (plain sampling), True (adjust to every feature
        :func:`morph.detect_features` finds), "auto" (only to those of a CAD-like object:
        long, consistently sharp chains and their corners; a scanned or sculpted object gets
        none and its plain sampling: ``detect_features(mesh, mode="auto")``), or a
        :class:`morph.Features` of this mesh: vertices whose zones a sharp edge crosses move
        onto it, vertices whose zones hold a conic point onto that, and diagonals are added
        (paper, section 3.2; :mod:`morph.adjustment`); moves that would add flipped or
        degenerate faces or self-intersections are undone (``Sampling.adjustment.undone``)
    on_miss : "raise" (default) raises SamplingError when half-lines miss the surface;
        "fill" places each missed vertex on its own half-line at a distance interpolated
        (harmonically) from its grid neighbours that hit, marks it in ``filled`` and counts
        it in the report; "auto" fills where the mesh is open (the misses go through its
        holes) and raises on a closed one (there they mean the axis leaves the object)
    hit : "first" (default) keeps each half-line's first crossing of the surface, "last"
        its last (where the object is not star-shaped around the axis, "last" reaches the
        outer surface); "auto" the first, except on a closed mesh where the first crossing
        enters the surface (an input that self-intersects or holds inner shells): there the
        last
    method : "auto" (default), "bvh" or "wide": the search (:data:`morph.search.METHODS`):
        Warp's BVH, or the wide tree made for the CPU; "auto" takes the wide tree on the
        CPU and the BVH on a GPU. Both give the same points.
    through : "rays" casts the half-lines against the input (the report's method); "flow"
        casts them against the input flowed until it is star-shaped around the axis, with
        the grid spread towards equal area, and carries each point back onto the input
        (:mod:`morph.flow`: legs, ears and horns get half-lines of their own); "auto"
        (default) flows only where plain rays cross the surface more than once and the
        object can be flowed (one part of genus 0; holes are closed for the flow), and
        otherwise keeps the rays, saying why in ``Sampling.flow_refused``. ``hit`` and
        ``on_miss`` apply to rays; ``features`` to both (through the flow, located in the
        grid through the flow's map: :class:`morph.flow.FlowMap`).
    warp : a :class:`morph.lattice_warp.LatticeWarp` of ``grid``: the sections placed along the
        axis and each half-line's angle and polar angle as it says (None: the grid's own)

    Raises
    ------
    InputError
        for a malformed mesh or axis, or an unknown ``method``.
    SamplingError
        when half-lines miss the surface, or start outside a closed mesh: the message says
        how many and where (sheet, ring, angle); with ``through="flow"``, when the object
        cannot be flowed or the flow does not make it star-shaped in its step budget.
    """
    if through not in THROUGH:
        raise InputError(f"through must be 'rays', 'flow' or 'auto', got {through!r}")
    if on_miss not in ON_MISS:
        raise InputError(f"on_miss must be 'raise', 'fill' or 'auto', got {on_miss!r}")
    if hit not in HITS:
        raise InputError(f"hit must be 'first', 'last' or 'auto', got {hit!r}")
    mesh = load_mesh(mesh)
    ensure_searchable(mesh)
    grid = as_grid(grid)
    # A sampling and its report peak at about 1 KiB per half-line (measured: 0.9 to 1.0 KiB).
    ensure_fits(grid.vertex_count * 1024, f"sampling on a grid of {grid.vertex_count} half-lines",
                "use a coarser grid")
    bvh, search, axis, points, frames = _half_lines(mesh, axis, grid, device, bvh, method, warp)
    if through == "flow":
        return _through_flow(mesh, axis, points, frames, grid, bvh, features)
    with timed("casting the half-lines", search=search.name, device=bvh.device.alias, half_lines=grid.vertex_count,
               faces=len(mesh.faces)):
        hits = hits_to_numpy(search.hits(points, frames, grid, last=hit == "last", warp=warp))
        cast = {key: hits[key].copy() for key in ("face", "distance")} if through == "auto" else None
        if hit == "auto":
            _last_where_entering(mesh, search, hits, points, frames, grid, warp)
    refused = None
    if through == "auto" and warp is None:
        # Decided before the rays' own checks: an object the half-lines cross more than once
        # is sampled through the flow, whatever its rays' crossings and misses would say.
        features = _resolved(mesh, features)
        refused = _flow_refusal(mesh, search, cast, hit == "last", points, frames, grid)
        if refused is None:
            try:
                return _through_flow(mesh, axis, points, frames, grid, bvh, features)
            except SamplingError as error:  # the rays' sampling stands, with its report's figures
                reason = str(error).split("; ")[0]  # its advice is to do what is done here: rays
                refused = f"the half-lines cross the surface more than once, and {reason}"
    _raise_on_outside(mesh, bvh, hits, points, grid, hit)
    missed = hits["face"] < 0
    if on_miss == "auto":
        on_miss = "fill" if diagnosis.boundary_edges(mesh) else "raise"
    if on_miss == "raise":
        _raise_on_misses(mesh, missed, grid)
    elif np.any(missed):
        _fill_misses(hits, missed, points, frames, grid, warp)
    plain = Sampling(
        vertices=hits["vertices"],
        faces=grid.faces,  # read-only arrays shared with the grid, not copied per sampling
        local=hits["local"],
        attachment=grid.attachment,
        face_index=hits["face"],
        barycentric=hits["barycentric"],
        distance=hits["distance"],
        axis_points=points,
        axis_frames=frames,
        grid=grid,
        axis=axis,
        filled=missed,
        mesh=mesh,
        hit=hit,
        warp=warp,
    )
    if refused is not None:
        plain.flow_refused = refused
    if features is None or features is False:
        return plain
    with timed("feature adjustment", half_lines=grid.vertex_count):
        return adjusted(plain, mesh, features, bvh)


def _resolved(mesh, features):
    """``features`` with True and "auto" detected on ``mesh`` (once: the choice of the flow and
    the adjustment read the same); None and False are left as they are.

    Raises InputError for anything else than those or a :class:`morph.Features`."""
    from .features import Features, detect_features

    if features is None or features is False or isinstance(features, Features):
        return features
    if features is True:
        return detect_features(mesh)
    if isinstance(features, str) and features == "auto":
        return detect_features(mesh, mode="auto")
    what = repr(features) if isinstance(features, str) else type(features).__name__
    raise InputError(f"features must be None, True, 'auto' or a morph.Features, got {what}")


def would_flow(mesh: MeshLike, axis: AxisLike | None, grid: Grid, device: DeviceLike = None, hit: str = "first") -> bool:
    """Whether ``sample(mesh, axis, grid, through="auto", hit=hit)`` samples through the flow:
    some of the grid's own half-lines cross the surface more than once and the object can
    be flowed. A lattice warp places half-lines, so a sampling given one keeps the rays:
    :class:`morph.Morph` asks this first, and matches features only between objects that
    keep theirs."""
    mesh, grid = load_mesh(mesh), as_grid(grid)
    _, search, _, points, frames = _half_lines(mesh, axis, grid, device)
    cast = hits_to_numpy(search.hits(points, frames, grid, last=hit == "last"))
    return _flow_refusal(mesh, search, cast, hit == "last", points, frames, grid) is None


def _half_lines(mesh, axis, grid, device=None, bvh=None, method="auto", warp=None):
    """``(bvh, search, axis, points (n, 3), frames (n, 3, 3))``: the mesh's SurfaceBVH (made
    or shared where None) and its search ``method``, the axis (its default where None) and
    its sections and frames (placed by ``warp`` where given), as a sampling casts them."""
    bvh = SurfaceBVH.of(mesh, device) if bvh is None else bvh
    axis = default_axis(mesh, bvh) if axis is None else as_axis(axis)
    points = axis.resample(grid.sections) if warp is None else warp.section_points(axis)
    return bvh, bvh.search(method), axis, points, rotation_minimizing_frames(points, axis.up)


def _flow_refusal(mesh, search, cast, last, points, frames, grid):
    """``through="auto"``: None where the object is to be flowed (some half-line crosses its
    surface more than once and it can be flowed), else why not (``""``: star-shaped).
    ``cast`` holds the faces and distances of the half-lines' first crossings (their last
    where ``last``)."""
    from .flow import obstacle

    if not np.any(_crossing_again(mesh, search, cast, last, points, frames, grid)):
        return ""
    why = obstacle(mesh)
    return f"the half-lines cross the surface more than once, but it cannot be flowed: {why}" if why else None


def _crossing_again(mesh, search, cast, last, points, frames, grid):
    """``(V,) bool``: half-lines whose first and last crossings of the surface differ, by one
    more pass of the same search for the other end. A half-line through an edge shared by
    two triangles meets both at one distance: that is one crossing, not two."""
    other = hits_to_numpy(search.hits(points, frames, grid, last=not last))
    first, final = (other, cast) if last else (cast, other)
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    met = (first["face"] >= 0) & (final["face"] >= 0)
    return met & (final["distance"] - first["distance"] > constants.CROSSING_GAP * diagonal)


def _through_flow(mesh, axis, points, frames, grid, bvh, features, lattice=None, lattice_points=None):
    """The sampling through the flow (:func:`morph.flow.sample_hits`), with its local
    coordinates around the input's own axis; with ``lattice`` and ``lattice_points``, the
    flow and spread of an earlier sampling spread again with the grid's vertices moved."""
    from .flow import sample_hits

    what = "sampling through the flow" if lattice is None else "spreading the grid again over the flowed object"
    with timed(what, half_lines=grid.vertex_count, faces=len(mesh.faces)) as step:
        face, weights, info, flow_map, kept = sample_hits(mesh, axis, grid, bvh.device, bvh=bvh, lattice=lattice,
                                                          points=lattice_points)
        step["steps"] = info.steps
    vertices = np.einsum("kc,kcd->kd", weights, np.asarray(mesh.vertices, dtype=np.float64)[mesh.faces[face]])
    local = local_coordinates(vertices, grid.attachment, points, frames)
    flowed = Sampling(vertices=vertices, faces=grid.faces, local=local, attachment=grid.attachment, face_index=face,
                      barycentric=weights, distance=np.linalg.norm(vertices - points[grid.attachment], axis=1),
                      axis_points=points, axis_frames=frames, grid=grid, axis=axis, mesh=mesh, through="flow",
                      flow=info, flow_lattice=kept, registered=lattice_points is not None)
    # The plain sampling is split its own way first, so that adjustment's guard judges the
    # adjusted faces against the faces the plain sampling has.
    flowed = _unflipped(flowed)
    if features is not None and features is not False:
        with timed("feature adjustment", half_lines=grid.vertex_count):
            flowed = _unflipped(adjusted(flowed, mesh, features, bvh, flow_map))
    return flowed


def spread_again(sampling, lattice_points):
    """``sampling`` (through the flow) spread again over its flowed object with the grid's
    vertices at ``lattice_points = (u (V,), v (V,))`` of its equal-area lattice (ring r at
    u = r + 1, angle j at v = j) instead of their own, adjusted to the same features; the
    flow and its cartograms are those it was made with (:attr:`Sampling.flow_lattice`).

    Raises InputError for a sampling through rays, or points of another count than the
    grid's vertices."""
    if sampling.flow_lattice is None:
        raise InputError("only a sampling through the flow can be spread again (through=\"flow\")")
    u, v = (np.asarray(x, dtype=np.float64) for x in lattice_points)
    if u.shape != (sampling.grid.vertex_count,) or v.shape != u.shape:
        raise InputError(f"lattice points must be two arrays of {sampling.grid.vertex_count} values (one per grid "
                         f"vertex), got shapes {u.shape} and {v.shape}")
    return _through_flow(sampling.mesh, sampling.axis, sampling.axis_points, sampling.axis_frames, sampling.grid,
                         SurfaceBVH.of(sampling.mesh), sampling.features, sampling.flow_lattice, (u, v))


def _unflipped(sampling):
    """A sampling through the flow with its quads folded across their usual diagonal split
    the other way (:func:`morph.flow.unflipping_diagonals`; the quads adjustment split keep
    their split)."""
    from .flow import unflipping_diagonals

    split = sampling.diagonals
    diagonals = unflipping_diagonals(sampling.mesh, sampling.vertices, sampling.face_index, sampling.grid, split)
    if np.array_equal(diagonals, split):
        return sampling
    return replace(sampling, diagonals=diagonals, faces=sampling.grid.triangulate(diagonals))


def adjusted(plain, mesh, features, bvh, flow_map=None):
    """``plain`` with its vertices moved onto ``features`` and diagonals added.

    ``features`` is True (every detected sharp edge and conic point), "auto" (those of a
    CAD-like object, none on a scanned or sculpted one: :func:`morph.detect_features` with
    ``mode="auto"``) or a :class:`morph.Features` of ``mesh``. Moves that would add flipped
    or degenerate faces or self-intersections are undone (:func:`morph.adjustment.adjust`);
    quads are split as ``Adjustment.split`` says. With no feature at all, the plain
    sampling itself, with an empty Adjustment.
    """
    from .adjustment import Adjustment, adjust

    features = _resolved(mesh, features)
    if len(features.points) != len(mesh.vertices):
        raise InputError(f"features index {len(features.points)} points but the mesh has {len(mesh.vertices)} vertices: "
                         "detect them on the same mesh")
    if not len(features.chains) and not len(features.conic_points):
        # Nothing to adjust to (an organic object under "auto"): the plain sampling, reported.
        return replace(plain, features=features, adjustment=Adjustment.none(plain.grid, plain.diagonals))
    vertices, face_index, barycentric, report = adjust(plain, features, bvh, bvh.device, flow_map=flow_map)
    local = plain.local.copy()  # only the moved vertices have new local coordinates
    moved = report.moved
    local[moved] = local_coordinates(vertices[moved], plain.attachment[moved], plain.axis_points, plain.axis_frames)
    return replace(
        plain,
        vertices=vertices,
        faces=plain.grid.triangulate(report.split),
        local=local,
        face_index=face_index,
        barycentric=barycentric,
        diagonals=report.split,
        moved=report.moved,
        features=features,
        adjustment=report,
    )


def _ranges(values):
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    values = np.sort(values)
    breaks = np.flatnonzero(np.diff(values) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(values) - 1]])
    return ", ".join(str(values[a]) if a == b else f"{values[a]}-{values[b]}" for a, b in zip(starts, ends))


def _describe(vertices, grid, limit=6):
    """Where half-lines are, grouped by sheet and ring: ``"end cap pole; end cap ring 3 angles 0-15"``."""
    rows = grid.locate(vertices)
    groups = []
    for sheet, ring in dict.fromkeys(map(tuple, rows[:, :2])):
        angles = rows[(rows[:, 0] == sheet) & (rows[:, 1] == ring), 2]
        if sheet != 1 and ring == grid.cap_rings + 1:
            groups.append(f"{SHEET_NAMES[sheet]} pole")
        else:
            groups.append(f"{SHEET_NAMES[sheet]} ring {ring} angle{'s' if len(angles) > 1 else ''} {_ranges(angles)}")
    more = f"; and {len(groups) - limit} more rings" if len(groups) > limit else ""
    return "; ".join(groups[:limit]) + more, rows


def _fill_misses(hits, missed, points, frames, grid, warp=None):
    """Missed vertices on their own half-lines, at distances that are harmonic in the grid
    (each the mean of its neighbours'), solved in one sparse system; in place.

    Raises SamplingError when a group of missed half-lines touches no hit at all.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    edges = unique_edges(grid.faces)[0]
    count = grid.vertex_count
    adjacency = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    adjacency = (adjacency + adjacency.T).tocsr()
    laplacian = sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency
    m, k = np.flatnonzero(missed), np.flatnonzero(~missed)
    if len(k) == 0:
        raise SamplingError(f"all {count} half-lines missed the surface: the axis is not inside the object", misses=grid.locate(m))
    block = laplacian[m][:, m].tocsc()
    rhs = -laplacian[m][:, k] @ hits["distance"][k]
    isolated = np.asarray(np.abs(laplacian[m][:, k]).sum(axis=1)).ravel() == 0
    distance = spla.spsolve(block, rhs) if block.shape[0] > 1 else rhs / block.diagonal()
    distance = np.atleast_1d(distance)
    if np.any(~np.isfinite(distance)) or _unreachable(block, isolated):
        raise SamplingError(f"{len(m)} half-lines missed and some groups of them have no neighbour that hit: "
                            "nothing to interpolate from; move the axis inside the object", misses=grid.locate(m))
    origins, directions = half_lines(points, frames, grid, warp=warp)
    hits["distance"][m] = distance
    hits["vertices"][m] = origins[m] + distance[:, None] * directions[m]
    hits["local"][m] = local_coordinates(hits["vertices"][m], grid.attachment[m], points, frames)
    hits["barycentric"][m] = 0.0


def _unreachable(block, isolated):
    """Whether some connected group of missed vertices has no vertex next to a hit."""
    import scipy.sparse.csgraph as csgraph

    _, labels = csgraph.connected_components(block != 0, directed=False)
    touching = np.zeros(labels.max() + 1, dtype=bool)
    touching[labels[~isolated]] = True
    return not np.all(touching)


def _raise_on_misses(mesh, missed, grid):
    if not np.any(missed):
        return
    where, rows = _describe(np.flatnonzero(missed), grid)
    raise SamplingError(
        f"{int(missed.sum())} of {grid.vertex_count} half-lines missed the surface ({where}): "
        f"{diagnosis.miss_advice(mesh)}",
        misses=rows,
    )


def _last_where_entering(mesh, search, hits, points, frames, grid, warp=None):
    """``hit="auto"``: on a closed mesh, the half-lines whose first crossing enters the
    surface take their last crossing instead (in place); elsewhere the first is kept."""
    if not diagnosis.is_closed(mesh):
        return
    entering = (hits["face"] >= 0) & (hits["facing"] * (np.sign(mesh.volume) or 1.0) < 0.0)
    if not np.any(entering):
        return
    outermost = hits_to_numpy(search.hits(points, frames, grid, last=True, warp=warp))
    for name, values in hits.items():
        values[entering] = outermost[name][entering]


def starting_outside(hits, volume):
    """``(V,) bool``: the half-lines of ``hits`` (:func:`morph.search.hits_to_numpy`) that
    start outside a closed, consistently wound surface of signed ``volume``: they miss it,
    or first meet it entering (from inside, every first crossing leaves it)."""
    outward = np.sign(volume) or 1.0
    return (hits["face"] < 0) | (hits["facing"] * outward < 0.0)


def _raise_on_outside(mesh, bvh, hits, points, grid, hit):
    """On a closed, consistently wound mesh every half-line from inside meets the surface
    leaving it: a miss, or a crossing entering it, means its origin is outside, or (where
    the origin is inside by its winding number) that the input self-intersects or holds
    inner shells."""
    if not diagnosis.is_closed(mesh):
        return
    outside = starting_outside(hits, mesh.volume)
    if not np.any(outside):
        return
    sections = np.unique(grid.attachment[outside])
    where, rows = _describe(np.flatnonzero(outside), grid)
    inner, advice = diagnosis.outside_advice(bvh, mesh, points[sections], hit)
    if inner:
        raise SamplingError(f"{int(outside.sum())} of {grid.vertex_count} half-lines start inside the object but "
                            f"meet its surface entering it ({where}): {advice}", misses=rows)
    raise SamplingError(
        f"the axis leaves the object: sections {_ranges(sections)} of 0-{grid.sections - 1} lie outside it "
        f"({int(outside.sum())} of {grid.vertex_count} half-lines miss the surface or start outside: {where}); "
        f"{advice}",
        misses=rows,
    )


def default_axis(mesh: MeshLike, bvh: SurfaceBVH | None = None) -> Axis:
    """A straight axis along the mesh's principal direction through its centroid.

    The centroid is the volume centroid of a closed mesh, else the area-weighted centroid
    of the surface; the direction is the principal eigenvector of the area-weighted
    covariance of the triangles' centroids (sign: largest component positive). From the
    centroid, rays along both directions meet the surface at distances d- and d+; the axis
    runs from ``c - 0.6 d- u`` to ``c + 0.6 d+ u`` so both extremities stay inside.

    Raises InputError when the centroid is not inside the mesh (a ray misses, or, on a
    closed mesh, the centroid's winding number says it lies outside): such objects need an
    axis fitted (:func:`morph.fit_axis`) or drawn by hand. Inner shells and
    self-intersections do not fool the test, as the facing of the first surface met would.
    """
    mesh = load_mesh(mesh)
    bvh = SurfaceBVH.of(mesh) if bvh is None else bvh
    area = mesh.area_faces
    if mesh.is_volume:
        center = np.asarray(mesh.center_mass, dtype=np.float64)
    else:
        center = (mesh.triangles_center * area[:, None]).sum(axis=0) / area.sum()
    spread = mesh.triangles_center - center
    cov = (spread * area[:, None]).T @ spread
    u = np.linalg.eigh(cov)[1][:, -1]
    u = u * np.sign(u[np.argmax(np.abs(u))])
    origins = np.stack([center, center])
    directions = np.stack([u, -u])
    face = bvh.cast(origins, directions)
    outside = np.any(face < 0) or (diagnosis.is_closed(mesh) and not diagnosis.inside(bvh, mesh, center)[0])
    if outside:
        raise InputError("cannot place a default axis: the centroid is outside the mesh"
                         + (diagnosis.genus_advice(mesh) or f"; give an axis ({diagnosis.WRITE_AXIS})"))
    dist = ray_plane_distance(origins, directions, bvh.vertices[bvh.faces[face]])
    reach = constants.DEFAULT_AXIS_REACH
    return Axis([center - reach * dist[1] * u, center + reach * dist[0] * u])
