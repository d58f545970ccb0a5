"""ogm_lightning: Occupancy Grid Map prediction with PyTorch Lightning.

The public API, importable from the top level (loaded lazily, so that ``import ogm_lightning`` in a
data-generation worker does not pull in Lightning)::

    from ogm_lightning import PredRNNpp, OGMTask, OGMDataModule, build_loss, ...
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    # models
    "PredRNNpp": "ogm_lightning.models",
    "ConvLSTM": "ogm_lightning.models",
    "PredRNN": "ogm_lightning.models",
    "PredRNNv2": "ogm_lightning.models",
    "SimVP": "ogm_lightning.models",
    "TAU": "ogm_lightning.models",
    "AAConvLSTM": "ogm_lightning.models",
    "MODELS": "ogm_lightning.models",
    "CausalLSTMCell": "ogm_lightning.models",
    "GHU": "ogm_lightning.models",
    "HeadSpec": "ogm_lightning.models",
    "ScheduledSampling": "ogm_lightning.models",
    "OutputMode": "ogm_lightning.models.output_modes",
    "build_output_mode": "ogm_lightning.models.output_modes",
    "warp_frames": "ogm_lightning.models.output_modes",
    "ego_motion_baseline": "ogm_lightning.models.ego_motion",
    "extrapolate_poses": "ogm_lightning.models.ego_motion",
    # losses
    "LOSSES": "ogm_lightning.losses",
    "build_loss": "ogm_lightning.losses",
    "class_balanced_weights": "ogm_lightning.losses",
    "ssim_loss": "ogm_lightning.losses",
    "sinkhorn_loss": "ogm_lightning.losses",
    "SSIMLoss": "ogm_lightning.losses",
    "SinkhornLoss": "ogm_lightning.losses",
    "SinkhornL1Loss": "ogm_lightning.losses",
    "WeightedSumLoss": "ogm_lightning.losses",
    # metrics
    "MSE": "ogm_lightning.metrics",
    "ImageSimilarity": "ogm_lightning.metrics",
    "AveragePrecision": "ogm_lightning.metrics",
    "Accuracy": "ogm_lightning.metrics",
    "build_metric_collection": "ogm_lightning.metrics",
    # data
    "OGMDataModule": "ogm_lightning.data",
    "SequenceBatch": "ogm_lightning.data",
    "SyntheticConfig": "ogm_lightning.data",
    "generate_dataset": "ogm_lightning.data",
    "validate_dataset": "ogm_lightning.data",
    "load_manifest": "ogm_lightning.data",
    # task
    "OGMTask": "ogm_lightning.training.task",
    "BackboneFactory": "ogm_lightning.models",
    "HeadConfig": "ogm_lightning.training.head_config",
    "Heads": "ogm_lightning.training.head_config",
    # errors
    "OGMError": "ogm_lightning.errors",
    "ConfigError": "ogm_lightning.errors",
    "DataError": "ogm_lightning.errors",
    "ShapeError": "ogm_lightning.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'ogm_lightning' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
