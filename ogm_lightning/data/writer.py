"""Writing a data set: :class:`DatasetWriter` streams sequences into memory-mapped split arrays
inside a temporary sibling directory and renames it into place only when every split is complete,
so an interrupted run never leaves a half data set (the on-disk format is in
:mod:`ogm_lightning.data.format`).

Leftovers of a killed run
-------------------------
A run killed with SIGKILL cannot remove its temporary directory ``.<name>.tmp-*`` next to the
output. Each temporary directory holds an owner file with the host name and process id of its
writer; the next :class:`DatasetWriter` for the same output removes every such sibling whose
writer process is gone (same host, pid no longer alive) or that has no owner file (an older
version wrote it). Temporary directories of a live writer, or of one on another host sharing the
file system, are left alone.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import (
    CHANNELS,
    DEFAULT_EGO_FOOTPRINT_M,
    OCCUPANCY_THRESHOLDS,
    SEMANTIC_CLASSES,
    STORAGE_SCALE,
)
from ogm_lightning.data.format import (
    MANIFEST,
    OPTIONAL_ARRAYS,
    SPLITS,
    Manifest,
    SplitInfo,
    array_file,
    check_arrays,
    check_ego,
)
from ogm_lightning.errors import DataError

__all__ = ["DatasetWriter", "count_classes", "empty_counts", "remove_stale_temporaries"]

_OWNER = ".writer-owner.json"


def empty_counts(channels: Sequence[str]) -> dict[str, dict[str, int]]:
    """Zeroed class-count table for ``channels`` (semantic ones) plus the occupancy categories."""
    names = [c for c in channels if c in SEMANTIC_CLASSES]
    if "occupancy" in channels:
        names += ["occupied", "free_space", "unknown_space"]
    return {n: {"samples": 0, "frames": 0, "cells": 0} for n in names}


def count_classes(
    seq: np.ndarray, channels: Sequence[str], counts: dict[str, dict[str, int]]
) -> None:
    """Add the class statistics of one stored sequence ``(T, C, H, W)`` uint8 to ``counts`` in place.

    A semantic class is present in a cell when its channel is > half scale; the occupancy
    categories use :data:`~ogm_lightning.channels.OCCUPANCY_THRESHOLDS` of the occupancy
    probability (free below the first, occupied from the second).
    """
    free_below, occupied_from = OCCUPANCY_THRESHOLDS
    for ci, name in enumerate(channels):
        if name in SEMANTIC_CLASSES:
            _add(counts[name], seq[:, ci] > STORAGE_SCALE // 2)
        elif name == "occupancy":
            occ = seq[:, ci]
            occupied = occ >= math.ceil(occupied_from * STORAGE_SCALE)
            free = occ < math.ceil(free_below * STORAGE_SCALE)
            _add(counts["occupied"], occupied)
            _add(counts["free_space"], free)
            _add(counts["unknown_space"], ~(occupied | free))


def _add(entry: dict[str, int], mask: np.ndarray) -> None:
    per_frame = mask.reshape(mask.shape[0], -1).sum(axis=1)
    entry["cells"] += int(per_frame.sum())
    entry["frames"] += int((per_frame > 0).sum())
    entry["samples"] += int(per_frame.sum() > 0)


class DatasetWriter:
    """Stream sequences into a new data set directory, atomically.

    Usage::

        with DatasetWriter(out, grid_shape=(128, 128), frame_interval=1.0, cell_size=1/3,
                           generator={"name": "toy", "params": {...}}, seed=0) as w:
            w.create_split("train", num_sequences=300, sequence_length=10)
            w.write("train", 0, seq)      # seq: uint8 (T, C, H, W)
        # with arrays=("poses",): w.write("train", 0, seq, poses=poses)   # (T, 3)
        # on normal exit the directory appears at ``out``; on an exception nothing is left behind

    Args:
        out_dir: final directory; must not exist unless ``overwrite``.
        channels: channel names of the stored arrays (default: the canonical seven).
        grid_shape: ``(H, W)`` of every grid.
        frame_interval: seconds between frames.
        cell_size: metres per cell.
        generator: ``{"name": str, "params": dict}`` describing how the data were made.
        seed: the seed used, or ``None``.
        semantic_available: ``False`` for data sets whose semantic channels are absent (zeros).
        ego_footprint: ego vehicle ``(length, width)`` metres the data were made with (written to the
            manifest's ``ego`` field), ``None`` for data without an ego vehicle.
        overwrite: replace an existing directory at ``out_dir`` when complete.
        arrays: the optional per-frame arrays every sequence comes with (names of
            :data:`~ogm_lightning.data.format.OPTIONAL_ARRAYS`; the manifest's ``arrays``).
            :meth:`write` then takes each of them; ``()`` (default): none.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        *,
        channels: Sequence[str] = CHANNELS,
        grid_shape: tuple[int, int] = (128, 128),
        frame_interval: float,
        cell_size: float,
        generator: Mapping[str, Any],
        seed: int | None = None,
        semantic_available: bool = True,
        overwrite: bool = False,
        extra: Mapping[str, Any] | None = None,
        ego_footprint: tuple[float, float] | None = DEFAULT_EGO_FOOTPRINT_M,
        arrays: Sequence[str] = (),
    ) -> None:
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not overwrite:
            raise DataError(
                f"{self.out_dir}: already exists; choose another out_dir or pass overwrite"
            )
        self.channels = tuple(channels)
        self.grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
        self.frame_interval = float(frame_interval)
        self.cell_size = float(cell_size)
        self.generator = dict(generator)
        self.seed = seed
        self.semantic_available = semantic_available
        self.extra = dict(extra or {})
        self.ego = check_ego(ego_footprint)
        self.arrays = check_arrays(arrays, "DatasetWriter(arrays=...)")
        self._optional: dict[tuple[str, str], _SplitFile] = {}
        self._tmp: Path | None = None
        self._arrays: dict[str, _SplitFile] = {}
        self._splits: dict[str, SplitInfo] = {}
        self._written: dict[str, np.ndarray] = {}
        self._counts: dict[str, dict[str, dict[str, int]]] = {}

    def __enter__(self) -> DatasetWriter:
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.out_dir)
        self._tmp = Path(
            tempfile.mkdtemp(prefix=_tmp_prefix(self.out_dir), dir=self.out_dir.parent)
        )
        (self._tmp / _OWNER).write_text(
            json.dumps({"host": socket.gethostname(), "pid": os.getpid()})
        )
        return self

    def create_split(self, split: str, num_sequences: int, sequence_length: int) -> None:
        """Allocate ``split`` as an array ``(num_sequences, sequence_length, C, H, W)`` on disk."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter must be used as a context manager")
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r}; valid splits: {', '.join(SPLITS)}")
        if num_sequences < 1 or sequence_length < 1:
            raise DataError(f"split {split!r}: needs at least one sequence of at least one frame")
        shape = (num_sequences, sequence_length, len(self.channels), *self.grid_shape)
        fname = f"{split}.npy"
        self._arrays[split] = _SplitFile(self._tmp / fname, shape)
        self._splits[split] = SplitInfo(num_sequences, sequence_length, fname)
        h, w = self.grid_shape
        per_frame = {"poses": (3,), "flow": (2, h, w), "instances": (h, w)}
        for name in self.arrays:
            self._optional[split, name] = _SplitFile(
                self._tmp / array_file(split, name),
                (num_sequences, sequence_length, *per_frame[name]),
                OPTIONAL_ARRAYS[name],
            )
        self._written[split] = np.zeros(num_sequences, dtype=bool)
        self._counts[split] = empty_counts(self.channels)

    def write(self, split: str, index: int, seq: np.ndarray, **arrays: np.ndarray) -> None:
        """Store one sequence ``(T, C, H, W)`` uint8 (values ≤ STORAGE_SCALE) at ``index`` of
        ``split``, with each declared optional array of it (``poses=(T, 3)``,
        ``flow=(T, 2, H, W)``, ``instances=(T, H, W)``; cast to the stored dtype)."""
        arr = self._arrays[split]
        if seq.shape != arr.shape[1:] or seq.dtype != np.uint8:
            raise DataError(
                f"split {split!r} index {index}: expected uint8 {arr.shape[1:]}, got {seq.dtype} {seq.shape}"
            )
        if self._written[split][index]:
            raise DataError(f"split {split!r} index {index} written twice")
        if set(arrays) != set(self.arrays):
            raise DataError(
                f"split {split!r} index {index}: the data set declares the optional arrays "
                f"{list(self.arrays)}, got {sorted(arrays)}"
            )
        for name, values in arrays.items():
            opt = self._optional[split, name]
            values = np.asarray(values)
            if values.shape != opt.shape[1:]:
                raise DataError(
                    f"split {split!r} index {index}: optional array {name!r} should have shape "
                    f"{opt.shape[1:]}, got {values.shape}"
                )
            opt.write(index, values.astype(opt.dtype, copy=False))
        arr.write(index, seq)
        self._written[split][index] = True
        count_classes(seq, self.channels, self._counts[split])

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._tmp is not None
        try:
            if exc_type is not None:
                return
            for split, done in self._written.items():
                if not done.all():
                    missing = np.flatnonzero(~done)[:5].tolist()
                    raise DataError(f"split {split!r}: sequences {missing}… were never written")
            for arr in (*self._arrays.values(), *self._optional.values()):
                arr.close(sync=True)
            self._arrays.clear()
            self._optional.clear()
            manifest = Manifest(
                root=self.out_dir,
                channels=self.channels,
                grid_shape=self.grid_shape,
                frame_interval=self.frame_interval,
                cell_size=self.cell_size,
                splits=self._splits,
                generator=self.generator,
                seed=self.seed,
                class_counts=self._counts,
                semantic_available=self.semantic_available,
                extra=self.extra,
                ego=self.ego,
                arrays=self.arrays,
            )
            (self._tmp / _OWNER).unlink()
            (self._tmp / MANIFEST).write_text(json.dumps(manifest.to_json(), indent=2))
            if self.out_dir.exists():
                shutil.rmtree(self.out_dir)
            os.replace(self._tmp, self.out_dir)
            self._tmp = None
        finally:
            for arr in (*self._arrays.values(), *self._optional.values()):
                arr.close(sync=False)
            self._arrays.clear()
            self._optional.clear()
            if self._tmp is not None and self._tmp.exists():
                shutil.rmtree(self._tmp, ignore_errors=True)


class _SplitFile:
    """A ``.npy`` file of shape ``shape`` and ``dtype`` written one sequence at a time with
    ``pwrite`` (not a memory map, whose dirty pages would stay resident: memory stays one
    sequence)."""

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: str = "uint8") -> None:
        self.dtype = np.dtype(dtype)
        header = np.lib.format.open_memmap(path, mode="w+", dtype=self.dtype, shape=shape)
        self.offset, self.shape = int(header.offset), shape
        del header  # the file now has its header and full (sparse) size
        self._fd: int | None = os.open(path, os.O_RDWR)
        self._seq = int(np.prod(shape[1:])) * self.dtype.itemsize

    def write(self, index: int, seq: np.ndarray) -> None:
        data = np.ascontiguousarray(seq).tobytes()
        assert self._fd is not None and len(data) == self._seq
        os.pwrite(self._fd, data, self.offset + index * self._seq)

    def close(self, *, sync: bool) -> None:
        if self._fd is not None:
            if sync:
                os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None


def _tmp_prefix(out_dir: Path) -> str:
    return f".{out_dir.name}.tmp-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(out_dir: str | os.PathLike) -> list[Path]:
    """Remove the temporary directories that killed writers of ``out_dir`` left behind (module
    docstring); returns the removed paths."""
    out_dir = Path(out_dir)
    if not out_dir.parent.is_dir():
        return []
    host = socket.gethostname()
    removed = []
    for cand in sorted(out_dir.parent.glob(_tmp_prefix(out_dir) + "*")):
        if not cand.is_dir():
            continue
        try:
            owner = json.loads((cand / _OWNER).read_text())
            stale = owner.get("host") == host and not _pid_alive(int(owner["pid"]))
        except FileNotFoundError:
            # No owner file: a writer killed before it wrote one, or one that has just created
            # the directory and not yet its owner file; only a killed writer's directory is a minute old.
            stale = time.time() - cand.stat().st_mtime > 60.0
        except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError):
            stale = False  # unreadable owner: not ours to judge
        if stale:
            shutil.rmtree(cand, ignore_errors=True)
            removed.append(cand)
    return removed
