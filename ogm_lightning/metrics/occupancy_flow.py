"""The occupancy-flow metrics (Waymo Open Dataset occupancy and flow challenge) as torchmetrics.

Each metric keeps per-step sums over every cell seen (:class:`StepKernel`): the AUC's
histograms of negative and positive scores over its thresholds, the soft-IoU's three sums, the
EPE's error sum and moving-cell count, each with the counts that decide whether a step is
counted. All states are sums (``dist_reduce_fx="sum"``), so accumulating batch by batch, or on
several ranks, gives the value of one pass over all the data, exactly.

A step's value is computed from its sums pooled over the whole data set seen (the functional
forms of :mod:`.functional_flow` pool over one batch); a step counts when its ground truth holds
a positive cell anywhere in that data; the value is the mean over the counted steps.

* Single metrics: :class:`OccupancyAUC`, :class:`PooledSoftIoU`, :class:`FlowEPE`,
  :class:`FlowGroundedAUC`, :class:`FlowGroundedSoftIoU`; ``compute()`` ->
  ``{"value", "steps", "n"}`` (mean over counted steps, ``(steps,)`` per-step values with NaN
  where not counted, number of counted steps).
* :class:`OccupancyFlowMetrics`: the registry's ``"occupancy_flow"`` table in one ``Metric``
  (inputs checked once, the warp shared), skipping the metrics whose inputs the data or the model
  do not provide (:attr:`~ogm_lightning.metrics.registry.MetricInfo.needs`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.channels import OCCUPANCY
from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics import functional_flow as FF
from ogm_lightning.metrics.functional_flow import AUC_THRESHOLDS, Group

__all__ = [
    "FLOW_INPUTS",
    "FlowEPE",
    "FlowGroundedAUC",
    "FlowGroundedSoftIoU",
    "FlowInputs",
    "FlowOptions",
    "OccupancyAUC",
    "OccupancyFlowMetrics",
    "PooledSoftIoU",
    "StepKernel",
]

_F64 = torch.float64

FLOW_INPUTS: tuple[str, ...] = ("pred_flow", "true_flow", "observed")
"""What a metric can need beyond the occupancy pair (``MetricInfo.needs``): the model's flow,
the data's true flow, the data's observed mask."""


@dataclass(frozen=True)
class FlowOptions:
    """Options the occupancy-flow kernels read.

    Attributes:
        positive_above: a ground-truth (and origin) cell is positive above this value (0: any
            non-zero cell, the benchmark's rule).
        n_thresholds: thresholds of the AUC curve (the benchmark's 100).
    """

    positive_above: float = 0.0
    n_thresholds: int = AUC_THRESHOLDS


@dataclass
class FlowInputs:
    """One batch of checked inputs, shared by the kernels (the warp is computed once).

    Attributes:
        preds, target: ``(B, T, H, W)`` predicted / true occupancy in [0, 1].
        observed: ``(B, T, H, W)`` bool observed-object mask, or ``None``.
        pred_flow, true_flow: ``(B, T, 2, H, W)`` backward flows in cells, or ``None``.
        origin: ``(B, T, H, W)`` true occupancy of the frame before each step, or ``None``.
    """

    preds: Tensor
    target: Tensor
    observed: Tensor | None = None
    pred_flow: Tensor | None = None
    true_flow: Tensor | None = None
    origin: Tensor | None = None
    _cache: dict[Any, Tensor] = field(default_factory=dict, repr=False)

    def scores(self, grounded: bool) -> Tensor:
        """The predicted occupancy, or the flow-grounded one ``(B, T, H, W)`` (computed once)."""
        if not grounded:
            return self.preds
        if "grounded" not in self._cache:
            assert self.pred_flow is not None and self.origin is not None
            self._cache["grounded"] = FF.flow_grounded_occupancy(
                self.preds, self.pred_flow, self.origin
            )
        return self._cache["grounded"]

    def _split(self, above: float) -> tuple[Tensor, Tensor | None]:
        """Positive ground-truth cells, and the observed mask (``None``: no mask given)."""
        key = ("positive", above)
        if key not in self._cache:
            self._cache[key] = self.target > above
        return self._cache[key], self.observed

    def histograms(self, grounded: bool, above: float, n: int) -> Tensor:
        """``(T, 3, n)`` AUC bucket counts of negative, observed-positive and occluded-positive
        cells (every positive counts as observed without a mask), computed once per batch."""
        key = ("hist", grounded, above, n)
        if key not in self._cache:
            positive, observed = self._split(above)
            masks = [positive] if observed is None else [positive, positive & ~observed]
            hist = FF.category_histograms(self.scores(grounded), masks, n)
            if observed is None:
                hist = torch.cat((hist, torch.zeros_like(hist[:, :1])), dim=1)
            self._cache[key] = hist
        return self._cache[key]

    def positives(self, above: float, n: int) -> Tensor:
        """``(T, 2)`` positive cells of the observed and the occluded objects per step."""
        return self.histograms(False, above, n)[:, 1:].sum(-1)

    def origin_hits(self, above: float) -> Tensor:
        """``(T, 1)`` 1 where the batch's origin has a positive cell at that step, else 0."""
        key = ("origin", above)
        if key not in self._cache:
            assert self.origin is not None
            hit = self.origin.amax(dim=(0, 2, 3)) > above
            self._cache[key] = hit.to(_F64)[:, None]
        return self._cache[key]

    def iou_sums(self, grounded: bool, above: float, n: int, group: Group) -> Tensor:
        """``(T, 4)`` ``[sum p g, sum p, sum g, positive cells]`` of one group, the shared parts
        computed once per batch."""
        key = ("iou", grounded, above)
        if key not in self._cache:
            p, g = self.scores(grounded), self.target
            pos = self.positives(above, n).sum(-1, keepdim=True)
            self._cache[key] = torch.cat((FF.soft_iou_sums(p, g), pos), dim=-1)
        all_ = self._cache[key]
        if group == "all":
            return all_
        key = ("iou_observed", grounded, above)
        if key not in self._cache:
            assert self.observed is not None
            p, g_obs = self.scores(grounded), self.target * self.observed
            self._cache[key] = torch.stack(
                (
                    FF.grid_dot(p, g_obs).double().sum(0),
                    all_[:, 1],  # the prediction is scored on every cell
                    g_obs.sum((2, 3)).double().sum(0),
                    self.positives(above, n)[:, 0],
                ),
                dim=-1,
            )
        obs = self._cache[key]
        if group == "observed":
            return obs
        occ = all_ - obs
        occ[:, 1] = all_[:, 1]
        return occ


class StepKernel:
    """Interface: ``size`` additive statistics per step, then a per-step value."""

    size: int = 0
    #: inputs beyond (preds, target) that :meth:`step_stats` reads (:data:`FLOW_INPUTS`)
    needs: tuple[str, ...] = ()
    #: True when the flow-grounded occupancy (and so the origin) is read
    grounded: bool = False

    def step_stats(self, x: FlowInputs) -> Tensor:
        """``(T, size)`` float64 sums over the batch and the cells."""
        raise NotImplementedError

    def reduce(self, stats: Tensor) -> Tensor:
        """``(..., size)`` summed statistics -> ``(...)`` float64 value, NaN where not counted."""
        raise NotImplementedError


def _nan_unless(ok: Tensor, value: Tensor) -> Tensor:
    return torch.where(ok, value, torch.full_like(value, math.nan))


class AUCKernel(StepKernel):
    """Histograms ``(2 n)`` of negative then positive scores (+ the number of batches whose origin
    has a positive cell, when grounded)."""

    def __init__(self, options: FlowOptions, group: Group = "all", grounded: bool = False) -> None:
        self.above, self.n = options.positive_above, options.n_thresholds
        self.group, self.grounded = group, grounded
        self.size = 2 * self.n + (1 if grounded else 0)
        self.needs = ("pred_flow",) if grounded else (() if group == "all" else ("observed",))

    def step_stats(self, x: FlowInputs) -> Tensor:
        h = x.histograms(self.grounded, self.above, self.n)  # negatives, observed, occluded
        neg, obs, occ = h[:, 0], h[:, 1], h[:, 2]
        if self.group == "all":
            pair = (neg, obs + occ)
        elif self.group == "observed":
            pair = (neg + occ, obs)
        else:
            pair = (neg + obs, occ)
        hist = torch.cat(pair, dim=-1)
        if self.grounded:
            hist = torch.cat((hist, x.origin_hits(self.above)), dim=-1)
        return hist

    def reduce(self, stats: Tensor) -> Tensor:
        hist = stats[..., : 2 * self.n].reshape(*stats.shape[:-1], 2, self.n)
        auc = FF.interpolated_pr_auc(hist)  # NaN without positives
        return _nan_unless(stats[..., -1] > 0, auc) if self.grounded else auc


class SoftIoUKernel(StepKernel):
    """``[sum p g, sum p, sum g, positive cells]`` (+ the number of batches whose origin has a
    positive cell, when grounded)."""

    def __init__(self, options: FlowOptions, group: Group = "all", grounded: bool = False) -> None:
        self.above, self.n = options.positive_above, options.n_thresholds
        self.group, self.grounded = group, grounded
        self.size = 4 + (1 if grounded else 0)
        self.needs = ("pred_flow",) if grounded else (() if group == "all" else ("observed",))

    def step_stats(self, x: FlowInputs) -> Tensor:
        parts = [x.iou_sums(self.grounded, self.above, self.n, self.group)]
        if self.grounded:
            parts.append(x.origin_hits(self.above))
        return torch.cat(parts, dim=-1)

    def reduce(self, stats: Tensor) -> Tensor:
        inter, p, g = stats[..., 0], stats[..., 1], stats[..., 2]
        iou = inter / (p + g - inter).clamp_min(1e-300)
        ok = stats[..., 3] > 0
        if self.grounded:
            ok = ok & (stats[..., 4] > 0)
        return _nan_unless(ok, iou)


class EPEKernel(StepKernel):
    """``[sum of end-point errors over moving cells, moving cells]``."""

    size = 2
    needs = ("pred_flow", "true_flow")

    def __init__(self, options: FlowOptions | None = None) -> None:
        del options  # the EPE has no option

    def step_stats(self, x: FlowInputs) -> Tensor:
        assert x.pred_flow is not None and x.true_flow is not None
        return FF.flow_epe_sums(x.pred_flow, x.true_flow)

    def reduce(self, stats: Tensor) -> Tensor:
        return _nan_unless(stats[..., 1] > 0, stats[..., 0] / stats[..., 1].clamp_min(1))


def _check_steps(name: str, steps: int) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"{name}: steps must be a positive int; got {steps!r}")
    return steps


def _options(name: str, positive_above: float, n_thresholds: int) -> FlowOptions:
    return FlowOptions(
        FF.check_positive_above(name, positive_above), FF.check_n_thresholds(name, n_thresholds)
    )


def _leading(name: str, x: Tensor, steps: int, field: str) -> Tensor:
    if not isinstance(x, Tensor):
        return x  # the shape checks name it
    if x.ndim < 2 or x.shape[1] < steps:
        raise ShapeError(
            f"{name}: {field} holds {x.shape[1] if x.ndim >= 2 else 0} steps (shape "
            f"{tuple(x.shape)}), the metric was built for {steps}"
        )
    return x[:, :steps]


def check_inputs(
    name: str,
    steps: int,
    preds: Tensor,
    target: Tensor,
    *,
    observed: Tensor | None = None,
    pred_flow: Tensor | None = None,
    true_flow: Tensor | None = None,
    origin: Tensor | None = None,
    needs: Sequence[str] = (),
    grounded: bool = False,
    validate: bool = True,
) -> FlowInputs:
    """Check one batch (the first ``steps`` steps are used) and bundle it for the kernels.

    Raises:
        ShapeError: a missing input the metrics need, wrong shapes, values outside [0, 1], NaN.
    """
    preds, target = FF.check_occupancy(name, preds, target, validate=validate)
    preds, target = _leading(name, preds, steps, "preds"), _leading(name, target, steps, "target")
    shape = preds.shape
    x = FlowInputs(preds, target)
    if "observed" in needs:
        if observed is None:
            raise ShapeError(f"{name}: the observed / occluded metrics need the observed mask")
        x.observed = FF.check_observed(name, _leading(name, observed, steps, "observed"), shape)
    for field_name, value in (("pred_flow", pred_flow), ("true_flow", true_flow)):
        if field_name in needs:
            if value is None:
                raise ShapeError(f"{name}: the flow metrics need {field_name} (B, T, 2, H, W)")
            value = _leading(name, value, steps, field_name)
            checked = FF.check_flow(name, field_name, value, shape, validate=validate)
            setattr(x, field_name, checked)
    if grounded:
        if origin is None:
            raise ShapeError(
                f"{name}: the flow-grounded metrics need the origin occupancy (B, T, H, W) "
                "(flow_origins(last context frame, target))"
            )
        origin = _leading(name, origin, steps, "origin")
        x.origin, _ = FF.check_occupancy(name, origin, target, validate=validate)
    return x


class StepPooledMetric(Metric):
    """Base class: one :class:`StepKernel`, its per-step sums over every cell seen."""

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool = True
    stats: Tensor

    def __init__(self, kernel: StepKernel, steps: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.steps = _check_steps(type(self).__name__, steps)
        self.kernel = kernel
        self.add_state(
            "stats", torch.zeros(self.steps, kernel.size, dtype=_F64), dist_reduce_fx="sum"
        )

    def _add(self, x: FlowInputs) -> None:
        self.stats += self.kernel.step_stats(x)

    def compute(self) -> dict[str, Tensor]:
        """``{"value": mean over counted steps, "steps": (steps,) values (NaN: not counted),
        "n": counted steps}``."""
        steps = self.kernel.reduce(self.stats)
        return {
            "value": FF.mean_over_steps(steps),
            "steps": steps,
            "n": torch.isfinite(steps).sum().to(_F64),
        }


class OccupancyAUC(StepPooledMetric):
    """Occupancy AUC (interpolated PR-AUC at 100 thresholds), per step over all cells seen,
    mean over the steps with ground-truth occupancy; higher is better.

    Args:
        steps: future steps scored (the first ``steps`` of every update).
        group: ``"all"``, or ``"observed"`` / ``"occluded"``: the ground truth restricted to the
            objects visible at the last context frame / the others (``update(..., observed=)``).
        positive_above, n_thresholds: see :class:`FlowOptions`.

    ``update(preds, target, observed=None)`` with ``(B, T, H, W)`` occupancy in [0, 1].
    """

    higher_is_better = True

    def __init__(
        self,
        steps: int,
        *,
        group: Group = "all",
        positive_above: float = 0.0,
        n_thresholds: int = AUC_THRESHOLDS,
        **kwargs: Any,
    ) -> None:
        name = type(self).__name__
        opts = _options(name, positive_above, n_thresholds)
        super().__init__(AUCKernel(opts, FF.check_group(name, group)), steps, **kwargs)  # type: ignore[arg-type]

    def update(self, preds: Tensor, target: Tensor, observed: Tensor | None = None) -> None:
        """Add a batch ``(B, T, H, W)`` (``observed`` for the observed / occluded groups)."""
        self._add(
            check_inputs(
                type(self).__name__,
                self.steps,
                preds,
                target,
                observed=observed,
                needs=self.kernel.needs,
            )
        )


class PooledSoftIoU(StepPooledMetric):
    """Soft-IoU ``sum p g / (sum p + sum g - sum p g)`` per step over all cells seen, mean over
    the steps with ground-truth occupancy; higher is better. Arguments as :class:`OccupancyAUC`
    (``n_thresholds`` aside)."""

    higher_is_better = True

    def __init__(
        self, steps: int, *, group: Group = "all", positive_above: float = 0.0, **kwargs: Any
    ) -> None:
        name = type(self).__name__
        opts = _options(name, positive_above, AUC_THRESHOLDS)
        super().__init__(SoftIoUKernel(opts, FF.check_group(name, group)), steps, **kwargs)  # type: ignore[arg-type]

    def update(self, preds: Tensor, target: Tensor, observed: Tensor | None = None) -> None:
        """Add a batch ``(B, T, H, W)`` (``observed`` for the observed / occluded groups)."""
        self._add(
            check_inputs(
                type(self).__name__,
                self.steps,
                preds,
                target,
                observed=observed,
                needs=self.kernel.needs,
            )
        )


class FlowEPE(StepPooledMetric):
    """End-point error (cells) of the backward flow over the cells with non-zero true flow, per
    step over all cells seen, mean over the steps with such cells; lower is better.

    ``update(pred_flow, true_flow)`` with ``(B, T, 2, H, W)`` flows in cells.
    """

    higher_is_better = False

    def __init__(self, steps: int, **kwargs: Any) -> None:
        super().__init__(EPEKernel(), steps, **kwargs)

    def update(self, pred_flow: Tensor, true_flow: Tensor) -> None:
        """Add a batch of flows ``(B, T, 2, H, W)``."""
        name = type(self).__name__
        if not isinstance(true_flow, Tensor) or true_flow.ndim != 5 or true_flow.shape[2] != 2:
            got = tuple(true_flow.shape) if isinstance(true_flow, Tensor) else true_flow
            raise ShapeError(f"{name}: true_flow must be (B, T, 2, H, W); got {got}")
        true_flow = _leading(name, true_flow, self.steps, "true_flow")
        shape = true_flow[:, :, 0].shape
        x = FlowInputs(true_flow[:, :, 0], true_flow[:, :, 0])  # the EPE reads the flows only
        x.true_flow = FF.check_flow(name, "true_flow", true_flow, shape)
        x.pred_flow = FF.check_flow(
            name, "pred_flow", _leading(name, pred_flow, self.steps, "pred_flow"), shape
        )
        self._add(x)


class _Grounded(StepPooledMetric):
    def update(
        self, pred_occ: Tensor, pred_flow: Tensor, true_origin_occ: Tensor, true_occ: Tensor
    ) -> None:
        """Add a batch: occupancies ``(B, T, H, W)``, predicted backward flow ``(B, T, 2, H, W)``."""
        self._add(
            check_inputs(
                type(self).__name__,
                self.steps,
                pred_occ,
                true_occ,
                pred_flow=pred_flow,
                origin=true_origin_occ,
                needs=self.kernel.needs,
                grounded=True,
            )
        )


class FlowGroundedAUC(_Grounded):
    """AUC of the flow-grounded occupancy ``pred_occ * warp(true_origin_occ, pred_flow)``
    against ``true_occ`` (see :func:`~.functional_flow.flow_grounded_auc`); higher is better.

    ``update(pred_occ, pred_flow, true_origin_occ, true_occ)``.
    """

    higher_is_better = True

    def __init__(
        self,
        steps: int,
        *,
        positive_above: float = 0.0,
        n_thresholds: int = AUC_THRESHOLDS,
        **kwargs: Any,
    ) -> None:
        opts = _options(type(self).__name__, positive_above, n_thresholds)
        super().__init__(AUCKernel(opts, grounded=True), steps, **kwargs)


class FlowGroundedSoftIoU(_Grounded):
    """Soft-IoU of the flow-grounded occupancy (see :class:`FlowGroundedAUC`); higher is better.

    ``update(pred_occ, pred_flow, true_origin_occ, true_occ)``.
    """

    higher_is_better = True

    def __init__(self, steps: int, *, positive_above: float = 0.0, **kwargs: Any) -> None:
        opts = _options(type(self).__name__, positive_above, AUC_THRESHOLDS)
        super().__init__(SoftIoUKernel(opts, grounded=True), steps, **kwargs)


Result = dict[str, dict[Any, Any]]


class OccupancyFlowMetrics(Metric):
    """The registry's occupancy-flow metrics (table ``"occupancy_flow"``) of the occupancy
    channel, per horizon and per step, in one ``Metric``.

    Args:
        horizons: numbers of leading future steps averaged over (each horizon's value is the
            mean of the per-step values of its counted steps).
        steps: per-step curves over the first ``steps`` steps (default ``max(horizons)``).
        metrics: registry names (default ``None``: every ``"occupancy_flow"`` metric).
        available: which of :data:`FLOW_INPUTS` the model and the data provide; a metric that
            needs another (:attr:`~ogm_lightning.metrics.registry.MetricInfo.needs`) is left
            out and listed in :attr:`skipped` (a backbone without a flow, a data set without a
            true flow or observed mask).
        positive_above, n_thresholds: see :class:`FlowOptions`.
        validate_args: check the [0, 1] range and NaN of every input.

    ``update(preds, target, *, origin=None, pred_flow=None, true_flow=None, observed=None)``:
    ``preds`` / ``target`` ``(B, T, H, W)`` predicted / true occupancy; ``origin`` the true
    occupancy of the frame before each step (:func:`~.functional_flow.flow_origins`, for the
    flow-grounded metrics); flows ``(B, T, 2, H, W)`` backward in cells; ``observed`` ``(B, T, H,
    W)`` bool. Only the inputs of the kept metrics are read.

    ``compute()`` has the layout of :class:`~ogm_lightning.metrics.OGMMetricCollection`'s, so
    that :class:`~ogm_lightning.report.MetricTable` renders it::

        {"horizons": {(h, "occupancy", m): {"mean", "std", "value", "n"}},
         "steps": {("occupancy", m): {"mean", "std", "value", "n"}},  # (steps,) each
         "groups": {}, "group_steps": {}, "reliability": {}}

    with ``mean == value`` the pooled value (mean over counted steps), ``std`` NaN (pooled over
    cells: no spread over sequences) and ``n`` the number of counted steps.
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better = None  # mixed: see each MetricInfo.higher_is_better

    def __init__(
        self,
        *,
        horizons: Sequence[int] = (5, 15),
        steps: int | None = None,
        metrics: Sequence[str] | None = None,
        available: Sequence[str] = FLOW_INPUTS,
        positive_above: float = 0.0,
        n_thresholds: int = AUC_THRESHOLDS,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        from ogm_lightning.metrics.registry import METRICS, metric_names

        super().__init__(**kwargs)
        name = type(self).__name__
        hs = [int(h) for h in horizons]
        if any(h < 1 for h in hs) or len(set(hs)) != len(hs):
            raise ConfigError(
                f"{name}: horizons must be distinct positive ints; got {list(horizons)}"
            )
        self.horizons = tuple(sorted(hs))
        self.steps = int(steps) if steps is not None else (max(self.horizons) if hs else 0)
        if self.steps < max(self.horizons, default=1):
            raise ConfigError(
                f"{name}: steps ({self.steps}) must cover the longest horizon {list(self.horizons)}"
            )
        bad = [a for a in available if a not in FLOW_INPUTS]
        if bad:
            raise ConfigError(
                f"{name}: available names unknown inputs {bad}; valid: {list(FLOW_INPUTS)}"
            )
        self.available = tuple(available)
        table = metric_names("occupancy_flow")
        wanted = (
            list(table)
            if metrics is None
            else [metrics]
            if isinstance(metrics, str)
            else list(metrics)
        )
        unknown = [m for m in wanted if m not in METRICS]
        if unknown:
            raise ConfigError(f"{name}: unknown metrics {unknown}; valid: {list(table)}")
        self.options = _options(name, positive_above, n_thresholds)
        self.skipped: dict[str, tuple[str, ...]] = {}
        self._kernels: dict[str, StepKernel] = {}
        for m in table:  # the registry's order
            if m not in wanted:
                continue
            info = METRICS[m]
            assert info.step_kernel is not None
            missing = tuple(n for n in info.needs if n not in self.available)
            if missing:
                self.skipped[m] = missing
                continue
            self._kernels[m] = info.step_kernel(self.options)
        self.metric_names = tuple(self._kernels)
        self.needs = tuple(
            n for n in FLOW_INPUTS if any(n in k.needs for k in self._kernels.values())
        )
        self.grounded = any(k.grounded for k in self._kernels.values())
        self.validate_args = bool(validate_args)
        for m, kernel in self._kernels.items():
            self.add_state(
                f"{m}_stats", torch.zeros(self.steps, kernel.size, dtype=_F64), dist_reduce_fx="sum"
            )

    def update(
        self,
        preds: Tensor,
        target: Tensor,
        *,
        origin: Tensor | None = None,
        pred_flow: Tensor | None = None,
        true_flow: Tensor | None = None,
        observed: Tensor | None = None,
    ) -> None:
        """Add a batch (see class doc); inputs no kept metric needs are ignored."""
        if not self._kernels:
            return
        x = check_inputs(
            type(self).__name__,
            self.steps,
            preds,
            target,
            observed=observed,
            pred_flow=pred_flow,
            true_flow=true_flow,
            origin=origin,
            needs=self.needs,
            grounded=self.grounded,
            validate=self.validate_args,
        )
        for m, kernel in self._kernels.items():
            getattr(self, f"{m}_stats").add_(kernel.step_stats(x))

    def compute(self) -> Result:
        """Nested result (see class doc)."""
        out: Result = {
            "horizons": {},
            "steps": {},
            "groups": {},
            "group_steps": {},
            "reliability": {},
        }
        for m, kernel in self._kernels.items():
            per_step = kernel.reduce(getattr(self, f"{m}_stats"))  # (steps,)
            ok = torch.isfinite(per_step)
            nan = torch.full_like(per_step, math.nan)
            out["steps"][(OCCUPANCY, m)] = {
                "mean": per_step,
                "std": nan,
                "value": per_step,
                "n": ok.to(_F64),
            }
            for h in self.horizons:
                value = FF.mean_over_steps(per_step[:h])
                out["horizons"][(h, OCCUPANCY, m)] = {
                    "mean": value,
                    "std": value.new_tensor(math.nan),
                    "value": value,
                    "n": ok[:h].sum().to(_F64),
                }
        return out
