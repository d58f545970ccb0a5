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
from ogm_lightning.evaluation.flow_table import (
    BASELINE_FLOWS,
    FlowBatch,
    OccupancyFlowTable,
    flow_table,
    object_truth,
    per_step_flow,
    predicted_objects,
)
from ogm_lightning.evaluation.frames import future_frames
from ogm_lightning.evaluation.paired import (
    PairedDifferences,
    PairedResult,
    PairedTable,
    paired_table,
)
from ogm_lightning.evaluation.spec import EvalSpec
from ogm_lightning.evaluation.tables import result_headline, result_tables
from ogm_lightning.metrics.collection import OGMMetricCollection
from ogm_lightning.report import MetricTable

__all__ = ["TestEvaluator", "merged"]

_MODEL_ROW = "__model__"  # the model's row in the occupancy-flow table before it is named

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
    T = 5 and T = 15; per-step curves come from the long split. Each baseline's per-sequence
    values are also paired with the model's on the same sequences (:mod:`.paired`,
    :meth:`paired_report`).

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
        flow_table: also score the occupancy-flow table (:mod:`.flow_table`) of the model,
            Persistence and the ego-motion baseline, when the predicted channels hold the
            occupancy channel or the object classes (``test`` and ``score`` do).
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
        flow_table: bool = False,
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
        self.paired: dict[str, PairedDifferences] = {}
        for part in _PARTS:
            model, bases = self.model[part], [b[part] for b in self.baselines.values()]
            if model is None or not bases or bases[0] is None:
                continue
            mine = set(model.horizon_keys)
            paired = PairedDifferences(
                [k for k in bases[0].horizon_keys if k in mine],
                list(self.baselines),
                ddof=collection_options.get("ddof", 1),
                **{k: v for k, v in collection_options.items() if k == "sync_on_compute"},
            )
            self.paired[part] = paired.to(device) if device is not None else paired
        places = spec.places
        self._truth_channels = list(spec.channels)
        scorable = bool(places) or "occupancy" in self._truth_channels
        self.model_row = _MODEL_ROW
        self.flow: OccupancyFlowTable | None = None
        if flow_table and scorable:
            self.flow = OccupancyFlowTable(
                splits,
                baselines=list(self.baselines),
                validate_args=self.clamp,
                device=device,
                **{k: v for k, v in collection_options.items() if k == "sync_on_compute"},
            )

    def flow_truth(self, target: Tensor, extra: Tensor | None) -> Tensor:
        """``(B, T, H, W)`` the occupancy-flow table's ground truth (object occupancy,
        :func:`~.flow_table.object_truth`) of ``target (B, T, C, H, W)`` and the evaluation-only
        channels ``extra`` of the same frames; the cells of the ego footprint (``spec.ego_mask``)
        are left out: the ego is not one of the objects scored."""
        truth = object_truth(self.spec.places, self._truth_channels, target, extra)
        mask = self.spec.ego_mask
        if mask is None:
            return truth
        return truth.masked_fill(mask.to(device=truth.device, dtype=torch.bool), 0.0)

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
        warp_flow: Tensor | None = None,
        flow: Tensor | None = None,
        observed: Tensor | None = None,
    ) -> None:
        """Score one batch of rollouts: ``preds (B, T − 1, C, H, W)`` of the model, the sequence
        ``target (B, T, C, H, W)``, the evaluation-only channels ``extra (B, T, C_eval, H, W)``
        (or ``None``) and the ego ``poses (B, T, 3)`` (or ``None``); the baselines see the
        context ``target[:, :τ]``. For the occupancy-flow table: the model's ``warp_flow (B, T −
        1, 2, H, W)`` (:attr:`~ogm_lightning.models.rollout.Rollout.warp_flow`, or ``None``), the
        true ``flow (B, T, 2, H, W)`` and the ``observed (B, T, H, W)`` codes of the batch (or
        ``None``)."""
        fut_p, fut_t = future_frames(preds, target, self.context)
        sem = None
        if self.needs_semantics:
            full = self.spec.semantics(target, extra)
            sem = None if full is None else full[:, self.context :]
        context = target[:, : self.context, self._baseline_idx]
        fb = None
        needs_extra = any(where == "eval" for where, _ in self.spec.places)
        if self.flow is not None and (extra is not None or not needs_extra):
            tau = self.context
            h = fut_t.shape[1]
            truth = self.flow_truth(
                target[:, tau - 1 :], None if extra is None else extra[:, tau - 1 :]
            )
            fb = FlowBatch.from_sequence(
                truth,
                pred_flow=None if warp_flow is None else per_step_flow(warp_flow[:, tau - 1 :]),
                true_flow=None if flow is None else flow[:, tau : tau + h],
                observed=None if observed is None else observed[:, tau : tau + h],
            )
        self.score(
            fut_p, fut_t, sem, context=context, poses=poses, dataloader_idx=dataloader_idx, flow=fb
        )

    def score(
        self,
        preds: Tensor,
        target: Tensor,
        semantics: Tensor | None,
        *,
        context: Tensor | None,
        poses: Tensor | None = None,
        dataloader_idx: int = 0,
        flow: FlowBatch | None = None,
    ) -> None:
        """Score one batch of future frames: ``preds``, ``target`` ``(B, S, C, H, W)`` (the
        frames after the context), object recall's ground truth ``semantics (B, S, K, H, W)``
        (or ``None``), the observed frames ``context (B, τ, C_b, H, W)`` of the
        ``baseline_channels`` (``None``: no baseline row this batch), the ego ``poses`` and the
        occupancy-flow table's inputs ``flow`` (``None``: no occupancy-flow rows this batch; the
        model's flow in :attr:`FlowBatch.pred_flow`).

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
        scored = preds.clamp(0, 1) if self.clamp else preds
        metrics.update(scored, target, semantics)
        model_values = metrics.last_sequence_values
        places = self.spec.places
        if flow is not None and self.flow is not None:
            occ = predicted_objects(places, self._truth_channels, self.spec.channels, scored)
            if occ is not None:
                self.flow.update(self.model_row, part, occ, flow, flow.pred_flow)
        if context is None:
            return
        fut_b = target[:, :, self._baseline_idx]
        options = {
            "poses": poses,
            "channels": self.baseline_channels,
            "ego_mask": self.spec.ego_mask,
            **self.spec.baseline_options,
        }
        for name, parts in self.baselines.items():
            coll = parts[part]
            if coll is None:
                continue
            pred = get_baseline(name)(context, future, **options)
            pred = pred.clamp(0, 1) if self.clamp else pred
            coll.update(pred, fut_b, semantics)
            if part in self.paired:
                self.paired[part].update(name, model_values, coll.last_sequence_values)
            if flow is None or self.flow is None or name not in self.flow.baselines:
                continue
            occ = predicted_objects(places, self._truth_channels, self.baseline_channels, pred)
            if occ is not None:
                base_flow = BASELINE_FLOWS[name](context, future, **options)
                self.flow.update(name, part, occ, flow, base_flow)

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

    def paired_results(self) -> PairedResult:
        """The paired differences of the model against each baseline (:mod:`.paired`), the
        short and long parts merged: ``{baseline: {(h, channel, metric): stats}}``; a
        collective under DDP."""
        out: PairedResult = {}
        for part in _PARTS:
            if part in self.paired:
                for baseline, per_key in self.paired[part].compute().items():
                    out.setdefault(baseline, {}).update(per_key)
        return out

    def paired_report(self) -> tuple[PairedResult, PairedTable | None]:
        """``(results, table)``: :meth:`paired_results` and its table
        (:func:`~.paired.paired_table`; ``None`` without a baseline row)."""
        rows = self.paired_results()
        return rows, paired_table(rows)

    def flow_results(self, name: str) -> dict[str, dict[str, Any]]:
        """The occupancy-flow table's results ``{name: model, baseline: ...}`` (rows that got a
        batch; empty without the table); a collective under DDP."""
        if self.flow is None:
            return {}
        rows = self.flow.results()
        return {(name if row == self.model_row else row): r for row, r in rows.items()}

    def flow_report(self, name: str) -> tuple[dict[str, dict[str, Any]], MetricTable | None]:
        """``(results, table)`` of the occupancy-flow table (:func:`~.flow_table.flow_table`;
        ``None`` when nothing was scored)."""
        rows = self.flow_results(name)
        return rows, flow_table(rows)
