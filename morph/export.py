"""One animated file of a morph's in-betweens: glTF morph targets (``.glb``, ``.gltf``),
USD time samples (``.usd``, ``.usda``, ``.usdc``) or a PC2 point cache (``.pc2``).

The morph is written standing in every tool: ``up`` names the morph's up direction (``"z"``
by default, as the library's shapes and renders have it). glTF is +y up by its
specification, so glTF positions and normals are turned (exactly: a signed permutation of
the coordinates, no rounding) to put ``up`` on +y; USD records the up axis in the stage
(``upAxis``, with a rotation on ``/Morph`` for an up other than y or z) and keeps the morph's
coordinates; PC2 keeps them as they are (Blender's Mesh Cache modifier has its own axis
settings). A :class:`morph.Sequence` is written as a Morph is. Frame ``k`` of ``times`` is at
``k / fps`` seconds; the morph
time ``t`` of each frame is recorded beside it (glTF's ``mesh.extras.times``, USD's
``customData``). In-betweens are computed :data:`morph.output.FRAME_CHUNK` at a time and
written out, so memory holds one chunk of frames whatever their number, and every file is
written under a temporary name beside its path and renamed into place, so an interrupted
export leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import uuid
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

from . import output
from .constants import SHARP_ANGLE
from .errors import InputError

if TYPE_CHECKING:
    from .api import Morph
    from .types import Times

#: Extension -> (format, the module it needs, the optional extra that installs it).
FORMATS = {
    ".glb": ("gltf", "pygltflib", "gltf"),
    ".gltf": ("gltf", "pygltflib", "gltf"),
    ".usd": ("usd", "pxr", "usd"),
    ".usda": ("usd", "pxr", "usd"),
    ".usdc": ("usd", "pxr", "usd"),
    ".pc2": ("pc2", None, None),
}

PC2_MAGIC = b"POINTCACHE2\0"
_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER, _FLOAT, _UNSIGNED_INT = 34962, 34963, 5126, 5125
#: A float32 written as JSON takes at most this many characters (``-1.1754943508222875e-38``
#: is 23); the GLB's JSON chunk is reserved with numbers this long before min and max are known.
_PLACEHOLDER = -1.2345678901234567e+300


#: Each up direction as the signed permutation ``(axes, signs)`` that turns it onto +y,
#: right-handed: ``p'[:, i] = signs[i] * p[:, axes[i]]``.
UP_TO_Y = {
    "y": ((0, 1, 2), (1.0, 1.0, 1.0)),
    "z": ((0, 2, 1), (1.0, 1.0, -1.0)),
    "-z": ((0, 2, 1), (1.0, -1.0, 1.0)),
    "-y": ((0, 1, 2), (1.0, -1.0, -1.0)),
    "x": ((1, 0, 2), (-1.0, 1.0, 1.0)),
    "-x": ((1, 0, 2), (1.0, -1.0, 1.0)),
}


def check_up(up: str) -> str:
    """``up`` if it names an axis (``"x"``, ``"-y"``, ...), else InputError."""
    if up not in UP_TO_Y:
        raise InputError(f"up must be one of {', '.join(UP_TO_Y)}, got {up!r}")
    return up


def turned_to_y(points: np.ndarray, up: str) -> np.ndarray:
    """``points (..., 3)`` turned so that ``up`` becomes +y (exact: coordinates are permuted and
    signs flipped)."""
    axes, signs = UP_TO_Y[up]
    out = np.asarray(points)[..., list(axes)]
    for i, sign in enumerate(signs):
        if sign < 0:
            out[..., i] = -out[..., i]
    return out


def export(m: Morph, path: str | os.PathLike, times: Times, fps: float = 24, overwrite: bool = True,
           ease: str = "linear", hold: int = 0, up: str = "z") -> str:
    """Write the in-betweens of ``m`` (a :class:`morph.Morph` or :class:`morph.Sequence`) at
    ``times`` into one animated file at ``path``.

    The format follows the extension:

    - ``.glb`` / ``.gltf`` (glTF 2.0, with pygltflib): one mesh whose base is the first frame
      and whose K morph targets are the K frames minus the base (the first one is zero),
      positions and normals; an animation ``"morph"`` turns its weights one-hot from frame
      to frame (LINEAR between neighbours, so at most two weights are non-zero at any time),
      which reproduces every frame exactly at its key whatever the path between two frames.
      Target names (``frame_0000``, ... as ``morph run`` names its files) are in
      ``mesh.extras.targetNames``. Vertices are split along sharp edges so that normals
      keep them: an edge is sharp where the two faces' normals differ by more than
      :data:`morph.constants.SHARP_ANGLE` degrees in the source or the target sampling
      (the morph's two ends, in its common topology; every key of a Sequence), the rest
      smooth (area-weighted). Positions and normals are turned so that ``up`` is +y.
      One vertex set serves every frame, so an edge sharp at one end stays split all
      along: where it is smooth (a cube's edge become part of a cone's side) its two sides'
      normals differ by about the angle between neighbouring faces, a faint line at most.
      ``.gltf`` writes its binary buffer beside it as ``<name>.bin``.
    - ``.usd`` / ``.usdc`` (binary) / ``.usda`` (text), with usd-core: a ``UsdGeom.Mesh``
      ``/Morph/Mesh`` (the morph's vertices one for one, faces ``m.faces``) whose points,
      extent and per-vertex normals (area-weighted, smooth) are sampled at time codes
      ``0 .. K-1``, ``timeCodesPerSecond`` = ``framesPerSecond`` = ``fps``; the stage's
      ``upAxis`` is ``up`` (y or z; another up is turned onto y by ``/Morph``'s transform).
      ``primvars:displayColor`` is time-sampled too where the colours change over time.
    - ``.pc2``: a point cache (Blender's Mesh Cache modifier, 3ds Max): header
      ``b"POINTCACHE2\\0"``, int32 version 1, int32 points V, float32 start frame 0,
      float32 sample rate 1 (one sample a frame), int32 samples K, then float32 ``(K, V, 3)``;
      apply it to a mesh of ``m.faces`` with the morph's vertex order (``morph run``'s frames).

    Memory: one chunk of :data:`morph.output.FRAME_CHUNK` frames of float64 positions
    besides the topology, and a few frames' float32 arrays on their way to the file. glTF:
    the binary buffer is written into the file frame by frame (by a background thread, so
    that writing overlaps computing the next frame; the K x K weights of the animation a
    chunk at a time too), while the JSON document (a few kB a frame) is held and placed
    before the buffer at the end. USD: the binary layer is saved after every chunk, so its
    samples live in the file, not in memory (``.usda`` is converted from such a binary
    file at the end).

    Parameters
    ----------
    m : Morph
    path : str or path, its extension choosing the format (see :data:`FORMATS`)
    times : (K,) float, morph times of the frames (in [0, 1] unless the morph extrapolates)
    fps : float > 0, frames per second of the animation
    overwrite : replace an existing file (the command line passes its ``--overwrite``)
    ease : "linear" (default), "smooth", "in" or "out": the frames' times are ``ease(times)``
        (:data:`morph.timing.EASES`)
    hold : frames added at each key (t = 0 and 1 of a Morph, every key of a Sequence) where
        the animation rests; ``times`` must then be increasing (:func:`morph.timing.held`)
    up : the morph's up direction, ``"z"`` (default), ``"y"``, ``"-x"``, ...

    Returns the path written. Raises InputError for an unknown extension, a missing optional
    dependency (naming the extra to install), bad times or fps, an existing file without
    ``overwrite``, or a glTF buffer beyond 4 GiB.
    """
    from .api import check_times
    from .timing import check_fps, eased, held

    path = os.fspath(path)
    fmt = _format(path)
    times = held(eased(check_times(times, m.extrapolate), ease), hold, getattr(m, "keys", (0.0, 1.0)))
    fps = check_fps(fps)
    check_up(up)
    check_destination(path, overwrite)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    {"gltf": _write_gltf, "usd": _write_usd, "pc2": _write_pc2}[fmt](m, path, times, fps, up)
    return path


def _format(path):
    """The format of ``path``'s extension, its optional dependency imported first."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise InputError(f"unknown animation format {ext or '(no extension)'!r} for {path}: "
                         f"use one of {', '.join(FORMATS)}")
    fmt, module, extra = FORMATS[ext]
    if module is not None:
        try:
            __import__(module)
        except ImportError:
            raise InputError(f"writing {ext} files needs the {module} package: "
                             f'pip install "axismorph[{extra}]"') from None
    return fmt


def _written(path):
    """The files an export to ``path`` writes: the path, and a ``.gltf``'s buffer beside it."""
    root, ext = os.path.splitext(path)
    return [path, f"{root}.bin"] if ext.lower() == ".gltf" else [path]


def check_destination(path: str | os.PathLike, overwrite: bool) -> None:
    """Raise InputError unless an export may write ``path``: a folder there is refused, and
    an existing file unless ``overwrite``. Also raises for an unknown extension or a missing
    dependency, so that a long run can be refused before anything is computed."""
    path = os.fspath(path)
    _format(path)
    for p in _written(path):
        if os.path.isdir(p):
            raise InputError(f"animation path {p} is a folder, not a file")
        if os.path.exists(p) and not overwrite:
            raise InputError(f"animation file {p} already exists; pass --overwrite (overwrite=True) to replace it")


@contextlib.contextmanager
def _atomic(path, suffix=".part"):
    """A temporary name beside ``path``, renamed to it when the block ends, removed if it fails;
    SIGINT and SIGTERM are held while it is renamed or removed, so that a signal then leaves
    no part behind (:func:`morph._entry.deferred`)."""
    from ._entry import deferred

    tmp = f"{path}{suffix}"
    try:
        yield tmp
        with deferred():
            os.replace(tmp, path)
    finally:
        with deferred():
            if os.path.exists(tmp):
                os.remove(tmp)


def _chunks(m, times):
    """``(start, (c, V, 3) float64)`` for every chunk of FRAME_CHUNK times, in order, all
    computed into one reused buffer (so a chunk is valid until the next is asked for)."""
    size = max(1, int(output.FRAME_CHUNK))
    buffer = np.empty((min(size, len(times)), len(m.samplings[0].vertices), 3))
    for start in range(0, len(times), size):
        block = times[start:start + size]
        yield start, m.vertices(block, out=buffer[:len(block)])


def _vertex_attributes(m):
    """Per-vertex surface data of the morph to write beside the positions: ``{"color":
    (V, 3) float in [0, 1], "uv": (V, 2) float}``, each only where the morph has it.

    Only a morph made with ``attributes=True`` has them. ``"color"`` is the in-between's
    colour at t = 0, the source's (glTF ``COLOR_0`` is one colour per vertex for every
    morph target, so a morph whose colours change keeps the source's; USD
    ``primvars:displayColor`` is time-sampled instead where they change, :func:`_changing_colors`),
    left out where no object has colours or a texture; ``"uv"`` the source's texture coordinates, else the
    target's, left out where neither has any, with v up the image as in OBJ and USD. The
    writers add what it returns: glTF ``COLOR_0`` and ``TEXCOORD_0`` (v turned to run down
    the image, glTF's way), USD ``primvars:displayColor`` and ``primvars:st``.
    """
    if not getattr(m, "attributes", False):
        return {}
    extra = {}
    if any(carried.kind != "none" for carried in m._carried()):
        extra["color"] = m.colors(0.0)[:, :3]
    uvs = [uv for uv in m.uvs if uv is not None]
    if uvs:
        extra["uv"] = uvs[0]
    return extra


def _changing_colors(m):
    """Whether the in-betweens' colours change over time: the objects (keys) carry different
    ones (by more than rounding: barycentric weights of one colour need not sum to 1 exactly)."""
    if not getattr(m, "attributes", False):
        return False
    carried = m._carried()
    return any(not np.allclose(c.colors, carried[0].colors, rtol=0.0, atol=1e-6) for c in carried[1:])


class _Normals:
    """Area-weighted unit normals of groups of a fixed triangulation's corners, for any
    positions: ``groups`` ``(F, 3)`` gives each corner's group (a glTF split vertex, or for
    smooth normals the vertex itself), ``count`` the number of groups."""

    def __init__(self, faces, groups, count):
        self.corners = [np.ascontiguousarray(faces[:, i]) for i in range(3)]
        rows, cols = np.asarray(groups).ravel(), np.repeat(np.arange(len(faces)), 3)
        self.incidence = scipy.sparse.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)),
                                                 shape=(count, len(faces)))

    def __call__(self, vertices):
        """``(count, 3) float32`` unit normals (+z for a group with no area around it)."""
        # Coordinates as rows (np.take of contiguous rows is several times faster than
        # fancy indexing of (V, 3)), moved next to the origin in float64 first so that
        # float32 keeps the digits of the edges of an object far from it.
        xyz = np.ascontiguousarray((vertices - vertices[0]).T, dtype=np.float32)
        a, b, c = (np.take(xyz, corner, axis=1) for corner in self.corners)
        b -= a
        c -= a
        n = np.stack([self.incidence @ (b[1] * c[2] - b[2] * c[1]), self.incidence @ (b[2] * c[0] - b[0] * c[2]),
                      self.incidence @ (b[0] * c[1] - b[1] * c[0])])
        length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        empty = length == 0.0
        n /= np.where(empty, 1.0, length)
        n[2, empty] = 1.0
        return np.ascontiguousarray(n.T)


def sharp_corners(faces: np.ndarray, frames, angle: float = SHARP_ANGLE) -> tuple[np.ndarray, np.ndarray]:
    """Split the vertices of a triangulation along its sharp edges.

    An edge shared by two faces is smooth when the angle between their normals is at most
    ``angle`` degrees in every one of ``frames`` (a list of ``(V, 3)`` positions); edges of
    one face, of more than two, or of a degenerate face are never merged across. The corners
    around a vertex that smooth edges join are one split vertex.

    Returns ``(groups (F, 3) int64, origin (S,) int64)``: each corner's split vertex and
    each split vertex's original vertex, split vertices ordered by original vertex.
    """
    faces = np.asarray(faces, dtype=np.int64)
    count = len(faces)
    corner = np.arange(3 * count).reshape(count, 3)
    start, end = faces, np.roll(faces, -1, axis=1)
    key = np.minimum(start, end).ravel() * (faces.max() + 1) + np.maximum(start, end).ravel()
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    shared = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
    # Only edges of exactly two faces join corners.
    lone = np.ones(len(shared), bool)
    lone[1:] &= shared[1:] != shared[:-1] + 1
    lone[:-1] &= shared[:-1] + 1 != shared[1:]
    shared = shared[lone]
    h1, h2 = order[shared], order[shared + 1]  # half-edges, as flat corner indices 3f + i
    f1, f2 = h1 // 3, h2 // 3
    smooth = np.ones(len(h1), bool)
    cosine = np.cos(np.radians(angle))
    for vertices in frames:
        v = np.asarray(vertices, dtype=np.float64)
        n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
        with np.errstate(invalid="ignore", divide="ignore"):
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            smooth &= np.einsum("ij,ij->i", n[f1], n[f2]) >= cosine  # NaN (degenerate): not smooth
    h1, h2, f1, f2 = h1[smooth], h2[smooth], f1[smooth], f2[smooth]
    a1, b1 = h1, corner[f1, (h1 % 3 + 1) % 3]
    same = faces.ravel()[h2] == faces.ravel()[h1]  # the second face walks the edge the same way
    next2 = corner[f2, (h2 % 3 + 1) % 3]
    a2, b2 = np.where(same, h2, next2), np.where(same, next2, h2)
    joins = scipy.sparse.coo_matrix((np.ones(2 * len(h1)), (np.concatenate([a1, b1]), np.concatenate([a2, b2]))),
                                    shape=(3 * count, 3 * count))
    ncomp, labels = connected_components(joins, directed=False)
    origin = np.empty(ncomp, np.int64)
    origin[labels] = faces.ravel()
    rank = np.empty(ncomp, np.int64)
    rank[np.lexsort((np.arange(ncomp), origin))] = np.arange(ncomp)
    groups = rank[labels].reshape(count, 3)
    split = np.empty(ncomp, np.int64)
    split[rank] = origin
    return groups, split


def _frame_names(count):
    digits = max(4, len(str(count - 1)))
    return [f"frame_{i:0{digits}d}" for i in range(count)]


def _write_pc2(m, path, times, fps, up):
    count = len(m.samplings[0].vertices)
    with _atomic(path) as tmp, open(tmp, "wb") as fh:
        fh.write(PC2_MAGIC + struct.pack("<iiffi", 1, count, 0.0, 1.0, len(times)))
        for _, block in _chunks(m, times):
            fh.write(np.ascontiguousarray(block, dtype="<f4").tobytes())


def _write_usd(m, path, times, fps, up):
    from pxr import Sdf

    text = path.lower().endswith(".usda")
    # USD chooses the format by the extension, so the temporary names keep one; they are
    # new every time, because USD keeps a layer of an interrupted export open (and its
    # name taken) as long as the exception's traceback lives.
    part = f".part-{uuid.uuid4().hex[:12]}"
    with _atomic(path, part + os.path.splitext(path)[1]) as tmp:
        crate = f"{path}{part}.usdc" if text else tmp
        try:
            _write_usd_layer(m, crate, times, fps, up)
            if text:
                Sdf.Layer.FindOrOpen(crate).Export(tmp)
        finally:
            if text and os.path.exists(crate):
                os.remove(crate)


def _write_usd_layer(m, crate, times, fps, up):
    """Write the stage into the binary layer ``crate``, saved after every chunk of frames,
    so that the samples already written live in the file, not in memory."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(crate)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(len(times) - 1)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up == "z" else UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/Morph")
    if up not in ("y", "z"):
        # USD's up axis is y or z: the others are turned onto y (its matrices act on row vectors).
        matrix = np.eye(4)
        matrix[:3, :3] = turned_to_y(np.eye(3), up)
        root.AddTransformOp().Set(Gf.Matrix4d(matrix.tolist()))
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomDataByKey("axismorph:times", Vt.DoubleArray.FromNumpy(times))
    mesh = UsdGeom.Mesh.Define(stage, "/Morph/Mesh")
    faces = np.asarray(m.faces)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32).ravel()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
    normals = mesh.CreateNormalsAttr()
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    extra = _vertex_attributes(m)
    api = UsdGeom.PrimvarsAPI(mesh)
    changing = "color" in extra and _changing_colors(m)
    if "color" in extra:
        display = api.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex)
        if not changing:
            display.Set(Vt.Vec3fArray.FromNumpy(np.asarray(extra["color"], np.float32)))
    if "uv" in extra:
        api.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
            Vt.Vec2fArray.FromNumpy(np.asarray(extra["uv"], np.float32)))
    smooth = _Normals(faces, faces, len(m.samplings[0].vertices))
    for start, block in _chunks(m, times):
        colors = m.colors(times[start:start + len(block)])[:, :, :3].astype(np.float32) if changing else None
        for k, vertices in enumerate(block, start):
            p = vertices.astype(np.float32)
            points.Set(Vt.Vec3fArray.FromNumpy(p), k)
            extent.Set(Vt.Vec3fArray.FromNumpy(np.array(_box(p), np.float32)), k)
            normals.Set(Vt.Vec3fArray.FromNumpy(smooth(vertices)), k)
            if changing:
                display.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(colors[k - start])), k)
        stage.GetRootLayer().Save()


def _accessor(gltf, view, count, kind, component=_FLOAT, lo=None, hi=None):
    """Append a tightly packed accessor on buffer view ``view``; return its index."""
    from pygltflib import Accessor

    gltf.accessors.append(Accessor(bufferView=view, componentType=component, count=count, type=kind,
                                   min=lo, max=hi))
    return len(gltf.accessors) - 1


class _Layout:
    """Buffer views appended one after another in the glTF's one buffer."""

    def __init__(self, gltf):
        self.gltf, self.length = gltf, 0

    def view(self, length, target=None):
        """A buffer view of ``length`` bytes at the end; returns its index."""
        from pygltflib import BufferView

        self.gltf.bufferViews.append(BufferView(buffer=0, byteOffset=self.length, byteLength=length, target=target))
        self.length += length
        return len(self.gltf.bufferViews) - 1


class _Writer:
    """Positional writes into a file from a background thread, so that writing one frame
    overlaps computing the next; at most ``pending`` writes wait (their arrays are what it
    holds). Leaving the block waits for every write."""

    def __init__(self, fd, pending=4):
        from concurrent.futures import ThreadPoolExecutor

        self.fd, self.pending, self.queue = fd, pending, []
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="axismorph-export")

    def write(self, offset, data):
        while len(self.queue) >= self.pending:
            self.queue.pop(0).result()
        self.queue.append(self.pool.submit(self._write, offset, np.ascontiguousarray(data)))

    def _write(self, offset, data):
        view = memoryview(data).cast("B")
        while view:
            done = os.pwrite(self.fd, view, offset)
            view, offset = view[done:], offset + done

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:
            for future in self.queue:
                future.result()
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)


def _gltf_document(m, times, fps, split_count, extra):
    """The glTF document, every accessor and buffer view laid out, as a JSON-ready dict
    (min and max of the positions placeholders still), and the buffer views' indices by name."""
    from pygltflib import (GLTF2, Animation, AnimationChannel, AnimationChannelTarget, AnimationSampler, Asset,
                           Attributes, Buffer, Material, Mesh, Node, PbrMetallicRoughness, Primitive, Scene)

    from . import __version__

    gltf = GLTF2(asset=Asset(version="2.0", generator=f"axismorph {__version__}"), scene=0,
                 scenes=[Scene(nodes=[0])], nodes=[Node(mesh=0, name="morph")])
    layout = _Layout(gltf)
    count, frames = split_count, len(times)
    box = [_PLACEHOLDER] * 3
    views = {"indices": layout.view(12 * len(m.faces), _ELEMENT_ARRAY_BUFFER)}
    attributes = Attributes(POSITION=None, NORMAL=None)
    for name, kind, size in (("POSITION", "VEC3", 12), ("NORMAL", "VEC3", 12), ("COLOR_0", "VEC3", 12),
                             ("TEXCOORD_0", "VEC2", 8)):
        if name in ("POSITION", "NORMAL") or {"COLOR_0": "color", "TEXCOORD_0": "uv"}[name] in extra:
            views[name] = layout.view(size * count, _ARRAY_BUFFER)
            lo, hi = (box, box) if name == "POSITION" else (None, None)
            setattr(attributes, name, _accessor(gltf, views[name], count, kind, lo=lo, hi=hi))
    indices = _accessor(gltf, views["indices"], 3 * len(m.faces), "SCALAR", _UNSIGNED_INT)
    targets = []
    for k in range(frames):
        views[("POSITION", k)] = layout.view(12 * count, _ARRAY_BUFFER)
        views[("NORMAL", k)] = layout.view(12 * count, _ARRAY_BUFFER)
        targets.append(Attributes(POSITION=_accessor(gltf, views[("POSITION", k)], count, "VEC3", lo=box, hi=box),
                                  NORMAL=_accessor(gltf, views[("NORMAL", k)], count, "VEC3")))
    views["input"], views["output"] = layout.view(4 * frames), layout.view(4 * frames * frames)
    seconds = _accessor(gltf, views["input"], frames, "SCALAR", lo=[0.0], hi=[_seconds(frames - 1, fps)])
    weights = _accessor(gltf, views["output"], frames * frames, "SCALAR")
    gltf.materials = [Material(name="morph", pbrMetallicRoughness=PbrMetallicRoughness(
        baseColorFactor=[0.8, 0.8, 0.8, 1.0], metallicFactor=0.0, roughnessFactor=0.6))]
    gltf.meshes = [Mesh(name="morph", primitives=[Primitive(attributes=attributes, indices=indices, material=0,
                                                            targets=targets)],
                        weights=[1.0] + [0.0] * (frames - 1),
                        extras={"targetNames": _frame_names(frames), "times": times.tolist()})]
    gltf.animations = [Animation(name="morph", samplers=[AnimationSampler(input=seconds, output=weights,
                                                                          interpolation="LINEAR")],
                                 channels=[AnimationChannel(sampler=0, target=AnimationChannelTarget(
                                     node=0, path="weights"))])]
    gltf.buffers = [Buffer(byteLength=layout.length)]
    # A plain dict from here on: pygltflib's own serialisation is slow for thousands of
    # accessors, and min and max are filled in as the frames are written.
    return json.loads(gltf.to_json()), views


def _seconds(k, fps):
    """Frame k's time in seconds, as float32 stores it."""
    return float(np.float32(np.float32(k) / np.float32(fps)))


def _json(doc):
    return json.dumps(doc, separators=(",", ":")).encode("utf-8")


def _write_gltf(m, path, times, fps, up):
    binary = path.lower().endswith(".glb")
    faces = np.asarray(m.faces)
    groups, origin = sharp_corners(faces, [s.vertices for s in m.samplings])
    extra = {k: np.asarray(v, np.float32)[origin] for k, v in _vertex_attributes(m).items()}
    doc, views = _gltf_document(m, times, fps, len(origin), extra)
    length = doc["buffers"][0]["byteLength"]
    reserved = -(-len(_json(doc)) // 4) * 4 if binary else 0
    if 12 + 8 + reserved + 8 + length >= 2**32:
        raise InputError(f"{len(times)} frames of {len(origin)} vertices need {length / 2**30:.1f} GiB, beyond "
                         "glTF's 4 GiB: export fewer frames or a coarser grid, or write .usd or .pc2")
    root = os.path.splitext(path)[0]
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(_atomic(path))
        bin_tmp = tmp if binary else stack.enter_context(_atomic(f"{root}.bin"))
        fh = stack.enter_context(open(bin_tmp, "wb"))
        base = 20 + reserved + 8 if binary else 0
        with _Writer(fh.fileno()) as writer:

            def write(view, data, at=0):
                writer.write(base + doc["bufferViews"][views[view]]["byteOffset"] + at, data)

            _write_gltf_buffer(m, times, fps, doc, write, groups, origin, extra, up)
        if binary:
            document = _json(doc)
            fh.seek(0)
            fh.write(struct.pack("<III", _GLB_MAGIC, 2, 20 + reserved + 8 + length))
            fh.write(struct.pack("<II", reserved, _GLB_JSON) + document + b" " * (reserved - len(document)))
            fh.write(struct.pack("<II", length, _GLB_BIN))
        else:
            doc["buffers"][0]["uri"] = os.path.basename(f"{root}.bin")
            with open(tmp, "wb") as text:
                text.write(_json(doc))


def _write_gltf_buffer(m, times, fps, doc, write, groups, origin, extra, up):
    """Write the binary buffer through ``write(view, data, at)``, frame by frame, turned so
    that ``up`` is +y, and the positions' min and max into ``doc``."""
    frames = len(times)
    normals = _Normals(np.asarray(m.faces), groups, len(origin))
    write("indices", groups.astype("<u4"))
    for name, key in (("COLOR_0", "color"), ("TEXCOORD_0", "uv")):
        if key in extra:
            values = extra[key]
            if key == "uv":  # glTF's v runs down the image, OBJ's and USD's up
                values = np.stack([values[:, 0], 1.0 - values[:, 1]], axis=1)
            write(name, values.astype("<f4"))
    primitive = doc["meshes"][0]["primitives"][0]
    accessors = doc["accessors"]
    for start, block in _chunks(m, times):
        for k, vertices in enumerate(block, start):
            vertices = turned_to_y(vertices, up)
            p, n = np.take(vertices, origin, axis=0).astype(np.float32), normals(vertices)
            if k == 0:
                base_p, base_n = p, n
                position = accessors[primitive["attributes"]["POSITION"]]
                position["min"], position["max"] = _box(p)
                write("POSITION", p.astype("<f4"))
                write("NORMAL", n.astype("<f4"))
            delta = p - base_p
            target = accessors[primitive["targets"][k]["POSITION"]]
            target["min"], target["max"] = _box(delta)
            write(("POSITION", k), delta.astype("<f4"))
            write(("NORMAL", k), (n - base_n).astype("<f4"))
        # The one-hot weights of this chunk's keys: row k is frame k alone.
        rows = np.zeros((len(block), frames), "<f4")
        rows[np.arange(len(block)), np.arange(start, start + len(block))] = 1.0
        write("output", rows, at=4 * frames * start)
    write("input", (np.arange(frames, dtype=np.float32) / np.float32(fps)).astype("<f4"))


def _box(values):
    """``(min, max)`` per column of ``(N, 3) float32`` values, as JSON lists of float32 values."""
    columns = np.ascontiguousarray(values.T)  # reducing rows is many times faster than (N, 3) along axis 0
    return columns.min(axis=1).astype(float).tolist(), columns.max(axis=1).astype(float).tolist()
