"""Per-pixel losses: each cell is compared with the same cell of the target, independently.

All functions take ``pred`` and ``target`` of shape ``(B, T, C, H, W)`` with values in [0, 1]
(``bce`` with ``logits=True`` takes raw scores as ``pred``) and keyword-only options:

- ``weight``: optional per-cell weight broadcastable to ``(B, T, C, H, W)``, or per-channel
  ``(C,)`` (a 1-D weight is always per channel). It multiplies the per-cell loss before the
  mean; it is not renormalised by its sum, so weights that average to 1 keep the loss scale.
- ``reduction``: ``"mean"`` (default) -- the mean over every cell, i.e. over samples, frames,
  channels and cells: a scalar; ``"none"`` -- the per-frame means, shape ``(B, T, C)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ._base import GridLoss
from ._validation import (
    bool_option,
    cell_weight,
    check_reduction,
    checked_shape,
    real_option,
    reduce_cells,
)

__all__ = [
    "BCELoss",
    "L1L2Loss",
    "L1Loss",
    "L2Loss",
    "SmoothL1Loss",
    "bce_loss",
    "l1_loss",
    "l1l2_loss",
    "l2_loss",
    "smooth_l1_loss",
]


def _prepare(
    pred: torch.Tensor, target: torch.Tensor, weight, reduction: str, loss: str
) -> torch.Tensor | None:
    shape = checked_shape(pred, target, loss)
    check_reduction(reduction, loss)
    return cell_weight(weight, shape, loss)


def l1_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """Mean absolute error ``|pred - target|`` per cell.

    Shapes: ``pred``, ``target`` ``(B, T, C, H, W)`` in [0, 1]; returns a scalar
    (``reduction="mean"``) or ``(B, T, C)`` (``"none"``). See the module docstring for ``weight``.
    """
    w = _prepare(pred, target, weight, reduction, "l1")
    return reduce_cells((pred - target).abs(), w, reduction)


def l2_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """Mean squared error ``(pred - target)**2`` per cell.

    Shapes: ``pred``, ``target`` ``(B, T, C, H, W)`` in [0, 1]; returns a scalar
    (``reduction="mean"``) or ``(B, T, C)`` (``"none"``).
    """
    w = _prepare(pred, target, weight, reduction, "l2")
    return reduce_cells((pred - target).square(), w, reduction)


def l1l2_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    lam: float = 1.0,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """L1 + ``lam`` * L2 per cell (the study's composite per-pixel loss; ``lam >= 0``, 1 by default).

    Shapes: ``pred``, ``target`` ``(B, T, C, H, W)`` in [0, 1]; returns a scalar
    (``reduction="mean"``) or ``(B, T, C)`` (``"none"``).
    """
    lam = real_option(lam, "lam", "l1l2", low=0.0)
    w = _prepare(pred, target, weight, reduction, "l1l2")
    d = pred - target
    return reduce_cells(d.abs() + lam * d.square(), w, reduction)


def smooth_l1_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    delta: float = 1.0,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """Huber loss divided by ``delta`` per cell (``delta > 0``, 1 by default).

    ``0.5 d**2 / delta`` where ``|d| < delta``, else ``|d| - 0.5 delta``, with ``d = pred - target``;
    this is ``torch.nn.functional.smooth_l1_loss(beta=delta)`` and ``huber_loss(delta) / delta``.
    Shapes: ``(B, T, C, H, W)`` in [0, 1]; returns a scalar or ``(B, T, C)``.
    """
    delta = real_option(delta, "delta", "smooth_l1", low=0.0, low_open=True)
    w = _prepare(pred, target, weight, reduction, "smooth_l1")
    cell = F.smooth_l1_loss(pred, target, reduction="none", beta=delta)
    return reduce_cells(cell, w, reduction)


def bce_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    logits: bool = False,
    eps: float = 1e-6,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """Binary cross-entropy per cell, numerically safe.

    With ``logits=True``, ``pred`` holds raw scores and the loss is computed by
    ``binary_cross_entropy_with_logits`` (stable for any score; prefer it when the head emits
    logits). Otherwise ``pred`` holds probabilities, clamped to ``[eps, 1 - eps]`` so the log never
    sees 0 (cells clamped there get no gradient). ``target`` in [0, 1] (soft targets allowed,
    e.g. 0.5 for unknown). Shapes ``(B, T, C, H, W)``; returns a scalar or ``(B, T, C)``.
    """
    logits = bool_option(logits, "logits", "bce")
    eps = real_option(eps, "eps", "bce", low=0.0, high=0.5, low_open=True, high_open=True)
    w = _prepare(pred, target, weight, reduction, "bce")
    if logits:
        cell = F.binary_cross_entropy_with_logits(pred, target, reduction="none")
    else:
        # torch's own BCE clamps the log at -100 instead, which still lets p = 0 or 1 through
        p = pred.clamp(eps, 1.0 - eps)
        cell = F.binary_cross_entropy(p, target, reduction="none")
    return reduce_cells(cell, w, reduction)


class L1Loss(GridLoss):
    """Module form of :func:`l1_loss`."""

    name = "l1"

    def __init__(self, *, reduction: str = "mean") -> None:
        super().__init__()
        self.reduction = check_reduction(reduction, self.name)

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return l1_loss(pred, target, weight=weight, reduction=self.reduction)


class L2Loss(GridLoss):
    """Module form of :func:`l2_loss`."""

    name = "l2"

    def __init__(self, *, reduction: str = "mean") -> None:
        super().__init__()
        self.reduction = check_reduction(reduction, self.name)

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return l2_loss(pred, target, weight=weight, reduction=self.reduction)


class L1L2Loss(GridLoss):
    """Module form of :func:`l1l2_loss` (option ``lam``)."""

    name = "l1l2"

    def __init__(self, *, lam: float = 1.0, reduction: str = "mean") -> None:
        super().__init__()
        self.lam = real_option(lam, "lam", self.name, low=0.0)
        self.reduction = check_reduction(reduction, self.name)

    def options(self) -> dict[str, object]:
        return {"lam": self.lam}

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return l1l2_loss(pred, target, lam=self.lam, weight=weight, reduction=self.reduction)


class SmoothL1Loss(GridLoss):
    """Module form of :func:`smooth_l1_loss` (option ``delta``)."""

    name = "smooth_l1"

    def __init__(self, *, delta: float = 1.0, reduction: str = "mean") -> None:
        super().__init__()
        self.delta = real_option(delta, "delta", self.name, low=0.0, low_open=True)
        self.reduction = check_reduction(reduction, self.name)

    def options(self) -> dict[str, object]:
        return {"delta": self.delta}

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return smooth_l1_loss(
            pred, target, delta=self.delta, weight=weight, reduction=self.reduction
        )


class BCELoss(GridLoss):
    """Module form of :func:`bce_loss` (options ``logits``, ``eps``)."""

    name = "bce"
    reads_logits = True

    def __init__(self, *, logits: bool = False, eps: float = 1e-6, reduction: str = "mean") -> None:
        super().__init__()
        self.logits = bool_option(logits, "logits", self.name)
        self.takes_logits = self.logits
        self.eps = real_option(
            eps, "eps", self.name, low=0.0, high=0.5, low_open=True, high_open=True
        )
        self.reduction = check_reduction(reduction, self.name)

    def options(self) -> dict[str, object]:
        return {"logits": self.logits, "eps": self.eps}

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return bce_loss(
            pred, target, logits=self.logits, eps=self.eps, weight=weight, reduction=self.reduction
        )
