"""The headless renderer: objects in, colour and eye-space depth images out."""

from __future__ import annotations

from contextlib import contextmanager
from importlib import resources
from typing import TYPE_CHECKING

import moderngl
import numpy as np
import warp as wp

from kernels import normals
from morph.device import launch_items, resolve
from morph.search import bounding_box

from . import constants
from .context import check_gl, create_context
from .model import as_model, crease_corners, vertex_colors
from .style import AMBIENT, LIGHTS, SPECULAR, Style

if TYPE_CHECKING:
    from typing import TypeAlias

    import trimesh

    import morph

    from .camera import Camera
    from .model import Model

    #: What :meth:`Renderer.upload` draws: one object, or a list of them.
    Drawable: TypeAlias = "Model | morph.Sampling | morph.Morph | trimesh.Trimesh | tuple[np.ndarray, np.ndarray]"
    Drawables: TypeAlias = "Drawable | list[Drawable]"


def shader_source(name):
    """The text of ``viewer/shaders/<name>``."""
    return resources.files(__package__).joinpath("shaders", name).read_text(encoding="utf-8")


class VertexNormals:
    """Area-weighted vertex normals of a fixed triangulation, for any vertex positions.

    Each vertex's faces are listed once (in the order of the faces); each call is two Warp
    kernels on the CPU (:mod:`kernels.normals`), one thread per face and one per vertex, in
    place of numpy's several passes over every face (most of the time of a frame of a large
    morph). Every normal is a finite unit vector: a zero-area (degenerate) triangle adds
    nothing to its corners (nor does one with a non-finite corner), and a vertex with no
    area around it (only such triangles, or none) gets +z. The cross products and their
    sums are float64, so no mesh of float32-representable size (what GL draws) overflows or
    underflows them, and no pass over the positions is needed to centre or scale them first.
    """

    def __init__(self, faces, count, groups=None):
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.device = resolve("cpu")
        self.count = int(count)
        # With ``groups (F, 3)``, the normal of each of ``count`` split vertices (a crease
        # split, :func:`viewer.model.crease_corners`) sums the faces of its own corners only.
        rows = (faces if groups is None else np.asarray(groups, dtype=np.int64)).ravel()
        order = np.argsort(rows, kind="stable")  # by vertex, then by face
        self.start = wp.array(np.searchsorted(rows[order], np.arange(self.count + 1)).astype(np.int32),
                              dtype=wp.int32, device=self.device)
        self.incident = wp.array((order // 3).astype(np.int32), dtype=wp.int32, device=self.device)
        self.faces = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=self.device)

    def __call__(self, vertices):
        """``(V, 3) float32`` unit normals (+z where a vertex has no area around it)."""
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        points = wp.array(v, dtype=wp.vec3d, device=self.device, copy=False)  # read only, on the CPU
        cross = wp.empty(self.faces.shape[0], dtype=wp.vec3d, device=self.device)
        out = wp.empty(self.count, dtype=wp.vec3, device=self.device)
        launch_items(normals.face_cross, self.faces.shape[0], [points, self.faces], [cross], self.device)
        launch_items(normals.vertex_normals, self.count, [cross, self.start, self.incident], [out], self.device,
                     items_per_unit=6)
        return out.numpy()


def _tripods(points, frames, size):
    """``(4n, 3)`` float32: each section's point, then its point plus ``size`` times e1, e2, e3."""
    arms = points[:, None, :] + size * np.swapaxes(frames, 1, 2)  # rows of frames^T are e1, e2, e3
    return np.concatenate([points[:, None, :], arms], axis=1).reshape(-1, 3).astype(np.float32)


class _Item:
    """One object's GL buffers: topology uploaded once, positions (and normals) replaced."""

    def __init__(self, renderer, model, style):
        self.ctx, programs = renderer.ctx, renderer.programs
        self.style, self.model = style, model
        self.count = len(model.vertices)
        self._buffers, self._arrays = [], []
        self._vertex_bounds, self._axis_bounds, self._tripod_bounds = model.bounds(axis=False), None, None
        self.smooth = style.shading in ("smooth", "creased")
        # Creased shading draws split vertices (one per smooth fan of corners around a
        # vertex); overlays index the first copy of each vertex, in the same buffer.
        self.origin, faces, overlay = None, model.faces, None
        if style.shading == "creased" and len(model.faces):
            faces, origin = crease_corners(model.faces, model.creases)
            unused = np.setdiff1d(np.arange(self.count), origin)  # drawn by overlays only
            self.origin = np.concatenate([origin, unused])
            overlay = np.empty(self.count, dtype=np.int64)
            overlay[unused] = len(origin) + np.arange(len(unused))
            used = np.ones(self.count, dtype=bool)
            used[unused] = False
            overlay[used] = np.searchsorted(origin, np.flatnonzero(used))  # the first copy (origin is sorted)
        self.positions = self._buffer(self._split(model.vertices).astype(np.float32), dynamic=True)
        self.cull = model.closed if style.cull_back_faces is None else style.cull_back_faces
        self.normals_of = None
        if self.smooth:
            self.normals_of = (VertexNormals(model.faces, self.count) if self.origin is None
                               else VertexNormals(model.faces, len(self.origin), faces))  # unused copies: +z
        self.normals = self._buffer(self.normals_of(model.vertices), dynamic=True) if self.smooth else None
        self.colors = None if model.colors is None else self._buffer(self._split(model.colors), dynamic=True)
        self.surface = None
        if style.shading != "none" and len(model.faces):
            content = [(self.positions, "3f", "position")]
            if self.smooth:
                content.append((self.normals, "3f", "normal"))
            if self.colors is not None:
                content.append((self.colors, "3f", "vertex_color"))
            self.surface = self._array(programs["surface"], content, faces)
        self.lines = []
        for wanted, indices, color, width, offset in (
            (style.wireframe, model.edges, style.wire_color, style.wire_width, constants.WIRE_DEPTH_OFFSET),
            (style.wireframe and style.diagonals, model.diagonals, style.diagonal_color, style.wire_width,
             constants.WIRE_DEPTH_OFFSET),
            (style.features, model.feature_edges, style.feature_color, style.feature_width,
             constants.FEATURE_DEPTH_OFFSET),
        ):
            if wanted and indices is not None and len(indices):
                indices = indices if overlay is None else overlay[indices]
                vao = self._array(programs["lines"], [(self.positions, "3f", "position")], indices)
                self.lines.append((vao, color, width, offset))
        self.points = None
        if style.points and model.points is not None and len(model.points):
            points = model.points if overlay is None else overlay[model.points]
            self.points = self._array(programs["points"], [(self.positions, "3f", "position")], points)
        widths = [width for _, _, width, _ in self.lines] + ([style.point_size] if self.points is not None else [])
        self.overlaid = bool(widths)
        self.overlay_width = max(widths, default=0.0)
        self.axis = None
        if style.axis and model.axis_points is not None:
            self._setup_axis(programs, len(model.axis_points))
            self.set_axis(model.axis_points, model.axis_frames)

    def _buffer(self, data, dynamic=False):
        buf = self.ctx.buffer(np.ascontiguousarray(data).tobytes(), dynamic=dynamic)
        self._buffers.append(buf)
        return buf

    @property
    def extent(self):
        """``(2, 3)`` bounds of all this object draws: its vertices and, when drawn, its axis
        and the tips of its frames' arms."""
        if self._tripod_bounds is None:
            return self.bounds
        return enclosing_box([self.bounds, self._tripod_bounds])

    @property
    def reach(self):
        """How far, in pixels, what this object draws reaches beyond the projection of its
        :attr:`extent`: a line's quad is its width wide and extended by half of it at both
        ends (a corner at most 0.71 widths out), a point is its size across."""
        widths = [self.overlay_width]
        if self.axis is not None:
            widths.append(self.style.axis_width)
            if self.style.frames:
                widths.append(max(1.0, 0.75 * self.style.axis_width))  # as _draw draws the arms
        return 0.71 * max(widths)

    @property
    def bounds(self):
        """``(2, 3)`` bounds of the current vertices and, when drawn, the axis."""
        if self._axis_bounds is None:
            return self._vertex_bounds
        return enclosing_box([self._vertex_bounds, self._axis_bounds])

    def _array(self, program, content, indices):
        ibo = self._buffer(np.asarray(indices, dtype=np.int32))
        vao = self.ctx.vertex_array(program, content, ibo, index_element_size=4)
        self._arrays.append(vao)
        return vao

    def _setup_axis(self, programs, n):
        self.axis_line = self._buffer(np.zeros((n, 3), np.float32), dynamic=True)
        self.axis_tripods = self._buffer(np.zeros((4 * n, 3), np.float32), dynamic=True)
        segments = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
        polyline = self._array(programs["lines"], [(self.axis_line, "3f", "position")], segments)
        arms = []
        base = 4 * np.arange(n)
        for k in (1, 2, 3):
            arms.append(self._array(programs["lines"], [(self.axis_tripods, "3f", "position")],
                                    np.stack([base, base + k], axis=1)))
        self.axis = (polyline, arms)

    def set_vertices(self, vertices, normals=None):
        v = np.asarray(vertices)
        if v.shape != (self.count, 3):
            raise ValueError(f"vertices must be ({self.count}, 3) for this object, got {v.shape}")
        self.positions.write(np.ascontiguousarray(self._split(v), dtype=np.float32).tobytes())
        if self.smooth:
            normals = self.normals_of(v) if normals is None else normals
            self.normals.write(np.ascontiguousarray(normals, dtype=np.float32).tobytes())
        self._vertex_bounds = np.stack(bounding_box(v))

    def set_colors(self, colors):
        if self.colors is None:
            raise ValueError("this object was uploaded without vertex colours: give its Model colors")
        self.colors.write(self._split(vertex_colors(colors, self.count)).tobytes())

    def _split(self, values):
        """Per-vertex ``values`` for the drawn vertices (the split copies under creased shading)."""
        values = np.asarray(values)
        return values if self.origin is None else values[self.origin]

    def set_axis(self, points, frames):
        if self.axis is None:
            return
        points, frames = np.asarray(points, dtype=np.float64), np.asarray(frames, dtype=np.float64)
        n = self.axis_line.size // 12
        if points.shape != (n, 3) or frames.shape != (n, 3, 3):
            raise ValueError(f"axis must be ({n}, 3) points and ({n}, 3, 3) frames, got {points.shape}, {frames.shape}")
        size = self.style.frame_size * max(float(np.linalg.norm(np.ptp(self.model.vertices, axis=0))), 1e-12)
        self.axis_line.write(points.astype(np.float32).tobytes())
        tripods = _tripods(points, frames, size)
        self.axis_tripods.write(tripods.tobytes())
        self._axis_bounds = np.stack([points.min(axis=0), points.max(axis=0)])
        if self.style.frames:
            self._tripod_bounds = np.stack([tripods.min(axis=0), tripods.max(axis=0)]).astype(np.float64)

    def release(self):
        for obj in self._arrays + self._buffers:
            obj.release()
        self._arrays, self._buffers = [], []


class Scene:
    """Objects uploaded to a :class:`Renderer`, drawn with their styles.

    The topology (faces, edges, points) is uploaded once; :meth:`set_vertices` replaces
    only the positions of one object (and its normals when smooth-shaded), and
    :meth:`set_axis` its axis. Make one with :meth:`Renderer.upload`.
    """

    def __init__(self, renderer, models, styles):
        self.renderer = renderer
        self._items = []
        with renderer._current():
            self._items = [_Item(renderer, model, style) for model, style in zip(models, styles)]
        self.background = styles[0].background_u8

    def __len__(self):
        return len(self._items)

    @property
    def styles(self):
        return [item.style for item in self._items]

    def set_vertices(self, vertices, index=0, normals=None):
        """Replace object ``index``'s positions, ``(V, 3)`` with V as uploaded; ``normals``
        (V, 3) may be given precomputed for a smooth-shaded object."""
        with self.renderer._current():
            self._items[index].set_vertices(vertices, normals)

    def set_colors(self, colors, index=0):
        """Replace object ``index``'s vertex colours, ``(V, 3 or 4)`` in [0, 1]; the object
        must have been uploaded with colours (a Model with ``colors``, a Morph with attributes)."""
        with self.renderer._current():
            self._items[index].set_colors(colors)

    def set_axis(self, points, frames, index=0):
        """Replace object ``index``'s axis, ``(n, 3)`` points and ``(n, 3, 3)`` frames (when drawn)."""
        with self.renderer._current():
            self._items[index].set_axis(points, frames)

    def bounds(self):
        """``(2, 3)`` bounds of the objects' vertices and axes (what the camera's near and far
        planes enclose)."""
        return enclosing_box([item.bounds for item in self._items])

    def extent(self):
        """``((2, 3) bounds, pixels)``: the bounds of everything drawn (the frames' arms
        included), and how far in pixels lines and points reach beyond their projection."""
        return enclosing_box([item.extent for item in self._items]), max(item.reach for item in self._items)

    def release(self):
        """Free the GL buffers (also done when the renderer is released)."""
        if self.renderer.ctx is not None:
            with self.renderer._current():
                for item in self._items:
                    item.release()
        self._items = []


def _as_list(obj):
    return list(obj) if isinstance(obj, list) else [obj]


def enclosing_box(boxes):
    """``(2, 3)`` the box holding every ``(2, 3)`` box (lower corner, upper corner) of ``boxes``."""
    b = np.stack(boxes)
    return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def _union(a, b):
    """The smallest window rectangle ``(x, y, w, h)`` holding rectangles ``a`` and ``b``
    (either None for none)."""
    if a is None or a[2] <= 0 or a[3] <= 0:
        return b
    if b is None or b[2] <= 0 or b[3] <= 0:
        return a
    x, y = min(a[0], b[0]), min(a[1], b[1])
    return (x, y, max(a[0] + a[2], b[0] + b[2]) - x, max(a[1] + a[3], b[1] + b[3]) - y)


def _within(a, b):
    """Whether rectangle ``a`` (None or empty: nothing) lies inside rectangle ``b``."""
    if a is None or a[2] <= 0 or a[3] <= 0:
        return True
    return (b[0] <= a[0] and b[1] <= a[1] and a[0] + a[2] <= b[0] + b[2] and a[1] + a[3] <= b[1] + b[3])


class Renderer:
    """Headless OpenGL renderer of meshes, samplings and morph in-betweens.

    Parameters
    ----------
    width, height : int, image size in pixels
    samples : int, multisample anti-aliasing samples (0 or 1: none)
    backend : "egl" (headless, default) or None, see :func:`viewer.create_context`

    Use it as a context manager, or call :meth:`release`. A renderer belongs to the
    thread that made it. Raises :class:`viewer.ViewerError` when no context can be made and
    :class:`viewer.GLError` whenever OpenGL reports an error.

    ``render`` returns ``(color (h, w, 3) uint8, depth (h, w) float32)``: depth is the
    eye-space distance along the view direction (the camera's z), ``inf`` where nothing
    was drawn. With MSAA, depth is one sample's, colour the average of the samples. Where
    lines or points are drawn over an object, its faces are pushed back in depth by about
    their depth change across the widest overlay (so overlays are not cut by the faces
    they lie on), and the overlay's pixels hold the overlay's depth.
    """

    def __init__(self, width: int, height: int, samples: int = 4, backend: str | None = "egl") -> None:
        for name, value, low in (("width", width, 1), ("height", height, 1), ("samples", samples, 0)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name} must be a whole number of at least {low}, got {value!r}")
        self.width, self.height, self.samples = int(width), int(height), int(samples)
        self.ctx = create_context(backend)
        self._active = False
        try:
            with self._current():
                self._setup()
        except Exception:
            self.ctx.release()
            self.ctx = None
            raise

    def _setup(self):
        ctx = self.ctx
        limit = max(ctx.max_samples, 1)
        if self.samples > limit:
            raise ValueError(f"samples must be at most {limit} on this OpenGL ({ctx.info['GL_RENDERER']}), "
                             f"got {self.samples}")
        if max(self.width, self.height) > ctx.info["GL_MAX_RENDERBUFFER_SIZE"]:
            raise ValueError(f"{self.width}x{self.height} exceeds this OpenGL's largest image side, "
                             f"{ctx.info['GL_MAX_RENDERBUFFER_SIZE']}")
        self.programs = {
            "surface": ctx.program(vertex_shader=shader_source("surface.vert"),
                                   fragment_shader=shader_source("surface.frag")),
            "lines": ctx.program(vertex_shader=shader_source("lines.vert"), geometry_shader=shader_source("lines.geom"),
                                 fragment_shader=shader_source("flat_color.frag")),
            "points": ctx.program(vertex_shader=shader_source("points.vert"),
                                  fragment_shader=shader_source("points.frag")),
        }
        surface = self.programs["surface"]
        surface["light_directions"].write(
            np.array([np.asarray(d) / np.linalg.norm(d) for d, _ in LIGHTS], dtype=np.float32).tobytes())
        surface["light_intensities"].write(np.array([i for _, i in LIGHTS], dtype=np.float32).tobytes())
        surface["ambient"].value = AMBIENT
        surface["specular"].value = SPECULAR
        self.programs["lines"]["viewport"].value = (float(self.width), float(self.height))
        size = (self.width, self.height)
        self._color = ctx.renderbuffer(size, 3)
        self._depth = ctx.depth_renderbuffer(size)
        self._resolved = ctx.framebuffer([self._color], self._depth)
        self._resolved_color = ctx.framebuffer([self._color])
        if self.samples > 1:
            self._ms_color = ctx.renderbuffer(size, 3, samples=self.samples)
            self._ms_depth = ctx.depth_renderbuffer(size, samples=self.samples)
            self._target = ctx.framebuffer([self._ms_color], self._ms_depth)
        else:
            self._target = self._resolved
        self._scenes = []
        # What may hold more than the background, per buffer: a window rectangle (x, y, w,
        # h), bottom row first as OpenGL counts, or None. Fresh buffers may hold anything.
        whole = (0, 0, self.width, self.height)
        self._held = {"target": whole, "color": whole, "depth": whole}
        self._drawn, self._background = whole, (1.0, 1.0, 1.0)
        check_gl(ctx, "creating the renderer's programs and framebuffers")

    # -- life cycle -------------------------------------------------------------------

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        """Free every GL object and the context; the renderer cannot be used afterwards."""
        if self.ctx is None:
            return
        self.ctx.release()
        self.ctx = None
        self._scenes = []

    def _live(self):
        if self.ctx is None:
            raise RuntimeError("this Renderer has been released")
        return self.ctx

    @contextmanager
    def _current(self):
        """Make the context current for a block (once: moderngl's context manager does not nest)."""
        ctx = self._live()
        if self._active:
            yield ctx
            return
        with ctx:
            self._active = True
            try:
                yield ctx
            finally:
                self._active = False

    def check(self, what: str = "drawing") -> None:
        """Raise :class:`viewer.GLError` if OpenGL has recorded an error."""
        with self._current():
            check_gl(self.ctx, what)

    # -- scenes ------------------------------------------------------------------------

    def upload(self, objects: Drawables, style: Style | list[Style | None] | None = None) -> Scene:
        """A :class:`Scene` of ``objects``: one object (a Trimesh, a ``(vertices, faces)``
        pair, a Sampling, a Morph at t = 0 or a :class:`viewer.Model`) or a ``list`` of
        them; ``style`` is one Style for all or a list, one per object."""
        self._live()
        objs = _as_list(objects)
        styles = style if isinstance(style, list) else [style] * len(objs)
        if len(styles) != len(objs):
            raise ValueError(f"got {len(styles)} styles for {len(objs)} objects")
        styles = [Style() if s is None else s for s in styles]
        models = [as_model(o, s) for o, s in zip(objs, styles)]
        scene = Scene(self, models, styles)
        self._scenes.append(scene)
        return scene

    def _scene(self, objects, style):
        if isinstance(objects, Scene):
            if objects.renderer is not self:
                raise ValueError("this scene was uploaded to another renderer")
            return objects, False
        return self.upload(objects, style), True

    # -- drawing -----------------------------------------------------------------------

    def _draw(self, scene, camera):
        """Draw ``scene`` into the render target; returns the ``(near, far)`` used."""
        ctx = self.ctx
        near, far = camera.planes(scene.bounds())
        view = camera.view_matrix().T.astype(np.float32).tobytes()
        projection = camera.projection_matrix(self.width / self.height, near, far).T.astype(np.float32).tobytes()
        for program in self.programs.values():
            program["view"].write(view)
            program["projection"].write(projection)
        # Only the window rectangle the scene can cover is cleared, drawn and resolved (a
        # morph framed for its whole sequence covers a part of most frames; clearing and
        # resolving multisampled pixels costs by the pixel), and what an earlier frame left
        # outside it is cleared.
        region = self._region(scene, camera, near, far)
        bg = scene.background / 255.0
        self._background = (float(bg[0]), float(bg[1]), float(bg[2]))
        self._clear(self._target, _union(region, self._held["target"]))
        self._target.scissor = region
        self._target.use()
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        ctx.front_face = "ccw"
        ctx.cull_face = "back"
        surface, lines, points = self.programs["surface"], self.programs["lines"], self.programs["points"]
        for item in scene._items:
            style = item.style
            if item.surface is not None:
                (ctx.enable if item.cull else ctx.disable)(moderngl.CULL_FACE)
                if item.overlaid:
                    # Push faces back by their depth slope across half the widest overlay, so
                    # lines on faces seen at grazing angles are not cut by their own faces.
                    ctx.polygon_offset = (item.overlay_width / 2.0 + 1.0, 2.0)
                surface["color"].value = style.color
                surface["smooth_normals"].value = item.smooth
                surface["vertex_colors"].value = item.colors is not None
                item.surface.render(moderngl.TRIANGLES)
                ctx.polygon_offset = (0.0, 0.0)
                ctx.disable(moderngl.CULL_FACE)
            for vao, color, width, offset in item.lines:
                lines["color"].value, lines["width"].value, lines["depth_offset"].value = color, width, offset
                vao.render(moderngl.LINES)
            if item.points is not None:
                points["color"].value, points["point_size"].value = style.point_color, style.point_size
                points["depth_offset"].value = constants.POINT_DEPTH_OFFSET
                item.points.render(moderngl.POINTS)
        ctx.disable(moderngl.DEPTH_TEST)  # the axis lies inside the object: drawn over it
        for item in scene._items:
            if item.axis is None:
                continue
            polyline, arms = item.axis
            lines["depth_offset"].value = 0.0
            lines["color"].value, lines["width"].value = item.style.axis_color, item.style.axis_width
            polyline.render(moderngl.LINES)
            if item.style.frames:
                lines["width"].value = max(1.0, 0.75 * item.style.axis_width)
                for vao, color in zip(arms, ((0.9, 0.1, 0.1), (0.1, 0.7, 0.1), (0.1, 0.2, 0.95))):
                    lines["color"].value = color
                    vao.render(moderngl.LINES)
        ctx.disable(moderngl.PROGRAM_POINT_SIZE)
        self._target.scissor = None
        self._target.use()
        self._drawn = self._held["target"] = region
        if self.samples <= 1:  # the target is the resolved image itself
            self._held["color"] = self._held["depth"] = region
        check_gl(ctx, "drawing the scene")
        return near, far

    def _region(self, scene, camera, near, far):
        """``(x, y, w, h)`` window rectangle (bottom row first) that holds every pixel the
        scene can draw: the projection of the box of everything drawn, grown by how far its
        lines and points reach and a pixel more for rounding; the whole image where a corner
        of the box lies behind the eye (its projection then bounds nothing)."""
        (lo, hi), reach = scene.extent()
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        clip = corners @ (camera.projection_matrix(self.width / self.height, near, far) @ camera.view_matrix()).T
        w = clip[:, 3]
        if not np.all(np.isfinite(clip)) or np.any(w <= 1e-12 * np.abs(clip).max()):
            return (0, 0, self.width, self.height)
        ndc = clip[:, :2] / w[:, None]
        size = np.array([self.width, self.height], dtype=np.float64)
        pixels = 0.5 * (ndc + 1.0) * size
        pad = reach + 1.0
        low = np.clip(np.floor(pixels.min(axis=0) - pad), 0, size).astype(int)
        high = np.clip(np.ceil(pixels.max(axis=0) + pad), 0, size).astype(int)
        return (int(low[0]), int(low[1]), int(max(high[0] - low[0], 0)), int(max(high[1] - low[1], 0)))

    def _clear(self, framebuffer, rect):
        """Clear ``rect`` (x, y, w, h) of ``framebuffer`` to the background (and its depth,
        where it has one); nothing where ``rect`` is None or empty."""
        if rect is None or rect[2] <= 0 or rect[3] <= 0:
            return
        framebuffer.scissor = rect
        framebuffer.use()
        self.ctx.clear(*self._background, 1.0, depth=1.0)
        framebuffer.scissor = None
        framebuffer.use()

    def _resolve(self, depth):
        """Resolve the multisampled image (and its depth, where ``depth``) of the last
        :meth:`_draw` into the single-sampled one, within the rectangle it drew; what the
        single-sampled one holds from earlier frames outside it is cleared first."""
        if self.samples <= 1:
            return
        target = self._resolved if depth else self._resolved_color
        region = self._drawn
        stale = _union(self._held["color"], self._held["depth"] if depth else None)
        if not _within(stale, region):
            self._clear(target, stale)
            self._held["color"] = None
            if depth:
                self._held["depth"] = None
        target.scissor = region
        target.use()
        self.ctx.copy_framebuffer(target, self._target)
        target.scissor = None
        target.use()
        self._held["color"] = _union(self._held["color"], region)
        if depth:
            self._held["depth"] = _union(self._held["depth"], region)

    def _read_rgb_into(self, buffer):
        """Resolve and read the colour as RGB, bottom row first, into ``buffer`` (h * w * 3 bytes)."""
        self._resolve(depth=False)
        self._resolved_color.read_into(buffer, components=3, alignment=1)
        check_gl(self.ctx, "reading the colour image")

    def _read_color(self):
        raw = np.frombuffer(self._resolved.read(components=3, alignment=1), dtype=np.uint8)
        return np.ascontiguousarray(raw.reshape(self.height, self.width, 3)[::-1])

    def _read_depth(self, near, far):
        raw = np.frombuffer(self._resolved.read(components=1, attachment=-1, dtype="f4", alignment=1), dtype=np.float32)
        d = raw.reshape(self.height, self.width)[::-1].astype(np.float64)
        z_ndc = 2.0 * d - 1.0
        with np.errstate(divide="ignore"):
            depth = 2.0 * near * far / ((far + near) - z_ndc * (far - near))
        depth[d >= 1.0] = np.inf
        return depth.astype(np.float32)

    def render(self, objects: Drawables | Scene, camera: Camera,
               style: Style | list[Style | None] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``objects`` (see :meth:`upload`, or a :class:`Scene`) seen by ``camera``.

        Returns ``(color (h, w, 3) uint8, depth (h, w) float32)``, top row first; depth
        is the distance along the view direction, ``inf`` where nothing was drawn.
        """
        with self._current():
            scene, owned = self._scene(objects, style)
            try:
                near, far = self._draw(scene, camera)
                self._resolve(depth=True)
                color, depth = self._read_color(), self._read_depth(near, far)
                check_gl(self.ctx, "reading the images")
            finally:
                if owned:
                    scene.release()
                    self._scenes.remove(scene)
        return color, depth

    def render_color(self, objects: Drawables | Scene, camera: Camera,
                     style: Style | list[Style | None] | None = None) -> np.ndarray:
        """Like :meth:`render`, the colour image only (no depth is read back)."""
        with self._current():
            scene, owned = self._scene(objects, style)
            try:
                self._draw(scene, camera)
                self._resolve(depth=False)
                raw = np.frombuffer(self._resolved_color.read(components=3, alignment=1), dtype=np.uint8)
                check_gl(self.ctx, "reading the colour image")
            finally:
                if owned:
                    scene.release()
                    self._scenes.remove(scene)
        return np.ascontiguousarray(raw.reshape(self.height, self.width, 3)[::-1])


__all__ = ["Renderer", "Scene", "VertexNormals", "shader_source"]
