"""Scoring a predictions directory (:func:`score_predictions`): the metrics of ``test`` from what
``predict`` stored, with no model and no checkpoint.

What is scored, and how it matches ``test`` (both go through :class:`~.evaluator.TestEvaluator`):

* the model row: ``preds`` against ``target``, the frames ``1 .. horizon`` after the context;
* one row per registered baseline, predicted from the stored context frames for the predicted
  channels that the context holds (the model's inputs; ``test`` gives the baselines the same
  frames of the target sequence) and the stored ego poses (``poses``, as ``test`` passes the
  batch's; without them the baselines that need poses are left out and the ego-motion baseline
  estimates the motion from the context grids), with the data set's cell size (the
  manifest's ``extra.cell_size``, else the source data set's);
* object recall's ground-truth classes: the dynamic classes among the predicted channels, else
  read from the source data set (``manifest.source.root`` / ``split``, row ``i`` = sequence
  ``i``), as ``test`` reads them from its evaluation-only channels; without them the objects are
  the occupied components of the target;
* the ego footprint of the source data set's manifest (``ego``): object recall and precision
  leave out the component that holds it;
* the occupancy-flow table (:mod:`.flow_table`, :func:`score_tables`' rows): the object
  occupancy of the last context frame (stored context, else the source data set) and of the
  predicted frames, the stored model flow (``flow``), true flow (``true_flow``) and observed codes
  (``observed``) where the directory holds them;
* the paired table (:mod:`.paired`, :func:`score_tables`): the per-sequence differences of the
  model against each baseline row, as ``test`` pairs them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ogm_lightning.channels import DYNAMIC_CLASSES, STORAGE_SCALE
from ogm_lightning.data.format import Manifest, load_manifest, open_split
from ogm_lightning.data.predictions import Predictions, decode, load_predictions
from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.evaluation.baselines import baseline_names
from ogm_lightning.evaluation.evaluator import TestEvaluator
from ogm_lightning.evaluation.flow_table import FlowBatch
from ogm_lightning.evaluation.spec import DEFAULT_AP_THRESHOLDS, DEFAULT_HORIZONS, EvalSpec
from ogm_lightning.metrics.registry import check_metric_names, metric_names

__all__ = ["score_predictions", "score_tables"]


class _Source:
    """The data set the predictions were made from, if it can be opened."""

    def __init__(self, preds: Predictions, data_root: str | Path | None) -> None:
        src = preds.manifest.source
        root = data_root if data_root is not None else src.get("root")
        self.manifest: Manifest | None = None
        self.array: np.ndarray | None = None
        if root is None or not Path(root).is_dir():
            if data_root is not None:
                raise DataError(f"score: --data {data_root} is not a directory")
            return
        self.manifest = load_manifest(root)
        split = src.get("split")
        if split is not None and split in self.manifest.splits:
            arr = open_split(self.manifest, split)
            if arr.shape[0] == preds.manifest.num_sequences:
                self.array = arr

    def ego_mask(self) -> torch.Tensor | None:
        return None if self.manifest is None else self.manifest.ego_mask()

    def eval_channels(self, predicted: Sequence[str]) -> list[str]:
        """The dynamic classes the data set holds beside the ``predicted`` channels."""
        if self.manifest is None or self.array is None:
            return []
        return [c for c in DYNAMIC_CLASSES if c in self.manifest.channels and c not in predicted]

    def frames(self, rows: slice, start: int, stop: int, channels: Sequence[str]) -> torch.Tensor:
        """``(B, stop − start, K, H, W)`` of ``channels`` in [0, 1], frames ``start:stop``."""
        assert self.manifest is not None and self.array is not None
        idx = [self.manifest.channels.index(c) for c in channels]
        raw = np.asarray(self.array[rows, start:stop][:, :, idx])
        return torch.from_numpy(raw.astype(np.float32) / np.float32(STORAGE_SCALE))


def score_predictions(
    pred_dir: str | Path,
    *,
    metrics: Sequence[str] | None = None,
    horizons: Sequence[int] | None = None,
    baseline: bool = True,
    data_root: str | Path | None = None,
    ap_thresholds: int | None = DEFAULT_AP_THRESHOLDS,
    batch_size: int = 8,
    name: str | None = None,
) -> dict[str, Any]:
    """Score a predictions directory with the registered metrics, as ``test`` does (the study's
    and the extra tables' rows; :func:`score_tables` gives the occupancy-flow and the paired
    tables' too).

    Args:
        pred_dir: a ``predict`` output (``<run_dir>/predictions``).
        metrics: registry names (default: every registered metric, as ``test``).
        horizons: frames averaged over (default
            :data:`~ogm_lightning.evaluation.DEFAULT_HORIZONS`, those up to the stored
            horizon, else the stored horizon).
        baseline: also score the registered baselines (they need the stored context frames;
            those that need ego poses also the stored poses).
        data_root: the source data set (default: the one the manifest names, when it exists).
        ap_thresholds: AP bins (``None``: exact AP).
        batch_size: sequences per update.
        name: the model row's label (default: the backbone the manifest records, else
            ``"model"``).

    Returns:
        ``{row name: OGMMetricCollection.compute() result}``: the model, then each baseline.

    Raises:
        ConfigError: unknown metrics, horizons longer than the stored ones.
        DataError: an unreadable predictions directory or data set.
    """
    return score_tables(
        pred_dir,
        metrics=metrics,
        horizons=horizons,
        baseline=baseline,
        data_root=data_root,
        ap_thresholds=ap_thresholds,
        batch_size=batch_size,
        name=name,
        flow_table=False,
    )[0]


def score_tables(
    pred_dir: str | Path,
    *,
    metrics: Sequence[str] | None = None,
    horizons: Sequence[int] | None = None,
    baseline: bool = True,
    data_root: str | Path | None = None,
    ap_thresholds: int | None = DEFAULT_AP_THRESHOLDS,
    batch_size: int = 8,
    name: str | None = None,
    flow_table: bool = True,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """:func:`score_predictions`, the occupancy-flow and the paired tables of the same pass.

    Args:
        flow_table: also score the occupancy-flow table (else its results are empty).
        others: as :func:`score_predictions`.

    Returns:
        ``(results, flow_results, paired_results)``: :func:`score_predictions`'s, ``{row:
        result}`` of the occupancy-flow table (:meth:`~.evaluator.TestEvaluator.flow_results`;
        empty when the predicted channels hold neither the occupancy channel nor the object
        classes), and ``{baseline: {(h, channel, metric): stats}}`` of the paired table
        (:meth:`~.evaluator.TestEvaluator.paired_results`; empty without a baseline row).
    """
    preds = load_predictions(pred_dir)
    m = preds.manifest
    names = (
        list(metric_names(None))
        if metrics is None
        else check_metric_names(metrics, "score --metrics")
    )
    if horizons is None:
        hs = [h for h in DEFAULT_HORIZONS if h <= m.horizon] or [m.horizon]
    else:
        hs = sorted(int(h) for h in horizons)
        if any(h > m.horizon or h < 1 for h in hs):
            raise ConfigError(
                f"score --horizons {hs}: {m.root} holds {m.horizon} predicted frames; "
                f"use horizons in 1..{m.horizon}"
            )
    source = _Source(preds, data_root)
    evals = source.eval_channels(m.channels)
    cell_size = m.extra.get("cell_size")
    if cell_size is None and source.manifest is not None:
        cell_size = source.manifest.cell_size
    spec = EvalSpec(
        m.channels,
        metrics=names,
        horizons=hs,
        ap_thresholds=ap_thresholds,
        eval_channels=evals,
        ego_mask=source.ego_mask(),
        baseline_options={} if cell_size is None else {"cell_size": float(cell_size)},
    )
    ctx_channels = list(m.context_channels or [])
    shown = [c for c in m.channels if c in ctx_channels]
    scored = baseline and preds.context is not None and bool(shown) and m.context > 0
    stored = preds.optional
    evaluator = TestEvaluator(
        spec,
        context=m.context,
        baselines=baseline_names(poses="poses" in stored) if scored else (),
        baseline_channels=shown,
        flow_table=flow_table and m.context > 0,
        sync_on_compute=False,
    )
    has_eval = any(w == "eval" for w, _ in spec.places)
    needs_eval = (evaluator.needs_semantics or evaluator.flow is not None) and has_eval
    n = m.num_sequences
    for start in range(0, n, batch_size):
        rows = slice(start, min(n, start + batch_size))
        p = torch.from_numpy(decode("preds", preds.preds[rows]))
        t = torch.from_numpy(decode("target", preds.target[rows]))
        # evaluation-only channels of the last context frame and the predicted ones
        extra = (
            source.frames(rows, m.context - 1, m.context + m.horizon, evals)
            if needs_eval and m.context > 0
            else None
        )
        sem = None
        if evaluator.needs_semantics:
            sem = spec.semantics(t, None if extra is None else extra[:, 1:])
        ctx = None
        if preds.context is not None:
            ctx = torch.from_numpy(decode("context", preds.context[rows]))
        context = ctx[:, :, [ctx_channels.index(c) for c in shown]] if scored else None
        opt = {k: torch.from_numpy(np.array(stored[k][rows])) for k in stored}
        flow = None
        if evaluator.flow is not None and (extra is not None or not has_eval):
            last = _last_context(source, rows, m, ctx, ctx_channels)
            truth = evaluator.flow_truth(torch.cat((last, t), dim=1), extra)
            flow = FlowBatch.from_sequence(
                truth,
                pred_flow=opt.get("flow"),
                true_flow=opt.get("true_flow"),
                observed=opt.get("observed"),
            )
        evaluator.score(p, t, sem, context=context, poses=opt.get("poses"), flow=flow)
    label = name or str(m.extra.get("backbone") or "model")
    return evaluator.results(label), evaluator.flow_results(label), evaluator.paired_results()


def _last_context(
    source: _Source,
    rows: slice,
    m: Any,
    ctx: torch.Tensor | None,
    ctx_channels: Sequence[str],
) -> torch.Tensor:
    """``(B, 1, C, H, W)`` the predicted channels of the last context frame: from the stored
    context where it holds them, else from the source data set.

    Raises:
        DataError: a channel in neither.
    """
    if ctx is not None and all(c in ctx_channels for c in m.channels):
        return ctx[:, -1:, [list(ctx_channels).index(c) for c in m.channels]]
    if source.array is None or source.manifest is None:
        raise DataError(
            f"score: the occupancy-flow table needs the last context frame of {list(m.channels)}; "
            f"{m.root} stores the context of {list(ctx_channels)} and the source data set "
            "cannot be opened (pass --data-root)"
        )
    missing = [c for c in m.channels if c not in source.manifest.channels]
    if missing:
        raise DataError(f"score: the source data set has no channels {missing}")
    return source.frames(rows, m.context - 1, m.context, list(m.channels))
