"""What an evaluation scores: :class:`EvalSpec` (channels, metrics, horizons, AP bins, object
classes, ego footprint) and the defaults ``test`` and ``score`` share."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from torch import Tensor

from ogm_lightning.evaluation.semantics import Places, semantic_source, semantic_truth
from ogm_lightning.metrics import build_metric_collection, metric_names
from ogm_lightning.metrics.collection import OGMMetricCollection

__all__ = ["DEFAULT_AP_THRESHOLDS", "DEFAULT_HORIZONS", "EvalSpec"]

DEFAULT_HORIZONS: tuple[int, ...] = (5, 15)
"""The test horizons of the study (``model.test_horizons``; ``score`` keeps those up to the
stored horizon)."""
DEFAULT_AP_THRESHOLDS = 100
"""Bins of the Average Precision metric (``model.ap_thresholds``, ``score --ap-thresholds``)."""


@dataclass(frozen=True, eq=False)
class EvalSpec:
    """The metrics of one evaluation.

    Args:
        channels: the predicted channels, in the order of the ``C`` axis.
        metrics: registered metric names (``None``: every registered metric).
        horizons: numbers of leading future frames averaged over.
        ap_thresholds: AP bins (``None``: exact AP).
        eval_channels: channels beside the predicted ones that only the metrics read (the data
            module's ``eval_channels_in_use``; for ``score`` the source data set's): object
            recall finds its classes there (:func:`~.semantics.semantic_source`).
        ego_mask: ``(H, W)`` cells of the ego footprint (``None``: no ego vehicle); object recall
            and precision leave its component out.
        baseline_options: keyword options every baseline receives (:mod:`.baselines`).
    """

    channels: Sequence[str]
    metrics: Sequence[str] | None = None
    horizons: Sequence[int] = DEFAULT_HORIZONS
    ap_thresholds: int | None = DEFAULT_AP_THRESHOLDS
    eval_channels: Sequence[str] = ()
    ego_mask: Tensor | None = None
    baseline_options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def object_classes(self) -> tuple[str, ...]:
        """Object recall's classes (:func:`~.semantics.semantic_source`)."""
        return semantic_source(self.channels, self.eval_channels)[0]

    @property
    def places(self) -> Places:
        """Where each of :attr:`object_classes` is read (:func:`~.semantics.semantic_source`)."""
        return semantic_source(self.channels, self.eval_channels)[1]

    def semantics(self, target: Tensor, extra: Tensor | None) -> Tensor | None:
        """``(B, T, K, H, W)`` ground truth of :attr:`object_classes` from the target
        ``(B, T, C, H, W)`` and the evaluation-only channels ``extra`` (or ``None``) of the
        same frames (:func:`~.semantics.semantic_truth`)."""
        return semantic_truth(self.places, target, extra)

    def collection(
        self,
        *,
        horizons: Sequence[int] | None = None,
        per_step: bool = True,
        channels: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> OGMMetricCollection:
        """The metric collection of this spec (:func:`~ogm_lightning.metrics.build_metric_collection`).

        Args:
            horizons: instead of :attr:`horizons` (e.g. one test split's share).
            per_step: also keep per-step curves up to the longest horizon.
            channels: a subset of :attr:`channels` (e.g. those a baseline can predict).
            kwargs: more options of ``build_metric_collection`` (``validate_args``,
                ``sync_on_compute``, ...).
        """
        return build_metric_collection(
            list(self.channels if channels is None else channels),
            horizons=list(self.horizons if horizons is None else horizons),
            per_step=per_step,
            metrics=list(metric_names(None) if self.metrics is None else self.metrics),
            ap_thresholds=self.ap_thresholds,
            kernel_options={"object_classes": self.object_classes, "ego_mask": self.ego_mask},
            **kwargs,
        )
