"""The study's result tables: build, render (Markdown, CSV, plain text, rich), write, join runs.

Pure Python / torch (no Lightning). Typical use::

    results = {"predrnnpp": model_metrics.compute(), "persistence": baseline_metrics.compute()}
    table = MetricTable.from_results(results)            # OGMMetricCollection.compute() outputs
    print_table(table)                                    # rich on a terminal, plain text otherwise
    write_table(table, run_dir / "tables")                # metrics.csv + metrics.md
    write_curves(results, run_dir / "tables")             # curves.csv (per-step means / stds)

    cmp = join_reports(["runs/l1", "runs/ssim"], baseline="l1", out_dir="runs/cmp")
    print(cmp)                                            # each cell "mean ± std (change %)"

Table layout (study tables 4.2 / 4.3 / C.1): one row per horizon x channel x run, grouped by
horizon ("T = 5", "T = 15"); columns MSE (x10^-2), IS, AP, Accuracy, each "mean ± std" over
sequences.

CSV (machine-readable, unscaled values: MSE is *not* multiplied by 100): one row per
run x horizon x channel with columns ``run, horizon, channel`` then, per metric ``m`` in
``mse, is, ap, accuracy``: ``m_mean, m_std, m_n`` (``m_n`` = sequences behind mean / std) and, in
a comparison, ``m_change_pct`` (empty for the baseline row or when undefined).

Change in per cent (joined tables): ``100 * (mean - baseline_mean) / |baseline_mean|`` at the same
horizon and channel, for every metric alike. It is the relative change of the *value*, so for the
lower-is-better metrics (MSE, IS) a negative change is an improvement (the study's
"IS -20.5 % at T = 15" is 2.091 vs 2.630), for AP and Accuracy a positive one is.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.metrics.registry import METRICS, MetricInfo
from ogm_lightning.tables import csv_text, markdown_table, text_table

if TYPE_CHECKING:
    from rich.table import Table

TABLE_STEM = "metrics"
"""A run's table is ``{TABLE_STEM}.csv`` / ``.md``; :func:`join_reports` looks for the CSV in the
run directory itself or in its ``tables/`` sub-directory."""
TABLE_SUBDIR = "tables"
CURVES_CSV = "curves.csv"
CURVES_COLUMNS: tuple[str, ...] = ("run", "channel", "metric", "step", "mean", "std", "value", "n")
"""Columns of :func:`curves_csv`: ``mean``/``std`` over sequences, ``value`` pooled over grids."""
COMPARISON_STEM = "comparison"

MINUS = "\u2212"

Result = Mapping[str, Mapping[Any, Mapping[str, Any]]]
"""``OGMMetricCollection.compute()``: ``{"horizons": {(h, ch, m): {...}}, "steps": {...}}``."""

COLUMNS: Mapping[str, MetricInfo] = METRICS
"""The metric registry (:data:`ogm_lightning.metrics.registry.METRICS`), by metric name."""


def metric_order() -> tuple[str, ...]:
    """Every registered metric in display order (the registry's order)."""
    return tuple(METRICS)


@dataclass
class TableRow:
    """One run's metrics at one horizon for one channel.

    ``stats[m] = (mean, std, n)`` unscaled (MSE as a fraction, not x10^-2); ``change[m]`` the
    per-cent change of the mean against the baseline row (``None``: baseline itself or undefined).
    """

    horizon: int
    channel: str
    stats: dict[str, tuple[float, float, int]]
    run: str = ""
    change: dict[str, float | None] = field(default_factory=dict)


@dataclass
class MetricTable:
    """Rows of the study's table plus rendering; ``baseline`` names the reference run, if any."""

    entries: list[TableRow]
    metrics: tuple[str, ...] = field(default_factory=metric_order)
    baseline: str | None = None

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
        """Means for a logger: ``"{run}/T{h}/{channel}/{metric}"`` (no ``run/`` when unlabelled)."""
        out: dict[str, float] = {}
        for r in self.entries:
            prefix = f"{r.run}/" if r.run else ""
            for m in self.metrics:
                if m in r.stats:
                    out[f"{prefix}T{r.horizon}/{r.channel}/{m}"] = r.stats[m][0]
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
        text = format_stat(m, *row.stats[m][:2]) if m in row.stats else "—"
        if self.baseline is not None:
            if row.run == self.baseline:
                return f"{text} (baseline)"
            text += f" ({format_change(row.change.get(m))})"
        return text

    def header(self) -> list[str]:
        """Rendered column titles (metrics with their direction arrow)."""
        return self._key_columns() + [COLUMNS[m].label for m in self.metrics]

    def cells(self) -> list[list[str]]:
        """Rendered cells, one list per row (``mean ± std`` and, joined, the change)."""
        return [self._key_cells(r) + [self._cell(r, m) for m in self.metrics] for r in self.entries]

    def _note(self) -> str:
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
        return self.to_text()

    def to_csv(self) -> str:
        """Machine-readable CSV (see module doc): unscaled, full precision."""
        return csv_text(self.columns(), self.rows())

    def to_rich(self, title: str | None = None) -> Table:
        """A ``rich.table.Table``; in a comparison, changes are green when better, red when worse."""
        from rich.table import Table

        table = Table(title=title, caption=self._note())
        for h in self._key_columns():
            table.add_column(h, no_wrap=True)
        for m in self.metrics:
            table.add_column(COLUMNS[m].label, justify="right", no_wrap=True)
        n_keys = len(self._key_columns())
        for i, (r, cells) in enumerate(zip(self.entries, self.cells())):
            if i and r.horizon != self.entries[i - 1].horizon:
                table.add_section()  # a rule between horizons, as in the study's tables
            styled = cells[:n_keys]
            for m, text in zip(self.metrics, cells[n_keys:]):
                c = r.change.get(m)
                if self.baseline is not None and c is not None and c != 0:
                    better = (c > 0) == COLUMNS[m].higher_is_better
                    text = f"[{'green' if better else 'red'}]{text}[/]"
                styled.append(text)
            table.add_row(*styled)
        return table


def _metric_order(metrics: Sequence[str] | None, present: set[str]) -> tuple[str, ...]:
    if metrics is None:
        return tuple(m for m in METRICS if m in present)
    for m in metrics:
        if m not in METRICS:
            raise ConfigError(f"unknown metric {m!r}; valid metrics: {', '.join(METRICS)}")
    return tuple(metrics)


def format_stat(metric: str, mean: float, std: float) -> str:
    """``"1.64 ± 1.07"`` with the metric's registered scale and decimals (MSE shown x10^2)."""
    col = COLUMNS[metric]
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


# -------------------------------------------------------------------- output


def print_table(
    table: MetricTable, *, title: str | None = None, file: TextIO | None = None
) -> None:
    """Print ``table``: a rich table on an interactive terminal, plain text otherwise (logs and
    pipes keep every cell on one line)."""
    out = file or sys.stdout
    if out.isatty():
        from rich.console import Console

        Console(file=out).print(table.to_rich(title=title))
        return
    if title:
        out.write(f"{title}\n")
    out.write(table.to_text())


def write_table(table: MetricTable, directory: str | Path, *, stem: str = TABLE_STEM) -> list[Path]:
    """Write ``{stem}.csv`` and ``{stem}.md`` into ``directory`` (created); returns both paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / f"{stem}.csv", out / f"{stem}.md"
    csv_path.write_text(table.to_csv(), encoding="utf-8")
    md_path.write_text(table.to_markdown(), encoding="utf-8")
    return [csv_path, md_path]


def curves_csv(results: Mapping[str, Result] | Result) -> str:
    """Per-step curves as CSV: ``run, channel, metric, step, mean, std, value, n`` (step from 1)."""
    named: Mapping[str, Result] = {"": results} if "horizons" in results else results  # type: ignore[assignment,dict-item]
    rows: list[list[Any]] = []
    for run, result in named.items():
        for (ch, m), s in result.get("steps", {}).items():
            means = [_float(v) for v in s["mean"]]
            stds = [_float(v) for v in s["std"]]
            values = [_float(v) for v in s.get("value", s["mean"])]
            counts = [int(_float(v)) for v in s.get("n", [0] * len(means))]
            for t, (mean, std, value, n) in enumerate(zip(means, stds, values, counts)):
                rows.append([run, ch, m, t + 1, mean, std, value, n])
    return csv_text(CURVES_COLUMNS, rows)


def write_curves(results: Mapping[str, Result] | Result, directory: str | Path) -> Path:
    """Write :func:`curves_csv` as ``curves.csv`` into ``directory`` (created)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    path = out / CURVES_CSV
    path.write_text(curves_csv(results), encoding="utf-8")
    return path


# -------------------------------------------------------------------- reading and joining


def find_table(path: str | Path) -> Path:
    """The CSV of a run: ``path`` itself if a file, else ``path/metrics.csv`` or
    ``path/tables/metrics.csv``. Raises :class:`DataError` naming the places looked at."""
    p = Path(path)
    if p.is_file():
        return p
    candidates = [p / f"{TABLE_STEM}.csv", p / TABLE_SUBDIR / f"{TABLE_STEM}.csv"]
    for c in candidates:
        if c.is_file():
            return c
    raise DataError(
        f"no metrics table for run {p}: looked for {', '.join(str(c) for c in candidates)} "
        "(written at the end of `test`)"
    )


def read_table(path: str | Path) -> MetricTable:
    """Read a table written by :func:`write_table` (a run directory or the CSV file itself).

    Raises:
        DataError: no table, or a CSV without the expected columns / numbers.
    """
    p = find_table(path)
    with p.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields = reader.fieldnames or []
        missing = [c for c in ("run", "horizon", "channel") if c not in fields]
        if missing:
            raise DataError(f"{p}: missing column(s) {missing}; found {fields}")
        metrics = tuple(m for m in METRICS if f"{m}_mean" in fields and f"{m}_std" in fields)
        rows = []
        for i, line in enumerate(reader, start=2):
            try:
                stats = {
                    m: (
                        float(line[f"{m}_mean"]),
                        float(line[f"{m}_std"]),
                        int(line.get(f"{m}_n") or 0),
                    )
                    for m in metrics
                }
                rows.append(TableRow(int(line["horizon"]), line["channel"], stats, line["run"]))
            except (TypeError, ValueError) as err:
                raise DataError(f"{p}, line {i}: {err}") from None
    return MetricTable(rows, metrics=metrics)


def _default_name(path: str | Path) -> str:
    p = Path(path)
    if p.is_file():
        p = p.parent
    if p.name == TABLE_SUBDIR:
        p = p.parent
    return p.resolve().name


def join_reports(
    run_dirs: Sequence[str | Path],
    names: Sequence[str] | None = None,
    baseline: str | int | None = None,
    *,
    out_dir: str | Path | None = None,
    metrics: Sequence[str] | None = None,
) -> MetricTable:
    """Join the tables of several runs into one comparison against a baseline run.

    Labels: the first run of each table is called by its name (``names[i]``, default the run
    directory's name); further runs of the same table (e.g. the Persistence baseline that `test`
    evaluates next to the model) are called ``"{name}/{their label}"``.

    Args:
        run_dirs: run directories (``metrics.csv`` in them or in their ``tables/``) or CSV files.
        names: one label per run; default each run directory's name. Empty = default.
        baseline: the reference run, by label (e.g. ``"l1"`` or ``"l1/persistence"``) or by
            index into ``run_dirs``; default the first run.
        out_dir: if given, also write ``comparison.csv`` and ``comparison.md`` there.
        metrics: column subset; default the metrics every run has.

    Returns:
        a :class:`MetricTable` (``str()`` renders it as text) with ``baseline`` set, rows ordered
        by horizon, channel, then run, and ``row.change[m]`` =
        ``100 * (mean - baseline mean) / |baseline mean|`` at the same horizon and channel
        (``None`` for the baseline itself, or when the baseline has no such row or a zero or
        non-finite mean).

    Raises:
        ConfigError: names of the wrong length or repeated, unknown baseline, unknown metric.
        DataError: a run without a readable table.
    """
    if not run_dirs:
        raise ConfigError("report: give at least one run directory")
    if not names:
        names = [_default_name(d) for d in run_dirs]
    names = [str(n) for n in names]
    if len(names) != len(run_dirs):
        raise ConfigError(f"report: {len(names)} names for {len(run_dirs)} runs")
    if len(set(names)) != len(names):
        raise ConfigError(f"report: run names must be distinct; got {names} (pass --names)")

    tables = [read_table(d) for d in run_dirs]
    rows: list[TableRow] = []
    labels: list[str] = []
    for name, table in zip(names, tables):
        runs = table.runs
        for r in table.entries:
            label = name if r.run == runs[0] else f"{name}/{r.run}"
            if label not in labels:
                labels.append(label)
            rows.append(TableRow(r.horizon, r.channel, dict(r.stats), label))

    if baseline is None:
        base = labels[0]
    elif isinstance(baseline, int) and not isinstance(baseline, bool):
        if not -len(names) <= baseline < len(names):
            raise ConfigError(
                f"report: baseline index {baseline} out of range for {len(names)} runs"
            )
        base = names[baseline]
    elif str(baseline) in labels:
        base = str(baseline)
    else:
        raise ConfigError(f"report: unknown baseline {baseline!r}; runs: {', '.join(labels)}")

    common = [m for m in METRICS if all(m in t.metrics for t in tables)]
    order = _metric_order(metrics, set(common))
    for m in order:
        if m not in common:
            raise ConfigError(f"report: metric {m!r} missing in some runs; common: {common}")

    reference = {(r.horizon, r.channel): r for r in rows if r.run == base}
    for r in rows:
        ref = reference.get((r.horizon, r.channel))
        r.change = {m: None if r.run == base else _change(r, ref, m) for m in order}
    channel_order = list(dict.fromkeys(r.channel for r in rows))
    rows.sort(key=lambda r: (r.horizon, channel_order.index(r.channel), labels.index(r.run)))
    result = MetricTable(rows, metrics=order, baseline=base)
    if out_dir is not None:
        write_table(result, out_dir, stem=COMPARISON_STEM)
    return result


def _change(row: TableRow, ref: TableRow | None, metric: str) -> float | None:
    if ref is None or metric not in ref.stats or metric not in row.stats:
        return None
    base, value = ref.stats[metric][0], row.stats[metric][0]
    if not (math.isfinite(base) and math.isfinite(value)) or base == 0:
        return None
    return 100.0 * (value - base) / abs(base)
