"""``points`` importer: LiDAR point-cloud recordings (``.npz``) fused into evidential grids.

Each recording is a :class:`~ogm_lightning.data.sources.driving.DrivingScene`
(:class:`PointCloudRecording`) converted by the resumable, parallel
:func:`~ogm_lightning.data.sources.driving_convert.convert_scenes` that every LiDAR source goes
through. File format: see :mod:`ogm_lightning.data.sources`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ogm_lightning.channels import DEFAULT_EGO_FOOTPRINT_M
from ogm_lightning.data.dempster_shafer import STATIC, label_codes
from ogm_lightning.data.sources._common import expand_sources, open_npz
from ogm_lightning.data.sources.driving import DrivingScene, Sweep
from ogm_lightning.data.sources.driving_convert import (
    DEFAULT_FUSION,
    FusionOptions,
    convert_scenes,
)
from ogm_lightning.errors import DataError

__all__ = [
    "POINTS_CARD",
    "POINTS_Z_LIMITS",
    "PointCloudRecording",
    "import_point_clouds",
    "read_point_cloud_recording",
    "read_point_cloud_recordings",
]

POINTS_Z_LIMITS: tuple[float, float] = (-1.5, 1.2)
"""Default ground / overhang limits of ``(N, 3)`` points, metres relative to the LiDAR (the ego
origin of the ``points`` format): keeps returns from about 0.3 m to 3 m above the road for a roof
LiDAR at 1.8 m, as the driving sources do (:mod:`ogm_lightning.data.sources.driving`)."""

POINTS_CARD: dict[str, Any] = {
    "source": "points",
    "title": "LiDAR point-cloud recordings (.npz, one per recording)",
    "licence": "the recordings' own terms apply to every data set converted from them",
    "ego_vehicle": {"length_m": DEFAULT_EGO_FOOTPRINT_M[0], "width_m": DEFAULT_EGO_FOOTPRINT_M[1]},
    "z_limits_m": list(POINTS_Z_LIMITS),
    "class_map": {},
}
"""The data card of the ``points`` format: the default ego vehicle
(:data:`~ogm_lightning.channels.DEFAULT_EGO_FOOTPRINT_M`) and :data:`POINTS_Z_LIMITS`."""


def _check_poses(path: Path, poses: np.ndarray) -> np.ndarray:
    """``poses`` ``(T, 3)`` float64, checked."""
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
    return poses


def _read(
    path: Path,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray] | None]:
    """Poses ``(T, 3)``, per-frame returns ``(N_t, 2 | 3)`` (z kept) and per-frame label codes."""
    with open_npz(path) as z:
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
    pts = pts.astype(np.float64)
    bad = ~np.isfinite(pts[:, :2]).all(axis=1)
    if bad.any():
        raise DataError(f"{path}: 'points'[{int(np.flatnonzero(bad)[0])}] is NaN or Inf")
    poses = _check_poses(path, poses)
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


def read_point_cloud_recording(
    path: str | os.PathLike,
    *,
    z_limits: tuple[float, float] | None = POINTS_Z_LIMITS,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray] | None]:
    """Read and check one ``points`` recording (format in the module docstring).

    When ``points`` has a z column, returns with ``z`` outside ``z_limits`` (metres relative to the
    LiDAR: ground below, overhanging returns above) are dropped; ``None`` keeps every return.

    Returns:
        ``poses`` ``(T, 3)``, per-frame points ``(N_t, 2)`` and per-frame label codes ``(N_t,)``
        (``None`` when the file has no labels).

    Raises:
        DataError: missing key, wrong shape / dtype, NaN / Inf, frame index out of range, unknown
            label.
    """
    poses, frames, codes = _read(Path(path))
    out, out_codes = [], None if codes is None else []
    for k, f in enumerate(frames):
        keep = np.ones(len(f), bool)
        if f.shape[1] == 3 and z_limits is not None:
            keep = (f[:, 2] >= z_limits[0]) & (f[:, 2] <= z_limits[1])
        out.append(f[keep, :2])
        if out_codes is not None and codes is not None:
            out_codes.append(codes[k][keep])
    return poses, out, out_codes


class PointCloudRecording(DrivingScene):
    """One ``points`` recording (``.npz``) as a scene: frames ``frame_interval`` seconds apart,
    the LiDAR at the ego origin, returns labelled by the file's ``labels`` (``static`` when an
    annotated set holds a file without them)."""

    def __init__(self, path: Path, frames: int, frame_interval: float, annotated: bool) -> None:
        self.path = path
        self.name = path.stem
        self.where = str(path)
        self.annotated = annotated
        self.frames = frames
        self.frame_interval = frame_interval

    def times(self) -> np.ndarray:
        return np.arange(self.frames) * self.frame_interval

    def sweeps(self, indices: Sequence[int]) -> Iterator[Sweep]:
        poses, frames, codes = _read(self.path)
        for k in indices:
            x, y, yaw = poses[k]
            c, s = np.cos(yaw), np.sin(yaw)
            ego = np.eye(4)
            ego[:2, :2] = [[c, -s], [s, c]]
            ego[:2, 3] = x, y
            if codes is not None:
                frame_codes = codes[k]
            elif self.annotated:
                frame_codes = np.full(len(frames[k]), STATIC, np.int8)
            else:
                frame_codes = None
            yield Sweep(
                points=frames[k],
                sensor=np.zeros(3),
                ego_pose=ego,
                where=f"{self.where}: frame {k}",
                codes=frame_codes,
            )


def read_point_cloud_recordings(
    sources: str | os.PathLike | Iterable[str | os.PathLike], *, frame_interval: float
) -> list[PointCloudRecording]:
    """The recordings in ``sources`` (``.npz`` files and / or directories of them), checked for
    names and poses; the returns are read when a recording's sweeps are."""
    paths = expand_sources(sources, (".npz",))
    names = [p.stem for p in paths]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"recording names (file stems) must be unique; repeated: {dup}")
    counts: dict[Path, int] = {}
    labelled = False
    for p in paths:
        with open_npz(p) as z:
            if "poses" not in z.files:
                raise DataError(
                    f"{p}: missing array 'poses' (T, 3) float = ego (x, y, yaw) per frame"
                )
            counts[p] = len(_check_poses(p, z["poses"]))
            labelled |= "labels" in z.files
    return [PointCloudRecording(p, counts[p], frame_interval, labelled) for p in paths]


def import_point_clouds(
    sources: Sequence[str | os.PathLike] | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    fusion: FusionOptions = DEFAULT_FUSION,
    split_of: Mapping[str, str] | None = None,
    **options: Any,
) -> Path:
    """Fuse LiDAR point-cloud recordings (.npz) into an evidential 7-channel data set.

    The format is in :mod:`ogm_lightning.data.sources`. Each recording is fused frame by frame with :class:`~ogm_lightning.data.dempster_shafer.EvidentialFuser`
    (rays from the ego origin to every point mark free space, the point's cell is occupied; the
    previous grid is carried by the ego poses, discounted and combined by Dempster's rule) and cut
    into windows, in worker processes and resumably (:func:`convert_scenes`). Without ``labels``
    in any file the semantic channels are zeros (``semantic_available: false``).

    Args:
        sources: ``.npz`` files and / or directories of them; a file's stem names its recording.
        out_dir: new data set directory.
        fusion: frame rate, grid and fusion settings; ``z_limits`` filter ``(N, 3)`` points
            (default :data:`POINTS_Z_LIMITS`), ``(N, 2)`` points are kept whole.
        split_of: recording name (file stem) → split (default: by ``fractions``).
        **options: the other :func:`convert_scenes` options: ``fractions``, ``seed``,
            ``window_lengths``, ``skip_frames``, ``ego_footprint`` (default
            :data:`~ogm_lightning.channels.DEFAULT_EGO_FOOTPRINT_M`), ``workers``, ``progress``,
            ``overwrite``.

    Returns:
        ``Path(out_dir)``.
    """
    scenes = read_point_cloud_recordings(sources, frame_interval=fusion.frame_interval)
    return convert_scenes(
        scenes,
        out_dir,
        source="points",
        card=POINTS_CARD,
        version=None,
        root=[s.path for s in scenes],
        class_map={},
        split_of=split_of,
        fusion=fusion,
        **options,
    )
