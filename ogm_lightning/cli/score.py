"""``python -m ogm_lightning score PRED_DIR``: every registered metric from a predictions directory.

A ``predict`` run stores the predictions, their ground truth and the context frames
(:mod:`ogm_lightning.data.predictions`); scoring them needs no model and no checkpoint, so a
change of a metric or of a metric convention costs one ``score`` per run instead of a retraining.
What is scored, and how it matches ``test``: :func:`ogm_lightning.evaluation.score_predictions`.

The tables are those of ``test`` (:func:`ogm_lightning.evaluation.result_tables`):
``metrics.csv`` / ``.md``, ``metrics_extra.*`` and ``curves.csv``, written to ``--out`` (default:
the ``tables`` directory next to ``PRED_DIR``, where ``test`` writes them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ogm_lightning.evaluation import DEFAULT_AP_THRESHOLDS, result_tables, score_predictions

__all__ = ["add_score_parser", "main"]


def add_score_parser(sub: argparse._SubParsersAction) -> None:
    """The ``score`` subcommand's arguments."""
    sc = sub.add_parser(
        "score", help="every registered metric from a predictions directory (no model needed)"
    )
    sc.add_argument("pred_dir", help="a predict output, <run_dir>/predictions")
    sc.add_argument("--metrics", nargs="+", default=None, help="registry names (default: all)")
    sc.add_argument(
        "--horizons", type=int, nargs="+", default=None, help="default 5 15 (up to the stored)"
    )
    sc.add_argument("--out", default=None, help="table directory (default: <PRED_DIR>/../tables)")
    sc.add_argument("--data", default=None, help="source data set (default: the manifest's)")
    sc.add_argument("--name", default=None, help="the model row's label")
    sc.add_argument(
        "--no-baseline", action="store_true", help="do not score the baselines (Persistence)"
    )
    sc.add_argument(
        "--ap-thresholds", type=int, default=DEFAULT_AP_THRESHOLDS, help="AP bins (test's 100)"
    )


def main(args: argparse.Namespace) -> int:
    """Run ``score``: compute, print and write the tables; returns the exit status."""
    from ogm_lightning.report import print_table, write_curves, write_table

    results = score_predictions(
        args.pred_dir,
        metrics=args.metrics,
        horizons=args.horizons,
        baseline=not args.no_baseline,
        data_root=args.data,
        ap_thresholds=args.ap_thresholds,
        name=args.name,
    )
    # the model row is the first, the baselines (when scored) follow: skill rows as in test
    table = result_tables(results, next(iter(results)))
    out = Path(args.out) if args.out is not None else Path(args.pred_dir).resolve().parent / "tables"
    paths = [*write_table(table, out), write_curves(results, out)]
    print_table(table)
    print(f"tables written to {', '.join(str(p) for p in paths)}")
    return 0
