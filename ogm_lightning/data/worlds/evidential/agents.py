"""The accumulator of candidate agents of the evidential world (in collision priority order)."""

from __future__ import annotations

import numpy as np


class Agents:
    """Accumulates candidate agents in priority order."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.poses: list[np.ndarray] = []
        self.sizes: list[tuple[float, float]] = []
        self.is_disc: list[bool] = []
        self.labels: list[int] = []

    def add(
        self, poses: np.ndarray, length: float, width: float, label: int, disc: bool = False
    ) -> None:
        self.poses.append(np.asarray(poses, dtype=np.float64).reshape(self.steps, 3))
        self.sizes.append((length, width))
        self.is_disc.append(disc)
        self.labels.append(label)
