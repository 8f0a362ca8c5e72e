"""What a sampling could and could not represent: the report behind ``Sampling.report`` and
``morph info``."""

import dataclasses
from dataclasses import dataclass

import numpy as np

from .search import SurfaceBVH, ray_plane_distance
from .edges import unique_edges
from .metrics import Fidelity, fidelity, surface_samples

#: Area samples used to estimate the share of the surface the sampling reaches.
AREA_SAMPLES = 20000
#: A sampled face whose normal is this close (in cosine) to perpendicular to the direction
#: from the axis is edge-on, not flipped.
EDGE_ON = 1e-9


@dataclass(frozen=True)
class SamplingReport:
    """Counts over one sampling's V half-lines and F faces.

    Attributes
    ----------
    half_lines : V
    misses : half-lines that met no surface (filled, with ``on_miss="fill"``)
    multi_hits : half-lines that cross the surface more than once: there the object is not
        star-shaped around the axis, and part of it is hidden from rays (a sampling through
        the flow is made because of them, and is not blind there)
    degenerate_faces : sampled triangles of (nearly) zero area
    flipped_faces : sampled triangles facing the axis (wound inside out); through the flow,
        facing against the input's surface where their corners lie
    fidelity : Fidelity to the input (Hausdorff, mean, RMS over its diagonal); through the
        flow of an open input, to the input with its holes closed as the flow closes them
        (:func:`morph.flow.filled_holes`): the sampled surface spans them, as no surface on
        the input can
    reached_area : share of the input's surface area seen first from the axis; through the
        flow, within :data:`REACHED_DISTANCE` of the sampled surface
    conflicts : vertices two features claimed (adjusted samplings)
    input_faces_dropped : degenerate input triangles dropped when the mesh was read
    input_faces_doubled : of those, triangles that repeated another's corners
        (:func:`morph.io.load_mesh`)
    input_parts : connected parts of the input
    input_boundary_edges : edges of the input with one face (an open surface has some)
    undone_moves : feature moves adjustment undid, as they would have flipped, flattened or
        crossed faces (adjusted samplings)
    features : how ``features="auto"`` decided (:meth:`morph.features.Selection.summary`),
        "" where it did not decide
    input_rewound_faces : input faces turned when it was read, to agree with their
        neighbours (a closed surface wound inconsistently, :func:`morph.io.load_mesh`)
    input_winding_consistent : whether the input's faces agree in winding (False where it
        is open or non-manifold and could not be rewound unambiguously)
    self_intersections : pairs of sampled triangles sharing no vertex that cross (float64,
        :func:`crossing_pairs`)
    crossing_faces : up to :data:`NAMED_CROSSINGS` of those pairs, ``((face, face), ...)``
    through : "rays" or "flow", how the sampling was made (:func:`morph.sample`)
    flow_steps, flow_seconds : the flow's steps and time (through the flow)
    flow_refused : why ``through="auto"`` kept the rays of an object they do not see whole
    flow_collapsed : share of the input's area in thin parts the flow collapsed (few or no
        half-lines reach them: a tail; :func:`morph.flow.collapsed_faces`)
    flow_exponent : the power of the input's density the grid was spread to equal (1:
        equal area; :func:`morph.flow.spread_grid`)
    flow_holes : holes of an open input closed for the flow (and for ``fidelity``)
    flow_parts_left, flow_share_left : separate small parts of the input left out of the flow
        and their share of its area (:data:`morph.flow.FLOW_PARTS_LEFT`; counted as not reached)
    input_self_intersections : pairs of the input's own triangles sharing no vertex that
        cross, counted where the sampling has crossing pairs, or flipped faces through the flow
        (0 otherwise): a sampling that follows an input crossing itself crosses where it does
    flipped_at_input_crossings, self_intersections_at_input_crossings : of the flipped faces,
        and of the crossing pairs (both triangles), those that lie where the input crosses
        itself (:meth:`InputCrossings.near`): no grid mends them, a repaired input does
    input_crossings_box : ``(x0, y0, z0, x1, y1, z1)``, the box of the input's crossing
        triangles, as shares of the input's bounding box along x, y and z (0 at its lower
        side, 1 at its upper; the same after a move or a scaling); ``()`` where there are none
    flow_layout_rounds : rounds of the flowed lattice's area-balanced layout, where the flow
        shrank thin parts beyond what the cartograms spread (:mod:`morph.layout`); 0: none
    """

    half_lines: int
    misses: int
    multi_hits: int
    degenerate_faces: int
    flipped_faces: int
    fidelity: Fidelity
    reached_area: float
    conflicts: int
    input_faces_dropped: int
    input_parts: int
    input_boundary_edges: int
    undone_moves: int = 0
    features: str = ""
    input_rewound_faces: int = 0
    input_winding_consistent: bool = True
    self_intersections: int = 0
    crossing_faces: tuple = ()
    through: str = "rays"
    flow_steps: int = 0
    flow_seconds: float = 0.0
    flow_refused: str = ""
    flow_collapsed: float = 0.0
    flow_exponent: float = 1.0
    flow_holes: int = 0
    input_faces_doubled: int = 0
    flow_parts_left: int = 0
    flow_share_left: float = 0.0
    flow_layout_rounds: int = 0
    input_self_intersections: int = 0
    flipped_at_input_crossings: int = 0
    self_intersections_at_input_crossings: int = 0
    input_crossings_box: tuple = ()

    @property
    def problems(self):
        """One short phrase per kind of problem found (empty when the sampling is clean)."""
        found = []
        multi_hits = self.multi_hits if self.through == "rays" else 0
        for count, what in ((self.misses, "missed half-lines"), (multi_hits, "multi-hit half-lines"),
                            (self.degenerate_faces, "degenerate faces"), (self.flipped_faces, "flipped faces"),
                            (self.conflicts, "feature conflicts")):
            if count:
                found.append(f"{count} {what}")
        if self.self_intersections:
            named = ", ".join(f"{a}-{b}" for a, b in self.crossing_faces)
            more = ", ..." if self.self_intersections > len(self.crossing_faces) else ""
            own = (f"; the input itself has {self.input_self_intersections}, and "
                   f"{self.self_intersections_at_input_crossings} lie where it crosses"
                   if self.input_self_intersections else "")
            found.append(f"{self.self_intersections} self-intersecting triangle pairs (faces {named}{more}{own})")
        if not self.input_winding_consistent:
            found.append("inconsistent winding (an open or non-manifold input, not rewound)")
        if self.reached_area < 0.999:
            found.append(f"{1 - self.reached_area:.1%} of the surface not reached")
        return found

    def to_dict(self):
        """The report as plain JSON-ready values (the manifest of ``morph run`` records it)."""
        values = dataclasses.asdict(self)
        values["problems"] = self.problems
        return values

    def _through_row(self):
        if self.through == "flow":
            lost = f"; thin parts holding {self.flow_collapsed:.1%} of the surface collapsed" if self.flow_collapsed else ""
            spread = f", grid spread to density^{self.flow_exponent:g}" if self.flow_exponent != 1.0 else ""
            if self.flow_layout_rounds:
                spread = f", lattice laid out for area in {self.flow_layout_rounds} rounds" + spread
            if self.flow_parts_left:
                parts = "part" if self.flow_parts_left == 1 else "parts"
                lost += (f"; {self.flow_parts_left} separate {parts} holding {self.flow_share_left:.1%} of the "
                         "surface left out")
            return f"flow ({self.flow_steps} steps, {self.flow_seconds:.2f} s{spread}{lost})"
        return "rays" + (f" ({self.flow_refused})" if self.flow_refused else "")

    def _closed_holes(self):
        if not self.flow_holes:
            return ""
        return f" (to the input, its {self.flow_holes} hole{'s' if self.flow_holes > 1 else ''} closed)"

    def rows(self):
        """``(label, value)`` rows for a table."""
        fid = self.fidelity
        return [
            ("half-lines", str(self.half_lines)),
            ("sampled through", self._through_row()),
            ("misses", str(self.misses)),
            ("multi-hit half-lines", str(self.multi_hits)),
            ("degenerate faces", str(self.degenerate_faces)),
            ("flipped faces", str(self.flipped_faces)
             + (f" ({self.flipped_at_input_crossings} where the input crosses itself)"
                if self.input_self_intersections else "")),
            ("self-intersecting triangle pairs", str(self.self_intersections)
             + (f" (the input itself: {self.input_self_intersections}; "
                f"{self.self_intersections_at_input_crossings} where it crosses)"
                if self.input_self_intersections else "")),
            ("feature conflicts", str(self.conflicts)),
            ("feature moves undone", str(self.undone_moves)),
            *([("features", self.features)] if self.features else []),
            ("surface reached", f"{self.reached_area:.1%}"),
            ("fidelity (/ diagonal)", f"Hausdorff {fid.hausdorff:.3g}, mean {fid.mean:.3g}, RMS {fid.rms:.3g}"
                                      + self._closed_holes()),
            ("input", f"{self.input_parts} part(s), {self.input_boundary_edges} boundary edges, "
                      + (f"{self.input_faces_dropped} degenerate or doubled faces dropped ({self.input_faces_doubled} "
                         "doubled)" if self.input_faces_doubled else f"{self.input_faces_dropped} degenerate faces dropped")
                      + f", {self.input_rewound_faces} faces rewound"
                      + ("" if self.input_winding_consistent else ", inconsistent winding")),
        ]


def face_problems(vertices, faces, axis_points, attachment, tol=1e-12, diagonal=None):
    """``(degenerate (F,) bool, flipped (F,) bool)`` of a sampled mesh: triangles of area below
    ``tol`` times the squared diagonal (of ``vertices``' bounding box, or ``diagonal`` where
    given, so that a few faces of a large mesh are tested without reading all its
    vertices), and triangles whose normal points towards the axis point their first vertex
    hangs on. A triangle seen edge-on from that point (the cosine between its normal and the
    direction to it within :data:`EDGE_ON` of zero) is not flipped: rounding, not the
    sampling, would decide its side."""
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) if diagonal is None else float(diagonal)
    area = 0.5 * np.linalg.norm(normal, axis=1)
    degenerate = area <= tol * diag**2
    outward = tri.mean(axis=1) - axis_points[attachment[faces[:, 0]]]
    size = 2.0 * area * np.linalg.norm(outward, axis=1)
    flipped = ~degenerate & (np.einsum("fd,fd->f", normal, outward) < -EDGE_ON * size)
    return degenerate, flipped


def reached_share(mesh, axis_points, count=AREA_SAMPLES, seed=0, device=None):
    """Share of ``mesh``'s area seen first from the axis: seeded area samples whose ray from
    their closest axis point meets the surface first at them."""
    from .parameters import closest_on_polyline

    bvh = SurfaceBVH.of(mesh, device)
    points = surface_samples(mesh, count, seed)
    foot = closest_on_polyline(points, axis_points, bvh.device)
    ray = points - foot
    dist = np.linalg.norm(ray, axis=1)
    direction = ray / np.maximum(dist, 1e-300)[:, None]
    face = bvh.cast(foot, direction)
    first = np.full(count, np.inf)
    ok = face >= 0
    first[ok] = ray_plane_distance(foot[ok], direction[ok], bvh.vertices[bvh.faces[face[ok]]])
    return float(np.mean(first >= dist - 1e-7 * bvh.diagonal))


def sampling_report(sampling):
    """The :class:`SamplingReport` of a sampling made by :func:`morph.sample`."""
    mesh = sampling.mesh
    grid = sampling.grid
    bvh = SurfaceBVH.of(mesh)
    crossings = bvh.crossings(sampling.axis_points, sampling.axis_frames, grid)
    degenerate, flipped = face_problems(sampling.vertices, sampling.faces, sampling.axis_points, sampling.attachment)
    flowed = getattr(sampling, "through", "rays") == "flow"
    if flowed:
        flipped = ~degenerate & against_input(sampling)
    _, edge_uses = unique_edges(mesh.faces)
    pairs = crossing_pairs(sampling.vertices, sampling.faces, bvh.device)
    # The input's own crossings are looked for where the sampling crosses itself, or has
    # faces flipped against a flowed input (through rays, flipped faces are folds seen from
    # the axis, and a large input's test costs a quarter second per 100k faces).
    own = InputCrossings(mesh, bvh.device) if len(pairs) or (flowed and flipped.any()) else None
    near = np.zeros(len(flipped), dtype=bool)
    if own is not None:  # only the faces counted: flipped, or of a crossing pair
        asked = np.union1d(np.flatnonzero(flipped), pairs.ravel())
        near[asked] = own.near(sampling.vertices, sampling.faces[asked])
    return SamplingReport(
        half_lines=grid.vertex_count,
        misses=int(sampling.filled.sum()),
        multi_hits=int((crossings > 1).sum()),
        degenerate_faces=int(degenerate.sum()),
        flipped_faces=int(flipped.sum()),
        fidelity=sampling_fidelity(sampling),
        reached_area=(represented_share(mesh, sampling.vertices, sampling.faces) if flowed
                      else reached_share(mesh, sampling.axis_points)),
        conflicts=0 if sampling.adjustment is None else int(len(sampling.adjustment.conflicts)),
        input_faces_dropped=int(mesh.metadata.get("morph_dropped_faces", 0)),
        input_faces_doubled=int(mesh.metadata.get("morph_dropped_doubled", 0)),
        input_parts=int(mesh.body_count),
        input_boundary_edges=int((edge_uses == 1).sum()),
        undone_moves=0 if sampling.adjustment is None else int(len(sampling.adjustment.undone)),
        input_rewound_faces=int(mesh.metadata.get("morph_rewound_faces", 0)),
        input_winding_consistent=bool(mesh.is_winding_consistent),
        features=_selection_summary(sampling.features),
        self_intersections=len(pairs),
        crossing_faces=tuple((int(a), int(b)) for a, b in pairs[:NAMED_CROSSINGS]),
        input_self_intersections=0 if own is None else own.count,
        flipped_at_input_crossings=int((flipped & near).sum()),
        self_intersections_at_input_crossings=int(near[pairs].all(axis=1).sum()) if len(pairs) else 0,
        input_crossings_box=() if own is None or own.box is None else tuple(float(x) for x in own.box.ravel()),
        **_flow_fields(sampling),
    )


def sampling_fidelity(sampling):
    """The :class:`morph.metrics.Fidelity` of a sampling to its input, as its report takes it:
    through the flow, to an open input with its holes closed as the flow closes them."""
    flowed = getattr(sampling, "through", "rays") == "flow" and getattr(sampling.flow, "holes", 0)
    return fidelity(sampling, _closed(sampling.mesh) if flowed else sampling.mesh)


def _flow_fields(sampling):
    info = getattr(sampling, "flow", None)
    return {"through": getattr(sampling, "through", "rays"), "flow_steps": 0 if info is None else info.steps,
            "flow_seconds": 0.0 if info is None else round(info.seconds, 3),
            "flow_refused": getattr(sampling, "flow_refused", ""),
            "flow_collapsed": 0.0 if info is None else round(info.collapsed, 4),
            "flow_exponent": 1.0 if info is None else info.exponent,
            "flow_holes": 0 if info is None else info.holes,
            "flow_parts_left": 0 if info is None else info.parts_left,
            "flow_share_left": 0.0 if info is None else round(info.share_left, 4),
            "flow_layout_rounds": 0 if info is None else info.layout_rounds}


def _closed(mesh):
    """``mesh`` with its holes closed as the flow closes them (a fan from each hole's rim to
    its centre: :func:`morph.flow.prepared`)."""
    import trimesh

    from .flow import prepared

    surface = prepared(mesh)
    if surface.left is None:
        return trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    left = np.asarray(mesh.faces)[surface.left] + len(surface.vertices)  # the parts left out, as they are
    return trimesh.Trimesh(np.concatenate([surface.vertices, mesh.vertices]), np.concatenate([surface.faces, left]),
                           process=False)


#: A sampling through the flow reaches the part of its input within this share of the
#: input's diagonal of the sampled surface.
REACHED_DISTANCE = 0.005


def against_input(sampling):
    """``(F,) bool``: sampled triangles whose normal points against the input's outward
    normals at their corners (the sum of the unit normals of the input faces they lie on)."""
    return facing_against(sampling.mesh, sampling.vertices, sampling.faces, sampling.face_index)


def facing_against(mesh, vertices, faces, face_index):
    """:func:`against_input` of triangles ``faces (K, 3)`` of ``vertices (V, 3)``, each vertex
    on input face ``face_index (V,)`` of ``mesh``: ``(K,) bool``."""
    return faces_against(outward_normals(mesh), vertices[faces], face_index[faces])


def outward_normals(mesh):
    """``(F, 3)`` unit normals of ``mesh``'s faces, turned outward where it is closed."""
    outward = (np.sign(mesh.volume) or 1.0) if mesh.is_watertight else 1.0
    return np.asarray(mesh.face_normals) * outward


def faces_against(normals, triangles, beneath):
    """:func:`facing_against` of ``triangles (K, 3, 3)``, their corners on input faces
    ``beneath (K, 3)`` of outward unit normals ``normals`` (:func:`outward_normals`): ``(K,) bool``."""
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return np.einsum("fd,fd->f", normal, normals[beneath].sum(axis=1)) < 0.0


def represented_share(mesh, vertices, faces, count=AREA_SAMPLES, seed=0):
    """Share of ``mesh``'s area within :data:`REACHED_DISTANCE` of its diagonal of the sampled
    surface ``vertices (V, 3)``, ``faces (F, 3)``: seeded area samples' distances to it."""
    points = surface_samples(mesh, count, seed)
    sampled = SurfaceBVH(vertices, faces)
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    return float(np.mean(sampled.distances(points) <= REACHED_DISTANCE * diagonal))


#: Crossing pairs a report names (it counts them all).
NAMED_CROSSINGS = 4


def crossing_pairs(vertices, faces, device=None):
    """``(P, 2) int64`` pairs ``(i, j)``, i < j, of triangles ``faces (F, 3)`` over ``vertices
    (V, 3)`` that share no vertex and cross, in increasing order; tested exactly in float64
    (:mod:`kernels.sampled_crossings`) over candidates from a Warp BVH. Where one triangle
    crosses more than four others, only its first four partners are listed (the count of
    :func:`crossing_count` has them all)."""
    count, partner = _crossings(vertices, faces, device)
    rows = np.flatnonzero(count)
    listed = partner[rows]
    i = np.repeat(rows, (listed >= 0).sum(axis=1))
    j = listed[listed >= 0]
    return np.stack([i, j], axis=1).astype(np.int64).reshape(-1, 2)


def _crossings(vertices, faces, device):
    """Per triangle, ``(count (F,), first partners (F, 4))`` of :func:`crossing_pairs`."""
    import warp as wp

    from kernels import sampled_crossings

    from .device import BVH_QUERY_ITEMS, launch, launch_split

    tested = Crossings(vertices, faces, device)
    device, count = tested.device, len(faces)
    out_count = wp.zeros(count, dtype=wp.int32, device=device)
    partner = wp.zeros((count, sampled_crossings.PARTNERS), dtype=wp.int32, device=device)
    kernel = sampled_crossings.crossing_partners

    def launch_range(a, b):
        launch(kernel, b - a, [tested.mesh.id, tested.points, tested.exact, tested.triangles, tested.margin, a],
               [out_count, partner], device)

    launch_split(kernel, count, launch_range, device, items_per_unit=BVH_QUERY_ITEMS)
    return out_count.numpy().astype(np.int64), partner.numpy().astype(np.int64)


class Crossings:
    """The sampled mesh ``vertices (V, 3)``, ``faces (F, 3)`` made ready to ask how many of its
    triangles a few of its triangles, each with its corners moved, would cross
    (:meth:`of`), as :func:`crossing_pairs` tests them."""

    def __init__(self, vertices, faces, device=None):
        import warp as wp

        from .device import resolve

        self.device = resolve(device)
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        self.centre, diagonal = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
        self.margin = 1e-5 * diagonal  # far above float32 rounding of the boxes
        self.points = wp.array((vertices - self.centre).astype(np.float32), dtype=wp.vec3, device=self.device)
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.mesh = wp.Mesh(points=self.points, indices=wp.array(faces.ravel(), dtype=wp.int32, device=self.device))
        self.exact = wp.array(vertices, dtype=wp.vec3d, device=self.device)
        self.triangles = wp.array(faces, dtype=wp.vec3i, device=self.device)

    def refit(self, vertices):
        """The same faces over moved ``vertices (V, 3)`` (the tree refitted, not rebuilt; the
        centre and margin kept, as the boxes only propose candidates)."""
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.points.assign((vertices - self.centre).astype(np.float32))
        self.exact.assign(vertices)
        self.mesh.refit()

    def of(self, face, corners):
        """``(K,) int64``: how many triangles sharing no vertex with face ``face[k]`` cross the
        triangle of corners ``corners[k] (K, 3, 3)`` (that face, moved)."""
        import warp as wp

        from kernels import sampled_crossings

        from .device import BVH_QUERY_ITEMS, launch_items

        device = self.device
        count = wp.zeros(len(face), dtype=wp.int32, device=device)
        if len(face):
            inputs = [self.mesh.id, self.points, self.exact, self.triangles,
                      wp.array(np.ascontiguousarray(corners, dtype=np.float64), dtype=wp.vec3d, device=device),
                      wp.array(np.asarray(face, dtype=np.int32), dtype=wp.int32, device=device),
                      wp.vec3d(*self.centre), self.margin]
            launch_items(sampled_crossings.crossings_of, len(face), inputs, [count], device,
                         items_per_unit=BVH_QUERY_ITEMS)
        return count.numpy().astype(np.int64)


#: A sampled triangle lies where its input crosses itself when its centroid is within this
#: many of its longest edges of one of the input's crossing triangles: the sampling's
#: triangles there span the two crossing sheets.
CROSSING_REACH = 1.0


class InputCrossings:
    """Where an input mesh crosses itself: its pairs of crossing triangles (``count``, as
    :func:`crossing_count` counts them), the box of those triangles (``box``, ``(2, 3)``, as
    shares of the input's bounding box; None where there are none) and :meth:`near`, which
    sampled triangles lie there."""

    def __init__(self, mesh, device=None):
        vertices, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
        counts, partner = _crossings(vertices, faces, device)
        self.count = int(counts.sum())
        # Every triangle of a crossing pair (a row's partners beyond its first four lie beside
        # them, well within the distance :meth:`near` allows).
        crossing = np.union1d(np.flatnonzero(counts), partner[partner >= 0])
        self.bvh, self.box = None, None
        if len(crossing):
            self.bvh = SurfaceBVH(vertices, faces[crossing], device)
            corners = vertices[faces[crossing]].reshape(-1, 3)
            lo, hi = vertices.min(axis=0), vertices.max(axis=0)
            span = np.where(hi > lo, hi - lo, 1.0)
            self.box = (np.stack([corners.min(axis=0), corners.max(axis=0)]) - lo) / span

    def near(self, vertices, faces):
        """``(F,) bool``: the triangles ``faces`` over ``vertices (V, 3)`` (a sampling of the
        input) whose centroid lies within :data:`CROSSING_REACH` of their longest edges of one
        of the input's crossing triangles; all False where the input does not cross itself."""
        if self.bvh is None or not len(faces):
            return np.zeros(len(faces), dtype=bool)
        corners = np.asarray(vertices, dtype=np.float64)[faces]
        longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
        return self.bvh.distances(corners.mean(axis=1)) <= CROSSING_REACH * longest


def crossing_count(vertices, faces, device=None):
    """How many pairs of triangles of ``faces`` over ``vertices`` share no vertex and cross."""
    return int(_crossings(vertices, faces, device)[0].sum())


def _selection_summary(features):
    selection = getattr(features, "selection", None)
    return "" if selection is None else selection.summary()
