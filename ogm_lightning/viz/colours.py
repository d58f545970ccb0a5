"""Colours of OGM pictures: occupancy (viridis) and semantic maps, the ego outline, and the
array helpers every picture starts from (tensors / floats -> ``uint8`` RGB).

* **Occupancy** (pignistic probability in [0, 1]) uses matplotlib's perceptual ``viridis``, as the
  study's figures do: ``0`` free -> dark blue ``(68, 1, 84)``, ``0.5`` unknown -> green/teal
  ``(33, 145, 140)``, ``1`` occupied -> yellow ``(253, 231, 37)``. Non-finite values are drawn
  magenta ``(255, 0, 255)`` so a NaN in a prediction is seen, not hidden.
* **Semantic map** (study, appendix C): black free, teal unknown, cyan static, yellow vehicle,
  red pedestrian, green cyclist (:data:`SEMANTIC_COLORS`), from the argmax of the class
  probabilities or as a per-class intensity mix.
* **Ego vehicle**: a white outline one cell outside the ego footprint at the grid centre
  (:func:`draw_ego`), drawn on top so it is visible on predictions where the footprint blurs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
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
    length_m: float,
    width_m: float,
    cell_size: float,
) -> tuple[int, int, int, int]:
    """Cells ``(row0, row1, col0, col1)`` (half-open) of the ego footprint at the grid centre.

    The footprint comes from the data (the manifest, through the callbacks), never from here.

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
