"""Class-balanced weights (Cui et al., CVPR 2019, "Class-Balanced Loss Based on Effective Number
of Samples"), their per-cell form for a binary occupancy target, and the balance of one output
head from a data set's class counts (:func:`head_balance`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from numbers import Real

import numpy as np
import torch

from ogm_lightning.channels import OCCUPANCY, SEMANTIC_CLASSES, persistence_index
from ogm_lightning.errors import ConfigError, DataError, ShapeError

__all__ = [
    "HeadBalance",
    "binary_cell_weights",
    "change_weights",
    "class_balanced_weights",
    "head_balance",
    "persistence_frames",
]


def persistence_frames(frames: torch.Tensor, context: int) -> torch.Tensor:
    """What Persistence predicts for frames ``1 … T − 1`` of ``frames (B, T, ...)``
    (:func:`~ogm_lightning.channels.persistence_index`); ``(B, T − 1, ...)``."""
    return frames[:, persistence_index(range(1, frames.shape[1]), context)]


def change_weights(target: torch.Tensor, reference: torch.Tensor, gain: float) -> torch.Tensor:
    """Per-cell weights ``1 + gain · |target − reference|`` that grow where the target differs
    from the last observed frame (``reference``, e.g. :func:`persistence_frames`).

    Args:
        target, reference: ``(B, T, C, H, W)`` in [0, 1].
        gain: ``>= 0``; a cell that flips between free and occupied weighs ``1 + gain``.

    Returns:
        ``(B, T, C, H, W)``, no gradient.
    """
    if isinstance(gain, bool) or not isinstance(gain, Real) or not gain >= 0:
        raise ConfigError(f"change_weight must be a number >= 0, got {gain!r}")
    return (1 + gain * (target - reference).abs()).detach()


OCCUPANCY_COUNT_KEYS: tuple[str, str] = ("occupied", "free_space")
"""Keys of a manifest's class counts behind the occupied vs free balance of the occupancy channel."""


def class_balanced_weights(
    counts: Sequence[float] | np.ndarray | torch.Tensor, beta: float
) -> torch.Tensor:
    r"""Per-class weights :math:`w_c \propto (1 - \beta) / (1 - \beta^{n_c})`, averaging to 1.

    :math:`(1 - \beta^{n}) / (1 - \beta)` is the effective number of samples of a class with
    ``n`` cells: ``beta = 0`` gives all ones (no re-weighting), ``beta -> 1`` tends to inverse
    frequency.

    Args:
        counts: ``(C,)`` non-negative class cell counts (e.g. from the train split's manifest).
        beta: in [0, 1).

    Returns:
        ``(C,)`` float32 tensor whose mean is 1.

    Zero counts: a class that never occurs has an effective number of 0 and an infinite raw
    weight. It gets the largest weight of the classes that do occur (as rare as the rarest
    observed class) and takes part in the normalisation; so its channel is still trained (towards
    "absent") without swamping the others. All counts zero is an error.
    """
    if isinstance(beta, bool) or not isinstance(beta, Real) or not (0.0 <= beta < 1.0):
        raise ConfigError(f"class-balanced weighting: beta must be in [0, 1), got {beta!r}")
    n = torch.as_tensor(counts, dtype=torch.float64).detach().cpu()
    if n.dim() != 1 or n.numel() == 0:
        raise ShapeError(
            f"class-balanced weighting: counts must be a non-empty 1-D sequence, got shape {tuple(n.shape)}"
        )
    if not torch.isfinite(n).all() or (n < 0).any():
        raise ConfigError(
            f"class-balanced weighting: counts must be finite and >= 0, got {n.tolist()}"
        )
    present = n > 0
    if not present.any():
        raise ConfigError("class-balanced weighting: every class count is zero (no labelled cells)")
    if beta == 0.0:
        raw = torch.ones_like(n)
    else:
        # 1 - beta**n through expm1 stays accurate for beta near 1 and small n
        raw = (1.0 - beta) / -torch.expm1(n.clamp(min=1.0) * math.log(beta))
    raw = torch.where(present, raw, raw[present].max())
    return (raw / raw.mean()).to(torch.float32)


def binary_cell_weights(
    target: torch.Tensor, weights: Sequence[float] | torch.Tensor
) -> torch.Tensor:
    """Per-cell weights for an occupancy target from ``(w_free, w_occupied)``.

    ``w = w_free * (1 - target) + w_occupied * target``: free cells get ``w_free``, occupied cells
    ``w_occupied``, an unknown cell (0.5) their mean. Same shape as ``target``; pass it as the
    ``weight`` of a per-pixel loss. ``weights`` typically from
    ``class_balanced_weights([n_free, n_occupied], beta)``.
    """
    w = torch.as_tensor(weights, dtype=target.dtype, device=target.device)
    if w.shape != (2,):
        raise ShapeError(
            f"binary_cell_weights: weights must be (w_free, w_occupied), got shape {tuple(w.shape)}"
        )
    return w[0] + (w[1] - w[0]) * target


@dataclass(frozen=True)
class HeadBalance:
    """Class-balance weights of one head whose target has ``C`` channels.

    Attributes:
        channel: ``(C,)`` weight per channel (semantic classes balanced, others 1).
        occupancy_index: position of the occupancy channel when it is balanced (occupied vs free
            per cell), else ``None``.
        free_occupied: ``(2,)`` ``(w_free, w_occupied)`` for that channel, else ``None``.
    """

    channel: torch.Tensor
    occupancy_index: int | None = None
    free_occupied: torch.Tensor | None = None

    def weight(self, target: torch.Tensor) -> torch.Tensor:
        """The loss weight for ``target (B, T, C, H, W)``: ``(C,)`` per channel, or per cell
        ``(B, T, C, H, W)`` when the occupancy channel is balanced (:func:`binary_cell_weights`)."""
        per_channel = self.channel.to(target)
        if self.occupancy_index is None or self.free_occupied is None:
            return per_channel
        k = self.occupancy_index
        weight = per_channel.view(1, 1, -1, 1, 1).expand_as(target).clone()
        weight[:, :, k] = weight[:, :, k] * binary_cell_weights(
            target[:, :, k], self.free_occupied.to(target)
        )
        return weight


def head_balance(
    channels: Sequence[str],
    counts: Mapping[str, Mapping[str, float]] | None,
    beta: float,
    *,
    where: str = "class_balance",
) -> HeadBalance:
    """Class-balanced weights for a head predicting ``channels`` from a split's class counts.

    Args:
        channels: the head's channels (names of :data:`ogm_lightning.channels.CHANNELS`).
        counts: ``{class: {"cells": n, ...}}`` (a manifest's ``class_counts["train"]``): the
            semantic channels need their own entry, the occupancy channel needs ``occupied`` and
            ``free_space``.
        beta: β of :func:`class_balanced_weights`, in [0, 1).
        where: prefix of error messages (the config field and the file).

    Raises:
        DataError: ``counts`` is empty or lacks an entry the head needs (listed).
    """
    if not counts:
        raise DataError(f"{where} needs class_counts.train, which the manifest lacks")
    chans = list(channels)
    sem = [c for c in chans if c in SEMANTIC_CLASSES]
    missing = [c for c in sem if c not in counts]
    if OCCUPANCY in chans:
        missing += [k for k in OCCUPANCY_COUNT_KEYS if k not in counts]
    if missing:
        raise DataError(f"{where} needs class_counts.train for {missing}")
    per_channel = torch.ones(len(chans))
    if sem:
        w = class_balanced_weights([counts[c]["cells"] for c in sem], beta)
        for c, wc in zip(sem, w):
            per_channel[chans.index(c)] = wc
    if OCCUPANCY not in chans:
        return HeadBalance(per_channel)
    pair = class_balanced_weights([counts[k]["cells"] for k in OCCUPANCY_COUNT_KEYS], beta)
    # class_balanced_weights gives (occupied, free); binary_cell_weights takes (free, occupied)
    return HeadBalance(per_channel, chans.index(OCCUPANCY), torch.stack([pair[1], pair[0]]))
