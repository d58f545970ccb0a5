"""Every metric for every predicted channel x horizon x time step, as one torchmetrics ``Metric``.

One ``Metric`` with stacked states (rather than hundreds of small metrics in a
``MetricCollection``) does a handful of collective calls under DDP instead of thousands, moves with
``.to(device)`` like any module, and computes each per-grid statistic once per batch for all
horizons and steps (image similarity is by far the costliest metric).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.channels import CHANNELS
from ogm_lightning.errors import ConfigError, ShapeError, unknown_name
from ogm_lightning.metrics import functional as MF
from ogm_lightning.metrics._checks import (
    DEFAULT_THRESHOLDS,
    check_ddof,
    check_pair,
    check_thresholds,
)
from ogm_lightning.metrics._stats import StatKernel
from ogm_lightning.metrics.grid_metrics import finite_moments, mean_std
from ogm_lightning.metrics.registry import (
    METRICS,
    KernelOptions,
    check_kernel_options,
    metric_names,
)

__all__ = [
    "OGMMetricCollection",
    "build_metric_collection",
]

Result = dict[str, dict[Any, dict[str, Tensor]]]


class OGMMetricCollection(Metric):
    """Every registered metric for every channel, for horizons and per future time step.

    ``update(preds, target, semantics=None)`` takes **future frames only**, ``(B, T, C, H, W)``
    in [0, 1], the channels in the order of ``channels``; ``B`` indexes sequences. For a horizon
    ``h`` a sequence's value is the metric over its first ``h`` frames (MSE / Accuracy over their
    cells, IS averaged over the ``h`` grid pairs, AP from the pooled curve of its ``h`` grids,
    object recall over the objects of its ``h`` grids); for step ``t`` it is the metric of frame
    ``t`` alone. Frames beyond ``max(horizons, steps)`` are not used; fewer frames than that is
    an error (:class:`~ogm_lightning.errors.ShapeError`), never a silent skip. A metric whose
    registry entry names ``channels`` (the extra diagnostics: occupancy only) is computed for
    those channels only. ``semantics`` ``(B, T, K, H, W)`` is the ground truth of the
    ``object_classes`` (default vehicle, pedestrian, cyclist) that object recall takes its
    objects from (:attr:`needs_semantics`); with ``kernel_options={"object_classes":
    ("occupied",)}`` the objects are the occupied components of the occupancy target instead.

    ``compute()`` returns a dict::

        {
          "horizons": {(h, channel, metric): {"mean", "std", "value", "n"}},  # float64 scalars
          "steps":    {(channel, metric):    {"mean", "std", "value", "n"}},  # float64 (steps,)
          "groups":      {(h, channel, metric): {group: {...}}},  # per class / size bucket
          "group_steps": {(channel, metric):    {group: {...}}},  # the same per step
          "reliability": {(h, channel, metric): {"confidence", "frequency", "count", "edges"}},
        }

    with ``metric`` a name of :data:`~ogm_lightning.metrics.registry.METRICS`, ``mean``/``std``
    over sequences (``ddof`` as given; a sequence where the metric is undefined, e.g. object
    recall without any object, is left out), ``value`` pooled over all grids, ``n`` the number
    of sequences behind mean / std. ``"groups"`` holds the sub-values of kernels with groups
    (object recall per class and per size bucket), ``"reliability"`` the pooled
    reliability-diagram data of the calibration error. ``"steps"`` is empty when
    ``steps == 0``. :func:`ogm_lightning.report.flatten_result` turns it into loggable scalars;
    :mod:`ogm_lightning.report` into the tables.

    After each ``update``, :attr:`last_sequence_values` holds that batch's per-sequence values
    ``{(h, channel, metric): Tensor (B,)}`` (the keys of :attr:`horizon_keys`; the overall value
    of a metric with groups; NaN where undefined for a sequence), the values whose sums give
    ``mean`` / ``std``: a plain attribute, not a state (never reset, synced or summed), for a
    paired comparison of two collections scored on the same sequences
    (:class:`~ogm_lightning.evaluation.paired.PairedDifferences`).

    ``metrics`` are registry names (default ``None``: the study table's ``mse, is, ap,
    accuracy``); the result follows the registry's order. AP uses the binned curve with
    ``ap_thresholds`` bins (an int >= 2); ``None`` gives the exact AP, which keeps every
    predicted and target grid until ``compute`` (memory grows with the data: small test sets).
    ``kernel_options``: further fields of :class:`~ogm_lightning.metrics.registry.KernelOptions`
    (object classes, tolerance, min_fraction, size edges, backend, ECE bins, soft-IoU target).
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better = None  # mixed: see each MetricInfo.higher_is_better

    def __init__(
        self,
        channels: Sequence[str],
        *,
        horizons: Sequence[int] = (5, 15),
        steps: int | None = None,
        metrics: Sequence[str] | None = None,
        thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
        ap_thresholds: int | None = 200,
        empty_source: MF.EmptySource = "zero",
        empty_target: MF.EmptyTarget = "skip",
        no_positive: MF.NoPositive = "skip",
        ddof: int = 1,
        validate_args: bool = True,
        kernel_options: Mapping[str, Any] | None = None,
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
        MF.check_is_conventions(name, empty_target, empty_source)
        if no_positive not in ("skip", "zero"):
            raise ConfigError(f"{name}: no_positive must be 'skip' or 'zero'; got {no_positive!r}")
        self.ddof = check_ddof(name, ddof)
        self.validate_args = bool(validate_args)

        base = KernelOptions(
            self.thresholds, ap_thresholds, empty_source, no_positive, empty_target
        )
        options = replace(base, **check_kernel_options(name, kernel_options, base))
        self.object_classes = tuple(options.object_classes)
        # per metric: the channels it applies to (registry), and one kernel for each of them
        # (AP's positive threshold depends on the channel: occupancy vs binary).
        self._channel_idx: dict[str, list[int]] = {
            m: [ci for ci, ch in enumerate(self.channels) if METRICS[m].applies_to(ch)]
            for m in self.metric_names
        }
        self.metric_names = tuple(m for m in self.metric_names if self._channel_idx[m])
        if not self.metric_names:
            raise ConfigError(
                f"{name}: none of the metrics {list(metrics)} applies to the channels "
                f"{list(self.channels)}"
            )
        self._kernels: dict[str, list[StatKernel]] = {
            m: [METRICS[m].kernel(options, self.channels[ci]) for ci in self._channel_idx[m]]
            for m in self.metric_names
        }
        self.needs_semantics = any(k.semantic for m in self.metric_names for k in self._kernels[m])
        self._slots = [slice(0, h) for h in self.horizons] + [
            slice(t, t + 1) for t in range(self.steps)
        ]

        n_s = len(self._slots)
        f64 = torch.float64
        for m in self.metric_names:
            kernel = self._kernels[m][0]
            n_c = len(self._channel_idx[m])
            if kernel.additive:
                self.add_state(
                    f"{m}_total",
                    torch.zeros(n_c, n_s, kernel.size, dtype=f64),
                    dist_reduce_fx="sum",
                )
            # last dimension: the overall value, then the kernel's groups (per class, ...)
            for part in ("sum", "sumsq", "count"):
                self.add_state(
                    f"{m}_seq_{part}",
                    torch.zeros(n_c, n_s, kernel.n_groups, dtype=f64),
                    dist_reduce_fx="sum",
                )
        # the per-sequence values of the latest update (not a state: never synced or reset)
        self.last_sequence_values: dict[tuple[int, str, str], Tensor] = {}
        self.keeps_grids = any(not self._kernels[m][0].additive for m in self.metric_names)
        if self.keeps_grids:
            # non-additive metrics (exact AP): the grids themselves, concatenated across ranks
            self.add_state("kept_preds", [], dist_reduce_fx="cat")
            self.add_state("kept_target", [], dist_reduce_fx="cat")

    @property
    def horizon_keys(self) -> list[tuple[int, str, str]]:
        """The ``(h, channel, metric)`` keys of ``compute()["horizons"]`` and of
        :attr:`last_sequence_values`, in the collection's order (metric, channel, horizon)."""
        return [
            (h, self.channels[ci], m)
            for m in self.metric_names
            for ci in self._channel_idx[m]
            for h in self.horizons
        ]

    @property
    def frames_needed(self) -> int:
        """Least number of future frames ``update`` accepts: ``max(horizons + (steps,))``."""
        return max((*self.horizons, self.steps))

    def update(self, preds: Tensor, target: Tensor, semantics: Tensor | None = None) -> None:
        """Add a batch of future frames ``(B, T, C, H, W)`` (values in [0, 1]).

        ``semantics``: ``(B, T, K, H, W)`` ground-truth class channels in the order of
        ``object_classes`` (needed when :attr:`needs_semantics`, ignored otherwise); they only
        reach the metrics (object recall), never a model.
        """
        name = type(self).__name__
        preds, target = check_pair(
            name, preds, target, min_ndim=5, validate_values=self.validate_args
        )
        if preds.ndim != 5:
            raise ShapeError(
                f"{name}: preds must be (B, T, C, H, W) future frames; got {tuple(preds.shape)}"
            )
        b, t, c, h, w = preds.shape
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
        sem = None
        self.last_sequence_values = {}
        if self.needs_semantics:
            k = len(self.object_classes)
            shape = None if semantics is None else tuple(semantics.shape)
            if shape is None or len(shape) != 5 or shape[0] != b or shape[2:] != (k, h, w):
                raise ShapeError(
                    f"{name}: object recall needs the semantic ground truth of the classes "
                    f"{list(self.object_classes)}: semantics of shape (B, T, {k}, H, W) = "
                    f"({b}, {t}, {k}, {h}, {w}); got {shape} (serve them as evaluation-only "
                    "channels, or build the collection with "
                    "kernel_options={'object_classes': ('occupied',)})"
                )
            if shape[1] < need:
                raise ShapeError(
                    f"{name}: semantics hold {shape[1]} frames (shape {shape}), {need} are needed"
                )
            sem = semantics[:, :need].float()
        for m in self.metric_names:
            for j, ci in enumerate(self._channel_idx[m]):
                p, y = preds[:, :need, ci], target[:, :need, ci]
                kernel = self._kernels[m][j]
                if kernel.additive:
                    if kernel.semantic:
                        stats = kernel.grid_stats(p, y, semantics=sem)  # type: ignore[call-arg]
                    else:
                        stats = kernel.grid_stats(p, y)  # (B, need, K)
                    parts = [stats[:, sl].sum(dim=1) for sl in self._slots]
                    per_seq = torch.stack(parts, dim=1)  # (B, slots, K)
                    getattr(self, f"{m}_total")[j] += per_seq.sum(dim=0)
                    values = kernel.reduce_groups(per_seq)  # (B, slots, G)
                else:
                    values = kernel.slot_values(p, y, self._slots)[..., None]  # (B, slots, 1)
                ch = self.channels[ci]
                for hi, h_ in enumerate(self.horizons):
                    self.last_sequence_values[(h_, ch, m)] = values[:, hi, 0]
                total, total_sq, count = finite_moments(values)
                getattr(self, f"{m}_seq_sum")[j] += total
                getattr(self, f"{m}_seq_sumsq")[j] += total_sq
                getattr(self, f"{m}_seq_count")[j] += count
        if self.keeps_grids:
            self.kept_preds.append(preds[:, :need])
            self.kept_target.append(target[:, :need])

    def _pooled(self, m: str, j: int) -> Tensor:
        """``(slots, G)`` value of metric ``m`` for its ``j``-th channel over every grid seen."""
        kernel = self._kernels[m][j]
        if kernel.additive:
            return kernel.reduce_groups(getattr(self, f"{m}_total")[j])
        ci = self._channel_idx[m][j]
        preds, target = self.kept_preds, self.kept_target
        # after a DDP sync the list states are already one concatenated tensor
        preds = torch.cat(preds) if isinstance(preds, list) else preds
        target = torch.cat(target) if isinstance(target, list) else target
        values = kernel.slot_values(preds[:, :, ci], target[:, :, ci], self._slots, pooled=True)
        return values[..., None]

    def compute(self) -> Result:
        """Nested result (see class doc): ``{"horizons", "steps", "groups", "group_steps",
        "reliability"}``."""
        out: Result = {
            "horizons": {},
            "steps": {},
            "groups": {},
            "group_steps": {},
            "reliability": {},
        }
        n_h = len(self.horizons)
        for m in self.metric_names:
            mean, std = mean_std(
                getattr(self, f"{m}_seq_sum"),
                getattr(self, f"{m}_seq_sumsq"),
                getattr(self, f"{m}_seq_count"),
                self.ddof,
            )
            count = getattr(self, f"{m}_seq_count")
            for j, ci in enumerate(self._channel_idx[m]):
                ch = self.channels[ci]
                kernel = self._kernels[m][j]
                value = self._pooled(m, j)  # (slots, G)

                parts = (mean[j], std[j], value, count[j])
                for hi, h in enumerate(self.horizons):
                    out["horizons"][(h, ch, m)] = _entry(*parts, hi, 0)
                    if kernel.group_labels:
                        out["groups"][(h, ch, m)] = {
                            lab: _entry(*parts, hi, 1 + g)
                            for g, lab in enumerate(kernel.group_labels)
                        }
                    reliability = getattr(kernel, "reliability", None)
                    if reliability is not None and kernel.additive:
                        out["reliability"][(h, ch, m)] = reliability(
                            getattr(self, f"{m}_total")[j, hi]
                        )
                if self.steps:
                    steps = slice(n_h, None)
                    out["steps"][(ch, m)] = _entry(*parts, steps, 0)
                    if kernel.group_labels:
                        out["group_steps"][(ch, m)] = {
                            lab: _entry(*parts, steps, 1 + g)
                            for g, lab in enumerate(kernel.group_labels)
                        }
        return out


def _entry(
    mean: Tensor, std: Tensor, value: Tensor, count: Tensor, sl: slice | int, g: int
) -> dict[str, Tensor]:
    """One result entry from ``(slots, G)`` tensors: slot(s) ``sl``, group ``g``."""
    return {"mean": mean[sl, g], "std": std[sl, g], "value": value[sl, g], "n": count[sl, g]}


def build_metric_collection(
    channels: Sequence[str],
    horizons: Sequence[int] = (5, 15),
    per_step: bool = True,
    *,
    metrics: Sequence[str] | None = None,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    ap_thresholds: int | None = 200,
    empty_source: MF.EmptySource = "zero",
    empty_target: MF.EmptyTarget = "skip",
    no_positive: MF.NoPositive = "skip",
    ddof: int = 1,
    validate_args: bool = True,
    kernel_options: Mapping[str, Any] | None = None,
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
        empty_source, empty_target: IS conventions for a category missing from the prediction
            / the target (:func:`~ogm_lightning.metrics.functional.image_similarity`; the
            defaults are the study's). The ``is_public`` metric always uses the public code's.
        no_positive, ddof, validate_args: see :class:`OGMMetricCollection`.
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
        empty_target=empty_target,
        no_positive=no_positive,
        ddof=ddof,
        validate_args=validate_args,
        kernel_options=kernel_options,
        **kwargs,
    )
