"""``arrays`` importer: plain arrays ``(N, T, C, H, W)`` in ``.npy`` / ``.npz``.

File format: see :mod:`ogm_lightning.data.sources`. A ``.npy`` input is read one sequence at a
time (:class:`~ogm_lightning.data.format.NpyRows`) and written one at a time, so importing a large
set needs memory for about one sequence only.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ogm_lightning.channels import (
    CHANNELS,
    DEFAULT_EGO_FOOTPRINT_M,
    SEMANTIC_CLASSES,
    STORAGE_SCALE,
)
from ogm_lightning.data.dempster_shafer import to_storage
from ogm_lightning.data.format import SPLITS, NpyRows
from ogm_lightning.data.sources._common import assign_splits, open_npz, write_sequences
from ogm_lightning.data.sources.driving_convert import FusionOptions
from ogm_lightning.data.validate import check_stored_values
from ogm_lightning.errors import ConfigError, DataError

__all__ = ["import_arrays"]


@dataclass
class _Part:
    """The sequences of one output split: ``indices`` of ``array`` (``None``: all, in order)."""

    array: np.ndarray
    where: str
    indices: np.ndarray | None = None

    @property
    def count(self) -> int:
        return len(self.array) if self.indices is None else len(self.indices)

    def source_index(self, i: int) -> int:
        return i if self.indices is None else int(self.indices[i])


def _check_channels(channels: Sequence[str]) -> tuple[tuple[str, ...], list[int]]:
    """Canonical output channels and the permutation from the array's order; ConfigError if bad."""
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown:
        raise ConfigError(f"channels {unknown} are not known; valid: {', '.join(CHANNELS)}")
    if len(set(channels)) != len(channels):
        raise ConfigError(f"channels {list(channels)} repeat a name")
    if "occupancy" not in channels:
        raise ConfigError(f"channels {list(channels)} must include 'occupancy' (the model input)")
    sem = [c for c in channels if c in SEMANTIC_CLASSES]
    if sem and len(sem) != len(SEMANTIC_CLASSES):
        missing = [c for c in SEMANTIC_CLASSES if c not in sem]
        raise ConfigError(f"semantic channels must be all six (one-hot) or none; missing {missing}")
    out = tuple(c for c in CHANNELS if c in channels)
    return out, [list(channels).index(c) for c in out]


def _check_array(arr: np.ndarray, where: str, channels: list[str], scale: float | None) -> None:
    if arr.ndim != 5:
        raise DataError(f"{where}: expected (N, T, C, H, W), got shape {arr.shape}")
    if arr.shape[2] != len(channels):
        raise DataError(
            f"{where}: {arr.shape[2]} channels but channels= names {len(channels)}: {channels}"
        )
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise DataError(f"{where}: empty array {arr.shape}")
    if arr.dtype.kind not in "fiub":
        raise DataError(f"{where}: dtype {arr.dtype} is not numeric")
    if arr.dtype.kind in "iub" and scale is None:
        raise ConfigError(
            f"{where}: integer dtype {arr.dtype} needs scale=... (e.g. 255 or {STORAGE_SCALE})"
        )


def _read(path: Path, key: str | None) -> tuple[dict[str, _Part], _Part | None]:
    """Split-named arrays of an ``.npz`` (``{split: part}``), or the single array to be split."""
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            rows = NpyRows(path)  # read row by row: bounded memory
        except DataError:
            try:  # e.g. a Fortran-order array: memory-mapped instead
                rows = np.load(path, mmap_mode="r", allow_pickle=False)
            except (OSError, ValueError) as e:
                raise DataError(f"{path}: cannot be read as .npy ({e})") from None
        return {}, _Part(rows, str(path))  # type: ignore[arg-type]
    if suffix != ".npz":
        raise DataError(f"{path}: unsupported file type; expected .npy or .npz")
    # .npz members cannot be memory-mapped: each imported member is loaded whole.
    with open_npz(path) as z:
        split_keys = [k for k in z.files if k in SPLITS]
        if split_keys and key is None:
            return {k: _Part(z[k], f"{path}: array {k!r}") for k in split_keys}, None
        k = key if key is not None else (z.files[0] if len(z.files) == 1 else None)
        if k is None or k not in z.files:
            raise DataError(
                f"{path}: pass key=... (keys: {z.files}; split-named keys are imported as splits)"
            )
        return {}, _Part(z[k], f"{path}: array {k!r}")


def _split_single(
    part: _Part,
    split: str | None,
    fractions: Mapping[str, float] | None,
    seed: int | None,
) -> dict[str, _Part]:
    """Cut the single array into splits: all into ``split``; with ``seed`` ``None`` contiguous
    blocks by ``fractions`` in array order; with a ``seed`` the sequences shuffled into the splits
    by :func:`~ogm_lightning.data.sources.assign_splits` (each split keeps array order)."""
    n = part.count
    if split is not None:
        if split not in SPLITS:
            raise ConfigError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
        return {split: part}
    names = [str(i) for i in range(n)]
    assigned = assign_splits(names, fractions=fractions, seed=0 if seed is None else seed)
    out: dict[str, _Part] = {}
    if seed is not None:
        for s in SPLITS:
            idx = np.array([i for i in range(n) if assigned[str(i)] == s], dtype=np.int64)
            if len(idx):
                where = f"{part.where} (sequences shuffled by seed {seed})"
                out[s] = _Part(part.array, where, idx)
        return out
    # Contiguous blocks (sequences next to each other often come from one recording).
    pos = 0
    for s in SPLITS:
        size = sum(1 for v in assigned.values() if v == s)
        if size:
            where = part.where if size == n else f"{part.where} (sequences {pos}..{pos + size - 1})"
            out[s] = _Part(part.array, where, np.arange(pos, pos + size))
            pos += size
    return out


def import_arrays(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    channels: Sequence[str],
    scale: float | None = None,
    key: str | None = None,
    split: str | None = None,
    fractions: Mapping[str, float] | None = None,
    seed: int | None = None,
    frame_interval: float = FusionOptions.frame_interval,
    cell_size: float = FusionOptions.cell_size,
    ego_footprint: tuple[float, float] | None = DEFAULT_EGO_FOOTPRINT_M,
    overwrite: bool = False,
) -> Path:
    """Import plain arrays ``(N, T, C, H, W)`` (format in :mod:`ogm_lightning.data.sources`).

    Args:
        path: ``.npy`` (read sequence by sequence) or ``.npz`` (each member loaded whole).
        out_dir: new data set directory.
        channels: names of the ``C`` channels in the array's order (from the canonical seven; must
            include ``occupancy``; semantic channels all six or none).
        scale: divide integer arrays by this (e.g. 255 or 254); required for integer dtypes.
        key: the ``.npz`` key to import (when the keys are not split names).
        split: put every sequence of a single array into this split.
        fractions: split fractions of a single array's sequences (default
            :data:`~ogm_lightning.data.sources.DEFAULT_FRACTIONS`).
        seed: ``None`` (default): each split is a contiguous block of the array, in array order
            (neighbouring sequences often come from one recording, so blocks keep them in one
            split). An integer: the sequences are shuffled into the splits with this seed (the
            same seed gives the same splits; each split keeps array order), recorded in the
            manifest. ``.npz`` files whose keys are split names keep their splits either way.
        frame_interval, cell_size: recorded in the manifest (default: those of
            :class:`~ogm_lightning.data.sources.driving_convert.FusionOptions`).
        ego_footprint: the ego ``(length, width)`` metres of the data, written to the manifest's
            ``ego`` (nothing is painted); ``None`` when the data hold no ego vehicle.
        overwrite: replace an existing ``out_dir``.
    """
    path = Path(path)
    channels = list(channels)
    out_channels, perm = _check_channels(channels)
    if scale is not None and not scale > 0:
        raise ConfigError(f"scale must be > 0, got {scale}")
    parts, single = _read(path, key)
    for part in [*parts.values(), *([single] if single is not None else [])]:
        _check_array(part.array, part.where, channels, scale)
    if single is not None:
        parts = _split_single(single, split, fractions, seed)
    if "train" not in parts:
        raise DataError(f"{path}: no training sequences (splits found: {sorted(parts)})")
    hw = tuple(int(v) for v in next(iter(parts.values())).array.shape[3:])
    for part in parts.values():
        if tuple(part.array.shape[3:]) != hw:
            raise DataError(
                f"{part.where}: grid {part.array.shape[3:]} differs from {hw} of the other splits"
            )
    semantic = any(c in SEMANTIC_CLASSES for c in out_channels)

    def sequences() -> Iterator[tuple[str, int, np.ndarray]]:
        for s, part in parts.items():
            for i in range(part.count):
                src = part.source_index(i)
                x = np.asarray(part.array[src], dtype=np.float64)
                if scale is not None:
                    x = x / float(scale)
                x = x[:, perm]
                _check_finite_range(x, part.where, src, out_channels)
                stored = to_storage(x)
                check_stored_values(
                    stored[None],
                    out_channels,
                    semantic_available=semantic,
                    where=part.where,
                    first_index=src,
                )
                yield s, i, stored

    return write_sequences(
        out_dir,
        {s: (p.count, int(p.array.shape[1])) for s, p in parts.items()},
        sequences(),
        channels=out_channels,
        grid_shape=hw,
        frame_interval=frame_interval,
        cell_size=cell_size,
        generator={
            "name": "import:arrays",
            "params": {"channels": channels, "scale": scale, "seed": seed},
            "sources": [str(path)],
        },
        seed=seed,
        semantic_available=semantic,
        overwrite=overwrite,
        ego_footprint=ego_footprint,
    )


def _check_finite_range(x: np.ndarray, where: str, index: int, channels: Sequence[str]) -> None:
    """Check one sequence ``(T, C, H, W)`` of floats in [0, 1]; DataError naming the index."""
    bad = ~np.isfinite(x)
    if bad.any():
        t, c, r, col = np.argwhere(bad)[0]
        raise DataError(
            f"{where}: NaN or Inf at sequence {index}, frame {t}, channel {channels[c]!r}, cell ({r}, {col})"
        )
    out = (x < 0) | (x > 1)
    if out.any():
        t, c, r, col = np.argwhere(out)[0]
        raise DataError(
            f"{where}: value {x[t, c, r, col]:.4g} outside [0, 1] at sequence {index}, frame {t}, "
            f"channel {channels[c]!r}, cell ({r}, {col})"
        )
