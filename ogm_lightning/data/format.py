"""On-disk data set format: a directory with ``manifest.json`` and one ``.npy`` array per split.

Layout::

    DIR/
      manifest.json       format version, channels, shape, frame interval, cell size, splits,
                          generator (name + parameters), seed, per-split class counts
      train.npy           uint8 (N_train, T, C, H, W), value = stored / STORAGE_SCALE
      val.npy             ...
      test.npy
      test_long.npy

Arrays are plain ``.npy`` files so that they can be memory-mapped (``np.load(mmap_mode="r")``):
several DataLoader workers share the page cache instead of copying the data set.

A data set is written by :class:`DatasetWriter` into a temporary sibling directory and renamed into
place only when every split is complete, so an interrupted generation never leaves a half data set.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, SEMANTIC_CLASSES, STORAGE_DTYPE, STORAGE_SCALE
from ogm_lightning.errors import DataError

FORMAT_VERSION = 1
SPLITS: tuple[str, ...] = ("train", "val", "test", "test_long")
MANIFEST = "manifest.json"

# Occupancy categories used for the class counts of the occupancy channel (study's rounding).
_FREE_BELOW = 1 / 3
_OCCUPIED_FROM = 2 / 3


@dataclass
class SplitInfo:
    """Description of one split as stored in the manifest."""

    num_sequences: int
    sequence_length: int
    file: str

    def to_json(self) -> dict[str, Any]:
        return {
            "num_sequences": self.num_sequences,
            "sequence_length": self.sequence_length,
            "file": self.file,
        }


@dataclass
class Manifest:
    """Parsed ``manifest.json`` of a data set.

    ``class_counts[split][name]`` holds ``{"samples": int, "frames": int, "cells": int}`` for each
    semantic class and for the occupancy categories ``occupied`` / ``free_space`` /
    ``unknown_space`` (by the thresholds 1/3 and 2/3 on the occupancy channel).
    """

    root: Path
    channels: tuple[str, ...]
    grid_shape: tuple[int, int]
    frame_interval: float
    cell_size: float
    splits: dict[str, SplitInfo]
    generator: dict[str, Any]
    seed: int | None
    class_counts: dict[str, dict[str, dict[str, int]]]
    semantic_available: bool = True
    format_version: int = FORMAT_VERSION
    scale: int = STORAGE_SCALE
    dtype: str = STORAGE_DTYPE
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.root / MANIFEST

    def split_path(self, split: str) -> Path:
        return self.root / self.splits[split].file

    def to_json(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "channels": list(self.channels),
            "semantic_available": self.semantic_available,
            "grid_shape": list(self.grid_shape),
            "dtype": self.dtype,
            "scale": self.scale,
            "frame_interval": self.frame_interval,
            "cell_size": self.cell_size,
            "splits": {k: v.to_json() for k, v in self.splits.items()},
            "generator": self.generator,
            "seed": self.seed,
            "class_counts": self.class_counts,
            **({"extra": self.extra} if self.extra else {}),
        }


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
    categories use the thresholds 1/3 and 2/3 of the occupancy probability.
    """
    for ci, name in enumerate(channels):
        if name in SEMANTIC_CLASSES:
            _add(counts[name], seq[:, ci] > STORAGE_SCALE // 2)
        elif name == "occupancy":
            occ = seq[:, ci]
            occupied = occ >= math.ceil(_OCCUPIED_FROM * STORAGE_SCALE)
            free = occ < math.ceil(_FREE_BELOW * STORAGE_SCALE)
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
        overwrite: replace an existing directory at ``out_dir`` when complete.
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
    ) -> None:
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not overwrite:
            raise DataError(
                f"{self.out_dir}: already exists; choose another --out or pass overwrite"
            )
        self.channels = tuple(channels)
        self.grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
        self.frame_interval = float(frame_interval)
        self.cell_size = float(cell_size)
        self.generator = dict(generator)
        self.seed = seed
        self.semantic_available = semantic_available
        self.extra = dict(extra or {})
        self._tmp: Path | None = None
        self._arrays: dict[str, np.memmap] = {}
        self._splits: dict[str, SplitInfo] = {}
        self._written: dict[str, np.ndarray] = {}
        self._counts: dict[str, dict[str, dict[str, int]]] = {}

    def __enter__(self) -> DatasetWriter:
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(
            tempfile.mkdtemp(prefix=f".{self.out_dir.name}.tmp-", dir=self.out_dir.parent)
        )
        return self

    def create_split(self, split: str, num_sequences: int, sequence_length: int) -> None:
        """Allocate ``split`` as a memory-mapped array ``(num_sequences, sequence_length, C, H, W)``."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter must be used as a context manager")
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r}; valid splits: {', '.join(SPLITS)}")
        if num_sequences < 1 or sequence_length < 1:
            raise DataError(f"split {split!r}: needs at least one sequence of at least one frame")
        shape = (num_sequences, sequence_length, len(self.channels), *self.grid_shape)
        fname = f"{split}.npy"
        self._arrays[split] = np.lib.format.open_memmap(
            self._tmp / fname, mode="w+", dtype=np.uint8, shape=shape
        )
        self._splits[split] = SplitInfo(num_sequences, sequence_length, fname)
        self._written[split] = np.zeros(num_sequences, dtype=bool)
        self._counts[split] = empty_counts(self.channels)

    def write(self, split: str, index: int, seq: np.ndarray) -> None:
        """Store one sequence ``(T, C, H, W)`` uint8 (values ≤ STORAGE_SCALE) at ``index`` of ``split``."""
        arr = self._arrays[split]
        if seq.shape != arr.shape[1:] or seq.dtype != np.uint8:
            raise DataError(
                f"split {split!r} index {index}: expected uint8 {arr.shape[1:]}, got {seq.dtype} {seq.shape}"
            )
        if self._written[split][index]:
            raise DataError(f"split {split!r} index {index} written twice")
        arr[index] = seq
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
            for arr in self._arrays.values():
                arr.flush()
            self._arrays.clear()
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
            )
            (self._tmp / MANIFEST).write_text(json.dumps(manifest.to_json(), indent=2))
            if self.out_dir.exists():
                shutil.rmtree(self.out_dir)
            os.replace(self._tmp, self.out_dir)
            self._tmp = None
        finally:
            self._arrays.clear()
            if self._tmp is not None and self._tmp.exists():
                shutil.rmtree(self._tmp, ignore_errors=True)


def _require(obj: Mapping[str, Any], key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if key not in obj:
        raise DataError(f"{where}: missing field {key!r}")
    val = obj[key]
    if not isinstance(val, typ) or isinstance(val, bool) and typ is not bool:
        raise DataError(
            f"{where}: field {key!r} should be {getattr(typ, '__name__', typ)}, got {val!r}"
        )
    return val


def load_manifest(root: str | os.PathLike) -> Manifest:
    """Read and check ``root/manifest.json`` (fields and types; not the arrays).

    Raises:
        DataError: ``root`` missing / not a directory, manifest missing or not JSON, unknown format
            version, missing or mistyped field, unknown channel names.
    """
    root = Path(root)
    if not root.exists():
        raise DataError(f"{root}: data set directory does not exist")
    if not root.is_dir():
        raise DataError(
            f"{root}: is not a directory (expected a data set directory with {MANIFEST})"
        )
    path = root / MANIFEST
    if not path.is_file():
        raise DataError(f"{path}: missing; {root} is not an ogm_lightning data set")
    try:
        raw = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise DataError(f"{path}: expected a JSON object at the top level")
    version = _require(raw, "format_version", int, str(path))
    if version != FORMAT_VERSION:
        raise DataError(
            f"{path}: format_version {version} is not supported (expected {FORMAT_VERSION})"
        )
    channels = tuple(_require(raw, "channels", list, str(path)))
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown:
        raise DataError(
            f"{path}: field 'channels' has unknown names {unknown}; valid: {list(CHANNELS)}"
        )
    grid = _require(raw, "grid_shape", list, str(path))
    if len(grid) != 2 or not all(isinstance(g, int) and g > 0 for g in grid):
        raise DataError(f"{path}: field 'grid_shape' should be [H, W] positive ints, got {grid}")
    dtype = raw.get("dtype", STORAGE_DTYPE)
    if dtype != STORAGE_DTYPE:
        raise DataError(f"{path}: field 'dtype' is {dtype!r}; only {STORAGE_DTYPE!r} is supported")
    scale = raw.get("scale", STORAGE_SCALE)
    if scale != STORAGE_SCALE:
        raise DataError(f"{path}: field 'scale' is {scale!r}; expected {STORAGE_SCALE}")
    splits_raw = _require(raw, "splits", dict, str(path))
    splits: dict[str, SplitInfo] = {}
    for name, info in splits_raw.items():
        where = f"{path}: splits.{name}"
        if name not in SPLITS:
            raise DataError(f"{where}: unknown split; valid: {', '.join(SPLITS)}")
        if not isinstance(info, dict):
            raise DataError(f"{where}: expected an object")
        n = _require(info, "num_sequences", int, where)
        t = _require(info, "sequence_length", int, where)
        f = _require(info, "file", str, where)
        if n < 1 or t < 1:
            raise DataError(f"{where}: num_sequences and sequence_length must be >= 1")
        if Path(f).name != f:
            raise DataError(f"{where}: file {f!r} must be a plain file name inside {root}")
        splits[name] = SplitInfo(n, t, f)
    counts = raw.get("class_counts", {})
    if not isinstance(counts, dict):
        raise DataError(f"{path}: field 'class_counts' should be an object")
    return Manifest(
        root=root,
        channels=channels,
        grid_shape=(grid[0], grid[1]),
        frame_interval=float(_require(raw, "frame_interval", (int, float), str(path))),
        cell_size=float(_require(raw, "cell_size", (int, float), str(path))),
        splits=splits,
        generator=raw.get("generator", {}),
        seed=raw.get("seed"),
        class_counts=counts,
        semantic_available=bool(raw.get("semantic_available", True)),
        format_version=version,
        extra=raw.get("extra", {}),
    )


def open_split(manifest: Manifest, split: str) -> np.ndarray:
    """Memory-map ``split`` read-only and check its header against the manifest.

    Returns:
        ``np.memmap`` uint8 ``(N, T, C, H, W)``.

    Raises:
        DataError: split not in the manifest, file missing, truncated, or whose shape / dtype disagree.
    """
    if split not in manifest.splits:
        raise DataError(
            f"{manifest.path}: split {split!r} is missing (has: {', '.join(manifest.splits) or 'none'})"
        )
    info = manifest.splits[split]
    path = manifest.split_path(split)
    if not path.is_file():
        raise DataError(f"{path}: missing (listed in {manifest.path} for split {split!r})")
    expected = (
        info.num_sequences,
        info.sequence_length,
        len(manifest.channels),
        *manifest.grid_shape,
    )
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as e:
        # numpy raises ValueError for truncated files ("cannot mmap" / "size mismatch")
        raise DataError(
            f"{path}: cannot be memory-mapped, the file is truncated or corrupt ({e})"
        ) from None
    except OSError as e:
        raise DataError(f"{path}: not a .npy array ({e})") from None
    if arr.dtype != np.uint8:
        raise DataError(f"{path}: dtype {arr.dtype}, expected uint8 as declared in {manifest.path}")
    if tuple(arr.shape) != expected:
        raise DataError(
            f"{path}: shape {tuple(arr.shape)} disagrees with {manifest.path} "
            f"(expected (num_sequences, sequence_length, channels, H, W) = {expected})"
        )
    return arr
