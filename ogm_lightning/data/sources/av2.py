"""``av2`` reader: Argoverse 2 Sensor dataset (with cuboids) and LiDAR dataset (without), read
with pyarrow from the log folders as downloaded.

Per log folder ``<log_id>/``:

* ``sensors/lidar/<timestamp_ns>.feather``: columns ``x, y, z`` (metres, already in the ego
  frame; both LiDARs merged), ``intensity``, ``laser_number``, ``offset_ns``;
* ``city_SE3_egovehicle.feather``: ``timestamp_ns, qw, qx, qy, qz, tx_m, ty_m, tz_m`` (the ego pose
  in the city frame), looked up at the sweep's timestamp (exactly, or the nearest pose within
  :data:`POSE_TOLERANCE_NS`);
* ``calibration/egovehicle_SE3_sensor.feather``: ``sensor_name, qw, …, tz_m``; the rays start at
  the mean origin of ``up_lidar`` and ``down_lidar``;
* ``annotations.feather`` (Sensor dataset only): ``timestamp_ns, track_uuid, category, length_m,
  width_m, height_m, qw, qx, qy, qz, tx_m, ty_m, tz_m, num_interior_pts``: ego-frame cuboids (centre,
  size, rotation) at the sweep timestamps; ``track_uuid`` is the box's track id
  (:attr:`~ogm_lightning.data.sources.driving.Sweep.tracks`). Without it the log has no
  semantics.

``ROOT`` may hold split folders (``train/``, ``val/``, ``test/``) of logs, be one split folder, or
be one log folder.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.data.dempster_shafer.labels import LABEL_CODES
from ogm_lightning.data.sources.driving import (
    DrivingScene,
    DrivingSource,
    Sweep,
    class_codes,
    load_card,
    register_source,
)
from ogm_lightning.data.sources.rigid import (
    check_ego_rotation,
    check_rotation,
    quaternion_matrices,
    quaternion_matrix,
    rigid,
)
from ogm_lightning.errors import DataError

__all__ = ["POSE_TOLERANCE_NS", "AV2Log", "find_av2_logs", "read_av2", "ridden"]

POSE_TOLERANCE_NS = 10_000_000
"""Largest distance in ns between a sweep and the ego pose used for it (poses come at the sweep
timestamps in the published logs)."""

_POSE_COLUMNS = ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")
_BOX_COLUMNS = (
    "timestamp_ns",
    "track_uuid",
    "category",
    "length_m",
    "width_m",
    "height_m",
    "qw",
    "qx",
    "qy",
    "qz",
    "tx_m",
    "ty_m",
    "tz_m",
)


def _rectangles_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether boxes ``a`` and ``b`` ``(P, 7)`` ``(cx, cy, cz, l, w, h, yaw)`` overlap pairwise:
    their bird's-eye rectangles intersect (separating axes) and their heights overlap."""
    ua = np.stack([np.cos(a[:, 6]), np.sin(a[:, 6])], -1)
    ub = np.stack([np.cos(b[:, 6]), np.sin(b[:, 6])], -1)
    va, vb = ua[:, ::-1] * [-1, 1], ub[:, ::-1] * [-1, 1]
    d = b[:, :2] - a[:, :2]
    apart = np.zeros(len(a), dtype=bool)
    for n in (ua, va, ub, vb):
        ra = 0.5 * (a[:, 3] * np.abs((ua * n).sum(1)) + a[:, 4] * np.abs((va * n).sum(1)))
        rb = 0.5 * (b[:, 3] * np.abs((ub * n).sum(1)) + b[:, 4] * np.abs((vb * n).sum(1)))
        apart |= np.abs((d * n).sum(1)) > ra + rb
    return ~apart & (np.abs(b[:, 2] - a[:, 2]) <= 0.5 * (a[:, 5] + b[:, 5]))


def ridden(
    boxes: np.ndarray,
    categories: np.ndarray,
    timestamps: np.ndarray,
    riders: Mapping[str, Sequence[str]],
) -> np.ndarray:
    """``(M,)`` bool: the device cuboids (categories that are keys of ``riders``) that a cuboid of
    one of their rider categories overlaps at the same timestamp (:func:`_rectangles_overlap`).

    Args:
        boxes: ``(M, 7)`` ``(cx, cy, cz, length, width, height, yaw)`` cuboids.
        categories: ``(M,)`` category names.
        timestamps: ``(M,)`` int timestamps.
        riders: device category -> rider categories.
    """
    cats = np.asarray(categories).astype(str)
    ts = np.asarray(timestamps, dtype=np.int64)
    out = np.zeros(len(cats), dtype=bool)
    for device, rider_cats in riders.items():
        dev = np.flatnonzero(cats == device)
        rid = np.flatnonzero(np.isin(cats, list(rider_cats)))
        if not len(dev) or not len(rid):
            continue
        rid = rid[np.argsort(ts[rid], kind="stable")]
        lo = np.searchsorted(ts[rid], ts[dev], side="left")
        hi = np.searchsorted(ts[rid], ts[dev], side="right")
        n = hi - lo
        pair_dev = np.repeat(dev, n)
        pair_rid = rid[np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))]
        hit = _rectangles_overlap(boxes[pair_dev], boxes[pair_rid])
        out[pair_dev[hit]] = True
    return out


def read_feather_columns(path: Path, columns: Sequence[str]) -> dict[str, np.ndarray]:
    """Columns of a feather file as numpy arrays.

    Raises:
        DataError: missing file, unreadable / corrupt file, missing columns.
    """
    if not path.is_file():
        raise DataError(f"{path}: missing file")
    import pyarrow as pa
    from pyarrow import feather

    try:
        table = feather.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable feather file ({e})") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing columns {missing}; has {table.column_names}")
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in columns}


class AV2Log(DrivingScene):
    """One Argoverse 2 log folder."""

    def __init__(self, log_dir: Path, class_map: Mapping[str, str]) -> None:
        self.log_dir = Path(log_dir)
        self.name = self.log_dir.name
        self.where = str(self.log_dir)
        self.class_map = dict(class_map)
        self.annotated = self.tracked = (self.log_dir / "annotations.feather").is_file()
        lidar = self.log_dir / "sensors" / "lidar"
        files = sorted(lidar.glob("*.feather")) if lidar.is_dir() else []
        stamps = []
        for f in files:
            try:
                stamps.append(int(f.stem))
            except ValueError:
                raise DataError(f"{f}: LiDAR sweep names must be <timestamp_ns>.feather") from None
        order = np.argsort(stamps, kind="stable")
        self._files = [files[i] for i in order]
        self._stamps = np.array([stamps[i] for i in order], dtype=np.int64)
        if not len(self._files):
            raise DataError(f"{lidar}: empty log (no <timestamp_ns>.feather LiDAR sweeps)")
        self._cache: dict[str, Any] | None = None

    def times(self) -> np.ndarray:
        return self._stamps.astype(np.float64) * 1e-9

    def _tables(self) -> dict[str, Any]:
        if self._cache is not None:
            return self._cache
        pose_path = self.log_dir / "city_SE3_egovehicle.feather"
        p = read_feather_columns(pose_path, _POSE_COLUMNS)
        order = np.argsort(p["timestamp_ns"], kind="stable")
        p = {k: v[order] for k, v in p.items()}
        calib_path = self.log_dir / "calibration" / "egovehicle_SE3_sensor.feather"
        c = read_feather_columns(
            calib_path, ("sensor_name", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")
        )
        names = [str(n) for n in c["sensor_name"]]
        lidars = [i for i, n in enumerate(names) if n in ("up_lidar", "down_lidar")]
        if not lidars:
            raise DataError(f"{calib_path}: no 'up_lidar' / 'down_lidar' row; sensors: {names}")
        for i in lidars:
            quat = [c["qw"][i], c["qx"][i], c["qy"][i], c["qz"][i]]
            check_rotation(
                quaternion_matrix(quat, where=f"{calib_path} row {i}"),
                where=f"{calib_path} row {i}",
            )
        sensor = np.array(
            [[c["tx_m"][i], c["ty_m"][i], c["tz_m"][i]] for i in lidars], dtype=np.float64
        ).mean(axis=0)
        boxes: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        if self.annotated:
            ann_path = self.log_dir / "annotations.feather"
            a = read_feather_columns(ann_path, _BOX_COLUMNS)
            codes = class_codes(a["category"], self.class_map, where=str(ann_path))
            quats = np.stack([a["qw"], a["qx"], a["qy"], a["qz"]], axis=1)
            r = quaternion_matrices(quats, where=str(ann_path))
            yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
            arr = np.stack(
                [a["tx_m"], a["ty_m"], a["tz_m"], a["length_m"], a["width_m"], a["height_m"], yaw],
                axis=1,
            ).astype(np.float64)
            card = load_card("av2")
            cats = np.asarray(a["category"]).astype(str)
            with_rider = ridden(arr, cats, a["timestamp_ns"], card["riders"])
            for device, cls in card["unridden"].items():
                codes[(cats == device) & ~with_rider] = LABEL_CODES[cls]
            uuids = np.asarray(a["track_uuid"]).astype(str)
            ts = a["timestamp_ns"].astype(np.int64)
            order = np.argsort(ts, kind="stable")
            stamps, first = np.unique(ts[order], return_index=True)
            for t, rows in zip(stamps, np.split(order, first[1:])):
                boxes[int(t)] = (arr[rows], codes[rows], uuids[rows])
        self._cache = {"poses": p, "pose_path": pose_path, "sensor": sensor, "boxes": boxes}
        return self._cache

    def _pose(self, ts: int) -> np.ndarray:
        tab = self._tables()
        p, where = tab["poses"], tab["pose_path"]
        stamps = p["timestamp_ns"]
        j = int(np.searchsorted(stamps, ts))
        cand = [k for k in (j - 1, j) if 0 <= k < len(stamps)]
        if not cand:
            raise DataError(f"{where}: no ego poses")
        k = min(cand, key=lambda k: abs(int(stamps[k]) - ts))
        if abs(int(stamps[k]) - ts) > POSE_TOLERANCE_NS:
            raise DataError(
                f"{where}: no ego pose within {POSE_TOLERANCE_NS / 1e6:.0f} ms of sweep {ts} "
                f"(nearest {int(stamps[k])})"
            )
        w = f"{where} row {k}"
        r = quaternion_matrix([p["qw"][k], p["qx"][k], p["qy"][k], p["qz"][k]], where=w)
        return rigid(check_ego_rotation(r, where=w), [p["tx_m"][k], p["ty_m"][k], p["tz_m"][k]])

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:
        tab = self._tables()
        for i in indices:
            path, ts = self._files[i], int(self._stamps[i])
            cols = read_feather_columns(path, ("x", "y", "z"))
            pts = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float64)
            none = (np.zeros((0, 7)), np.zeros(0, np.int8), np.zeros(0, str))
            boxes, codes, tracks = tab["boxes"].get(ts, none)
            yield Sweep(
                pts,
                tab["sensor"],
                self._pose(ts),
                boxes,
                codes,
                str(path),
                tracks=tracks if self.annotated else None,
            )


def find_av2_logs(root: str | os.PathLike) -> list[Path]:
    """Log folders under ``root`` (a log folder, a split folder, or a folder of split folders)."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such directory")

    def is_log(p: Path) -> bool:
        return (p / "sensors").is_dir() or (p / "city_SE3_egovehicle.feather").is_file()

    if is_log(root):
        return [root]
    logs = sorted(p for p in root.iterdir() if p.is_dir() and is_log(p))
    if not logs:
        logs = sorted(
            q for p in root.iterdir() if p.is_dir() for q in p.iterdir() if q.is_dir() and is_log(q)
        )
    if not logs:
        raise DataError(
            f"{root}: no Argoverse 2 log folders (with sensors/lidar/ and city_SE3_egovehicle.feather) "
            "here, in its split folders or as ROOT itself"
        )
    return logs


def read_av2(
    root: str | os.PathLike, *, class_map: Mapping[str, str], scenes: Sequence[str] | None = None
) -> list[AV2Log]:
    """The logs under ``root`` (module docstring); ``scenes`` picks log ids."""
    logs = find_av2_logs(root)
    if scenes is not None:
        ids = {p.name for p in logs}
        missing = sorted(set(scenes) - ids)
        if missing:
            raise DataError(f"{root}: no logs named {missing}")
        logs = [p for p in logs if p.name in set(scenes)]
    return [AV2Log(p, class_map) for p in logs]


SOURCE = register_source(
    DrivingSource(
        name="av2",
        reader=read_av2,
        default_version="sensor",
        help="Argoverse 2 Sensor / LiDAR dataset (feather) → evidential grids",
        card=load_card("av2"),
    )
)
"""The ``av2`` record of :data:`~ogm_lightning.data.sources.driving.SOURCES`."""
