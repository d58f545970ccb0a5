"""Layout of pictures: text labels (drawn by Pillow's ``ImageDraw``), which future steps a
figure shows, and tiles laid out in labelled rows and groups."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.viz.colours import BACKGROUND, RGB, TEXT_COLOR

FONT_PX = 10
"""Font size in pixels at label scale 1 (Pillow's built-in font, no font file needed)."""


# --------------------------------------------------------------------------- text
@lru_cache(maxsize=16)
def _font(scale: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=FONT_PX * scale)


@lru_cache(maxsize=16)
def _line_metrics(scale: int) -> tuple[int, int]:
    """``(top offset, line height)``: the same for every text of a scale, so labels align."""
    _, top, _, bottom = _font(scale).getbbox("ÁCgjy|(")
    return top, bottom - top


def text_size(text: str, scale: int = 1) -> tuple[int, int]:
    """``(height, width)`` in pixels of :func:`render_text` for ``text`` (the height is the line
    height of the scale, whatever the text)."""
    _, height = _line_metrics(scale)
    width = int(_font(scale).getlength(text)) if text else 0
    return height, width


def render_text(text: str, *, scale: int = 1) -> np.ndarray:
    """Boolean mask ``text_size(text, scale)`` of ``text`` drawn with Pillow's built-in font."""
    top, _ = _line_metrics(scale)
    h, w = text_size(text, scale)
    image = Image.new("L", (max(w, 1), h), 0)
    ImageDraw.Draw(image).text((0, -top), text, fill=255, font=_font(scale))
    return (np.asarray(image) >= 128)[:, :w]


def put_text(
    canvas: np.ndarray, text: str, row: int, col: int, *, scale: int = 1, color: RGB = TEXT_COLOR
) -> None:
    """Draw ``text`` into ``canvas`` ``(H, W, 3)`` in place, top-left corner at ``(row, col)`` (clipped)."""
    mask = render_text(text, scale=scale)
    h, w = canvas.shape[:2]
    r1, c1 = min(row + mask.shape[0], h), min(col + mask.shape[1], w)
    if r1 <= row or c1 <= col:
        return
    region = canvas[row:r1, col:c1]
    region[mask[: r1 - row, : c1 - col]] = color


# --------------------------------------------------------------------------- layout
def future_steps(num_future: int, every: int = 3, *, include_last: bool = True) -> list[int]:
    """The future steps (1-based) the study's figures show: 1, then every ``every``-th frame.

    ``future_steps(15) == [1, 3, 6, 9, 12, 15]`` (the study's Figure 4.9). With ``include_last``
    the final step is added when it is not already there, so a 5-frame validation horizon shows
    ``[1, 3, 5]``; ``every=1`` gives every step.
    """
    if every < 1:
        raise ConfigError(f"every must be >= 1, got {every}")
    if num_future < 1:
        return []
    steps = {1, *range(every, num_future + 1, every)}
    if include_last:
        steps.add(num_future)
    return sorted(steps)


def _label_scale(tile_h: int) -> int:
    return max(1, tile_h // 64)


def stack_images(
    images: Sequence[np.ndarray], *, sep: int = 6, axis: int = 0, background: RGB = BACKGROUND
) -> np.ndarray:
    """Concatenate RGB images along rows (``axis=0``) or columns (``axis=1``) with ``sep``-pixel
    gaps, padding the other side with ``background``."""
    if not images:
        raise ShapeError("stack_images: no images")
    other = 1 - axis
    size = max(im.shape[other] for im in images)
    parts: list[np.ndarray] = []
    for i, im in enumerate(images):
        if im.shape[other] < size:
            pad_shape = list(im.shape)
            pad_shape[other] = size - im.shape[other]
            im = np.concatenate([im, np.full(pad_shape, background, dtype=np.uint8)], axis=other)
        if i:
            gap_shape = list(im.shape)
            gap_shape[axis] = sep
            parts.append(np.full(gap_shape, background, dtype=np.uint8))
        parts.append(im)
    return np.concatenate(parts, axis=axis)


def tile_grid(
    rows: Sequence[Sequence[np.ndarray]],
    *,
    row_labels: Sequence[str] | None = None,
    col_labels: Mapping[int, Sequence[str]] | None = None,
    group_starts: Sequence[int] = (),
    title: str | None = None,
    sep: int = 2,
    group_sep: int | None = None,
    label_scale: int | None = None,
    background: RGB = BACKGROUND,
) -> np.ndarray:
    """Lay out rows of equally sized RGB tiles ``(h, w, 3)`` on one canvas.

    Args:
        rows: tiles per row (rows may hold different numbers of tiles; they are left-aligned).
        row_labels: one label per row, drawn left of the row (``None``: no label column).
        col_labels: ``{row index: labels}``: a header line of column labels above that row.
        group_starts: rows that start a new group: an extra gap of ``group_sep`` above them.
        title: a line of text above everything.
        sep: pixels of ``background`` between tiles and rows.
        group_sep: the extra gap between groups (default ``4 * sep``).
        label_scale: font scale (default: one per 64 pixels of tile height).

    Returns:
        ``(H, W, 3)`` uint8.
    """
    tiles = [t for r in rows for t in r]
    if not tiles:
        raise ShapeError("tile_grid: no tiles")
    th, tw = tiles[0].shape[:2]
    if any(t.shape != (th, tw, 3) for t in tiles):
        raise ShapeError(
            f"tile_grid: tiles must all be ({th}, {tw}, 3); got {sorted({t.shape for t in tiles})}"
        )
    col_labels = dict(col_labels or {})
    fs = label_scale or _label_scale(th)
    pad = 2 * fs
    line_h = text_size("", fs)[0] + 2 * pad
    group_sep = 4 * sep if group_sep is None else group_sep
    label_w = 0
    if row_labels is not None:
        label_w = max((text_size(s, fs)[1] for s in row_labels), default=0) + 2 * pad
    ncol = max(len(r) for r in rows)
    width = label_w + ncol * tw + (ncol + 1) * sep
    starts = {i for i in group_starts if i > 0}
    height = sep + (line_h if title else 0)
    for i in range(len(rows)):
        height += (group_sep if i in starts else 0) + (line_h if i in col_labels else 0)
        height += th + sep
    canvas = np.full((height, width, 3), background, dtype=np.uint8)
    y = sep
    if title:
        put_text(canvas, title, y + pad, sep + pad, scale=fs)
        y += line_h
    for i, row in enumerate(rows):
        y += group_sep if i in starts else 0
        if i in col_labels:
            for j, s in enumerate(col_labels[i]):
                x = label_w + sep + j * (tw + sep)
                tw_text = text_size(s, fs)[1]
                put_text(canvas, s, y + pad, x + max((tw - tw_text) // 2, 0), scale=fs)
            y += line_h
        if row_labels is not None:
            put_text(canvas, row_labels[i], y + (th - text_size("", fs)[0]) // 2, pad, scale=fs)
        for j, tile in enumerate(row):
            x = label_w + sep + j * (tw + sep)
            canvas[y : y + th, x : x + tw] = tile
        y += th + sep
    return canvas
