"""Contact sheets: images in a grid with labels, and saving them."""

import pathlib

import numpy as np

from .png import read_png, write_png


def as_image(image):
    """``(h, w, 3) uint8`` from an image array ((h, w) grey, RGB or RGBA) or an image file path."""
    if isinstance(image, (str, pathlib.Path)):
        return read_png(image)
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {a.dtype}")
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or 0 in a.shape:
        raise ValueError(f"images must be (h, w), (h, w, 3) or (h, w, 4), got {a.shape}")
    return a[:, :, :3]


def text_mask(text, scale=1):
    """``(h, w) float64`` coverage in [0, 1] of ``text`` in Pillow's built-in bitmap font,
    enlarged ``scale`` times by pixel repetition (the same pixels on every machine).
    Characters outside Latin-1 are drawn as ``?``."""
    from PIL import Image, ImageDraw, ImageFont

    text = text.encode("latin-1", "replace").decode("latin-1")
    font = ImageFont.load_default_imagefont()
    left, top, right, bottom = font.getbbox(text or " ")
    canvas = Image.new("L", (max(right - left, 1), max(bottom - top, 1)), 0)
    ImageDraw.Draw(canvas).text((-left, -top), text, fill=255, font=font)
    mask = np.asarray(canvas, dtype=np.float64) / 255.0
    return np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)


def draw_text(image, text, x, y, color=(0, 0, 0), scale=1):
    """Draw ``text`` into ``image`` (h, w, 3) uint8 in place, its top-left corner at (x, y);
    clipped at the image's edges."""
    mask = text_mask(text, scale)
    h, w = image.shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + mask.shape[1], w), min(y + mask.shape[0], h)
    if x1 <= x0 or y1 <= y0:
        return image
    m = mask[y0 - y:y1 - y, x0 - x:x1 - x, None]
    region = image[y0:y1, x0:x1].astype(np.float64)
    image[y0:y1, x0:x1] = np.round(region * (1.0 - m) + np.asarray(color, dtype=np.float64) * m).astype(np.uint8)
    return image


def _fit(image, cell):
    """``image`` scaled (aspect kept) to fit ``cell`` (w, h), when it does not already."""
    from PIL import Image

    h, w = image.shape[:2]
    if (w, h) == tuple(cell):
        return image
    s = min(cell[0] / w, cell[1] / h)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return np.asarray(Image.fromarray(image).resize(size, Image.LANCZOS))


#: The shape a contact sheet is laid out towards (width over height): a screen's.
SHEET_ASPECT = 16 / 9


def sheet_columns(count, cell_aspect, most=6, aspect=SHEET_ASPECT):
    """Images per row for a contact sheet of ``count`` cells of ``cell_aspect`` (width over
    height, labels included), at most ``most``: of the layouts whose last row is at least
    half full (a row of a few images under full ones reads as a gap), the one whose sheet
    is nearest ``aspect`` in ratio, the wider of two as near (9 frames of 16:9: 3 x 3, not 6
    and 3; 11: 4, 4 and 3).

    Raises ValueError when ``count`` or ``most`` is not a whole number of at least 1, or
    ``cell_aspect`` is not positive.
    """
    for name, value in (("count", count), ("most", most)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a whole number of at least 1, got {value!r}")
    if not np.isfinite(cell_aspect) or cell_aspect <= 0:
        raise ValueError(f"cell_aspect must be positive, got {cell_aspect!r}")
    best = None
    for columns in range(min(int(most), int(count)), 0, -1):  # ties: the wider, read across
        rows = -(-count // columns)
        last = count - (rows - 1) * columns
        if rows > 1 and 2 * last < columns:
            continue
        miss = abs(np.log(columns * cell_aspect / rows / aspect))
        if best is None or miss < best[0] - 1e-9:
            best = (miss, columns)
    return best[1]


def contact_sheet(images, columns, labels=None, cell_size=None, pad=8, background=(255, 255, 255),
                  text_color=(25, 25, 25), label_scale=None, title=None):
    """Images in a grid, row by row, each with its label underneath.

    Parameters
    ----------
    images : sequence of image arrays ((h, w), (h, w, 3) or (h, w, 4) uint8) or file paths
    columns : int, images per row, or "auto": as many as lay the sheet out nearest 16:9 with
        its last row at least half full, at most 6 (:func:`sheet_columns`)
    labels : sequence of str, one per image, or None
    cell_size : (w, h) each image is scaled to fit (aspect kept), default the largest image
    pad : pixels around and between cells
    background, text_color : RGB uint8 triples
    label_scale : integer enlargement of the bitmap font (11 px tall), default one per 200 px
        of cell height, at least 1
    title : str drawn above the grid, or None

    Returns
    -------
    (H, W, 3) uint8
    """
    images = [as_image(im) for im in images]
    if not images:
        raise ValueError("no images for the contact sheet")
    if columns != "auto" and (isinstance(columns, bool) or not isinstance(columns, (int, np.integer)) or columns < 1):
        raise ValueError(f"columns must be a whole number of at least 1 or \"auto\", got {columns!r}")
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"got {len(labels)} labels for {len(images)} images")
    if cell_size is None:
        cell = (max(im.shape[1] for im in images), max(im.shape[0] for im in images))
    else:
        cell = tuple(int(c) for c in cell_size)
    images = [_fit(im, cell) for im in images]
    scale = label_scale or max(1, cell[1] // 200)
    label_h = (text_mask("Ag", scale).shape[0] + pad // 2) if labels is not None else 0
    title_h = (text_mask("Ag", scale).shape[0] + pad) if title else 0
    if columns == "auto":
        columns = sheet_columns(len(images), (cell[0] + pad) / (cell[1] + label_h + pad))
    columns = min(columns, len(images))
    rows = -(-len(images) // columns)
    width = columns * cell[0] + (columns + 1) * pad
    height = title_h + rows * (cell[1] + label_h) + (rows + 1) * pad
    sheet = np.empty((height, width, 3), dtype=np.uint8)
    sheet[:] = np.asarray(background, dtype=np.uint8)
    if title:
        draw_text(sheet, title, pad, pad, text_color, scale)
    for k, im in enumerate(images):
        r, c = divmod(k, columns)
        x = pad + c * (cell[0] + pad)
        y = title_h + pad + r * (cell[1] + label_h + pad)
        h, w = im.shape[:2]
        ox, oy = x + (cell[0] - w) // 2, y + (cell[1] - h) // 2
        sheet[oy:oy + h, ox:ox + w] = im
        if labels is not None:
            text_w = text_mask(labels[k], scale).shape[1]
            draw_text(sheet, labels[k], x + max(0, (cell[0] - text_w) // 2), y + cell[1] + pad // 2, text_color, scale)
    return sheet


def save_image(image, path):
    """Write an image array (or contact sheet) to ``path`` as PNG, atomically; returns the path."""
    return write_png(path, as_image(image))
