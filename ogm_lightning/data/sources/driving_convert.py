"""The resumable, parallel conversion of driving scenes (:mod:`.driving`) and point-cloud
recordings (:mod:`.points`) into an evidential data set: :func:`convert_scenes`, with the grid and
fusion settings of every LiDAR importer in one :class:`FusionOptions`.

Scenes are fused in worker processes, one scene per task, each writing its frames to a part file
in ``.<out>.parts/`` next to the output (written to a temporary name, then renamed). A killed
conversion restarts with the scenes that have no part yet; the parts are then cut into windows
by the one writing path of every importer (atomic: the data set appears complete or not at all)
and removed. Parts made with other options are discarded. Memory holds one sweep per worker and
one window in the writer, whatever the number of scenes.

With ``flow=True`` the parts also hold the true backward flow and instance grids of every frame,
from the scenes' tracked boxes (:mod:`.box_flow`), and the data set has the format's optional
``flow`` and ``instances`` arrays.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ogm_lightning.channels import CHANNELS
from ogm_lightning.data.dempster_shafer import STATIC, EvidentialFuser, to_storage
from ogm_lightning.data.format import FORMAT_VERSION
from ogm_lightning.data.geometry import se2_compose
from ogm_lightning.data.sources._common import (
    Recording,
    assign_splits,
    resolve_windows,
    write_windows,
)
from ogm_lightning.data.sources.box_flow import BoxFlow
from ogm_lightning.data.sources.driving import (
    MAX_BOX_SIZE,
    MAX_EGO_SPEED,
    MAX_POINT_RANGE,
    DrivingScene,
    Sweep,
    frame_segments,
    height_mask,
    label_points,
)
from ogm_lightning.data.sources.rigid import se2_of
from ogm_lightning.errors import ConfigError, DataError

__all__ = ["DEFAULT_FUSION", "FusionOptions", "convert_scenes", "fuse_sweep"]


@dataclass(frozen=True)
class FusionOptions:
    """The frame rate, the grid and the evidential fusion of a LiDAR import.

    Args:
        frame_interval: seconds between frames; sweeps are resampled to it.
        grid_size: cells per side of the square grid.
        cell_size: metres per cell.
        max_range: LiDAR range in metres; returns beyond it are not fused.
        discount_factor: ageing factor of the previous grid per frame, in ``[0, 1]``.
        occupied_mass: the sensor model's ``m(O)`` of a hit cell, in ``(0, 1]``.
        free_mass: the sensor model's ``m(F)`` of a cell a ray crosses, in ``(0, 1]``.
        z_limits: ``[z_min, z_max]`` metres relative to the LiDAR: returns below are ground, above
            overhang (``null``: the source's, ``z_limits_m`` of its data card).
    """

    frame_interval: float = 0.1
    grid_size: int = 128
    cell_size: float = 1 / 3
    max_range: float = 40.0
    discount_factor: float = 0.9
    occupied_mass: float = 0.95
    free_mass: float = 0.95
    z_limits: tuple[float, float] | None = None

    def fuser_kwargs(self, ego_footprint: tuple[float, float] | None) -> dict[str, Any]:
        """Keyword arguments of :class:`~ogm_lightning.data.dempster_shafer.EvidentialFuser`."""
        return dict(
            grid_size=int(self.grid_size),
            cell_size=float(self.cell_size),
            discount_factor=float(self.discount_factor),
            occupied_mass=float(self.occupied_mass),
            free_mass=float(self.free_mass),
            max_range=float(self.max_range),
            ego_footprint=None if ego_footprint is None else tuple(ego_footprint),
        )


DEFAULT_FUSION = FusionOptions()
"""The defaults of :class:`FusionOptions` (the importers' default argument)."""


# --------------------------------------------------------------------------------------------
# One scene → frames
# --------------------------------------------------------------------------------------------


@dataclass
class _Options:
    frame_interval: float
    z_limits: tuple[float, float]
    semantics: bool
    fuser: dict[str, Any]
    flow: bool = False


def _check_sweep(sw: Sweep) -> None:
    pts = sw.points
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise DataError(f"{sw.where}: points should be (N, 3+) or (N, 2), got {pts.shape}")
    if sw.codes is not None and sw.codes.shape != (len(pts),):
        raise DataError(f"{sw.where}: codes should be ({len(pts)},), got {sw.codes.shape}")
    if len(pts):
        r = float(np.abs(pts[:, :2]).max())
        if r > MAX_POINT_RANGE:
            raise DataError(
                f"{sw.where}: a return lies {r:.4g} m from the ego; expected metres (< "
                f"{MAX_POINT_RANGE:.0f} m)"
            )
    if len(sw.boxes):
        size = sw.boxes[:, 3:6]
        if not np.isfinite(sw.boxes).all() or (size <= 0).any() or (size > MAX_BOX_SIZE).any():
            raise DataError(
                f"{sw.where}: box sizes should be positive metres below {MAX_BOX_SIZE:.0f}, got "
                f"{size[(size <= 0).any(axis=1) | (size > MAX_BOX_SIZE).any(axis=1)][:1].tolist()}"
                " (length, width, height)"
            )


def grid_pose(sw: Sweep) -> np.ndarray:
    """``(3,)`` pose ``(x, y, yaw)`` of the sweep's grid in the source's fixed frame: the LiDAR's
    ``(x, y)`` on the ego, with the ego's heading (the format's ``poses``)."""
    sx, sy = float(sw.sensor[0]), float(sw.sensor[1])
    return se2_compose(se2_of(sw.ego_pose), np.array([sx, sy, 0.0]))


def fuse_sweep(fuser: EvidentialFuser, sw: Sweep, opts: _Options) -> np.ndarray:
    """Fuse one sweep and return the stored frame ``(7, H, W)`` uint8."""
    _check_sweep(sw)
    pts = np.asarray(sw.points[:, :3], dtype=np.float64)
    if pts.shape[1] == 3:
        keep = height_mask(pts, float(sw.sensor[2]), opts.z_limits)  # False where z is not finite
    else:
        keep = np.ones(len(pts), dtype=bool)
    if not np.isfinite(pts[:, :2]).all():
        keep &= np.isfinite(pts[:, :2]).all(axis=1)
    pts = pts[keep]
    sx, sy = float(sw.sensor[0]), float(sw.sensor[1])
    codes = None
    if opts.semantics and sw.codes is not None:
        codes = sw.codes[keep]
    elif opts.semantics:
        # Only returns on the grid carry a label into it; the others only cast rays.
        half = 0.5 * np.array(fuser.grid_shape[::-1]) * fuser.cell_size
        on = (np.abs(pts[:, 0] - sx) <= half[0]) & (np.abs(pts[:, 1] - sy) <= half[1])
        codes = np.full(len(pts), STATIC, dtype=np.int8)
        codes[on] = label_points(pts[on], sw.boxes, sw.classes)
    pose = grid_pose(sw)
    fuser.update(pts[:, :2] - (sx, sy), codes, pose=pose)
    ch = fuser.channels()
    if not opts.semantics:
        ch[1:] = 0.0
    return to_storage(ch)


def _part_name(name: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    return f"{safe}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def _convert_scene(job: tuple[DrivingScene, _Options, str]) -> dict[str, Any]:
    """Fuse one scene into its part files; returns (and writes) its index."""
    scene, opts, parts = job
    parts_dir = Path(parts)
    times = scene.times()
    segs = frame_segments(times, opts.frame_interval, where=scene.where)
    records = []
    stem = _part_name(scene.name)
    h, w = EvidentialFuser(**opts.fuser).grid_shape
    box_flow = BoxFlow(opts.fuser["grid_size"], opts.fuser["cell_size"], where=scene.where)
    for k, seg in enumerate(segs):
        rec = scene.name if len(segs) == 1 else f"{scene.name}#{k}"
        fuser = EvidentialFuser(**opts.fuser)
        final = parts_dir / f"{stem}.{k}.npy"
        tmp = parts_dir / f"{stem}.{k}.tmp.npy"
        arr = np.lib.format.open_memmap(
            tmp, mode="w+", dtype=np.uint8, shape=(len(seg), len(CHANNELS), h, w)
        )
        objects: dict[str, tuple[Path, Path, np.ndarray]] = {}
        if opts.flow:
            for name, dtype, shape in (
                ("flow", np.float16, (len(seg), 2, h, w)),
                ("instances", np.uint16, (len(seg), h, w)),
            ):
                part = parts_dir / f"{stem}.{k}.{name}.tmp.npy"
                objects[name] = (
                    part,
                    parts_dir / f"{stem}.{k}.{name}.npy",
                    np.lib.format.open_memmap(part, mode="w+", dtype=dtype, shape=shape),
                )
            box_flow.start_recording()
        prev: tuple[float, np.ndarray] | None = None
        poses = np.empty((len(seg), 3))
        for j, sw in enumerate(scene.sweeps([int(i) for i in seg])):
            t = float(times[seg[j]])
            if prev is not None:
                speed = float(np.linalg.norm(sw.ego_pose[:2, 3] - prev[1][:2, 3])) / (t - prev[0])
                if speed > MAX_EGO_SPEED:
                    raise DataError(
                        f"{sw.where}: the ego moves {speed:.4g} m/s since the previous frame; "
                        f"expected poses in metres (< {MAX_EGO_SPEED:.0f} m/s)"
                    )
            prev = (t, sw.ego_pose)
            arr[j] = fuse_sweep(fuser, sw, opts)
            poses[j] = grid_pose(sw)
            if opts.flow:
                flow, instances = box_flow(sw, poses[j])
                objects["flow"][2][j] = flow
                objects["instances"][2][j] = instances
        arr.flush()
        del arr
        os.replace(tmp, final)
        poses_file = parts_dir / f"{stem}.{k}.poses.npy"
        np.save(poses_file, poses)
        record = {"name": rec, "frames": len(seg), "file": final.name, "poses": poses_file.name}
        for name, (part, done, values) in objects.items():
            values.flush()
            os.replace(part, done)
            record[name] = done.name
        objects.clear()
        records.append(record)
    index = {"scene": scene.name, "records": records}
    tmp = parts_dir / f"{stem}.json.tmp"
    tmp.write_text(json.dumps(index))
    os.replace(tmp, parts_dir / f"{stem}.json")
    return index


def _run(jobs: list, workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1 or len(jobs) <= 1:
        for j in jobs:
            yield _convert_scene(j)
        return
    ctx = mp.get_context("spawn")  # no fork of a process holding torch / OpenMP threads
    with ctx.Pool(min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(_convert_scene, jobs)


def _frames_of(path: Path) -> Callable[[], Iterator[np.ndarray]]:
    def gen() -> Iterator[np.ndarray]:
        arr = np.load(path, mmap_mode="r")
        for k in range(arr.shape[0]):
            yield np.ascontiguousarray(arr[k])

    return gen


def convert_scenes(
    scenes: Sequence[DrivingScene],
    out_dir: str | os.PathLike,
    *,
    source: str,
    card: Mapping[str, Any],
    version: str | None = None,
    root: str | os.PathLike | Sequence[str | os.PathLike],
    class_map: Mapping[str, str],
    split_of: Mapping[str, str] | None = None,
    fractions: Mapping[str, float] | None = None,
    window_lengths: Mapping[str, int] | None = None,
    skip_frames: int = 0,
    seed: int = 0,
    fusion: FusionOptions = DEFAULT_FUSION,
    ego_footprint: tuple[float, float] | None | Literal["card"] = "card",
    flow: bool = False,
    workers: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> Path:
    """Convert scenes of a LiDAR source into an evidential 7-channel data set.

    Scenes are whole recordings for the split assignment (:func:`~ogm_lightning.data.sources.assign_splits`
    over scene names); a scene cut by a gap (:func:`frame_segments`) gives several recordings
    ``<scene>#<k>`` of the same split. Windows of ``window_lengths[split]`` frames are cut from
    each recording, never across recordings; ``skip_frames`` frames at the start of each
    recording are fused but not written (history for the first window). The manifest's
    ``extra.data_card`` records the source, version, scenes, frame rate, class map, ego vehicle, z
    limits and the licence note. With ``flow`` the data set also holds the true backward flow and
    the instance grids of the tracked boxes (the format's ``flow`` and ``instances``,
    :mod:`~ogm_lightning.data.sources.box_flow`), and the manifest's ``arrays`` names them.

    Args:
        scenes: the scenes to convert (from a reader).
        out_dir: new data set directory.
        source: the source's name (the manifest's generator ``import:<source>``).
        card: the source's data card (:attr:`DrivingSource.card`).
        version: recorded in the data card.
        root: the data root(s) the scenes came from (recorded).
        class_map: category → class used by the reader (recorded).
        split_of: scene name → split (default: by ``fractions``).
        fractions: split fractions of the scenes, e.g. ``{train: 0.8, val: 0.1, test: 0.1}``.
        window_lengths: frames per window per split (default 10, test_long 20).
        skip_frames: frames fused but not written at the start of each recording.
        seed: seed of the shuffle of scenes into splits.
        fusion: frame rate, grid and fusion settings.
        ego_footprint: ``[length, width]`` metres painted as the ego vehicle; ``card`` (default)
            uses the source's vehicle, ``null`` paints none.
        flow: also write the true backward flow and instance grids of the annotated boxes'
            tracks (nuscenes, av2, waymo, kitti with annotations; off by default: they add
            0.86 times the grids' bytes).
        workers: worker processes (default ``min(cpu_count, 8)``; 0 or 1 converts in-process).
        progress: show a progress bar with ETA.
        overwrite: replace an existing ``out_dir``.
    """
    out = Path(out_dir)
    roots = [root] if isinstance(root, (str, os.PathLike)) else list(root)
    where = ", ".join(str(r) for r in roots)
    if not scenes:
        raise DataError(f"{where}: no {source} scenes found")
    names = [s.name for s in scenes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"{where}: scene names must be unique; repeated: {dup}")
    if out.exists() and not overwrite:
        raise DataError(f"{out}: already exists; choose another out_dir or pass overwrite")
    annotated = [s.annotated for s in scenes]
    if any(annotated) and not all(annotated):
        missing = [s.where for s in scenes if not s.annotated]
        raise DataError(
            f"{missing[0]}: no annotations, while other scenes have them ({len(missing)} scenes "
            "without); convert annotated and unannotated scenes into separate data sets"
        )
    semantics = all(annotated)
    if flow:
        untracked = [s for s in scenes if not (s.annotated and s.tracked)]
        if untracked:
            s = untracked[0]
            what = "no box annotations" if not s.annotated else "no box tracks"
            raise DataError(
                f"{s.where}: {what}, so no true flow ({len(untracked)} such scenes of source "
                f"{source!r}); the flow is made from tracked boxes (nuscenes, av2, waymo, kitti "
                "with annotations): convert without flow"
            )
    z_limits = fusion.z_limits
    zl = tuple(card["z_limits_m"]) if z_limits is None else tuple(float(v) for v in z_limits)
    if len(zl) != 2 or not zl[0] < zl[1]:
        raise ConfigError(f"z limits must be (z_min, z_max) with z_min < z_max, got {zl}")
    if ego_footprint == "card":
        ego = card["ego_vehicle"]
        ego_footprint = (float(ego["length_m"]), float(ego["width_m"]))
    fuser_kw = fusion.fuser_kwargs(ego_footprint)  # type: ignore[arg-type]
    EvidentialFuser(**fuser_kw)  # type: ignore[arg-type]  # check the options before any work
    lengths = resolve_windows(window_lengths)
    splits = assign_splits(names, split_of=split_of, fractions=fractions, seed=seed)
    opts = _Options(
        float(fusion.frame_interval), (float(zl[0]), float(zl[1])), semantics, fuser_kw, bool(flow)
    )
    params = {
        "source": source,
        "root": [str(Path(r).resolve()) for r in roots],
        "scenes": names,
        "options": {**fuser_kw, "frame_interval": opts.frame_interval, "z_limits": list(zl)},
        "semantics": semantics,
        "class_map": dict(class_map),
        "flow": bool(flow),
    }
    # the format version too: part files of an older format are not reused
    keyed = {**params, "format_version": FORMAT_VERSION}
    key = hashlib.sha256(json.dumps(keyed, sort_keys=True, default=str).encode()).hexdigest()
    parts = out.parent / f".{out.name}.parts"
    key_file = parts / "params.json"
    if parts.exists():
        try:
            same = json.loads(key_file.read_text()).get("key") == key
        except (OSError, ValueError):
            same = False
        if not same:
            shutil.rmtree(parts)
    parts.mkdir(parents=True, exist_ok=True)
    key_file.write_text(json.dumps({"key": key, **params}, default=str))

    def done(s: DrivingScene) -> bool:
        return (parts / f"{_part_name(s.name)}.json").is_file()

    todo = [s for s in scenes if not done(s)]
    workers = min(os.cpu_count() or 1, 8) if workers is None else int(workers)
    from ogm_lightning.data.generate import _progress

    with _progress(progress, f"converting {source}", len(scenes)) as advance:
        for _ in range(len(scenes) - len(todo)):
            advance()
        for _ in _run([(s, opts, str(parts)) for s in todo], workers):
            advance()

    recordings: list[Recording] = []
    split_names: dict[str, str] = {}
    for s in scenes:
        index = json.loads((parts / f"{_part_name(s.name)}.json").read_text())
        for r in index["records"]:
            frames = _frames_of(parts / r["file"])
            poses = np.load(parts / r["poses"])
            objects = {
                name: np.load(parts / r[name], mmap_mode="r")
                for name in ("flow", "instances")
                if flow
            }
            recordings.append(Recording(r["name"], int(r["frames"]), frames, poses, **objects))
            split_names[r["name"]] = splits[s.name]
    data_card = {
        "source": source,
        "title": card["title"],
        "version": version,
        "root": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
        "scenes": names,
        "frame_interval": opts.frame_interval,
        "class_map": dict(class_map),
        "semantic_available": semantics,
        "ego_vehicle": card["ego_vehicle"],
        "z_limits_m": list(zl),
        "grid_origin": "LiDAR (x, y) in the ego frame, axes of the ego frame",
        "licence": card["licence"],
    }
    path = write_windows(
        out,
        recordings,
        split_names,
        lengths,
        skip_frames=skip_frames,
        channels=CHANNELS,
        grid_shape=EvidentialFuser(**fuser_kw).grid_shape,  # type: ignore[arg-type]
        frame_interval=opts.frame_interval,
        cell_size=fusion.cell_size,
        generator={
            "name": f"import:{source}",
            "params": {
                **fuser_kw,
                "skip_frames": skip_frames,
                "z_limits": list(zl),
                "flow": bool(flow),
            },
            "sources": [str(r) for r in roots],
        },
        semantic_available=semantics,
        overwrite=overwrite,
        ego_footprint=fuser_kw["ego_footprint"],
        extra={"data_card": data_card},
    )
    shutil.rmtree(parts, ignore_errors=True)
    return path
