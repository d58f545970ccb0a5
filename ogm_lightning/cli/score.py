"""``python -m ogm_lightning score PRED_DIR``: every registered metric from a predictions directory.

A ``predict`` run stores the predictions, their ground truth and the context frames
(:mod:`ogm_lightning.data.predictions`); scoring them needs no model and no checkpoint, so a
change of a metric or of a metric convention costs one ``score`` per run instead of a retraining.

What is scored, and how it matches ``test``:

* the model row: ``preds`` against ``target``, the frames ``1 .. horizon`` after the context;
* the Persistence row: the last context frame repeated, for the predicted channels that the
  context holds (the model's inputs; ``test`` takes the same frame from the target sequence);
* object recall's ground-truth classes: the dynamic classes among the predicted channels, else
  read from the source data set (``manifest.source.root`` / ``split``, row ``i`` = sequence
  ``i``), as ``test`` reads them from its evaluation-only channels; without them the objects are
  the occupied components of the target;
* the ego footprint of the source data set's manifest (``ego``): object recall and precision
  leave out the component that holds it.

The tables are those of ``test`` (:func:`ogm_lightning.report.build_tables`): ``metrics.csv`` /
``.md``, ``metrics_extra.*`` and ``curves.csv``, written to ``--out`` (default: the ``tables``
directory next to ``PRED_DIR``, where ``test`` writes them). The command's options are
generated from :func:`score` and the :func:`score_predictions` options it forwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ogm_lightning.channels import STORAGE_SCALE
from ogm_lightning.data.format import load_manifest, open_split
from ogm_lightning.data.predictions import Predictions, decode, load_predictions
from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.metrics import build_metric_collection
from ogm_lightning.metrics.objects import DYNAMIC_CLASSES, OCCUPIED_CLASS
from ogm_lightning.metrics.registry import check_metric_names, metric_names

__all__ = ["score", "score_predictions"]

DEFAULT_HORIZONS: tuple[int, ...] = (5, 15)
"""``test``'s default horizons (``model.test_horizons``); those beyond the stored horizon are
dropped."""
DEFAULT_AP_THRESHOLDS = 100
"""``test``'s default AP bins (``model.ap_thresholds``)."""


class _Source:
    """The data set the predictions were made from, if it can be opened."""

    def __init__(self, preds: Predictions, data_root: str | Path | None) -> None:
        src = preds.manifest.source
        root = data_root if data_root is not None else src.get("root")
        self.manifest = None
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

    def channels(self) -> tuple[str, ...]:
        return () if self.manifest is None or self.array is None else self.manifest.channels


def _object_source(
    channels: Sequence[str], source: _Source
) -> tuple[tuple[str, ...], list[tuple[str, int]]]:
    """Object recall's classes and where each comes from (``("target", i)`` or ``("data", i)``)."""
    data_channels = source.channels()
    classes, places = [], []
    for c in DYNAMIC_CLASSES:
        if c in channels:
            classes.append(c)
            places.append(("target", list(channels).index(c)))
        elif c in data_channels:
            classes.append(c)
            places.append(("data", list(data_channels).index(c)))
    if not classes:
        return (OCCUPIED_CLASS,), []
    return tuple(classes), places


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
    """Score a predictions directory with the registered metrics.

    Args:
        pred_dir: a ``predict`` output (``<run_dir>/predictions``).
        metrics: registry names (default: every registered metric, as ``test``).
        horizons: frames averaged over (default ``(5, 15)``, those up to the stored horizon).
        baseline: also score Persistence (needs the context frames).
        data_root: the source data set (default: the one the manifest names, when it exists).
        ap_thresholds: AP bins (``None``: exact AP).
        batch_size: sequences per update.
        name: the model row's label (default: the backbone the manifest records, else
            ``"model"``).

    Returns:
        ``{row name: OGMMetricCollection.compute() result}``: the model, then ``"persistence"``.

    Raises:
        ConfigError: unknown metrics, horizons longer than the stored ones.
        DataError: an unreadable predictions directory or data set.
    """
    preds = load_predictions(pred_dir)
    m = preds.manifest
    names = list(metric_names(None)) if metrics is None else check_metric_names(metrics, "score --metrics")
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
    classes, places = _object_source(m.channels, source)
    kernel_options = {"object_classes": classes, "ego_mask": source.ego_mask()}

    def collection(channels: Sequence[str]):
        return build_metric_collection(
            list(channels),
            horizons=hs,
            metrics=names,
            ap_thresholds=ap_thresholds,
            kernel_options=kernel_options,
        )

    model = collection(m.channels)
    ctx_channels = list(m.context_channels or [])
    persist_channels = [c for c in m.channels if c in ctx_channels]
    persistence = None
    if baseline and preds.context is not None and persist_channels and m.context > 0:
        persistence = collection(persist_channels)
    n = m.num_sequences
    for start in range(0, n, batch_size):
        rows = slice(start, min(n, start + batch_size))
        p = torch.from_numpy(decode("preds", preds.preds[rows]))
        t = torch.from_numpy(decode("target", preds.target[rows]))
        sem = _semantics(places, t, source, rows, m.context, m.horizon)
        model.update(p, t, sem)
        if persistence is not None:
            ctx = torch.from_numpy(decode("context", preds.context[rows, -1:]))
            last = ctx[:, :, [ctx_channels.index(c) for c in persist_channels]]
            tp = t[:, :, [list(m.channels).index(c) for c in persist_channels]]
            persistence.update(last.expand_as(tp), tp, sem)
    label = name or str(m.extra.get("backbone") or "model")
    out = {label: model.compute()}
    if persistence is not None:
        out["persistence"] = persistence.compute()
    return out


def _semantics(
    places: list[tuple[str, int]],
    target: torch.Tensor,
    source: _Source,
    rows: slice,
    context: int,
    horizon: int,
) -> torch.Tensor | None:
    """``(B, horizon, K, H, W)`` ground truth of object recall's classes, or ``None``."""
    if not places:
        return None
    parts = []
    for where, i in places:
        if where == "target":
            parts.append(target[:, :, i])
        else:
            assert source.array is not None
            raw = np.asarray(source.array[rows, context : context + horizon, i])
            parts.append(torch.from_numpy(raw.astype(np.float32) / np.float32(STORAGE_SCALE)))
    return torch.stack(parts, dim=2)


def score(pred_dir: str | Path, *, out: str | Path | None = None, **options: Any) -> int:
    """Score a predictions directory: compute, print and write the tables of ``test``.

    Args:
        pred_dir: a ``predict`` output (``<run_dir>/predictions``).
        out: table directory (default: ``tables`` next to ``pred_dir``).
        **options: :func:`score_predictions` options (``metrics``, ``horizons``, ``baseline``,
            ``data_root``, ``ap_thresholds``, ``batch_size``, ``name``).

    Returns:
        The exit status, 0.
    """
    from ogm_lightning.report import build_tables, print_table, write_curves, write_table
    from ogm_lightning.report.skill import add_skill_rows

    results = score_predictions(pred_dir, **options)
    # the model row is the first, Persistence (when scored) the second: a skill row as in test
    model = next(iter(results))
    table = add_skill_rows(build_tables(results), model, "persistence")
    dest = Path(out) if out is not None else Path(pred_dir).resolve().parent / "tables"
    paths = [*write_table(table, dest), write_curves(results, dest)]
    print_table(table)
    print(f"tables written to {', '.join(str(p) for p in paths)}")
    return 0
