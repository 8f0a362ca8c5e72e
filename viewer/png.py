"""PNG writing (fast enough to keep up with the renderer) and reading, with atomic file writes."""

import os
import pathlib
import struct
import threading
import zlib

import numpy as np
from zlib_ng import zlib_ng

from . import constants

#: PNG colour types by channel count: grey, RGB, RGBA.
_COLOR_TYPES = {1: 0, 3: 2, 4: 6}


def _chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _filtered(pixels):
    """PNG scanlines with the "up" filter (type 2): each byte minus the byte above, mod 256.

    ``pixels`` (h, w, c) uint8 may be any strided view (a flipped, alpha-less readback):
    this is the one copy it goes through.
    """
    h, w, c = pixels.shape
    out = np.empty((h, 1 + w * c), dtype=np.uint8)
    out[:, 0] = 2
    body = out[:, 1:].reshape(h, w, c)
    if not np.shares_memory(body, out):
        raise AssertionError("scanline view must not copy")
    body[0] = pixels[0]
    np.subtract(pixels[1:], pixels[:-1], out=body[1:])
    return out


def encode_png(image, level=constants.PNG_LEVEL):
    """PNG bytes of ``image``: (h, w) grey, (h, w, 3) RGB or (h, w, 4) RGBA, uint8, top row first.

    Scanlines use the "up" filter and zlib's run-length strategy at ``level``: several
    times faster than the usual adaptive filtering at level 6, and a little larger. The
    stream is deflated by zlib-ng (python-zlib-ng), a drop-in zlib whose run-length
    matching is about 4x faster than the standard library's on rendered frames (a 1080p
    frame in 3 ms, not 15), which lets encoding keep up with drawing.
    """
    pixels = np.asarray(image)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in _COLOR_TYPES or 0 in pixels.shape:
        raise ValueError(f"image must be (h, w), (h, w, 3) or (h, w, 4) uint8, got {pixels.shape} {pixels.dtype}")
    h, w, c = pixels.shape
    compressor = zlib_ng.compressobj(level, zlib_ng.DEFLATED, 15, 9, zlib_ng.Z_RLE)
    data = compressor.compress(_filtered(pixels)) + compressor.flush()
    header = struct.pack(">IIBBBBB", w, h, 8, _COLOR_TYPES[c], 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")


def write_atomic(path, data):
    """Write ``data`` (bytes) to ``path`` under a temporary name in the same folder, then
    rename it, so readers never see a partial file. Returns the path."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_png(path, image):
    """Write ``image`` (see :func:`encode_png`) to ``path`` atomically; returns the path."""
    return write_atomic(path, encode_png(image))


def read_png(path):
    """``(h, w, 3) uint8`` RGB pixels of an image file (any format Pillow reads)."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))
