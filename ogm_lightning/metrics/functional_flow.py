"""Functional forms of the occupancy-flow metrics (Waymo Open Dataset occupancy and flow
challenge): occupancy AUC, pooled soft-IoU, flow end-point error and the flow-grounded AUC and
soft-IoU, with their observed / occluded restrictions.

Shapes: occupancy ``(B, T, H, W)`` in [0, 1] (``T`` future steps), flow ``(B, T, 2, H, W)`` in
cells, channel 0 the column (x) and channel 1 the row (y) component of the **backward** flow: the
content of cell ``(y, x)`` at step ``t`` came from ``(y + flow_y, x + flow_x)`` at step ``t - 1``.
(The warp output mode's flow moves content forward, ``out[y, x] = frames[y - f_y, x - f_x]``: its
backward flow is its negation.)

Pooling: every metric is computed per step ``t`` over every cell of the batch, a step counts only
when its ground truth holds a positive cell (``target > positive_above``; the flow-grounded ones
also need a positive cell in the origin, the EPE a cell of non-zero true flow), and the value is
the mean over the counted steps (NaN when none counts).

The AUC is the area under the precision-recall curve at ``n_thresholds`` thresholds (100:
``-eps, 1/99, ..., 98/99, 1 + eps``; a cell is predicted positive at threshold ``u`` when its
score exceeds ``u``), summed with the Davis-Goadrich interpolation of
``tf.keras.metrics.AUC(curve="PR", summation_method="interpolation")``; ground-truth cells are
positive when ``target > positive_above`` (Keras casts the labels to bool: ``positive_above=0``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics._checks import check_pair

__all__ = [
    "AUC_THRESHOLDS",
    "Group",
    "auc_histograms",
    "bucket_histograms",
    "bucket_offsets",
    "category_histograms",
    "check_flow",
    "check_group",
    "check_range",
    "flow_epe",
    "flow_epe_sums",
    "flow_grounded_auc",
    "flow_grounded_occupancy",
    "flow_grounded_soft_iou",
    "flow_origins",
    "grid_dot",
    "interpolated_pr_auc",
    "mean_over_steps",
    "occupancy_auc",
    "pooled_soft_iou",
    "restrict_target",
    "soft_iou_sums",
    "warp_origin",
]

AUC_THRESHOLDS = 100
"""Thresholds of the occupancy AUC (the benchmark's ``num_thresholds``)."""

Group = Literal["all", "observed", "occluded"]
GROUPS: tuple[str, ...] = ("all", "observed", "occluded")


def check_group(name: str, group: str) -> str:
    """``group`` if one of :data:`GROUPS`, else a ConfigError naming ``name``."""
    if group not in GROUPS:
        raise ConfigError(f"{name}: group must be one of {GROUPS}; got {group!r}")
    return group


def check_occupancy(
    name: str, preds: Tensor, target: Tensor, *, validate: bool = True
) -> tuple[Tensor, Tensor]:
    """A ``(B, T, H, W)`` pair in [0, 1] as floating tensors (ShapeError otherwise; ``validate``:
    also check the values, one device sync)."""
    preds, target = check_pair(name, preds, target, validate_values=False)
    if validate:
        for field, x in (("preds", preds), ("target", target)):
            check_range(name, field, x)
    if preds.ndim != 4:
        raise ShapeError(
            f"{name}: occupancy must be (B, T, H, W) future steps; got {tuple(preds.shape)}"
        )
    return preds, target


def check_range(name: str, field: str, x: Tensor) -> None:
    """ShapeError unless every value of ``x`` is in [0, 1] (one pass: NaN propagates to the
    extrema)."""
    lo, hi = torch.aminmax(x)
    if not (bool(lo >= 0) and bool(hi <= 1)):
        bad = int((~((x >= 0) & (x <= 1))).sum())
        raise ShapeError(
            f"{name}: {bad} of {x.numel()} values of {field} (shape {tuple(x.shape)}) are outside "
            f"[0, 1] or NaN ({int(torch.isnan(x).sum())} NaN); occupancy must be a probability"
        )


def check_flow(
    name: str, field: str, flow: Tensor, occupancy_shape: torch.Size, *, validate: bool = True
) -> Tensor:
    """A finite flow ``(B, T, 2, H, W)`` matching ``occupancy_shape`` ``(B, T, H, W)``
    (``validate``: also check that every value is finite)."""
    b, t, h, w = occupancy_shape
    if not isinstance(flow, Tensor) or tuple(flow.shape) != (b, t, 2, h, w):
        shape = tuple(flow.shape) if isinstance(flow, Tensor) else type(flow).__name__
        raise ShapeError(
            f"{name}: {field} must be (B, T, 2, H, W) = {(b, t, 2, h, w)}; got {shape}"
        )
    flow = flow if flow.dtype in (torch.float32, torch.float64) else flow.float()
    bad = 0
    if validate and not bool(torch.isfinite(torch.stack(torch.aminmax(flow))).all()):
        bad = int((~torch.isfinite(flow)).sum())
    if bad:
        raise ShapeError(f"{name}: {bad} of {flow.numel()} values of {field} are NaN or infinite")
    return flow


def check_observed(name: str, observed: Tensor | None, shape: torch.Size) -> Tensor:
    """The observed mask as bool ``(B, T, H, W)`` (ShapeError when missing or of another shape)."""
    if not isinstance(observed, Tensor) or observed.shape != shape:
        got = tuple(observed.shape) if isinstance(observed, Tensor) else observed
        raise ShapeError(
            f"{name}: the observed / occluded restriction needs the observed mask of shape "
            f"(B, T, H, W) = {tuple(shape)}; got {got}"
        )
    return observed.bool()


def restrict_target(target: Tensor, observed: Tensor | None, group: Group) -> Tensor:
    """The ground truth of one object group: ``target`` on the cells of ``observed`` objects
    (``"observed"``), on the others (``"occluded"``), or unchanged (``"all"``); zero elsewhere.

    Args:
        target: ``(B, T, H, W)`` ground-truth occupancy in [0, 1].
        observed: ``(B, T, H, W)`` bool, the cell belongs to an object visible at the last
            context frame (needed unless ``group == "all"``).
    """
    if group == "all":
        return target
    keep = observed if group == "observed" else ~observed  # type: ignore[operator]
    return target * keep  # a product with the mask: much faster than where on a CPU


def auc_histograms(preds: Tensor, positive: Tensor, n_thresholds: int = AUC_THRESHOLDS) -> Tensor:
    """Per-step histograms of the scores of negative and positive cells over the AUC buckets.

    Bucket ``j`` holds scores in ``(j / (n - 1), (j + 1) / (n - 1)]`` (bucket 0 also holds 0), so
    the cells predicted positive at threshold ``i`` are those of buckets ``>= i``.

    Args:
        preds: ``(B, T, H, W)`` scores in [0, 1].
        positive: ``(B, T, H, W)`` bool ground truth.

    Returns:
        ``(T, 2, n_thresholds)`` float64 counts: ``[:, 0]`` negatives, ``[:, 1]`` positives,
        pooled over the batch and the cells.
    """
    return category_histograms(preds, [positive], n_thresholds)


def category_histograms(
    preds: Tensor, masks: Sequence[Tensor], n_thresholds: int = AUC_THRESHOLDS
) -> Tensor:
    """``(T, len(masks) + 1, n_thresholds)`` float64 counts of the AUC buckets of ``preds``
    ``(B, T, H, W)`` per step and per cell category, a cell's category being the number of the
    bool ``masks`` (same shape) that hold it; see :func:`auc_histograms`."""
    categories = torch.zeros(preds.shape, dtype=torch.int32, device=preds.device)
    for mask in masks:
        categories.add_(mask)
    n_categories = len(masks) + 1
    offsets = bucket_offsets(categories, n_categories, n_thresholds)
    return bucket_histograms(preds, offsets, n_categories, n_thresholds)


def bucket_offsets(categories: Tensor, n_categories: int, n_thresholds: int) -> Tensor:
    """``(B, T, H, W)`` int32 ``t * n_categories * n + category * n - 1``: added to a score's
    bucket + 1 (:func:`bucket_histograms`) it gives the cell's slot of the flattened ``(T,
    n_categories, n)`` histogram. Computed once per ground truth, shared by every prediction
    scored against it.

    Args:
        categories: ``(B, T, H, W)`` integer category of each cell, in ``[0, n_categories)``.
    """
    t, n = categories.shape[1], int(n_thresholds)
    step = torch.arange(t, device=categories.device, dtype=torch.int32) * (n_categories * n) - 1
    return torch.add(step.view(1, t, 1, 1), categories.to(torch.int32), alpha=n)


def bucket_histograms(
    preds: Tensor, offsets: Tensor, n_categories: int, n_thresholds: int = AUC_THRESHOLDS
) -> Tensor:
    """``(T, n_categories, n_thresholds)`` float64 counts of the AUC buckets of ``preds`` ``(B, T,
    H, W)`` per step and cell category, the categories given by :func:`bucket_offsets`; bucket
    ``j`` holds scores in ``(j / (n - 1), (j + 1) / (n - 1)]`` (bucket 0 also holds 0)."""
    t, n = preds.shape[1], int(n_thresholds)
    # bucket + 1 = ceil(p (n - 1)) clamped to [1, n - 1] (exact in float for n <= 2**24)
    index = torch.mul(preds, n - 1).ceil_().clamp_(1, n - 1).to(torch.int32).add_(offsets)
    counts = torch.bincount(index.reshape(-1), minlength=t * n_categories * n)
    return counts.to(torch.float64).reshape(t, n_categories, n)


def interpolated_pr_auc(hist: Tensor) -> Tensor:
    """Area under the precision-recall curve from :func:`auc_histograms` ``(..., 2, n)``.

    Between consecutive thresholds the true positives ``TP`` and the predicted positives
    ``P = TP + FP`` vary linearly, so precision ``TP / P`` is integrated in closed form over
    recall: ``slope * (dTP + intercept * log(P_A / P_B)) / positives`` per interval, with
    ``slope = dTP / dP`` and ``intercept = TP_B - slope * P_B`` (the Keras interpolation); an
    interval without predicted positives adds 0.

    Returns:
        ``(...)`` float64, NaN where there is no positive cell.
    """
    neg, pos = hist[..., 0, :].double(), hist[..., 1, :].double()
    tp = pos.flip(-1).cumsum(-1).flip(-1)
    fp = neg.flip(-1).cumsum(-1).flip(-1)
    positives = tp[..., :1]
    p = tp + fp
    d_tp = tp[..., :-1] - tp[..., 1:]
    d_p = p[..., :-1] - p[..., 1:]
    zero = torch.zeros_like(d_tp)
    slope = torch.where(d_p > 0, d_tp / d_p.clamp_min(1e-300), zero)
    intercept = tp[..., 1:] - slope * p[..., 1:]
    both = (p[..., :-1] > 0) & (p[..., 1:] > 0)
    ratio = torch.where(both, p[..., :-1] / p[..., 1:].clamp_min(1e-300), torch.ones_like(d_p))
    area = slope * (d_tp + intercept * torch.log(ratio))
    auc = (area / positives.clamp_min(1)).sum(-1)
    return torch.where(positives[..., 0] > 0, auc, torch.full_like(auc, math.nan))


def grid_dot(a: Tensor, b: Tensor) -> Tensor:
    """``(B, T)`` ``sum a b`` over each grid of ``(B, T, H, W)`` tensors (a batched dot product:
    no product tensor is formed)."""
    bt, hw = a.shape[0] * a.shape[1], a.shape[2] * a.shape[3]
    # b as the transpose of a (BT, 1, HW) row: the layout BLAS reads fastest here
    dot = torch.bmm(a.reshape(bt, 1, hw), b.reshape(bt, 1, hw).to(a.dtype).mT)
    return dot.reshape(a.shape[:2])


def soft_iou_sums(preds: Tensor, target: Tensor) -> Tensor:
    """``(T, 3)`` float64 ``[sum p g, sum p, sum g]`` per step over the batch and the cells."""
    sums = torch.stack(
        (grid_dot(preds, target), preds.sum((2, 3)), target.sum((2, 3))), dim=-1
    )  # per grid in the input dtype, then float64 across grids
    return sums.double().sum(0)


def flow_epe_sums(pred_flow: Tensor, true_flow: Tensor) -> Tensor:
    """``(T, 2)`` float64 ``[sum of |pred - true|_2 over cells with non-zero true flow, number of
    such cells]`` per step over the batch (flows ``(B, T, 2, H, W)`` in cells)."""
    moving = (true_flow[:, :, 0] != 0) | (true_flow[:, :, 1] != 0)
    # in place on one buffer, masks applied by products: large temporaries and where /
    # masked_fill cost more than the arithmetic on a CPU
    sq = (pred_flow - true_flow).square_()
    err = sq[:, :, 0].add_(sq[:, :, 1]).sqrt_().mul_(moving)
    # per-grid sums in the input dtype, then float64 across grids and batches
    err_sum = err.sum(dim=(2, 3)).double().sum(0)
    return torch.stack((err_sum, moving.sum((0, 2, 3)).double()), dim=-1)


def warp_origin(origin: Tensor, flow: Tensor) -> Tensor:
    """``origin`` sampled along the backward ``flow``: ``out[b, t, y, x] =
    origin[b, t, y + flow_y, x + flow_x]``, bilinear between the four surrounding cells, 0 outside
    the grid (``grid_sample`` with cell centres on the integer coordinates; an integer flow moves
    every value to within float rounding).

    Args:
        origin: ``(B, T, H, W)``; step ``t`` is the occupancy the flow of step ``t`` starts from.
        flow: ``(B, T, 2, H, W)`` backward flow in cells, ``(x, y)``.

    Returns:
        ``(B, T, H, W)`` in the dtype of ``origin``.
    """
    b, t, h, w = origin.shape
    if h < 2 or w < 2:
        raise ShapeError(f"warp_origin: grids must be at least 2 x 2 cells; got {h} x {w}")
    dtype = origin.dtype
    sx, sy = 2.0 / (w - 1), 2.0 / (h - 1)
    # normalised to [-1, 1] with align_corners=True: -1 and 1 are the centres of the end cells
    ys = torch.arange(h, device=flow.device, dtype=dtype).view(h, 1).expand(h, w)
    xs = torch.arange(w, device=flow.device, dtype=dtype).view(1, w).expand(h, w)
    identity = torch.stack((xs * sx - 1.0, ys * sy - 1.0))
    scale = torch.tensor([sx, sy], device=flow.device, dtype=dtype).view(2, 1, 1)
    # computed in the flow's layout, handed to grid_sample as a permuted view: a contiguous
    # (..., H, W, 2) copy costs more than the sampling
    grid = torch.addcmul(identity, flow.to(dtype), scale).permute(0, 1, 3, 4, 2)
    grid = grid.reshape(b * t, h, w, 2)
    out = F.grid_sample(
        origin.reshape(b * t, 1, h, w),
        grid,
        mode="bilinear",
        padding_mode="zeros",
        align_corners=True,
    )
    return out.reshape(b, t, h, w)


def flow_origins(last_context: Tensor, target: Tensor) -> Tensor:
    """The true occupancy each step's flow starts from: the last context frame for step 0, the
    true occupancy of step ``t - 1`` after.

    Args:
        last_context: ``(B, H, W)`` true occupancy of the last observed frame.
        target: ``(B, T, H, W)`` true future occupancy.

    Returns:
        ``(B, T, H, W)``.
    """
    if last_context.shape != target.shape[:1] + target.shape[2:]:
        raise ShapeError(
            f"flow_origins: last_context must be (B, H, W) = "
            f"{tuple(target.shape[:1] + target.shape[2:])}; got {tuple(last_context.shape)}"
        )
    return torch.cat((last_context[:, None].to(target.dtype), target[:, :-1]), dim=1)


def flow_grounded_occupancy(pred_occ: Tensor, pred_flow: Tensor, true_origin_occ: Tensor) -> Tensor:
    """``pred_occ * warp_origin(true_origin_occ, pred_flow)``: occupancy that both the predicted
    occupancy and the predicted flow (applied to the true origin) put there, ``(B, T, H, W)``."""
    return warp_origin(true_origin_occ, pred_flow).clamp_(0.0, 1.0).mul_(pred_occ)


def mean_over_steps(values: Tensor) -> Tensor:
    """Mean of the finite per-step values ``(..., T)`` (the counted steps); NaN where none."""
    ok = torch.isfinite(values)
    total = torch.where(ok, values, torch.zeros_like(values)).sum(-1)
    n = ok.sum(-1)
    return torch.where(n > 0, total / n.clamp_min(1), torch.full_like(total, math.nan))


def _auc_steps(preds: Tensor, target: Tensor, positive_above: float, n_thresholds: int) -> Tensor:
    return interpolated_pr_auc(auc_histograms(preds, target > positive_above, n_thresholds))


def _iou_steps(preds: Tensor, target: Tensor, positive_above: float) -> Tensor:
    s = soft_iou_sums(preds, target)
    iou = s[:, 0] / (s[:, 1] + s[:, 2] - s[:, 0]).clamp_min(1e-300)
    counted = (target > positive_above).any(dim=(0, 2, 3))
    return torch.where(counted, iou, torch.full_like(iou, math.nan))


def check_n_thresholds(name: str, n_thresholds: int) -> int:
    if isinstance(n_thresholds, bool) or not isinstance(n_thresholds, int) or n_thresholds < 3:
        raise ConfigError(f"{name}: n_thresholds must be an int >= 3; got {n_thresholds!r}")
    return n_thresholds


def check_positive_above(name: str, positive_above: float) -> float:
    v = float(positive_above)
    if not (math.isfinite(v) and 0.0 <= v < 1.0):
        raise ConfigError(f"{name}: positive_above must lie in [0, 1); got {positive_above!r}")
    return v


def occupancy_auc(
    preds: Tensor,
    target: Tensor,
    *,
    observed: Tensor | None = None,
    group: Group = "all",
    positive_above: float = 0.0,
    n_thresholds: int = AUC_THRESHOLDS,
    per_step: bool = False,
) -> Tensor:
    """Occupancy AUC: interpolated PR-AUC per step, pooled over the batch, mean over the steps
    whose (restricted) ground truth has a positive cell; higher is better.

    Args:
        preds, target: ``(B, T, H, W)`` predicted / true occupancy in [0, 1].
        observed: ``(B, T, H, W)`` bool mask of observed objects (for ``group`` other than
            ``"all"``): the ground truth is restricted to ``observed`` (``"observed"``) or to the
            rest (``"occluded"``) cells, the prediction is scored on every cell.
        positive_above: a ground-truth cell is positive when it exceeds this (0: any non-zero).
        n_thresholds: thresholds of the curve (100).
        per_step: return the ``(T,)`` per-step values (NaN where not counted) instead.

    Returns:
        float64 scalar (NaN when no step counts), or ``(T,)``.
    """
    name = "occupancy_auc"
    preds, target = check_occupancy(name, preds, target)
    check_group(name, group)
    if group != "all":
        observed = check_observed(name, observed, preds.shape)
    above = check_positive_above(name, positive_above)
    n = check_n_thresholds(name, n_thresholds)
    steps = _auc_steps(preds, restrict_target(target, observed, group), above, n)
    return steps if per_step else mean_over_steps(steps)


def pooled_soft_iou(
    preds: Tensor,
    target: Tensor,
    *,
    observed: Tensor | None = None,
    group: Group = "all",
    positive_above: float = 0.0,
    per_step: bool = False,
) -> Tensor:
    """Soft-IoU ``sum p g / (sum p + sum g - sum p g)`` per step over every cell of the batch,
    mean over the steps whose (restricted) ground truth has a positive cell; higher is better.
    Arguments as :func:`occupancy_auc` (``g`` is the soft ground truth, restricted to the group).
    """
    name = "pooled_soft_iou"
    preds, target = check_occupancy(name, preds, target)
    check_group(name, group)
    if group != "all":
        observed = check_observed(name, observed, preds.shape)
    above = check_positive_above(name, positive_above)
    steps = _iou_steps(preds, restrict_target(target, observed, group), above)
    return steps if per_step else mean_over_steps(steps)


def flow_epe(pred_flow: Tensor, true_flow: Tensor, *, per_step: bool = False) -> Tensor:
    """End-point error: mean ``|pred - true|_2`` (cells) over the cells with non-zero true flow,
    pooled over the batch per step, mean over the steps that have such a cell; lower is better.

    Args:
        pred_flow, true_flow: ``(B, T, 2, H, W)`` backward flows in cells.
        per_step: return the ``(T,)`` per-step values (NaN where no cell moves) instead.
    """
    name = "flow_epe"
    if not isinstance(true_flow, Tensor) or true_flow.ndim != 5 or true_flow.shape[2] != 2:
        got = tuple(true_flow.shape) if isinstance(true_flow, Tensor) else type(true_flow).__name__
        raise ShapeError(f"{name}: true_flow must be (B, T, 2, H, W); got {got}")
    shape = true_flow.shape[:2] + true_flow.shape[3:]
    true_flow = check_flow(name, "true_flow", true_flow, shape)
    pred_flow = check_flow(name, "pred_flow", pred_flow, shape)
    s = flow_epe_sums(pred_flow, true_flow)
    steps = torch.where(
        s[:, 1] > 0, s[:, 0] / s[:, 1].clamp_min(1), torch.full_like(s[:, 0], math.nan)
    )
    return steps if per_step else mean_over_steps(steps)


def _grounded_inputs(
    name: str, pred_occ: Tensor, pred_flow: Tensor, true_origin_occ: Tensor, true_occ: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    pred_occ, true_occ = check_occupancy(name, pred_occ, true_occ)
    origin, _ = check_occupancy(name, true_origin_occ, true_occ)
    pred_flow = check_flow(name, "pred_flow", pred_flow, pred_occ.shape)
    return flow_grounded_occupancy(pred_occ, pred_flow, origin), origin, true_occ


def _origin_gate(steps: Tensor, origin: Tensor, positive_above: float) -> Tensor:
    has_origin = (origin > positive_above).any(dim=(0, 2, 3))
    return torch.where(has_origin, steps, torch.full_like(steps, math.nan))


def flow_grounded_auc(
    pred_occ: Tensor,
    pred_flow: Tensor,
    true_origin_occ: Tensor,
    true_occ: Tensor,
    *,
    positive_above: float = 0.0,
    n_thresholds: int = AUC_THRESHOLDS,
    per_step: bool = False,
) -> Tensor:
    """Flow-grounded AUC: :func:`occupancy_auc` of ``pred_occ * warp(true_origin_occ,
    pred_flow)`` against ``true_occ``; a step counts when both its ground truth and its origin
    have a positive cell; higher is better.

    Args:
        pred_occ, true_occ: ``(B, T, H, W)`` in [0, 1].
        pred_flow: ``(B, T, 2, H, W)`` predicted backward flow in cells.
        true_origin_occ: ``(B, T, H, W)`` the true occupancy of the frame before each step (the
            last context frame for step 0: :func:`flow_origins`).
    """
    name = "flow_grounded_auc"
    above = check_positive_above(name, positive_above)
    n = check_n_thresholds(name, n_thresholds)
    grounded, origin, true_occ = _grounded_inputs(
        name, pred_occ, pred_flow, true_origin_occ, true_occ
    )
    steps = _origin_gate(_auc_steps(grounded, true_occ, above, n), origin, above)
    return steps if per_step else mean_over_steps(steps)


def flow_grounded_soft_iou(
    pred_occ: Tensor,
    pred_flow: Tensor,
    true_origin_occ: Tensor,
    true_occ: Tensor,
    *,
    positive_above: float = 0.0,
    per_step: bool = False,
) -> Tensor:
    """Flow-grounded soft-IoU: :func:`pooled_soft_iou` of the flow-grounded occupancy (see
    :func:`flow_grounded_auc`, same arguments and gating); higher is better."""
    name = "flow_grounded_soft_iou"
    above = check_positive_above(name, positive_above)
    grounded, origin, true_occ = _grounded_inputs(
        name, pred_occ, pred_flow, true_origin_occ, true_occ
    )
    steps = _origin_gate(_iou_steps(grounded, true_occ, above), origin, above)
    return steps if per_step else mean_over_steps(steps)
