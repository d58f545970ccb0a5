"""A run's tables on disk: print, write, read back, and join several runs into a comparison."""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.metrics.registry import METRICS
from ogm_lightning.report.formats import csv_text
from ogm_lightning.report.row import TableRow
from ogm_lightning.report.skill import is_skill_row
from ogm_lightning.report.table import (
    COMPARISON_STEM,
    CURVES_COLUMNS,
    CURVES_CSV,
    EXTRA_SUFFIX,
    EXTRA_TITLE,
    TABLE_STEM,
    TABLE_SUBDIR,
    MetricTable,
    Result,
    _float,
    _metric_order,
)

# -------------------------------------------------------------------- output


def print_table(
    table: MetricTable, *, title: str | None = None, file: TextIO | None = None
) -> None:
    """Print ``table``, then its :attr:`~MetricTable.extra` table: rich tables on an interactive
    terminal, plain text otherwise (logs and pipes keep every cell on one line)."""
    out = file or sys.stdout
    parts = [(title, table)]
    if table.extra is not None and table.extra.entries:
        parts.append((EXTRA_TITLE, table.extra))
    for i, (head, t) in enumerate(parts):
        if out.isatty():
            from rich.console import Console

            Console(file=out).print(t.to_rich(title=head))
            continue
        if i:
            out.write("\n")
        if head:
            out.write(f"{head}\n")
        out.write(t.to_text())


def write_table(table: MetricTable, directory: str | Path, *, stem: str = TABLE_STEM) -> list[Path]:
    """Write ``{stem}.csv`` and ``{stem}.md`` into ``directory`` (created), and the
    :attr:`~MetricTable.extra` table as ``{stem}_extra.csv`` / ``.md``; returns the paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    parts = [(stem, table)]
    if table.extra is not None and table.extra.entries:
        parts.append((stem + EXTRA_SUFFIX, table.extra))
    for name, t in parts:
        csv_path, md_path = out / f"{name}.csv", out / f"{name}.md"
        csv_path.write_text(t.to_csv(), encoding="utf-8")
        md_path.write_text(t.to_markdown(), encoding="utf-8")
        paths += [csv_path, md_path]
    return paths


def curve_rows(results: Mapping[str, Result] | Result) -> list[list[Any]]:
    """Per-step curves as rows of :data:`~ogm_lightning.report.CURVES_COLUMNS`: ``run, channel,
    metric, step, mean, std, value, n`` (step from 1), e.g. for a logger's table.

    The per-group curves of a metric (object recall per class and per size bucket) follow the
    plain curves with ``metric`` written ``"{metric}/{group}"`` (``object_recall/pedestrian``,
    ``object_recall/<=4``).
    """
    named: Mapping[str, Result] = {"": results} if "horizons" in results else results  # type: ignore[assignment,dict-item]
    rows: list[list[Any]] = []
    for run, result in named.items():
        curves = list(result.get("steps", {}).items())
        for (ch, m), groups in result.get("group_steps", {}).items():
            curves += [((ch, f"{m}/{g}"), s) for g, s in groups.items()]
        for (ch, m), s in curves:
            means = [_float(v) for v in s["mean"]]
            stds = [_float(v) for v in s["std"]]
            values = [_float(v) for v in s.get("value", s["mean"])]
            counts = [int(_float(v)) for v in s.get("n", [0] * len(means))]
            for t, (mean, std, value, n) in enumerate(zip(means, stds, values, counts)):
                rows.append([run, ch, m, t + 1, mean, std, value, n])
    return rows


def curves_csv(results: Mapping[str, Result] | Result) -> str:
    """:func:`curve_rows` as CSV text."""
    return csv_text(CURVES_COLUMNS, curve_rows(results))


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
    """Read a table written by :func:`write_table` (a run directory or the CSV file itself),
    with its extra table when ``{stem}_extra.csv`` lies next to it.

    Raises:
        DataError: no table, or a CSV without the expected columns / numbers.
    """
    p = find_table(path)
    table = _read_csv(p)
    extra = p.with_name(f"{p.stem}{EXTRA_SUFFIX}{p.suffix}")
    if not p.stem.endswith(EXTRA_SUFFIX) and extra.is_file():
        table.extra = _read_csv(extra)
    return table


def _read_csv(p: Path) -> MetricTable:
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
        out_dir: if given, also write ``comparison.csv`` and ``comparison.md`` there (and
            ``comparison_extra.*`` for the extra tables).
        metrics: column subset; default the metrics every run has.

    When every run also has an extra table (``metrics_extra.csv``), they are joined the same
    way into the result's :attr:`~MetricTable.extra` table.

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
    extras = [t.extra for t in tables]
    has_extra = all(e is not None and e.entries for e in extras)
    if metrics is None:
        result = _join(tables, names, baseline, None)
        if has_extra:
            result.extra = _join(extras, names, baseline, None)  # type: ignore[arg-type]
    else:
        _metric_order(metrics, set())  # unknown names are an error
        in_extra = {m for e in extras if e is not None for m in e.metrics}
        second = [m for m in metrics if m in in_extra and has_extra]
        first = [m for m in metrics if m not in second]
        if first:
            result = _join(tables, names, baseline, first)
            if second:
                result.extra = _join(extras, names, baseline, second)  # type: ignore[arg-type]
        else:
            result = _join(extras, names, baseline, second)  # type: ignore[arg-type]
    if out_dir is not None:
        write_table(result, out_dir, stem=COMPARISON_STEM)
    return result


def _join(
    tables: Sequence[MetricTable],
    names: Sequence[str],
    baseline: str | int | None,
    metrics: Sequence[str] | None,
) -> MetricTable:
    """One table's comparison (see :func:`join_reports`)."""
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
    return MetricTable(rows, metrics=order, baseline=base)


def _change(row: TableRow, ref: TableRow | None, metric: str) -> float | None:
    if (
        ref is None
        or is_skill_row(row.run)
        or is_skill_row(ref.run)
        or metric not in ref.stats
        or metric not in row.stats
    ):
        return None
    base, value = ref.stats[metric][0], row.stats[metric][0]
    if not (math.isfinite(base) and math.isfinite(value)) or base == 0:
        return None
    return 100.0 * (value - base) / abs(base)
