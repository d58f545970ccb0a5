"""PredictionGrid: the study's figure (inputs, then ground truth and prediction every third future
frame) for a fixed, seeded set of sequences, every N epochs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import Callback

from ogm_lightning import viz
from ogm_lightning.callbacks import _common as C
from ogm_lightning.errors import ConfigError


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
    ) -> None:
        name = type(self).__name__
        if every_n_epochs < 0:
            raise ConfigError(f"{name}: every_n_epochs must be >= 0, got {every_n_epochs}")
        if num_sequences < 1:
            raise ConfigError(f"{name}: num_sequences must be >= 1, got {num_sequences}")
        if every < 1:
            raise ConfigError(f"{name}: every must be >= 1, got {every}")
        if ego not in C.EGO_MODES:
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
        self.indices: list[int] = []
        self.last_path: Path | None = None
        self._active = False

    # ------------------------------------------------------------------ setup: every check here
    def _check_channels(self, pl_module: L.LightningModule) -> bool:
        """Resolve what to draw from the heads' channels; ``False`` disables the callback."""
        self._index = C.predicted_index(pl_module, self.channel, type(self).__name__)
        return True

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        where = type(self).__name__
        self._active = self._check_channels(pl_module)
        if not self._active:
            return
        dm = C.datamodule_of(trainer, where)
        frames = C.split_frames(dm, self.split)
        available = C.check_split(dm, self.split, self.num_sequences, frames, where)
        self._context = int(dm.context)
        future = frames - self._context
        if self.steps is not None:
            bad = [s for s in self.steps if not 1 <= s <= future]
            if bad or not self.steps:
                raise ConfigError(
                    f"{where}: steps {self.steps} must lie in 1..{future} (the predicted future of {self.split!r})"
                )
        self._dm, self._frames = dm, frames
        self.indices = C.pick_sequences(available, self.num_sequences, self.seed)
        self._ego = C.ego_for(dm.manifest, self.ego)
        self._scale = C.auto_scale(dm.manifest.grid_shape, self.scale)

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
        x, y, p = C.collect(trainer, pl_module, ds, self.indices, bs)
        blocks = []
        for k, idx in enumerate(self.indices):
            inputs, target, pred = self.tiles(x[k], y[k], p[k])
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
            C.media_path(trainer, pl_module, self.kind, f"{self.split}_{tag}.png"), image
        )
        caption = f"{self.split} sequences {self.indices} ({self._what()}), {title}"
        C.log_images(trainer, f"{self.split}/{self.kind}", [image], captions=[caption])
        self.last_path = path
        return path

    def _what(self) -> str:
        return self.channel

    def _title(self, idx: int, when: str) -> str:
        return f"{self.split} #{idx} {self._what()} {when}".strip()
