"""The test metrics of one evaluation: :class:`TestEvaluator` scores a model and the registered
baselines on the same sequences, on one test split or two; ``test``, ``score`` and the
callbacks all feed it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.evaluation.baselines import get_baseline
from ogm_lightning.evaluation.frames import future_frames
from ogm_lightning.evaluation.spec import EvalSpec
from ogm_lightning.evaluation.tables import result_headline, result_tables
from ogm_lightning.metrics.collection import OGMMetricCollection
from ogm_lightning.report import MetricTable

__all__ = ["TestEvaluator", "merged"]

_PARTS = ("short", "long")


def merged(short: OGMMetricCollection | None, long: OGMMetricCollection | None) -> dict[str, Any]:
    """One collection result from the short-split and long-split collections (either may be
    ``None``): the union of their horizons, the per-step curves of the long one."""
    out: dict[str, Any] = {}
    for part in (short, long):
        if part is not None:
            for key, value in part.compute().items():
                if isinstance(value, dict):
                    out.setdefault(key, {}).update(value)
                else:
                    out[key] = value
    return out


class TestEvaluator:
    """The metrics of a model and of baselines (:mod:`.baselines`) on the same sequences.

    With ``short_horizon`` set (``data.short_test_split``), horizons up to it are scored on the
    short split (loader 0) and the longer ones on the long split (loader 1), as the study tests
    T = 5 and T = 15; per-step curves come from the long split.

    Args:
        spec: what is scored (channels, metrics, horizons, object classes, ...).
        context: observed frames per sequence (``τ``).
        short_horizon: the short split's horizon, or ``None`` for one test loader.
        baselines: registered baseline names to score beside the model, in table order.
        baseline_channels: the channels of the context the baselines see (default: all of
            ``spec.channels``; ``score`` passes those its stored context holds); their rows
            cover these channels only.
        clamp: clamp predictions to [0, 1] before scoring; without it values outside are
            scored as they are (no range check).
        device: where the metric states live (default: the CPU).
        collection_options: more options of :meth:`EvalSpec.collection` (e.g.
            ``sync_on_compute=False`` for one rank's own evaluation).
    """

    __test__ = False  # not a pytest class

    def __init__(
        self,
        spec: EvalSpec,
        *,
        context: int,
        short_horizon: int | None = None,
        baselines: Sequence[str] = (),
        baseline_channels: Sequence[str] | None = None,
        clamp: bool = True,
        device: torch.device | str | None = None,
        **collection_options: Any,
    ) -> None:
        horizons = sorted(int(h) for h in spec.horizons)
        short_h = [h for h in horizons if short_horizon is not None and h <= short_horizon]
        long_h = [h for h in horizons if h not in short_h]
        self.spec, self.context, self.clamp = spec, int(context), bool(clamp)
        self.two_loaders = short_horizon is not None
        self.baseline_channels = list(
            spec.channels if baseline_channels is None else baseline_channels
        )
        unknown = [c for c in self.baseline_channels if c not in spec.channels]
        if unknown:
            raise ConfigError(
                f"baseline channels {unknown} are not predicted channels {list(spec.channels)}"
            )
        self._baseline_idx = [list(spec.channels).index(c) for c in self.baseline_channels]
        splits = {"short": short_h, "long": long_h}
        # unclamped predictions may leave [0, 1] on purpose (model.clamp_predictions)
        options = {"validate_args": self.clamp, **collection_options}

        def make(part: str, channels: Sequence[str] | None) -> OGMMetricCollection | None:
            h = splits[part]
            if not h:
                return None
            coll = spec.collection(
                horizons=h, per_step=part == "long", channels=channels, **options
            )
            return coll.to(device) if device is not None else coll

        self.model = {part: make(part, None) for part in _PARTS}
        self.baselines = {
            get_baseline(name).name: {part: make(part, self.baseline_channels) for part in _PARTS}
            for name in (baselines if self.baseline_channels else ())
        }

    @property
    def needs_semantics(self) -> bool:
        """Whether object recall reads semantic ground truth (``extra`` must be given)."""
        return any(getattr(m, "needs_semantics", False) for m in self.model.values() if m)

    def update(
        self,
        preds: Tensor,
        target: Tensor,
        extra: Tensor | None = None,
        dataloader_idx: int = 0,
        *,
        poses: Tensor | None = None,
    ) -> None:
        """Score one batch of rollouts: ``preds (B, T − 1, C, H, W)`` of the model, the sequence
        ``target (B, T, C, H, W)``, the evaluation-only channels ``extra (B, T, C_eval, H, W)``
        (or ``None``) and the ego ``poses (B, T, 3)`` (or ``None``); the baselines see the
        context ``target[:, :τ]``."""
        fut_p, fut_t = future_frames(preds, target, self.context)
        sem = None
        if self.needs_semantics:
            full = self.spec.semantics(target, extra)
            sem = None if full is None else full[:, self.context :]
        context = target[:, : self.context, self._baseline_idx]
        self.score(fut_p, fut_t, sem, context=context, poses=poses, dataloader_idx=dataloader_idx)

    def score(
        self,
        preds: Tensor,
        target: Tensor,
        semantics: Tensor | None,
        *,
        context: Tensor | None,
        poses: Tensor | None = None,
        dataloader_idx: int = 0,
    ) -> None:
        """Score one batch of future frames: ``preds``, ``target`` ``(B, S, C, H, W)`` (the
        frames after the context), object recall's ground truth ``semantics (B, S, K, H, W)``
        (or ``None``), the observed frames ``context (B, τ, C_b, H, W)`` of the
        ``baseline_channels`` (``None``: no baseline row this batch) and the ego ``poses``.

        Raises:
            DataError: fewer future frames than the longest horizon.
        """
        part = "short" if self.two_loaders and dataloader_idx == 0 else "long"
        metrics = self.model[part]
        if metrics is None:
            return
        future = target.shape[1]
        if future < metrics.frames_needed:
            raise DataError(
                f"test sequences give {future} future frames but the test horizons ask for "
                f"{metrics.frames_needed}; set data.test_horizon >= {metrics.frames_needed}"
            )
        metrics.update(preds.clamp(0, 1) if self.clamp else preds, target, semantics)
        if context is None:
            return
        fut_b = target[:, :, self._baseline_idx]
        for name, parts in self.baselines.items():
            coll = parts[part]
            if coll is None:
                continue
            pred = get_baseline(name)(
                context,
                future,
                poses=poses,
                channels=self.baseline_channels,
                ego_mask=self.spec.ego_mask,
                **self.spec.baseline_options,
            )
            coll.update(pred.clamp(0, 1) if self.clamp else pred, fut_b, semantics)

    def results(self, name: str) -> dict[str, dict[str, Any]]:
        """``{name: model result, baseline: result, ...}``, each the merge of the short and long
        collections (:func:`merged`); a collective under DDP (every rank must call it)."""
        rows = {name: merged(self.model["short"], self.model["long"])}
        for baseline, parts in self.baselines.items():
            rows[baseline] = merged(parts["short"], parts["long"])
        return rows

    def report(self, name: str) -> tuple[dict[str, dict[str, Any]], MetricTable, dict[str, float]]:
        """``(results, table, headline)``: :meth:`results`, the tables built from them
        (:func:`~.tables.result_tables`) and the scalars to log (:func:`~.tables.result_headline`)."""
        rows = self.results(name)
        table = result_tables(rows, name)
        return rows, table, result_headline(rows, table)
