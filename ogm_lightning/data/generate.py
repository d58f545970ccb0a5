"""Generate a synthetic data set from a world simulation, streaming to disk with worker processes.

A world produces *recordings* (e.g. 30 s of traffic); recordings are cut into non-overlapping
windows (10 frames for train/val/test, 20 for the long test). Whole recordings are assigned to one
split, so no window of one split shares frames with another split.

Every window is written with its frames' ego poses (the format's ``poses`` array); with
``SyntheticConfig.flow`` also with the true flow and instance grids (``flow``, ``instances``).

Every recording gets its own seed from ``np.random.SeedSequence(seed)``, so the bytes on disk depend
only on the seed and the settings, not on the number of worker processes.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.data.format import FORMAT_VERSION, SPLITS
from ogm_lightning.data.worlds.recording import WorldRecording
from ogm_lightning.data.writer import DatasetWriter
from ogm_lightning.errors import ConfigError

# Per-world defaults: seconds per frame and frames per recording.
WORLD_TIMING: dict[str, dict[str, float]] = {
    "toy": {"frame_interval": 1.0, "recording_frames": 30},  # the study: 30 s at 1 Hz
    "evidential": {"frame_interval": 0.1, "recording_frames": 40},  # 10 Hz, 4 s recordings
}


@dataclass
class SyntheticConfig:
    """What to generate when the data module has no ``root``, or for ``prepare synthetic``.

    Args:
        world: name of the world simulation (``toy`` or ``evidential``).
        train, val, test, test_long: number of windows per split (the study: 300 / 40 / 100 / 100).
        window: frames per train/val/test window (context + horizon, 10 in the study).
        long_window: frames per long-test window (20 in the study: 5 in, 15 out).
        recording_frames: frames per simulated recording (``None``: the world's default).
        num_sequences: number of recordings; ``None`` generates just the recordings the split sizes
            need, otherwise the split sizes are scaled so that exactly this many recordings are used.
        frame_interval: seconds per frame (``None``: the world's default).
        grid_size: cells per side. cell_size: metres per cell.
        seed: master seed.
        world_params: extra keyword arguments for the world.
        flow: also write the true backward flow and instance grids (the format's ``flow`` and
            ``instances`` arrays, about 0.86 times the grids' bytes); poses are always written.
    """

    world: str = "evidential"
    train: int = 300
    val: int = 40
    test: int = 100
    test_long: int = 100
    window: int = 10
    long_window: int = 20
    recording_frames: int | None = None
    num_sequences: int | None = None
    frame_interval: float | None = None
    grid_size: int = 128
    cell_size: float = 1 / 3
    seed: int = 0
    world_params: dict[str, Any] = field(default_factory=dict)
    flow: bool = False

    def resolved(self) -> SyntheticConfig:
        """Copy with the world defaults filled in and the settings checked."""
        from ogm_lightning.data.worlds import WORLDS

        if self.world not in WORLDS:
            from ogm_lightning.errors import unknown_name

            raise unknown_name("world", self.world, list(WORLDS))
        timing = WORLD_TIMING.get(self.world, {"frame_interval": 0.1, "recording_frames": 40})
        out = SyntheticConfig(**{**asdict(self)})
        if out.frame_interval is None:
            out.frame_interval = float(timing["frame_interval"])
        if out.recording_frames is None:
            out.recording_frames = int(timing["recording_frames"])
        for name in ("train", "val", "test", "test_long"):
            if getattr(out, name) < 0:
                raise ConfigError(f"synthetic.{name} must be >= 0, got {getattr(out, name)}")
        if out.train < 1 or out.val < 1:
            raise ConfigError("synthetic.train and synthetic.val need at least one window each")
        for name in ("window", "long_window", "grid_size"):
            if getattr(out, name) < 1:
                raise ConfigError(f"synthetic.{name} must be >= 1, got {getattr(out, name)}")
        if out.frame_interval <= 0 or out.cell_size <= 0:
            raise ConfigError("synthetic.frame_interval and synthetic.cell_size must be > 0")
        longest = max(out.window, out.long_window if out.test_long else 0)
        if out.recording_frames < longest:
            raise ConfigError(
                f"synthetic.recording_frames ({out.recording_frames}) is shorter than a window ({longest})"
            )
        if out.num_sequences is not None and out.num_sequences < 1:
            raise ConfigError(f"synthetic.num_sequences must be >= 1, got {out.num_sequences}")
        return out

    def cache_key(self) -> str:
        """Short hash identifying the generated bytes (for the cache directory name)."""
        fields = {"format_version": FORMAT_VERSION, **asdict(self.resolved())}
        blob = json.dumps(fields, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass
class _Plan:
    # (split, windows per recording, window length, number of recordings, number of windows)
    rows: list[tuple[str, int, int, int, int]]

    @property
    def num_recordings(self) -> int:
        return sum(r[3] for r in self.rows)


def plan_splits(cfg: SyntheticConfig) -> _Plan:
    """How many recordings each split needs and how many windows it gets."""
    assert cfg.recording_frames is not None
    wanted = {"train": cfg.train, "val": cfg.val, "test": cfg.test, "test_long": cfg.test_long}
    rows = []
    for split in SPLITS:
        n = wanted[split]
        if n == 0:
            continue
        length = cfg.long_window if split == "test_long" else cfg.window
        per_rec = cfg.recording_frames // length
        rows.append([split, per_rec, length, math.ceil(n / per_rec), n])
    if cfg.num_sequences is not None:
        total = sum(r[3] for r in rows)
        if cfg.num_sequences < len(rows):
            raise ConfigError(
                f"synthetic.num_sequences={cfg.num_sequences} is fewer than the {len(rows)} splits to fill"
            )
        # Largest-remainder apportionment of the recordings to the splits.
        share = [r[3] * cfg.num_sequences / total for r in rows]
        recs = [max(1, math.floor(s)) for s in share]
        order = sorted(
            range(len(rows)), key=lambda i: share[i] - math.floor(share[i]), reverse=True
        )
        i = 0
        while sum(recs) < cfg.num_sequences:
            recs[order[i % len(rows)]] += 1
            i += 1
        while sum(recs) > cfg.num_sequences:
            j = max(range(len(rows)), key=lambda k: recs[k])
            recs[j] -= 1
        for r, k in zip(rows, recs):
            r[3] = k
            r[4] = k * r[1]
    return _Plan([tuple(r) for r in rows])  # type: ignore[misc]


def _make_recording(
    args: tuple[str, dict[str, Any], np.random.SeedSequence, int, float, int, float, bool],
) -> WorldRecording:
    world, params, seed_seq, frames, interval, grid, cell, flow = args
    from ogm_lightning.data.worlds import build_world

    fn = build_world(world)
    rng = np.random.default_rng(seed_seq)
    return fn(
        rng, frames, frame_interval=interval, grid_size=grid, cell_size=cell, flow=flow, **params
    )


def generate_dataset(
    cfg: SyntheticConfig,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    on_progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Simulate ``cfg`` and write the data set to ``out_dir`` (atomically).

    Args:
        cfg: what to generate.
        out_dir: target directory (must not exist unless ``overwrite``).
        workers: worker processes (default: ``min(cpu_count, 8)``; 0 or 1 runs in-process).
        progress: show a rich progress bar with ETA.
        on_progress: optional callback ``(done, total)`` after each recording.

    Returns:
        ``Path(out_dir)``.
    """
    cfg = cfg.resolved()
    plan = plan_splits(cfg)
    assert cfg.frame_interval is not None and cfg.recording_frames is not None
    seeds = np.random.SeedSequence(cfg.seed).spawn(plan.num_recordings)
    jobs = [
        (
            cfg.world,
            cfg.world_params,
            s,
            cfg.recording_frames,
            cfg.frame_interval,
            cfg.grid_size,
            cfg.cell_size,
            cfg.flow,
        )
        for s in seeds
    ]
    # Which (split, first window index, windows to take, window length) each recording feeds.
    targets: list[tuple[str, int, int, int]] = []
    for split, per_rec, length, recs, n in plan.rows:
        for r in range(recs):
            take = min(per_rec, n - r * per_rec)
            targets.append((split, r * per_rec, take, length))
    workers = min(os.cpu_count() or 1, 8) if workers is None else workers
    from ogm_lightning.data.worlds import WORLD_PARAMS, world_params

    generator = {
        "name": cfg.world,
        "params": {**world_params(cfg.world), **cfg.world_params},
        "config": asdict(cfg),
        "num_recordings": plan.num_recordings,
    }
    with DatasetWriter(
        out_dir,
        grid_shape=(cfg.grid_size, cfg.grid_size),
        frame_interval=cfg.frame_interval,
        cell_size=cfg.cell_size,
        generator=generator,
        seed=cfg.seed,
        overwrite=overwrite,
        ego_footprint=WORLD_PARAMS[cfg.world](**cfg.world_params).ego_footprint(),
        arrays=("poses", "flow", "instances") if cfg.flow else ("poses",),
    ) as writer:
        for split, _per, length, _recs, n in plan.rows:
            writer.create_split(split, n, length)
        with _progress(progress, f"generating {cfg.world} world", len(jobs)) as advance:
            for i, rec in enumerate(_run(jobs, workers)):
                split, first, take, length = targets[i]
                for w in range(take):
                    cut = slice(w * length, (w + 1) * length)
                    arrays = {"poses": rec.poses[cut]}
                    if cfg.flow:
                        assert rec.flow is not None and rec.instances is not None
                        arrays.update(flow=rec.flow[cut], instances=rec.instances[cut])
                    writer.write(split, first + w, np.ascontiguousarray(rec.grids[cut]), **arrays)
                advance()
                if on_progress is not None:
                    on_progress(i + 1, len(jobs))
    return Path(out_dir)


def _run(jobs: list, workers: int) -> Iterator[WorldRecording]:
    if workers <= 1 or len(jobs) <= 1:
        for j in jobs:
            yield _make_recording(j)
        return
    # "spawn" avoids forking a process that may hold torch / OpenMP threads.
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        yield from pool.imap(_make_recording, jobs, chunksize=max(1, len(jobs) // (workers * 16)))


class _progress:
    """A rich progress bar (with ETA) that degrades to nothing when disabled."""

    def __init__(self, enabled: bool, title: str, total: int) -> None:
        self.enabled, self.title, self.total = enabled, title, total
        self._bar = None

    def __enter__(self) -> Callable[[], None]:
        if not self.enabled:
            return lambda: None
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            transient=False,
        )
        self._bar.__enter__()
        task = self._bar.add_task(self.title, total=self.total)
        return lambda: self._bar.advance(task)  # type: ignore[union-attr]

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
