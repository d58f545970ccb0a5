"""Class-balanced weights (Cui et al., CVPR 2019, "Class-Balanced Loss Based on Effective Number
of Samples") and their per-cell form for a binary occupancy target."""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Real

import numpy as np
import torch

from ogm_lightning.errors import ConfigError, ShapeError

__all__ = ["binary_cell_weights", "class_balanced_weights"]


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
