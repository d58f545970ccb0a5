"""The thin ``nn.Module`` shell shared by every loss of the registry."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn


class GridLoss(nn.Module):
    """Base of the loss modules: stores keyword options, forwards to a functional form.

    Subclasses set :attr:`name` (the registry key) and implement :meth:`forward`
    ``(pred, target, weight=None)`` on ``(B, T, C, H, W)`` tensors. :meth:`check_grid` lets
    :func:`~ogm_lightning.losses.build_loss` reject options that do not fit a known grid size
    before any training step.
    """

    name: ClassVar[str] = ""
    #: True where the loss compares whole frames (weights are per frame / channel, not per cell)
    frame_level: ClassVar[bool] = False
    #: True where the loss can read a sigmoid head's logits (its ``logits`` option); a head with
    #: ``activation: sigmoid`` builds such a loss, given alone, with ``logits: true``
    reads_logits: ClassVar[bool] = False
    #: True where the loss reads the head's logits instead of its probabilities (set when built)
    takes_logits: bool = False

    reduction: str

    def check_grid(self, height: int, width: int) -> None:
        """Raise :class:`~ogm_lightning.errors.ConfigError` if the options do not fit the grid."""

    @property
    def label(self) -> str:
        """The loss's name in messages (a weighted sum lists its terms)."""
        return self.name or type(self).__name__

    def options(self) -> dict[str, object]:
        """The keyword options this module was built with (for logging and ``extra_repr``)."""
        return {}

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in self.options().items())

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError
