"""One recording of the evidential world: sample a scene, scan it with the LiDAR, fuse the scans;
with the ego poses and, on request, the true flow and instance grids."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ogm_lightning.channels import CHANNELS
from ogm_lightning.data.dempster_shafer import EvidentialFuser, to_storage
from ogm_lightning.data.geometry import wrap_angle
from ogm_lightning.data.worlds.evidential.flow import objects_flow
from ogm_lightning.data.worlds.evidential.params import EvidentialWorldParams
from ogm_lightning.data.worlds.evidential.scene import EvidentialScene, sample_scene
from ogm_lightning.data.worlds.lidar import Lidar2D, LidarConfig
from ogm_lightning.data.worlds.recording import WorldRecording
from ogm_lightning.errors import ConfigError


def generate_evidential_sequence(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 0.1,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    **params: Any,
) -> np.ndarray:
    """The grids of :func:`evidential_recording` (same arguments, same bytes): ``(T, 7, N, N)``
    uint8."""
    return evidential_recording(
        rng,
        num_frames,
        frame_interval=frame_interval,
        grid_size=grid_size,
        cell_size=cell_size,
        **params,
    ).grids


def evidential_recording(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 0.1,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    flow: bool = False,
    **params: Any,
) -> WorldRecording:
    """One recording of the evidential traffic world (see the module docstring).

    Args:
        rng: the only source of randomness (same generator state → same bytes).
        num_frames: frames ``T`` emitted (after ``warmup_frames`` fused but not emitted).
        frame_interval: seconds between frames (0.1 s: 10 Hz).
        grid_size: grid side ``N`` in cells (ego-centred, see :mod:`ogm_lightning.data.geometry`).
        cell_size: metres per cell.
        flow: also compute the true flow and instance grids (:func:`scene_flow`); the grids
            and poses do not depend on it (no random draw is added).
        **params: overrides of :class:`EvidentialWorldParams` fields.

    Returns:
        A :class:`~ogm_lightning.data.worlds.recording.WorldRecording`: ``grids (T, 7, N, N)``
        uint8 in the channel order of :data:`~ogm_lightning.channels.CHANNELS` (channel 0 is
        ``round(P(O) * 254)``, channels 1–6 one-hot 254 / 0); ``poses (T, 3)``, the ego pose
        in the street's frame (the grid is centred on it); with ``flow``, ``flow (T, 2, N, N)``
        and ``instances (T, N, N)``.

    Raises:
        ConfigError: unknown or invalid parameter, or non-positive sizes.
    """
    if int(num_frames) < 1 or frame_interval <= 0 or cell_size <= 0 or int(grid_size) < 1:
        raise ConfigError(
            "evidential world: need num_frames >= 1, frame_interval > 0, cell_size > 0, grid_size >= 1; "
            f"got {num_frames}, {frame_interval}, {cell_size}, {grid_size}"
        )
    valid = [f.name for f in dataclasses.fields(EvidentialWorldParams)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown evidential world parameter(s) {', '.join(unknown)}; valid: {', '.join(valid)}"
        )
    p = EvidentialWorldParams(**params)
    n = int(grid_size)
    steps = int(num_frames) + p.warmup_frames
    t = (np.arange(steps) - p.warmup_frames) * float(frame_interval)
    scene = sample_scene(rng, t, p)
    lidar = Lidar2D(
        LidarConfig(p.angular_resolution_deg, p.max_range, p.range_noise_std, p.dropout)
    )
    fuser = EvidentialFuser(
        grid_size=n,
        cell_size=cell_size,
        discount_factor=p.discount_factor,
        occupied_mass=p.occupied_mass,
        free_mass=p.free_mass,
        max_range=p.max_range,
        resample=p.resample,  # type: ignore[arg-type]
        ego_footprint=p.ego_footprint(),
    )
    out = np.empty((int(num_frames), len(CHANNELS), n, n), dtype=np.uint8)
    for k in range(steps):
        ret = lidar.scan(scene.shapes_at(k), scene.ego[k], rng)
        scan = ret.to_scan()
        fuser.update(scan.points, scan.labels, pose=scene.ego[k], no_hit_angles=scan.no_hit_angles)
        if k >= p.warmup_frames:
            out[k - p.warmup_frames] = to_storage(fuser.channels())
    emitted = range(p.warmup_frames, steps)
    poses = scene.ego[p.warmup_frames :].astype(np.float64).copy()
    poses[:, 2] = wrap_angle(poses[:, 2])
    if not flow:
        return WorldRecording(out, poses)
    pairs = [scene_flow(scene, max(k - 1, 0), k, grid_size=n, cell_size=cell_size) for k in emitted]
    return WorldRecording(
        out, poses, np.stack([f for f, _ in pairs]), np.stack([i for _, i in pairs])
    )


def scene_flow(
    scene: EvidentialScene, previous: int, step: int, *, grid_size: int, cell_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Flow ``(2, N, N)`` float32 and instances ``(N, N)`` uint16 of time step ``step`` since
    ``previous`` (:func:`~ogm_lightning.data.worlds.evidential.flow.objects_flow`; ``previous
    == step`` gives the ego's and objects' zero motion). Objects: the parked vehicles (ids
    ``1..P``), then the moving agents (``P + 1..``), the same ids in every step."""
    objects = [(q[:3], q[:3], float(q[3]), float(q[4]), False) for q in scene.parked]
    for a in range(len(scene.poses)):
        length, width = (float(v) for v in scene.sizes[a])
        objects.append(
            (scene.poses[a, previous], scene.poses[a, step], length, width, bool(scene.is_disc[a]))
        )
    return objects_flow(
        scene.ego[previous], scene.ego[step], objects, grid_size=grid_size, cell_size=cell_size
    )
