"""The true backward flow and instance grids of a driving recording, from its tracked boxes: the
``flow`` / ``instances`` arrays of :mod:`ogm_lightning.data.format`, written by
``convert_scenes(flow=True)`` (``prepare nuscenes|av2|waymo|kitti ... --flow true``).

The convention is the built-in worlds' (the same function,
:func:`~ogm_lightning.data.worlds.evidential.flow.objects_flow`, computes both):

* A box of frame ``t`` is an object with the footprint of its bird's-eye rectangle (length x
  width, its yaw); its pose in the source's fixed frame is the ego pose of its sweep composed with
  the box's ego-frame ``(cx, cy, yaw)`` (planar, as the grids' poses are,
  :func:`~ogm_lightning.data.sources.rigid.se2_of`).
* A cell of frame ``t``'s grid whose centre lies in a box follows the box back to ``t - 1``: its
  centre's position in the box at ``t``, placed in the box of the same track at ``t - 1``, then
  in the grid of frame ``t - 1``; the flow is the difference in cells. Every other cell moves with
  the static world, by the ego's motion alone (:func:`~ogm_lightning.data.format.ego_flow` of the
  two grid poses). The flow is ego-centred, ego motion included; ``flow - ego_flow`` is the
  objects' own motion.
* A track without a box at ``t - 1`` (an object that enters the annotations at ``t``) has no
  motion of its own: its cells get the ego's flow, as every object of a world has in the first
  frame of its recording. The first frame of a recording (and the first after a gap in the
  sweeps, which starts a new recording) has no ``t - 1``: its flow is zero.
* Instance ids ``1, 2, ...`` go to the tracks in the order the scene first shows them, the same in
  every frame and unique within the scene (and so within each of its recordings); ``0`` is no
  box. Where boxes overlap, the later box of the sweep wins the cell.

Every annotated box is an object, whatever its class (a parked bicycle, a sign): it is where the
data say a thing is. Observed and occluded objects follow from ``instances`` and the occupancy
(:func:`~ogm_lightning.data.format.observed_codes`).
"""

from __future__ import annotations

import numpy as np

from ogm_lightning.data.geometry import se2_compose
from ogm_lightning.data.sources.driving import Sweep
from ogm_lightning.data.sources.rigid import se2_of
from ogm_lightning.data.worlds.evidential.flow import objects_flow
from ogm_lightning.errors import DataError

__all__ = ["MAX_TRACKS", "BoxFlow"]

MAX_TRACKS = int(np.iinfo(np.uint16).max)
"""Most tracks of one scene: the ``instances`` array is uint16 and ``0`` is no object."""


class BoxFlow:
    """The flow and instance grids of one scene's frames, fed one frame at a time, in order.

    Args:
        grid_size: cells per side of the square grid.
        cell_size: metres per cell.
        where: the scene, for messages.
    """

    def __init__(self, grid_size: int, cell_size: float, *, where: str) -> None:
        self.grid_size, self.cell_size, self.where = int(grid_size), float(cell_size), where
        self.ids: dict[str, int] = {}
        self._previous: tuple[np.ndarray, dict[str, np.ndarray]] | None = None

    def start_recording(self) -> None:
        """The next frame opens a recording (no ``t - 1``: zero flow); the ids go on."""
        self._previous = None

    def __call__(self, sweep: Sweep, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flow and instances of the next frame.

        Args:
            sweep: the frame's sweep, with ``boxes (M, 7)`` and ``tracks (M,)``.
            pose: ``(3,)`` pose of the frame's grid in the fixed frame (the format's ``poses``).

        Returns:
            ``flow (2, N, N)`` float32 ``(flow_x, flow_y)`` in cells and ``instances (N, N)``
            uint16 (module docstring).

        Raises:
            DataError: boxes without track ids, a track twice in one sweep, more than
                :data:`MAX_TRACKS` tracks in the scene.
        """
        boxes = np.asarray(sweep.boxes, dtype=np.float64).reshape(-1, 7)
        if sweep.tracks is None:
            raise DataError(
                f"{sweep.where}: the boxes carry no track ids; the flow needs box tracks "
                "(sources nuscenes, av2, waymo, kitti with annotations)"
            )
        tracks = [str(k) for k in np.asarray(sweep.tracks).reshape(-1)]
        if len(tracks) != len(boxes):
            raise DataError(f"{sweep.where}: {len(tracks)} track ids for {len(boxes)} boxes")
        if len(set(tracks)) != len(tracks):
            dup = sorted({k for k in tracks if tracks.count(k) > 1})
            raise DataError(
                f"{sweep.where}: track ids {dup[:3]} appear twice in one sweep; a track has at "
                "most one box per sweep"
            )
        for key in tracks:
            if key not in self.ids:
                if len(self.ids) == MAX_TRACKS:
                    raise DataError(
                        f"{self.where}: more than {MAX_TRACKS} tracks in one scene (the "
                        "instances array is uint16)"
                    )
                self.ids[key] = len(self.ids) + 1
        now = se2_compose(se2_of(sweep.ego_pose), boxes[:, [0, 1, 6]]).reshape(-1, 3)
        grid = np.asarray(pose, dtype=np.float64)
        grid_prev, before = (grid, {}) if self._previous is None else self._previous
        objects = [
            (before.get(key, now[i]), now[i], float(boxes[i, 3]), float(boxes[i, 4]), False)
            for i, key in enumerate(tracks)
        ]
        flow, index = objects_flow(
            grid_prev, grid, objects, grid_size=self.grid_size, cell_size=self.cell_size
        )
        lut = np.array([0, *(self.ids[k] for k in tracks)], dtype=np.uint16)
        self._previous = (grid, {key: now[i] for i, key in enumerate(tracks)})
        return flow, lut[index]
