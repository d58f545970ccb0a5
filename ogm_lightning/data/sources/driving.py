"""The path every driving-data reader (``nuscenes``, ``av2``, ``waymo``, ``kitti``) shares: the
source registry, class maps, the ground / height filter, box labels of returns, resampling to the
frame rate, and the resumable, parallel conversion into an evidential data set
(:mod:`.driving_convert`).

A reader turns its format into :class:`DrivingScene` objects (picklable, cheap until read). Each
scene yields :class:`Sweep` records: the returns of one LiDAR sweep in the ego frame, the LiDAR
origin, the ego pose in the world, and the ego-frame boxes with their class codes and, where the
format tracks its objects, their track ids (the true flow of ``convert_scenes(flow=True)``,
:mod:`.box_flow`).

Each reader module registers its source with one :class:`DrivingSource` record
(:func:`register_source`): its name, reader, default version, one-line help and data card. The
``prepare`` subcommands and :func:`~ogm_lightning.data.sources.import_driving` read
:data:`SOURCES`; importing :mod:`ogm_lightning.data.sources` registers every shipped reader.

Grid frame
----------
Grids are centred on the LiDAR's ``(x, y)`` in the ego frame and aligned with the ego's axes
(``x`` forward, ``y`` left); rays start at the LiDAR. The ego footprint is painted centred there.

Ground and height filter
------------------------
A return is kept when ``z_min <= z - z_lidar <= z_max`` (metres, ego frame, ``z_lidar`` the LiDAR
origin's height): below ``z_min`` it is ground, above ``z_max`` overhanging (canopies, bridges,
gantries). Each source ships defaults for its LiDAR mount (``z_limits_m`` in its class-map file,
shown in ``docs/data.md``); ``FusionOptions.z_limits`` overrides them.

Labels
------
A kept return inside an annotated box (3-D, oriented) takes the box's class; a return off every box
is ``static``. Where boxes of several classes overlap, the rarer road user wins (pedestrian >
cyclist > vehicle). Categories map to classes through the source's class map; a category missing
from it is an error naming it, unless mapped explicitly (``extra_classes``).
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np

from ogm_lightning.data.dempster_shafer.labels import _FROM_PRIORITY, _PRIORITY, LABEL_CODES, STATIC
from ogm_lightning.errors import ConfigError, DataError, unknown_name

__all__ = [
    "SOURCES",
    "DrivingScene",
    "DrivingSource",
    "Sweep",
    "class_codes",
    "driving_source",
    "frame_segments",
    "height_mask",
    "label_points",
    "load_card",
    "register_source",
    "resolve_class_map",
]

MAX_EGO_SPEED = 70.0
"""Largest plausible ego speed in m/s between two frames; faster means poses not in metres."""
MAX_BOX_SIZE = 40.0
"""Largest plausible box dimension in metres."""
MAX_POINT_RANGE = 1000.0
"""Largest plausible LiDAR return distance in metres."""


@dataclass
class Sweep:
    """One LiDAR sweep, in the ego frame at the sweep's time.

    Attributes:
        points: ``(N, 3)`` float returns ``(x, y, z)`` in metres (ego frame); ``(N, 2)`` returns
            ``(x, y)`` of a source without heights skip the height filter.
        sensor: ``(3,)`` LiDAR origin in the ego frame (the rays' start).
        ego_pose: ``(4, 4)`` ``world_from_ego`` at the sweep's time.
        boxes: ``(M, 7)`` ``(cx, cy, cz, length, width, height, yaw)`` ego-frame boxes (centre of
            the box, yaw about ``z`` from the ego's ``x``); ``(0, 7)`` when none.
        classes: ``(M,)`` int8 class codes of the boxes (:data:`LABEL_CODES`).
        where: the file the sweep came from (for messages).
        codes: ``(N,)`` int8 class codes of the returns themselves, for a source that labels
            returns instead of boxes (then ``boxes`` are not used); ``None`` otherwise.
        tracks: ``(M,)`` str track ids of the boxes, the same for one object in every sweep of
            the scene and unique within a sweep (nuScenes ``instance_token``, Argoverse 2
            ``track_uuid``, Waymo ``key.laser_object_id``, KITTI the tracklet's index); ``None``
            for a source without box tracks.
    """

    points: np.ndarray
    sensor: np.ndarray
    ego_pose: np.ndarray
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    where: str = ""
    codes: np.ndarray | None = None
    tracks: np.ndarray | None = None


class DrivingScene:
    """A scene (log, segment, drive) of a source: a name, whether it has boxes, whether its boxes
    carry track ids (:attr:`Sweep.tracks`), sweep times and sweeps. Subclasses implement
    :meth:`times` and :meth:`sweeps`; they must pickle cheaply (paths and small tables), since
    worker processes read them."""

    name: str
    where: str
    annotated: bool
    tracked: bool = False

    def times(self) -> np.ndarray:
        """Sweep times ``(S,)`` in seconds, in the order of the sweeps."""
        raise NotImplementedError

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:
        """The sweeps ``indices`` (increasing), in that order."""
        raise NotImplementedError


# --------------------------------------------------------------------------------------------
# The source registry, class maps and data cards
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DrivingSource:
    """One driving data source, registered next to its reader (:func:`register_source`).

    Attributes:
        name: the source's name (``prepare NAME``, :func:`~ogm_lightning.data.sources.import_driving`).
        reader: ``reader(root, *, class_map, scenes[, version]) -> [DrivingScene, ...]``; it takes
            ``version`` when the format has table folders to choose from.
        default_version: the version read (or recorded in the data card) by default.
        help: one line for ``prepare --help``.
        card: the class map and data card (:func:`load_card`): ``title``, ``licence``,
            ``ego_vehicle``, ``z_limits_m``, ``class_map``.
    """

    name: str
    reader: Callable[..., Sequence[DrivingScene]]
    default_version: str
    help: str
    card: Mapping[str, Any]

    def read(
        self,
        root: Any,
        *,
        class_map: Mapping[str, str],
        scenes: Sequence[str] | None,
        version: str,
    ) -> list[DrivingScene]:
        """The scenes under ``root`` (``version`` is passed when the reader takes one)."""
        kwargs: dict[str, Any] = {"class_map": class_map, "scenes": scenes}
        if "version" in inspect.signature(self.reader).parameters:
            kwargs["version"] = version
        return list(self.reader(root, **kwargs))


SOURCES: dict[str, DrivingSource] = {}
"""Source name → :class:`DrivingSource`, filled by :func:`register_source` in each reader module."""


def register_source(source: DrivingSource) -> DrivingSource:
    """Add ``source`` to :data:`SOURCES` (once per name); returns it."""
    if source.name in SOURCES and SOURCES[source.name] != source:
        raise ConfigError(f"driving source {source.name!r} is registered twice")
    SOURCES[source.name] = source
    return source


def driving_source(name: str) -> DrivingSource:
    """The registered source ``name``.

    Raises:
        ConfigError: an unknown name, listing the registered ones.
    """
    if name not in SOURCES:
        raise unknown_name("driving source", name, list(SOURCES))
    return SOURCES[name]


def load_card(source: str) -> dict[str, Any]:
    """The shipped class map and data card of ``source`` (``class_maps/<source>.json``).

    Raises:
        ConfigError: no card of that name ships with the package.
    """
    path = resources.files("ogm_lightning.data.sources").joinpath("class_maps", f"{source}.json")
    if not path.is_file():
        raise ConfigError(f"no data card class_maps/{source}.json for source {source!r}")
    return json.loads(path.read_text())


def resolve_class_map(
    card: Mapping[str, Any], extra_classes: Mapping[str, str] | None = None
) -> dict[str, str]:
    """Category → class of a source: the shipped map with ``extra_classes`` added / overriding.

    Raises:
        ConfigError: a class that is not vehicle / pedestrian / cyclist / static.
    """
    out = dict(card["class_map"])
    for name, cls in (extra_classes or {}).items():
        if cls not in LABEL_CODES:
            raise ConfigError(
                f"class map: {name!r} -> {cls!r}; the class must be one of {sorted(LABEL_CODES)}"
            )
        out[str(name)] = cls
    return out


def class_codes(
    categories: Sequence[str] | np.ndarray, class_map: Mapping[str, str], *, where: str
) -> np.ndarray:
    """Class codes ``(M,)`` int8 of category names through ``class_map``.

    Raises:
        DataError: categories missing from the map, all named, with the way to map them.
    """
    cats = [str(c) for c in categories]
    unknown = sorted({c for c in cats if c not in class_map})
    if unknown:
        raise DataError(
            f"{where}: categories {unknown} are not in the class map; map them explicitly with "
            "extra_classes {CATEGORY: CLASS} (CLASS one of vehicle, pedestrian, cyclist, static; "
            "on the command line --extra_classes '{CATEGORY: CLASS}')"
        )
    return np.array([LABEL_CODES[class_map[c]] for c in cats], dtype=np.int8)


# --------------------------------------------------------------------------------------------
# Ground / height filter and box labels
# --------------------------------------------------------------------------------------------


def height_mask(points: np.ndarray, sensor_z: float, z_limits: tuple[float, float]) -> np.ndarray:
    """``(N,)`` bool: returns with ``z_min <= z - sensor_z <= z_max`` (module docstring)."""
    dz = np.asarray(points)[:, 2] - sensor_z
    return (dz >= z_limits[0]) & (dz <= z_limits[1])


def label_points(points: np.ndarray, boxes: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Class code ``(N,)`` int8 of each return: the class of the box it lies in, ``static`` off
    every box; overlapping boxes resolve by priority (pedestrian > cyclist > vehicle > static).

    Args:
        points: ``(N, 3)`` returns.
        boxes: ``(M, 7)`` ``(cx, cy, cz, length, width, height, yaw)`` in the same frame.
        classes: ``(M,)`` class codes.
    """
    pts = np.asarray(points, dtype=np.float64)
    prio = np.full(len(pts), _PRIORITY[STATIC], dtype=np.int8)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    if not len(boxes) or not len(pts):
        return _FROM_PRIORITY[prio]
    # Candidate (return, box) pairs from a coarse xy raster of the boxes' circumscribed squares:
    # each raster cell lists the boxes over it; each return meets only its cell's boxes.
    half = 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    lo_xy = boxes[:, :2] - half[:, None]
    hi_xy = boxes[:, :2] + half[:, None]
    origin = lo_xy.min(axis=0)
    extent = hi_xy.max(axis=0) - origin
    cell = max(1.0, float(np.sqrt(extent[0] * extent[1] / 65536.0)))
    nx, ny = (np.floor(extent / cell).astype(np.int64) + 1).tolist()
    i0 = np.floor((lo_xy - origin) / cell).astype(np.int64)
    i1 = np.floor((hi_xy - origin) / cell).astype(np.int64)
    span = i1 - i0 + 1
    per_box = span[:, 0] * span[:, 1]
    box_of = np.repeat(np.arange(len(boxes)), per_box)
    k = np.arange(int(per_box.sum())) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    cx = i0[box_of, 0] + k // span[box_of, 1]
    cy = i0[box_of, 1] + k % span[box_of, 1]
    order = np.argsort(cx * ny + cy, kind="stable")
    box_of = box_of[order]
    count = np.bincount((cx * ny + cy)[order], minlength=nx * ny)
    first = np.cumsum(count) - count
    q = np.floor((pts[:, :2] - origin) / cell).astype(np.int64)
    on = (q[:, 0] >= 0) & (q[:, 0] < nx) & (q[:, 1] >= 0) & (q[:, 1] < ny)
    idx = np.flatnonzero(on)
    key = q[idx, 0] * ny + q[idx, 1]
    n = count[key]
    idx, key, n = idx[n > 0], key[n > 0], n[n > 0]
    if not len(idx):
        return _FROM_PRIORITY[prio]
    pt = np.repeat(idx, n)
    j = box_of[np.repeat(first[key], n) + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)]
    b = boxes[j]
    dx, dy = pts[pt, 0] - b[:, 0], pts[pt, 1] - b[:, 1]
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    inside = (
        (np.abs(c * dx + s * dy) <= b[:, 3] / 2)
        & (np.abs(-s * dx + c * dy) <= b[:, 4] / 2)
        & (np.abs(pts[pt, 2] - b[:, 2]) <= b[:, 5] / 2)
    )
    pt, level = pt[inside], _PRIORITY[np.asarray(classes, dtype=np.int64)[j[inside]]]
    for v in np.unique(level):  # increasing: a higher priority overwrites a lower one
        sel = pt[level == v]
        prio[sel] = np.maximum(prio[sel], v)
    return _FROM_PRIORITY[prio]


# --------------------------------------------------------------------------------------------
# Times → frames
# --------------------------------------------------------------------------------------------


def frame_segments(times: np.ndarray, interval: float, *, where: str) -> list[np.ndarray]:
    """Sweeps to use as frames ``interval`` seconds apart, as runs of sweep indices.

    From the first sweep, the next frame is the sweep nearest to the previous frame's time plus
    ``interval``, if it lies within half the sweep period of it; otherwise the run ends (a gap in
    the recording) and a new run starts at the next sweep. 20 Hz nuScenes sweeps at 0.1 s give
    every second sweep; 10 Hz sources at 0.1 s give every sweep.

    Raises:
        DataError: no sweeps, non-finite or out-of-order times, or a sweep period that is not a
            plausible number of seconds (wrong time unit).
        ConfigError: ``interval`` shorter than the sweep period.
    """
    t = np.asarray(times, dtype=np.float64)
    if t.size == 0:
        raise DataError(f"{where}: empty scene (no LiDAR sweeps)")
    if not np.isfinite(t).all():
        raise DataError(
            f"{where}: timestamp {int(np.flatnonzero(~np.isfinite(t))[0])} is not finite"
        )
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.flatnonzero(d <= 0)[0])
        raise DataError(
            f"{where}: timestamps out of order: sweep {i + 1} ({t[i + 1]:.6f} s) is not after "
            f"sweep {i} ({t[i]:.6f} s)"
        )
    if interval <= 0:
        raise ConfigError(f"frame interval must be > 0 s, got {interval}")
    if t.size == 1:
        return [np.array([0])]
    period = float(np.median(d))
    if not 1e-3 <= period <= 2.0:
        raise DataError(
            f"{where}: median sweep period {period:.6g} s is not plausible (1 ms to 2 s); are the "
            "timestamps in the format's unit?"
        )
    if interval < 0.9 * period:
        raise ConfigError(
            f"frame interval {interval} s is shorter than the sweep period {period:.3f} s of {where}"
        )
    tol = 0.5 * period + 1e-3
    runs: list[list[int]] = [[0]]
    i = 0
    while True:
        target = t[i] + interval
        j = int(np.searchsorted(t, target))
        cand = [k for k in (j - 1, j) if i < k < len(t)]
        if not cand:
            break
        k = min(cand, key=lambda k: abs(t[k] - target))
        if abs(t[k] - target) <= tol:
            runs[-1].append(k)
            i = k
            continue
        nxt = int(np.searchsorted(t, target - tol))  # first sweep past the gap
        if nxt >= len(t):
            break
        nxt = max(nxt, i + 1)
        runs.append([nxt])
        i = nxt
    return [np.array(r) for r in runs]
