"""Data-model conventions: the canonical channel order of a sample, the storage convention on
disk, the occupancy categories and the default ego footprint.

A sample is ``(T, C, H, W)`` with the channels below; values are floats in [0, 1] once loaded.
On disk the values are ``uint8`` holding ``round(value * STORAGE_SCALE)``; ``STORAGE_SCALE = 254``
makes 0, 0.5 (unknown) and 1 exactly representable.
"""

from __future__ import annotations

from collections.abc import Iterable

CHANNELS: tuple[str, ...] = (
    "occupancy",
    "free",
    "vehicle",
    "pedestrian",
    "cyclist",
    "static",
    "unknown",
)
"""All seven channels in their canonical order (index = position)."""

SEMANTIC_CLASSES: tuple[str, ...] = CHANNELS[1:]
"""The six one-hot semantic classes."""

DYNAMIC_CLASSES: tuple[str, ...] = ("vehicle", "pedestrian", "cyclist")
"""The road users, in the canonical order: the semantic channels whose connected components are
the ground-truth objects of the object metrics, and the evaluation-only channels a data module
serves by default."""

OCCUPIED_CLASSES: tuple[str, ...] = (*DYNAMIC_CLASSES, "static")
"""The semantic classes of an occupied cell (the occupancy prior shares ``P(occupied)`` among
them)."""

OCCUPANCY = "occupancy"
STORAGE_SCALE = 254
STORAGE_DTYPE = "uint8"

OCCUPANCY_THRESHOLDS: tuple[float, float] = (1.0 / 3.0, 2.0 / 3.0)
"""Occupancy categories of the study: free ``p < 1/3``, unknown ``1/3 <= p < 2/3``, occupied
``p >= 2/3``. The one definition that data statistics, validation and metrics all read."""

DEFAULT_EGO_FOOTPRINT_M: tuple[float, float] = (4.6, 1.9)
"""Ego vehicle ``(length, width)`` in metres, used when a data source does not state its own;
worlds and importers write the footprint they used into the manifest."""

CHANNEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}


def channel_indices(
    names: list[str] | tuple[str, ...], *, available: tuple[str, ...] = CHANNELS
) -> list[int]:
    """Indices of ``names`` in ``available``; raises :class:`~ogm_lightning.errors.ConfigError` naming
    the unknown channel and listing the valid ones."""
    from ogm_lightning.errors import ConfigError

    out = []
    for n in names:
        if n not in available:
            raise ConfigError(f"unknown channel {n!r}; valid channels: {', '.join(available)}")
        out.append(available.index(n))
    return out


def persistence_index(frames: Iterable[int], context: int) -> list[int]:
    """The observed frame Persistence shows for each frame index in ``frames``: the most recent
    one before it that lies in the context, ``min(f − 1, context − 1)``.

    A sequence's frames are ``0 … T − 1`` with the first ``context`` observed, so predicted frame
    ``t`` inside the context repeats frame ``t − 1`` and every future frame repeats frame
    ``context − 1``. Pure Python (no torch here): index a ``(B, T, ...)`` tensor or array with
    the result along dimension 1. The one definition of Persistence's frames, read by the
    baseline (:mod:`ogm_lightning.evaluation.baselines`), the change-weighted losses and the
    Persistence model.

    Raises:
        ValueError: ``context < 1`` or a frame index ``< 1`` (frame 0 has no earlier frame).
    """
    if context < 1:
        raise ValueError(f"persistence_index: context must be >= 1, got {context}")
    out = []
    for f in frames:
        if f < 1:
            raise ValueError(f"persistence_index: frame {f} has no earlier frame to repeat")
        out.append(min(f - 1, context - 1))
    return out
