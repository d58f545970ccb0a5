"""On-disk format of ``predict`` results: a directory with ``manifest.json`` and memory-mapped arrays.

Layout::

    <run_dir>/predictions/
      manifest.json     kind "predictions", format version, channels, context, horizon, grid
                        shape, number of sequences, the arrays (file, dtype, scale, shape), source
      preds.npy         float16 (N, horizon, C, H, W): predicted probabilities of the ``channels``
      target.npy        uint8   (N, horizon, C, H, W): ground truth of the same frames
      context.npy       uint8   (N, context, C_ctx, H, W): the observed frames (optional)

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

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, STORAGE_SCALE
from ogm_lightning.data.format import open_npy
from ogm_lightning.errors import DataError

PREDICTIONS_KIND = "predictions"
PREDICTIONS_FORMAT_VERSION = 1
MANIFEST = "manifest.json"
PARTIAL_SUFFIX = ".partial"

PREDS_DTYPE = "float16"
PREDS_SCALE = 1.0
PREDS_MAX_ERROR = 2.0**-12
"""Largest absolute error of a probability in [0, 1] after the float16 round trip."""
FRAMES_DTYPE = "uint8"
FRAMES_SCALE = STORAGE_SCALE
FRAMES_MAX_ERROR = 0.5 / STORAGE_SCALE
"""Largest absolute error of a target / context value in [0, 1] (0 for values read from a data
set, which are multiples of ``1 / 254`` already)."""

ARRAYS: tuple[str, ...] = ("preds", "target", "context")
_DTYPES = {"preds": PREDS_DTYPE, "target": FRAMES_DTYPE, "context": FRAMES_DTYPE}
_SCALES = {"preds": PREDS_SCALE, "target": float(FRAMES_SCALE), "context": float(FRAMES_SCALE)}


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
        arrays: ``{"preds": ArrayInfo, "target": ArrayInfo[, "context": ArrayInfo]}``.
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
    n: int, context: int, horizon: int, channels: Sequence[str], ctx_channels, grid
) -> dict[str, tuple[int, ...]]:
    shapes = {
        "preds": (n, horizon, len(channels), *grid),
        "target": (n, horizon, len(channels), *grid),
    }
    if ctx_channels is not None:
        shapes["context"] = (n, context, len(ctx_channels), *grid)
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


def encode(name: str, values: np.ndarray) -> np.ndarray:
    """Values in [0, 1] → the stored dtype of array ``name`` (``preds``: float16, else uint8).

    Non-finite predictions are stored as they are (drawn magenta by the viewers and counted by
    :func:`validate_predictions`); out-of-range predictions are stored unclipped, so the file shows
    what the model produced.
    """
    if name == "preds":
        return values.astype(np.float16)
    clipped = np.clip(np.nan_to_num(values, nan=0.0), 0.0, 1.0)
    return np.rint(clipped * FRAMES_SCALE).astype(np.uint8)


def decode(name: str, stored: np.ndarray, scale: float | None = None) -> np.ndarray:
    """Stored values of array ``name`` → float32 values (``stored / scale``)."""
    s = _SCALES[name] if scale is None else scale
    out = np.asarray(stored, dtype=np.float32)
    return out if s == 1.0 else out / np.float32(s)


class _RowFile:
    """Rows of an ``.npy`` file written with ``os.pwrite``, not through a memory map.

    Pages written through a shared memory map stay resident in the writing process (its RSS grows
    with every sequence written, measured +255 MB for 1000 sequences of 64x64 grids); written
    through the file they go to the page cache only, which the kernel evicts as needed, so the
    writer's memory stays flat in ``N``.
    """

    def __init__(self, path: Path) -> None:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            shape, fortran, dtype = (
                np.lib.format.read_array_header_1_0(f)
                if version == (1, 0)
                else np.lib.format.read_array_header_2_0(f)
            )
            offset = f.tell()
        if fortran:
            raise DataError(f"{path}: expected a C-ordered array")
        self.path, self.shape, self.dtype, self.offset = path, tuple(shape), np.dtype(dtype), offset
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        self._fd: int | None = os.open(path, os.O_RDWR)

    def __setitem__(self, rows: np.ndarray, values: np.ndarray) -> None:
        assert self._fd is not None
        values = np.ascontiguousarray(values, dtype=self.dtype)
        for row, value in zip(rows.tolist(), values):
            os.pwrite(self._fd, memoryview(value).cast("B"), self.offset + row * self.row_bytes)

    def flush(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class PredictionsWriter:
    """Stream predictions into a predictions directory, atomically (see the module docstring).

    Single process::

        w = PredictionsWriter(out, num_sequences=N, channels=["occupancy"], context=5,
                              horizon=15, grid_shape=(128, 128), context_channels=["occupancy"],
                              source={"root": "/data/x", "split": "test_long"})
        w.create()
        w.write(indices, preds=p, target=t, context=c)   # per batch
        w.finalize()                                       # rename to ``out``, complete: true

    Several processes (DDP): rank 0 calls :meth:`create`, then (after a barrier) the others call
    :meth:`open`; every rank writes its rows and calls :meth:`save_written`; after a second barrier
    rank 0 calls :meth:`finalize`, which merges the ranks' records.

    Args:
        out_dir: final directory (``<run_dir>/predictions``); an existing one is replaced by
            :meth:`finalize` only.
        num_sequences: ``N``, number of sequences of the split (the data set length).
        channels: names of the predicted channels, axis C of ``preds`` / ``target``.
        context: observed frames ``τ``.
        horizon: predicted frames per sequence.
        grid_shape: ``(H, W)``.
        context_channels: channels of the context frames; ``None`` stores no context.
        source: provenance, e.g. ``{"root": ..., "split": ...}`` (JSON-serialisable).
        extra: more JSON-serialisable metadata for the manifest.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        *,
        num_sequences: int,
        channels: Sequence[str],
        context: int,
        horizon: int,
        grid_shape: tuple[int, int],
        context_channels: Sequence[str] | None = None,
        source: Mapping[str, Any] | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        where = f"predictions {self.out_dir}"
        if int(num_sequences) < 1:
            raise DataError(f"{where}: num_sequences must be >= 1, got {num_sequences}")
        if int(context) < 0 or int(horizon) < 1:
            raise DataError(f"{where}: need context >= 0 and horizon >= 1")
        self.num_sequences = int(num_sequences)
        self.channels = _check_names(channels, f"{where}: channels")
        self.context_channels = (
            _check_names(context_channels, f"{where}: context_channels")
            if context_channels is not None
            else None
        )
        self.context = int(context)
        self.horizon = int(horizon)
        self.grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
        self.source = dict(source or {})
        self.extra = dict(extra or {})
        self.tmp_dir = self.out_dir.with_name(f".{self.out_dir.name}{PARTIAL_SUFFIX}")
        self._arrays: dict[str, _RowFile] = {}
        self._written = np.zeros(self.num_sequences, dtype=bool)

    # ------------------------------------------------------------------ set-up
    def _shapes(self) -> dict[str, tuple[int, ...]]:
        return _expected_shapes(
            self.num_sequences,
            self.context,
            self.horizon,
            self.channels,
            self.context_channels,
            self.grid_shape,
        )

    def create(self) -> None:
        """Allocate the arrays in a fresh temporary directory (rank 0; removes a stale one)."""
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir)  # left by a killed run: nothing in it is trusted
        self.tmp_dir.mkdir(parents=True)
        for name, shape in self._shapes().items():
            path = self.tmp_dir / f"{name}.npy"
            # header + (sparse) zero data, then closed: rows are written through the file
            mm = np.lib.format.open_memmap(path, mode="w+", dtype=_DTYPES[name], shape=shape)
            del mm
            self._arrays[name] = _RowFile(path)

    def open(self) -> None:
        """Open the arrays :meth:`create` allocated (the other ranks, after a barrier)."""
        for name, shape in self._shapes().items():
            path = self.tmp_dir / f"{name}.npy"
            arr = np.load(path, mmap_mode="r+", allow_pickle=False)
            if arr.shape != shape or arr.dtype != np.dtype(_DTYPES[name]):
                raise DataError(
                    f"{path}: expected {_DTYPES[name]} {shape}, got {arr.dtype} {arr.shape}"
                )
            del arr
            self._arrays[name] = _RowFile(path)

    # ------------------------------------------------------------------ writing
    @property
    def written(self) -> np.ndarray:
        """Bool ``(N,)``: rows this process wrote."""
        return self._written

    def write(
        self,
        indices: Sequence[int] | np.ndarray,
        *,
        preds: Any,
        target: Any,
        context: Any | None = None,
    ) -> int:
        """Store one batch at the rows ``indices`` (data set indices); returns rows written.

        Args:
            indices: ``(B,)`` ints in ``[0, N)``: the data set index of each batch item.
            preds: ``(B, horizon, C, H, W)`` probabilities (torch or numpy).
            target: ``(B, horizon, C, H, W)`` ground truth in [0, 1].
            context: ``(B, context, C_ctx, H, W)`` observed frames in [0, 1]; needed when the
                writer was built with ``context_channels``, ignored otherwise.

        Indices already written by this process (sampler padding) are skipped.
        """
        if not self._arrays:
            raise RuntimeError("PredictionsWriter.write before create() / open()")
        idx = np.asarray(_as_numpy(indices), dtype=np.int64).reshape(-1)
        batch = {"preds": preds, "target": target}
        if "context" in self._arrays:
            if context is None:
                raise DataError(
                    f"predictions {self.out_dir}: the batch has no 'context' but the writer "
                    f"stores the context frames {list(self.context_channels or ())}"
                )
            batch["context"] = context
        values = {k: _as_numpy(v) for k, v in batch.items()}
        for name, v in values.items():
            want = (len(idx), *self._arrays[name].shape[1:])
            if tuple(v.shape) != want:
                raise DataError(
                    f"predictions {self.out_dir}: batch {name!r} has shape {tuple(v.shape)}, "
                    f"expected {want} (B, frames, channels, H, W) for {len(idx)} indices"
                )
        bad = idx[(idx < 0) | (idx >= self.num_sequences)]
        if bad.size:
            raise DataError(
                f"predictions {self.out_dir}: indices {bad[:5].tolist()} outside [0, {self.num_sequences})"
            )
        # first occurrence of each index not written before (padding repeats a sample)
        _, first = np.unique(idx, return_index=True)
        keep = np.sort(first)
        keep = keep[~self._written[idx[keep]]]
        if keep.size == 0:
            return 0
        rows = idx[keep]
        for name, v in values.items():
            self._arrays[name][rows] = encode(name, v[keep])
        self._written[rows] = True
        return int(keep.size)

    # ------------------------------------------------------------------ completion
    def save_written(self, rank: int) -> Path:
        """Flush the arrays and record the rows this process wrote (``written.rank<r>.npy``)."""
        for arr in self._arrays.values():
            arr.flush()
        path = self.tmp_dir / f"written.rank{int(rank)}.npy"
        np.save(path, self._written)
        return path

    def finalize(self) -> PredictionsManifest:
        """Merge the ranks' records, check completeness, write the manifest, rename into place.

        Raises:
            DataError: some sequences were never written (their indices are listed).
        """
        done = self._written.copy()
        records = sorted(self.tmp_dir.glob("written.rank*.npy"))
        for rec in records:
            done |= np.load(rec, allow_pickle=False)
        for arr in self._arrays.values():
            arr.flush()
            arr.close()
        self._arrays.clear()
        if not done.all():
            missing = np.flatnonzero(~done)
            raise DataError(
                f"predictions {self.out_dir}: {missing.size} of {self.num_sequences} sequences were "
                f"never written (indices {missing[:5].tolist()}…)"
            )
        for rec in records:
            rec.unlink()
        arrays = {
            name: ArrayInfo(f"{name}.npy", _DTYPES[name], _SCALES[name], shape)
            for name, shape in self._shapes().items()
        }
        manifest = PredictionsManifest(
            root=self.out_dir,
            num_sequences=self.num_sequences,
            channels=self.channels,
            context=self.context,
            horizon=self.horizon,
            grid_shape=self.grid_shape,
            arrays=arrays,
            context_channels=self.context_channels,
            source=self.source,
            complete=True,
            extra=self.extra,
        )
        # the manifest is written last, then the directory appears under its final name at once
        (self.tmp_dir / MANIFEST).write_text(json.dumps(manifest.to_json(), indent=2))
        if self.out_dir.exists():
            shutil.rmtree(self.out_dir)
        os.replace(self.tmp_dir, self.out_dir)
        return manifest

    def abort(self) -> None:
        """Drop the arrays and remove the temporary directory (after an error)."""
        for arr in self._arrays.values():
            arr.close()
        self._arrays.clear()
        shutil.rmtree(self.tmp_dir, ignore_errors=True)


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
    if not root.exists():
        raise DataError(f"{root}: directory does not exist")
    if not root.is_dir():
        raise DataError(f"{root}: is not a directory (expected a directory with {MANIFEST})")
    path = root / MANIFEST
    if not path.is_file():
        partial = root.with_name(f".{root.name}{PARTIAL_SUFFIX}")
        hint = f" ({partial} holds an unfinished predict run)" if partial.exists() else ""
        raise DataError(f"{path}: missing; {root} is not an ogm_lightning directory{hint}")
    try:
        raw = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise DataError(f"{path}: expected a JSON object at the top level")
    return raw


def _field(obj: Mapping[str, Any], key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if key not in obj:
        raise DataError(f"{where}: missing field {key!r}")
    val = obj[key]
    if isinstance(val, bool) and typ is not bool or not isinstance(val, typ):
        types = typ if isinstance(typ, tuple) else (typ,)
        name = " or ".join(t.__name__ for t in types)
        raise DataError(f"{where}: field {key!r} should be {name}, got {val!r}")
    return val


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
    version = _field(raw, "format_version", int, where)
    if version != PREDICTIONS_FORMAT_VERSION:
        raise DataError(
            f"{where}: format_version {version} is not supported (expected {PREDICTIONS_FORMAT_VERSION})"
        )
    if _field(raw, "complete", bool, where) is not True:
        raise DataError(f"{where}: field 'complete' is false; the predict run did not finish")
    n = _field(raw, "num_sequences", int, where)
    context = _field(raw, "context", int, where)
    horizon = _field(raw, "horizon", int, where)
    if n < 1 or context < 0 or horizon < 1:
        raise DataError(
            f"{where}: need num_sequences >= 1, context >= 0, horizon >= 1; "
            f"got {n}, {context}, {horizon}"
        )
    channels = _check_names(_field(raw, "channels", list, where), f"{where}: field 'channels'")
    ctx_raw = raw.get("context_channels")
    ctx_channels = (
        _check_names(ctx_raw, f"{where}: field 'context_channels'") if ctx_raw is not None else None
    )
    if ctx_raw is not None and not isinstance(ctx_raw, list):
        raise DataError(f"{where}: field 'context_channels' should be a list or null")
    grid = _field(raw, "grid_shape", list, where)
    if len(grid) != 2 or not all(
        isinstance(g, int) and not isinstance(g, bool) and g > 0 for g in grid
    ):
        raise DataError(f"{where}: field 'grid_shape' should be [H, W] positive ints, got {grid}")
    grid_shape = (grid[0], grid[1])
    expected = _expected_shapes(n, context, horizon, channels, ctx_channels, grid_shape)
    arrays_raw = _field(raw, "arrays", dict, where)
    unknown = sorted(set(arrays_raw) - set(ARRAYS))
    if unknown:
        raise DataError(f"{where}: arrays {unknown} are unknown; valid: {list(ARRAYS)}")
    arrays: dict[str, ArrayInfo] = {}
    for name, shape in expected.items():
        w = f"{where}: arrays.{name}"
        if name not in arrays_raw:
            raise DataError(f"{w}: missing")
        info = arrays_raw[name]
        if not isinstance(info, dict):
            raise DataError(f"{w}: expected an object")
        f = _field(info, "file", str, w)
        if Path(f).name != f:
            raise DataError(f"{w}: file {f!r} must be a plain file name inside {root}")
        dtype = _field(info, "dtype", str, w)
        if dtype != _DTYPES[name]:
            raise DataError(f"{w}: dtype {dtype!r}; expected {_DTYPES[name]!r}")
        scale = float(_field(info, "scale", (int, float), w))
        if scale != _SCALES[name]:
            raise DataError(f"{w}: scale {scale!r}; expected {_SCALES[name]!r}")
        got = tuple(_field(info, "shape", list, w))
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
    """

    manifest: PredictionsManifest
    preds: np.ndarray
    target: np.ndarray
    context: np.ndarray | None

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
        return out


def load_predictions(root: str | os.PathLike) -> Predictions:
    """Open a predictions directory: the manifest and its memory-mapped arrays (headers checked).

    Raises:
        DataError: as :func:`load_predictions_manifest`, or an array file that is missing,
            truncated, or whose dtype / shape disagree with the manifest.
    """
    manifest = load_predictions_manifest(root)
    arrays = {name: _open_array(manifest, name) for name in manifest.arrays}
    return Predictions(manifest, arrays["preds"], arrays["target"], arrays.get("context"))


def validate_predictions(
    root: str | os.PathLike, *, deep: bool = True, chunk: int = 64
) -> PredictionsManifest:
    """Strict check of a predictions directory; returns its manifest.

    Header checks (always): manifest fields (:func:`load_predictions_manifest`) and every array's
    file, dtype and shape. With ``deep``: a scan, ``chunk`` sequences at a time, that every
    prediction is finite and in [0, 1] and every stored target / context value is <= 254.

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
    return preds.manifest


__all__ = [
    "ARRAYS",
    "FRAMES_MAX_ERROR",
    "FRAMES_SCALE",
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
