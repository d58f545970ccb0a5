"""Space-to-depth folding of frames into patches (the reference's ``reshape_patch``)."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

from ogm_lightning.errors import ShapeError


def fold_patches(x: Tensor, patch_size: int) -> Tensor:
    """``(B, C, H, W)`` → ``(B, C·p², H/p, W/p)``; H and W must be multiples of ``p``."""
    if patch_size == 1:
        return x
    h, w = x.shape[-2:]
    if h % patch_size or w % patch_size:
        raise ShapeError(f"grid {h}×{w} is not divisible by patch_size={patch_size}")
    return F.pixel_unshuffle(x, patch_size)


def unfold_patches(x: Tensor, patch_size: int) -> Tensor:
    """Inverse of :func:`fold_patches`: ``(B, C·p², h, w)`` → ``(B, C, h·p, w·p)``."""
    return x if patch_size == 1 else F.pixel_shuffle(x, patch_size)
