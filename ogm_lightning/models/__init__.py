"""Models: plain ``nn.Module`` predictors usable without Lightning.

Importing this package registers every backbone in :data:`MODELS` (each model's file holds its
``@register_model``).
"""

from __future__ import annotations

from ogm_lightning.models.aaconvlstm import AAConvLSTM
from ogm_lightning.models.cells import GHU, CausalLSTMCell, ConvLSTMCell, SpatioTemporalLSTMCell
from ogm_lightning.models.convlstm import ConvLSTM
from ogm_lightning.models.factory import (
    MODELS,
    BackboneFactory,
    build_network,
    model_class,
    register_model,
)
from ogm_lightning.models.heads import HeadSpec, OutputHead, OutputHeads
from ogm_lightning.models.output_modes import (
    OUTPUT_MODES,
    RESIDUAL_BOUNDS,
    OutputMode,
    build_output_mode,
    warp_frames,
)
from ogm_lightning.models.patches import fold_patches, unfold_patches
from ogm_lightning.models.predrnn import PredRNN, PredRNNv2
from ogm_lightning.models.predrnnpp import PredRNNpp
from ogm_lightning.models.rollout import ChunkRollout, RecurrentRollout, Rollout
from ogm_lightning.models.sampling import ScheduledSampling
from ogm_lightning.models.simvp import TAU, SimVP

__all__ = [
    "AAConvLSTM",
    "GHU",
    "BackboneFactory",
    "MODELS",
    "OUTPUT_MODES",
    "RESIDUAL_BOUNDS",
    "OutputMode",
    "build_output_mode",
    "warp_frames",
    "CausalLSTMCell",
    "ChunkRollout",
    "ConvLSTM",
    "ConvLSTMCell",
    "HeadSpec",
    "OutputHead",
    "OutputHeads",
    "PredRNN",
    "PredRNNpp",
    "PredRNNv2",
    "RecurrentRollout",
    "Rollout",
    "SimVP",
    "SpatioTemporalLSTMCell",
    "TAU",
    "build_network",
    "register_model",
    "ScheduledSampling",
    "fold_patches",
    "model_class",
    "unfold_patches",
]
