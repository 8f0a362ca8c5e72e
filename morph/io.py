"""Reading meshes from files or objects, writing in-between meshes."""

import os

import numpy as np
import trimesh

from .errors import InputError

#: File formats the command line writes in-between meshes in.
EXPORT_FORMATS = ("ply", "obj", "glb", "stl", "off")


def load_mesh(source):
    """A ``trimesh.Trimesh`` from a mesh object, ``(vertices, faces)`` or a file path.

    Files are read by trimesh (OBJ, PLY, STL, GLB/GLTF, OFF, ...); a scene is merged into
    one mesh. Raises InputError for a missing, unreadable or unknown-format file, an empty
    mesh, non-finite vertices or face indices out of range.
    """
    if isinstance(source, trimesh.Trimesh):
        mesh = source
    elif isinstance(source, (str, os.PathLike)):
        mesh = _read(os.fspath(source))
    elif isinstance(source, (tuple, list)) and len(source) == 2:
        vertices, faces = (np.asarray(a) for a in source)
        _check_arrays(vertices, faces, "mesh")
        mesh = trimesh.Trimesh(vertices, faces, process=False)
    else:
        raise InputError(f"a mesh must be a trimesh.Trimesh, (vertices, faces) or a file path, got {type(source).__name__}")
    _check_arrays(mesh.vertices, mesh.faces, getattr(mesh, "metadata", {}).get("file_name", "mesh"))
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
