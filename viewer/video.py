"""Videos of rendered frames: MP4 through imageio-ffmpeg, GIF (Pillow) where it is missing."""

import os
import pathlib
import warnings

import numpy as np

from . import constants
from .sheet import as_image

#: Suffixes written as GIF; any other goes to ffmpeg, which picks the container from it.
GIF_SUFFIXES = (".gif",)


def _ffmpeg():
    """The ``imageio_ffmpeg`` module, or None when it is not installed."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg


def _even(image):
    """``image`` padded by repeating its last row and column to even sides (yuv420p needs them)."""
    h, w = image.shape[:2]
    return np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if (h % 2 or w % 2) else image


def _frames(frames_or_paths):
    size = None
    for item in frames_or_paths:
        image = as_image(item)
        if size is None:
            size = image.shape
        elif image.shape != size:
            raise ValueError(f"every frame must have the same size: {image.shape[:2]} after {size[:2]}")
        yield image


def _write_mp4(ffmpeg, frames, path, fps):
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    writer = None
    try:
        for image in frames:
            image = np.ascontiguousarray(_even(image))
            if writer is None:
                writer = ffmpeg.write_frames(str(tmp), (image.shape[1], image.shape[0]), fps=fps, codec="libx264",
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p", quality=None,
                                             macro_block_size=1, ffmpeg_log_level="error",
                                             output_params=["-crf", "18", "-threads", str(constants.VIDEO_THREADS)])
                writer.send(None)
            writer.send(image)
        if writer is None:
            raise ValueError("no frames for the video")
        writer.close()
        writer = None
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.close()
        tmp.unlink(missing_ok=True)


def _write_gif(frames, path, fps):
    from PIL import Image

    pictures = []
    for image in frames:
        picture = Image.fromarray(image)
        if picture.width > constants.GIF_MAX_WIDTH:
            scale = constants.GIF_MAX_WIDTH / picture.width
            picture = picture.resize((constants.GIF_MAX_WIDTH, max(1, round(picture.height * scale))), Image.LANCZOS)
        pictures.append(picture.quantize(colors=255, method=Image.Quantize.MEDIANCUT))
    if not pictures:
        raise ValueError("no frames for the video")
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.gif")
    try:
        pictures[0].save(tmp, save_all=True, append_images=pictures[1:], duration=round(1000 / fps), loop=0)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_video(frames_or_paths, path, fps=24):
    """Write frames (image arrays or file paths, all one size) as a video; returns the path written.

    ``path`` ending in ``.mp4`` (or another container ffmpeg knows) is written with H.264
    through imageio-ffmpeg (odd sides are padded to even). Where imageio-ffmpeg is not
    installed, or ``path`` ends in ``.gif``, an animated GIF is written instead, at
    ``path`` with the suffix ``.gif`` and at most :data:`constants.GIF_MAX_WIDTH` pixels
    wide; a RuntimeWarning says so in the first case. Check the suffix of the returned path.
    """
    path = pathlib.Path(path)
    fps = float(fps)
    if not fps > 0.0:
        raise ValueError(f"fps must be positive, got {fps}")
    ffmpeg = None if path.suffix.lower() in GIF_SUFFIXES else _ffmpeg()
    if ffmpeg is None:
        if path.suffix.lower() not in GIF_SUFFIXES:
            warnings.warn(f"imageio-ffmpeg is not installed: writing a GIF instead of {path.name} "
                          "(pip install imageio-ffmpeg for MP4)", RuntimeWarning, stacklevel=2)
            path = path.with_suffix(".gif")
        _write_gif(_frames(frames_or_paths), path, fps)
    else:
        _write_mp4(ffmpeg, _frames(frames_or_paths), path, fps)
    return path
