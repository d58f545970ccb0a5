"""Drawing a toy-world scene into the 7 channels, and one whole sequence (:func:`generate_toy_sequence`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ogm_lightning.channels import CHANNEL_INDEX, CHANNELS, STORAGE_DTYPE, STORAGE_SCALE
from ogm_lightning.data.worlds.raster import disc_mask, rect_mask, rect_masks
from ogm_lightning.data.worlds.recording import WorldRecording
from ogm_lightning.data.worlds.toy.params import ToyWorldParams
from ogm_lightning.data.worlds.toy.scene import ToyScene, sample_toy_scene, walker_positions
from ogm_lightning.errors import ConfigError


def render_toy_scene(scene: ToyScene, positions: np.ndarray) -> np.ndarray:
    """Draw the scene with the walker at ``positions`` (``(T, 2)``, horizontal frame).

    Returns:
        ``(T, 7, N, N)`` uint8 in the channel order of :data:`ogm_lightning.channels.CHANNELS`:
        occupancy in {0, 254}; exactly one of the six semantic channels is 254 per cell
        (free, vehicle, pedestrian or static; cyclist and unknown are all zero).
    """
    n = scene.grid_size
    shape = (n, n)
    t = len(positions)
    veh, ped, disc = scene.vehicles, scene.static_pedestrians, scene.street_objects
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if scene.vertical:
        # Swap the coordinates of the shapes rather than transposing the rendered stack:
        # drawing stays contiguous and costs nothing extra.
        veh, ped = veh[:, [1, 0, 3, 2]], ped[:, [1, 0, 3, 2]]
        disc, pos = disc[:, [1, 0, 2]], pos[:, ::-1]
    vehicle = rect_mask(shape, veh)
    pedestrian = rect_mask(shape, ped) & ~vehicle
    static = np.zeros(shape, dtype=bool)
    if len(disc):
        disc_mask(shape, disc[:, :2], disc[:, 2], out=static)
    static &= ~(vehicle | pedestrian)

    s = scene.walker_size
    bodies = np.concatenate([pos - s / 2, np.full((t, 2), float(s))], axis=1)
    walker = rect_masks(shape, bodies)  # (T, N, N)

    ped_t = (pedestrian | walker) & ~vehicle  # priority vehicle > pedestrian > static
    static_t = static & ~ped_t
    occ_t = vehicle | ped_t | static_t

    out = np.zeros((t, len(CHANNELS), n, n), dtype=STORAGE_DTYPE)
    scale = np.uint8(STORAGE_SCALE)
    out[:, CHANNEL_INDEX["occupancy"]] = occ_t * scale
    out[:, CHANNEL_INDEX["free"]] = ~occ_t * scale
    out[:, CHANNEL_INDEX["vehicle"]] = vehicle * scale
    out[:, CHANNEL_INDEX["pedestrian"]] = ped_t * scale
    out[:, CHANNEL_INDEX["static"]] = static_t * scale
    return out


def generate_toy_sequence(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 1.0,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    **params: object,
) -> np.ndarray:
    """The grids of :func:`toy_recording` (same arguments, same bytes): ``(T, 7, N, N)`` uint8,
    see :func:`render_toy_scene`."""
    return toy_recording(
        rng,
        num_frames,
        frame_interval=frame_interval,
        grid_size=grid_size,
        cell_size=cell_size,
        **params,
    ).grids


def toy_flow(scene: ToyScene, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True backward flow and instances of the toy world with the walker at ``positions``
    (``(T, 2)``, horizontal frame, as for :func:`render_toy_scene`).

    Objects are the parked vehicles (ids ``1..V``), the static pedestrians (``V + 1..V + P``)
    and the walker (``V + P + 1``), painted with the renderer's priority (vehicle over
    pedestrian). The grid does not move, so only the walker's cells have a flow: its
    displacement since the previous frame (zero in frame 0).

    Returns:
        ``flow (T, 2, N, N)`` float32 ``(flow_x, flow_y)`` in cells (the format's convention);
        ``instances (T, N, N)`` uint16.
    """
    n = scene.grid_size
    shape = (n, n)
    t = len(positions)
    veh, ped = scene.vehicles, scene.static_pedestrians
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if scene.vertical:
        veh, ped, pos = veh[:, [1, 0, 3, 2]], ped[:, [1, 0, 3, 2]], pos[:, ::-1]
    static_ids = np.zeros(shape, np.uint16)
    for i, m in enumerate(rect_masks(shape, ped)):
        static_ids[m] = len(veh) + i + 1
    vehicle_ids = np.zeros(shape, np.uint16)
    for i, m in enumerate(rect_masks(shape, veh)):
        vehicle_ids[m] = i + 1
    s = scene.walker_size
    walker = rect_masks(shape, np.concatenate([pos - s / 2, np.full((t, 2), float(s))], axis=1))
    instances = np.broadcast_to(static_ids, (t, n, n)).copy()
    instances[walker] = len(veh) + len(ped) + 1
    instances = np.where(vehicle_ids > 0, vehicle_ids, instances)
    step = np.diff(pos, axis=0, prepend=pos[:1])  # (T, 2) (d_row, d_col)
    on = walker & (vehicle_ids == 0)
    flow = np.zeros((t, 2, n, n), np.float32)
    flow[:, 0] = np.where(on, step[:, 1, None, None], 0.0)
    flow[:, 1] = np.where(on, step[:, 0, None, None], 0.0)
    return flow, instances.astype(np.uint16)


def toy_recording(
    rng: np.random.Generator,
    num_frames: int,
    *,
    frame_interval: float = 1.0,
    grid_size: int = 128,
    cell_size: float = 1 / 3,
    flow: bool = False,
    **params: object,
) -> WorldRecording:
    """One recording of the parked-car world.

    Args:
        rng: the only source of randomness (same generator state -> same bytes).
        num_frames: frames ``T`` (the study: 30 frames at 1 s).
        frame_interval: seconds between frames.
        grid_size: grid side ``N`` in cells.
        cell_size: metres per cell (converts the walking speed to cells per frame).
        flow: also return the true flow and instance grids (:func:`toy_flow`); the grids do
            not depend on it.
        **params: overrides of :class:`ToyWorldParams` fields.

    Returns:
        A :class:`~ogm_lightning.data.worlds.recording.WorldRecording`: ``grids (T, 7, N, N)``
        uint8 (:func:`render_toy_scene`); ``poses (T, 3)`` all zero (the grid is the world's
        fixed frame, there is no ego); with ``flow``, ``flow`` and ``instances``.

    Raises:
        ConfigError: unknown or invalid parameter, non-positive sizes, or a grid too small.
    """
    if int(num_frames) < 1 or frame_interval <= 0 or cell_size <= 0 or int(grid_size) < 1:
        raise ConfigError(
            "toy world: need num_frames >= 1, frame_interval > 0, cell_size > 0, grid_size >= 1; "
            f"got {num_frames}, {frame_interval}, {cell_size}, {grid_size}"
        )
    valid = [f.name for f in dataclasses.fields(ToyWorldParams)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown toy world parameter(s) {', '.join(unknown)}; valid: {', '.join(valid)}"
        )
    p = ToyWorldParams(**params)  # type: ignore[arg-type]
    scene = sample_toy_scene(rng, grid_size=int(grid_size), params=p)
    pos = walker_positions(
        scene, int(num_frames), frame_interval=frame_interval, cell_size=cell_size
    )
    grids = render_toy_scene(scene, pos)
    poses = np.zeros((int(num_frames), 3))
    if not flow:
        return WorldRecording(grids, poses)
    return WorldRecording(grids, poses, *toy_flow(scene, pos))
