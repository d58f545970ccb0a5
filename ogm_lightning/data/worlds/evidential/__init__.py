"""The evidential traffic world: an ego vehicle on a street, a simulated 2-D LiDAR, and
Dempster–Shafer grids with semantic channels, like the study's Waymo-derived data.

Scene (world frame: the street runs along ``+x``, its centre line is ``y = 0``, right-hand traffic)
----------------------------------------------------------------------------------------------------
From the centre line outward on each side: 1–2 driving lanes, an optional parking lane with parked
vehicles, a sidewalk with poles and trees on its curb side, and building fronts (with gaps, fences
and an occasional side street). The ego drives in an eastbound lane (``-y`` side) at a varying speed,
sometimes changing lanes. Other vehicles drive in both directions at their own speeds: platoons per
lane, vehicles following the ego in its lane, vehicles overtaking the ego through the other lane and
vehicles turning off into a side street. Pedestrians walk along the sidewalks (some stand) and a few
cross the street on RRT* paths around parked cars (as in the toy world); cyclists ride at the road
edge. Every object carries its class; agents that would collide are removed from the whole sequence
(the ego wins, then parked cars, pedestrians, cyclists, moving vehicles in order of creation), so
objects never overlap and never pop in or out.

Sensing and fusion
------------------
Per frame a 360° LiDAR on the ego (:class:`~ogm_lightning.data.worlds.lidar.Lidar2D`) is cast against every
shape; the returns are fused by :class:`~ogm_lightning.data.dempster_shafer.EvidentialFuser` (discount,
Dempster's rule, pignistic occupancy, semantic decision rule, ego footprint painted ``vehicle``).
``warmup_frames`` scans are fused before the first emitted frame so that frame already shows the
accumulated evidence of a short history instead of a single scan.

Class frequencies follow the spirit of the study's Table 5.1 (Waymo): free space and unknown cover
most cells, vehicles and static objects a few percent, pedestrians and cyclists are rare
(pedestrians appear in roughly half of the sequences, cyclists in a fifth; cyclists are about three
times as frequent as in Waymo so that a 50-sequence data set reliably contains the class).

Layout
------
``params.py`` (:class:`EvidentialWorldParams`), ``street.py`` (lanes, ego, side streets, parked
cars, buildings, poles), ``people.py`` (pedestrians, crossing pedestrians, cyclists),
``traffic.py`` (followers, overtaker, turning vehicles, platoons), ``collisions.py``,
``scene.py`` (:func:`sample_scene`: the samplers in order, then the collision rule) and
``world.py`` (:func:`evidential_recording`: LiDAR + fusion, poses, flow) and ``flow.py`` (the
true flow and instance grids).
"""

from __future__ import annotations

from ogm_lightning.data.worlds.evidential.collisions import _collides
from ogm_lightning.data.worlds.evidential.params import EvidentialWorldParams
from ogm_lightning.data.worlds.evidential.scene import EvidentialScene, sample_scene
from ogm_lightning.data.worlds.evidential.world import (
    evidential_recording,
    generate_evidential_sequence,
    scene_flow,
)

__all__ = [
    "EvidentialWorldParams",
    "EvidentialScene",
    "sample_scene",
    "generate_evidential_sequence",
    "evidential_recording",
    "scene_flow",
    "_collides",
]
