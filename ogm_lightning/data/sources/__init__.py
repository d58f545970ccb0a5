"""Bring your own data: point-cloud recordings, the field's evidential grid arrays, plain arrays.

Every importer writes through :class:`~ogm_lightning.data.format.DatasetWriter` (atomic; class
counts in the manifest) and raises :class:`~ogm_lightning.errors.DataError` naming the file, the
field / index and what was expected. ``IMPORTERS`` maps a format name to its importer.

Recordings, windows and splits
------------------------------
A *recording* is a run of consecutive frames (one ``.npz`` file of points; one source name of a
grid array). Recordings are cut into non-overlapping windows of ``window_lengths[split]`` frames
(default 10 for train / val / test, 20 for test_long), never across recordings; leftover frames at
the end of a recording are dropped. Whole recordings go to one split: given explicitly by
``split_of`` (recording name → split) or, by default, by ``fractions`` over the recordings in a
seeded random order (``{"train": 0.8, "val": 0.1, "test": 0.1}``; every split with a positive
fraction gets at least one recording when there are enough). Splits that end up without a window
are left out of the data set; ``train`` must have one.

Formats
-------
``points`` (:func:`import_point_clouds`): one ``.npz`` per recording (the file stem is its name),
fused like the driving sources (:func:`convert_scenes`: worker processes, resumable):

* ``points``: ``(N, 2)`` or ``(N, 3)`` float, every LiDAR return of every frame, metres, in the ego
  frame of its own frame (x forward, y left, z up, origin at the LiDAR). With a z column, returns
  outside ``FusionOptions.z_limits`` (default ``(-1.5, 1.2)`` m relative to the LiDAR) are dropped
  as ground or overhang; ``(N, 2)`` points should have the ground removed already.
* ``frame_index``: ``(N,)`` int, the frame of each point, ``0 <= frame_index < T``.
* ``poses``: ``(T, 3)`` float, the ego pose ``(x, y, yaw)`` of each frame in one world frame
  (metres, radians); it defines ``T``.
* ``labels`` (optional): ``(N,)`` class of each point, as names (``vehicle``, ``pedestrian``,
  ``cyclist``, ``static`` and synonyms such as ``car``, ``person``, ``bicycle``, ``sign``,
  ``unlabelled``) or as codes (2 vehicle, 3 pedestrian, 4 cyclist, 5 static, ``<= 0`` unlabelled,
  which counts as static).
* ``label_names`` (optional): ``(K,)`` str; if present, integer ``labels`` index into it (e.g.
  Waymo's ``["unknown", "vehicle", "pedestrian", "sign", "cyclist"]``).

Without ``labels`` in any file the semantic channels are written as zeros and the manifest says
``semantic_available: false``; when only some files have labels, the returns of the others count
as ``static``. Frames need not be stored in order (points are grouped by ``frame_index``); a frame
without points is fused as a scan that saw nothing (only ageing).

``ogm`` (:func:`import_ogm_arrays`): HDF5 / hickle (``.hkl``, ``.h5``, ``.hdf5``, read with h5py) or
``.npz`` files as written by the field's public OGM-prediction code (PredNet-style ``X_<split>.hkl``
with ``sources_<split>.hkl``):

* grids: ``(N, H, W, 2)`` float holding ``[m_occ, m_free]`` per cell (``layout="occ_free"``; use
  ``layout="free_occ"`` for the other order), or ``(N, H, W, 1)`` / ``(N, H, W)`` occupancy
  probabilities; channels-first ``(N, 2 | 1, H, W)`` is also accepted. Dataset key: ``key`` if given,
  else the only 3-/4-D numeric dataset, else the first of ``X``, ``data``, ``data_0``, ``grids``,
  ``masses``, ``occupancy`` (hickle stores a dumped array as ``data`` or ``data_0``).
* recording names: ``(N,)`` strings / bytes / ints, one per frame, from the ``sources_key`` dataset
  of the same file (default ``sources``), or from the sibling file ``sources_<suffix>.<ext>`` of an
  ``X_<suffix>.<ext>`` file (hickle's list of strings: a string dataset, or a group of one dataset
  per item ``data_0``, ``data_1``, …). Without names the whole file is one recording.
* splits: when every file's stem ends in ``train`` / ``val`` / ``test`` / ``test_long`` (``X_train``,
  ``X_val``, …) each file feeds that split; otherwise recordings are assigned as described above.
  HDF5 grids are read in chunks of 64 frames; an ``.npz`` member is loaded whole.

Values must be finite and in ``[0, 1]`` with ``m_occ + m_free <= 1`` (up to 5e-3 of float16
rounding, the dtype the field's code stores). Occupancy is the pignistic
``m_occ + (1 - m_occ - m_free) / 2``; all 7 channels are written with the semantic ones zero and
``semantic_available: false``. Grids are taken as they are (no re-orientation).

``arrays`` (:func:`import_arrays`): a ``.npy`` array ``(N, T, C, H, W)`` or an ``.npz`` whose keys
are split names (each ``(N, T, C, H, W)``) or hold a single array; ``channels`` names the ``C``
channels (a subset of the canonical seven including ``occupancy``). Floats must lie in ``[0, 1]``;
integer arrays need ``scale`` (e.g. 255). Channels are reordered canonically; channels not given
are absent from the manifest; the semantic channels must be all six (one-hot) or none. Without
``split`` a single array is cut into contiguous blocks in array order, or, given a ``seed``,
shuffled into the splits by that seed.

Ego footprint
-------------
Every importer takes ``ego_footprint=(length, width)`` in metres (default
:data:`~ogm_lightning.channels.DEFAULT_EGO_FOOTPRINT_M`, ``None`` for data without an ego vehicle)
and writes it to the manifest's ``ego`` field; ``points`` also paints it into the grids.

Driving sources (``nuscenes``, ``av2``, ``waymo``, ``kitti``) are registered next to their readers
(:class:`DrivingSource` records in :data:`SOURCES`) and converted by :func:`import_driving`; with
``flow=True`` they also write the true flow and instance grids of their box tracks
(:mod:`~ogm_lightning.data.sources.box_flow`).

Layout: :mod:`~ogm_lightning.data.sources.points`, :mod:`~ogm_lightning.data.sources.ogm`,
:mod:`~ogm_lightning.data.sources.arrays`, the driving readers and their shared path
(:mod:`~ogm_lightning.data.sources.driving`, :mod:`~ogm_lightning.data.sources.driving_convert`),
and the shared windows / writing path in ``_common.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

# each reader module registers its source (SOURCES) when imported
from ogm_lightning.data.sources import av2, kitti, nuscenes, waymo  # noqa: F401
from ogm_lightning.data.sources._common import (
    DEFAULT_FRACTIONS,
    DEFAULT_WINDOWS,
    assign_splits,
    write_sequences,
)
from ogm_lightning.data.sources.arrays import import_arrays
from ogm_lightning.data.sources.drive_import import import_driving
from ogm_lightning.data.sources.driving import (
    SOURCES,
    DrivingSource,
    driving_source,
    register_source,
)
from ogm_lightning.data.sources.driving_convert import FusionOptions, convert_scenes
from ogm_lightning.data.sources.ogm import import_ogm_arrays
from ogm_lightning.data.sources.points import import_point_clouds, read_point_cloud_recording

__all__ = [
    "DEFAULT_FRACTIONS",
    "DEFAULT_WINDOWS",
    "IMPORTERS",
    "SOURCES",
    "DrivingSource",
    "FusionOptions",
    "assign_splits",
    "convert_scenes",
    "driving_source",
    "import_arrays",
    "import_driving",
    "import_ogm_arrays",
    "import_point_clouds",
    "read_point_cloud_recording",
    "register_source",
    "write_sequences",
]

IMPORTERS: dict[str, Callable[..., Path]] = {
    "points": import_point_clouds,
    "ogm": import_ogm_arrays,
    "arrays": import_arrays,
    **{name: partial(import_driving, name) for name in SOURCES},
}
"""Format name → importer (``prepare`` subcommands)."""
