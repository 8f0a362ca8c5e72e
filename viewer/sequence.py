"""Rendering a morph's in-betweens to numbered PNG frames with one fixed camera."""

from __future__ import annotations

import collections
import os
import pathlib
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from morph.api import check_times
from morph.errors import MorphWarning

from . import constants
from .camera import Camera, view_for_up
from .model import morph_model
from .png import encode_png, write_atomic
from .renderer import Renderer
from .style import Style

if TYPE_CHECKING:
    from concurrent.futures import Future

    from morph.api import Morph
    from morph.types import Times

#: In-betweens computed per ``Morph.vertices`` call (one kernel launch).
CHUNK = 8


def _size(size):
    try:
        w, h = (int(x) for x in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height) in pixels, got {size!r}") from None
    if w < 1 or h < 1:
        raise ValueError(f"size must be positive, got {size!r}")
    return w, h


def sequence_points(m, times, axis=False, chunk=32):
    """The vertices of the in-betweens of morph ``m`` at ``times`` (and their axes' points),
    as ``(N, 3)`` chunks of a few times each: what a camera is fitted to
    (:meth:`Camera.fit_points`) without holding every in-between at once."""
    times = check_times(times)
    for start in range(0, len(times), chunk):
        t = times[start:start + chunk]
        pts = m.vertices(t).reshape(-1, 3)
        if axis:
            pts = np.concatenate([pts, m.axis_at(t)[0].reshape(-1, 3)])
        yield pts


def sequence_bounds(m, times, axis=False, chunk=32):
    """``(2, 3)`` bounds of the in-betweens of morph ``m`` at ``times`` (and of their axes)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for pts in sequence_points(m, times, axis, chunk):
        lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    return np.stack([lo, hi])


def sequence_camera(m, times, size, direction=constants.DEFAULT_VIEW, fov_y=constants.DEFAULT_FOV_Y,
                    up=(0.0, 0.0, 1.0), style=None):
    """The one camera :func:`render_sequence` uses: :meth:`Camera.fit_points` to the vertices
    of every in-between at ``times`` (with their axes when ``style.axis``), for images of
    ``size``: the morph fills the frame where it reaches furthest, whatever its shape."""
    w, h = _size(size)
    axis = bool(style is not None and style.axis)
    return Camera.fit_points(sequence_points(m, times, axis=axis), direction, fov_y=fov_y, up=up, aspect=w / h)


def _frame_data(m, times, normals_of, axis, colors=False):
    """Positions (float32), normals (or None), axes (or None) and colours (or None) of the
    in-betweens at ``times``."""
    exact = m.vertices(times)
    # Normals of the float64 in-betweens, as a single render of one computes them (float32
    # positions first would turn a pixel's shade by a level here and there).
    normals = None if normals_of is None else [normals_of(v) for v in exact]
    vertices = exact.astype(np.float32)
    axes = m.axis_at(times) if axis else None
    return vertices, normals, axes, (m.colors(times) if colors else None)


def _write_frame(buffer, width, height, path):
    pixels = np.frombuffer(buffer, dtype=np.uint8).reshape(height, width, 3)[::-1]  # GL rows are bottom-up
    write_atomic(path, encode_png(pixels))
    return path


def frame_names(count, prefix="frame_"):
    """``["frame_0000.png", ...]``: four digits, more when ``count`` needs them."""
    digits = max(4, len(str(max(count - 1, 0))))
    return [f"{prefix}{i:0{digits}d}.png" for i in range(count)]


def _warn_if_sizes_differ(m):
    """A MorphWarning where the two objects' sizes differ by more than
    :data:`viewer.constants.SIZE_RATIO_WARNING`: one camera frames both, so the smaller is
    a speck at one end of the sequence."""
    sizes = [float(np.linalg.norm(np.ptp(s.vertices, axis=0))) for s in m.samplings]
    ratio = max(sizes) / max(min(sizes), 1e-300)
    if ratio > constants.SIZE_RATIO_WARNING:
        names = ["source", "target"] if len(sizes) == 2 else [f"shape {i}" for i in range(len(sizes))]
        smaller = names[int(np.argmin(sizes))]
        objects = "the source and target" if len(sizes) == 2 else "the objects"
        warnings.warn(f"{objects} differ in size by {ratio:.0f}x: one camera frames the whole sequence, "
                      f"so the {smaller} is a speck in its frames; morph.Morph(..., normalize=True) (--normalize) "
                      "scales both to one size", MorphWarning, stacklevel=3)


def render_sequence(m: Morph, times: Times, out_dir: str | os.PathLike[str], size: tuple[int, int] = (3840, 2160),
                    samples: int = 4, style: Style | None = None, progress: bool = True, camera: Camera | None = None,
                    direction: tuple[float, float, float] = constants.DEFAULT_VIEW, backend: str | None = "egl",
                    encoders: int | None = None, chunk: int = CHUNK,
                    up: str | tuple[float, float, float] = "z") -> list[pathlib.Path]:
    """Render morph ``m`` at ``times`` into ``out_dir/frame_0000.png``, ... and return their paths.

    Parameters
    ----------
    m : morph.Morph
    times : (T,) float in [0, 1]
    out_dir : folder, created if missing; existing frames of the same names are replaced
    size : (width, height) pixels; samples : MSAA samples (0 or 1: none)
    style : Style (default :data:`viewer.SHADED`); wireframe, features, points and axis
        follow the morph's common topology (:func:`viewer.morph_model`)
    progress : show a tqdm progress bar (on stderr)
    camera : Camera, default :func:`sequence_camera` looking along ``direction``: one camera
        that frames every in-between, so the view never jumps
    up : the world's up, "z" (default), "y", "-y", ... or a vector: ``direction`` is given
        as for a z-up world and turned with it (:func:`viewer.camera.view_for_up`)
    encoders : PNG encoding threads (default: one per core but one, from 2 to 4)
    chunk : in-betweens computed per ``Morph.vertices`` call

    A morph made with ``attributes=True`` is drawn in its colours (:meth:`morph.Morph.colors`),
    replaced every frame.

    The topology is uploaded once and only positions (and normals) per frame. Computing the
    next in-betweens (a worker thread), drawing (this thread) and PNG encoding (a pool)
    overlap; each file is written under a temporary name and renamed.

    Raises morph.InputError for times outside [0, 1]; viewer.ViewerError when no GL
    context can be made.
    """
    times = check_times(times)
    width, height = _size(size)
    style = Style() if style is None else style
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / name for name in frame_names(len(times))]
    if camera is None:
        direction, up_vector = view_for_up(up, direction)
        camera = sequence_camera(m, times, (width, height), direction, up=up_vector, style=style)
    _warn_if_sizes_differ(m)
    if encoders is None:
        encoders = min(4, max(2, (os.cpu_count() or 2) - 1))
    model = morph_model(m, style)
    # The first chunk is one in-between, so that drawing starts as soon as it is computed.
    starts = [0] + list(range(1, len(times), chunk))
    chunks = [np.arange(a, b) for a, b in zip(starts, starts[1:] + [len(times)]) if b > a]
    with Renderer(width, height, samples, backend) as renderer, \
            ThreadPoolExecutor(1, thread_name_prefix="viewer-morph") as compute, \
            ThreadPoolExecutor(encoders, thread_name_prefix="viewer-png") as encode, \
            tqdm(total=len(times), disable=not progress, unit="frame", desc="rendering") as bar:
        scene = renderer.upload(model, style)
        normals_of = scene._items[0].normals_of
        buffers = [bytearray(width * height * 3) for _ in range(encoders + 1)]
        pending: collections.deque[Future[pathlib.Path]] = collections.deque()
        try:
            colored = model.colors is not None
            upcoming = compute.submit(_frame_data, m, times[chunks[0]], normals_of, style.axis, colored)
            with renderer._current():  # held for the whole loop: no context switch per frame
                for c, frames in enumerate(chunks):
                    vertices, normals, axes, colors = upcoming.result()
                    if c + 1 < len(chunks):
                        upcoming = compute.submit(_frame_data, m, times[chunks[c + 1]], normals_of, style.axis,
                                                  colored)
                    for k, i in enumerate(frames):
                        if len(pending) == len(buffers):  # the oldest buffer is free once its frame is written
                            pending.popleft().result()
                            bar.update(1)
                        scene.set_vertices(vertices[k], normals=None if normals is None else normals[k])
                        if axes is not None:
                            scene.set_axis(axes[0][k], axes[1][k])
                        if colors is not None:
                            scene.set_colors(colors[k])
                        buffer = buffers[i % len(buffers)]
                        renderer._draw(scene, camera)
                        renderer._read_rgb_into(buffer)
                        pending.append(encode.submit(_write_frame, buffer, width, height, paths[i]))
            while pending:
                pending.popleft().result()
                bar.update(1)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
    return paths
