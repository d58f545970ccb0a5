"""PredictionsWriter: preallocated row-addressed arrays filled by one or more ranks, finalised atomically.

See :mod:`ogm_lightning.data.predictions` for the layout, atomic completion and DDP.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.data.predictions.format import (
    _DTYPES,
    _SCALES,
    MANIFEST,
    OPTIONAL_ARRAYS,
    PARTIAL_SUFFIX,
    PREDS_DTYPE,
    PREDS_DTYPES,
    ArrayInfo,
    PredictionsManifest,
    _as_numpy,
    _check_names,
    _expected_shapes,
    encode,
)
from ogm_lightning.errors import DataError

__all__ = ["PredictionsWriter"]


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
        preds_dtype: ``"float16"`` (default) or ``"float32"`` for ``preds``.
        optional: which :data:`~.format.OPTIONAL_ARRAYS` to store (each then required in every
            :meth:`write`).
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
        preds_dtype: str = PREDS_DTYPE,
        optional: Sequence[str] = (),
    ) -> None:
        self.out_dir = Path(out_dir)
        where = f"predictions {self.out_dir}"
        bad = [a for a in optional if a not in OPTIONAL_ARRAYS]
        if bad:
            raise DataError(f"{where}: optional arrays {bad} are unknown; valid: {list(OPTIONAL_ARRAYS)}")
        self.optional = tuple(a for a in OPTIONAL_ARRAYS if a in optional)
        if preds_dtype not in PREDS_DTYPES:
            raise DataError(f"{where}: preds_dtype must be one of {list(PREDS_DTYPES)}, got {preds_dtype!r}")
        self._dtypes = {**_DTYPES, "preds": preds_dtype}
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
            self.optional,
        )

    def create(self) -> None:
        """Allocate the arrays in a fresh temporary directory (rank 0; removes a stale one)."""
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir)  # left by a killed run: nothing in it is trusted
        self.tmp_dir.mkdir(parents=True)
        for name, shape in self._shapes().items():
            path = self.tmp_dir / f"{name}.npy"
            # header + (sparse) zero data, then closed: rows are written through the file
            mm = np.lib.format.open_memmap(path, mode="w+", dtype=self._dtypes[name], shape=shape)
            del mm
            self._arrays[name] = _RowFile(path)

    def open(self) -> None:
        """Open the arrays :meth:`create` allocated (the other ranks, after a barrier)."""
        for name, shape in self._shapes().items():
            path = self.tmp_dir / f"{name}.npy"
            arr = np.load(path, mmap_mode="r+", allow_pickle=False)
            if arr.shape != shape or arr.dtype != np.dtype(self._dtypes[name]):
                raise DataError(
                    f"{path}: expected {self._dtypes[name]} {shape}, got {arr.dtype} {arr.shape}"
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
        **optional: Any,
    ) -> int:
        """Store one batch at the rows ``indices`` (data set indices); returns rows written.

        Args:
            indices: ``(B,)`` ints in ``[0, N)``: the data set index of each batch item.
            preds: ``(B, horizon, C, H, W)`` probabilities (torch or numpy).
            target: ``(B, horizon, C, H, W)`` ground truth in [0, 1].
            context: ``(B, context, C_ctx, H, W)`` observed frames in [0, 1]; needed when the
                writer was built with ``context_channels``, ignored otherwise.
            optional: the arrays of the writer's ``optional`` (``flow=``, ``true_flow=``,
                ``observed=``, ``poses=``, shapes as :class:`~.reader.Predictions`), each needed
                when the writer stores it, ignored otherwise.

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
        for name in self.optional:
            if optional.get(name) is None:
                raise DataError(
                    f"predictions {self.out_dir}: the batch has no {name!r} but the writer "
                    f"stores it (its first batch had one)"
                )
            batch[name] = optional[name]
        values = {k: _as_numpy(v) for k, v in batch.items()}
        for name, v in values.items():
            want = (len(idx), *self._arrays[name].shape[1:])
            if tuple(v.shape) != want:
                raise DataError(
                    f"predictions {self.out_dir}: batch {name!r} has shape {tuple(v.shape)}, "
                    f"expected {want} for {len(idx)} indices"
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
            self._arrays[name][rows] = encode(name, v[keep], self._dtypes["preds"])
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
            name: ArrayInfo(f"{name}.npy", self._dtypes[name], _SCALES[name], shape)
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
