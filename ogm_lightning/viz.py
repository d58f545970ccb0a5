"""Pictures of OGM sequences: colour maps, the study's prediction grid, rollout GIFs, curve plots.

Pure functions: arrays in, ``uint8`` RGB arrays ``(H, W, 3)`` out (or files, for the ``save_*``
helpers). Nothing here knows about Lightning or a logger; the callbacks only choose what to draw
and when. Torch tensors are accepted wherever an array is (they are detached and copied to numpy).

Colours
-------
* **Occupancy** (pignistic probability in [0, 1]) uses matplotlib's perceptual ``viridis``, as the
  study's figures do: ``0`` free → dark blue ``(68, 1, 84)``, ``0.5`` unknown → green/teal
  ``(33, 145, 140)``, ``1`` occupied → yellow ``(253, 231, 37)``. Non-finite values are drawn
  magenta ``(255, 0, 255)`` so a NaN in a prediction is seen, not hidden.
* **Semantic map** (study, appendix C): black free, teal unknown, cyan static, yellow vehicle,
  red pedestrian, green cyclist (:data:`SEMANTIC_COLORS`), from the argmax of the class
  probabilities or as a per-class intensity mix.
* **Ego vehicle**: a white outline one cell outside the ego footprint at the grid centre
  (:func:`draw_ego`), drawn on top so it is visible on predictions where the footprint blurs.

Layout of :func:`prediction_grid` (the study's Figure 4.9): row 1 the observed input frames
``t = -τ+1 … 0``; then ground truth and one row per prediction for future steps 1, 3, 6, 9, …
(every third frame and the last, :func:`future_steps`), separated by thin white gaps, with optional pixel-font
labels (no matplotlib involved). :func:`horizon_curve_plot` is the one function that uses
matplotlib (Agg canvas, no pyplot state).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError, ShapeError

RGB = tuple[int, int, int]

SEMANTIC_COLORS: dict[str, RGB] = {
    "free": (0, 0, 0),
    "unknown": (0, 128, 128),
    "static": (0, 255, 255),
    "vehicle": (255, 255, 0),
    "pedestrian": (255, 0, 0),
    "cyclist": (0, 255, 0),
}
"""Colour of each semantic class in a semantic map (the study's appendix C legend)."""

NAN_COLOR: RGB = (255, 0, 255)
EGO_COLOR: RGB = (255, 255, 255)
BACKGROUND: RGB = (255, 255, 255)
TEXT_COLOR: RGB = (0, 0, 0)

EGO_FOOTPRINT_M: tuple[float, float] = (4.6, 1.9)
"""Default ego footprint ``(length, width)`` in metres (the evidential world's default)."""

SEMANTIC_MODES = ("argmax", "intensity")


# --------------------------------------------------------------------------- helpers
def as_numpy(x: Any) -> np.ndarray:
    """A numpy array from an array-like or a torch tensor (detached, on the CPU)."""
    if hasattr(x, "detach"):
        x = x.detach()
        if hasattr(x, "float") and str(getattr(x, "dtype", "")) in (
            "torch.bfloat16",
            "torch.float16",
        ):
            x = x.float()
        x = x.cpu().numpy()
    return np.asarray(x)


def _is_rgb(a: np.ndarray) -> bool:
    return a.dtype == np.uint8 and a.ndim >= 3 and a.shape[-1] == 3


def to_rgb(frames: Any) -> np.ndarray:
    """Frames as RGB: uint8 ``(..., H, W, 3)`` pass through; floats ``(..., H, W)`` in [0, 1] are
    coloured with :func:`occupancy_rgb`."""
    a = as_numpy(frames)
    return a if _is_rgb(a) else occupancy_rgb(a)


# --------------------------------------------------------------------------- colour maps
@lru_cache(maxsize=4)
def _colormap_lut(name: str) -> np.ndarray:
    from matplotlib import colormaps

    lut = colormaps[name](np.linspace(0.0, 1.0, 256), bytes=True)[:, :3]
    return np.ascontiguousarray(lut, dtype=np.uint8)


def occupancy_rgb(grid: Any, *, cmap: str = "viridis") -> np.ndarray:
    """Colour occupancy probabilities.

    Args:
        grid: ``(..., H, W)`` float, 0 free, 0.5 unknown, 1 occupied; values outside [0, 1] are
            clipped, non-finite values drawn :data:`NAN_COLOR`.
        cmap: a matplotlib colour map name (default ``viridis``: dark blue → green → yellow).

    Returns:
        ``(..., H, W, 3)`` uint8.
    """
    a = as_numpy(grid).astype(np.float64, copy=False)
    finite = np.isfinite(a)
    idx = np.rint(np.clip(np.where(finite, a, 0.0), 0.0, 1.0) * 255).astype(np.intp)
    out = _colormap_lut(cmap)[idx]
    if not finite.all():
        out[~finite] = NAN_COLOR
    return out


def semantic_rgb(
    probs: Any,
    channels: Sequence[str] = SEMANTIC_CLASSES,
    *,
    mode: str = "argmax",
    min_prob: float | None = None,
) -> np.ndarray:
    """One RGB semantic map from per-class maps.

    Args:
        probs: ``(..., C, H, W)`` float in [0, 1]: one-hot labels or class probabilities, the
            ``C`` axis ordered as ``channels``.
        channels: names of the ``C`` classes, each in :data:`SEMANTIC_COLORS`.
        mode: ``argmax``: each cell takes the colour of its most probable class;
            ``intensity``: the colours mixed by probability, ``sum_c p_c * colour_c`` clipped to
            255 (faint classes show as dim colours; a softmax head gives a convex mix).
        min_prob: ``argmax`` only: cells whose largest probability is below it are drawn black
            (free). Default 0 with all six classes, 0.5 with a subset (so cells that belong to
            none of the drawn classes stay black rather than taking the least unlikely one).

    Returns:
        ``(..., H, W, 3)`` uint8.
    """
    a = as_numpy(probs).astype(np.float32, copy=False)
    names = list(channels)
    unknown = [c for c in names if c not in SEMANTIC_COLORS]
    if unknown:
        raise ConfigError(
            f"semantic_rgb: no colour for channels {unknown}; semantic classes: {list(SEMANTIC_COLORS)}"
        )
    if a.ndim < 3 or a.shape[-3] != len(names):
        raise ShapeError(
            f"semantic_rgb: probs must be (..., C, H, W) with C = {len(names)} ({names}); got {a.shape}"
        )
    if mode not in SEMANTIC_MODES:
        raise ConfigError(f"semantic_rgb: mode must be one of {SEMANTIC_MODES}, got {mode!r}")
    a = np.nan_to_num(a, nan=0.0)
    palette = np.array([SEMANTIC_COLORS[c] for c in names], dtype=np.float32)  # (C, 3)
    if mode == "intensity":
        mix = np.einsum("...chw,ck->...hwk", np.clip(a, 0.0, 1.0), palette)
        return np.clip(np.rint(mix), 0, 255).astype(np.uint8)
    if min_prob is None:
        min_prob = 0.0 if set(SEMANTIC_CLASSES) <= set(names) else 0.5
    winner = np.argmax(a, axis=-3)
    out = palette.astype(np.uint8)[winner]
    if min_prob > 0:
        out[np.max(a, axis=-3) < min_prob] = SEMANTIC_COLORS["free"]
    return out


# --------------------------------------------------------------------------- ego vehicle
def ego_box(
    grid_shape: tuple[int, int],
    *,
    length_m: float = EGO_FOOTPRINT_M[0],
    width_m: float = EGO_FOOTPRINT_M[1],
    cell_size: float = 1 / 3,
) -> tuple[int, int, int, int]:
    """Cells ``(row0, row1, col0, col1)`` (half-open) of the ego footprint at the grid centre.

    Same rule as the data's footprint: cells whose centre lies within ``length/2`` ahead/behind
    (columns, the ego drives to the right) and ``width/2`` left/right (rows) of the centre.
    """
    h, w = grid_shape

    def span(n: int, half: float) -> tuple[int, int]:
        lo = math.ceil(n / 2 - half / cell_size - 0.5 - 1e-9)
        hi = math.floor(n / 2 + half / cell_size - 0.5 + 1e-9) + 1
        return max(lo, 0), min(max(hi, lo + 1), n)

    r0, r1 = span(h, width_m / 2)
    c0, c1 = span(w, length_m / 2)
    return r0, r1, c0, c1


def draw_ego(rgb: Any, box: tuple[int, int, int, int], *, color: RGB = EGO_COLOR) -> np.ndarray:
    """Copy of ``rgb`` ``(..., H, W, 3)`` with a one-cell outline drawn just outside ``box``.

    The footprint's own cells are left as they are (the data paints the ego occupied / vehicle),
    so the outline shows where the ego is even when a prediction blurs it away.
    """
    out = np.array(to_rgb(rgb), copy=True)
    h, w = out.shape[-3:-1]
    r0, r1, c0, c1 = box
    ra, rb, ca, cb = max(r0 - 1, 0), min(r1 + 1, h), max(c0 - 1, 0), min(c1 + 1, w)
    col = np.asarray(color, dtype=np.uint8)
    if r0 - 1 >= 0:
        out[..., r0 - 1, ca:cb, :] = col
    if r1 < h:
        out[..., r1, ca:cb, :] = col
    if c0 - 1 >= 0:
        out[..., ra:rb, c0 - 1, :] = col
    if c1 < w:
        out[..., ra:rb, c1, :] = col
    return out


def upscale(rgb: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour enlargement of ``(..., H, W, 3)`` by an integer ``factor``."""
    if factor <= 1:
        return rgb
    return np.repeat(np.repeat(rgb, factor, axis=-3), factor, axis=-2)


# --------------------------------------------------------------------------- pixel font
# 5 x 7 glyphs, rows top to bottom. Text is drawn upper-case; an unknown character shows as "?".
_GLYPHS: dict[str, str] = {
    "A": "01110 10001 10001 11111 10001 10001 10001",
    "B": "11110 10001 10001 11110 10001 10001 11110",
    "C": "01110 10001 10000 10000 10000 10001 01110",
    "D": "11110 10001 10001 10001 10001 10001 11110",
    "E": "11111 10000 10000 11110 10000 10000 11111",
    "F": "11111 10000 10000 11110 10000 10000 10000",
    "G": "01110 10001 10000 10111 10001 10001 01111",
    "H": "10001 10001 10001 11111 10001 10001 10001",
    "I": "01110 00100 00100 00100 00100 00100 01110",
    "J": "00111 00010 00010 00010 00010 10010 01100",
    "K": "10001 10010 10100 11000 10100 10010 10001",
    "L": "10000 10000 10000 10000 10000 10000 11111",
    "M": "10001 11011 10101 10101 10001 10001 10001",
    "N": "10001 10001 11001 10101 10011 10001 10001",
    "O": "01110 10001 10001 10001 10001 10001 01110",
    "P": "11110 10001 10001 11110 10000 10000 10000",
    "Q": "01110 10001 10001 10001 10101 10010 01101",
    "R": "11110 10001 10001 11110 10100 10010 10001",
    "S": "01111 10000 10000 01110 00001 00001 11110",
    "T": "11111 00100 00100 00100 00100 00100 00100",
    "U": "10001 10001 10001 10001 10001 10001 01110",
    "V": "10001 10001 10001 10001 10001 01010 00100",
    "W": "10001 10001 10001 10101 10101 10101 01010",
    "X": "10001 10001 01010 00100 01010 10001 10001",
    "Y": "10001 10001 01010 00100 00100 00100 00100",
    "Z": "11111 00001 00010 00100 01000 10000 11111",
    "0": "01110 10001 10011 10101 11001 10001 01110",
    "1": "00100 01100 00100 00100 00100 00100 01110",
    "2": "01110 10001 00001 00010 00100 01000 11111",
    "3": "11111 00010 00100 00010 00001 10001 01110",
    "4": "00010 00110 01010 10010 11111 00010 00010",
    "5": "11111 10000 11110 00001 00001 10001 01110",
    "6": "00110 01000 10000 11110 10001 10001 01110",
    "7": "11111 00001 00010 00100 01000 01000 01000",
    "8": "01110 10001 10001 01110 10001 10001 01110",
    "9": "01110 10001 10001 01111 00001 00010 01100",
    " ": "00000 00000 00000 00000 00000 00000 00000",
    "=": "00000 00000 11111 00000 11111 00000 00000",
    "-": "00000 00000 00000 11111 00000 00000 00000",
    "+": "00000 00100 00100 11111 00100 00100 00000",
    ".": "00000 00000 00000 00000 00000 01100 01100",
    ",": "00000 00000 00000 00000 01100 00100 01000",
    ":": "00000 01100 01100 00000 01100 01100 00000",
    "/": "00000 00001 00010 00100 01000 10000 00000",
    "_": "00000 00000 00000 00000 00000 00000 11111",
    "(": "00010 00100 01000 01000 01000 00100 00010",
    ")": "01000 00100 00010 00010 00010 00100 01000",
    "#": "01010 01010 11111 01010 11111 01010 01010",
    "%": "11000 11001 00010 00100 01000 10011 00011",
    "?": "01110 10001 00001 00010 00100 00000 00100",
}
GLYPH_W, GLYPH_H = 5, 7


@cache
def _glyph(ch: str) -> np.ndarray:
    rows = _GLYPHS.get(ch, _GLYPHS["?"]).split()
    return np.array([[c == "1" for c in r] for r in rows], dtype=bool)


def text_size(text: str, scale: int = 1) -> tuple[int, int]:
    """``(height, width)`` in pixels of :func:`render_text` for ``text``."""
    n = len(text)
    return GLYPH_H * scale, max(0, (GLYPH_W + 1) * n - 1) * scale


def render_text(text: str, *, scale: int = 1) -> np.ndarray:
    """Boolean mask ``(7·scale, (6·len − 1)·scale)`` of ``text`` in the built-in 5×7 font."""
    h, w = text_size(text, 1)
    mask = np.zeros((h, max(w, 0)), dtype=bool)
    for i, ch in enumerate(text.upper()):
        mask[:, i * (GLYPH_W + 1) : i * (GLYPH_W + 1) + GLYPH_W] = _glyph(ch)
    return upscale(mask[..., None], scale)[..., 0] if scale > 1 else mask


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
    line_h = GLYPH_H * fs + 2 * pad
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
            put_text(canvas, row_labels[i], y + (th - GLYPH_H * fs) // 2, pad, scale=fs)
        for j, tile in enumerate(row):
            x = label_w + sep + j * (tw + sep)
            canvas[y : y + th, x : x + tw] = tile
        y += th + sep
    return canvas


def _frames_rgb(
    frames: Any, name: str, ego: tuple[int, int, int, int] | None, scale: int
) -> np.ndarray:
    rgb = to_rgb(frames)
    if rgb.ndim != 4:
        raise ShapeError(
            f"{name} must be (T, H, W) floats or (T, H, W, 3) uint8; got {as_numpy(frames).shape}"
        )
    if ego is not None:
        rgb = draw_ego(rgb, ego)
    return upscale(rgb, scale)


def _named_preds(preds: Any) -> dict[str, Any]:
    if isinstance(preds, Mapping):
        if not preds:
            raise ShapeError("prediction_grid: preds is an empty mapping")
        return dict(preds)
    return {"pred": preds}


def prediction_grid(
    inputs: Any,
    target: Any,
    preds: Any,
    *,
    every: int = 3,
    steps: Sequence[int] | None = None,
    ego: tuple[int, int, int, int] | None = None,
    scale: int = 1,
    labels: bool = True,
    title: str | None = None,
    sep: int = 2,
) -> np.ndarray:
    """The study's figure for one sequence: inputs, then ground truth and predictions.

    Args:
        inputs: the ``τ`` observed frames, ``(τ, H, W)`` float occupancy in [0, 1] or
            ``(τ, H, W, 3)`` uint8 RGB (already coloured, e.g. by :func:`semantic_rgb`).
        target: the ground-truth future, ``(F, H, W)`` or ``(F, H, W, 3)``; index ``k − 1`` is step ``k``.
        preds: the predicted future, same form as ``target``; or a mapping ``{name: frames}`` for
            one row per model (e.g. ``{"l1": …, "ssim": …}`` as in the study's Figure 4.9).
        every: show step 1, every ``every``-th step and the last (:func:`future_steps`).
        steps: explicit 1-based steps to show instead (each <= ``F``).
        ego: ego footprint box (:func:`ego_box`) to outline on every tile; ``None`` draws none.
        scale: integer nearest-neighbour enlargement of each tile.
        labels: draw row labels (``INPUT``, ``GT``, the prediction names) and time headers
            (``t=-4`` … ``t=0`` above the inputs, ``t=1``, ``t=3`` … above the future).
        title: optional text line on top.
        sep: pixels between tiles.

    Returns:
        ``(H_img, W_img, 3)`` uint8. Without labels and title,
        ``H_img = (2 + n_preds)·(H·scale + sep) + sep + 4·sep`` and
        ``W_img = max(τ, n_steps)·(W·scale + sep) + sep``.
    """
    named = _named_preds(preds)
    inp = _frames_rgb(inputs, "inputs", ego, scale)
    gt = _frames_rgb(target, "target", ego, scale)
    prs = {k: _frames_rgb(v, f"preds[{k!r}]", ego, scale) for k, v in named.items()}
    n_future = gt.shape[0]
    for k, p in prs.items():
        if p.shape != gt.shape:
            raise ShapeError(
                f"prediction_grid: preds[{k!r}] has shape {p.shape}, target {gt.shape}"
            )
    if inp.shape[1:] != gt.shape[1:]:
        raise ShapeError(
            f"prediction_grid: inputs frames {inp.shape[1:]} differ from target frames {gt.shape[1:]}"
        )
    chosen = list(steps) if steps is not None else future_steps(n_future, every)
    bad = [s for s in chosen if not 1 <= s <= n_future]
    if bad:
        raise ConfigError(
            f"prediction_grid: steps {bad} outside 1..{n_future} (the predicted future)"
        )
    tau = inp.shape[0]
    rows = [
        list(inp),
        [gt[s - 1] for s in chosen],
        *[[p[s - 1] for s in chosen] for p in prs.values()],
    ]
    row_labels = ["INPUT", "GT", *[k.upper() for k in prs]] if labels else None
    col_labels = (
        {0: [f"t={t - tau + 1}" for t in range(tau)], 1: [f"t={s}" for s in chosen]}
        if labels
        else None
    )
    return tile_grid(
        rows, row_labels=row_labels, col_labels=col_labels, group_starts=(1,), title=title, sep=sep
    )


def rollout_frames(
    inputs: Any,
    target: Any,
    preds: Any,
    *,
    ego: tuple[int, int, int, int] | None = None,
    scale: int = 1,
    labels: bool = True,
    sep: int = 2,
) -> list[np.ndarray]:
    """GIF frames of a whole rollout: ground truth beside prediction(s), one frame per time step.

    Args:
        inputs: the ``τ`` observed frames, ``(τ, H, W)`` float or ``(τ, H, W, 3)`` uint8; during
            the context every panel shows them (labelled ``INPUT``).
        target: ground-truth future ``(F, H, W)`` or ``(F, H, W, 3)``.
        preds: predicted future in the same form, or ``{name: frames}`` for several panels.
        ego, scale, labels, sep: as in :func:`prediction_grid`.

    Returns:
        ``τ + F`` frames, each ``(h, w, 3)`` uint8 of the same size.
    """
    named = _named_preds(preds)
    inp = _frames_rgb(inputs, "inputs", ego, scale)
    gt = _frames_rgb(target, "target", ego, scale)
    prs = {k: _frames_rgb(v, f"preds[{k!r}]", ego, scale) for k, v in named.items()}
    for k, p in prs.items():
        if p.shape != gt.shape:
            raise ShapeError(f"rollout_frames: preds[{k!r}] has shape {p.shape}, target {gt.shape}")
    tau = inp.shape[0]
    names = ["GT", *[k.upper() for k in prs]]
    frames: list[np.ndarray] = []
    for t in range(tau + gt.shape[0]):
        if t < tau:
            panels = [inp[t]] * len(names)
            heads = ["INPUT"] * len(names)
        else:
            panels = [gt[t - tau], *[p[t - tau] for p in prs.values()]]
            heads = names
        step = t - tau + 1
        title = f"t={step}" if labels else None
        frames.append(
            tile_grid(
                [panels],
                col_labels={0: heads} if labels else None,
                title=title,
                sep=sep,
            )
        )
    return frames


# --------------------------------------------------------------------------- files
def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write ``rgb`` ``(H, W, 3)`` uint8 as PNG (parent folders created); returns the path."""
    import imageio.v3 as iio

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(p, np.ascontiguousarray(rgb, dtype=np.uint8), extension=".png")
    return p


def save_gif(
    path: str | Path, frames: Sequence[np.ndarray], *, fps: float = 2.0, loop: int = 0
) -> Path:
    """Write frames ``(h, w, 3)`` uint8 as an animated GIF looping ``loop`` times (0: forever)."""
    import imageio.v3 as iio

    if not frames:
        raise ShapeError("save_gif: no frames")
    if fps <= 0:
        raise ConfigError(f"save_gif: fps must be > 0, got {fps}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack([np.ascontiguousarray(f, dtype=np.uint8) for f in frames])
    iio.imwrite(p, stack, extension=".gif", duration=int(round(1000 / fps)), loop=loop)
    return p


# --------------------------------------------------------------------------- curves
def horizon_curve_plot(
    curves: Mapping[str, Mapping[str, Mapping[str, Any]]],
    *,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
    ylabels: Mapping[str, str] | None = None,
    title: str | None = None,
    dpi: int = 100,
    panel_size: tuple[float, float] = (3.6, 2.4),
) -> np.ndarray:
    """Metric against prediction step: a grid of panels, rendered with matplotlib (Agg canvas).

    Args:
        curves: ``{row: {metric: {series: values (T,)}}}``: one row of panels per ``row`` (e.g. a
            channel), one column per metric, one line per series (e.g. model and baseline);
            value ``i`` belongs to step ``i + 1``; non-finite values leave gaps. Panels missing
            from a row stay empty. A row named ``""`` gets no row label.
        styles: ``{series: matplotlib line kwargs}`` (``color``, ``linestyle`` …); a series
            keeps one colour in every panel.
        ylabels: ``{metric: column title}`` (default the metric name).
        title: figure title.
        dpi, panel_size: resolution and size (inches) of each panel.

    Panels whose series are all non-finite say ``n/a``.

    Returns:
        ``(H, W, 3)`` uint8 of the figure, about ``panel_size · (n_metrics, n_rows) · dpi``
        pixels plus the legend and title.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not curves or not any(curves.values()):
        raise ShapeError("horizon_curve_plot: no curves")
    styles = styles or {}
    ylabels = ylabels or {}
    metrics = list(dict.fromkeys(m for panels in curves.values() for m in panels))
    series = list(
        dict.fromkeys(s for panels in curves.values() for p in panels.values() for s in p)
    )
    colour = {label: f"C{i % 10}" for i, label in enumerate(series)}
    n_rows, n_cols = len(curves), len(metrics)
    legend_rows = math.ceil(len(series) / 4)
    extra = 0.35 * legend_rows + (0.45 if title else 0.0)
    fig = Figure(figsize=(panel_size[0] * n_cols, panel_size[1] * n_rows + extra), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    handles: dict[str, Any] = {}
    for r, (row, panels) in enumerate(curves.items()):
        for c, metric in enumerate(metrics):
            ax = axes[r, c]
            steps = 1
            drawn = False
            for label, values in panels.get(metric, {}).items():
                v = as_numpy(values).astype(np.float64).reshape(-1)
                steps = max(steps, v.size)
                drawn = drawn or bool(np.isfinite(v).any())
                kw = {
                    "color": colour[label],
                    "marker": "o",
                    "markersize": 3,
                    **styles.get(label, {}),
                }
                (line,) = ax.plot(np.arange(1, v.size + 1), v, label=label, **kw)
                handles.setdefault(label, line)
            if not drawn:  # e.g. AP of a class without positives: say so instead of a blank box
                ax.text(
                    0.5, 0.5, "n/a", ha="center", va="center", transform=ax.transAxes, color="0.5"
                )
            ax.set_xlim(0.5, steps + 0.5)
            if r == 0:
                ax.set_title(ylabels.get(metric, metric), fontsize="medium")
            if r == n_rows - 1:
                ax.set_xlabel("prediction step")
            if c == 0 and row:
                ax.set_ylabel(row)
            ax.grid(True, alpha=0.3)
            ax.xaxis.get_major_locator().set_params(integer=True)
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="lower center",
        ncol=min(max(len(handles), 1), 4),
        fontsize="small",
        frameon=False,
    )
    if title:
        fig.suptitle(title)
    height = fig.get_figheight()
    top = 1 - (0.45 / height if title else 0.0)
    fig.tight_layout(rect=(0, (0.35 * legend_rows + 0.1) / height, 1, top))
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)


__all__ = [
    "BACKGROUND",
    "EGO_COLOR",
    "EGO_FOOTPRINT_M",
    "NAN_COLOR",
    "SEMANTIC_COLORS",
    "as_numpy",
    "draw_ego",
    "ego_box",
    "future_steps",
    "horizon_curve_plot",
    "occupancy_rgb",
    "prediction_grid",
    "put_text",
    "render_text",
    "rollout_frames",
    "save_gif",
    "save_png",
    "semantic_rgb",
    "stack_images",
    "text_size",
    "tile_grid",
    "to_rgb",
    "upscale",
]
