"""Stream ``predict`` results into ``<run_dir>/predictions/`` (see :mod:`ogm_lightning.data.predictions`).

The callback accepts what ``predict_step`` returns per batch, a mapping with

* ``preds``: ``(B, horizon, C, H, W)`` predicted probabilities of the target channels (required);
* ``target``: ``(B, horizon, C, H, W)`` ground truth of the same frames (required);
* ``context``: ``(B, context, C_in, H, W)`` observed input frames (optional; stored when present
  in the first batch, and then required in every batch);
* ``flow``, ``true_flow``, ``observed``, ``poses``: the optional arrays of the predictions
  format (:data:`~ogm_lightning.data.predictions.OPTIONAL_ARRAYS`: the model's per-step flow, the
  true flow and observed codes of the predicted frames, the ego poses of the sequence; each
  stored when present in the first batch, and then required in every batch);
* ``index``: ``(B,)`` data set indices of the batch items (optional; without it the indices that
  Lightning tracks from the sampler are used, which are data set indices for a map-style data set,
  also under a ``DistributedSampler``).

The number of rows ``N`` is the length of the predict data loader's data set, read in
``on_predict_start``; each batch is written straight into the preallocated memory-mapped arrays
(memory flat in ``N``). Under DDP each rank writes the rows of its own indices; indices repeated by
a padding ``DistributedSampler`` (in a loader the user built) are written once; Lightning's own
predict sampler does not pad, so ranks may get unequal counts (at least one sequence each:
Lightning refuses a rank with an empty loader). ``on_predict_end``
finalises: the directory appears under its final name only when every sequence has been written.

Run ``trainer.predict(..., return_predictions=False)`` (or ``--return_predictions false``) so that
Lightning does not also keep every batch in memory.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import BasePredictionWriter

from ogm_lightning.data.predictions import OPTIONAL_ARRAYS, PredictionsWriter
from ogm_lightning.errors import ConfigError, DataError

__all__ = ["PredictionWriter"]


class PredictionWriter(BasePredictionWriter):
    """Write every predicted sequence once into a predictions directory.

    Args:
        out_dir: destination; ``None`` uses ``<run_dir>/predictions`` where ``run_dir`` is the
            LightningModule's ``run_dir`` attribute (set by the CLI), else the trainer's
            ``default_root_dir``.
        channels: names of the predicted channels; ``None`` reads ``pl_module.target_channels``.
        context_channels: names of the context channels; ``None`` reads
            ``pl_module.input_channels``.
        source: provenance for the manifest; ``None`` reads the data module's ``dataset_dir`` and
            ``predict_split`` when present.
        preds_dtype: stored dtype of the predictions, ``"float16"`` (default) or ``"float32"``
            (the model's values exactly: ``score`` of the directory then equals ``test``).
    """

    def __init__(
        self,
        out_dir: str | os.PathLike | None = None,
        *,
        channels: Sequence[str] | None = None,
        context_channels: Sequence[str] | None = None,
        source: Mapping[str, Any] | None = None,
        preds_dtype: str = "float16",
    ) -> None:
        super().__init__(write_interval="batch")
        self.preds_dtype = preds_dtype
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.channels = list(channels) if channels is not None else None
        self.context_channels = list(context_channels) if context_channels is not None else None
        self.source = dict(source) if source is not None else None
        self._writer: PredictionsWriter | None = None
        self._num_sequences = 0
        self.written_rows = 0
        """Rows this rank wrote in the last run (duplicates not counted)."""
        self.result_dir: Path | None = None
        """The finished predictions directory after the last run (rank 0)."""

    # ------------------------------------------------------------------ where and what
    def _resolve_out_dir(self, trainer: L.Trainer, pl_module: L.LightningModule) -> Path:
        if self.out_dir is not None:
            return self.out_dir
        run_dir = getattr(pl_module, "run_dir", None)
        base = Path(run_dir) if run_dir is not None else Path(trainer.default_root_dir)
        return base / "predictions"

    @staticmethod
    def _dataset_length(trainer: L.Trainer) -> int:
        loaders = trainer.predict_dataloaders
        if loaders is None:
            raise ConfigError("PredictionWriter: the trainer has no predict dataloader")
        if not isinstance(loaders, Sequence):
            loaders = [loaders]
        if len(loaders) != 1:
            raise ConfigError(
                f"PredictionWriter: expected one predict dataloader, got {len(loaders)}"
            )
        dataset = getattr(loaders[0], "dataset", None)
        try:
            n = len(dataset)  # type: ignore[arg-type]
        except TypeError:
            raise ConfigError(
                "PredictionWriter: the predict dataloader's dataset has no length; a map-style "
                "dataset is needed to preallocate the predictions"
            ) from None
        return int(n)

    def _source(self, trainer: L.Trainer) -> dict[str, Any]:
        if self.source is not None:
            return self.source
        dm = trainer.datamodule
        out: dict[str, Any] = {}
        root = getattr(dm, "dataset_dir", None)
        if root is not None:
            out["root"] = str(Path(root).resolve())
        split = getattr(dm, "predict_split", None)
        if split is not None:
            out["split"] = split
        return out

    # ------------------------------------------------------------------ hooks
    def on_predict_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._num_sequences = self._dataset_length(trainer)
        self._writer = None
        self.written_rows = 0
        self.result_dir = None

    def _start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, prediction: Mapping[str, Any]
    ) -> PredictionsWriter:
        """Allocate on the first batch, when the shapes are known (rank 0 creates, others open)."""
        preds = prediction["preds"]
        _, horizon, _, h, w = preds.shape
        ctx = prediction.get("context")
        channels = self.channels or list(getattr(pl_module, "target_channels", []))
        ctx_channels = None
        context = int(getattr(pl_module, "context", 0))
        if ctx is not None:
            ctx_channels = self.context_channels or list(getattr(pl_module, "input_channels", []))
            context = int(ctx.shape[1])
        optional = [a for a in OPTIONAL_ARRAYS if prediction.get(a) is not None]
        manifest = getattr(trainer.datamodule, "manifest", None)
        cell_size = getattr(manifest, "cell_size", None)
        writer = PredictionsWriter(
            self._resolve_out_dir(trainer, pl_module),
            num_sequences=self._num_sequences,
            channels=channels,
            context=context,
            horizon=int(horizon),
            grid_shape=(int(h), int(w)),
            context_channels=ctx_channels,
            source=self._source(trainer),
            extra={
                "model": type(pl_module).__name__,
                "backbone": getattr(pl_module, "model_name", None),
                "world_size": trainer.world_size,
                **({"cell_size": float(cell_size)} if cell_size is not None else {}),
            },
            preds_dtype=self.preds_dtype,
            optional=optional,
        )
        if trainer.is_global_zero:
            writer.create()
        trainer.strategy.barrier("prediction_writer_create")
        if not trainer.is_global_zero:
            writer.open()
        return writer

    def write_on_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        prediction: Any,
        batch_indices: Sequence[int] | None,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if not isinstance(prediction, Mapping) or not {"preds", "target"} <= set(prediction):
            keys = sorted(prediction) if isinstance(prediction, Mapping) else type(prediction)
            raise ConfigError(
                f"PredictionWriter: predict_step must return a mapping with 'preds' and 'target' "
                f"(optional 'context', 'index'); got {keys}"
            )
        indices = prediction.get("index")
        if indices is None:
            indices = batch_indices
        if indices is None or len(indices) != prediction["preds"].shape[0]:
            raise DataError(
                f"PredictionWriter: batch {batch_idx} carries no data set indices for its "
                f"{prediction['preds'].shape[0]} items; return 'index' from predict_step"
            )
        if self._writer is None:
            self._writer = self._start(trainer, pl_module, prediction)
        self.written_rows += self._writer.write(
            indices,
            preds=prediction["preds"],
            target=prediction["target"],
            context=prediction.get("context"),
            **{a: prediction.get(a) for a in OPTIONAL_ARRAYS},
        )

    def on_predict_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        writer = self._writer
        if writer is None:
            # no batch at all: Lightning refuses a predict loader that is empty on any rank
            # (fewer sequences than ranks), so this is only a run that predicted nothing
            return
        writer.save_written(trainer.global_rank)
        trainer.strategy.barrier("prediction_writer_done")
        error: DataError | None = None
        if trainer.is_global_zero:
            try:
                writer.finalize()
                self.result_dir = writer.out_dir
            except DataError as e:
                error = e
        # every rank waits for rank 0 to finish, also when it failed (no rank left hanging)
        trainer.strategy.barrier("prediction_writer_final")
        if error is not None:
            raise error
        self._writer = None

    def on_exception(
        self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException
    ) -> None:
        # a failed run leaves neither a partial directory nor a changed final one
        if self._writer is not None and trainer.is_global_zero:
            self._writer.abort()
        self._writer = None
