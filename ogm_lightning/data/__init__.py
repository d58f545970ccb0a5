"""Data: world simulations, on-disk format, validation and the DataModule.

The DataModule (which imports Lightning) is loaded lazily, so that generation worker processes
that only need the worlds start quickly.
"""

from __future__ import annotations

from typing import Any

from ogm_lightning.data.format import SPLITS, Manifest, load_manifest, open_split
from ogm_lightning.data.generate import SyntheticConfig, generate_dataset
from ogm_lightning.data.validate import validate_dataset
from ogm_lightning.data.writer import DatasetWriter

_LAZY = {"OGMDataModule", "OGMSequenceDataset", "default_cache_dir"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from ogm_lightning.data import datamodule

        return getattr(datamodule, name)
    raise AttributeError(f"module 'ogm_lightning.data' has no attribute {name!r}")


__all__ = [
    "SPLITS",
    "DatasetWriter",
    "Manifest",
    "OGMDataModule",
    "OGMSequenceDataset",
    "SyntheticConfig",
    "default_cache_dir",
    "generate_dataset",
    "load_manifest",
    "open_split",
    "validate_dataset",
]
