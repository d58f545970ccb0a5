"""Skill against a baseline: how much better a model is than, e.g., copying the last observed
frame (Persistence).

``skill = 1 − model / baseline`` for a lower-is-better metric (MSE) and
``skill = model / baseline − 1`` for a higher-is-better one (AP, object recall), so that for
every metric skill is 0 when the model ties the baseline, positive when it is better (1 = a
perfect MSE) and negative when it is worse; undefined (NaN) when the baseline scores 0.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["skill_score"]


def skill_score(model: float | Tensor, baseline: float | Tensor, higher_is_better: bool):
    """Skill of ``model`` against ``baseline``'s value of the same metric (floats or tensors;
    see the module doc)."""
    if isinstance(model, Tensor) or isinstance(baseline, Tensor):
        m = torch.as_tensor(model, dtype=torch.float64)
        p = torch.as_tensor(baseline, dtype=torch.float64)
        ratio = torch.where(p != 0, m / p, torch.full_like(m, float("nan")))
        return ratio - 1 if higher_is_better else 1 - ratio
    if baseline == 0 or not math.isfinite(baseline):
        return float("nan")
    ratio = model / baseline
    return ratio - 1 if higher_is_better else 1 - ratio
