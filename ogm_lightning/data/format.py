"""On-disk data set format: a directory with ``manifest.json`` and one ``.npy`` array per split.

Layout::

    DIR/
      manifest.json       format version, channels, shape, frame interval, cell size, splits,
                          generator (name + parameters), seed, ego footprint, per-split class
                          counts
      train.npy           uint8 (N_train, T, C, H, W), value = stored / STORAGE_SCALE
      val.npy             ...
      test.npy
      test_long.npy
      train.poses.npy     optional per-frame arrays of a split, listed in the manifest's
      train.flow.npy      ``"arrays"`` (see "Optional arrays" below)
      train.instances.npy

Arrays are plain ``.npy`` files so that they can be memory-mapped (``np.load(mmap_mode="r")``):
several DataLoader workers share the page cache instead of copying the data set.

A data set is written by :class:`~ogm_lightning.data.writer.DatasetWriter` into
a temporary sibling directory and renamed into place only when every split is complete, so an
interrupted generation never leaves a half data set.

Ego footprint
-------------
``"ego": {"length_m": L, "width_m": W}`` is the ego vehicle's box in metres, centred on the grid's
ego origin and aligned with its forward axis (cells: divide by ``cell_size``); ``"ego": null``
says the data hold no ego vehicle (the toy world). The field is required. Read it as
:attr:`Manifest.ego`.

Optional arrays
---------------
``"arrays": [...]`` (required field, possibly empty) names the optional per-frame arrays every
split of the data set has, each in ``<split>.<name>.npy`` aligned with the split's sequences and
frames (``N`` sequences of ``T`` frames):

* ``poses``: float64 ``(N, T, 3)``, the pose ``(x, y, yaw)`` of each frame's grid (its ego
  origin and forward axis, :mod:`~ogm_lightning.data.geometry`) in a fixed frame of the
  sequence's recording: metres and radians, yaw wrapped to ``[-pi, pi)``. Every window of one
  recording shares that frame; only differences between frames of one sequence mean anything.
* ``flow``: float16 ``(N, T, 2, H, W)``, the true backward flow ``(flow_x, flow_y)`` in cells
  (``x``: towards larger columns, ``y``: towards larger rows) in the ego-centred grids, ego
  motion included: the point under the centre ``c`` of a cell of frame ``t`` lay at
  ``c - flow[t, :, c]`` of frame ``t - 1``'s grid. On an object's cells it follows the object;
  everywhere else (the static world, free and unknown space) it is the ego's motion alone
  (:func:`ego_flow` of the two poses), so ``flow - ego_flow`` is the objects' own motion
  expressed in frame ``t``'s grid, zero off objects. Frame 0 of a sequence holds the motion
  since the recording's previous frame, zero when the recording has none.
* ``instances``: uint16 ``(N, T, H, W)``, the object whose footprint covers each cell (``0``: no
  object; ids are unique within a recording). It comes with ``flow``: objects seen in the last
  context frame are *observed*, the rest *occluded* (:func:`observed_codes`).

``poses`` needs no other array; ``flow`` and ``instances`` are written together.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ogm_lightning.channels import (
    CHANNELS,
    DEFAULT_EGO_FOOTPRINT_M,
    OCCUPANCY_THRESHOLDS,
    STORAGE_DTYPE,
    STORAGE_SCALE,
)
from ogm_lightning.data.geometry import (
    cell_centres,
    metric_to_grid,
    rectangle_mask,
    relative_pose,
    to_parent,
)
from ogm_lightning.errors import ConfigError, DataError

if TYPE_CHECKING:  # torch is imported where a tensor is made: the data commands start without it
    import torch

FORMAT_VERSION = 3
SPLITS: tuple[str, ...] = ("train", "val", "test", "test_long")
MANIFEST = "manifest.json"

OPTIONAL_ARRAYS: dict[str, str] = {"poses": "float64", "flow": "float16", "instances": "uint16"}
"""Optional per-frame arrays of the format (module docstring) and their stored dtype."""

OBJECT_NONE, OBJECT_OBSERVED, OBJECT_OCCLUDED = 0, 1, 2
"""Codes of :func:`observed_codes`: no object, an object seen at the context's end, one not."""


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
    ``unknown_space`` (by :data:`~ogm_lightning.channels.OCCUPANCY_THRESHOLDS` on the occupancy
    channel). ``ego`` is the ego footprint ``(length, width)`` in metres, or ``None`` when the data
    hold no ego vehicle (module docstring).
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
    ego: tuple[float, float] | None = DEFAULT_EGO_FOOTPRINT_M
    arrays: tuple[str, ...] = ()

    @property
    def path(self) -> Path:
        return self.root / MANIFEST

    def split_path(self, split: str) -> Path:
        return self.root / self.splits[split].file

    def array_path(self, split: str, name: str) -> Path:
        """File of the optional array ``name`` of ``split`` (``<split>.<name>.npy``)."""
        return self.root / array_file(split, name)

    def array_shape(self, split: str, name: str) -> tuple[int, ...]:
        """The shape the optional array ``name`` of ``split`` has (module docstring)."""
        info = self.splits[split]
        n, t = info.num_sequences, info.sequence_length
        return {"poses": (n, t, 3), "flow": (n, t, 2, *self.grid_shape)}.get(
            name, (n, t, *self.grid_shape)
        )

    def ego_mask(self) -> torch.Tensor | None:
        """``(H, W)`` bool tensor of the ego footprint's cells (cell centres inside the ``ego``
        box, centred on the grid and aligned with its rows, as the writers paint it), or
        ``None`` when the data hold no ego vehicle. The object metrics' ``ego_mask`` option."""
        if self.ego is None:
            return None
        import torch

        box = rectangle_mask(*self.ego, grid_size=self.grid_shape, cell_size=self.cell_size)
        return torch.from_numpy(np.ascontiguousarray(box))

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
            "ego": ego_to_json(self.ego),
            "arrays": list(self.arrays),
            "class_counts": self.class_counts,
            **({"extra": self.extra} if self.extra else {}),
        }


def array_file(split: str, name: str) -> str:
    """File name of the optional array ``name`` of ``split``."""
    return f"{split}.{name}.npy"


def check_arrays(names: Sequence[str], where: str) -> tuple[str, ...]:
    """``names`` as a tuple in :data:`OPTIONAL_ARRAYS` order, checked: known names, no repeats,
    ``flow`` and ``instances`` together; :class:`DataError` naming ``where`` otherwise."""
    names = list(names)
    unknown = [n for n in names if n not in OPTIONAL_ARRAYS]
    if unknown or len(set(names)) != len(names):
        raise DataError(
            f"{where}: optional arrays {names} should be distinct names of {list(OPTIONAL_ARRAYS)}"
        )
    if ("flow" in names) != ("instances" in names):
        raise DataError(
            f"{where}: optional arrays 'flow' and 'instances' come together, got {names}"
        )
    return tuple(n for n in OPTIONAL_ARRAYS if n in names)


def ego_to_json(ego: tuple[float, float] | None) -> dict[str, float] | None:
    """The manifest's ``ego`` field of a footprint ``(length, width)`` metres (``None``: no ego)."""
    return None if ego is None else {"length_m": float(ego[0]), "width_m": float(ego[1])}


def check_ego(
    ego: tuple[float, float] | None, where: str = "ego_footprint"
) -> tuple[float, float] | None:
    """``ego`` as a ``(length, width)`` pair of positive metres, or ``None``; ConfigError otherwise."""
    if ego is None:
        return None
    try:
        length, width = (float(v) for v in ego)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{where} must be (length, width) in metres or None, got {ego!r}"
        ) from None
    if not (length > 0 and width > 0):
        raise ConfigError(f"{where} must be positive (length, width) metres, got {ego!r}")
    return (length, width)


def _ego_from_json(raw: Mapping[str, Any], path: Path) -> tuple[float, float] | None:
    if "ego" not in raw:
        raise DataError(f'{path}: missing field \'ego\' (null or {{"length_m": L, "width_m": W}})')
    ego = raw["ego"]
    if ego is None:
        return None
    if not isinstance(ego, dict):
        raise DataError(f'{path}: field \'ego\' should be null or {{"length_m": L, "width_m": W}}')
    where = f"{path}: ego"
    length = float(require_field(ego, "length_m", (int, float), where))
    width = float(require_field(ego, "width_m", (int, float), where))
    if not (length > 0 and width > 0):
        raise DataError(f"{where}: length_m and width_m must be > 0, got {length}, {width}")
    return (length, width)


def require_field(
    obj: Mapping[str, Any], key: str, typ: type | tuple[type, ...], where: str
) -> Any:
    """``obj[key]``, checked to be of ``typ`` (a bool is never an int); a :class:`DataError`
    naming ``where`` and the field otherwise."""
    if key not in obj:
        raise DataError(f"{where}: missing field {key!r}")
    val = obj[key]
    if isinstance(val, bool) and typ is not bool or not isinstance(val, typ):
        types = typ if isinstance(typ, tuple) else (typ,)
        name = " or ".join(t.__name__ for t in types)
        raise DataError(f"{where}: field {key!r} should be {name}, got {val!r}")
    return val


def read_manifest_json(root: Path, *, what: str, hint: str = "") -> dict[str, Any]:
    """The JSON object in ``root/manifest.json``: a :class:`DataError` naming the path when the
    directory or the file is missing, the file is not JSON or not an object. ``what`` names the
    expected kind of directory in the message, ``hint`` is appended to a missing manifest's."""
    if not root.exists():
        raise DataError(f"{root}: directory does not exist (expected a {what} with {MANIFEST})")
    if not root.is_dir():
        raise DataError(f"{root}: is not a directory (expected a {what} with {MANIFEST})")
    path = root / MANIFEST
    if not path.is_file():
        raise DataError(f"{path}: missing; {root} is not an ogm_lightning {what}{hint}")
    try:
        raw = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise DataError(f"{path}: expected a JSON object at the top level")
    return raw


def load_manifest(root: str | os.PathLike) -> Manifest:
    """Read and check ``root/manifest.json`` (fields and types; not the arrays).

    Raises:
        DataError: ``root`` missing / not a directory, manifest missing or not JSON, unknown format
            version, missing or mistyped field, unknown channel names.
    """
    root = Path(root)
    path = root / MANIFEST
    raw = read_manifest_json(root, what="data set")
    version = require_field(raw, "format_version", int, str(path))
    if version != FORMAT_VERSION:
        raise DataError(
            f"{path}: format_version {version} is not supported (expected {FORMAT_VERSION})"
        )
    channels = tuple(require_field(raw, "channels", list, str(path)))
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown:
        raise DataError(
            f"{path}: field 'channels' has unknown names {unknown}; valid: {list(CHANNELS)}"
        )
    grid = require_field(raw, "grid_shape", list, str(path))
    if len(grid) != 2 or not all(isinstance(g, int) and g > 0 for g in grid):
        raise DataError(f"{path}: field 'grid_shape' should be [H, W] positive ints, got {grid}")
    dtype = raw.get("dtype", STORAGE_DTYPE)
    if dtype != STORAGE_DTYPE:
        raise DataError(f"{path}: field 'dtype' is {dtype!r}; only {STORAGE_DTYPE!r} is supported")
    scale = raw.get("scale", STORAGE_SCALE)
    if scale != STORAGE_SCALE:
        raise DataError(f"{path}: field 'scale' is {scale!r}; expected {STORAGE_SCALE}")
    splits_raw = require_field(raw, "splits", dict, str(path))
    splits: dict[str, SplitInfo] = {}
    for name, info in splits_raw.items():
        where = f"{path}: splits.{name}"
        if name not in SPLITS:
            raise DataError(f"{where}: unknown split; valid: {', '.join(SPLITS)}")
        if not isinstance(info, dict):
            raise DataError(f"{where}: expected an object")
        n = require_field(info, "num_sequences", int, where)
        t = require_field(info, "sequence_length", int, where)
        f = require_field(info, "file", str, where)
        if n < 1 or t < 1:
            raise DataError(f"{where}: num_sequences and sequence_length must be >= 1")
        if Path(f).name != f:
            raise DataError(f"{where}: file {f!r} must be a plain file name inside {root}")
        splits[name] = SplitInfo(n, t, f)
    arrays = require_field(raw, "arrays", list, str(path))
    if not all(isinstance(a, str) for a in arrays):
        raise DataError(f"{path}: field 'arrays' should be a list of names, got {arrays}")
    arrays = check_arrays(arrays, f"{path}: field 'arrays'")
    counts = raw.get("class_counts", {})
    if not isinstance(counts, dict):
        raise DataError(f"{path}: field 'class_counts' should be an object")
    return Manifest(
        root=root,
        channels=channels,
        grid_shape=(grid[0], grid[1]),
        frame_interval=float(require_field(raw, "frame_interval", (int, float), str(path))),
        cell_size=float(require_field(raw, "cell_size", (int, float), str(path))),
        splits=splits,
        generator=raw.get("generator", {}),
        seed=raw.get("seed"),
        class_counts=counts,
        semantic_available=bool(raw.get("semantic_available", True)),
        format_version=version,
        extra=raw.get("extra", {}),
        ego=_ego_from_json(raw, path),
        arrays=arrays,
    )


class NpyRows:
    """Read-only rows of a ``.npy`` array, read with ``pread`` instead of a memory map.

    A long scan over a memory-mapped file keeps every page it touched resident in the process
    (its RSS grows to the file's size); reading rows into fresh buffers keeps memory bounded by
    the rows asked for. Only C-order arrays without objects are supported (``np.save`` writes
    those); index with an int (one row) or a step-1 slice (consecutive rows).

    Raises:
        DataError: not a ``.npy`` file, or a Fortran-order / object array.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        try:
            with open(self.path, "rb") as f:
                version = np.lib.format.read_magic(f)
                read = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, fortran, dtype = read(f)
                self.offset = f.tell()
        except (OSError, ValueError) as e:
            raise DataError(f"{self.path}: cannot be read as .npy ({e})") from None
        if fortran or dtype.hasobject:
            raise DataError(
                f"{self.path}: expected a C-order numeric .npy array (np.save writes one)"
            )
        self.shape: tuple[int, ...] = tuple(int(v) for v in shape)
        self.dtype = np.dtype(dtype)
        self.ndim = len(self.shape)
        self._row = int(np.prod(self.shape[1:], dtype=np.int64)) if self.ndim else 1
        expected = self.offset + self._row * self.dtype.itemsize * (
            self.shape[0] if self.ndim else 1
        )
        if self.path.stat().st_size < expected:
            raise DataError(
                f"{self.path}: truncated ({self.path.stat().st_size} < {expected} bytes)"
            )

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key: int | slice) -> np.ndarray:
        if isinstance(key, slice):
            start, stop, step = key.indices(len(self))
            if step != 1:
                raise IndexError("NpyRows supports step-1 slices only")
            n, shape = max(0, stop - start), (max(0, stop - start), *self.shape[1:])
        else:
            start = int(key) + (len(self) if int(key) < 0 else 0)
            if not 0 <= start < len(self):
                raise IndexError(f"row {key} out of range for {len(self)} rows")
            n, shape = 1, self.shape[1:]
        size = n * self._row * self.dtype.itemsize
        pos = self.offset + start * self._row * self.dtype.itemsize
        buf = bytearray(size)
        with open(self.path, "rb", buffering=0) as f:
            f.seek(pos)
            got = f.readinto(buf)
        if got != size:
            raise DataError(f"{self.path}: truncated at row {start}")
        return np.frombuffer(buf, dtype=self.dtype).reshape(shape)


def open_npy(path: Path, *, declared_in: str) -> np.ndarray:
    """Memory-map the ``.npy`` file ``path`` read-only (any dtype and shape; callers check them).

    ``declared_in`` says where the file is listed, for the messages (e.g.
    ``"DIR/manifest.json for split 'train'"``).

    Raises:
        DataError: the file is missing, truncated / corrupt, or not a ``.npy`` array.
    """
    if not path.is_file():
        raise DataError(f"{path}: missing (listed in {declared_in})")
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as e:
        # numpy raises ValueError for truncated files ("cannot mmap" / "size mismatch")
        raise DataError(
            f"{path}: cannot be memory-mapped, the file is truncated or corrupt ({e})"
        ) from None
    except OSError as e:
        raise DataError(f"{path}: not a .npy array ({e})") from None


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
    expected = (
        info.num_sequences,
        info.sequence_length,
        len(manifest.channels),
        *manifest.grid_shape,
    )
    arr = open_npy(path, declared_in=f"{manifest.path} for split {split!r}")
    if arr.dtype != np.uint8:
        raise DataError(f"{path}: dtype {arr.dtype}, expected uint8 as declared in {manifest.path}")
    if tuple(arr.shape) != expected:
        raise DataError(
            f"{path}: shape {tuple(arr.shape)} disagrees with {manifest.path} "
            f"(expected (num_sequences, sequence_length, channels, H, W) = {expected})"
        )
    return arr


def open_array(manifest: Manifest, split: str, name: str) -> np.ndarray:
    """Memory-map the optional array ``name`` of ``split`` read-only, its header checked.

    Returns:
        ``np.memmap`` of the dtype and shape of :data:`OPTIONAL_ARRAYS` (module docstring).

    Raises:
        DataError: the data set has no such array (the manifest's ``arrays``), the file is
            missing or truncated, or its dtype / shape disagree with the manifest.
    """
    if name not in manifest.arrays:
        raise DataError(
            f"{manifest.path}: the data set has no optional array {name!r} "
            f"(field 'arrays': {list(manifest.arrays)})"
        )
    if split not in manifest.splits:
        raise DataError(f"{manifest.path}: split {split!r} is missing")
    path = manifest.array_path(split, name)
    arr = open_npy(path, declared_in=f"{manifest.path} field 'arrays' for split {split!r}")
    dtype = OPTIONAL_ARRAYS[name]
    if arr.dtype != np.dtype(dtype):
        raise DataError(f"{path}: dtype {arr.dtype}, expected {dtype} for the array {name!r}")
    expected = manifest.array_shape(split, name)
    if tuple(arr.shape) != expected:
        raise DataError(
            f"{path}: shape {tuple(arr.shape)} disagrees with {manifest.path} (expected {expected}: "
            f"split {split!r} has {expected[0]} sequences of {expected[1]} frames)"
        )
    return arr


def ego_flow(
    previous: np.ndarray, current: np.ndarray, grid_shape: tuple[int, int], cell_size: float
) -> np.ndarray:
    """The flow of the static world between two ego-centred grids: ``(2, H, W)`` float64
    ``(flow_x, flow_y)`` in cells, the convention of the ``flow`` array (module docstring).

    Args:
        previous: pose ``(3,)`` of frame ``t - 1``'s grid (``poses[t - 1]``).
        current: pose ``(3,)`` of frame ``t``'s grid, in the same fixed frame.
        grid_shape: ``(H, W)``.
        cell_size: metres per cell.
    """
    centres = cell_centres(grid_shape, cell_size)
    # cell centres of frame t expressed in frame t-1's ego frame, then in its grid
    before = metric_to_grid(
        to_parent(centres, relative_pose(previous, current)), grid_shape, cell_size
    )
    now = metric_to_grid(centres, grid_shape, cell_size)
    d = now - before  # (H, W, 2) = (d_row, d_col)
    return np.stack([d[..., 1], d[..., 0]])


def observed_codes(instances: np.ndarray, occupancy: np.ndarray, context: int) -> np.ndarray:
    """Which object cells are observed and which occluded, relative to a sequence's context end.

    An object (instance id) is *observed* when at least one cell of its footprint is occupied
    (stored occupancy at or above the occupied threshold of
    :data:`~ogm_lightning.channels.OCCUPANCY_THRESHOLDS`) in frame ``context - 1``, the last
    context frame; every other object is *occluded* (not yet seen, or hidden).

    Args:
        instances: ``(T, H, W)`` uint16 instance ids (``0``: no object).
        occupancy: ``(T, H, W)`` stored occupancy, uint8 in ``[0, STORAGE_SCALE]``.
        context: observed frames, ``1 <= context <= T``.

    Returns:
        ``(T, H, W)`` uint8: :data:`OBJECT_NONE` off objects, :data:`OBJECT_OBSERVED` on the
        cells of observed objects, :data:`OBJECT_OCCLUDED` on those of occluded ones, in every
        frame.
    """
    last = context - 1
    seen = instances[last][occupancy[last] >= math.ceil(OCCUPANCY_THRESHOLDS[1] * STORAGE_SCALE)]
    seen = np.unique(seen[seen > 0])
    out = np.where(instances > 0, OBJECT_OCCLUDED, OBJECT_NONE).astype(np.uint8)
    out[np.isin(instances, seen)] = OBJECT_OBSERVED
    return out
