"""``python -m ogm_lightning score PRED_DIR``: every registered metric from a predictions directory.

A ``predict`` run stores the predictions, their ground truth and the context frames
(:mod:`ogm_lightning.data.predictions`); scoring them needs no model and no checkpoint, so a
change of a metric or of a metric convention costs one ``score`` per run instead of a retraining.
What is scored, and how it matches ``test``: :func:`ogm_lightning.evaluation.score_predictions`.

The tables are those of ``test`` (:func:`ogm_lightning.evaluation.result_tables`):
``metrics.csv`` / ``.md``, ``metrics_extra.*``, ``metrics_occupancy_flow.*``, ``metrics_paired.*``
(:mod:`ogm_lightning.evaluation.paired`) and ``curves.csv``, written to ``--out`` (default: the
``tables`` directory next to ``PRED_DIR``, where ``test`` writes them). The command's options are
generated from :func:`score` and the :func:`score_predictions` options it forwards.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ogm_lightning.evaluation import (
    FLOW_TABLE_STEM,
    FLOW_TABLE_TITLE,
    PAIRED_TABLE_TITLE,
    flow_table,
    paired_table,
    result_tables,
    score_tables,
)

__all__ = ["score"]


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
    from ogm_lightning.report import print_table, write_curves, write_table

    results, flow_results, paired_results = score_tables(pred_dir, **options)
    # the model row is the first, the baselines (when scored) follow: skill rows as in test
    table = result_tables(results, next(iter(results)))
    dest = Path(out) if out is not None else Path(pred_dir).resolve().parent / "tables"
    paths = [*write_table(table, dest), write_curves(results, dest)]
    print_table(table)
    flow = flow_table(flow_results)
    if flow is not None:
        paths += write_table(flow, dest, stem=FLOW_TABLE_STEM)
        print_table(flow, title=FLOW_TABLE_TITLE)
    paired = paired_table(paired_results)
    if paired is not None:
        paths += paired.write(dest)
        print(f"\n{PAIRED_TABLE_TITLE}\n{paired}")
    print(f"tables written to {', '.join(str(p) for p in paths)}")
    return 0
