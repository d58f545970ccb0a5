"""The frames a rollout is scored on: a model predicts frames ``1 … T − 1`` of a sequence of
``T`` frames whose first ``τ`` (the context) are observed; the scored future is frames
``τ … T − 1``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

__all__ = ["future_frames", "prediction_batch"]


def future_frames(preds: Tensor, target: Tensor, context: int) -> tuple[Tensor, Tensor]:
    """``(preds of the future, target of the future)``, each ``(B, T − τ, ...)``, from the
    rollout ``preds (B, T − 1, ...)`` and the sequence ``target (B, T, ...)``."""
    return preds[:, context - 1 :], target[:, context:]


def prediction_batch(
    inputs: Tensor, target: Tensor, preds: Tensor, context: int, indices: Sequence[int] | None
) -> dict[str, Tensor]:
    """One batch for the prediction writer: ``preds (B, horizon, C, H, W)`` in [0, 1], the
    ``target`` of those frames, the observed ``context (B, τ, C_in, H, W)`` and, when known,
    ``index (B,)``: the data set indices of the sequences."""
    fut_p, fut_t = future_frames(preds, target, context)
    out = {"preds": fut_p.clamp(0, 1), "target": fut_t, "context": inputs[:, :context]}
    if indices is not None and len(indices) == inputs.shape[0]:
        out["index"] = torch.as_tensor(list(indices), dtype=torch.long)
    return out
