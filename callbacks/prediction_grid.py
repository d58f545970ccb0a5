"""PredictionGrid: the study's figure (inputs, then ground truth and prediction every third future
frame) for a fixed, seeded set of sequences, every N epochs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import Callback

from ogm_lightning import viz
from ogm_lightning.callbacks import _common as common
from ogm_lightning.channels import OCCUPANCY, OCCUPANCY_THRESHOLDS
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics.registry import KernelOptions, metric_info

KEPT_COLOR = (0, 230, 0)
LOST_COLOR = (255, 30, 30)


def _grow(mask: np.ndarray) -> np.ndarray:
    """``(..., H, W)`` bool dilated by one cell (3 x 3, 8-neighbourhood)."""
    pad = [(0, 0)] * (mask.ndim - 2) + [(1, 1), (1, 1)]
    p = np.pad(mask, pad)
    h, w = mask.shape[-2:]
    out = np.zeros_like(mask)
    for dy in range(3):
        for dx in range(3):
            out |= p[..., dy : dy + h, dx : dx + w]
    return out


def outline_objects(
    rgb: np.ndarray,
    labels: np.ndarray,
    kept: np.ndarray,
    *,
    kept_color: tuple[int, int, int] = KEPT_COLOR,
    lost_color: tuple[int, int, int] = LOST_COLOR,
) -> np.ndarray:
    """Outline objects on frames: a one-cell ring around each, green when kept, red when lost.

    Args:
        rgb: ``(T, H, W, 3)`` uint8 frames (e.g. the coloured prediction).
        labels: ``(T, K, H, W)`` int object labels (0 background) as
            :meth:`~ogm_lightning.metrics.objects.ObjectRecallStats.objects` gives them.
        kept: ``(n + 1,)`` bool, ``kept[i]`` for object ``i``.

    Returns:
        a copy of ``rgb`` with the rings drawn just outside the objects (the cells under an
        object keep the prediction's colour); lost rings are drawn over kept ones.
    """
    if rgb.ndim != 4 or labels.ndim != 4 or labels.shape[0] != rgb.shape[0]:
        raise ShapeError(
            f"outline_objects: rgb (T, H, W, 3) and labels (T, K, H, W) must share T, H, W; got "
            f"{rgb.shape} and {labels.shape}"
        )
    out = rgb.copy()
    obj = labels > 0
    inside = obj.any(axis=1)
    flags = kept[labels]
    for mask, colour in ((obj & flags, kept_color), (obj & ~flags, lost_color)):
        ring = _grow(mask.any(axis=1)) & ~inside
        out[ring] = colour
    return out


class PredictionGrid(Callback):
    """Render inputs / ground truth / prediction of one channel for fixed sequences.

    Each rendering stacks one block per sequence (see :func:`ogm_lightning.viz.prediction_grid`):
    the ``context`` input frames, then ground truth and prediction for future steps 1, 3, 6, …
    It is written to ``<run_dir>/media/prediction_grid/<split>_epoch<NNN>.png`` and logged as
    ``<split>/prediction_grid`` (W&B image / TensorBoard image).

    Args:
        every_n_epochs: render after the validation of every N-th epoch (0: never during fit).
            ``validate`` renders once.
        num_sequences: sequences per image, drawn once with ``seed`` from ``split`` (so every epoch
            and every configuration trained on this data set shows the same ones).
        split: data split to draw from (``val``; a test split predicts ``test_horizon`` frames).
        seed: seed of the sequence choice.
        channel: the predicted channel to draw (colour map: viridis for any channel in [0, 1]).
        every: show future step 1, every ``every``-th step and the last (1, 3, 6, … 15).
        steps: explicit future steps (1-based) instead of ``every``.
        scale: tile enlargement (default: small grids drawn at about 128 pixels).
        ego: outline the ego vehicle: ``auto`` (not for the toy world), ``true`` or ``false``.
        labels: draw row labels and time headers.
        at_test_end: also render once at the end of ``test``.
        batch_size: sequences per forward pass (default: the data module's batch size).
        objects: outline the ground-truth objects on the predicted frames, green when the
            prediction keeps them and red when it loses them, by the rule of the test's object
            recall (its kernel, registry defaults: 8-connected components of the dynamic classes,
            or of the occupied category without semantics; kept when half of the cells have a
            predicted occupied cell within one cell). Needs the occupancy head.
    """

    kind = "prediction_grid"

    def __init__(
        self,
        every_n_epochs: int = 1,
        num_sequences: int = 4,
        split: str = "val",
        seed: int = 0,
        channel: str = "occupancy",
        every: int = 3,
        steps: list[int] | None = None,
        scale: int | None = None,
        ego: bool | str = "auto",
        labels: bool = True,
        at_test_end: bool = False,
        batch_size: int | None = None,
        objects: bool = False,
    ) -> None:
        name = type(self).__name__
        if every_n_epochs < 0:
            raise ConfigError(f"{name}: every_n_epochs must be >= 0, got {every_n_epochs}")
        if num_sequences < 1:
            raise ConfigError(f"{name}: num_sequences must be >= 1, got {num_sequences}")
        if every < 1:
            raise ConfigError(f"{name}: every must be >= 1, got {every}")
        if ego not in common.EGO_MODES:
            raise ConfigError(f"{name}: ego must be 'auto', true or false, got {ego!r}")
        if scale is not None and scale < 1:
            raise ConfigError(f"{name}: scale must be >= 1, got {scale}")
        self.every_n_epochs, self.num_sequences, self.split, self.seed = (
            every_n_epochs,
            num_sequences,
            split,
            seed,
        )
        self.channel, self.every = channel, every
        self.steps = list(steps) if steps is not None else None
        self.scale, self.ego, self.labels = scale, ego, labels
        self.at_test_end, self.batch_size = at_test_end, batch_size
        self.objects = bool(objects)
        self.indices: list[int] = []
        self.last_path: Path | None = None
        self._active = False

    # ------------------------------------------------------------------ setup: every check here
    def _check_channels(self, pl_module: L.LightningModule) -> bool:
        """Resolve what to draw from the heads' channels; ``False`` disables the callback."""
        self._index = common.predicted_index(pl_module, self.channel, type(self).__name__)
        if self.objects:
            self._occ = common.predicted_index(pl_module, OCCUPANCY, f"{type(self).__name__} (objects)")
        return True

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        where = type(self).__name__
        self._active = self._check_channels(pl_module)
        if not self._active:
            return
        dm = common.datamodule_of(trainer, where)
        frames = common.split_frames(dm, self.split)
        available = common.check_split(dm, self.split, self.num_sequences, frames, where)
        self._context = int(dm.context)
        future = frames - self._context
        if self.steps is not None:
            bad = [s for s in self.steps if not 1 <= s <= future]
            if bad or not self.steps:
                raise ConfigError(
                    f"{where}: steps {self.steps} must lie in 1..{future} (the predicted future of {self.split!r})"
                )
        self._dm, self._frames = dm, frames
        self.indices = common.pick_sequences(available, self.num_sequences, self.seed)
        self._ego = common.ego_for(dm.manifest, self.ego)
        self._scale = common.auto_scale(dm.manifest.grid_shape, self.scale)

    # ------------------------------------------------------------------ when
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self._active or trainer.sanity_checking:
            return
        if trainer.state.fn == "fit":
            epoch = trainer.current_epoch
            if self.every_n_epochs == 0 or (epoch + 1) % self.every_n_epochs:
                return
            self.render(trainer, pl_module, tag=f"epoch{epoch:03d}", title=f"epoch {epoch}")
        else:
            self.render(trainer, pl_module, tag="validate", title="validate")

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._active and self.at_test_end:
            self.render(trainer, pl_module, tag="test", title="test")

    # ------------------------------------------------------------------ what
    def tiles(self, x: np.ndarray, y: np.ndarray, p: np.ndarray) -> tuple[Any, Any, Any]:
        """One sequence → ``(inputs, future target, future prediction)`` frames for the grid.

        ``x (T, C_in, H, W)``, ``y (T, C_t, H, W)``, ``p (T − 1, C_t, H, W)``; the inputs row is
        what the network saw (its first input channel, occupancy).
        """
        ctx = self._context
        return x[:ctx, 0], y[ctx:, self._index], p[ctx - 1 :, self._index]

    def render(
        self, trainer: L.Trainer, pl_module: L.LightningModule, *, tag: str, title: str = ""
    ) -> Path | None:
        """Draw, write and log the image now (rank zero only); returns the file written."""
        if not trainer.is_global_zero:
            return None
        ds = self._dm.dataset(self.split, self._frames)
        bs = self.batch_size or int(getattr(self._dm, "batch_size", 8))
        x, y, p = common.collect(trainer, pl_module, ds, self.indices, bs)
        outlines = self._objects(pl_module, y, p) if self.objects else None
        blocks = []
        for k, idx in enumerate(self.indices):
            inputs, target, pred = self.tiles(x[k], y[k], p[k])
            if outlines is not None:
                labels, kept = outlines[k]
                pred = outline_objects(viz.to_rgb(pred), labels, kept)
            blocks.append(
                viz.prediction_grid(
                    inputs,
                    target,
                    pred,
                    every=self.every,
                    steps=self.steps,
                    ego=self._ego,
                    scale=self._scale,
                    labels=self.labels,
                    title=self._title(idx, title) if self.labels else None,
                )
            )
        image = viz.stack_images(blocks, sep=10)
        path = viz.save_png(
            common.media_path(trainer, pl_module, self.kind, f"{self.split}_{tag}.png"), image
        )
        caption = f"{self.split} sequences {self.indices} ({self._what()}), {title}"
        common.log_images(trainer, f"{self.split}/{self.kind}", [image], captions=[caption])
        self.last_path = path
        return path

    def _objects(
        self, pl_module: L.LightningModule, y: np.ndarray, p: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per drawn sequence: object labels ``(F, K, H, W)`` of its future ground truth and the
        kept flags, from the object-recall kernel of the metric registry."""
        import torch

        spec = pl_module.eval_spec()  # the test's object classes and where they are read
        options = KernelOptions(
            OCCUPANCY_THRESHOLDS, None, "zero", "skip", object_classes=spec.object_classes
        )
        kernel = metric_info("object_recall").kernel(options, OCCUPANCY)
        ctx = self._context
        sem = None
        if kernel.semantic:
            ds = self._dm.dataset(self.split, self._frames, with_eval=True)
            items = [ds[i] for i in self.indices]
            extra = torch.stack([it[2] for it in items]) if len(items[0]) > 2 and items[0][2] is not None else None
            sem = spec.semantics(torch.from_numpy(y), extra)[:, ctx:]
        out = []
        for k in range(len(self.indices)):
            labels, kept = kernel.objects(  # type: ignore[attr-defined]
                torch.from_numpy(p[k, ctx - 1 :, self._occ]),
                torch.from_numpy(y[k, ctx:, self._occ]),
                None if sem is None else sem[k],
            )
            out.append((labels.numpy(), kept.numpy()))
        return out

    def _what(self) -> str:
        return f"{self.channel}, objects kept / lost" if self.objects else self.channel

    def _title(self, idx: int, when: str) -> str:
        return f"{self.split} #{idx} {self._what()} {when}".strip()
