"""What a world simulation returns: the stored grids of a recording and its per-frame arrays."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class WorldRecording(NamedTuple):
    """One simulated recording of ``T`` frames on an ``N × N`` grid.

    Attributes:
        grids: ``(T, 7, N, N)`` uint8 stored channels (:data:`~ogm_lightning.channels.CHANNELS`).
        poses: ``(T, 3)`` float64 pose ``(x, y, yaw)`` of each frame's grid in the recording's
            fixed frame (metres, radians in ``[-pi, pi)``), the ``poses`` array of
            :mod:`ogm_lightning.data.format`.
        flow: ``(T, 2, N, N)`` float32 true backward flow ``(flow_x, flow_y)`` in cells, ego
            motion included (the format's ``flow``), or ``None`` when not asked for.
        instances: ``(T, N, N)`` uint16 object ids (``0``: none; the format's ``instances``), or
            ``None`` when not asked for (it comes with ``flow``).
    """

    grids: np.ndarray
    poses: np.ndarray
    flow: np.ndarray | None = None
    instances: np.ndarray | None = None
