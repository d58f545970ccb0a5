"""Models: plain ``nn.Module`` predictors usable without Lightning."""

from __future__ import annotations

from ogm_lightning.errors import unknown_name
from ogm_lightning.models.cells import GHU, CausalLSTMCell
from ogm_lightning.models.heads import HeadSpec, OutputHead, OutputHeads
from ogm_lightning.models.patches import fold_patches, unfold_patches
from ogm_lightning.models.persistence import Persistence
from ogm_lightning.models.predrnnpp import PredRNNpp
from ogm_lightning.models.sampling import ScheduledSampling

MODELS: dict[str, type] = {"predrnnpp": PredRNNpp, "persistence": Persistence}


def model_class(name: str) -> type:
    """Class registered under ``name``; unknown names raise a ConfigError listing the valid ones."""
    if name not in MODELS:
        raise unknown_name("model", name, list(MODELS))
    return MODELS[name]


__all__ = [
    "GHU",
    "MODELS",
    "CausalLSTMCell",
    "HeadSpec",
    "OutputHead",
    "OutputHeads",
    "Persistence",
    "PredRNNpp",
    "ScheduledSampling",
    "fold_patches",
    "model_class",
    "unfold_patches",
]
