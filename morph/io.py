"""Reading meshes from files or objects, writing in-between meshes."""

import os
import weakref

import numpy as np
import trimesh

from .errors import InputError

#: File formats the command line writes in-between meshes in.
EXPORT_FORMATS = ("ply", "obj", "glb", "stl", "off")


def load_mesh(source):
    """A ``trimesh.Trimesh`` from a mesh object, ``(vertices, faces)`` or a file path.

    Files are read by trimesh (OBJ, PLY, STL, GLB/GLTF, OFF, ...); a scene is merged into
    one mesh. Quads and polygons are split into triangles (fans). Degenerate triangles
    (a repeated corner or zero area) are dropped from a copy (the caller's mesh is never
    modified), whose ``metadata["morph_dropped_faces"]`` counts them.

    Raises InputError for a missing, unreadable or unknown-format file, an empty mesh,
    non-finite vertices, face indices out of range, or a mesh with no triangle left.
    """
    if isinstance(source, trimesh.Trimesh):
        known = _checked.get(id(source))
        # trimesh hashes its arrays (xxhash): a mesh unchanged since it was checked is reused.
        if known is not None and known[0]() is source and known[1] == hash(source):
            return source if known[2] is None else known[2]
        mesh = source
    elif isinstance(source, (str, os.PathLike)):
        mesh = _read(os.fspath(source))
    elif isinstance(source, (tuple, list)) and len(source) == 2:
        vertices, faces = np.asarray(source[0]), _triangulated(source[1])
        _check_arrays(vertices, faces, "mesh")
        mesh = trimesh.Trimesh(vertices, faces, process=False)
    else:
        raise InputError(f"a mesh must be a trimesh.Trimesh, (vertices, faces) or a file path, got {type(source).__name__}")
    name = getattr(mesh, "metadata", {}).get("file_name", "mesh")
    _check_arrays(mesh.vertices, mesh.faces, name)
    cleaned = _cleaned(mesh, name)
    if isinstance(source, trimesh.Trimesh):
        if id(source) not in _checked:
            weakref.finalize(source, _checked.pop, id(source), None)
        # Holding the source itself here would keep it alive for ever: None stands for it.
        _checked[id(source)] = (weakref.ref(source), hash(source), None if cleaned is source else cleaned)
    return cleaned


#: Meshes already checked, by id: (a weak reference, the hash of their data then, the
#: cleaned mesh). An entry goes when its mesh does.
_checked = {}


def _triangulated(faces):
    """``(F, 3) int64`` from triangles, ``(F, k)`` polygons or a list of index lists (fans)."""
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


def _cleaned(mesh, name):
    """Drop degenerate triangles, on a copy that records how many."""
    faces = mesh.faces
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    # trimesh caches face areas with the mesh, so sampling one mesh again costs nothing here.
    scale = float(np.linalg.norm(mesh.extents)) or 1.0
    bad = repeated | (mesh.area_faces <= 0.5e-14 * scale**2)
    if bad.all():
        raise InputError(f"{name}: every triangle is degenerate (zero area); nothing to sample")
    if bad.any():
        mesh = mesh.copy()
        mesh.update_faces(~bad)
        mesh.metadata["morph_dropped_faces"] = int(bad.sum())
    return mesh


def _read(path):
    if not os.path.exists(path):
        raise InputError(f"mesh file not found: {path}")
    if os.path.isdir(path):
        raise InputError(f"mesh path is a folder, not a file: {path}")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in trimesh.available_formats():
        raise InputError(f"unknown mesh format '.{ext}' for {path}: use OBJ, PLY, STL, GLB or OFF")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise InputError(f"cannot read mesh file {path}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"mesh file {path} holds no triangles")
    return mesh


def _check_arrays(vertices, faces, name):
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InputError(f"{name}: vertices must be a non-empty (N, 3) array, got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(f"{name}: faces must be a non-empty (F, 3) array of triangles, got shape {faces.shape}")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))[0])
        raise InputError(f"{name}: vertex {bad} is not finite; remove or repair it")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{name}: face indices must lie in [0, {len(vertices) - 1}], found {faces.min()}..{faces.max()}")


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
