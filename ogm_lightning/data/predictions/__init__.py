"""On-disk format of ``predict`` results: a directory with ``manifest.json`` and memory-mapped arrays.

Layout::

    <run_dir>/predictions/
      manifest.json     kind "predictions", format version, channels, context, horizon, grid
                        shape, number of sequences, the arrays (file, dtype, scale, shape), source
      preds.npy         float16 (N, horizon, C, H, W): predicted probabilities of the ``channels``
      target.npy        uint8   (N, horizon, C, H, W): ground truth of the same frames
      context.npy       uint8   (N, context, C_ctx, H, W): the observed frames (optional)
      flow.npy          float32 (N, horizon, 2, H, W): the model's per-step flow (optional, a
                        ``warp`` model: ``ogm_lightning.evaluation.per_step_flow`` of its
                        ``warp_flow``), the data set's ``flow`` convention
      true_flow.npy     float32 (N, horizon, 2, H, W): the data set's true flow of the same frames
                        (optional, a data set with ``flow``)
      observed.npy      uint8   (N, horizon, H, W): observed codes of the same frames, 0 no
                        object, 1 observed, 2 occluded at the context end (optional)
      poses.npy         float32 (N, context + horizon, 3): the ego poses of the sequence, as in
                        the batch (optional, a data set with ``poses``)

Row ``i`` of every array is sequence ``i`` of the source split (the data set index), so rows are
in data set order whatever the batch order or the number of ranks.

Precision. A stored value ``s`` means ``s / scale``:

* ``preds`` are **float16** with scale 1: probabilities keep their full range, including the small
  ones that rank cells for Average Precision (float16 resolves 6e-8 near 0, uint8 only 1/254),
  with an absolute rounding error of at most ``2**-12`` (2.4e-4) on [0, 1]
  (:data:`PREDS_MAX_ERROR`). Twice the bytes of uint8, still a quarter of float32.
* ``target`` and ``context`` are **uint8 with scale 254** (:data:`~ogm_lightning.channels.STORAGE_SCALE`),
  the data set's own storage: lossless for frames read from an ogm_lightning data set.

Completion is atomic: :class:`PredictionsWriter` fills a sibling ``.predictions.partial``
directory and renames it to its final name only once every sequence is written, so a killed
``predict`` leaves no half result under the final name (and an earlier complete result stays in
place until the new one replaces it). The manifest also says ``complete: true``.

DDP: every rank opens the same preallocated arrays (rank 0 creates them, the others open them
after a barrier), writes the rows of the data set indices it was given, and records which rows it
wrote; rank 0 merges these records, checks that every row was written and finalises. Repeated
indices (the padding of a ``DistributedSampler`` when the split does not divide by the rank count)
are written once; the duplicate holds the same sequence and is skipped.
"""

from __future__ import annotations

from ogm_lightning.data.predictions.format import (
    ARRAYS,
    FRAMES_MAX_ERROR,
    FRAMES_SCALE,
    OPTIONAL_ARRAYS,
    PREDICTIONS_FORMAT_VERSION,
    PREDICTIONS_KIND,
    PREDS_MAX_ERROR,
    ArrayInfo,
    PredictionsManifest,
    decode,
    encode,
    load_predictions_manifest,
    manifest_kind,
)
from ogm_lightning.data.predictions.reader import (
    Predictions,
    load_predictions,
    validate_predictions,
)
from ogm_lightning.data.predictions.writer import PredictionsWriter

__all__ = [
    "ARRAYS",
    "FRAMES_MAX_ERROR",
    "FRAMES_SCALE",
    "OPTIONAL_ARRAYS",
    "PREDICTIONS_FORMAT_VERSION",
    "PREDICTIONS_KIND",
    "PREDS_MAX_ERROR",
    "ArrayInfo",
    "Predictions",
    "PredictionsManifest",
    "PredictionsWriter",
    "decode",
    "encode",
    "load_predictions",
    "load_predictions_manifest",
    "manifest_kind",
    "validate_predictions",
]
