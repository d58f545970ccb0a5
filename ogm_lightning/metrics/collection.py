"""Every metric for every predicted channel x horizon x time step, as one torchmetrics ``Metric``.

One ``Metric`` with stacked states (rather than hundreds of small metrics in a
``MetricCollection``) does a handful of collective calls under DDP instead of thousands, moves with
``.to(device)`` like any module, and computes each per-grid statistic once per batch for all
horizons and steps (image similarity is by far the costliest metric).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.channels import CHANNELS
from ogm_lightning.errors import ConfigError, ShapeError, unknown_name
from ogm_lightning.metrics import functional as F
from ogm_lightning.metrics._checks import (
    DEFAULT_THRESHOLDS,
    check_ddof,
    check_pair,
    check_thresholds,
)
from ogm_lightning.metrics._stats import StatKernel
from ogm_lightning.metrics.grid_metrics import mean_std
from ogm_lightning.metrics.registry import (
    HIGHER_IS_BETTER,
    METRIC_NAMES,
    METRICS,
    SEMANTIC_POSITIVE_THRESHOLD,
    KernelOptions,
    metric_names,
)

__all__ = [
    "HIGHER_IS_BETTER",
    "METRIC_NAMES",
    "SEMANTIC_POSITIVE_THRESHOLD",
    "OGMMetricCollection",
    "build_metric_collection",
    "flatten_result",
]

Result = dict[str, dict[Any, dict[str, Tensor]]]


class OGMMetricCollection(Metric):
    """MSE, IS, AP and Accuracy for every channel, for horizons and per future time step.

    ``update(preds, target)`` takes **future frames only**, ``(B, T, C, H, W)`` in [0, 1], the
    channels in the order of ``channels``; ``B`` indexes sequences. For a horizon ``h`` a
    sequence's value is the metric over its first ``h`` frames (MSE / Accuracy over their cells,
    IS averaged over the ``h`` grid pairs, AP from the pooled curve of its ``h`` grids); for step
    ``t`` it is the metric of frame ``t`` alone. Frames beyond ``max(horizons, steps)`` are not
    used; fewer frames than that is an error (:class:`~ogm_lightning.errors.ShapeError`), never
    a silent skip.

    ``compute()`` returns a dict::

        {
          "horizons": {(h, channel, metric): {"mean", "std", "value", "n"}},  # float64 scalars
          "steps":    {(channel, metric):    {"mean", "std", "value", "n"}},  # float64 (steps,)
        }

    with ``metric`` a name of :data:`~ogm_lightning.metrics.registry.METRICS`, ``mean``/``std`` over sequences (``ddof`` as
    given), ``value`` pooled over all grids, ``n`` the number of sequences behind mean / std.
    ``"steps"`` is empty when ``steps == 0``. :func:`flatten_result` turns it into loggable
    scalars; :mod:`ogm_lightning.report` into the study's table.

    ``metrics`` are registry names (default ``None``: the study table's ``mse, is, ap,
    accuracy``); the result follows the registry's order. AP uses the binned curve with
    ``ap_thresholds`` bins (an int >= 2); ``None`` gives the exact AP, which keeps every
    predicted and target grid until ``compute`` (memory grows with the data: small test sets).
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better = None  # mixed: see HIGHER_IS_BETTER

    def __init__(
        self,
        channels: Sequence[str],
        *,
        horizons: Sequence[int] = (5, 15),
        steps: int | None = None,
        metrics: Sequence[str] | None = None,
        thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
        ap_thresholds: int | None = 200,
        empty_source: F.EmptySource = "zero",
        no_positive: F.NoPositive = "skip",
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        name = type(self).__name__
        self.channels = tuple(channels)
        if not self.channels:
            raise ConfigError(f"{name}: channels must name at least one channel")
        for ch in self.channels:
            if ch not in CHANNELS:
                raise unknown_name("channel", ch, CHANNELS)
        if len(set(self.channels)) != len(self.channels):
            raise ConfigError(f"{name}: channels repeat a name: {list(self.channels)}")
        hs = [int(h) for h in horizons]
        if any(h < 1 for h in hs) or len(set(hs)) != len(hs):
            raise ConfigError(
                f"{name}: horizons must be distinct positive ints; got {list(horizons)}"
            )
        self.horizons = tuple(sorted(hs))
        if steps is None:
            steps = max(self.horizons) if self.horizons else 0
        if steps < 0:
            raise ConfigError(f"{name}: steps must be >= 0; got {steps}")
        self.steps = int(steps)
        if not self.horizons and not self.steps:
            raise ConfigError(f"{name}: nothing to compute: no horizons and steps=0")
        if metrics is None:
            metrics = metric_names("study")
        metrics = [metrics] if isinstance(metrics, str) else list(metrics)
        for m in metrics:
            if m not in METRICS:
                raise unknown_name("metric", m, list(METRICS))
        self.metric_names = tuple(m for m in METRICS if m in set(metrics))
        if not self.metric_names:
            raise ConfigError(f"{name}: metrics must name at least one of {list(METRICS)}")
        self.thresholds = check_thresholds(name, thresholds)
        if ap_thresholds is not None and (
            isinstance(ap_thresholds, bool)
            or not isinstance(ap_thresholds, int)
            or ap_thresholds < 2
        ):
            raise ConfigError(
                f"{name}: ap_thresholds must be an int >= 2 (binned AP) or None (exact AP); "
                f"got {ap_thresholds!r}"
            )
        if empty_source not in ("zero", "penalty"):
            raise ConfigError(
                f"{name}: empty_source must be 'zero' or 'penalty'; got {empty_source!r}"
            )
        if no_positive not in ("skip", "zero"):
            raise ConfigError(f"{name}: no_positive must be 'skip' or 'zero'; got {no_positive!r}")
        self.ddof = check_ddof(name, ddof)
        self.validate_args = bool(validate_args)

        options = KernelOptions(self.thresholds, ap_thresholds, empty_source, no_positive)
        # kernels[m][c]: AP's positive threshold depends on the channel (occupancy vs binary).
        self._kernels: dict[str, list[StatKernel]] = {
            m: [METRICS[m].kernel(options, ch) for ch in self.channels] for m in self.metric_names
        }
        self._slots = [slice(0, h) for h in self.horizons] + [
            slice(t, t + 1) for t in range(self.steps)
        ]

        n_c, n_s = len(self.channels), len(self._slots)
        f64 = torch.float64
        for m in self.metric_names:
            kernel = self._kernels[m][0]
            if kernel.additive:
                self.add_state(
                    f"{m}_total",
                    torch.zeros(n_c, n_s, kernel.size, dtype=f64),
                    dist_reduce_fx="sum",
                )
            for part in ("sum", "sumsq", "count"):
                self.add_state(
                    f"{m}_seq_{part}", torch.zeros(n_c, n_s, dtype=f64), dist_reduce_fx="sum"
                )
        self.keeps_grids = any(not self._kernels[m][0].additive for m in self.metric_names)
        if self.keeps_grids:
            # non-additive metrics (exact AP): the grids themselves, concatenated across ranks
            self.add_state("kept_preds", [], dist_reduce_fx="cat")
            self.add_state("kept_target", [], dist_reduce_fx="cat")

    @property
    def frames_needed(self) -> int:
        """Least number of future frames ``update`` accepts: ``max(horizons + (steps,))``."""
        return max((*self.horizons, self.steps))

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Add a batch of future frames ``(B, T, C, H, W)`` (values in [0, 1])."""
        name = type(self).__name__
        preds, target = check_pair(
            name, preds, target, min_ndim=5, validate_values=self.validate_args
        )
        if preds.ndim != 5:
            raise ShapeError(
                f"{name}: preds must be (B, T, C, H, W) future frames; got {tuple(preds.shape)}"
            )
        _, t, c, _, _ = preds.shape
        if c != len(self.channels):
            raise ShapeError(
                f"{name}: preds have {c} channels (shape {tuple(preds.shape)}) but the collection "
                f"was built for {len(self.channels)}: {list(self.channels)}"
            )
        need = self.frames_needed
        if t < need:
            raise ShapeError(
                f"{name}: horizon {need} is longer than the {t} predicted frames "
                f"(shape {tuple(preds.shape)}); predict at least {need} frames or build the "
                f"collection with horizons / steps <= {t}"
            )
        for ci in range(c):
            p, y = preds[:, :need, ci], target[:, :need, ci]
            for m in self.metric_names:
                kernel = self._kernels[m][ci]
                if kernel.additive:
                    stats = kernel.grid_stats(p, y)  # (B, need, K)
                    parts = [stats[:, sl].sum(dim=1) for sl in self._slots]
                    per_seq = torch.stack(parts, dim=1)  # (B, slots, K)
                    getattr(self, f"{m}_total")[ci] += per_seq.sum(dim=0)
                    values = kernel.reduce(per_seq)  # (B, slots)
                else:
                    values = kernel.slot_values(p, y, self._slots)  # (B, slots)
                ok = torch.isfinite(values)
                v = torch.where(ok, values, torch.zeros_like(values))
                getattr(self, f"{m}_seq_sum")[ci] += v.sum(dim=0)
                getattr(self, f"{m}_seq_sumsq")[ci] += (v * v).sum(dim=0)
                getattr(self, f"{m}_seq_count")[ci] += ok.sum(dim=0)
        if self.keeps_grids:
            self.kept_preds.append(preds[:, :need])
            self.kept_target.append(target[:, :need])

    def _pooled(self, m: str, ci: int) -> Tensor:
        """``(slots,)`` value of metric ``m`` for channel ``ci`` over every grid seen."""
        kernel = self._kernels[m][ci]
        if kernel.additive:
            return kernel.reduce(getattr(self, f"{m}_total")[ci])
        preds, target = self.kept_preds, self.kept_target
        # after a DDP sync the list states are already one concatenated tensor
        preds = torch.cat(preds) if isinstance(preds, list) else preds
        target = torch.cat(target) if isinstance(target, list) else target
        return kernel.slot_values(preds[:, :, ci], target[:, :, ci], self._slots, pooled=True)

    def compute(self) -> Result:
        """Nested result (see class doc): ``{"horizons": {...}, "steps": {...}}``."""
        out: Result = {"horizons": {}, "steps": {}}
        n_h = len(self.horizons)
        for m in self.metric_names:
            mean, std = mean_std(
                getattr(self, f"{m}_seq_sum"),
                getattr(self, f"{m}_seq_sumsq"),
                getattr(self, f"{m}_seq_count"),
                self.ddof,
            )
            count = getattr(self, f"{m}_seq_count")
            for ci, ch in enumerate(self.channels):
                value = self._pooled(m, ci)  # (slots,)
                for hi, h in enumerate(self.horizons):
                    out["horizons"][(h, ch, m)] = {
                        "mean": mean[ci, hi],
                        "std": std[ci, hi],
                        "value": value[hi],
                        "n": count[ci, hi],
                    }
                if self.steps:
                    out["steps"][(ch, m)] = {
                        "mean": mean[ci, n_h:],
                        "std": std[ci, n_h:],
                        "value": value[n_h:],
                        "n": count[ci, n_h:],
                    }
        return out


def build_metric_collection(
    channels: Sequence[str],
    horizons: Sequence[int] = (5, 15),
    per_step: bool = True,
    *,
    metrics: Sequence[str] | None = None,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    ap_thresholds: int | None = 200,
    empty_source: F.EmptySource = "zero",
    no_positive: F.NoPositive = "skip",
    ddof: int = 1,
    validate_args: bool = True,
    **kwargs: Any,
) -> OGMMetricCollection:
    """Metrics for every predicted channel x horizon, plus per-step curves.

    Args:
        channels: predicted channel names, in the order of the ``C`` axis of the inputs
            (names from :data:`ogm_lightning.channels.CHANNELS`).
        horizons: numbers of leading future frames averaged over (study: 5 and 15).
        per_step: also keep curves over the first ``max(horizons)`` steps.
        metrics: registry names (:data:`~ogm_lightning.metrics.registry.METRICS`); ``None``:
            the study table's metrics (validation may want cheap ones only).
        thresholds: ``(low, high)`` category thresholds for IS, Accuracy and occupancy AP.
        ap_thresholds: number of AP bins; ``None``: exact AP (keeps every grid, small data only).
        empty_source, no_positive, ddof, validate_args: see :class:`OGMMetricCollection`.
        kwargs: torchmetrics ``Metric`` options (``dist_sync_on_step``, ``sync_on_compute``, ...).

    Returns:
        an :class:`OGMMetricCollection`; its ``update`` takes ``(B, T, C, H, W)`` future frames.
    """
    return OGMMetricCollection(
        channels,
        horizons=horizons,
        steps=None if per_step else 0,
        metrics=metrics,
        thresholds=thresholds,
        ap_thresholds=ap_thresholds,
        empty_source=empty_source,
        no_positive=no_positive,
        ddof=ddof,
        validate_args=validate_args,
        **kwargs,
    )


def flatten_result(
    result: Result, *, prefix: str = "", std: bool = True, steps: bool = False
) -> dict[str, Tensor]:
    """Scalars for a logger: ``"{prefix}T{h}/{channel}/{metric}"`` -> mean over sequences.

    With ``std`` also ``".../{metric}_std"``; with ``steps`` also
    ``"{prefix}step{t}/{channel}/{metric}"`` (t from 1) for every curve point.
    """
    flat: dict[str, Tensor] = {}
    for (h, ch, m), s in result["horizons"].items():
        flat[f"{prefix}T{h}/{ch}/{m}"] = s["mean"]
        if std:
            flat[f"{prefix}T{h}/{ch}/{m}_std"] = s["std"]
    if steps:
        for (ch, m), s in result["steps"].items():
            for i, v in enumerate(s["mean"]):
                flat[f"{prefix}step{i + 1}/{ch}/{m}"] = v
    return flat
