"""Supervision of the warp output's flow by the data set's true backward flow.

The warp output moves the last observed frame by the ego motion plus a learned object flow
(:mod:`~ogm_lightning.models.output_modes`). Trained through the occupancy loss alone, that
flow only sees a straight-through gradient of the resampled grid. Where the data set holds the
true flow (``prepare synthetic --cfg.flow true``, the readers' ``--flow true``; the batch's
``flow`` field), :func:`flow_epe_loss` scores the model's per-step flow against it on the
occupied cells of the target: the mean end-point error, the benchmark's EPE, on the cells whose
motion the warp has to get right.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from ogm_lightning.channels import OCCUPANCY_THRESHOLDS
from ogm_lightning.errors import ConfigError, DataError, ShapeError
from ogm_lightning.evaluation import per_step_flow

__all__ = ["check_flow_supervision", "flow_epe_loss"]

_EPS = 1e-6  # inside the square root, so that the gradient of a zero error is finite


def check_flow_supervision(
    weight: float | None, output: str, object_flow: bool, sampling: Any
) -> float | None:
    """``model.flow_loss``, checked: ``None`` (off) or a weight ``> 0`` of a warp with an object
    flow, trained closed loop (``sampling.start`` and ``sampling.end`` 0: the flow of every
    future frame is then measured from the last observed frame, as at test time).

    Raises:
        ConfigError: a weight that is not a number ``> 0``, another output mode, no object flow,
            or a schedule that feeds ground truth after the context.
    """
    if weight is None:
        return None
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not weight > 0:
        raise ConfigError(f"model.flow_loss must be a number > 0 or null, got {weight!r}")
    if output != "warp" or not object_flow:
        raise ConfigError(
            "model.flow_loss supervises the warp output's object flow: it needs model.output: "
            f"warp and model.object_flow: true (got output {output!r}, object_flow {object_flow})"
        )
    if sampling.start != 0 or sampling.end != 0:
        raise ConfigError(
            "model.flow_loss needs closed-loop training (model.sampling.start and end 0): a "
            "ground-truth frame fed after the context restarts the warp's accumulated flow, "
            f"got start {sampling.start}, end {sampling.end}"
        )
    return float(weight)


def flow_epe_loss(
    warp_flow: Tensor,
    true_flow: Tensor | None,
    occupancy: Tensor,
    context: int,
    ego_mask: Tensor | None = None,
) -> Tensor:
    """Mean end-point error of the model's per-step flow on the target's occupied cells.

    Args:
        warp_flow: the rollout's :attr:`~ogm_lightning.models.rollout.Rollout.warp_flow`,
            ``(B, T − 1, 2, H, W)`` in cells, closed loop after the context.
        true_flow: the batch's ``flow``, ``(B, T, 2, H, W)`` in cells (the data set's backward
            flow of frame ``t`` from ``t − 1``, ego motion included); ``None`` is an error.
        occupancy: the target's occupancy ``(B, T, H, W)`` in [0, 1]; cells of the occupied
            category (``>= 2/3``) of the future frames are scored.
        context: observed frames ``τ``; frames ``τ … T − 1`` are scored.
        ego_mask: ``(H, W)`` bool ego footprint, left out (it moves with the grid), or ``None``.

    Returns:
        Scalar: ``Σ ‖F̂ − F‖₂ / #cells`` over the scored cells (0 when there is none).

    Raises:
        DataError: no true flow in the batch.
        ShapeError: shapes that do not match.
    """
    if true_flow is None:
        raise DataError(
            "model.flow_loss needs the data set's true flow (prepare synthetic --cfg.flow true, "
            "data.synthetic.flow: true, or a reader's --flow true); this batch has none"
        )
    b, t = occupancy.shape[:2]
    if warp_flow.shape[:3] != (b, t - 1, 2) or true_flow.shape[:3] != (b, t, 2):
        raise ShapeError(
            f"flow_epe_loss: warp_flow (B, T - 1, 2, H, W) and true_flow (B, T, 2, H, W) for an "
            f"occupancy of {tuple(occupancy.shape)}, got {tuple(warp_flow.shape)} and "
            f"{tuple(true_flow.shape)}"
        )
    pred = per_step_flow(warp_flow[:, context - 1 :])
    truth = true_flow[:, context:].to(pred)
    scored = occupancy[:, context:] >= OCCUPANCY_THRESHOLDS[1]
    if ego_mask is not None:
        scored = scored & ~ego_mask.to(device=scored.device, dtype=torch.bool)
    epe = ((pred - truth).square().sum(dim=2) + _EPS).sqrt()
    return (epe * scored).sum() / scored.sum().clamp_min(1)
