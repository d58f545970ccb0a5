"""Strict validation of a data set directory before anything trains on it.

Every problem raises :class:`~ogm_lightning.errors.DataError` with the file, the field or index and
what was expected. The deep pass streams the arrays in chunks, so memory stays bounded for
Waymo-sized sets.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ogm_lightning.channels import SEMANTIC_CLASSES, STORAGE_SCALE
from ogm_lightning.data.format import Manifest, NpyRows, load_manifest, open_array, open_split
from ogm_lightning.errors import DataError

# Roughly 64 MiB of uint8 per chunk.
_CHUNK_BYTES = 64 * 2**20


def validate_dataset(
    root: str | os.PathLike,
    *,
    splits: Sequence[str] | None = None,
    min_length: dict[str, int] | None = None,
    deep: bool = True,
) -> Manifest:
    """Check a data set and return its manifest.

    Args:
        root: data set directory.
        splits: splits that must exist (default: every split the manifest lists).
        min_length: per split, the minimum sequence length needed (``context + horizon``).
        deep: also scan every value: range ``[0, STORAGE_SCALE]``, semantic channels one-hot
            (exactly one class at full scale per cell) or all zero when the manifest marks them
            absent; the optional arrays (:func:`check_optional_values`). Without ``deep`` the
            optional arrays' headers are still checked against the manifest.

    Raises:
        DataError: on the first problem found.
    """
    manifest = load_manifest(root)
    wanted = list(splits) if splits is not None else list(manifest.splits)
    for split in wanted:
        arr = open_split(manifest, split)
        need = (min_length or {}).get(split)
        if need is not None and arr.shape[1] < need:
            raise DataError(
                f"{manifest.split_path(split)}: sequences have {arr.shape[1]} frames, but context + "
                f"horizon needs {need} (split {split!r}); lower context/horizon or use longer sequences"
            )
        if deep:
            _check_values(manifest, split, arr)
        for name in manifest.arrays:
            open_array(manifest, split, name)
            if deep:
                _check_optional(manifest, split, name)
    return manifest


# A flow beyond this many grid sides per frame is no motion of anything on the grid.
_MAX_FLOW_GRIDS = 1.0


def _check_optional(manifest: Manifest, split: str, name: str) -> None:
    path = manifest.array_path(split, name)
    rows = NpyRows(path)
    per_seq = max(1, int(np.prod(rows.shape[1:])) * rows.dtype.itemsize)
    step = max(1, _CHUNK_BYTES // per_seq)
    for start in range(0, len(rows), step):
        check_optional_values(
            name,
            rows[start : start + step],
            grid_shape=manifest.grid_shape,
            where=str(path),
            first_index=start,
        )


def check_optional_values(
    name: str,
    chunk: np.ndarray,
    *,
    grid_shape: tuple[int, int],
    where: str,
    first_index: int = 0,
) -> None:
    """Check the values of sequences ``(n, T, ...)`` of the optional array ``name``
    (:mod:`ogm_lightning.data.format`): ``poses`` finite with yaw in ``[-pi, pi)``; ``flow``
    finite and at most one grid side (``max(H, W)`` cells) per frame in each component;
    ``instances`` needs no value check (every uint16 is an id).

    Raises:
        DataError: naming ``where``, the sequence (``first_index`` + position in ``chunk``), the
            frame (and cell) and the value found.
    """
    if name == "poses":
        bad = ~np.isfinite(chunk).all(axis=-1)
        if bad.any():
            n, t = np.argwhere(bad)[0]
            raise DataError(
                f"{where}: pose {chunk[n, t].tolist()} is not finite at sequence "
                f"{first_index + n}, frame {t} (expected (x, y, yaw) in metres and radians)"
            )
        yaw = chunk[..., 2]
        bad = (yaw < -np.pi) | (yaw >= np.pi)
        if bad.any():
            n, t = np.argwhere(bad)[0]
            raise DataError(
                f"{where}: yaw {yaw[n, t]:.6g} outside [-pi, pi) at sequence {first_index + n}, "
                f"frame {t} (wrap it, e.g. ogm_lightning.data.geometry.wrap_angle)"
            )
    elif name == "flow":
        limit = _MAX_FLOW_GRIDS * max(grid_shape)
        bad = ~np.isfinite(chunk) | (np.abs(chunk.astype(np.float32)) > limit)
        if bad.any():
            n, t, c, y, x = np.argwhere(bad)[0]
            raise DataError(
                f"{where}: flow_{'xy'[c]} {float(chunk[n, t, c, y, x]):.6g} at sequence "
                f"{first_index + n}, frame {t}, cell ({y}, {x}) is not finite or beyond "
                f"{limit:g} cells (one grid side) per frame"
            )


def _check_values(manifest: Manifest, split: str, arr: np.ndarray) -> None:
    per_seq = max(1, int(np.prod(arr.shape[1:])))
    step = max(1, _CHUNK_BYTES // per_seq)
    rows = NpyRows(manifest.split_path(split))  # read, not mapped: memory stays one chunk
    for start in range(0, arr.shape[0], step):
        check_stored_values(
            rows[start : start + step],
            manifest.channels,
            semantic_available=manifest.semantic_available,
            where=str(manifest.split_path(split)),
            first_index=start,
        )


def check_stored_values(
    chunk: np.ndarray,
    channels: Sequence[str],
    *,
    semantic_available: bool,
    where: str,
    first_index: int = 0,
) -> None:
    """Check stored sequences ``(n, T, C, H, W)`` uint8: values ``<= STORAGE_SCALE``; the semantic
    channels one-hot (exactly one class at full scale per cell) or, when ``semantic_available`` is
    ``False``, all zero.

    The one value check of the project: :func:`validate_dataset` runs it over a data set's chunks
    and the importers over each sequence before it is written.

    Raises:
        DataError: naming ``where``, the sequence (``first_index`` + position in ``chunk``), frame,
            channel and cell of the first bad value.
    """
    over = chunk > STORAGE_SCALE
    if over.any():
        n, t, c, y, x = np.argwhere(over)[0]
        raise DataError(
            f"{where}: value {chunk[n, t, c, y, x] / STORAGE_SCALE:.3f} outside [0, 1] at "
            f"sequence {first_index + n}, frame {t}, channel {channels[c]!r}, cell ({y}, {x})"
        )
    sem = [i for i, c in enumerate(channels) if c in SEMANTIC_CLASSES]
    if not sem:
        return
    s = chunk[:, :, sem]
    if semantic_available:
        bad = ((s != 0) & (s != STORAGE_SCALE)).any(axis=2) | (
            (s == STORAGE_SCALE).sum(axis=2, dtype=np.int16) != 1
        )
        what = "semantic channels are not one-hot (exactly one class per cell)"
    else:
        bad = (s != 0).any(axis=2)
        what = "semantic channels are marked absent in the manifest but hold values"
    if bad.any():
        n, t, y, x = np.argwhere(bad)[0]
        vals = {channels[i]: round(int(chunk[n, t, i, y, x]) / STORAGE_SCALE, 3) for i in sem}
        raise DataError(
            f"{where}: {what} at sequence {first_index + n}, frame {t}, cell ({y}, {x}): {vals}"
        )
