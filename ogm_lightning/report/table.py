"""The study's result table: rows of ``mean ± std`` per run x horizon x channel, rendered as
Markdown, text, CSV (through :mod:`ogm_lightning.report.formats`) or rich; see :mod:`ogm_lightning.report`."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ogm_lightning.errors import unknown_name
from ogm_lightning.metrics.registry import METRICS
from ogm_lightning.report.formats import csv_text, markdown_table, text_table
from ogm_lightning.report.row import TableRow
from ogm_lightning.report.skill import format_skill, is_skill_row

if TYPE_CHECKING:
    from rich.table import Table

TABLE_STEM = "metrics"
"""A run's table is ``{TABLE_STEM}.csv`` / ``.md``; :func:`join_reports` looks for the CSV in the
run directory itself or in its ``tables/`` sub-directory."""
TABLE_SUBDIR = "tables"
EXTRA_SUFFIX = "_extra"
"""The second table (the extra diagnostics) is written next to the first as
``{stem}{EXTRA_SUFFIX}.csv`` / ``.md`` (``metrics_extra.csv``, ``comparison_extra.csv``)."""
EXTRA_TITLE = "Blur, object and calibration metrics (occupancy)"
CURVES_CSV = "curves.csv"
CURVES_COLUMNS: tuple[str, ...] = ("run", "channel", "metric", "step", "mean", "std", "value", "n")
"""Columns of :func:`~ogm_lightning.report.curve_rows`: ``mean``/``std`` over sequences,
``value`` pooled over grids."""
COMPARISON_STEM = "comparison"

MINUS = "\u2212"

Result = Mapping[str, Mapping[Any, Mapping[str, Any]]]
"""``OGMMetricCollection.compute()``: ``{"horizons": {(h, ch, m): {...}}, "steps": {...}}``."""


def metric_order() -> tuple[str, ...]:
    """Every registered metric in display order (the registry's order)."""
    return tuple(METRICS)


@dataclass
class MetricTable:
    """Rows of the study's table plus rendering; ``baseline`` names the reference run, if any.

    ``extra``: a second table (the registry's ``"extra"`` metrics) that travels with this one:
    :func:`~ogm_lightning.report.print_table` prints it after this one, ``write_table`` writes it
    as ``{stem}_extra.csv`` / ``.md``, ``read_table`` / ``join_reports`` read and join it,
    :meth:`headline` and ``str()`` include it. :meth:`to_markdown`, :meth:`to_text`,
    :meth:`to_csv`, :meth:`columns` and :meth:`rows` are this table's only.
    """

    entries: list[TableRow]
    metrics: tuple[str, ...] = field(default_factory=metric_order)
    baseline: str | None = None
    extra: MetricTable | None = None

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_results(
        cls, results: Mapping[str, Result] | Result, *, metrics: Sequence[str] | None = None
    ) -> MetricTable:
        """Table from ``OGMMetricCollection.compute()`` outputs.

        Args:
            results: ``{run name: result}`` (runs in display order), or one bare result (rows
                without a run label).
            metrics: column subset / order; default every metric present, in study order.

        Returns:
            rows ordered by horizon, then channel (the collection's order), then run.
        """
        named: Mapping[str, Result] = {"": results} if "horizons" in results else results  # type: ignore[assignment,dict-item]
        rows: dict[tuple[int, str, str], TableRow] = {}
        present: set[str] = set()
        channel_order: list[str] = []
        for run, result in named.items():
            for (h, ch, m), s in result.get("horizons", {}).items():
                present.add(m)
                if ch not in channel_order:
                    channel_order.append(ch)
                row = rows.setdefault((int(h), ch, run), TableRow(int(h), ch, {}, run))
                row.stats[m] = (_float(s["mean"]), _float(s["std"]), int(_float(s.get("n", 0))))
        order = _metric_order(metrics, present)
        run_order = list(named)
        ordered = sorted(
            rows.values(),
            key=lambda r: (r.horizon, channel_order.index(r.channel), run_order.index(r.run)),
        )
        return cls(ordered, metrics=order)

    # ---------------------------------------------------------------- data for loggers
    @property
    def runs(self) -> list[str]:
        """Run labels in order of first appearance."""
        return list(dict.fromkeys(r.run for r in self.entries))

    def headline(self) -> dict[str, float]:
        """Means for a logger: ``"{run}/T{h}/{channel}/{metric}"`` (no ``run/`` when unlabelled),
        of this table and its :attr:`extra` table."""
        out: dict[str, float] = {}
        for r in self.entries:
            prefix = f"{r.run}/" if r.run else ""
            for m in self.metrics:
                if m in r.stats:
                    out[f"{prefix}T{r.horizon}/{r.channel}/{m}"] = r.stats[m][0]
        if self.extra is not None:
            out.update(self.extra.headline())
        return out

    def columns(self) -> list[str]:
        """CSV column names (see module doc), e.g. for ``WandbLogger.log_table(columns=...)``."""
        cols = ["run", "horizon", "channel"]
        for m in self.metrics:
            cols += [f"{m}_mean", f"{m}_std", f"{m}_n"]
            if self.baseline is not None:
                cols.append(f"{m}_change_pct")
        return cols

    def rows(self) -> list[list[Any]]:
        """One list of numbers per row, matching :meth:`columns` (``None`` for a missing value)."""
        data = []
        for r in self.entries:
            line: list[Any] = [r.run, r.horizon, r.channel]
            for m in self.metrics:
                mean, std, n = r.stats.get(m, (math.nan, math.nan, 0))
                line += [float(mean), float(std), int(n)]
                if self.baseline is not None:
                    line.append(r.change.get(m))
            data.append(line)
        return data

    # ---------------------------------------------------------------- rendering
    @property
    def has_runs(self) -> bool:
        return any(r.run for r in self.entries)

    def _key_columns(self) -> list[str]:
        return ["Horizon", "Channel"] + (["Run"] if self.has_runs else [])

    def _key_cells(self, row: TableRow) -> list[str]:
        return [f"T = {row.horizon}", row.channel] + ([row.run] if self.has_runs else [])

    def _cell(self, row: TableRow, m: str) -> str:
        if is_skill_row(row.run):
            return format_skill(row.stats[m][0]) if m in row.stats else "—"
        text = format_stat(m, *row.stats[m][:2]) if m in row.stats else "—"
        if self.baseline is not None:
            if row.run == self.baseline:
                return f"{text} (baseline)"
            text += f" ({format_change(row.change.get(m))})"
        return text

    def _shown(self) -> list[tuple[str, bool]]:
        """Rendered columns: ``(metric, False)`` its value, ``(metric, True)`` its ``n`` (for the
        metrics whose registry entry asks for it: undefined for some sequences)."""
        out: list[tuple[str, bool]] = []
        for m in self.metrics:
            out.append((m, False))
            if METRICS[m].show_n:
                out.append((m, True))
        return out

    def header(self) -> list[str]:
        """Rendered column titles (metrics with their direction arrow; ``n`` columns count the
        sequences behind the mean of the metric on their left)."""
        return self._key_columns() + [
            "n" if is_n else METRICS[m].label for m, is_n in self._shown()
        ]

    def cells(self) -> list[list[str]]:
        """Rendered cells, one list per row (``mean ± std`` and, joined, the change)."""
        return [
            self._key_cells(r)
            + [
                (str(r.stats[m][2]) if m in r.stats and not is_skill_row(r.run) else "—")
                if is_n
                else self._cell(r, m)
                for m, is_n in self._shown()
            ]
            for r in self.entries
        ]

    def _note(self) -> str:
        if all(is_pooled(m) for m in self.metrics):
            return "pooled over every cell and step of the sequences (no spread over sequences)"
        if self.baseline is None:
            return "mean ± std over sequences"
        return (
            f"mean ± std over sequences; change in per cent of the mean against run "
            f"'{self.baseline}' at the same horizon and channel (↓ metrics: negative = better)"
        )

    def to_markdown(self) -> str:
        """GitHub-flavoured Markdown table followed by a one-line note."""
        return markdown_table(self.header(), self.cells(), note=self._note())

    def to_text(self) -> str:
        """Plain fixed-width text (never wraps): terminals without rich, logs, ``str(table)``."""
        rules = {
            i
            for i in range(1, len(self.entries))
            if self.entries[i].horizon != self.entries[i - 1].horizon
        }
        return text_table(self.header(), self.cells(), rules_before=rules, note=self._note())

    def __str__(self) -> str:
        if self.extra is None or not self.extra.entries:
            return self.to_text()
        return f"{self.to_text()}\n{EXTRA_TITLE}\n{self.extra.to_text()}"

    def to_csv(self) -> str:
        """Machine-readable CSV (see module doc): unscaled, full precision."""
        return csv_text(self.columns(), self.rows())

    def to_rich(self, title: str | None = None) -> Table:
        """A ``rich.table.Table``; in a comparison, changes are green when better, red when worse."""
        from rich.table import Table

        table = Table(title=title, caption=self._note())
        for h in self._key_columns():
            table.add_column(h, no_wrap=True)
        shown = self._shown()
        for title in self.header()[len(self._key_columns()) :]:
            table.add_column(title, justify="right", no_wrap=True)
        n_keys = len(self._key_columns())
        for i, (r, cells) in enumerate(zip(self.entries, self.cells())):
            if i and r.horizon != self.entries[i - 1].horizon:
                table.add_section()  # a rule between horizons, as in the study's tables
            styled = cells[:n_keys]
            for (m, is_n), text in zip(shown, cells[n_keys:]):
                c = None if is_n else r.change.get(m)
                if self.baseline is not None and c is not None and c != 0:
                    better = (c > 0) == METRICS[m].higher_is_better
                    text = f"[{'green' if better else 'red'}]{text}[/]"
                styled.append(text)
            table.add_row(*styled)
        return table


def build_tables(
    results: Mapping[str, Result] | Result, *, metrics: Sequence[str] | None = None
) -> MetricTable:
    """The test's tables from ``OGMMetricCollection.compute()`` outputs: the registry's
    ``"study"`` metrics (MSE, IS, AP, Accuracy) first, the ``"extra"`` ones as its
    :attr:`MetricTable.extra` table. With only one kind present that one is the table.

    ``metrics``: restrict to these names (default every metric present).
    """
    named: Mapping[str, Result] = {"": results} if "horizons" in results else results  # type: ignore[assignment,dict-item]
    present = {m for r in named.values() for (_, _, m) in r.get("horizons", {})}
    if metrics is not None:
        _metric_order(metrics, present)  # unknown names are an error
        present &= set(metrics)
    tables = []
    for kind in ("study", "extra"):
        names = [m for m, info in METRICS.items() if info.table == kind and m in present]
        if names:
            tables.append(MetricTable.from_results(results, metrics=names))
    if not tables:
        return MetricTable.from_results(results, metrics=[])
    first = tables[0]
    if len(tables) > 1:
        first.extra = tables[1]
    return first


def group_headline(results: Mapping[str, Result]) -> dict[str, float]:
    """Means of the per-group values (object recall per class / size bucket) for a logger:
    ``"{run}/T{h}/{channel}/{metric}/{group}"``."""
    out: dict[str, float] = {}
    for run, result in results.items():
        prefix = f"{run}/" if run else ""
        for (h, ch, m), groups in result.get("groups", {}).items():
            for label, s in groups.items():
                out[f"{prefix}T{h}/{ch}/{m}/{label}"] = _float(s["mean"])
    return out


def _metric_order(metrics: Sequence[str] | None, present: set[str]) -> tuple[str, ...]:
    if metrics is None:
        return tuple(m for m in METRICS if m in present)
    for m in metrics:
        if m not in METRICS:
            raise unknown_name("metric", m, list(METRICS))
    return tuple(metrics)


def is_pooled(metric: str) -> bool:
    """Whether ``metric`` is pooled over every cell and step of the sequences (the occupancy-flow
    metrics, as the benchmark computes them): one value, no spread over sequences."""
    return METRICS[metric].step_kernel is not None


def format_stat(metric: str, mean: float, std: float) -> str:
    """``"1.64 ± 1.07"`` with the metric's registered scale and decimals (MSE shown x10^2); a
    pooled metric (:func:`is_pooled`) is its value alone, ``"0.514"``."""
    col = METRICS[metric]
    if is_pooled(metric):
        return _num(mean * col.scale, col.digits)
    return f"{_num(mean * col.scale, col.digits)} ± {_num(std * col.scale, col.digits)}"


def format_change(change: float | None) -> str:
    """``"−20.5 %"`` / ``"+0.3 %"``; ``"—"`` when undefined."""
    if change is None or not math.isfinite(change):
        return "—"
    return f"{change:+.1f} %".replace("-", MINUS)


def _num(x: float, digits: int) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.{digits}f}".replace("-", MINUS)


def _float(x: Any) -> float:
    return float(x.item()) if hasattr(x, "item") else float(x)


def flatten_result(
    result: Result, *, prefix: str = "", std: bool = True, steps: bool = False
) -> dict[str, Any]:
    """Scalars for a logger: ``"{prefix}T{h}/{channel}/{metric}"`` -> mean over sequences.

    With ``std`` also ``".../{metric}_std"``; with ``steps`` also
    ``"{prefix}step{t}/{channel}/{metric}"`` (t from 1) for every curve point.
    """
    flat: dict[str, Any] = {}
    for (h, ch, m), s in result["horizons"].items():
        flat[f"{prefix}T{h}/{ch}/{m}"] = s["mean"]
        if std:
            flat[f"{prefix}T{h}/{ch}/{m}_std"] = s["std"]
    if steps:
        for (ch, m), s in result["steps"].items():
            for i, v in enumerate(s["mean"]):
                flat[f"{prefix}step{i + 1}/{ch}/{m}"] = v
    return flat
