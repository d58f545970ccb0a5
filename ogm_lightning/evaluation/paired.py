"""The paired comparison of the model against each baseline, sequence by sequence.

The test table's ``mean ± std`` of two rows spread over sequences: a gap of one std between two
rows may still be a win on nearly every sequence, because hard sequences are hard for every
predictor. The fair test compares the two on the *same* sequence. For each baseline ``b``,
horizon ``h``, channel and metric, the difference of sequence ``i`` is oriented so that
**positive = the model is better**::

    d_i = model_i − b_i   (higher-is-better metrics: AP, Accuracy, soft-IoU, object recall, ...)
    d_i = b_i − model_i   (lower-is-better metrics: MSE, IS, blur share, ECE, ...)

over the sequences where both values are defined (finite). :class:`PairedDifferences` keeps
their sum, sum of squares, count, the count of wins (``d_i > 0``) and of ties (``d_i = 0``) as
sum-reduced states: exact under DDP, constant memory. Its result per key: ``mean`` and ``std``
(sample, ``ddof``) of the ``d_i``, the standard error ``se = std / √n``, ``n``, and the shares
``wins`` / ``ties`` of the ``n`` sequences.

**Beyond the spread** (the one rule of the table): ``|mean| > std``, the mean difference is
larger than the differences' own spread over sequences: the model is better (``mean > 0``) or
worse on most sequences by a similar margin, not on average through a few. It is far stricter
than ``|mean| > 2 se`` (a non-zero mean), which any consistent small gap passes on enough
sequences.

:func:`paired_table` builds the table ``metrics_paired.csv`` / ``.md`` (:data:`PAIRED_TABLE_STEM`)
that ``test`` and ``score`` write beside their other tables: one row :func:`paired_label`
``"paired/<baseline>"`` per horizon and channel.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.errors import ConfigError, ShapeError
from ogm_lightning.metrics._checks import check_ddof
from ogm_lightning.metrics.grid_metrics import mean_std
from ogm_lightning.metrics.registry import METRICS
from ogm_lightning.report.formats import csv_text, markdown_table, text_table

__all__ = [
    "PAIRED_RUN",
    "PAIRED_TABLE_STEM",
    "PAIRED_TABLE_TITLE",
    "PairedDifferences",
    "PairedTable",
    "beyond_the_spread",
    "paired_label",
    "paired_table",
]

Key = tuple[int, str, str]
"""``(horizon, channel, metric)``, as the keys of ``OGMMetricCollection.compute()["horizons"]``."""

PairedResult = dict[str, dict[Key, dict[str, Tensor]]]
"""``{baseline: {(h, channel, metric): {"mean", "std", "se", "n", "wins", "ties"}}}``."""

PAIRED_RUN = "paired"
"""First part of a paired row's label (:func:`paired_label`)."""
PAIRED_TABLE_STEM = "metrics_paired"
"""File stem of the paired table (``metrics_paired.csv`` / ``.md``)."""
PAIRED_TABLE_TITLE = (
    "Paired per-sequence differences against each baseline (positive = model better)"
)

_PARTS = ("sum", "sumsq", "count", "wins", "ties")
_MINUS = "\u2212"


def paired_label(baseline: str) -> str:
    """The label of the paired row against ``baseline``: ``"paired/<baseline>"``."""
    return f"{PAIRED_RUN}/{baseline}"


def beyond_the_spread(mean: float, std: float) -> bool:
    """Whether a mean paired difference is beyond the spread: ``|mean| > std`` (both finite)."""
    return math.isfinite(mean) and math.isfinite(std) and abs(mean) > std


class PairedDifferences(Metric):
    """Per-sequence differences of the model against each baseline, as sums.

    Args:
        keys: the ``(h, channel, metric)`` keys compared (``metric`` a registry name; its
            ``higher_is_better`` orients the difference, see the module doc).
        baselines: the baseline names, one set of states each.
        ddof: delta degrees of freedom of the std (1: sample std, as the test tables).
        kwargs: torchmetrics ``Metric`` options (``sync_on_compute``, ...).

    ``update(baseline, model, reference)`` takes the per-sequence values of one batch,
    ``{key: Tensor (B,)}`` of the model and of the baseline on the same ``B`` sequences in the
    same order (:attr:`~ogm_lightning.metrics.OGMMetricCollection.last_sequence_values`); NaN /
    inf (undefined) on either side leaves that sequence out of that key.

    Raises:
        ConfigError: an unknown metric, repeated keys or baselines.
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better = None

    def __init__(
        self,
        keys: Sequence[Key],
        baselines: Sequence[str],
        *,
        ddof: int = 1,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        name = type(self).__name__
        self.keys = [(int(h), str(ch), str(m)) for h, ch, m in keys]
        self.baselines = list(baselines)
        for _, _, m in self.keys:
            if m not in METRICS:
                raise ConfigError(f"{name}: unknown metric {m!r} in keys; known: {list(METRICS)}")
        if len(set(self.keys)) != len(self.keys):
            raise ConfigError(f"{name}: keys repeat an entry: {self.keys}")
        if len(set(self.baselines)) != len(self.baselines):
            raise ConfigError(f"{name}: baselines repeat a name: {self.baselines}")
        self.ddof = check_ddof(name, ddof)
        # +1: the model wins on a larger value, −1: on a smaller one
        sign = [1.0 if METRICS[m].higher_is_better else -1.0 for _, _, m in self.keys]
        self.register_buffer("_sign", torch.tensor(sign, dtype=torch.float64), persistent=False)
        shape = (len(self.baselines), len(self.keys))
        for part in _PARTS:
            self.add_state(part, torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")

    def update(  # type: ignore[override]
        self, baseline: str, model: Mapping[Key, Tensor], reference: Mapping[Key, Tensor]
    ) -> None:
        """Add one batch of per-sequence values ``{key: (B,)}`` of the model and of ``baseline``.

        Raises:
            ConfigError: an unknown baseline.
            ShapeError: a key missing on either side, or values of different lengths.
        """
        name = type(self).__name__
        if baseline not in self.baselines:
            raise ConfigError(f"{name}: unknown baseline {baseline!r}; built for {self.baselines}")
        if not self.keys:
            return
        missing = [k for k in self.keys if k not in model or k not in reference]
        if missing:
            raise ShapeError(
                f"{name}: per-sequence values of {missing[:3]} missing for the model or "
                f"{baseline!r} (keys given: model {len(model)}, {baseline} {len(reference)})"
            )
        dev = self._sign.device
        mine = torch.stack([model[k].to(dev, torch.float64).reshape(-1) for k in self.keys])
        theirs = torch.stack([reference[k].to(dev, torch.float64).reshape(-1) for k in self.keys])
        if mine.shape != theirs.shape:
            raise ShapeError(
                f"{name}: the model has {mine.shape[1]} sequences per key, {baseline!r} "
                f"{theirs.shape[1]}; both must score the same sequences"
            )
        ok = torch.isfinite(mine) & torch.isfinite(theirs)  # (K, B)
        d = torch.where(ok, (mine - theirs) * self._sign[:, None], torch.zeros_like(mine))
        b = self.baselines.index(baseline)
        self.sum[b] += d.sum(dim=1)
        self.sumsq[b] += (d * d).sum(dim=1)
        self.count[b] += ok.sum(dim=1)
        self.wins[b] += (ok & (d > 0)).sum(dim=1)
        self.ties[b] += (ok & (d == 0)).sum(dim=1)

    def compute(self) -> PairedResult:
        """``{baseline: {key: {"mean", "std", "se", "n", "wins", "ties"}}}`` (float64 scalars;
        ``wins`` / ``ties`` shares of ``n``; NaN where undefined), baselines without a sequence
        left out."""
        mean, std = mean_std(self.sum, self.sumsq, self.count, self.ddof)
        n = self.count
        nan = torch.full_like(n, float("nan"))
        se = torch.where(n > 0, std / n.clamp_min(1).sqrt(), nan)
        wins = torch.where(n > 0, self.wins / n.clamp_min(1), nan)
        ties = torch.where(n > 0, self.ties / n.clamp_min(1), nan)
        out: PairedResult = {}
        for b, baseline in enumerate(self.baselines):
            if not bool((n[b] > 0).any()):
                continue
            out[baseline] = {
                key: {
                    "mean": mean[b, k],
                    "std": std[b, k],
                    "se": se[b, k],
                    "n": n[b, k],
                    "wins": wins[b, k],
                    "ties": ties[b, k],
                }
                for k, key in enumerate(self.keys)
            }
        return out


# -------------------------------------------------------------------- the table


@dataclass
class PairedRow:
    """One row: ``paired/<baseline>`` at one horizon and channel; ``stats[metric]`` holds
    ``(mean, std, se, n, wins, ties)`` of the oriented differences."""

    horizon: int
    channel: str
    baseline: str
    stats: dict[str, tuple[float, float, float, int, float, float]] = field(default_factory=dict)

    @property
    def run(self) -> str:
        return paired_label(self.baseline)


@dataclass
class PairedTable:
    """The paired table: rows by horizon, channel, baseline; columns the metrics (registry
    order). CSV columns: ``run, horizon, channel`` then per metric ``{m}_diff_mean,
    {m}_diff_std, {m}_diff_se, {m}_n, {m}_win_share, {m}_tie_share`` (unscaled, full
    precision); Markdown and text show ``mean ± std (wins %)`` in the metric's display scale,
    ``*`` beyond the spread (:func:`beyond_the_spread`), then a note with the conventions."""

    entries: list[PairedRow]
    metrics: tuple[str, ...]

    def columns(self) -> list[str]:
        """CSV column names."""
        cols = ["run", "horizon", "channel"]
        for m in self.metrics:
            cols += [f"{m}_{p}" for p in ("diff_mean", "diff_std", "diff_se", "n")]
            cols += [f"{m}_win_share", f"{m}_tie_share"]
        return cols

    def rows(self) -> list[list[Any]]:
        """One list per row matching :meth:`columns` (NaN and 0 for a metric a row lacks)."""
        out = []
        nan = math.nan
        for r in self.entries:
            line: list[Any] = [r.run, r.horizon, r.channel]
            for m in self.metrics:
                mean, std, se, n, wins, ties = r.stats.get(m, (nan, nan, nan, 0, nan, nan))
                line += [float(mean), float(std), float(se), int(n), float(wins), float(ties)]
            out.append(line)
        return out

    def headline(self) -> dict[str, float]:
        """Scalars for a logger: ``"paired/<baseline>/T{h}/{channel}/{metric}"`` -> the mean
        difference, ``".../{metric}_wins"`` -> the share of sequences the model wins."""
        out: dict[str, float] = {}
        for r in self.entries:
            for m, (mean, *_, wins, _ties) in r.stats.items():
                out[f"{r.run}/T{r.horizon}/{r.channel}/{m}"] = mean
                out[f"{r.run}/T{r.horizon}/{r.channel}/{m}_wins"] = wins
        return out

    def header(self) -> list[str]:
        """Rendered column titles."""
        return ["Horizon", "Channel", "Run"] + [METRICS[m].header for m in self.metrics]

    def cells(self) -> list[list[str]]:
        """Rendered cells: ``+1.23 ± 0.45 (85 %)``, ``*`` appended beyond the spread."""
        return [
            [f"T = {r.horizon}", r.channel, r.run]
            + [_cell(m, r.stats[m]) if m in r.stats else "—" for m in self.metrics]
            for r in self.entries
        ]

    def note(self) -> str:
        """The conventions printed under the table."""
        return (
            "Per test sequence: d = model − baseline for ↑ metrics, baseline − model for ↓ "
            "metrics (positive = model better), over the sequences where both are defined; "
            "cells: mean ± std of d over sequences (the metric's display scale) and, in "
            "brackets, the share of sequences the model wins (d > 0). * beyond the spread: "
            "|mean| > std of d, the model better (or worse) on most sequences by a similar "
            "margin. The CSV adds the standard error std / √n, n, and the share of ties."
        )

    def to_csv(self) -> str:
        return csv_text(self.columns(), self.rows())

    def to_markdown(self) -> str:
        return markdown_table(self.header(), self.cells(), note=self.note())

    def to_text(self) -> str:
        rules = {
            i
            for i in range(1, len(self.entries))
            if self.entries[i].horizon != self.entries[i - 1].horizon
        }
        return text_table(self.header(), self.cells(), rules_before=rules, note=self.note())

    def __str__(self) -> str:
        return self.to_text()

    def write(self, directory: str | Path) -> list[Path]:
        """Write ``metrics_paired.csv`` and ``.md`` into ``directory`` (created)."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        csv_path, md_path = out / f"{PAIRED_TABLE_STEM}.csv", out / f"{PAIRED_TABLE_STEM}.md"
        csv_path.write_text(self.to_csv(), encoding="utf-8")
        md_path.write_text(self.to_markdown(), encoding="utf-8")
        return [csv_path, md_path]


def _signed(x: float, digits: int) -> str:
    return "nan" if not math.isfinite(x) else f"{x:+.{digits}f}".replace("-", _MINUS)


def _cell(m: str, s: tuple[float, float, float, int, float, float]) -> str:
    info = METRICS[m]
    mean, std, _se, n, wins, _ties = s
    if n == 0:
        return "—"
    scaled = f"{_signed(mean * info.scale, info.digits)} ± "
    scaled += "nan" if not math.isfinite(std) else f"{std * info.scale:.{info.digits}f}"
    mark = " *" if beyond_the_spread(mean, std) else ""
    return f"{scaled} ({100 * wins:.0f} %){mark}"


def paired_table(results: Mapping[str, Mapping[Key, Mapping[str, Any]]]) -> PairedTable | None:
    """The paired table of :meth:`PairedDifferences.compute` results (merged over parts:
    ``{baseline: {(h, channel, metric): stats}}``); ``None`` when there is no row.

    Rows ordered by horizon, channel (first appearance), then baseline (the order of
    ``results``); metrics in registry order.
    """
    rows: dict[tuple[int, str, str], PairedRow] = {}
    channels: list[str] = []
    present: set[str] = set()
    for baseline, per_key in results.items():
        for (h, ch, m), s in per_key.items():
            if int(_f(s["n"])) == 0:
                continue
            if ch not in channels:
                channels.append(ch)
            present.add(m)
            row = rows.setdefault((int(h), ch, baseline), PairedRow(int(h), ch, baseline))
            row.stats[m] = (
                _f(s["mean"]),
                _f(s["std"]),
                _f(s["se"]),
                int(_f(s["n"])),
                _f(s["wins"]),
                _f(s["ties"]),
            )
    if not rows:
        return None
    order = list(results)
    entries = sorted(
        rows.values(), key=lambda r: (r.horizon, channels.index(r.channel), order.index(r.baseline))
    )
    return PairedTable(entries, tuple(m for m in METRICS if m in present))


def _f(x: Any) -> float:
    return float(x.item()) if hasattr(x, "item") else float(x)
