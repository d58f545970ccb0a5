"""Reading a predictions directory: its memory-mapped arrays (:func:`load_predictions`) and a strict check."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ogm_lightning.data.format import open_npy
from ogm_lightning.data.predictions.format import (
    FRAMES_SCALE,
    OBSERVED_CODES,
    PredictionsManifest,
    decode,
    load_predictions_manifest,
)
from ogm_lightning.errors import DataError

__all__ = ["Predictions", "load_predictions", "validate_predictions"]


def _open_array(manifest: PredictionsManifest, name: str) -> np.ndarray:
    info = manifest.arrays[name]
    path = manifest.root / info.file
    arr = open_npy(path, declared_in=f"{manifest.path} as arrays.{name}")
    if arr.dtype != np.dtype(info.dtype):
        raise DataError(
            f"{path}: dtype {arr.dtype}, expected {info.dtype} as declared in {manifest.path}"
        )
    if tuple(arr.shape) != info.shape:
        raise DataError(
            f"{path}: shape {tuple(arr.shape)} disagrees with {manifest.path} (expected {info.shape})"
        )
    return arr


@dataclass
class Predictions:
    """A predictions directory opened read-only (arrays memory-mapped, in their stored dtype).

    Attributes:
        manifest: the parsed manifest.
        preds: float16 ``(N, horizon, C, H, W)``, probabilities (scale 1).
        target: uint8 ``(N, horizon, C, H, W)``, value = stored / 254.
        context: uint8 ``(N, context, C_ctx, H, W)`` or ``None``.
        optional: the :data:`~.format.OPTIONAL_ARRAYS` the directory holds, by name: ``flow``
            / ``true_flow`` float32 ``(N, horizon, 2, H, W)``, ``observed`` uint8 ``(N,
            horizon, H, W)``, ``poses`` float32 ``(N, context + horizon, 3)``.
    """

    manifest: PredictionsManifest
    preds: np.ndarray
    target: np.ndarray
    context: np.ndarray | None
    optional: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.manifest.num_sequences

    def sequence(self, index: int) -> dict[str, np.ndarray]:
        """Sequence ``index`` decoded to float32 in [0, 1]: ``{"preds", "target"[, "context"]}``
        with shapes ``(frames, channels, H, W)``."""
        n = self.manifest.num_sequences
        if not 0 <= index < n:
            raise DataError(f"{self.manifest.root}: sequence {index} outside 0..{n - 1}")
        out = {
            "preds": decode("preds", self.preds[index]),
            "target": decode("target", self.target[index]),
        }
        if self.context is not None:
            out["context"] = decode("context", self.context[index])
        for name, arr in self.optional.items():
            out[name] = np.array(arr[index])
        return out


def load_predictions(root: str | os.PathLike) -> Predictions:
    """Open a predictions directory: the manifest and its memory-mapped arrays (headers checked).

    Raises:
        DataError: as :func:`load_predictions_manifest`, or an array file that is missing,
            truncated, or whose dtype / shape disagree with the manifest.
    """
    manifest = load_predictions_manifest(root)
    arrays = {name: _open_array(manifest, name) for name in manifest.arrays}
    optional = {name: arrays[name] for name in manifest.optional}
    return Predictions(
        manifest, arrays["preds"], arrays["target"], arrays.get("context"), optional
    )


def validate_predictions(
    root: str | os.PathLike, *, deep: bool = True, chunk: int = 64
) -> PredictionsManifest:
    """Strict check of a predictions directory; returns its manifest.

    Header checks (always): manifest fields (:func:`load_predictions_manifest`) and every array's
    file, dtype and shape. With ``deep``: a scan, ``chunk`` sequences at a time, that every
    prediction is finite and in [0, 1], every stored target / context value is <= 254, the flows
    and poses are finite and the observed codes are 0, 1 or 2.

    Raises:
        DataError: naming the file, the field or the first offending sequence index.
    """
    preds = load_predictions(root)
    if not deep:
        return preds.manifest
    n = preds.manifest.num_sequences
    for start in range(0, n, chunk):
        block = np.asarray(preds.preds[start : start + chunk], dtype=np.float32)
        bad = ~((block >= 0) & (block <= 1))  # NaN fails both comparisons
        if bad.any():
            seq = start + int(np.flatnonzero(bad.reshape(block.shape[0], -1).any(axis=1))[0])
            n_nan = int(np.isnan(block).sum())
            raise DataError(
                f"{preds.manifest.root / preds.manifest.arrays['preds'].file}: sequence {seq}: "
                f"{int(bad.sum())} predictions in sequences {start}..{start + block.shape[0] - 1} "
                f"are outside [0, 1] or not finite ({n_nan} NaN); expected probabilities"
            )
        for name in ("target", "context"):
            arr = getattr(preds, name)
            if arr is None:
                continue
            part = np.asarray(arr[start : start + chunk])
            over = part > FRAMES_SCALE
            if over.any():
                seq = start + int(np.flatnonzero(over.reshape(part.shape[0], -1).any(axis=1))[0])
                raise DataError(
                    f"{preds.manifest.root / preds.manifest.arrays[name].file}: sequence {seq}: "
                    f"stored values up to {int(part.max())}, expected <= {FRAMES_SCALE}"
                )
        for name, arr in preds.optional.items():
            part = np.asarray(arr[start : start + chunk])
            if name == "observed":
                bad, expected = part > OBSERVED_CODES, "codes 0, 1 or 2"
            else:
                bad, expected = ~np.isfinite(part), "finite values"
            if bad.any():
                seq = start + int(np.flatnonzero(bad.reshape(part.shape[0], -1).any(axis=1))[0])
                raise DataError(
                    f"{preds.manifest.root / preds.manifest.arrays[name].file}: sequence {seq}: "
                    f"{int(bad.sum())} values of array {name!r} are not {expected}"
                )
    return preds.manifest
