"""``kitti`` reader: KITTI raw recordings (``<date>/<date>_drive_<nnnn>_sync/``) as downloaded.

Per drive folder:

* ``velodyne_points/data/<index:010d>.bin``: float32 × 4 (x, y, z, reflectance) per return, in
  the Velodyne frame (x forward, y left, z up; metres); ``velodyne_points/timestamps.txt`` one
  ``YYYY-MM-DD HH:MM:SS.fffffffff`` line per sweep;
* ``oxts/data/<index:010d>.txt``: the OXTS packet of the sweep (30 numbers: lat, lon, alt, roll,
  pitch, yaw, …; degrees, metres, radians). The IMU pose is the Mercator projection of lat / lon
  (earth radius 6378137 m, scale ``cos(lat_0)`` of the first packet), alt, and
  ``Rz(yaw) Ry(pitch) Rx(roll)``, as in the KITTI raw devkit;
* ``<date>/calib_imu_to_velo.txt``: ``R`` (9 numbers, row-major) and ``T`` (3) mapping IMU
  points to Velodyne points;
* ``tracklet_labels.xml`` (where present): boost-serialised tracklets, each with ``objectType``,
  ``h``, ``w``, ``l``, ``first_frame`` and per frame a pose ``tx, ty, tz`` (centre of the box's
  bottom face, Velodyne frame) and ``rz`` (yaw); a box's track id
  (:attr:`~ogm_lightning.data.sources.driving.Sweep.tracks`) is its tracklet's index in the file.
  Without it the drive has no semantics.

Files are paired by frame number (the file stem; line ``n`` of ``timestamps.txt`` for frame ``n``):
a frame dropped by the recording (no ``.bin``, a blank timestamp line) is a gap in the sweep times.
The world origin is the first packet's position (as in the devkit) and the ego frame is the
Velodyne frame: ``world_from_velo = world_from_imu · inverse(velo_from_imu)``.
``ROOT`` may be one drive folder, a date folder of drives, or a folder of date folders.
"""

from __future__ import annotations

import datetime as dt
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from ogm_lightning.data.sources.driving import (
    DrivingScene,
    DrivingSource,
    Sweep,
    class_codes,
    load_card,
    register_source,
)
from ogm_lightning.data.sources.rigid import check_ego_rotation, check_rotation, invert, rigid
from ogm_lightning.errors import DataError

__all__ = ["EARTH_RADIUS", "KittiDrive", "find_kitti_drives", "oxts_pose", "read_kitti"]

EARTH_RADIUS = 6378137.0
"""Metres, as in the KITTI raw devkit's Mercator projection."""


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def oxts_pose(packet: np.ndarray, scale: float) -> np.ndarray:
    """``world_from_imu`` ``(4, 4)`` of an OXTS packet (module docstring); ``scale = cos(lat_0)``."""
    lat, lon, alt, roll, pitch, yaw = (float(v) for v in packet[:6])
    tx = scale * lon * np.pi * EARTH_RADIUS / 180.0
    ty = scale * EARTH_RADIUS * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
    r = _rot(2, yaw) @ _rot(1, pitch) @ _rot(0, roll)
    return rigid(r, [tx, ty, alt])


def _parse_time(line: str, where: str) -> float:
    text = line.strip()
    try:
        base, _, frac = text.partition(".")
        t = dt.datetime.strptime(base, "%Y-%m-%d %H:%M:%S").replace(tzinfo=dt.timezone.utc)
        return t.timestamp() + (float(f"0.{frac}") if frac else 0.0)
    except ValueError:
        raise DataError(
            f"{where}: {text!r} is not a 'YYYY-MM-DD HH:MM:SS.fffffffff' time"
        ) from None


def _read_calib(path: Path) -> np.ndarray:
    """``velo_from_imu`` ``(4, 4)`` from ``calib_imu_to_velo.txt``."""
    if not path.is_file():
        raise DataError(f"{path}: missing calibration (the IMU to Velodyne transform, R and T)")
    vals: dict[str, np.ndarray] = {}
    for line in path.read_text().splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() in ("R", "T"):
            try:
                vals[key.strip()] = np.array([float(v) for v in value.split()])
            except ValueError:
                raise DataError(f"{path}: {key.strip()} is not a list of numbers") from None
    if vals.get("R", np.zeros(0)).size != 9 or vals.get("T", np.zeros(0)).size != 3:
        raise DataError(f"{path}: expected 'R: <9 numbers>' and 'T: <3 numbers>' lines")
    r = check_rotation(vals["R"].reshape(3, 3), where=f"{path} R")
    return rigid(r, vals["T"])


def _read_tracklets(
    path: Path, class_map: Mapping[str, str]
) -> dict[int, tuple[list[list[float]], list[str], list[str]]]:
    """Frame → (boxes ``(cx, cy, cz, l, w, h, yaw)``, categories, track ids: the tracklets'
    indices) of ``tracklet_labels.xml``."""
    try:
        tree = ET.parse(path)
    except (ET.ParseError, OSError) as e:
        raise DataError(f"{path}: not a readable tracklet XML file ({e})") from None
    tracklets = tree.getroot().find("tracklets")
    if tracklets is None:
        raise DataError(f"{path}: no <tracklets> element")
    frames: dict[int, tuple[list[list[float]], list[str], list[str]]] = {}
    for n, item in enumerate(tracklets.findall("item")):

        def num(node: ET.Element, tag: str, n: int = n) -> float:
            el = node.find(tag)
            try:
                return float(el.text)  # type: ignore[union-attr, arg-type]
            except (AttributeError, TypeError, ValueError):
                raise DataError(f"{path}: tracklet {n}: missing or bad <{tag}>") from None

        kind = (item.findtext("objectType") or "").strip()
        h, w, length = num(item, "h"), num(item, "w"), num(item, "l")
        first = int(num(item, "first_frame"))
        poses = item.find("poses")
        for k, pose in enumerate([] if poses is None else poses.findall("item")):
            tx, ty, tz, rz = (num(pose, tag) for tag in ("tx", "ty", "tz", "rz"))
            boxes, cats, ids = frames.setdefault(first + k, ([], [], []))
            boxes.append([tx, ty, tz + h / 2, length, w, h, rz])
            cats.append(kind)
            ids.append(str(n))
    cats_all = sorted({c for _, cs, _ in frames.values() for c in cs})
    class_codes(cats_all, class_map, where=str(path))  # unknown types: one error naming them
    return frames


def _frame_number(path: Path) -> int:
    if not path.stem.isdigit():
        raise DataError(
            f"{path}: KITTI files are named by frame number (<frame:010d>{path.suffix})"
        )
    return int(path.stem)


class KittiDrive(DrivingScene):
    """One KITTI raw drive folder. Sweeps, OXTS packets, timestamp lines and tracklet poses are
    paired by frame number, so a dropped frame is a gap in the sweep times (the conversion cuts
    the recording there)."""

    def __init__(self, drive: Path, class_map: Mapping[str, str]) -> None:
        self.drive = Path(drive)
        self.name = self.drive.name
        self.where = str(self.drive / "velodyne_points" / "timestamps.txt")  # the sweep times
        self.class_map = dict(class_map)
        self.annotated = self.tracked = (self.drive / "tracklet_labels.xml").is_file()
        data = self.drive / "velodyne_points" / "data"
        bins = sorted(data.glob("*.bin")) if data.is_dir() else []
        if not bins:
            raise DataError(f"{data}: empty drive (no .bin Velodyne sweeps)")
        self._bins = bins
        self._frames = [_frame_number(p) for p in bins]
        oxts = self.drive / "oxts" / "data"
        self._oxts = {
            _frame_number(p): p for p in (sorted(oxts.glob("*.txt")) if oxts.is_dir() else [])
        }
        missing = [f for f in self._frames if f not in self._oxts]
        if missing:
            raise DataError(
                f"{oxts}: no OXTS packet for Velodyne frames {missing[:5]} (of {len(missing)}); "
                "each sweep needs the packet of its frame number"
            )
        self._calib = self.drive.parent / "calib_imu_to_velo.txt"
        self._cache: dict | None = None

    def times(self) -> np.ndarray:
        """Sweep times: line ``n`` (from 0) of ``timestamps.txt`` is frame ``n``'s time; a dropped
        frame's line may be blank."""
        path = self.drive / "velodyne_points" / "timestamps.txt"
        if not path.is_file():
            raise DataError(f"{path}: missing sweep timestamps")
        lines = path.read_text().splitlines()
        out = []
        for f in self._frames:
            if f >= len(lines) or not lines[f].strip():
                raise DataError(
                    f"{path}: no timestamp for Velodyne frame {f} (line {f + 1}; the file has "
                    f"{len(lines)} lines)"
                )
            out.append(_parse_time(lines[f], f"{path} line {f + 1}"))
        return np.array(out)

    def _tables(self) -> dict:
        if self._cache is None:
            velo_from_imu = _read_calib(self._calib)
            first = min(self._oxts)  # the world origin: the drive's first GPS fix
            packets = {}
            for f in sorted({first, *self._frames}):
                p = self._oxts[f]
                try:
                    vals = np.array([float(v) for v in p.read_text().split()])
                except ValueError:
                    raise DataError(f"{p}: an OXTS packet must be 30 numbers") from None
                if vals.size != 30 or not np.isfinite(vals[:6]).all():
                    raise DataError(f"{p}: an OXTS packet must be 30 numbers, got {vals.size}")
                packets[f] = vals
            scale = np.cos(packets[first][0] * np.pi / 180.0)
            imu_from_velo = invert(velo_from_imu)
            origin = oxts_pose(packets[first], scale)[:3, 3]
            poses = {}
            for f in self._frames:
                m = oxts_pose(packets[f], scale)
                m[:3, 3] -= origin
                m = m @ imu_from_velo
                check_ego_rotation(m[:3, :3], where=str(self._oxts[f]))
                poses[f] = m
            tracks = (
                _read_tracklets(self.drive / "tracklet_labels.xml", self.class_map)
                if self.annotated
                else {}
            )
            self._cache = {"poses": poses, "tracks": tracks}
        return self._cache

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:
        tab = self._tables()
        for i in indices:
            path = self._bins[i]
            nbytes = path.stat().st_size
            if nbytes == 0 or nbytes % 16:
                raise DataError(
                    f"{path}: {nbytes} bytes is not float32 x 4 (x, y, z, reflectance) per "
                    "return; corrupt or truncated"
                )
            raw = np.fromfile(path, dtype="<f4")
            frame = self._frames[i]
            boxes, cats, ids = tab["tracks"].get(frame, ([], [], []))
            codes = class_codes(cats, self.class_map, where=str(self.drive / "tracklet_labels.xml"))
            yield Sweep(
                raw.reshape(-1, 4)[:, :3].astype(np.float64),
                np.zeros(3),
                tab["poses"][frame],
                np.array(boxes, dtype=np.float64).reshape(-1, 7),
                codes,
                str(path),
                tracks=np.array(ids, dtype=str) if self.annotated else None,
            )


def find_kitti_drives(root: str | os.PathLike) -> list[Path]:
    """Drive folders under ``root`` (a drive, a date folder, or a folder of date folders)."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such directory")

    def is_drive(p: Path) -> bool:
        return (p / "velodyne_points").is_dir()

    if is_drive(root):
        return [root]
    drives = sorted(p for p in root.iterdir() if p.is_dir() and is_drive(p))
    if not drives:
        drives = sorted(
            q
            for p in root.iterdir()
            if p.is_dir()
            for q in p.iterdir()
            if q.is_dir() and is_drive(q)
        )
    if not drives:
        raise DataError(f"{root}: no KITTI raw drive folders (with velodyne_points/) found")
    return drives


def read_kitti(
    root: str | os.PathLike, *, class_map: Mapping[str, str], scenes: Sequence[str] | None = None
) -> list[KittiDrive]:
    """The drives under ``root`` (module docstring); ``scenes`` picks drive folder names."""
    drives = find_kitti_drives(root)
    if scenes is not None:
        missing = sorted(set(scenes) - {p.name for p in drives})
        if missing:
            raise DataError(f"{root}: no drives named {missing}")
        drives = [p for p in drives if p.name in set(scenes)]
    return [KittiDrive(p, class_map) for p in drives]


SOURCE = register_source(
    DrivingSource(
        name="kitti",
        reader=read_kitti,
        default_version="raw",
        help="KITTI raw recordings (velodyne, oxts, tracklets) → evidential grids",
        card=load_card("kitti"),
    )
)
"""The ``kitti`` record of :data:`~ogm_lightning.data.sources.driving.SOURCES`."""
