"""The study's figures: the prediction grid (Figure 4.9), rollout frames for GIFs, and the files.

Layout of :func:`prediction_grid`: row 1 the observed input frames ``t = -τ+1 … 0``; then ground
truth and one row per prediction for future steps 1, 3, 6, 9, … (every third frame and the last,
:func:`~ogm_lightning.viz.layout.future_steps`), separated by thin white gaps, with optional
labels.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.viz.colours import as_numpy, draw_ego, to_rgb, upscale
from ogm_lightning.viz.layout import future_steps, tile_grid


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
