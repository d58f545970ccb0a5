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
* :class:`FlowTruth` (:func:`check_truth`): one batch's ground truth, checked once and passed as
  the ``target`` of every prediction scored on that batch (the occupancy-flow table's rows), so
  that the work on the truth alone (the AUC histograms' cell categories, the soft-IoU's truth
  sums, the moving cells of the true flow, the origin's gate) is done once per batch, not once
  per row. The states are the same sums either way.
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
from ogm_lightning.metrics._checks import check_pair
from ogm_lightning.metrics.functional_flow import AUC_THRESHOLDS, Group

__all__ = [
    "FLOW_INPUTS",
    "FlowEPE",
    "FlowGroundedAUC",
    "FlowGroundedSoftIoU",
    "FlowInputs",
    "FlowOptions",
    "FlowTruth",
    "OccupancyAUC",
    "OccupancyFlowMetrics",
    "PooledSoftIoU",
    "StepKernel",
    "check_truth",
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


class FlowTruth:
    """One batch of checked ground truth, shared by every prediction scored against it (the
    occupancy-flow table's rows: the model and the baselines): the work that depends on the
    truth only is done once per batch and kept here (:func:`check_truth` builds one).

    Attributes:
        target: ``(B, T, H, W)`` true occupancy in [0, 1].
        observed: ``(B, T, H, W)`` bool observed-object mask, or ``None``.
        true_flow: ``(B, T, 2, H, W)`` true backward flow in cells, or ``None``.
        origin: ``(B, T, H, W)`` true occupancy of the frame before each step, or ``None``.
    """

    def __init__(
        self,
        target: Tensor,
        *,
        observed: Tensor | None = None,
        true_flow: Tensor | None = None,
        origin: Tensor | None = None,
    ) -> None:
        self.target, self.observed = target, observed
        self.true_flow, self.origin = true_flow, origin
        self._cache: dict[Any, Any] = {}

    @property
    def steps(self) -> int:
        """Future steps ``T`` held."""
        return int(self.target.shape[1])

    def leading(self, steps: int) -> FlowTruth:
        """The first ``steps`` steps (``self`` when it holds exactly those)."""
        if steps == self.steps:
            return self

        def cut(x: Tensor | None) -> Tensor | None:
            return None if x is None else x[:, :steps]

        return FlowTruth(
            self.target[:, :steps],
            observed=cut(self.observed),
            true_flow=cut(self.true_flow),
            origin=cut(self.origin),
        )

    def _cached(self, key: Any, make: Any) -> Any:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def positive(self, above: float) -> Tensor:
        """``(B, T, H, W)`` bool positive cells ``target > above``."""
        return self._cached(("positive", above), lambda: self.target > above)

    def occluded_positive(self, above: float) -> Tensor:
        """``(B, T, H, W)`` bool positive cells outside the observed mask (needs the mask)."""
        assert self.observed is not None
        # on bools, a > b is a & ~b in one pass
        return self._cached(("occluded", above), lambda: self.positive(above) > self.observed)

    def bucket_offsets(self, above: float, n: int) -> Tensor:
        """``(B, T, H, W)`` int32 slot offsets of the AUC histograms
        (:func:`~.functional_flow.bucket_offsets`) of the categories negative (0),
        observed-positive (1; every positive without a mask) and occluded-positive (2)."""

        def make() -> Tensor:
            category = self.positive(above).to(torch.int32)
            if self.observed is not None:
                category.add_(self.occluded_positive(above))
            return FF.bucket_offsets(category, 3, n)

        return self._cached(("offsets", above, n), make)

    def positives(self, above: float) -> Tensor:
        """``(T, 2)`` float64 positive cells of the observed and of the occluded objects per step
        (every positive counts as observed without a mask)."""

        def make() -> Tensor:
            total = torch.count_nonzero(self.positive(above), dim=(0, 2, 3)).to(_F64)
            if self.observed is None:
                return torch.stack((total, torch.zeros_like(total)), dim=-1)
            occluded = torch.count_nonzero(self.occluded_positive(above), dim=(0, 2, 3))
            return torch.stack((total - occluded, occluded.to(_F64)), dim=-1)

        return self._cached(("positives", above), make)

    def origin_hits(self, above: float) -> Tensor:
        """``(T, 1)`` float64 1 where the origin has a positive cell at that step, else 0."""

        def make() -> Tensor:
            assert self.origin is not None
            return (self.origin.amax(dim=(0, 2, 3)) > above).to(_F64)[:, None]

        return self._cached(("origin", above), make)

    def soft_iou_truth(self, dtype: torch.dtype) -> tuple[list[Tensor], Tensor]:
        """The soft-IoU's ground-truth side: the grids ``[g, g * observed]`` (``[g]`` without a
        mask) as ``(B T, 1, H W)`` rows in ``dtype``, and their ``(T, K)`` float64 sums over the
        batch and the cells."""

        def make() -> tuple[list[Tensor], Tensor]:
            g = self.target.to(dtype)
            b, t, h, w = g.shape
            grids = [g] if self.observed is None else [g, g * self.observed]
            rows = [x.reshape(b * t, 1, h * w) for x in grids]
            sums = torch.stack([x.sum((2, 3)) for x in grids], dim=-1).to(_F64).sum(0)
            return rows, sums

        return self._cached(("iou", dtype), make)

    def moving(self) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The cells of non-zero true flow: ``(index, step, true, count)``, ``index (K,)`` int64
        flat indices of their x component in a contiguous ``(B, T, 2, H, W)`` flow (``+ H W``:
        the y component), ``step (K,)`` their steps, ``true (2, K)`` their true flow, ``count
        (T,)`` float64 moving cells per step."""

        def make() -> tuple[Tensor, Tensor, Tensor, Tensor]:
            assert self.true_flow is not None
            b, t, _, h, w = self.true_flow.shape
            hw = h * w
            flow = self.true_flow.reshape(b * t, 2, hw)
            mask = (flow[:, 0] != 0).logical_or_(flow[:, 1] != 0)
            index = mask.reshape(-1).nonzero().squeeze(1)  # into (B T, H W)
            grid = index.div(hw, rounding_mode="floor")
            at_x = index.add(grid, alpha=hw)  # into (B T, 2, H W), channel 0
            flat = flow.reshape(-1)
            true = torch.stack((flat.take(at_x), flat.take(at_x + hw)))
            step = grid.remainder(t)
            count = torch.bincount(step, minlength=t).to(_F64)
            return at_x, step, true, count

        return self._cached("moving", make)


@dataclass
class FlowInputs:
    """One prediction's checked inputs against a shared :class:`FlowTruth` (the warp computed
    once for every kernel).

    Attributes:
        preds: ``(B, T, H, W)`` predicted occupancy in [0, 1].
        truth: the batch's ground truth.
        pred_flow: ``(B, T, 2, H, W)`` predicted backward flow in cells, or ``None``.
    """

    preds: Tensor
    truth: FlowTruth
    pred_flow: Tensor | None = None
    _cache: dict[Any, Tensor] = field(default_factory=dict, repr=False)

    def scores(self, grounded: bool) -> Tensor:
        """The predicted occupancy, or the flow-grounded one ``(B, T, H, W)`` (computed once)."""
        if not grounded:
            return self.preds
        if "grounded" not in self._cache:
            assert self.pred_flow is not None and self.truth.origin is not None
            self._cache["grounded"] = FF.flow_grounded_occupancy(
                self.preds, self.pred_flow, self.truth.origin
            )
        return self._cache["grounded"]

    def histograms(self, grounded: bool, above: float, n: int) -> Tensor:
        """``(T, 3, n)`` AUC bucket counts of negative, observed-positive and occluded-positive
        cells (every positive counts as observed without a mask), computed once per batch."""
        key = ("hist", grounded, above, n)
        if key not in self._cache:
            offsets = self.truth.bucket_offsets(above, n)
            hist = FF.bucket_histograms(self.scores(grounded), offsets, 3, n)
            # any histogram counts every cell of each category: the positives come with it
            self.truth._cache.setdefault(("positives", above), hist[:, 1:].sum(-1))
            self._cache[key] = hist
        return self._cache[key]

    def origin_hits(self, above: float) -> Tensor:
        """``(T, 1)`` 1 where the batch's origin has a positive cell at that step, else 0."""
        return self.truth.origin_hits(above)

    def iou_sums(self, grounded: bool, above: float, group: Group) -> Tensor:
        """``(T, 4)`` ``[sum p g, sum p, sum g, positive cells]`` of one group, the shared parts
        computed once per batch."""
        key = ("iou", grounded)
        if key not in self._cache:
            p = self.scores(grounded)
            b, t, h, w = p.shape
            rows, g_sums = self.truth.soft_iou_truth(p.dtype)
            # batched dot products per grid: sum p g (and sum p g_observed), the truth row
            # transposed (the layout BLAS reads fastest here)
            p_rows = p.reshape(b * t, 1, h * w)
            dots = torch.cat([torch.bmm(p_rows, g.mT) for g in rows], dim=-1)
            dots = dots.reshape(b, t, -1).to(_F64).sum(0)
            p_sum = p.sum((2, 3)).to(_F64).sum(0)
            self._cache[key] = torch.cat((dots, p_sum[:, None], g_sums), dim=-1)
        sums = self._cache[key]  # (T, 2 K + 1): dots, sum p, truth sums
        counts = self.truth.positives(above)
        k = (sums.shape[-1] - 1) // 2
        dot, p_sum, g_sum = sums[:, :k], sums[:, k], sums[:, k + 1 :]
        all_ = torch.stack((dot[:, 0], p_sum, g_sum[:, 0], counts.sum(-1)), dim=-1)
        if group == "all":
            return all_
        assert k == 2, "the observed / occluded groups need the observed mask"
        obs = torch.stack((dot[:, 1], p_sum, g_sum[:, 1], counts[:, 0]), dim=-1)
        if group == "observed":
            return obs
        occ = all_ - obs
        occ[:, 1] = p_sum  # the prediction is scored on every cell
        return occ

    def epe_sums(self) -> Tensor:
        """``(T, 2)`` float64 ``[sum of end-point errors over moving cells, moving cells]`` (the
        moving cells found once per batch, the prediction read there only)."""
        assert self.pred_flow is not None
        at_x, step, true, count = self.truth.moving()
        _, t, _, h, w = self.pred_flow.shape
        flat = self.pred_flow.reshape(-1)
        dx = flat.take(at_x).sub_(true[0])
        dy = flat.take(at_x + h * w).sub_(true[1])
        err = dx.square_().add_(dy.square_()).sqrt_()
        err_sum = torch.bincount(step, weights=err.to(_F64), minlength=t)
        return torch.stack((err_sum, count), dim=-1)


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
        self.above = options.positive_above
        self.group, self.grounded = group, grounded
        self.size = 4 + (1 if grounded else 0)
        self.needs = ("pred_flow",) if grounded else (() if group == "all" else ("observed",))

    def step_stats(self, x: FlowInputs) -> Tensor:
        parts = [x.iou_sums(self.grounded, self.above, self.group)]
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
        return x.epe_sums()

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


def _occupancy(name: str, field: str, x: Tensor, like: Tensor, validate: bool) -> Tensor:
    """``x`` as a floating ``(B, T, H, W)`` tensor of the shape of ``like``, in [0, 1] when
    ``validate``."""
    x, _ = check_pair(name, x, like, validate_values=False)
    if x.ndim != 4:
        raise ShapeError(
            f"{name}: occupancy must be (B, T, H, W) future steps; got {tuple(x.shape)}"
        )
    if validate:
        FF.check_range(name, field, x)
    return x


def _missing(name: str, what: str) -> ShapeError:
    if what == "observed":
        return ShapeError(f"{name}: the observed / occluded metrics need the observed mask")
    if what == "origin":
        return ShapeError(
            f"{name}: the flow-grounded metrics need the origin occupancy (B, T, H, W) "
            "(flow_origins(last context frame, target))"
        )
    return ShapeError(f"{name}: the flow metrics need {what} (B, T, 2, H, W)")


def check_truth(
    name: str,
    steps: int,
    target: Tensor,
    *,
    observed: Tensor | None = None,
    true_flow: Tensor | None = None,
    origin: Tensor | None = None,
    needs: Sequence[str] = ("observed", "true_flow"),
    grounded: bool = True,
    validate: bool = True,
) -> FlowTruth:
    """Check one batch of ground truth (its first ``steps`` steps) and bundle it for every
    prediction scored against it: the observed mask and the true flow when ``needs`` names them,
    the origin when ``grounded``; the others are left out.

    Args:
        target: ``(B, T, H, W)`` true occupancy in [0, 1].
        observed: ``(B, T, H, W)`` observed-object mask (any dtype, non-zero: observed).
        true_flow: ``(B, T, 2, H, W)`` true backward flow in cells.
        origin: ``(B, T, H, W)`` true occupancy of the frame before each step
            (:func:`~.functional_flow.flow_origins`).
        validate: check the [0, 1] range and NaN.

    Raises:
        ShapeError: a missing input ``needs`` names, wrong shapes, values outside [0, 1], NaN.
    """
    if not isinstance(target, Tensor):
        raise ShapeError(f"{name}: target must be a torch tensor; got {type(target).__name__}")
    target = _leading(name, target, steps, "target")
    target = _occupancy(name, "target", target, target, validate)
    shape = target.shape
    truth = FlowTruth(target)
    if "observed" in needs:
        if observed is None:
            raise _missing(name, "observed")
        truth.observed = FF.check_observed(name, _leading(name, observed, steps, "observed"), shape)
    if "true_flow" in needs:
        if true_flow is None:
            raise _missing(name, "true_flow")
        value = _leading(name, true_flow, steps, "true_flow")
        truth.true_flow = FF.check_flow(name, "true_flow", value, shape, validate=validate)
    if grounded:
        if origin is None:
            raise _missing(name, "origin")
        origin = _leading(name, origin, steps, "origin")
        truth.origin = _occupancy(name, "origin", origin, target, validate)
    return truth


def check_inputs(
    name: str,
    steps: int,
    preds: Tensor,
    target: Tensor | FlowTruth,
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

    ``target`` is the true occupancy ``(B, T, H, W)`` (the other ground truth given beside it,
    checked by :func:`check_truth`), or a :class:`FlowTruth` checked before and shared by several
    predictions (``observed``, ``true_flow`` and ``origin`` then come from it).

    Raises:
        ShapeError: a missing input the metrics need, wrong shapes, values outside [0, 1], NaN.
    """
    if isinstance(target, FlowTruth):
        given = [
            k
            for k, v in (("observed", observed), ("true_flow", true_flow), ("origin", origin))
            if v is not None
        ]
        if given:
            raise ShapeError(
                f"{name}: {given} given beside a FlowTruth; the ground truth comes from it"
            )
        if target.steps < steps:
            raise ShapeError(
                f"{name}: the FlowTruth holds {target.steps} steps, the metric was built for "
                f"{steps}"
            )
        truth = target.leading(steps)
        for what, value in (("observed", truth.observed), ("true_flow", truth.true_flow)):
            if what in needs and value is None:
                raise _missing(name, what)
        if grounded and truth.origin is None:
            raise _missing(name, "origin")
    else:
        truth = check_truth(
            name,
            steps,
            target,
            observed=observed,
            true_flow=true_flow,
            origin=origin,
            needs=needs,
            grounded=grounded,
            validate=validate,
        )
    preds = _occupancy(name, "preds", _leading(name, preds, steps, "preds"), truth.target, validate)
    x = FlowInputs(preds, truth)
    if "pred_flow" in needs:
        if pred_flow is None:
            raise _missing(name, "pred_flow")
        value = _leading(name, pred_flow, steps, "pred_flow")
        x.pred_flow = FF.check_flow(name, "pred_flow", value, preds.shape, validate=validate)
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
        # the EPE reads the flows only: the occupancy slots hold a placeholder
        truth = FlowTruth(
            true_flow[:, :, 0], true_flow=FF.check_flow(name, "true_flow", true_flow, shape)
        )
        x = FlowInputs(true_flow[:, :, 0], truth)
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
        target: Tensor | FlowTruth,
        *,
        origin: Tensor | None = None,
        pred_flow: Tensor | None = None,
        true_flow: Tensor | None = None,
        observed: Tensor | None = None,
    ) -> None:
        """Add a batch (see class doc); inputs no kept metric needs are ignored. ``target`` may
        be a :class:`FlowTruth` (:func:`check_truth`) shared by several predictions of the same
        batch, holding ``origin``, ``true_flow`` and ``observed``: the work on the ground truth
        is then done once for all of them."""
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
