"""The Python entry point of the driving sources (``prepare nuscenes|av2|waymo|kitti``):
:func:`import_driving` reads a registered source (:data:`~ogm_lightning.data.sources.driving.SOURCES`)
and converts its scenes with :func:`~ogm_lightning.data.sources.driving_convert.convert_scenes`."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ogm_lightning.data.sources.driving import driving_source, resolve_class_map
from ogm_lightning.data.sources.driving_convert import convert_scenes

__all__ = ["import_driving"]


def import_driving(
    source: str,
    root: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    version: str | None = None,
    scenes: Sequence[str] | None = None,
    extra_classes: Mapping[str, str] | None = None,
    **options: Any,
) -> Path:
    """Convert a driving data set on disk into an evidential data set with semantics.

    Args:
        source: a registered source (``nuscenes``, ``av2``, ``waymo``, ``kitti``).
        root: the data as downloaded (see each reader's module docstring for the layouts).
        out_dir: new data set directory.
        version: the table folder for nuScenes (``v1.0-mini``, ``v1.0-trainval``, ...); a label
            in the data card for the others (default: the source's).
        scenes: scene / log / segment / drive names to convert (default: all found).
        extra_classes: category → class (vehicle, pedestrian, cyclist, static) added to, or
            overriding, the shipped class map.
        **options: :func:`~ogm_lightning.data.sources.driving_convert.convert_scenes` options
            (``fusion``, ``window_lengths``, ``fractions``, ``seed``, ``ego_footprint``,
            ``workers``, ...).

    Raises:
        ConfigError: an unknown source, a bad class in ``extra_classes``.
        DataError: data that the reader or the conversion refuses (named file and field).
    """
    src = driving_source(source)
    version = version or src.default_version
    class_map = resolve_class_map(src.card, extra_classes)
    found = src.read(Path(root), class_map=class_map, scenes=scenes, version=version)
    return convert_scenes(
        found,
        out_dir,
        source=source,
        card=src.card,
        version=version,
        root=root,
        class_map=class_map,
        **options,
    )
