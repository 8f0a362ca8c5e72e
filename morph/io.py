"""Reading meshes from files or objects, writing in-between meshes."""

import codecs
import io
import math
import os
import re
import weakref

import numpy as np
import trimesh
from trimesh.visual import ColorVisuals, TextureVisuals

from .constants import DEGENERATE_AREA, VERTEX_MERGE
from .errors import InputError

#: File formats the command line writes in-between meshes in.
EXPORT_FORMATS = ("ply", "obj", "glb", "stl", "off")


def load_mesh(source):
    """A ``trimesh.Trimesh`` from a mesh object, ``(vertices, faces)`` or a file path.

    Files are read as they are (trimesh with ``process=False``: OBJ, PLY, STL, GLB/GLTF,
    OFF, ...) and cleaned here; a scene's meshes are joined, each moved by its node's
    transform. Quads and polygons are split into triangles (fans).

    Cleaning, on a copy (the caller's mesh is never modified):

    - vertices at exactly the same position (``constants.VERTEX_MERGE``) become one, so a
      surface that a file splits along its texture seams, or per triangle, is one surface;
    - vertices that no face uses are dropped (they would count in the mesh's size, its
      fitted axis and its fidelity, and have no row in the flow's system);
    - degenerate triangles (a repeated corner after merging, or an area of at most
      ``constants.DEGENERATE_AREA`` times the diagonal squared) are dropped, and
      ``metadata["morph_dropped_faces"]`` counts them;
    - a triangle listed twice on the same corners stays once, and two wound opposite ways
      (a sheet doubled back, which adds nothing to what the surface encloses) both go;
      ``metadata["morph_dropped_doubled"]`` counts these among the dropped.

    All of it is relative to the mesh's size, so any scale float64 holds loads unchanged.
    The copy is plain geometry; what the input had per corner stays in its metadata,
    aligned with its faces: ``"morph_corner_uv"`` ``(F, 3, 2) float64`` texture
    coordinates (NaN for the corners of a part that has none) and ``"morph_corner_color"``
    ``(F, 3, 4) uint8`` vertex colours (where every part has them). A Trimesh that needs
    no cleaning is returned itself, visuals and all.

    Raises InputError for a missing, unreadable or unknown-format file, an empty mesh,
    non-finite vertices (named by index, and by line in an OBJ file), face indices out
    of range, or a mesh with no triangle left.
    """
    if isinstance(source, trimesh.Trimesh):
        known = _checked.get(source, default=_UNCHECKED)  # a mesh unchanged since it was checked is reused
        if known is not _UNCHECKED:
            return source if known is None else known
        name = source.metadata.get("file_name", "mesh")
        _check_arrays(source.vertices, source.faces, name)
        cleaned = _cleaned(source.vertices, source.faces, name, _corners(source), source.metadata, source,
                           unreferenced=True)
        _remember(source, cleaned)
    elif isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        vertices, faces, corners = _read(path)
        _check_arrays(vertices, faces, path, lambda index: _vertex_in_file(path, index))
        metadata = {"file_name": os.path.basename(path), "file_path": os.path.abspath(path)}
        cleaned = _cleaned(vertices, faces, path, corners, metadata, unreferenced=True)
    elif isinstance(source, (tuple, list)) and len(source) == 2:
        vertices, faces = np.asarray(source[0]), _triangulated(source[1])
        _check_arrays(vertices, faces, "mesh")
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        cleaned = _cleaned(mesh.vertices, mesh.faces, "mesh", {}, {}, mesh, unreferenced=True)
    else:
        raise InputError(f"a mesh must be a trimesh.Trimesh, (vertices, faces) or a file path, got {type(source).__name__}")
    if isinstance(cleaned, trimesh.Trimesh) and cleaned is not source:
        _remember(cleaned, cleaned)  # so that passing the result on checks nothing twice
    return cleaned


class MeshMemo:
    """Values kept for ``trimesh.Trimesh`` objects while each lives unchanged: by the mesh's
    identity (and a ``key``), checked against trimesh's hash of its arrays (so a mesh
    changed in place since gets nothing), and dropped when the mesh is collected. A value
    must not refer to its mesh, or the mesh would live for ever."""

    def __init__(self):
        self._entries = {}  # (id of the mesh, key) -> (weak reference to it, its hash then, value)

    def get(self, mesh, key=None, default=None):
        """The value kept for ``mesh`` and ``key``; ``default`` where there is none, or the
        mesh changed since."""
        known = self._entries.get((id(mesh), key))
        if known is not None and known[0]() is mesh and known[1] == hash(mesh):
            return known[2]
        return default

    def put(self, mesh, value, key=None):
        """Keep ``value`` for ``mesh`` and ``key``; returns it."""
        entry = (id(mesh), key)
        if entry not in self._entries:
            weakref.finalize(mesh, self._entries.pop, entry, None)
        self._entries[entry] = (weakref.ref(mesh), hash(mesh), value)
        return value

    def __contains__(self, entry):
        """Whether an entry ``(id of a mesh, key)`` is kept."""
        return entry in self._entries


#: Meshes already checked: the cleaned mesh of each, None where it is the mesh itself
#: (holding the mesh here would keep it alive for ever).
_checked = MeshMemo()
_UNCHECKED = object()


def _remember(mesh, cleaned):
    _checked.put(mesh, None if cleaned is mesh else cleaned)


def _triangulated(faces):
    """``(F, 3) int64`` from triangles, ``(F, k)`` polygons or a list of index lists (fans).
    Raises InputError for indices that are not whole numbers (they would be truncated)."""
    try:
        given = np.asarray(faces)
    except (TypeError, ValueError):
        given = None  # ragged
    if given is not None and given.dtype.kind == "f" and given.size:
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~(np.mod(given.ravel(), 1.0) == 0.0))
        if len(bad):
            raise InputError(f"face indices must be whole numbers, got {float(given.ravel()[bad[0]])!r}")
    try:
        arr = np.asarray(faces, dtype=np.int64)
    except (TypeError, ValueError):
        arr = None  # ragged: a list of polygons of different sizes
    if arr is not None and arr.ndim == 2 and arr.shape[1] >= 3:
        polygons = arr
        fans = [np.stack([polygons[:, 0], polygons[:, i], polygons[:, i + 1]], axis=1) for i in range(1, arr.shape[1] - 1)]
        return np.stack(fans, axis=1).reshape(-1, 3) if fans else np.zeros((0, 3), np.int64)
    if arr is not None and arr.size == 0:
        return np.zeros((0, 3), np.int64)
    tris = []
    for polygon in faces:
        polygon = list(polygon)
        if len(polygon) < 3:
            raise InputError(f"a face needs at least 3 corners, got {polygon}")
        tris += [[polygon[0], polygon[i], polygon[i + 1]] for i in range(1, len(polygon) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def _cleaned(vertices, faces, name, corners, metadata, unchanged=None, unreferenced=False):
    """Merge coincident vertices, drop degenerate triangles and, where ``unreferenced``,
    the vertices no triangle uses: a new plain Trimesh, or ``unchanged`` where there was
    nothing to do.

    vertices : (V, 3) float, finite
    faces : (F, 3) int, in range
    corners : metadata key -> (F, 3, ...) array of per-corner data, kept aligned with faces
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    used = np.zeros(len(vertices), bool)
    used[faces] = True
    # Scaling by a power of two is exact, so the tests below are the same at any size and
    # neither overflow nor underflow.
    exponent = np.frexp(np.abs(vertices).max())[1]
    scaled = np.ldexp(vertices, -exponent)
    corner_points = scaled[faces]
    diagonal = float(np.linalg.norm(np.ptp(scaled[used], axis=0))) or 1.0
    merged_vertices, merged_faces = _merged(vertices, faces, VERTEX_MERGE * diagonal * 2.0**exponent)
    changed = merged_faces is not faces
    vertices, faces = merged_vertices, merged_faces
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    doubled_area = np.linalg.norm(np.cross(corner_points[:, 1] - corner_points[:, 0],
                                           corner_points[:, 2] - corner_points[:, 0]), axis=1)
    bad = repeated | (0.5 * doubled_area <= DEGENERATE_AREA * diagonal**2)
    doubled = _doubled(faces, bad)
    bad |= doubled
    if bad.all():
        why = _why_flat(np.ldexp(scaled[used], exponent))  # the input's own vertices: the scaling is exact
        raise InputError(f"{name}: every triangle is degenerate (zero area) or doubled; {why}")
    if not changed and not bad.any() and unchanged is not None and (used.all() or not unreferenced):
        if unchanged.is_winding_consistent or not unchanged.is_watertight:
            return unchanged
        return _rewound(trimesh.Trimesh(unchanged.vertices.copy(), unchanged.faces.copy(), process=False,
                                        metadata={**{k: v for k, v in metadata.items() if not k.startswith("morph_")},
                                                  **{k: np.array(v) for k, v in corners.items()}}))
    keep = ~bad
    faces = faces[keep]
    if unreferenced:
        used = np.zeros(len(vertices), bool)
        used[faces] = True
        if not used.all():
            vertices, faces = vertices[used], (np.cumsum(used) - 1)[faces]
    meta = {k: v for k, v in metadata.items() if not k.startswith("morph_") and k != "_ply_raw"}
    meta.update({key: value[keep] for key, value in corners.items()})
    if bad.any():
        meta["morph_dropped_faces"] = int(bad.sum())
    if doubled.any():
        meta["morph_dropped_doubled"] = int(doubled.sum())
    return _rewound(trimesh.Trimesh(vertices, faces, process=False, metadata=meta))


def _doubled(faces, bad):
    """``(F,) bool``: of the triangles not ``bad``, those that repeat another's three corners.
    Two faces on the same corners wound opposite ways are a sheet folded back on itself (a
    fin of no volume, which no solid has and no flow can round): both go. Faces wound the
    same way are one face listed twice: one of them stays."""
    good = np.flatnonzero(~bad)
    out = np.zeros(len(faces), dtype=bool)
    if not len(good):
        return out
    tri = faces[good]
    key = np.sort(tri, axis=1)
    # the winding's sign: +1 where the corners are an even turn of their sorted order
    sign = np.where((tri[:, 0] == key[:, 0]) & (tri[:, 1] == key[:, 1])
                    | (tri[:, 1] == key[:, 0]) & (tri[:, 2] == key[:, 1])
                    | (tri[:, 2] == key[:, 0]) & (tri[:, 0] == key[:, 1]), 1, -1)
    count = int(faces.max()) + 1
    if count < 1 << 21:  # one int64 per face: far faster to sort than rows
        key = (key[:, 0] * count + key[:, 1]) * count + key[:, 2]
    _, group, counts = np.unique(key, axis=0 if key.ndim == 2 else None, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    if counts.max() == 1:
        return out
    balance = np.bincount(group, weights=sign, minlength=len(counts))
    # of each repeated group, the first face (in file order) wound as most of the group is stays
    candidates = np.flatnonzero((counts[group] > 1) & (sign == np.sign(balance[group])))
    _, first = np.unique(group[candidates], return_index=True)
    keep = counts[group] == 1
    keep[candidates[first]] = True
    out[good] = ~keep
    return out


def _rewound(mesh):
    """``mesh`` with its faces wound consistently, where that is unambiguous: a closed
    manifold surface (every edge shared by two faces) whose faces disagree is rewound to
    agree with each part's first face, then turned outward; the count of faces turned is
    kept in ``metadata["morph_rewound_faces"]``, the per-corner data turned with them.
    Elsewhere (an open or non-manifold surface) the faces stay as they are, and the
    sampling report says "inconsistent winding"."""
    if mesh.is_winding_consistent or not mesh.is_watertight:
        return mesh
    before = mesh.faces.copy()
    trimesh.repair.fix_winding(mesh)
    if mesh.is_winding_consistent and mesh.volume < 0.0:
        mesh.invert()
    turned = np.any(mesh.faces != before, axis=1)
    for key, value in mesh.metadata.items():
        if key.startswith("morph_corner_"):
            value[turned] = value[turned][:, ::-1]
            # a turned face lists the same corners in the other order
    mesh.metadata["morph_rewound_faces"] = int(turned.sum())
    return mesh


def _why_flat(points):
    """What to say of a mesh whose every triangle is degenerate or doubled: where its (used)
    vertices ``points (V, 3)`` lie within a millionth of their distance from the origin of
    each other, the likely cause (single-precision coordinates far out round them together,
    as a float32 PLY or STL of a part placed far from its origin does)."""
    far = float(np.abs(points).max())
    span = float(np.linalg.norm(np.ptp(points, axis=0)))
    if not span <= 1e-6 * far:  # a span that overflows to inf is far from that too
        return "nothing to sample"
    where = "at one point" if span == 0.0 else f"within {span:.3g} of each other"
    return (f"all its vertices lie {where}, {far:.3g} from the origin: coordinates of too little precision for "
            "that distance (a float32 file of a part placed far from its origin?) round them together; store "
            "them relative to a nearby origin, or in double precision")


def _merged(vertices, faces, tolerance=0.0):
    """``(vertices, faces)`` with each position once, in the order the positions first
    appear; the inputs themselves where no position repeats. Positions merge where they
    are equal (``-0.0`` and ``0.0`` included) or, with a ``tolerance`` (a length), where
    they round to the same multiple of it."""
    key = vertices + 0.0  # turns -0.0 into 0.0
    if tolerance > 0.0:
        key = np.round(key / tolerance)
    rows = np.ascontiguousarray(key).view(np.dtype((np.void, key.itemsize * 3))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    if len(first) == len(vertices):
        return vertices, faces
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[first[order]], rank[inverse.reshape(-1)][faces]


def _corners(mesh):
    """Per-corner data of a Trimesh, ``{metadata key: (F, 3, ...) array}``: from its visuals
    where it has them, else from metadata an earlier load left aligned with its faces."""
    faces = mesh.faces
    visual = mesh.visual
    corners = {}
    if isinstance(visual, TextureVisuals) and visual.uv is not None and len(visual.uv) == len(mesh.vertices):
        corners["morph_corner_uv"] = np.asarray(visual.uv, dtype=np.float64)[:, :2][faces]
    elif isinstance(visual, ColorVisuals) and visual.kind == "vertex":
        corners["morph_corner_color"] = np.asarray(visual.vertex_colors, dtype=np.uint8)[faces]
    for key, shape in (("morph_corner_uv", (3, 2)), ("morph_corner_color", (3, 4))):
        known = mesh.metadata.get(key)
        if key not in corners and isinstance(known, np.ndarray) and known.shape == (len(faces), *shape):
            corners[key] = known
    return corners


#: Formats read from their bytes (:func:`_as_read`); the text ones are decoded first.
BYTE_FORMATS = ("obj", "off", "ply", "stl")
TEXT_FORMATS = ("obj", "off")


def _as_read(path, ext):
    """The file's bytes as trimesh's readers take them: without a UTF-8 byte-order mark, and
    for the text formats decoded as UTF-8, or as Latin-1 where that fails (a comment in
    another encoding: every byte is a Latin-1 character, and numbers and keywords are
    ASCII in both), then given back as UTF-8."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8):]
    if ext in TEXT_FORMATS:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            data = data.decode("latin-1").encode("utf-8")
    return io.BytesIO(data)


#: A token 0 (``0``, ``0/1``, ``0//2``) after a blank: OBJ counts vertices from 1, and trimesh
#: reads a face's 0 as the first vertex, shifting the others.
_ZERO_TOKEN = re.compile(rb"[ \t]0(?:/[^\s]*)?(?=\s|$)")


def _zero_based_line(data):
    """The line number of the first face of OBJ bytes ``data`` naming vertex 0, or None: the
    zero tokens are found at C speed, then each one's line is told a face or not (a vertex
    ``v 0 1 0`` is none)."""
    for found in _ZERO_TOKEN.finditer(data):
        start = data.rfind(b"\n", 0, found.start()) + 1
        words = data[start:found.start()].split()
        if words and words[0] == b"f":
            return data.count(b"\n", 0, start) + 1
    return None


def _read(path):
    """``(vertices, faces, corners)`` of a file's meshes as stored, joined in the order of
    their scene nodes' names; corners as :func:`_corners` gives them.

    Raises InputError for a missing file, a folder, an unknown format, a file trimesh cannot
    read, one with no triangles, or an OBJ file whose faces count vertices from 0."""
    if not os.path.exists(path):
        raise InputError(f"mesh file not found: {path}")
    if os.path.isdir(path):
        raise InputError(f"mesh path is a folder, not a file: {path}")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in trimesh.available_formats():
        raise InputError(f"unknown mesh format '.{ext}' for {path}: use OBJ, PLY, STL, GLB or OFF")
    # Materials are not needed, and reading their textures would take most of the time;
    # the glTF reader drops the UVs too where told to skip them.
    options = {"skip_materials": True} if ext in ("obj", "ply") else {}
    try:
        if ext in BYTE_FORMATS:
            data = _as_read(path, ext)
            line = _zero_based_line(data.getvalue()) if ext == "obj" else None
            if line is not None:
                raise InputError(f"mesh file {path} line {line}: a face names vertex 0, but OBJ counts vertices from 1 "
                                 "(a 0-based exporter wrote it?): add 1 to every face index")
            scene = trimesh.load_scene(file_obj=data, file_type=ext, process=False, **options)
        else:  # glTF may name buffers beside it: read from the path
            scene = trimesh.load_scene(path, process=False, **options)
    except OSError as exc:
        raise InputError(f"cannot read mesh file {path}: {exc.strerror or exc}") from None
    except InputError:
        raise
    except Exception as exc:  # trimesh raises many types for malformed files
        raise InputError(f"cannot read mesh file {path}: {exc}") from None
    parts = []
    for node in sorted(scene.graph.nodes_geometry):
        matrix, key = scene.graph[node]
        part = scene.geometry[key]
        if not isinstance(part, trimesh.Trimesh) or len(part.faces) == 0:
            continue
        vertices, faces, corners = np.asarray(part.vertices, dtype=np.float64), part.faces, _corners(part)
        if not np.array_equal(matrix, np.eye(4)):
            vertices = vertices @ matrix[:3, :3].T + matrix[:3, 3]
            if np.linalg.det(matrix[:3, :3]) < 0:  # a mirror: keep the faces counter-clockwise
                faces, corners = faces[:, ::-1], {k: v[:, ::-1] for k, v in corners.items()}
        parts.append((vertices, faces, corners))
    if not parts:
        raise InputError(f"mesh file {path} holds no triangles")
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + offset for p, offset in zip(parts, offsets)])
    corners = {}
    if any("morph_corner_uv" in p[2] for p in parts):
        corners["morph_corner_uv"] = np.concatenate(
            [p[2].get("morph_corner_uv", np.full((len(p[1]), 3, 2), np.nan)) for p in parts])
    if all("morph_corner_color" in p[2] for p in parts):
        corners["morph_corner_color"] = np.concatenate([p[2]["morph_corner_color"] for p in parts])
    return vertices, faces, corners


def _vertex_in_file(path, index):
    """Words naming vertex ``index`` of a file's mesh that is not finite: for an OBJ file the
    first ``v`` line that is not (OBJ's 1-based number and the line), else the index."""
    if path.lower().endswith(".obj"):
        count = 0
        with open(path, "rb") as lines:
            for number, line in enumerate(lines, 1):
                fields = line.split()
                if not fields or fields[0] != b"v":
                    continue
                count += 1
                try:
                    if not all(math.isfinite(float(x)) for x in fields[1:4]):
                        return f"vertex {count} (line {number})"
                except ValueError:
                    return f"vertex {count} (line {number})"
    return f"vertex {index}"


def _check_arrays(vertices, faces, name, describe=lambda index: f"vertex {index}"):
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InputError(f"{name}: vertices must be a non-empty (N, 3) array, got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(f"{name}: faces must be a non-empty (F, 3) array of triangles, got shape {faces.shape}")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))[0])
        raise InputError(f"{name}: {describe(bad)} is not finite; remove or repair it")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{name}: face indices must lie in [0, {len(vertices) - 1}], found {faces.min()}..{faces.max()}")


#: The farthest a mesh's vertices may lie from its bounding box's centre for its float32
#: searches: their squared distances stay finite (float32 ends at 3.4e38).
SEARCHED_REACH = 1e18


def ensure_searchable(mesh, name="mesh"):
    """InputError for a mesh too large for its float32 searches (:data:`SEARCHED_REACH`),
    saying how to scale it; its message starts with ``name`` (None: the caller prefixes it)."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        reach = float(np.abs(vertices - 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))).max())
    if not reach <= SEARCHED_REACH:
        raise InputError(f"{'' if name is None else name + ': '}its vertices lie up to {reach:.3g} from its centre, "
                         f"beyond the {SEARCHED_REACH:g} "
                         "its searches reach: scale it down (normalize=True, --normalize, moves it to the origin "
                         "at a unit diagonal)")


def write_mesh(mesh, path):
    """Write a mesh atomically: to a temporary name beside ``path``, then renamed into place."""
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in EXPORT_FORMATS:
        raise InputError(f"unknown output format '.{ext}': use one of {', '.join(EXPORT_FORMATS)}")
    tmp = f"{path}.part"
    try:
        mesh.export(tmp, file_type=ext)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
