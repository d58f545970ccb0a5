"""Registry of synthetic worlds: generators of OGM sequences.

Every world is a function with the signature of :class:`WorldFn`::

    fn(rng, num_frames, *, frame_interval=1.0, grid_size=128, cell_size=1/3, flow=False,
       **params) -> WorldRecording

whose ``grids`` are uint8 ``(num_frames, 7, grid_size, grid_size)`` in the channel order of
:data:`ogm_lightning.channels.CHANNELS`, values ``round(v * 254)``, with the per-frame poses and,
with ``flow``, the true flow and instance grids (:class:`~ogm_lightning.data.worlds.recording.WorldRecording`);
``params`` are the fields of the world's parameter dataclass, whose method ``ego_footprint()``
returns the ego vehicle's ``(length, width)`` in metres, or ``None`` for a world without one (it
goes into the manifest's ``ego`` field). A new world adds its function to :data:`WORLDS` and its
parameter dataclass to :data:`WORLD_PARAMS`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from ogm_lightning.data.worlds.evidential import EvidentialWorldParams, evidential_recording
from ogm_lightning.data.worlds.recording import WorldRecording
from ogm_lightning.data.worlds.toy import ToyWorldParams, toy_recording
from ogm_lightning.errors import unknown_name

__all__ = ["WorldFn", "WorldRecording", "WORLDS", "WORLD_PARAMS", "build_world", "world_params"]


class WorldFn(Protocol):
    """A world generator (see the module docstring)."""

    def __call__(
        self,
        rng: np.random.Generator,
        num_frames: int,
        *,
        frame_interval: float = 1.0,
        grid_size: int = 128,
        cell_size: float = 1 / 3,
        flow: bool = False,
        **params: Any,
    ) -> WorldRecording: ...


WORLDS: dict[str, WorldFn] = {
    "toy": toy_recording,
    "evidential": evidential_recording,
}
"""World name -> generator."""

WORLD_PARAMS: dict[str, type] = {"toy": ToyWorldParams, "evidential": EvidentialWorldParams}
"""World name -> parameter dataclass (its defaults are the world's defaults)."""


def build_world(name: str) -> WorldFn:
    """The generator registered as ``name``; ConfigError listing the valid names otherwise."""
    if name not in WORLDS:
        raise unknown_name("world", name, list(WORLDS))
    return WORLDS[name]


def world_params(name: str) -> dict[str, Any]:
    """Default parameters of world ``name`` as a JSON-ready dict (ranges as lists), e.g. for a
    manifest; passing it back as ``**params`` reproduces the defaults."""
    if name not in WORLD_PARAMS:
        raise unknown_name("world", name, list(WORLD_PARAMS))
    d = dataclasses.asdict(WORLD_PARAMS[name]())
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
