"""The predictions format: its constants, manifest dataclasses, value encoding and manifest loading.

See :mod:`ogm_lightning.data.predictions` for the layout and precision.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, STORAGE_SCALE
from ogm_lightning.data.format import read_manifest_json, require_field
from ogm_lightning.errors import DataError

PREDICTIONS_KIND = "predictions"
PREDICTIONS_FORMAT_VERSION = 1
MANIFEST = "manifest.json"
PARTIAL_SUFFIX = ".partial"

PREDS_DTYPE = "float16"
PREDS_DTYPES: tuple[str, ...] = ("float16", "float32")
"""Stored dtypes a ``preds`` array may have: float16 (default, a quarter of float32) or float32
(the predictions exactly as the model produced them: ``score`` then equals ``test``)."""
PREDS_SCALE = 1.0
PREDS_MAX_ERROR = 2.0**-12
"""Largest absolute error of a probability in [0, 1] after the float16 round trip."""
FRAMES_DTYPE = "uint8"
FRAMES_SCALE = STORAGE_SCALE
FRAMES_MAX_ERROR = 0.5 / STORAGE_SCALE
"""Largest absolute error of a target / context value in [0, 1] (0 for values read from a data
set, which are multiples of ``1 / 254`` already)."""

OPTIONAL_ARRAYS: tuple[str, ...] = ("flow", "true_flow", "observed", "poses")
"""Arrays a predictions directory may add (see the package docstring): the model's flow, the true
flow and observed codes of the predicted frames, the ego poses of each sequence."""
ARRAYS: tuple[str, ...] = ("preds", "target", "context", *OPTIONAL_ARRAYS)
_DTYPES = {
    "preds": PREDS_DTYPE,
    "target": FRAMES_DTYPE,
    "context": FRAMES_DTYPE,
    "flow": "float32",
    "true_flow": "float32",
    "observed": "uint8",
    "poses": "float32",
}
_SCALES = {
    "preds": PREDS_SCALE,
    "target": float(FRAMES_SCALE),
    "context": float(FRAMES_SCALE),
    "flow": 1.0,
    "true_flow": 1.0,
    "observed": 1.0,
    "poses": 1.0,
}
OBSERVED_CODES = 2
"""Largest ``observed`` code: 0 no object, 1 observed, 2 occluded (relative to the context end)."""


@dataclass
class ArrayInfo:
    """One stored array: ``file`` inside the directory, ``dtype``, ``scale`` (value = stored /
    scale) and ``shape``."""

    file: str
    dtype: str
    scale: float
    shape: tuple[int, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "dtype": self.dtype,
            "scale": self.scale,
            "shape": list(self.shape),
        }


@dataclass
class PredictionsManifest:
    """Parsed ``manifest.json`` of a predictions directory (see the module docstring).

    Attributes:
        root: the directory.
        num_sequences: ``N``, rows of every array.
        channels: names of the predicted channels (axis C of ``preds`` and ``target``).
        context: observed frames per sequence (``τ``).
        horizon: predicted frames per sequence.
        grid_shape: ``(H, W)``.
        arrays: ``{"preds": ArrayInfo, "target": ArrayInfo[, "context": ArrayInfo]}`` and any of
            :data:`OPTIONAL_ARRAYS`.
        context_channels: channels of ``context`` (the model's inputs), ``None`` without it.
        source: where the sequences came from, e.g. ``{"root": "/data/x", "split": "test_long"}``.
        complete: ``True`` once every sequence was written (the writer sets it last).
        extra: free-form metadata (model class, checkpoint, …).
    """

    root: Path
    num_sequences: int
    channels: tuple[str, ...]
    context: int
    horizon: int
    grid_shape: tuple[int, int]
    arrays: dict[str, ArrayInfo]
    context_channels: tuple[str, ...] | None = None
    source: dict[str, Any] = field(default_factory=dict)
    complete: bool = True
    format_version: int = PREDICTIONS_FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.root / MANIFEST

    @property
    def optional(self) -> tuple[str, ...]:
        """The :data:`OPTIONAL_ARRAYS` this directory holds."""
        return tuple(a for a in OPTIONAL_ARRAYS if a in self.arrays)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": PREDICTIONS_KIND,
            "format_version": self.format_version,
            "complete": self.complete,
            "num_sequences": self.num_sequences,
            "channels": list(self.channels),
            "context_channels": (
                list(self.context_channels) if self.context_channels is not None else None
            ),
            "context": self.context,
            "horizon": self.horizon,
            "grid_shape": list(self.grid_shape),
            "arrays": {k: v.to_json() for k, v in self.arrays.items()},
            "source": self.source,
            **({"extra": self.extra} if self.extra else {}),
        }


def _expected_shapes(
    n: int,
    context: int,
    horizon: int,
    channels: Sequence[str],
    ctx_channels,
    grid,
    optional: Sequence[str] = (),
) -> dict[str, tuple[int, ...]]:
    shapes = {
        "preds": (n, horizon, len(channels), *grid),
        "target": (n, horizon, len(channels), *grid),
    }
    if ctx_channels is not None:
        shapes["context"] = (n, context, len(ctx_channels), *grid)
    every = {
        "flow": (n, horizon, 2, *grid),
        "true_flow": (n, horizon, 2, *grid),
        "observed": (n, horizon, *grid),
        "poses": (n, context + horizon, 3),
    }
    for name in OPTIONAL_ARRAYS:
        if name in optional:
            shapes[name] = every[name]
    return shapes


def _check_names(names: Sequence[str], where: str) -> tuple[str, ...]:
    names = tuple(names)
    unknown = [c for c in names if c not in CHANNELS]
    if not names or unknown:
        raise DataError(f"{where}: unknown channel names {unknown}; valid: {list(CHANNELS)}")
    return names


def _as_numpy(x: Any) -> np.ndarray:
    """A torch tensor or array-like as a numpy array on the CPU (no copy where possible)."""
    if hasattr(x, "detach"):
        x = x.detach()
        if x.is_floating_point() and x.element_size() < 4:
            x = x.float()  # bfloat16 has no numpy dtype
        x = x.cpu().numpy()
    return np.asarray(x)


def encode(name: str, values: np.ndarray, dtype: str | None = None) -> np.ndarray:
    """Values in [0, 1] → the stored dtype of array ``name`` (``preds``: ``dtype``, float16 by
    default; ``target`` / ``context``: uint8 of scale 254; the :data:`OPTIONAL_ARRAYS` as they
    are, in their dtype).

    Non-finite predictions are stored as they are (drawn magenta by the viewers and counted by
    :func:`validate_predictions`); out-of-range predictions are stored unclipped, so the file shows
    what the model produced.
    """
    if name == "preds":
        return values.astype(np.dtype(dtype or PREDS_DTYPE))
    if name in OPTIONAL_ARRAYS:
        return values.astype(np.dtype(_DTYPES[name]))
    clipped = np.clip(np.nan_to_num(values, nan=0.0), 0.0, 1.0)
    return np.rint(clipped * FRAMES_SCALE).astype(np.uint8)


def decode(name: str, stored: np.ndarray, scale: float | None = None) -> np.ndarray:
    """Stored values of array ``name`` → float32 values (``stored / scale``)."""
    s = _SCALES[name] if scale is None else scale
    out = np.asarray(stored, dtype=np.float32)
    return out if s == 1.0 else out / np.float32(s)


# --------------------------------------------------------------------------- reading
def manifest_kind(root: str | os.PathLike) -> str:
    """``"predictions"`` or ``"dataset"``: the ``kind`` of ``root/manifest.json`` (a data set's
    manifest has no ``kind`` field).

    Raises:
        DataError: ``root`` or its manifest is missing or not a JSON object.
    """
    raw = _read_json(Path(root))
    kind = raw.get("kind", "dataset")
    if kind not in ("dataset", PREDICTIONS_KIND):
        raise DataError(
            f"{Path(root) / MANIFEST}: field 'kind' is {kind!r}; expected 'dataset' or 'predictions'"
        )
    return str(kind)


def _read_json(root: Path) -> dict[str, Any]:
    partial = root.with_name(f".{root.name}{PARTIAL_SUFFIX}")
    hint = f" ({partial} holds an unfinished predict run)" if partial.exists() else ""
    return read_manifest_json(root, what="predictions directory", hint=hint)


def load_predictions_manifest(root: str | os.PathLike) -> PredictionsManifest:
    """Read and check ``root/manifest.json`` of a predictions directory (fields, not arrays).

    Raises:
        DataError: naming the manifest and the field: missing directory or manifest, not JSON,
            ``kind`` not ``predictions``, unknown format version, ``complete`` not true, missing or
            mistyped fields, unknown channels, array entries whose dtype, scale or shape disagree
            with the format.
    """
    root = Path(root)
    raw = _read_json(root)
    where = str(root / MANIFEST)
    kind = raw.get("kind", "dataset")
    if kind != PREDICTIONS_KIND:
        raise DataError(f"{where}: field 'kind' is {kind!r}; expected {PREDICTIONS_KIND!r}")
    version = require_field(raw, "format_version", int, where)
    if version != PREDICTIONS_FORMAT_VERSION:
        raise DataError(
            f"{where}: format_version {version} is not supported (expected {PREDICTIONS_FORMAT_VERSION})"
        )
    if require_field(raw, "complete", bool, where) is not True:
        raise DataError(f"{where}: field 'complete' is false; the predict run did not finish")
    n = require_field(raw, "num_sequences", int, where)
    context = require_field(raw, "context", int, where)
    horizon = require_field(raw, "horizon", int, where)
    if n < 1 or context < 0 or horizon < 1:
        raise DataError(
            f"{where}: need num_sequences >= 1, context >= 0, horizon >= 1; "
            f"got {n}, {context}, {horizon}"
        )
    channels = _check_names(require_field(raw, "channels", list, where), f"{where}: field 'channels'")
    ctx_raw = raw.get("context_channels")
    ctx_channels = (
        _check_names(ctx_raw, f"{where}: field 'context_channels'") if ctx_raw is not None else None
    )
    if ctx_raw is not None and not isinstance(ctx_raw, list):
        raise DataError(f"{where}: field 'context_channels' should be a list or null")
    grid = require_field(raw, "grid_shape", list, where)
    if len(grid) != 2 or not all(
        isinstance(g, int) and not isinstance(g, bool) and g > 0 for g in grid
    ):
        raise DataError(f"{where}: field 'grid_shape' should be [H, W] positive ints, got {grid}")
    grid_shape = (grid[0], grid[1])
    arrays_raw = require_field(raw, "arrays", dict, where)
    unknown = sorted(set(arrays_raw) - set(ARRAYS))
    if unknown:
        raise DataError(f"{where}: arrays {unknown} are unknown; valid: {list(ARRAYS)}")
    optional = [a for a in OPTIONAL_ARRAYS if a in arrays_raw]
    expected = _expected_shapes(n, context, horizon, channels, ctx_channels, grid_shape, optional)
    arrays: dict[str, ArrayInfo] = {}
    for name, shape in expected.items():
        w = f"{where}: arrays.{name}"
        if name not in arrays_raw:
            raise DataError(f"{w}: missing")
        info = arrays_raw[name]
        if not isinstance(info, dict):
            raise DataError(f"{w}: expected an object")
        f = require_field(info, "file", str, w)
        if Path(f).name != f:
            raise DataError(f"{w}: file {f!r} must be a plain file name inside {root}")
        dtype = require_field(info, "dtype", str, w)
        allowed = PREDS_DTYPES if name == "preds" else (_DTYPES[name],)
        if dtype not in allowed:
            raise DataError(f"{w}: dtype {dtype!r}; expected one of {list(allowed)}")
        scale = float(require_field(info, "scale", (int, float), w))
        if scale != _SCALES[name]:
            raise DataError(f"{w}: scale {scale!r}; expected {_SCALES[name]!r}")
        got = tuple(require_field(info, "shape", list, w))
        if got != shape:
            raise DataError(
                f"{w}: shape {list(got)} disagrees with num_sequences, frames, channels and "
                f"grid_shape (expected {list(shape)})"
            )
        arrays[name] = ArrayInfo(f, dtype, scale, shape)
    if "context" in arrays_raw and "context" not in expected:
        raise DataError(f"{where}: arrays.context is listed but context_channels is null")
    source = raw.get("source", {})
    if not isinstance(source, dict):
        raise DataError(f"{where}: field 'source' should be an object")
    extra = raw.get("extra", {})
    if not isinstance(extra, dict):
        raise DataError(f"{where}: field 'extra' should be an object")
    return PredictionsManifest(
        root=root,
        num_sequences=n,
        channels=channels,
        context=context,
        horizon=horizon,
        grid_shape=grid_shape,
        arrays=arrays,
        context_channels=ctx_channels,
        source=source,
        complete=True,
        format_version=version,
        extra=extra,
    )
