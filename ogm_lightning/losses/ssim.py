"""SSIM loss through kornia, applied per frame and channel.

The SSIM map comes from :func:`kornia.metrics.ssim` on ``(B*T, C, H, W)`` (each channel of each
frame on its own): a Gaussian window of ``window_size`` taps with sigma 1.5 (kornia's fixed sigma,
as in torchgeometry, which the study used -- so windows much wider than ~11 change little), reflect
padding (``'same'``), data range ``max_val = 1``.

Which loss is returned (option ``form``):

- ``form="half"`` (default): kornia's DSSIM ``clamp((1 - SSIM) / 2, 0, 1)``, in [0, 1] -- the form
  of ``kornia.losses.ssim_loss`` and of torchgeometry's loss used by the study;
- ``form="one_minus"``: ``clamp(1 - SSIM, 0, 2)``, in [0, 2], exactly twice the above.

The map is averaged over the cells of each frame, giving per-frame values ``(B, T, C)``.
"""

from __future__ import annotations

import kornia
import torch

from ogm_lightning.errors import ConfigError

from ._base import GridLoss
from ._validation import (
    check_pair,
    check_reduction,
    choice_option,
    frame_weight,
    real_option,
    reduce_frames,
)

__all__ = ["SSIM_FORMS", "SSIMLoss", "check_window_size", "ssim_loss"]

SSIM_FORMS: tuple[str, ...] = ("half", "one_minus")


def check_window_size(
    window_size: object, *, height: int | None = None, width: int | None = None
) -> int:
    """Validate an SSIM window: a positive odd integer no larger than the grid (when known)."""
    if isinstance(window_size, bool) or not isinstance(window_size, int) or window_size < 1:
        raise ConfigError(
            f"loss 'ssim': window_size must be a positive odd integer, got {window_size!r}"
        )
    if window_size % 2 == 0:
        raise ConfigError(
            f"loss 'ssim': window_size must be odd (the window is centred on a cell), got {window_size}"
        )
    if height is not None and width is not None and window_size > min(height, width):
        raise ConfigError(
            f"loss 'ssim': window_size {window_size} is larger than the {height}x{width} grid; "
            f"use an odd size <= {min(height, width) - (1 - min(height, width) % 2)}"
        )
    return window_size


def ssim_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    window_size: int = 9,
    form: str = "half",
    max_val: float = 1.0,
    weight: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """SSIM dissimilarity between ``pred`` and ``target``, per frame and channel.

    Args:
        pred, target: ``(B, T, C, H, W)`` in [0, 1].
        window_size: odd, ``<= min(H, W)``; the study used 7...15 and 127 (9 in its main runs).
        form: ``"half"`` = ``(1 - SSIM) / 2`` (kornia, default) or ``"one_minus"`` = ``1 - SSIM``.
        max_val: data range of the grids (1 for probabilities).
        weight: optional per-channel ``(C,)`` or per-frame weight broadcastable to ``(B, T, C)``
            multiplying the per-frame losses (SSIM compares windows, so there is no per-cell weight).
        reduction: ``"mean"`` -- mean over samples, frames and channels (a scalar); ``"none"`` --
            ``(B, T, C)``.
    """
    B, T, C, H, W = check_pair(pred, target, "ssim")
    check_window_size(window_size, height=H, width=W)
    form = choice_option(form, "form", "ssim", SSIM_FORMS)
    max_val = real_option(max_val, "max_val", "ssim", low=0.0, low_open=True)
    check_reduction(reduction, "ssim")
    w = frame_weight(weight, (B, T, C, H, W), "ssim")

    smap = kornia.metrics.ssim(
        pred.reshape(B * T, C, H, W), target.reshape(B * T, C, H, W), window_size, max_val=max_val
    )
    # same clamps as kornia: they only bite where roundoff leaves [-1, 1]
    if form == "half":
        cell = torch.clamp((1.0 - smap) / 2, min=0.0, max=1.0)
    else:
        cell = torch.clamp(1.0 - smap, min=0.0, max=2.0)
    per_frame = cell.mean(dim=(-2, -1)).view(B, T, C)
    return reduce_frames(per_frame, w, reduction)


class SSIMLoss(GridLoss):
    """Module form of :func:`ssim_loss` (options ``window_size``, ``form``, ``max_val``)."""

    name = "ssim"
    frame_level = True

    def __init__(
        self,
        *,
        window_size: int = 9,
        form: str = "half",
        max_val: float = 1.0,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        self.window_size = check_window_size(window_size)
        self.form = choice_option(form, "form", self.name, SSIM_FORMS)
        self.max_val = real_option(max_val, "max_val", self.name, low=0.0, low_open=True)
        self.reduction = check_reduction(reduction, self.name)

    def check_grid(self, height: int, width: int) -> None:
        check_window_size(self.window_size, height=height, width=width)

    def options(self) -> dict[str, object]:
        return {"window_size": self.window_size, "form": self.form, "max_val": self.max_val}

    def forward(
        self, pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        return ssim_loss(
            pred,
            target,
            window_size=self.window_size,
            form=self.form,
            max_val=self.max_val,
            weight=weight,
            reduction=self.reduction,
        )
