"""Surface attributes carried through the morph: each object's colours and texture
coordinates at its sampling vertices.

A sampling vertex that hit the input lies on one input triangle (``face_index``) at
``barycentric`` weights: its texture coordinates and vertex colour are those weights on the
triangle's corners, and where the object has a texture its colour is the texture's at that
point. Vertices that are no hit take them from their neighbours, as their positions do:
a missed half-line filled from its grid neighbours gets the harmonic mean of its
neighbours' values (each the mean of its neighbours'), and a centre vertex of the common
topology gets the midpoint of its object's own diagonal (:mod:`morph.topology`).

Colours are RGBA ``float64`` in [0, 1]. Where an object has neither colours nor a texture
its colour is :data:`GREY`. In-betweens interpolate the two objects' colours linearly in
time (:meth:`morph.Morph.colors`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import trimesh

from .io import _corners
from .topology import reconcile

#: The colour of an object that has neither vertex colours nor a texture: neutral grey, opaque.
GREY = (0.5, 0.5, 0.5, 1.0)


@dataclass
class SurfaceAttributes:
    """One object's attributes at its sampling vertices (in the common topology).

    Attributes
    ----------
    colors : (V, 4) float64 RGBA in [0, 1]
    uvs : (V, 2) float64 texture coordinates, or None where the object has none
    kind : "texture", "colors" or "none": where ``colors`` come from (``"none"``: :data:`GREY`)
    """

    colors: np.ndarray
    uvs: np.ndarray | None
    kind: str


def texture_of(source) -> np.ndarray | None:
    """``(H, W, 4) uint8`` RGBA image of ``source``'s texture, top row first, or None.

    source : a ``trimesh.Trimesh`` (its ``visual.material`` image or base-colour texture),
        or a path: for an OBJ file the ``map_Kd`` image of the first material of its
        ``mtllib`` that names one (one texture per object; a file whose parts use several
        images is coloured by the first), for a glTF/GLB file the first textured part's
        base-colour image. Anything else, or an image that cannot be read: None.
    """
    if isinstance(source, trimesh.Trimesh):
        return _material_image(getattr(source.visual, "material", None))
    if not isinstance(source, (str, os.PathLike)):
        return None
    path = os.fspath(source)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        image = _obj_texture_path(path)
        return None if image is None else _read_image(image)
    if ext in (".glb", ".gltf"):
        try:
            scene = trimesh.load_scene(path, process=False)
        except Exception:  # trimesh raises many types for malformed files; the loader reports them
            return None
        for name in sorted(scene.geometry):
            image = _material_image(getattr(scene.geometry[name].visual, "material", None))
            if image is not None:
                return image
    return None


def _material_image(material):
    image = None
    if material is not None:
        image = getattr(material, "image", None)
        if image is None:
            image = getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    return np.asarray(image.convert("RGBA"), dtype=np.uint8)


def _obj_texture_path(path):
    """The path of the first ``map_Kd`` image of an OBJ file's material libraries, or None."""
    folder = os.path.dirname(os.path.abspath(path))
    with open(path, "rb") as lines:
        libraries = [line.split(None, 1)[1].decode("utf-8", "replace").strip()
                     for line in lines if line.startswith(b"mtllib") and len(line.split()) > 1]
    for library in libraries:
        mtl = os.path.join(folder, library)
        if not os.path.isfile(mtl):
            continue
        with open(mtl, encoding="utf-8", errors="replace") as text:
            for line in text:
                words = line.split()
                if words and words[0] == "map_Kd" and len(words) > 1:
                    # Options (-s, -o, ...) come before the file name, which is last.
                    return os.path.join(os.path.dirname(mtl), words[-1])
    return None


def _read_image(path):
    from PIL import Image

    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGBA"), dtype=np.uint8)
    except OSError:
        return None


def lookup(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``(K, 4) float64`` RGBA in [0, 1] of ``texture (H, W, 4) uint8`` at ``uv (K, 2)``.

    Bilinear between texel centres, clamped at the image's edges; u runs left to right, v
    bottom to top (row 0 of the image is v = 1). Coordinates outside [0, 1] repeat the image.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"texture coordinates must be (K, 2), got {uv.shape}")
    height, width = texture.shape[:2]
    uv = np.where((uv < 0.0) | (uv > 1.0), uv - np.floor(uv), uv)
    x = np.clip(uv[:, 0] * width - 0.5, 0.0, width - 1.0)
    y = np.clip((1.0 - uv[:, 1]) * height - 0.5, 0.0, height - 1.0)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    image = texture.astype(np.float64) / 255.0
    if image.shape[2] == 3:
        image = np.concatenate([image, np.ones((height, width, 1))], axis=2)
    top = (1.0 - fx) * image[y0, x0] + fx * image[y0, x1]
    bottom = (1.0 - fx) * image[y1, x0] + fx * image[y1, x1]
    return (1.0 - fy) * top + fy * bottom


def _at_hits(corners, face_index, barycentric, hit):
    """``(V, k)`` per-corner data ``(F, 3, k)`` weighted by the hits' barycentric weights (0 elsewhere)."""
    values = np.zeros((len(face_index), corners.shape[2]))
    values[hit] = np.einsum("vc,vck->vk", barycentric[hit], corners[face_index[hit]])
    return values


def _harmonic(values, known, grid):
    """``values (V, k)`` with the rows not ``known`` replaced by the harmonic interpolant of
    the known ones over the grid's edges (each the mean of its grid neighbours)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from .edges import unique_edges

    unknown = np.flatnonzero(~known)
    if len(unknown) == 0:
        return values
    edges = unique_edges(grid.faces)[0]
    count = grid.vertex_count
    adjacency = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    adjacency = (adjacency + adjacency.T).tocsr()
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    kept = np.flatnonzero(known)
    block = laplacian[unknown][:, unknown].tocsc()
    rhs = -(laplacian[unknown][:, kept] @ values[kept])
    solved = spla.spsolve(block, rhs) if block.shape[0] > 1 else rhs / block.diagonal()[:, None]
    values = values.copy()
    values[unknown] = np.asarray(solved).reshape(len(unknown), -1)
    return values


def _grid_values(sampling, corners):
    """``(G, k)`` per-corner data at the grid vertices of a sampling before the common topology."""
    face_index = np.asarray(sampling.face_index)
    hit = (face_index >= 0) & ~np.asarray(sampling.filled)
    values = _at_hits(corners, face_index, np.asarray(sampling.barycentric), hit)
    return _harmonic(values, hit, sampling.grid)


def _with_centres(values, sampling, centred):
    """``values (G, k)`` and, appended, the midpoints of the sampling's own diagonal in the
    centred quads, as :func:`morph.topology.common_topology` places the centre vertices."""
    q = sampling.grid.quads[centred]
    own = np.asarray(sampling.diagonals)[centred]
    centre = np.where((own == 2)[:, None], 0.5 * (values[q[:, 1]] + values[q[:, 3]]),
                      0.5 * (values[q[:, 0]] + values[q[:, 2]]))
    return np.concatenate([values, centre])


def carried(sampling, centred, texture=None) -> SurfaceAttributes:
    """The attributes of one object at its sampling vertices.

    sampling : the object's Sampling *before* the common topology (its own diagonals)
    centred : (C,) int64 the quads that get a centre vertex (:func:`morph.topology.reconcile`)
    texture : (H, W, 4) uint8 or None, the object's texture (:func:`texture_of`)

    Colours are the texture's at the vertices' texture coordinates where there is a texture
    and the object has UVs; else its per-corner or per-vertex colours; else :data:`GREY`.
    """
    corners = _corners(sampling.mesh) if sampling.mesh is not None else {}
    if "morph_corner_color" not in corners:
        color = _face_or_vertex_colors(sampling.mesh)
        if color is not None:
            corners["morph_corner_color"] = color
    count = sampling.grid.vertex_count + len(centred)
    uvs = None
    corner_uv = corners.get("morph_corner_uv")
    if corner_uv is not None and np.isfinite(corner_uv).any():
        # Corners of a part without UVs (NaN) count as (0, 0) rather than spreading NaN.
        uvs = _with_centres(_grid_values(sampling, np.nan_to_num(corner_uv, nan=0.0)), sampling, centred)
    if texture is not None and uvs is not None:
        grid_uv = uvs[:sampling.grid.vertex_count]
        # The texture is looked up at the hits; vertices that are no hit blend their
        # neighbours' colours, as they blend their positions.
        face_index = np.asarray(sampling.face_index)
        hit = (face_index >= 0) & ~np.asarray(sampling.filled)
        colors = np.zeros((len(grid_uv), 4))
        colors[hit] = lookup(texture, grid_uv[hit])
        colors = _with_centres(_harmonic(colors, hit, sampling.grid), sampling, centred)
        return SurfaceAttributes(np.clip(colors, 0.0, 1.0), uvs, "texture")
    corner_color = corners.get("morph_corner_color")
    if corner_color is not None:
        values = _grid_values(sampling, np.asarray(corner_color, dtype=np.float64) / 255.0)
        colors = _with_centres(values, sampling, centred)
        return SurfaceAttributes(np.clip(colors, 0.0, 1.0), uvs, "colors")
    return SurfaceAttributes(np.tile(np.asarray(GREY, dtype=np.float64), (count, 1)), uvs, "none")


def _face_or_vertex_colors(mesh):
    """``(F, 3, 4) uint8`` per-corner colours from a Trimesh's face colours, or None."""
    visual = getattr(mesh, "visual", None)
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "face":
        return np.repeat(np.asarray(visual.face_colors, dtype=np.uint8)[:, None], 3, axis=1)
    return None


def carried_pair(source, target, textures=(None, None)) -> tuple[SurfaceAttributes, SurfaceAttributes]:
    """:func:`carried` for both objects of a morph, from their samplings before the common
    topology (so each has its own diagonals), in the common topology's vertex order."""
    _, centred = reconcile(source.diagonals, target.diagonals)
    return carried(source, centred, textures[0]), carried(target, centred, textures[1])


def interpolated(source: np.ndarray, target: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``(T, V, k)`` the linear blend ``(1 - t) source + t target`` of two ``(V, k)`` arrays,
    clipped to [0, 1] (times beyond [0, 1] extrapolate)."""
    t = np.asarray(times, dtype=np.float64)[:, None, None]
    return np.clip((1.0 - t) * source[None] + t * target[None], 0.0, 1.0)
