"""``nuscenes`` reader: nuScenes (v1.0-mini / v1.0-trainval) and Lyft Level 5 (the same tables)
read straight from the documented JSON tables and ``.pcd.bin`` files.

The official devkit pins numpy < 2, which this stack cannot install, so the tables are read here
directly. What is read:

* ``<ROOT>/<version>/{scene,sample,sample_data,ego_pose,calibrated_sensor,sensor,
  sample_annotation,instance,category}.json`` (lists of records keyed by ``token``);
* for each scene, the ``LIDAR_TOP`` ``sample_data`` chain from the keyframe of the scene's first
  sample along ``next`` up to the keyframe of its last sample (keyframes and the 20 Hz sweeps
  between them);
* each sweep's ``<ROOT>/<filename>`` (``.pcd.bin``: float32 × 5 = x, y, z, intensity, ring, in
  the sensor frame), mapped sensor → ego by its ``calibrated_sensor`` and ego → global by its
  ``ego_pose`` (translations in metres, rotations as unit quaternions ``w, x, y, z``);
* ``sample_annotation`` boxes (global frame; ``size`` = width, length, height; keyframes at 2 Hz),
  interpolated to each sweep's time along the instance's annotations (linear centre and size,
  slerp rotation) when the sweep lies between two of its annotations at most
  :data:`MAX_ANNOTATION_GAP` seconds apart; the class is ``instance`` → ``category.name`` through
  the class map, except that an annotation with the attribute ``cycle.without_rider``
  (``attribute.json``, where the version has it) takes the class of the card's ``unridden`` entry
  for its category (a parked bicycle is ``static``). Times are ``timestamp`` microseconds. A
  box's track id (:attr:`~ogm_lightning.data.sources.driving.Sweep.tracks`) is its
  ``instance_token``.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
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
    invert,
    quaternion_matrices,
    quaternion_matrix,
    rigid,
    slerp,
    transform_points,
)
from ogm_lightning.errors import DataError

__all__ = ["MAX_ANNOTATION_GAP", "NuScenesScene", "read_nuscenes"]

MAX_ANNOTATION_GAP = 1.05
"""Longest time in seconds between two annotations of an instance across which its box is
interpolated (two keyframe periods: an instance missed in one keyframe keeps its box)."""

_TABLES = (
    "scene",
    "sample",
    "sample_data",
    "ego_pose",
    "calibrated_sensor",
    "sensor",
    "sample_annotation",
    "instance",
    "category",
)


def _load_table(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        raise DataError(f"{path}: missing nuScenes table")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable JSON table ({e})") from None
    if not isinstance(data, list) or any(not isinstance(r, dict) or "token" not in r for r in data):
        raise DataError(f"{path}: expected a JSON list of records with a 'token'")
    return data


def _field(rec: Mapping[str, Any], name: str, where: str) -> Any:
    if name not in rec:
        raise DataError(f"{where}: record {rec.get('token', '?')!r} has no field {name!r}")
    return rec[name]


def _pose(rec: Mapping[str, Any], where: str, *, ego: bool) -> np.ndarray:
    w = f"{where} record {rec.get('token', '?')!r}"
    r = quaternion_matrix(_field(rec, "rotation", where), where=f"{w} 'rotation'")
    r = check_ego_rotation(r, where=w) if ego else check_rotation(r, where=w)
    t = _numbers(_field(rec, "translation", where), 3, f"{w} 'translation' (metres)")
    return rigid(r, t)


def _numbers(value: Any, n: int, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (n,) or not np.isfinite(v).all():
        raise DataError(f"{where}: expected {n} finite numbers, got {value!r}")
    return v


class NuScenesScene(DrivingScene):
    """One nuScenes scene: its LIDAR_TOP sweeps (files, times, poses) and instance tracks
    (``tracks[i]``: the annotations of the instance ``instances[i]``)."""

    def __init__(
        self,
        name: str,
        where: str,
        root: Path,
        sweeps: list[tuple[str, int, np.ndarray, np.ndarray]],
        tracks: list[list[tuple[float, np.ndarray, np.ndarray, np.ndarray, int]]],
        annotated: bool,
        instances: Sequence[str],
    ) -> None:
        self.name, self.where, self.root = name, where, root
        self._sweeps = sweeps  # (filename, timestamp µs, world_from_ego, ego_from_sensor)
        self._instances = np.array([str(i) for i in instances], dtype=str)
        # Annotations of all instances, by instance then time: (A,) times, (A, 3) centres,
        # (A, 3) sizes l, w, h, (A, 4) quaternions, (A,) codes; instance i holds rows
        # first[i] : first[i + 1].
        rows = [a for anns in tracks for a in anns]
        self._t = np.array([a[0] for a in rows], dtype=np.float64)
        self._c = np.array([a[1] for a in rows], dtype=np.float64).reshape(-1, 3)
        self._s = np.array([a[2] for a in rows], dtype=np.float64).reshape(-1, 3)
        self._q = np.array([a[3] for a in rows], dtype=np.float64).reshape(-1, 4)
        self._code = np.array([a[4] for a in rows], dtype=np.int8)
        self._first = np.concatenate([[0], np.cumsum([len(anns) for anns in tracks])]).astype(
            np.int64
        )
        self.annotated = self.tracked = annotated

    def times(self) -> np.ndarray:
        return np.array([ts for _, ts, _, _ in self._sweeps], dtype=np.float64) * 1e-6

    def boxes_at(
        self, t: float, world_from_ego: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ego-frame boxes ``(M, 7)``, their codes ``(M,)`` and instance tokens ``(M,)`` at time
        ``t`` s (interpolated, module docstring), for all instances at once."""
        first, last = self._first[:-1], self._first[1:] - 1
        if not len(first):
            return np.zeros((0, 7)), np.zeros(0, np.int8), np.zeros(0, str)
        tt = self._t
        # the last annotation at or before t, per instance (times increase within an instance;
        # instances follow each other, so a search of the instance's own offset time finds it)
        span = float(tt.max() - tt.min()) + 10.0
        key = np.repeat(np.arange(len(first)), np.diff(self._first)) * span + (tt - tt.min())
        k = np.searchsorted(key, np.arange(len(first)) * span + (t - tt.min()), side="right") - 1
        before = k < first
        k = np.where(before & (np.abs(tt[first] - t) < 1e-4), first, k)
        ok = (k >= first) & ~((k == last) & (t - tt[last] > 1e-4))
        nxt = np.minimum(k + 1, last)
        k, nxt = np.clip(k, 0, len(tt) - 1), np.clip(nxt, 0, len(tt) - 1)
        t0, t1 = tt[k], tt[nxt]
        gap = t1 - t0
        interp = (nxt > k) & (gap <= MAX_ANNOTATION_GAP)
        ok &= ~((nxt > k) & (gap > MAX_ANNOTATION_GAP) & (t - t0 > 1e-4))
        k, nxt, t0, gap, interp = k[ok], nxt[ok], t0[ok], gap[ok], interp[ok]
        a = np.where(interp, (t - t0) / np.where(gap > 0, gap, 1.0), 0.0)
        centre = self._c[k] + a[:, None] * (self._c[nxt] - self._c[k])
        size = self._s[k] + a[:, None] * (self._s[nxt] - self._s[k])
        q = slerp(self._q[k], self._q[nxt], a)
        ego_from_world = invert(world_from_ego)
        rot = ego_from_world[:3, :3] @ quaternion_matrices(q, where=f"{self.where} box")
        centre = centre @ ego_from_world[:3, :3].T + ego_from_world[:3, 3]
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        boxes = np.concatenate([centre, size, yaw[:, None]], axis=1)
        return boxes, self._code[k], self._instances[ok]

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:
        for i in indices:
            filename, ts, world_from_ego, ego_from_sensor = self._sweeps[i]
            path = self.root / filename
            if not path.is_file():
                raise DataError(f"{path}: missing LiDAR sweep (sample_data filename)")
            nbytes = path.stat().st_size
            if nbytes == 0 or nbytes % 20:
                raise DataError(
                    f"{path}: {nbytes} bytes is not a .pcd.bin of float32 x 5 (x, y, z, "
                    "intensity, ring) per point; corrupt or truncated"
                )
            raw = np.fromfile(path, dtype="<f4").reshape(-1, 5)
            pts = transform_points(ego_from_sensor, raw[:, :3])
            boxes, codes, tracks = (
                self.boxes_at(ts * 1e-6, world_from_ego)
                if self.annotated
                else (np.zeros((0, 7)), np.zeros(0, np.int8), None)
            )
            yield Sweep(
                pts,
                ego_from_sensor[:3, 3].copy(),
                world_from_ego,
                boxes,
                codes,
                str(path),
                tracks=tracks,
            )


def read_nuscenes(
    root: str | os.PathLike,
    *,
    version: str = "v1.0-mini",
    class_map: Mapping[str, str],
    scenes: Sequence[str] | None = None,
    channel: str = "LIDAR_TOP",
) -> list[NuScenesScene]:
    """The scenes of a nuScenes / Lyft data root (module docstring).

    Args:
        root: the data root as downloaded (holds ``samples/``, ``sweeps/`` and ``<version>/``).
        version: the table folder (``v1.0-mini``, ``v1.0-trainval``, …).
        class_map: category name → class (unknown categories of annotated instances are an
            error naming them).
        scenes: scene names to convert (default: all).
        channel: the LiDAR channel.

    Raises:
        DataError: a missing / unreadable table, a missing field, a scene without a LiDAR
            keyframe, an unknown category, a bad pose.
    """
    root = Path(root)
    tdir = root / version
    if not tdir.is_dir():
        raise DataError(f"{tdir}: no nuScenes table folder (is --version {version!r} right?)")
    t = {name: _load_table(tdir / f"{name}.json") for name in _TABLES}
    # attributes (cycle.with_rider / cycle.without_rider) where the version has the table
    attr_path = tdir / "attribute.json"
    attrs = _load_table(attr_path) if attr_path.is_file() else []
    attr_names = {r["token"]: str(r.get("name", "")) for r in attrs}
    unridden = load_card("nuscenes")["unridden"]
    where = {name: str(tdir / f"{name}.json") for name in _TABLES}
    by_token = {name: {r["token"]: r for r in t[name]} for name in _TABLES}
    lidar_sensors = {r["token"] for r in t["sensor"] if r.get("channel") == channel}
    if not lidar_sensors:
        raise DataError(f"{where['sensor']}: no sensor with channel {channel!r}")
    lidar_calib = {
        r["token"] for r in t["calibrated_sensor"] if r.get("sensor_token") in lidar_sensors
    }
    sd = by_token["sample_data"]
    keyframe_of: dict[str, str] = {}
    for r in t["sample_data"]:
        if r.get("calibrated_sensor_token") in lidar_calib and r.get("is_key_frame"):
            keyframe_of[_field(r, "sample_token", where["sample_data"])] = r["token"]
    anns_of_sample: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for a in t["sample_annotation"]:
        anns_of_sample[_field(a, "sample_token", where["sample_annotation"])].append(a)
    wanted = None if scenes is None else set(scenes)
    if wanted is not None:
        missing = sorted(wanted - {r.get("name") for r in t["scene"]})
        if missing:
            raise DataError(f"{where['scene']}: no scenes named {missing}")
    out: list[NuScenesScene] = []
    for sc in t["scene"]:
        name = str(_field(sc, "name", where["scene"]))
        if wanted is not None and name not in wanted:
            continue
        swhere = f"{where['scene']} scene {name!r}"
        first, last = sc.get("first_sample_token"), sc.get("last_sample_token")
        if first not in by_token["sample"] or last not in by_token["sample"]:
            raise DataError(f"{swhere}: first/last_sample_token not in {where['sample']}")
        if first not in keyframe_of:
            raise DataError(f"{swhere}: empty scene (no {channel} keyframe for its first sample)")
        end_time = int(by_token["sample"][last]["timestamp"])
        sweeps = []
        tok = keyframe_of[first]
        while tok:
            r = sd.get(tok)
            if r is None:
                raise DataError(f"{where['sample_data']}: 'next' points at unknown token {tok!r}")
            ts = int(_field(r, "timestamp", where["sample_data"]))
            if ts > end_time:
                break
            ep = by_token["ego_pose"].get(r.get("ego_pose_token"))
            cs = by_token["calibrated_sensor"].get(r.get("calibrated_sensor_token"))
            if ep is None or cs is None:
                raise DataError(
                    f"{where['sample_data']} record {tok!r}: ego_pose_token / "
                    f"calibrated_sensor_token not found in {where['ego_pose']} / "
                    f"{where['calibrated_sensor']}"
                )
            sweeps.append(
                (
                    str(_field(r, "filename", where["sample_data"])),
                    ts,
                    _pose(ep, where["ego_pose"], ego=True),
                    _pose(cs, where["calibrated_sensor"], ego=False),
                )
            )
            tok = r.get("next", "")
        # Instance tracks of the scene: annotations of its samples, in time order.
        samples = []
        s_tok = first
        while s_tok:
            s = by_token["sample"].get(s_tok)
            if s is None:
                raise DataError(f"{where['sample']}: 'next' points at unknown token {s_tok!r}")
            samples.append(s)
            s_tok = "" if s_tok == last else s.get("next", "")
        per_instance: dict[str, list[tuple[float, np.ndarray, np.ndarray, np.ndarray, bool]]] = (
            defaultdict(list)
        )
        for s in samples:
            for a in anns_of_sample.get(s["token"], []):
                aw = f"{where['sample_annotation']} record {a['token']!r}"
                size = _numbers(_field(a, "size", aw), 3, f"{aw} 'size' (width, length, height)")
                if (size <= 0).any():
                    raise DataError(f"{aw}: 'size' should be positive metres, got {size.tolist()}")
                w, length, h = size
                centre = _numbers(_field(a, "translation", aw), 3, f"{aw} 'translation' (metres)")
                q = np.asarray(_field(a, "rotation", aw), dtype=np.float64)
                quaternion_matrix(q, where=f"{aw} 'rotation'")
                names = {attr_names.get(tok, "") for tok in a.get("attribute_tokens") or []}
                per_instance[str(_field(a, "instance_token", aw))].append(
                    (
                        int(s["timestamp"]) * 1e-6,
                        centre,
                        np.array([length, w, h]),
                        q,
                        "cycle.without_rider" in names,
                    )
                )
        cats = []
        for inst in per_instance:
            irec = by_token["instance"].get(inst)
            crec = None if irec is None else by_token["category"].get(irec.get("category_token"))
            if crec is None:
                raise DataError(
                    f"{where['instance']}: instance {inst!r} or its category_token is missing "
                    f"(from {where['category']})"
                )
            cats.append(str(crec["name"]))
        codes = class_codes(cats, class_map, where=f"{where['category']} (scene {name!r})")
        tracks = []
        for cat, code, anns in zip(cats, codes, per_instance.values()):
            parked = LABEL_CODES[unridden[cat]] if cat in unridden else int(code)
            tracks.append(
                [
                    (t, c, sz, q, parked if no_rider else int(code))
                    for t, c, sz, q, no_rider in sorted(anns, key=lambda a: a[0])
                ]
            )
        annotated = bool(t["sample_annotation"])
        chain = f"{where['sample_data']} ({channel} chain of scene {name!r})"
        out.append(NuScenesScene(name, chain, root, sweeps, tracks, annotated, list(per_instance)))
    return out


SOURCE = register_source(
    DrivingSource(
        name="nuscenes",
        reader=read_nuscenes,
        default_version="v1.0-mini",
        help="nuScenes / Lyft Level 5 (JSON tables + .pcd.bin) → evidential grids",
        card=load_card("nuscenes"),
    )
)
"""The ``nuscenes`` record of :data:`~ogm_lightning.data.sources.driving.SOURCES`."""
