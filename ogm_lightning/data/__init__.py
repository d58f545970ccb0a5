"""Data: world simulations, on-disk format, validation and the DataModule.

The DataModule (which imports Lightning) is loaded lazily, so that generation worker processes
that only need the worlds start quickly.
"""

from __future__ import annotations

from typing import Any

from ogm_lightning.data.format import (
    OPTIONAL_ARRAYS,
    SPLITS,
    Manifest,
    ego_flow,
    load_manifest,
    observed_codes,
    open_array,
    open_split,
)
from ogm_lightning.data.generate import SyntheticConfig, generate_dataset
from ogm_lightning.data.validate import validate_dataset
from ogm_lightning.data.writer import DatasetWriter

_LAZY = {
    "OGMDataModule",
    "OGMSequenceDataset",
    "SequenceBatch",
    "collate_sequences",
    "default_cache_dir",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from ogm_lightning.data import datamodule

        return getattr(datamodule, name)
    raise AttributeError(f"module 'ogm_lightning.data' has no attribute {name!r}")


__all__ = [
    "OPTIONAL_ARRAYS",
    "SPLITS",
    "DatasetWriter",
    "Manifest",
    "OGMDataModule",
    "OGMSequenceDataset",
    "SequenceBatch",
    "SyntheticConfig",
    "collate_sequences",
    "default_cache_dir",
    "ego_flow",
    "generate_dataset",
    "load_manifest",
    "observed_codes",
    "open_array",
    "open_split",
    "validate_dataset",
]
