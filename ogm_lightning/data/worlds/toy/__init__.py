"""The study's synthetic "parked cars" world: a pedestrian crossing a road between parked vehicles.

Thesis section 4.1.4: 128x128 binary OGM sequences of a straight road (horizontal or vertical)
with a random number of parked vehicles (~40x25 cells) in its centre, static pedestrians (~4x4
cells) standing along the outer lines of the vehicles, and one dynamic pedestrian who starts
on one outer sidewalk and crosses between the vehicles to the other side along an RRT* path.

Layout across the road (drawn for a horizontal road, transposed for a vertical one), from the
centre line outward on each side::

    vehicle rows | static_offset | static pedestrians (curb strip) | ... | outer sidewalk lane

The dynamic pedestrian walks on the outer sidewalk lane, which lies beyond the curb strip, so
walking on along it after the crossing can never run into a static pedestrian. Every row of
vehicles leaves one common gap (the "crossing gap") so a crossing always exists; the other
gaps are random and may or may not be wide enough.

Choices where the study is silent:

* ``static`` channel: empty by default (the study's scenes hold nothing but vehicles and
  pedestrians, and parked cars are still the vehicle class). ``street_objects > 0`` adds small
  round objects (posts, bins) on the curb strip that fill the ``static`` channel.
* after arrival the pedestrian walks on along the outer sidewalk, away from where it came from,
  at the same speed (``after_arrival="walk_on"``, default; it may leave the grid), or stands
  still at the goal (``"stay"``). Walking on keeps every 10-frame window of a 30-frame
  sequence dynamic.
* sizes are in cells as in the study (so they do not change with ``cell_size``); only the
  walking speed is physical (m/s, converted with ``cell_size`` and ``frame_interval``).

Layout: ``params.py`` (:class:`ToyWorldParams`), ``scene.py`` (sampling a scene and the walker's
positions), ``render.py`` (drawing the channels, the true flow, :func:`toy_recording`).
"""

from __future__ import annotations

from ogm_lightning.data.worlds.toy.params import ToyWorldParams
from ogm_lightning.data.worlds.toy.render import (
    generate_toy_sequence,
    render_toy_scene,
    toy_flow,
    toy_recording,
)
from ogm_lightning.data.worlds.toy.scene import ToyScene, sample_toy_scene, walker_positions

__all__ = [
    "ToyWorldParams",
    "ToyScene",
    "sample_toy_scene",
    "render_toy_scene",
    "walker_positions",
    "generate_toy_sequence",
    "toy_recording",
    "toy_flow",
]
