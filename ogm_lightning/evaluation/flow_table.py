"""The occupancy-flow table of ``test`` and ``score``: the Waymo occupancy-flow metrics
(:class:`~ogm_lightning.metrics.occupancy_flow.OccupancyFlowMetrics`) of the model, Persistence
(zero flow) and the ego-motion baseline (its flow is the ego motion), scored on the same
sequences as the study's table.

What is scored:

* the ground truth is the **object occupancy** (:func:`object_truth`): the maximum over the
  dynamic classes (vehicle, pedestrian, cyclist) where the data carry them (predicted or
  evaluation-only channels, :func:`~.semantics.semantic_source`), else the occupied category
  (occupancy ``>= 2/3``) of the occupancy channel: the benchmark scores the occupancy of objects,
  not free or unknown space; the cells of the ego footprint (the data set's ``ego``) are left
  out, as object recall leaves out its component;
* the prediction is the row's predicted object occupancy (:func:`predicted_objects`): the maximum
  over its class channels when it predicts the truth's classes, else its occupancy channel;
* flows are the metrics' **backward** flow in cells (the content of cell ``x`` at step ``t``
  came from ``x + f(x)`` at ``t − 1``): the negation of the data set's ``flow`` convention and of
  the warp output's per-step flow (:func:`per_step_flow`). The true flow is kept on the object
  cells of each frame only (the benchmark's flow is the agents'; elsewhere in an ego-centred grid
  it is the ego motion), so the EPE averages over moving object cells;
* a row without a flow (a ``direct`` or ``residual`` backbone) has the occupancy metrics only; a
  data set without a true flow loses the EPE, one without the observed mask the observed /
  occluded split.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from ogm_lightning.channels import OCCUPANCY, OCCUPANCY_THRESHOLDS
from ogm_lightning.errors import ShapeError
from ogm_lightning.metrics.occupancy_flow import FlowTruth, OccupancyFlowMetrics, check_truth
from ogm_lightning.metrics.registry import metric_names
from ogm_lightning.models.ego_motion import ego_motion_flow
from ogm_lightning.report import MetricTable

__all__ = [
    "BASELINE_FLOWS",
    "FLOW_TABLE_STEM",
    "FLOW_TABLE_TITLE",
    "FlowBatch",
    "OccupancyFlowTable",
    "flow_table",
    "object_truth",
    "per_step_flow",
    "predicted_objects",
]

FLOW_TABLE_STEM = "metrics_occupancy_flow"
"""File stem of the occupancy-flow table (``metrics_occupancy_flow.csv`` / ``.md``)."""
FLOW_TABLE_TITLE = "Occupancy flow (Waymo occupancy-flow metrics, object occupancy)"
"""The occupancy-flow table's printed title."""


def _zero_flow(context: Tensor, horizon: int, **_: Any) -> Tensor:
    b, _, _, h, w = context.shape
    return context.new_zeros(b, horizon, 2, h, w)


_EGO_FLOW_OPTIONS = ("channels", "cell_size", "ego_mask")


def _ego_flow(
    context: Tensor, horizon: int, *, poses: Tensor | None = None, **options: Any
) -> Tensor:
    kept = {k: options[k] for k in _EGO_FLOW_OPTIONS if options.get(k) is not None}
    if "ego_mask" in kept:
        kept["ego_mask"] = kept["ego_mask"].to(device=context.device, dtype=torch.bool)
    if "channels" in kept:
        kept["channels"] = list(kept["channels"])
    return ego_motion_flow(context, horizon, poses=poses, **kept)


BASELINE_FLOWS: dict[str, Callable[..., Tensor]] = {
    "persistence": _zero_flow,
    "ego_motion": _ego_flow,
}
"""The backward flow ``(B, horizon, 2, H, W)`` of each registered baseline that has a row in the
occupancy-flow table, called as the baseline is (``context, horizon, *, poses, **options``)."""


@dataclass
class FlowBatch:
    """The inputs of the occupancy-flow table for one batch of future frames.

    Attributes:
        truth: ``(B, S, H, W)`` object occupancy of the future frames in [0, 1].
        origin: ``(B, H, W)`` object occupancy of the last context frame.
        pred_flow: ``(B, S, 2, H, W)`` the model's backward flow in cells, or ``None``.
        true_flow: ``(B, S, 2, H, W)`` the true backward flow in cells, or ``None``.
        observed: ``(B, S, H, W)`` bool cells of objects seen in the last context frame, or
            ``None``.
    """

    truth: Tensor
    origin: Tensor
    pred_flow: Tensor | None = None
    true_flow: Tensor | None = None
    observed: Tensor | None = None
    _checked: dict[tuple[int, bool], FlowTruth] = field(
        default_factory=dict, repr=False, compare=False
    )

    @classmethod
    def from_sequence(
        cls,
        truth: Tensor,
        *,
        pred_flow: Tensor | None = None,
        true_flow: Tensor | None = None,
        observed: Tensor | None = None,
    ) -> FlowBatch:
        """From the data's conventions: ``truth (B, 1 + S, H, W)`` object occupancy of the last
        context frame and the ``S`` future frames; ``pred_flow`` / ``true_flow`` ``(B, S, 2, H,
        W)`` per-step flows in the data set's convention (the point under cell ``c`` lay at
        ``c − flow`` one frame before); ``observed (B, S, H, W)`` codes (0 none, 1 observed, 2
        occluded)."""
        fut = truth[:, 1:]
        kept = None
        if true_flow is not None:
            kept = torch.where((fut > 0).unsqueeze(2), -true_flow.to(fut.dtype), 0.0)
        return cls(
            truth=fut,
            origin=truth[:, 0],
            pred_flow=None if pred_flow is None else -pred_flow.to(fut.dtype),
            true_flow=kept,
            observed=None if observed is None else observed == 1,
        )

    def metric_truth(self, steps: int, validate: bool = True) -> FlowTruth:
        """The checked ground truth of the first ``steps`` steps
        (:func:`~ogm_lightning.metrics.occupancy_flow.check_truth`: the true occupancy, the
        origin of each step, the true flow and the observed mask the batch holds), built once
        and shared by every row scored on this batch."""
        key = (int(steps), bool(validate))
        if key not in self._checked:
            origin = torch.cat((self.origin[:, None], self.truth[:, : steps - 1]), dim=1)
            self._checked[key] = check_truth(
                "occupancy-flow table",
                steps,
                self.truth,
                observed=self.observed,
                true_flow=self.true_flow,
                origin=origin,
                needs=self.available(False),
                grounded=True,
                validate=validate,
            )
        return self._checked[key]

    def available(self, pred_flow: bool) -> tuple[str, ...]:
        """The :data:`~ogm_lightning.metrics.occupancy_flow.FLOW_INPUTS` this batch gives a row
        (``pred_flow``: the row has a flow)."""
        out = []
        if pred_flow:
            out.append("pred_flow")
        if self.true_flow is not None:
            out.append("true_flow")
        if self.observed is not None:
            out.append("observed")
        return tuple(out)


def object_truth(
    places: Sequence[tuple[str, int]], channels: Sequence[str], target: Tensor, extra: Tensor | None
) -> Tensor:
    """``(B, T, H, W)`` object occupancy: the maximum over the classes at ``places``
    (:func:`~.semantics.semantic_source` of the target and evaluation-only channels) of
    ``target (B, T, C, H, W)`` / ``extra (B, T, C_eval, H, W)``, else the occupied category
    (``>= 2/3``, as 0 / 1) of the occupancy channel of ``target``.

    Raises:
        ShapeError: no class place and no occupancy channel.
    """
    if places:
        parts = [(target if where == "target" else extra)[:, :, i] for where, i in places]
        return torch.stack(parts, dim=2).amax(dim=2)
    names = list(channels)
    if OCCUPANCY not in names:
        raise ShapeError(f"the occupancy-flow table needs the occupancy channel, got {names}")
    occ = target[:, :, names.index(OCCUPANCY)]
    return (occ >= OCCUPANCY_THRESHOLDS[1]).to(occ.dtype)


def predicted_objects(
    places: Sequence[tuple[str, int]],
    truth_channels: Sequence[str],
    channels: Sequence[str],
    preds: Tensor,
) -> Tensor | None:
    """``(B, T, H, W)`` predicted object occupancy of ``preds (B, T, C, H, W)`` (channels
    ``channels``): the maximum over the truth's classes when every one of them is among
    ``channels``, else the occupancy channel; ``None`` without either. ``places`` and
    ``truth_channels`` are those of :func:`object_truth` (the classes are named by
    ``truth_channels[i]`` for the ``("target", i)`` places)."""
    names = list(channels)
    classes = [truth_channels[i] for where, i in places if where == "target"]
    if places and len(classes) == len(places) and all(c in names for c in classes):
        return preds[:, :, [names.index(c) for c in classes]].amax(dim=2)
    if OCCUPANCY in names:
        return preds[:, :, names.index(OCCUPANCY)]
    return None


def _sample(values: Tensor, points: Tensor) -> Tensor:
    """``values (N, 2, H, W)`` read bilinearly at absolute ``(col, row)`` positions ``points (N, 2,
    H, W)``, the border repeated outside."""
    h, w = values.shape[-2:]
    scale = points.new_tensor([2.0 / max(w - 1, 1), 2.0 / max(h - 1, 1)]).view(1, 2, 1, 1)
    # normalised in the points' layout and handed over as a permuted (N, H, W, 2) view: a
    # contiguous copy costs more than the sampling
    grid = (points * scale - 1.0).permute(0, 2, 3, 1)
    return F.grid_sample(values, grid, mode="bilinear", padding_mode="border", align_corners=True)


def per_step_flow(cumulative: Tensor, iterations: int = 4) -> Tensor:
    """The per-step flow ``(B, S, 2, H, W)`` of the warp output's accumulated flow.

    ``cumulative[:, k]`` is :attr:`~ogm_lightning.models.rollout.Rollout.warp_flow` at future
    step ``k``: ``D_k(x) = x − s_k(x)``, ``s_k(x)`` the anchor-frame cell (the last context
    frame) that frame ``k`` reads at cell ``x``, channels ``(col, row)``. The result is in the
    data set's ``flow`` convention: ``F_k(x) = x − y`` with ``y`` the cell of frame ``k − 1`` that
    reads the same anchor point, ``y − D_{k−1}(y) = s_k(x)`` (``D_{−1} = 0``), solved by
    ``iterations`` fixed-point steps with bilinear reads of ``D_{k−1}`` (exact for a flow
    constant in space); every step is solved at once (one batch of ``B (S − 1)`` grids).

    Args:
        cumulative: ``(B, S, 2, H, W)`` in cells.
    """
    if cumulative.dim() != 5 or cumulative.shape[2] != 2:
        raise ShapeError(f"warp flow must be (B, S, 2, H, W), got {tuple(cumulative.shape)}")
    b, s, _, h, w = cumulative.shape
    if s == 1:
        return cumulative.clone()
    cols = torch.arange(w, dtype=cumulative.dtype, device=cumulative.device).view(1, w).expand(h, w)
    rows = torch.arange(h, dtype=cumulative.dtype, device=cumulative.device).view(h, 1).expand(h, w)
    pos = torch.stack((cols, rows))
    source = (pos - cumulative[:, 1:]).reshape(b * (s - 1), 2, h, w)
    prev = cumulative[:, :-1].reshape(b * (s - 1), 2, h, w)
    y = source + prev
    for _ in range(iterations):
        y = _sample(prev, y).add_(source)
    return torch.cat((cumulative[:, :1], (pos - y).reshape(b, s - 1, 2, h, w)), dim=1)


class OccupancyFlowTable:
    """The occupancy-flow metrics of the model and of the baselines with a flow, per test part.

    Args:
        horizons: ``{part: horizons}`` of the test parts (``"short"``, ``"long"``), as
            :class:`~.evaluator.TestEvaluator` splits them; a part without horizons is skipped.
        baselines: the evaluator's baselines; those of :data:`BASELINE_FLOWS` get a row.
        validate_args: check the inputs' ranges.
        device: where the metric states live.
        metric_options: more options of :class:`OccupancyFlowMetrics` (``sync_on_compute``).

    Each row's metrics are built on its first batch, with the inputs that batch provides
    (:meth:`FlowBatch.available`).
    """

    def __init__(
        self,
        horizons: Mapping[str, Sequence[int]],
        *,
        baselines: Sequence[str] = (),
        validate_args: bool = True,
        device: torch.device | str | None = None,
        **metric_options: Any,
    ) -> None:
        self.horizons = {p: list(h) for p, h in horizons.items() if h}
        self.baselines = [b for b in baselines if b in BASELINE_FLOWS]
        self.validate_args = bool(validate_args)
        self.device = device
        self.metric_options = dict(metric_options)
        self.rows: dict[str, dict[str, OccupancyFlowMetrics]] = {}

    def _metrics(self, row: str, part: str, available: tuple[str, ...]) -> OccupancyFlowMetrics:
        parts = self.rows.setdefault(row, {})
        if part not in parts:
            hs = self.horizons[part]
            m = OccupancyFlowMetrics(
                horizons=hs,
                steps=max(hs),
                available=available,
                validate_args=self.validate_args,
                **self.metric_options,
            )
            parts[part] = m.to(self.device) if self.device is not None else m
        return parts[part]

    def update(
        self,
        row: str,
        part: str,
        preds: Tensor,
        batch: FlowBatch,
        pred_flow: Tensor | None,
    ) -> None:
        """Add one batch of row ``row``: ``preds (B, S, H, W)`` its predicted object occupancy,
        ``pred_flow (B, S, 2, H, W)`` its backward flow (or ``None``)."""
        if part not in self.horizons:
            return
        metric = self._metrics(row, part, batch.available(pred_flow is not None))
        steps = metric.steps
        metric.update(
            preds[:, :steps],
            batch.metric_truth(steps, self.validate_args),
            pred_flow=None if pred_flow is None else pred_flow[:, :steps],
        )

    def results(self) -> dict[str, dict[str, Any]]:
        """``{row: result}`` in row order, each the union of its parts' horizons (the long
        part's per-step curves); a collective under DDP."""
        out: dict[str, dict[str, Any]] = {}
        for row, parts in self.rows.items():
            merged: dict[str, Any] = {}
            for part in ("short", "long"):
                if part in parts:
                    for key, value in parts[part].compute().items():
                        if isinstance(value, dict):
                            merged.setdefault(key, {}).update(value)
                        else:
                            merged[key] = value
            out[row] = merged
        return out


def flow_table(results: Mapping[str, Mapping[str, Any]]) -> MetricTable | None:
    """The occupancy-flow table of :meth:`OccupancyFlowTable.results` (``None`` when empty)."""
    present = {m for r in results.values() for (_, _, m) in r.get("horizons", {})}
    names = [m for m in metric_names("occupancy_flow") if m in present]
    if not names:
        return None
    return MetricTable.from_results(results, metrics=names)  # type: ignore[arg-type]
