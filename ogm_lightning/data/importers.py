"""Bring your own data: point-cloud recordings, the field's evidential grid arrays, plain arrays.

Every importer writes through :class:`~ogm_lightning.data.format.DatasetWriter` (atomic; class
counts in the manifest) and raises :class:`~ogm_lightning.errors.DataError` naming the file, the
field / index and what was expected. ``IMPORTERS`` maps a format name to its importer.

Recordings, windows and splits
------------------------------
A *recording* is a run of consecutive frames (one ``.npz`` file of points; one source name of a
grid array). Recordings are cut into non-overlapping windows of ``window_lengths[split]`` frames
(default 10 for train / val / test, 20 for test_long), never across recordings; leftover frames at
the end of a recording are dropped. Whole recordings go to one split: given explicitly by
``split_of`` (recording name → split) or, by default, by ``fractions`` over the recordings in a
seeded random order (``{"train": 0.8, "val": 0.1, "test": 0.1}``; every split with a positive
fraction gets at least one recording when there are enough). Splits that end up without a window
are left out of the data set; ``train`` must have one.

Formats
-------
``points`` (:func:`import_point_clouds`): one ``.npz`` per recording (the file stem is its name):

* ``points``: ``(N, 2)`` or ``(N, 3)`` float, every LiDAR return of every frame, metres, in the ego
  frame of its own frame (x forward, y left; z ignored; ground returns should be removed).
* ``frame_index``: ``(N,)`` int, the frame of each point, ``0 <= frame_index < T``.
* ``poses``: ``(T, 3)`` float, the ego pose ``(x, y, yaw)`` of each frame in one world frame
  (metres, radians); it defines ``T``.
* ``labels`` (optional): ``(N,)`` class of each point, as names (``vehicle``, ``pedestrian``,
  ``cyclist``, ``static`` and synonyms such as ``car``, ``person``, ``bicycle``, ``sign``,
  ``unlabelled``) or as codes (2 vehicle, 3 pedestrian, 4 cyclist, 5 static, ``<= 0`` unlabelled,
  which counts as static).
* ``label_names`` (optional): ``(K,)`` str; if present, integer ``labels`` index into it (e.g.
  Waymo's ``["unknown", "vehicle", "pedestrian", "sign", "cyclist"]``).

Without ``labels`` in any file the semantic channels are written as zeros and the manifest says
``semantic_available: false``; when only some files have labels, the returns of the others count
as ``static``. Frames need not be stored in order (points are grouped by ``frame_index``); a frame
without points is fused as a scan that saw nothing (only ageing).

``ogm`` (:func:`import_ogm_arrays`): HDF5 / hickle (``.hkl``, ``.h5``, ``.hdf5``, read with h5py) or
``.npz`` files as written by the field's public OGM-prediction code (PredNet-style ``X_<split>.hkl``
with ``sources_<split>.hkl``):

* grids: ``(N, H, W, 2)`` float holding ``[m_occ, m_free]`` per cell (``layout="occ_free"``; use
  ``layout="free_occ"`` for the other order), or ``(N, H, W, 1)`` / ``(N, H, W)`` occupancy
  probabilities; channels-first ``(N, 2 | 1, H, W)`` is also accepted. Dataset key: ``key`` if given,
  else the only 3-/4-D numeric dataset, else the first of ``X``, ``data``, ``data_0``, ``grids``,
  ``masses``, ``occupancy`` (hickle stores a dumped array as ``data`` or ``data_0``).
* recording names: ``(N,)`` strings / bytes / ints, one per frame, from the ``sources_key`` dataset
  of the same file (default ``sources``), or from the sibling file ``sources_<suffix>.<ext>`` of an
  ``X_<suffix>.<ext>`` file (hickle's list of strings: a string dataset, or a group of one dataset
  per item ``data_0``, ``data_1``, …). Without names the whole file is one recording.
* splits: when every file's stem ends in ``train`` / ``val`` / ``test`` / ``test_long`` (``X_train``,
  ``X_val``, …) each file feeds that split; otherwise recordings are assigned as described above.
  HDF5 grids are read in chunks of 64 frames; an ``.npz`` member is loaded whole.

Values must be finite and in ``[0, 1]`` with ``m_occ + m_free <= 1`` (up to 5e-3 of float16
rounding, the dtype the field's code stores). Occupancy is the pignistic
``m_occ + (1 - m_occ - m_free) / 2``; all 7 channels are written with the semantic ones zero and
``semantic_available: false``. Grids are taken as they are (no re-orientation).

``arrays`` (:func:`import_arrays`): a ``.npy`` array ``(N, T, C, H, W)`` or an ``.npz`` whose keys
are split names (each ``(N, T, C, H, W)``) or hold a single array; ``channels`` names the ``C``
channels (a subset of the canonical seven including ``occupancy``). Floats must lie in ``[0, 1]``;
integer arrays need ``scale`` (e.g. 255). Channels are reordered canonically; channels not given
are absent from the manifest; the semantic channels must be all six (one-hot) or none.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS, SEMANTIC_CLASSES, STORAGE_SCALE
from ogm_lightning.data.evidential import EvidentialFuser, label_codes, to_storage
from ogm_lightning.data.format import SPLITS, DatasetWriter
from ogm_lightning.errors import ConfigError, DataError

__all__ = [
    "IMPORTERS",
    "DEFAULT_FRACTIONS",
    "DEFAULT_WINDOWS",
    "assign_splits",
    "import_point_clouds",
    "import_ogm_arrays",
    "import_arrays",
    "read_point_cloud_recording",
]

DEFAULT_FRACTIONS: dict[str, float] = {"train": 0.8, "val": 0.1, "test": 0.1}
DEFAULT_WINDOWS: dict[str, int] = {"train": 10, "val": 10, "test": 10, "test_long": 20}
_GRID_KEYS = ("X", "data", "data_0", "grids", "masses", "occupancy")
_HDF5_SUFFIXES = (".hkl", ".h5", ".hdf5", ".hickle")


# ------------------------------------------------------------------------------------------------
# Splits and windows
# ------------------------------------------------------------------------------------------------


def assign_splits(
    names: Sequence[str],
    *,
    split_of: Mapping[str, str] | None = None,
    fractions: Mapping[str, float] | None = None,
    seed: int = 0,
) -> dict[str, str]:
    """Split of every recording ``name``.

    Args:
        names: recording names (unique).
        split_of: explicit ``name → split``; every name must be covered.
        fractions: ``split → fraction`` used when ``split_of`` is ``None`` (normalised; default
            :data:`DEFAULT_FRACTIONS`). Recordings are shuffled with ``seed``; each split with a
            positive fraction gets ``round(fraction * n)`` recordings but at least one (train takes
            the remainder).

    Raises:
        DataError: a recording without a split, too few recordings for the splits.
        ConfigError: unknown split names, negative fractions.
    """
    names = list(names)
    if split_of is not None:
        bad = sorted({s for s in split_of.values() if s not in SPLITS})
        if bad:
            raise ConfigError(f"split_of uses unknown splits {bad}; valid: {', '.join(SPLITS)}")
        missing = [n for n in names if n not in split_of]
        if missing:
            raise DataError(
                f"split_of has no split for recordings {missing[:5]} (of {len(missing)})"
            )
        return {n: split_of[n] for n in names}
    fr = dict(DEFAULT_FRACTIONS if fractions is None else fractions)
    bad = sorted(s for s in fr if s not in SPLITS)
    if bad:
        raise ConfigError(f"fractions use unknown splits {bad}; valid: {', '.join(SPLITS)}")
    if any(v < 0 for v in fr.values()) or sum(fr.values()) <= 0:
        raise ConfigError(f"fractions must be >= 0 with a positive sum, got {fr}")
    wanted = [s for s in SPLITS if fr.get(s, 0) > 0]
    if "train" not in wanted:
        raise ConfigError("fractions must give 'train' a positive share")
    n = len(names)
    if n < len(wanted):
        raise DataError(
            f"{n} recording(s) cannot feed the {len(wanted)} splits {wanted} without sharing frames; "
            "add recordings, pass fractions with fewer splits, or pass split_of"
        )
    total = sum(fr[s] for s in wanted)
    counts = {s: max(1, round(fr[s] / total * n)) for s in wanted if s != "train"}
    while sum(counts.values()) > n - 1:  # train keeps at least one
        biggest = max(counts, key=lambda s: counts[s])
        counts[biggest] -= 1
    counts["train"] = n - sum(counts.values())
    order = np.random.default_rng(seed).permutation(n)
    out: dict[str, str] = {}
    pos = 0
    for s in wanted:
        for i in order[pos : pos + counts[s]]:
            out[names[int(i)]] = s
        pos += counts[s]
    return out


def _window_lengths(window_lengths: Mapping[str, int] | None) -> dict[str, int]:
    out = dict(DEFAULT_WINDOWS)
    for k, v in (window_lengths or {}).items():
        if k not in SPLITS:
            raise ConfigError(
                f"window_lengths uses unknown split {k!r}; valid: {', '.join(SPLITS)}"
            )
        if int(v) < 1:
            raise ConfigError(f"window_lengths[{k!r}] must be >= 1, got {v}")
        out[k] = int(v)
    return out


class _Recording:
    """A recording to import: a name, its frame count and a frame iterator factory."""

    def __init__(
        self, name: str, num_frames: int, frames: Callable[[], Iterator[np.ndarray]]
    ) -> None:
        self.name, self.num_frames, self.frames = name, num_frames, frames


def _write(
    out_dir: str | os.PathLike,
    recordings: list[_Recording],
    split_names: dict[str, str],
    lengths: dict[str, int],
    *,
    skip_frames: int,
    channels: Sequence[str],
    grid_shape: tuple[int, int],
    frame_interval: float,
    cell_size: float,
    generator: dict[str, Any],
    semantic_available: bool,
    overwrite: bool,
) -> Path:
    """Cut every recording into windows and stream them into a new data set."""
    if skip_frames < 0:
        raise ConfigError(f"skip_frames must be >= 0, got {skip_frames}")
    plan: list[tuple[_Recording, str, int, int]] = []  # recording, split, first index, windows
    per_split = dict.fromkeys(SPLITS, 0)
    for rec in recordings:
        split = split_names[rec.name]
        n = max(0, rec.num_frames - skip_frames) // lengths[split]
        plan.append((rec, split, per_split[split], n))
        per_split[split] += n
    if per_split["train"] == 0:
        raise DataError(
            f"no training window: the train recordings have fewer than skip_frames + "
            f"{lengths['train']} frames ({[r.name for r in recordings if split_names[r.name] == 'train'][:5]})"
        )
    extra = {"recordings": {r.name: split_names[r.name] for r in recordings}}
    with DatasetWriter(
        out_dir,
        channels=channels,
        grid_shape=grid_shape,
        frame_interval=frame_interval,
        cell_size=cell_size,
        generator=generator,
        seed=None,
        semantic_available=semantic_available,
        overwrite=overwrite,
        extra=extra,
    ) as writer:
        for split in SPLITS:
            if per_split[split]:
                writer.create_split(split, per_split[split], lengths[split])
        for rec, split, first, n in plan:
            if n == 0:
                continue
            length = lengths[split]
            buf: list[np.ndarray] = []
            w = 0
            for k, frame in enumerate(rec.frames()):
                if k < skip_frames:
                    continue
                buf.append(frame)
                if len(buf) == length:
                    writer.write(split, first + w, np.stack(buf))
                    buf, w = [], w + 1
                    if w == n:
                        break
    return Path(out_dir)


# ------------------------------------------------------------------------------------------------
# Point clouds
# ------------------------------------------------------------------------------------------------


def _expand_sources(
    sources: str | os.PathLike | Iterable[str | os.PathLike], suffixes: tuple[str, ...]
) -> list[Path]:
    if isinstance(sources, str | os.PathLike):
        sources = [sources]
    paths: list[Path] = []
    for s in sources:
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in suffixes and q.is_file())
            if not found:
                raise DataError(f"{p}: no {'/'.join(suffixes)} files in this directory")
            paths.extend(found)
        elif p.is_file():
            paths.append(p)
        else:
            raise DataError(f"{p}: no such file or directory")
    if not paths:
        raise DataError("no input files given")
    return paths


def _npz(path: Path) -> Any:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot be read as .npz ({e})") from None


def read_point_cloud_recording(
    path: str | os.PathLike,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray] | None]:
    """Read and check one ``points`` recording (format in the module docstring).

    Returns:
        ``poses`` ``(T, 3)``, per-frame points ``(N_t, 2)`` and per-frame label codes ``(N_t,)``
        (``None`` when the file has no labels).

    Raises:
        DataError: missing key, wrong shape / dtype, NaN / Inf, frame index out of range, unknown
            label.
    """
    path = Path(path)
    with _npz(path) as z:
        keys = set(z.files)
        if "points" not in keys:
            raise DataError(f"{path}: missing array 'points' (N, 2|3) float; keys: {sorted(keys)}")
        if "frame_index" not in keys:
            raise DataError(f"{path}: missing array 'frame_index' (N,) int (frame of each point)")
        if "poses" not in keys:
            raise DataError(
                f"{path}: missing array 'poses' (T, 3) float = ego (x, y, yaw) per frame"
            )
        pts = z["points"]
        fi = z["frame_index"]
        poses = z["poses"]
        labels = z["labels"] if "labels" in keys else None
        names = z["label_names"] if "label_names" in keys else None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.dtype.kind not in "fiu":
        raise DataError(
            f"{path}: 'points' should be (N, 2) or (N, 3) numbers, got {pts.dtype} {pts.shape}"
        )
    pts = pts[:, :2].astype(np.float64)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise DataError(f"{path}: 'points'[{int(np.flatnonzero(bad)[0])}] is NaN or Inf")
    if (
        poses.ndim != 2
        or poses.shape[1] != 3
        or poses.shape[0] < 1
        or poses.dtype.kind not in "fiu"
    ):
        raise DataError(
            f"{path}: 'poses' should be (T, 3) numbers (x, y, yaw), got {poses.dtype} {poses.shape}"
        )
    poses = poses.astype(np.float64)
    bad_pose = ~np.isfinite(poses).all(axis=1)
    if bad_pose.any():
        raise DataError(f"{path}: 'poses'[{int(np.flatnonzero(bad_pose)[0])}] is NaN or Inf")
    t = len(poses)
    if fi.shape != (len(pts),) or fi.dtype.kind not in "iu":
        raise DataError(
            f"{path}: 'frame_index' should be ({len(pts)},) int, got {fi.dtype} {fi.shape}"
        )
    out_of_range = (fi < 0) | (fi >= t)
    if out_of_range.any():
        i = int(np.flatnonzero(out_of_range)[0])
        raise DataError(
            f"{path}: 'frame_index'[{i}] = {int(fi[i])} outside [0, {t}) (T from 'poses')"
        )
    codes = None
    if labels is not None:
        if labels.shape != (len(pts),):
            raise DataError(f"{path}: 'labels' should be ({len(pts)},), got {labels.shape}")
        if names is not None:
            if labels.dtype.kind not in "iu":
                raise DataError(f"{path}: 'labels' must be integers when 'label_names' is given")
            if ((labels < 0) | (labels >= len(names))).any():
                i = int(np.flatnonzero((labels < 0) | (labels >= len(names)))[0])
                raise DataError(
                    f"{path}: 'labels'[{i}] = {int(labels[i])} is not an index of 'label_names' (K={len(names)})"
                )
            label_codes(names, where=f"{path}: 'label_names'")  # check the names once
            labels = np.asarray(names)[labels]
        codes = label_codes(labels, where=f"{path}: 'labels'")
    order = np.argsort(fi, kind="stable")
    bounds = np.searchsorted(fi[order], np.arange(t + 1))
    frames = [pts[order[bounds[k] : bounds[k + 1]]] for k in range(t)]
    frame_codes = (
        None if codes is None else [codes[order[bounds[k] : bounds[k + 1]]] for k in range(t)]
    )
    return poses, frames, frame_codes


def import_point_clouds(
    sources: str | os.PathLike | Iterable[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    split_of: Mapping[str, str] | None = None,
    fractions: Mapping[str, float] | None = None,
    window_lengths: Mapping[str, int] | None = None,
    skip_frames: int = 0,
    seed: int = 0,
    frame_interval: float = 0.1,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    max_range: float = 40.0,
    occupied_mass: float = 0.95,
    free_mass: float = 0.95,
    discount_factor: float = 0.9,
    ego_footprint: tuple[float, float] | None = (4.6, 1.9),
    overwrite: bool = False,
) -> Path:
    """Fuse point-cloud recordings (``.npz``, module docstring) into an evidential 7-channel data set.

    Each recording is fused frame by frame with :class:`~ogm_lightning.data.evidential.EvidentialFuser`
    (rays from the ego origin to every point mark free space, the point's cell is occupied; the
    previous grid is carried by the ego poses, discounted and combined by Dempster's rule) and cut
    into windows (module docstring). ``skip_frames`` frames at the start of each recording are
    fused but not written (history for the first window).

    Args:
        sources: ``.npz`` files and / or directories of them.
        out_dir: new data set directory.
        split_of, fractions, seed: split assignment of recordings (file stems), see
            :func:`assign_splits`.
        window_lengths: frames per window per split (default :data:`DEFAULT_WINDOWS`).
        frame_interval: seconds between frames (for the manifest).
        grid_size, cell_size, max_range, occupied_mass, free_mass, discount_factor, ego_footprint:
            fusion options (:class:`~ogm_lightning.data.evidential.EvidentialFuser`).
        overwrite: replace an existing ``out_dir``.

    Returns:
        ``Path(out_dir)``.
    """
    paths = _expand_sources(sources, (".npz",))
    names = [p.stem for p in paths]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"recording names (file stems) must be unique; repeated: {dup}")
    # Cheap first pass: frame counts and whether any file has labels.
    counts: dict[str, int] = {}
    labelled = False
    for p in paths:
        with _npz(p) as z:
            if "poses" not in z.files:
                raise DataError(
                    f"{p}: missing array 'poses' (T, 3) float = ego (x, y, yaw) per frame"
                )
            counts[p.stem] = int(z["poses"].shape[0]) if z["poses"].ndim == 2 else 0
            labelled |= "labels" in z.files
    splits = assign_splits(names, split_of=split_of, fractions=fractions, seed=seed)
    fuser_kw = dict(
        grid_size=grid_size,
        cell_size=cell_size,
        discount_factor=discount_factor,
        occupied_mass=occupied_mass,
        free_mass=free_mass,
        max_range=max_range,
        ego_footprint=ego_footprint,
    )
    EvidentialFuser(**fuser_kw)  # type: ignore[arg-type]  # check the options before any work

    def frames_of(path: Path) -> Callable[[], Iterator[np.ndarray]]:
        def gen() -> Iterator[np.ndarray]:
            poses, pts, codes = read_point_cloud_recording(path)
            fuser = EvidentialFuser(**fuser_kw)  # type: ignore[arg-type]
            for k in range(len(poses)):
                fuser.update(pts[k], None if codes is None else codes[k], pose=poses[k])
                ch = fuser.channels()
                if not labelled:
                    ch[1:] = 0.0
                yield to_storage(ch)

        return gen

    recordings = [_Recording(p.stem, counts[p.stem], frames_of(p)) for p in paths]
    return _write(
        out_dir,
        recordings,
        splits,
        _window_lengths(window_lengths),
        skip_frames=skip_frames,
        channels=CHANNELS,
        grid_shape=(int(grid_size), int(grid_size)),
        frame_interval=frame_interval,
        cell_size=cell_size,
        generator={
            "name": "import:points",
            "params": {**fuser_kw, "skip_frames": skip_frames},
            "sources": [str(p) for p in paths],
        },
        semantic_available=labelled,
        overwrite=overwrite,
    )


# ------------------------------------------------------------------------------------------------
# Evidential grid arrays of the field's public code (HDF5 / hickle / npz)
# ------------------------------------------------------------------------------------------------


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
            with _npz(path) as z:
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
        with _npz(path) as z:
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
                with _npz(self.path) as z:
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
    paths: str | os.PathLike | Iterable[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    key: str | None = None,
    sources_key: str = "sources",
    layout: str = "occ_free",
    split_of: Mapping[str, str] | None = None,
    fractions: Mapping[str, float] | None = None,
    window_lengths: Mapping[str, int] | None = None,
    seed: int = 0,
    frame_interval: float = 0.1,
    cell_size: float = 1 / 3,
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
        frame_interval, cell_size: recorded in the manifest.
        overwrite: replace an existing ``out_dir``.
    """
    if layout not in ("occ_free", "free_occ"):
        raise ConfigError(f"layout must be 'occ_free' or 'free_occ', got {layout!r}")
    files = [
        p
        for p in _expand_sources(paths, (*_HDF5_SUFFIXES, ".npz"))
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

    recordings = [_Recording(name, b - a, frames_of(g, a, b)) for g, name, _, a, b in runs]
    return _write(
        out_dir,
        recordings,
        splits,
        _window_lengths(window_lengths),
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
    )


# ------------------------------------------------------------------------------------------------
# Plain arrays (N, T, C, H, W)
# ------------------------------------------------------------------------------------------------


def _check_array_values(x: np.ndarray, where: str, index: int, channels: Sequence[str]) -> None:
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


def import_arrays(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    channels: Sequence[str],
    scale: float | None = None,
    key: str | None = None,
    split: str | None = None,
    fractions: Mapping[str, float] | None = None,
    frame_interval: float = 0.1,
    cell_size: float = 1 / 3,
    overwrite: bool = False,
) -> Path:
    """Import plain arrays ``(N, T, C, H, W)`` (format in the module docstring).

    Args:
        path: ``.npy`` (memory-mapped) or ``.npz``.
        out_dir: new data set directory.
        channels: names of the ``C`` channels in the array's order (from the canonical seven; must
            include ``occupancy``; semantic channels all six or none).
        scale: divide integer arrays by this (e.g. 255 or 254); required for integer dtypes.
        key: the ``.npz`` key to import (when the keys are not split names).
        split: put every sequence of a single array into this split; default: contiguous blocks by
            ``fractions`` (default :data:`DEFAULT_FRACTIONS`) in array order. ``.npz`` files whose
            keys are split names keep their splits.
        frame_interval, cell_size: recorded in the manifest.
        overwrite: replace an existing ``out_dir``.
    """
    path = Path(path)
    channels = list(channels)
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown:
        raise ConfigError(f"channels {unknown} are not known; valid: {', '.join(CHANNELS)}")
    if len(set(channels)) != len(channels):
        raise ConfigError(f"channels {channels} repeat a name")
    if "occupancy" not in channels:
        raise ConfigError(f"channels {channels} must include 'occupancy' (the model input)")
    sem = [c for c in channels if c in SEMANTIC_CLASSES]
    if sem and len(sem) != len(SEMANTIC_CLASSES):
        missing = [c for c in SEMANTIC_CLASSES if c not in sem]
        raise ConfigError(f"semantic channels must be all six (one-hot) or none; missing {missing}")
    out_channels = tuple(c for c in CHANNELS if c in channels)
    perm = [channels.index(c) for c in out_channels]
    if scale is not None and not scale > 0:
        raise ConfigError(f"scale must be > 0, got {scale}")

    if not path.is_file():
        raise DataError(f"{path}: no such file")
    arrays: dict[str, np.ndarray] = {}
    where_of: dict[str, str] = {}
    blocks: dict[str, tuple[int, int]] = {}
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{path}: cannot be read as .npy ({e})") from None
        single = arr
        where = str(path)
    elif path.suffix.lower() == ".npz":
        # .npz members cannot be memory-mapped: each imported member is loaded whole.
        with _npz(path) as z:
            split_keys = [k for k in z.files if k in SPLITS]
            if split_keys and key is None:
                for k in split_keys:
                    arrays[k] = z[k]
                    where_of[k] = f"{path}: array {k!r}"
                single = None
            else:
                k = key if key is not None else (z.files[0] if len(z.files) == 1 else None)
                if k is None or k not in z.files:
                    raise DataError(
                        f"{path}: pass key=... (keys: {z.files}; split-named keys are imported as splits)"
                    )
                single = z[k]
                where = f"{path}: array {k!r}"
    else:
        raise DataError(f"{path}: unsupported file type; expected .npy or .npz")

    def check(arr: np.ndarray, w: str) -> None:
        if arr.ndim != 5:
            raise DataError(f"{w}: expected (N, T, C, H, W), got shape {arr.shape}")
        if arr.shape[2] != len(channels):
            raise DataError(
                f"{w}: {arr.shape[2]} channels but channels= names {len(channels)}: {channels}"
            )
        if arr.shape[0] < 1 or arr.shape[1] < 1:
            raise DataError(f"{w}: empty array {arr.shape}")
        if arr.dtype.kind not in "fiub":
            raise DataError(f"{w}: dtype {arr.dtype} is not numeric")
        if arr.dtype.kind in "iub" and scale is None:
            raise ConfigError(
                f"{w}: integer dtype {arr.dtype} needs scale=... (e.g. 255 or {STORAGE_SCALE})"
            )

    for s, arr in arrays.items():
        check(arr, where_of[s])
    if single is not None:
        check(single, where)
        n = single.shape[0]
        if split is not None:
            if split not in SPLITS:
                raise ConfigError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
            blocks = {split: (0, n)}
        else:
            names = [str(i) for i in range(n)]
            assigned = assign_splits(names, fractions=fractions, seed=0)
            # Contiguous blocks (sequences next to each other often come from one recording).
            sizes = {s: sum(1 for v in assigned.values() if v == s) for s in SPLITS}
            blocks, pos = {}, 0
            for s in SPLITS:
                if sizes[s]:
                    blocks[s] = (pos, pos + sizes[s])
                    pos += sizes[s]
        for s, (a, b) in blocks.items():
            arrays[s] = single[a:b]
            where_of[s] = f"{where} (sequences {a}..{b - 1})" if (a, b) != (0, n) else where

    if "train" not in arrays:
        raise DataError(f"{path}: no training sequences (splits found: {sorted(arrays)})")
    hw: tuple[int, int] | None = None
    for s, arr in arrays.items():
        w = where_of[s]
        if hw is None:
            hw = (int(arr.shape[3]), int(arr.shape[4]))
        elif hw != arr.shape[3:]:
            raise DataError(f"{w}: grid {arr.shape[3:]} differs from {hw} of the other splits")
    assert hw is not None
    sem_idx = [out_channels.index(c) for c in out_channels if c in SEMANTIC_CLASSES]
    with DatasetWriter(
        out_dir,
        channels=out_channels,
        grid_shape=hw,
        frame_interval=frame_interval,
        cell_size=cell_size,
        generator={
            "name": "import:arrays",
            "params": {"channels": channels, "scale": scale},
            "sources": [str(path)],
        },
        seed=None,
        semantic_available=bool(sem_idx),
        overwrite=overwrite,
    ) as writer:
        for s in SPLITS:
            if s not in arrays:
                continue
            arr = arrays[s]
            offset = blocks[s][0] if single is not None else 0
            writer.create_split(s, arr.shape[0], arr.shape[1])
            for i in range(arr.shape[0]):
                x = np.asarray(arr[i], dtype=np.float64)
                if scale is not None:
                    x = x / float(scale)
                x = x[:, perm]
                _check_array_values(x, where_of[s], offset + i, out_channels)
                stored = to_storage(x)
                if sem_idx:
                    sv = stored[:, sem_idx]
                    bad = ((sv != 0) & (sv != STORAGE_SCALE)).any(axis=1) | (
                        (sv == STORAGE_SCALE).sum(axis=1) != 1
                    )
                    if bad.any():
                        t, r, c = np.argwhere(bad)[0]
                        vals = {out_channels[j]: round(float(x[t, j, r, c]), 3) for j in sem_idx}
                        raise DataError(
                            f"{where_of[s]}: semantic channels are not one-hot at sequence {offset + i}, "
                            f"frame {t}, cell ({r}, {c}): {vals}"
                        )
                writer.write(s, i, stored)
    return Path(out_dir)


IMPORTERS: dict[str, Callable[..., Path]] = {
    "points": import_point_clouds,
    "ogm": import_ogm_arrays,
    "arrays": import_arrays,
}
"""Format name → importer (``prepare`` subcommands)."""
