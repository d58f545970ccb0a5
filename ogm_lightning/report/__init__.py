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
sequences. :func:`build_tables` adds the second table of the registry's "extra" metrics (object
recall / precision, blur, entropy, soft-IoU, ECE, occupancy only) as ``table.extra``; it is
printed after the first and written as ``metrics_extra.csv`` / ``.md``; its object columns are
followed by ``n``, the sequences behind the mean (a sequence without objects has no recall).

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

from ogm_lightning.report.files import (
    curve_rows,
    curves_csv,
    find_table,
    join_reports,
    print_table,
    read_table,
    write_curves,
    write_table,
)
from ogm_lightning.report.row import TableRow
from ogm_lightning.report.table import (
    COMPARISON_STEM,
    CURVES_COLUMNS,
    CURVES_CSV,
    EXTRA_SUFFIX,
    EXTRA_TITLE,
    MINUS,
    TABLE_STEM,
    TABLE_SUBDIR,
    MetricTable,
    Result,
    build_tables,
    flatten_result,
    format_change,
    format_stat,
    group_headline,
    metric_order,
)

__all__ = [
    "COMPARISON_STEM",
    "CURVES_COLUMNS",
    "CURVES_CSV",
    "EXTRA_SUFFIX",
    "EXTRA_TITLE",
    "MINUS",
    "TABLE_STEM",
    "TABLE_SUBDIR",
    "MetricTable",
    "Result",
    "TableRow",
    "build_tables",
    "flatten_result",
    "curve_rows",
    "curves_csv",
    "find_table",
    "format_change",
    "format_stat",
    "group_headline",
    "join_reports",
    "metric_order",
    "print_table",
    "read_table",
    "write_curves",
    "write_table",
]
