"""``ogm`` importer: evidential grid arrays of the field's public OGM-prediction code (HDF5 /
hickle / ``.npz``).

File format: see :mod:`ogm_lightning.data.sources`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, DEFAULT_EGO_FOOTPRINT_M
from ogm_lightning.data.dempster_shafer import to_storage
from ogm_lightning.data.sources._common import (
    Recording,
    assign_splits,
    expand_sources,
    open_npz,
    resolve_windows,
    write_windows,
)
from ogm_lightning.data.sources.driving_convert import FusionOptions
from ogm_lightning.errors import ConfigError, DataError

__all__ = ["import_ogm_arrays"]

_GRID_KEYS = ("X", "data", "data_0", "grids", "masses", "occupancy")
_HDF5_SUFFIXES = (".hkl", ".h5", ".hdf5", ".hickle")


def _h5_datasets(group: Any, prefix: str = "") -> dict[str, Any]:
    import h5py

    out: dict[str, Any] = {}
    for k in group:
        item = group[k]
        name = f"{prefix}/{k}" if prefix else k
        if isinstance(item, h5py.Dataset):
            out[name] = item
        elif isinstance(item, h5py.Group):
            out.update(_h5_datasets(item, name))
    return out


def _pick_grid_key(
    path: Path, shapes: dict[str, tuple[tuple[int, ...], str]], key: str | None
) -> str:
    if key is not None:
        if key not in shapes:
            raise DataError(f"{path}: no dataset {key!r}; datasets: {sorted(shapes)}")
        return key
    cands = [k for k, (s, kind) in shapes.items() if kind in "fiu" and len(s) in (3, 4)]
    if len(cands) == 1:
        return cands[0]
    for k in _GRID_KEYS:
        for c in cands:
            if c == k or c.split("/")[-1] == k:
                return c
    raise DataError(
        f"{path}: cannot tell which dataset holds the grids (candidates {cands or 'none'}); pass key=..."
    )


def _decode_names(arr: np.ndarray) -> np.ndarray:
    if arr.dtype.kind == "S" or arr.dtype.kind == "O":
        return np.array([v.decode() if isinstance(v, bytes) else str(v) for v in arr.ravel()])
    return arr.ravel().astype(str)


def _read_sources_h5(path: Path, name: str) -> np.ndarray | None:
    import h5py

    with h5py.File(path, "r") as f:
        node = f.get(name)
        if node is None and name == "":
            node = f
        if node is None:
            return None
        if isinstance(node, h5py.Dataset):
            return _decode_names(np.asarray(node[()]))
        # hickle list of strings: one dataset per item, named ..._<index>; or a single child dataset.
        items = _h5_datasets(node)
        if len(items) == 1:
            return _decode_names(np.asarray(next(iter(items.values()))[()]))

        def index(k: str) -> int:
            m = re.search(r"(\d+)$", k)
            return int(m.group(1)) if m else -1

        keys = sorted(items, key=index)
        return np.array([_decode_names(np.atleast_1d(np.asarray(items[k][()])))[0] for k in keys])


def _sibling_sources(path: Path) -> Path | None:
    m = re.match(r"^X_(.+)$", path.stem)
    if not m:
        return None
    for suffix in (path.suffix, *_HDF5_SUFFIXES, ".npz", ".npy"):
        cand = path.with_name(f"sources_{m.group(1)}{suffix}")
        if cand.is_file():
            return cand
    return None


class _GridFile:
    """Lazy access to the grids (and the recording names) of one ``ogm`` file."""

    def __init__(self, path: Path, key: str | None, sources_key: str) -> None:
        self.path = path
        self.is_h5 = path.suffix.lower() in _HDF5_SUFFIXES
        self._cache: np.ndarray | None = None
        if self.is_h5:
            import h5py

            try:
                with h5py.File(path, "r") as f:
                    shapes = {k: (d.shape, d.dtype.kind) for k, d in _h5_datasets(f).items()}
                    has_sources = sources_key in f  # a dataset or a group (hickle list)
            except OSError as e:
                raise DataError(f"{path}: not an HDF5 / hickle file ({e})") from None
            # Datasets inside the sources group are names, not grid candidates.
            shapes = {k: v for k, v in shapes.items() if not k.startswith(f"{sources_key}/")}
        elif path.suffix.lower() == ".npz":
            with open_npz(path) as z:
                shapes = {k: (z[k].shape, z[k].dtype.kind) for k in z.files}
            has_sources = sources_key in shapes
        else:
            raise DataError(f"{path}: unsupported file type; expected .hkl / .h5 / .hdf5 / .npz")
        self.key = _pick_grid_key(path, shapes, key)
        shape, kind = shapes[self.key]
        where = f"{path}: dataset {self.key!r}"
        if kind not in "fiu":
            raise DataError(f"{where}: expected numbers, got dtype kind {kind!r}")
        # Layout: (N, H, W), (N, H, W, C) or (N, C, H, W) with C in {1, 2}.
        if len(shape) == 3:
            self.channels_last, self.c = True, 1
        elif shape[-1] in (1, 2):
            self.channels_last, self.c = True, shape[-1]
        elif shape[1] in (1, 2):
            self.channels_last, self.c = False, shape[1]
        else:
            raise DataError(
                f"{where}: shape {shape}; expected (N, H, W, 2) [m_occ, m_free], (N, H, W, 1) / (N, H, W) "
                "probabilities, or channels-first (N, 2|1, H, W)"
            )
        self.n = int(shape[0])
        self.hw = (
            (int(shape[1]), int(shape[2])) if self.channels_last else (int(shape[2]), int(shape[3]))
        )
        # Recording names.
        names: np.ndarray | None = None
        src_where = f"{path}: {sources_key!r}"
        if has_sources:
            names = self._read_names(path, sources_key)
        else:
            sib = _sibling_sources(path)
            if sib is not None:
                src_where = str(sib)
                names = self._read_names(sib, "")
        if names is None:
            names = np.full(self.n, path.stem)
        if names.shape != (self.n,):
            raise DataError(
                f"{src_where}: {names.shape[0]} recording names for {self.n} frames (one per frame expected)"
            )
        self.names = names

    @staticmethod
    def _read_names(path: Path, key: str) -> np.ndarray:
        if path.suffix.lower() in _HDF5_SUFFIXES:
            try:
                names = _read_sources_h5(path, key)
            except OSError as e:
                raise DataError(f"{path}: not an HDF5 / hickle file ({e})") from None
            if names is None:
                raise DataError(f"{path}: no dataset {key!r} with recording names")
            return names
        if path.suffix.lower() == ".npy":
            return _decode_names(np.load(path, allow_pickle=False))
        with open_npz(path) as z:
            k = key or (z.files[0] if len(z.files) == 1 else "sources")
            if k not in z.files:
                raise DataError(f"{path}: no array {k!r} with recording names; keys: {z.files}")
            return _decode_names(z[k])

    def read(self, start: int, stop: int) -> np.ndarray:
        """Frames ``[start, stop)`` as float64 ``(n, H, W, C)``.

        HDF5 files are read slice by slice (bounded memory); an ``.npz`` member cannot be
        memory-mapped, so it is loaded once and kept while this file is imported.
        """
        if self.is_h5:
            import h5py

            with h5py.File(self.path, "r") as f:
                x = np.asarray(f[self.key][start:stop])
        else:
            if self._cache is None:
                with open_npz(self.path) as z:
                    self._cache = z[self.key]
            x = self._cache[start:stop]
        x = x.astype(np.float64)
        if x.ndim == 3:
            x = x[..., None]
        elif not self.channels_last:
            x = np.moveaxis(x, 1, -1)
        return x


def _ogm_occupancy(x: np.ndarray, layout: str, where: str, offset: int) -> np.ndarray:
    """Pignistic occupancy ``(n, H, W)`` of masses / probabilities ``(n, H, W, C)``; checks values."""
    bad = ~np.isfinite(x)
    if bad.any():
        n, r, c, ch = np.argwhere(bad)[0]
        raise DataError(f"{where}: NaN or Inf at frame {offset + n}, cell ({r}, {c}), channel {ch}")
    out = (x < 0) | (x > 1)
    if out.any():
        n, r, c, ch = np.argwhere(out)[0]
        raise DataError(
            f"{where}: value {x[n, r, c, ch]:.4g} outside [0, 1] at frame {offset + n}, cell ({r}, {c}), channel {ch}"
        )
    if x.shape[-1] == 1:
        return x[..., 0]
    occ, free = (x[..., 0], x[..., 1]) if layout == "occ_free" else (x[..., 1], x[..., 0])
    # The field's code stores masses as float16: allow its rounding (~1e-3) before complaining.
    over = occ + free > 1 + 5e-3
    if over.any():
        n, r, c = np.argwhere(over)[0]
        raise DataError(
            f"{where}: m_occ + m_free = {occ[n, r, c] + free[n, r, c]:.4g} > 1 at frame {offset + n}, "
            f"cell ({r}, {c}) (masses of one cell must sum to at most 1; is layout={layout!r} right?)"
        )
    return np.clip(occ + 0.5 * (1.0 - occ - free), 0.0, 1.0)


def _split_from_stem(stem: str) -> str | None:
    m = re.search(r"(?:^|[_\-.])(test_long|train|val|test)$", stem)
    return m.group(1) if m else None


def import_ogm_arrays(
    paths: Sequence[str | os.PathLike] | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    key: str | None = None,
    sources_key: str = "sources",
    layout: str = "occ_free",
    split_of: Mapping[str, str] | None = None,
    fractions: Mapping[str, float] | None = None,
    window_lengths: Mapping[str, int] | None = None,
    seed: int = 0,
    frame_interval: float = FusionOptions.frame_interval,
    cell_size: float = FusionOptions.cell_size,
    ego_footprint: tuple[float, float] | None = DEFAULT_EGO_FOOTPRINT_M,
    overwrite: bool = False,
) -> Path:
    """Import evidential grid arrays of the field's public code (format in the module docstring).

    Args:
        paths: ``.hkl`` / ``.h5`` / ``.hdf5`` / ``.npz`` files or directories of them (``sources_*``
            files in a directory are read as names, not as grids).
        out_dir: new data set directory.
        key: dataset holding the grids (default: detected).
        sources_key: dataset holding the per-frame recording names in the same file.
        layout: ``"occ_free"`` (``[m_occ, m_free]``, the field's order) or ``"free_occ"``.
        split_of: recording name (``"<file stem>:<source>"``), source name or file stem → split;
            default: when every file stem ends in a split name each file feeds that split,
            otherwise :func:`assign_splits` with ``fractions`` / ``seed``.
        window_lengths: frames per window per split.
        frame_interval, cell_size: recorded in the manifest (default: those of
            :class:`~ogm_lightning.data.sources.driving_convert.FusionOptions`).
        ego_footprint: the ego ``(length, width)`` metres of the recordings, written to the
            manifest's ``ego`` (the grids are taken as they are; nothing is painted); ``None`` when
            the grids hold no ego vehicle.
        overwrite: replace an existing ``out_dir``.
    """
    if layout not in ("occ_free", "free_occ"):
        raise ConfigError(f"layout must be 'occ_free' or 'free_occ', got {layout!r}")
    files = [
        p
        for p in expand_sources(paths, (*_HDF5_SUFFIXES, ".npz"))
        if not p.stem.startswith("sources_")
    ]
    if not files:
        raise DataError("no grid files given (only sources_* files found)")
    grids = [_GridFile(p, key, sources_key) for p in files]
    shapes = {g.hw for g in grids}
    if len(shapes) != 1:
        raise DataError(
            f"grid files disagree on the grid size: {sorted(shapes)} ({[str(g.path) for g in grids]})"
        )
    hw = shapes.pop()
    # Recordings: maximal runs of equal consecutive names (PredNet's rule), named file:name.
    runs: list[tuple[_GridFile, str, str, int, int]] = []  # file, run name, source, start, stop
    seen: dict[str, int] = {}
    for g in grids:
        change = np.flatnonzero(g.names[1:] != g.names[:-1]) + 1
        starts = np.concatenate([[0], change])
        stops = np.concatenate([change, [g.n]])
        for a, b in zip(starts, stops):
            src = str(g.names[a])
            base = f"{g.path.stem}:{src}"
            k = seen.get(base, 0)
            seen[base] = k + 1
            runs.append((g, base if k == 0 else f"{base}#{k}", src, int(a), int(b)))
    run_names = [r[1] for r in runs]
    if split_of is None:
        file_split = {g.path.stem: _split_from_stem(g.path.stem) for g in grids}
        if all(file_split.values()):
            splits = {r[1]: file_split[r[0].path.stem] for r in runs}  # type: ignore[misc]
        else:
            splits = assign_splits(run_names, fractions=fractions, seed=seed)
    else:
        splits = {}
        for g, name, src, _, _ in runs:
            for cand in (name, src, g.path.stem):
                if cand in split_of:
                    splits[name] = split_of[cand]
                    break
        splits = assign_splits(run_names, split_of=splits)

    def frames_of(g: _GridFile, a: int, b: int) -> Callable[[], Iterator[np.ndarray]]:
        def gen() -> Iterator[np.ndarray]:
            chunk = 64  # frames read at once: bounded memory for long recordings
            for s in range(a, b, chunk):
                e = min(b, s + chunk)
                occ = _ogm_occupancy(g.read(s, e), layout, f"{g.path}: dataset {g.key!r}", s)
                for k in range(len(occ)):
                    frame = np.zeros((len(CHANNELS), *hw), dtype=np.float32)
                    frame[0] = occ[k]
                    yield to_storage(frame)

        return gen

    recordings = [Recording(name, b - a, frames_of(g, a, b)) for g, name, _, a, b in runs]
    return write_windows(
        out_dir,
        recordings,
        splits,
        resolve_windows(window_lengths),
        skip_frames=0,
        channels=CHANNELS,
        grid_shape=hw,
        frame_interval=frame_interval,
        cell_size=cell_size,
        generator={
            "name": "import:ogm",
            "params": {"key": key, "layout": layout},
            "sources": [str(g.path) for g in grids],
        },
        semantic_available=False,
        overwrite=overwrite,
        ego_footprint=ego_footprint,
    )
