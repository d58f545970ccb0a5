"""What the importers share: split assignment of recordings, windows, input discovery, and the
one writing path (:func:`write_sequences` over :class:`~ogm_lightning.data.writer.DatasetWriter`)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.data.format import SPLITS
from ogm_lightning.data.writer import DatasetWriter
from ogm_lightning.errors import ConfigError, DataError

DEFAULT_FRACTIONS: dict[str, float] = {"train": 0.8, "val": 0.1, "test": 0.1}
DEFAULT_WINDOWS: dict[str, int] = {"train": 10, "val": 10, "test": 10, "test_long": 20}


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


def resolve_windows(window_lengths: Mapping[str, int] | None) -> dict[str, int]:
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


class Recording:
    """A recording to import: a name, its frame count, a frame iterator factory and, when the
    source knows them, the poses ``(num_frames, 3)`` of its grids (the format's ``poses``) and its
    true flow ``(num_frames, 2, H, W)`` with its instance grids ``(num_frames, H, W)`` (the
    format's ``flow`` and ``instances``, arrays or memory maps, given together)."""

    def __init__(
        self,
        name: str,
        num_frames: int,
        frames: Callable[[], Iterator[np.ndarray]],
        poses: np.ndarray | None = None,
        flow: np.ndarray | None = None,
        instances: np.ndarray | None = None,
    ) -> None:
        self.name, self.num_frames, self.frames = name, num_frames, frames
        self.poses = poses
        self.flow, self.instances = flow, instances


def write_sequences(
    out_dir: str | os.PathLike,
    shapes: Mapping[str, tuple[int, int]],
    items: Iterable[tuple[Any, ...]],
    **writer_kw: Any,
) -> Path:
    """The one writing path of every importer: a :class:`~ogm_lightning.data.writer.DatasetWriter`
    (atomic, class counts, ego footprint) with ``shapes[split] = (num_sequences, frames)``, fed one
    stored sequence ``(T, C, H, W)`` uint8 at a time from ``items`` (``(split, index, sequence)``,
    or ``(split, index, sequence, arrays)`` with the optional arrays the writer's ``arrays``
    option declares), so memory stays bounded by one sequence. ``writer_kw`` are the writer's
    options."""
    with DatasetWriter(out_dir, **writer_kw) as writer:
        for split in SPLITS:
            if split in shapes:
                writer.create_split(split, *shapes[split])
        for split, index, seq, *arrays in items:
            writer.write(split, index, seq, **(arrays[0] if arrays else {}))
    return Path(out_dir)


def write_windows(
    out_dir: str | os.PathLike,
    recordings: list[Recording],
    split_names: dict[str, str],
    lengths: dict[str, int],
    *,
    skip_frames: int,
    **writer_kw: Any,
) -> Path:
    """Cut every recording into windows (module docstring of :mod:`ogm_lightning.data.sources`)
    and stream them into a new data set through :func:`write_sequences`."""
    if skip_frames < 0:
        raise ConfigError(f"skip_frames must be >= 0, got {skip_frames}")
    plan: list[tuple[Recording, str, int, int]] = []  # recording, split, first index, windows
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

    # poses, flow and instances are written when every recording has them (the manifest's
    # "arrays")
    with_poses = all(r.poses is not None for r in recordings)
    with_flow = all(r.flow is not None and r.instances is not None for r in recordings)
    names = ("poses",) * with_poses + ("flow", "instances") * with_flow

    def windows() -> Iterator[tuple[str, int, np.ndarray, dict[str, np.ndarray]]]:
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
                    window = slice(k + 1 - length, k + 1)
                    arrays = {name: getattr(rec, name)[window] for name in names}
                    yield split, first + w, np.stack(buf), arrays
                    buf, w = [], w + 1
                    if w == n:
                        break

    shapes = {s: (per_split[s], lengths[s]) for s in SPLITS if per_split[s]}
    extra = {
        "recordings": {r.name: split_names[r.name] for r in recordings},
        **writer_kw.pop("extra", {}),
    }
    if names:
        writer_kw["arrays"] = names
    return write_sequences(out_dir, shapes, windows(), seed=None, extra=extra, **writer_kw)


def expand_sources(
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


def open_npz(path: Path) -> Any:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot be read as .npz ({e})") from None
