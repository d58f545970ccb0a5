"""``waymo`` reader: Waymo Open Dataset v2 (perception), one Parquet file per component and
segment, read with pyarrow (no TensorFlow).

``ROOT`` holds the component folders (``lidar/``, ``lidar_calibration/``, ``vehicle_pose/``,
``lidar_box/``), or split folders (``training/``, ``validation/``, ``testing/``) of them; each
segment is ``<component>/<segment_context_name>.parquet``. Columns read:

* ``lidar``: ``key.frame_timestamp_micros``, ``key.laser_name`` (1 = TOP, the only LiDAR used:
  the rays of one sensor start at one origin), ``[LiDARComponent].range_image_return1.values``
  and ``.shape`` (``[H, W, 4]``: range in metres, intensity, elongation, no-label-zone flag);
* ``lidar_calibration``: ``key.laser_name``, ``[LiDARCalibrationComponent].extrinsic.transform``
  (16 numbers, row-major ``vehicle_from_lidar``), ``.beam_inclination.values`` (per row,
  ascending; or ``.min`` / ``.max`` for uniform rows);
* ``lidar_pose`` (optional): the TOP LiDAR's per-pixel poses (below);
* ``vehicle_pose``: ``key.frame_timestamp_micros``,
  ``[VehiclePoseComponent].world_from_vehicle.transform`` (16 numbers, row-major);
* ``lidar_box`` (absent in unlabelled segments): ``key.frame_timestamp_micros``,
  ``key.laser_object_id`` (the box's track id,
  :attr:`~ogm_lightning.data.sources.driving.Sweep.tracks`),
  ``[LiDARBoxComponent].box.center.{x,y,z}``, ``.box.size.{x,y,z}`` (length, width, height),
  ``.box.heading``, ``[LiDARBoxComponent].type`` (1 vehicle, 2 pedestrian, 3 sign, 4 cyclist, 0
  unknown), in the vehicle frame of the frame.

Range image → points (:func:`range_image_points`): row ``i`` has inclination
``reversed(inclinations)[i]`` (row 0 is the highest beam); column ``j`` has azimuth
``((W - j - 0.5) / W · 2 - 1) · π - atan2(E[1, 0], E[0, 0])`` in the LiDAR frame (``E`` the
extrinsic), so column 0 looks backwards and the middle column forwards in the vehicle frame; a pixel
with range ``r > 0`` is the point ``r (cos i cos a, cos i sin a, sin i)``, mapped to the vehicle
frame by ``E``. Where the segment has the ``lidar_pose`` component
(``[LiDARPoseComponent].range_image_return1.values`` / ``.shape``, ``[H, W, 6]``: the vehicle's
world pose at each pixel's capture time as roll, pitch, yaw (``Rz(yaw) Ry(pitch) Rx(roll)``) and
x, y, z), each point is mapped to the world by its pixel's pose and back into the frame's vehicle
frame by the frame's pose (the rolling-shutter correction of the official conversion).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.data.sources.driving import (
    DrivingScene,
    DrivingSource,
    Sweep,
    class_codes,
    load_card,
    register_source,
)
from ogm_lightning.data.sources.rigid import check_ego_rotation, check_rotation
from ogm_lightning.errors import DataError

__all__ = ["WAYMO_TYPES", "WaymoSegment", "range_image_points", "read_waymo"]

WAYMO_TYPES = {
    0: "TYPE_UNKNOWN",
    1: "TYPE_VEHICLE",
    2: "TYPE_PEDESTRIAN",
    3: "TYPE_SIGN",
    4: "TYPE_CYCLIST",
}
"""``[LiDARBoxComponent].type`` → the category name of the class map."""

TOP = 1
_TS = "key.frame_timestamp_micros"
_LASER = "key.laser_name"
_OBJECT = "key.laser_object_id"
_RI = "[LiDARComponent].range_image_return1"
_CAL = "[LiDARCalibrationComponent]"
_POSE = "[VehiclePoseComponent].world_from_vehicle.transform"
_PP = "[LiDARPoseComponent].range_image_return1"
_BOX = "[LiDARBoxComponent]"
_COMPONENTS = ("lidar", "lidar_calibration", "vehicle_pose")


def _zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotations ``(N, 3, 3)`` ``Rz(yaw) Ry(pitch) Rx(roll)`` (the per-pixel pose's 3-2-1 Euler)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=1,
    )


def range_image_points(
    range_image: np.ndarray,
    extrinsic: np.ndarray,
    inclinations: np.ndarray,
    pixel_pose: np.ndarray | None = None,
    frame_pose: np.ndarray | None = None,
) -> np.ndarray:
    """Vehicle-frame points ``(N, 3)`` of the valid pixels (range > 0) of a range image.

    Args:
        range_image: ``(H, W)`` ranges in metres (or ``(H, W, C)``, channel 0 is the range).
        extrinsic: ``(4, 4)`` ``vehicle_from_lidar``.
        inclinations: ``(H,)`` beam inclinations in radians, ascending (the calibration's order).
        pixel_pose: optional ``(H, W, 6)`` per-pixel ``world_from_vehicle`` at each pixel's capture
            time (roll, pitch, yaw in radians, x, y, z in metres): each point is mapped to the
            world by its pixel's pose and back by ``frame_pose`` (rolling-shutter correction).
        frame_pose: ``(4, 4)`` ``world_from_vehicle`` at the frame time (with ``pixel_pose``).
    """
    r = np.asarray(range_image)
    if r.ndim == 3:
        r = r[..., 0]
    h, w = r.shape
    incl = np.asarray(inclinations, dtype=np.float64)[::-1]
    az = ((np.arange(w, 0, -1) - 0.5) / w * 2.0 - 1.0) * np.pi - np.arctan2(
        extrinsic[1, 0], extrinsic[0, 0]
    )
    rows, cols = np.nonzero(r > 0)
    rng = r[rows, cols].astype(np.float64)
    # the directions per row and per column, then gathered per return (no trigonometry per pixel)
    ci, si = np.cos(incl), np.sin(incl)
    ca, sa = np.cos(az), np.sin(az)
    horizontal = rng * ci[rows]
    local = np.stack([horizontal * ca[cols], horizontal * sa[cols], rng * si[rows]], axis=-1)
    pts = local @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    if pixel_pose is None:
        return pts
    pp = np.asarray(pixel_pose, dtype=np.float64)[rows, cols]
    rot = _zyx(pp[:, 0], pp[:, 1], pp[:, 2])
    world = np.einsum("nij,nj->ni", rot, pts) + pp[:, 3:6]
    assert frame_pose is not None
    return (world - frame_pose[:3, 3]) @ frame_pose[:3, :3]


def _read(path: Path, columns: Sequence[str], *, required: bool = True) -> Any:
    if not path.is_file():
        if not required:
            return None
        raise DataError(f"{path}: missing component file")
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
    except (pa.ArrowException, OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable Parquet file ({e})") from None
    names = pf.schema_arrow.names
    missing = [c for c in columns if c not in names]
    if missing:
        raise DataError(f"{path}: missing columns {missing}")
    return pf


def _load(pf: Any, path: Path, columns: Sequence[str], group: int | None = None) -> Any:
    """The columns of a Parquet file (one row group, or all), as a pyarrow table.

    Raises:
        DataError: a corrupt page or column chunk (the footer read, the data did not).
    """
    import pyarrow as pa

    try:
        if group is None:
            return pf.read(columns=list(columns))
        return pf.read_row_group(group, columns=list(columns))
    except (pa.ArrowException, OSError, ValueError) as e:
        part = "" if group is None else f" (row group {group})"
        raise DataError(f"{path}: corrupt Parquet data{part}: {e}") from None


def _matrix(values: Any, where: str) -> np.ndarray:
    m = np.asarray(values, dtype=np.float64)
    if m.size != 16 or not np.isfinite(m).all():
        raise DataError(f"{where}: expected 16 finite numbers (a row-major 4x4 transform)")
    return m.reshape(4, 4)


class WaymoSegment(DrivingScene):
    """One Waymo v2 segment (its files in the component folders of one split)."""

    def __init__(self, split_dir: Path, context: str, class_map: Mapping[str, str]) -> None:
        self.split_dir, self.name = Path(split_dir), context
        self.class_map = dict(class_map)
        self.lidar_path = self.split_dir / "lidar" / f"{context}.parquet"
        self.where = str(self.lidar_path)
        self.annotated = (self.split_dir / "lidar_box" / f"{context}.parquet").is_file()
        self.tracked = self.annotated
        self._index: dict[str, Any] | None = None

    def _lidar_index(self) -> dict[str, Any]:
        if self._index is None:
            pf = _read(self.lidar_path, (_TS, _LASER, f"{_RI}.values", f"{_RI}.shape"))
            rows = []  # (timestamp, row group, row)
            for g in range(pf.num_row_groups):
                t = _load(pf, self.lidar_path, [_TS, _LASER], g)
                ts = t.column(_TS).to_numpy()
                laser = t.column(_LASER).to_numpy()
                rows += [(int(ts[k]), g, k) for k in np.flatnonzero(laser == TOP)]
            if not rows:
                raise DataError(f"{self.lidar_path}: empty segment (no TOP LiDAR range images)")
            rows.sort()
            stamps = [r[0] for r in rows]
            dup = [s for a, s in zip(stamps, stamps[1:]) if a == s]
            if dup:
                raise DataError(f"{self.lidar_path}: two TOP range images at {dup[0]} µs")
            self._index = {"rows": rows}
        return self._index

    def times(self) -> np.ndarray:
        return np.array([r[0] for r in self._lidar_index()["rows"]], dtype=np.float64) * 1e-6

    def _pixel_pose_index(self) -> tuple[Any, dict[int, tuple[int, int]]] | None:
        """The ``lidar_pose`` file and its TOP rows by timestamp (row group, row); ``None`` when
        the segment has no per-pixel poses."""
        path = self.split_dir / "lidar_pose" / f"{self.name}.parquet"
        if not path.is_file():
            return None
        pf = _read(path, (_TS, _LASER, f"{_PP}.values", f"{_PP}.shape"))
        index = {}
        for g in range(pf.num_row_groups):
            t = _load(pf, path, [_TS, _LASER], g)
            ts, laser = t.column(_TS).to_numpy(), t.column(_LASER).to_numpy()
            for k in np.flatnonzero(laser == TOP):
                index[int(ts[k])] = (g, int(k))
        return pf, index

    def _calibration(self) -> tuple[np.ndarray, np.ndarray]:
        path = self.split_dir / "lidar_calibration" / f"{self.name}.parquet"
        cols = [
            _LASER,
            f"{_CAL}.extrinsic.transform",
            f"{_CAL}.beam_inclination.min",
            f"{_CAL}.beam_inclination.max",
        ]
        pf = _read(path, cols)
        has_values = f"{_CAL}.beam_inclination.values" in pf.schema_arrow.names
        t = _load(pf, path, cols + ([f"{_CAL}.beam_inclination.values"] if has_values else []))
        lasers = t.column(_LASER).to_numpy()
        rows = np.flatnonzero(lasers == TOP)
        if not len(rows):
            raise DataError(f"{path}: no calibration of the TOP LiDAR (key.laser_name 1)")
        k = int(rows[0])
        e = _matrix(t.column(f"{_CAL}.extrinsic.transform")[k].as_py(), f"{path} extrinsic")
        check_rotation(e[:3, :3], where=f"{path} extrinsic")
        values = t.column(f"{_CAL}.beam_inclination.values")[k].as_py() if has_values else None
        if values:
            incl = np.asarray(values, dtype=np.float64)
        else:
            lo = float(t.column(f"{_CAL}.beam_inclination.min")[k].as_py())
            hi = float(t.column(f"{_CAL}.beam_inclination.max")[k].as_py())
            incl = np.array([lo, hi])  # expanded to the image height when it is known
        return e, incl

    def _poses(self) -> dict[int, np.ndarray]:
        path = self.split_dir / "vehicle_pose" / f"{self.name}.parquet"
        t = _load(_read(path, (_TS, _POSE)), path, [_TS, _POSE])
        ts = t.column(_TS).to_numpy()
        mats = t.column(_POSE).to_pylist()
        return {int(s): _matrix(m, f"{path} row {i}") for i, (s, m) in enumerate(zip(ts, mats))}

    def _boxes(self) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        if not self.annotated:
            return {}
        path = self.split_dir / "lidar_box" / f"{self.name}.parquet"
        cols = (
            [_TS, _OBJECT]
            + [
                f"{_BOX}.box.{a}"
                for a in (
                    "center.x",
                    "center.y",
                    "center.z",
                    "size.x",
                    "size.y",
                    "size.z",
                    "heading",
                )
            ]
            + [f"{_BOX}.type"]
        )
        t = _load(_read(path, cols), path, cols)
        arr = np.stack([t.column(c).to_numpy().astype(np.float64) for c in cols[2:9]], axis=1)
        types = t.column(f"{_BOX}.type").to_numpy().astype(np.int64)
        bad = sorted({int(v) for v in types if int(v) not in WAYMO_TYPES})
        if bad:
            raise DataError(f"{path}: unknown box types {bad}; expected {WAYMO_TYPES}")
        codes = class_codes([WAYMO_TYPES[int(v)] for v in types], self.class_map, where=str(path))
        ids = np.asarray(t.column(_OBJECT).to_pylist()).astype(str)
        ts = t.column(_TS).to_numpy().astype(np.int64)
        return {int(s): (arr[ts == s], codes[ts == s], ids[ts == s]) for s in np.unique(ts)}

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:

        rows = self._lidar_index()["rows"]
        extrinsic, incl = self._calibration()
        poses, boxes = self._poses(), self._boxes()
        pf = _read(self.lidar_path, ())
        group, table = -1, None
        pose_path = self.split_dir / "vehicle_pose" / f"{self.name}.parquet"
        pixel = self._pixel_pose_index()
        pp_path = self.split_dir / "lidar_pose" / f"{self.name}.parquet"
        pp_group, pp_table = -1, None
        for i in indices:
            ts, g, k = rows[i]
            if g != group:
                table = _load(pf, self.lidar_path, [f"{_RI}.values", f"{_RI}.shape"], g)
                group = g
            assert table is not None
            where = f"{self.lidar_path} range image at {ts} µs"
            shape = table.column(f"{_RI}.shape")[k].as_py()
            cell = table.column(f"{_RI}.values")[k]
            values = (
                np.zeros(0, np.float32)
                if not cell.is_valid
                else cell.values.to_numpy(zero_copy_only=False).astype(np.float32, copy=False)
            )
            if shape is None or len(shape) != 3 or int(np.prod(shape)) != values.size:
                raise DataError(f"{where}: {values.size} values do not fill the shape {shape}")
            image = values.reshape(shape)
            h = image.shape[0]
            inc = incl if len(incl) == h else None
            if inc is None:
                if len(incl) != 2:
                    raise DataError(f"{where}: {len(incl)} beam inclinations for {h} rows")
                inc = incl[0] + (np.arange(h) + 0.5) / h * (incl[1] - incl[0])
            if ts not in poses:
                raise DataError(f"{pose_path}: no vehicle pose at {ts} µs")
            pose = poses[ts]
            check_ego_rotation(pose[:3, :3], where=f"{pose_path} at {ts} µs")
            b, c, tracks = boxes.get(ts, (np.zeros((0, 7)), np.zeros(0, np.int8), np.zeros(0, str)))
            pixel_pose = None
            if pixel is not None:
                if ts not in pixel[1]:
                    raise DataError(f"{pp_path}: no TOP per-pixel pose at {ts} µs")
                pg, pk = pixel[1][ts]
                if pg != pp_group:
                    pp_table = _load(pixel[0], pp_path, [f"{_PP}.values", f"{_PP}.shape"], pg)
                    pp_group = pg
                assert pp_table is not None
                pshape = pp_table.column(f"{_PP}.shape")[pk].as_py()
                pcell = pp_table.column(f"{_PP}.values")[pk]
                pvals = (
                    pcell.values.to_numpy(zero_copy_only=False) if pcell.is_valid else np.zeros(0)
                )
                if (
                    list(pshape or []) != [*image.shape[:2], 6]
                    or pvals.size != image.shape[0] * image.shape[1] * 6
                ):
                    raise DataError(
                        f"{pp_path} at {ts} µs: per-pixel poses of shape {pshape} for a range "
                        f"image of {list(image.shape[:2])}; expected [{image.shape[0]}, "
                        f"{image.shape[1]}, 6]"
                    )
                pixel_pose = pvals.reshape(pshape)
            pts = range_image_points(image, extrinsic, inc, pixel_pose, pose)
            yield Sweep(
                pts,
                extrinsic[:3, 3].copy(),
                pose,
                b,
                c,
                where,
                tracks=tracks if self.annotated else None,
            )


def _split_dirs(root: Path) -> list[Path]:
    if (root / "lidar").is_dir():
        return [root]
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and (p / "lidar").is_dir())
    if not dirs:
        raise DataError(
            f"{root}: no Waymo v2 component folders (lidar/, lidar_calibration/, vehicle_pose/) "
            "here or in its split folders"
        )
    return dirs


def read_waymo(
    root: str | os.PathLike, *, class_map: Mapping[str, str], scenes: Sequence[str] | None = None
) -> list[WaymoSegment]:
    """The segments under ``root`` (module docstring); ``scenes`` picks segment context names."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such directory")
    out = []
    for d in _split_dirs(root):
        for comp in _COMPONENTS:
            if not (d / comp).is_dir():
                raise DataError(f"{d / comp}: missing component folder")
        for f in sorted((d / "lidar").glob("*.parquet")):
            out.append(WaymoSegment(d, f.stem, class_map))
    if scenes is not None:
        missing = sorted(set(scenes) - {s.name for s in out})
        if missing:
            raise DataError(f"{root}: no segments named {missing}")
        out = [s for s in out if s.name in set(scenes)]
    return out


SOURCE = register_source(
    DrivingSource(
        name="waymo",
        reader=read_waymo,
        default_version="v2",
        help="Waymo Open Dataset v2 (Parquet components) → evidential grids",
        card=load_card("waymo"),
    )
)
"""The ``waymo`` record of :data:`~ogm_lightning.data.sources.driving.SOURCES`."""
