"""Persistence baseline: the world stays as it was last seen."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ogm_lightning.channels import persistence_index
from ogm_lightning.errors import ShapeError


class Persistence(nn.Module):
    """Predicts every future frame as the last observed one.

    It has no parameters; it sees the channels it is asked to predict (``observes_targets``), so the
    task feeds it the target channels of the observed frames. Output layout matches
    :class:`~ogm_lightning.models.PredRNNpp`: predictions of frames ``1 … T − 1``, where step ``t``
    repeats frame ``t − 1`` inside the context and frame ``context − 1`` afterwards.

    Args:
        in_channels, out_channels: accepted for interface compatibility; outputs have the channels
            of the frames given.
    """

    observes_targets = True

    def __init__(self, in_channels: int = 1, out_channels: int = 1, **_: object) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        # A parameterless module still needs a device anchor for Lightning's optimiser logic.
        self.register_buffer("_anchor", torch.zeros(()), persistent=False)

    def forward(self, frames: Tensor, context: int, *, return_logits: bool = False, **_: object):
        """``frames (B, T, C, H, W)`` → ``(B, T − 1, C, H, W)``."""
        if frames.dim() != 5:
            raise ShapeError(f"Persistence expects (B, T, C, H, W), got {tuple(frames.shape)}")
        t_total = frames.shape[1]
        if not 1 <= context <= t_total - 1:
            raise ShapeError(f"need 1 <= context < T, got context={context}, T={t_total}")
        preds = frames[:, persistence_index(range(1, t_total), context)]
        return (preds, preds) if return_logits else preds
