"""The model against every baseline of a ``test`` run, with the verdict the result pages use.

Reads ``metrics.csv``, ``metrics_extra.csv`` and ``curves.csv`` of a run's ``tables/`` directory
(written by ``test`` or ``score``) and prints one Markdown table per horizon: the model, each
baseline row (``persistence``, ``ego_motion``), mean ± std over test sequences, and per baseline
``better`` / ``worse`` when the difference of the means exceeds the larger of the two stds
("beyond the spread"), ``tie`` otherwise. Per-class object recall (pooled over sequences, averaged
over the steps up to the horizon, :func:`class_recall.class_recall`) has no std, so it is marked
``better`` / ``worse`` by its mean alone.

When the directory also holds ``metrics_paired.csv`` (the paired table of ``test`` / ``score``),
one more column per baseline, ``paired vs <baseline>``, shows the per-sequence differences
oriented so that positive = the model better: ``mean ± std (share of sequences the model wins)``
and the paired verdict, ``better`` / ``worse`` when ``|mean| > std`` of the differences, ``tie``
otherwise.

Usage::

    python docs/results/scripts/baseline_table.py docs/results/default-warp-poses
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from class_recall import class_recall

# (column prefix in the CSVs, label, scale, higher is better)
METRICS = (
    ("mse", "MSE ×10⁻²", 100.0, False),
    ("is", "IS", 1.0, False),
    ("ap", "AP", 1.0, True),
    ("accuracy", "Accuracy", 1.0, True),
    ("soft_iou", "soft-IoU %", 100.0, True),
    ("object_recall", "object recall %", 100.0, True),
    ("object_precision", "object precision %", 100.0, True),
)
CLASSES = ("vehicle", "pedestrian", "cyclist")


def _rows(tables: Path) -> dict[tuple[str, int], dict[str, float]]:
    out: dict[tuple[str, int], dict[str, float]] = {}
    for name in ("metrics.csv", "metrics_extra.csv"):
        with (tables / name).open() as fh:
            for row in csv.DictReader(fh):
                if row["channel"] != "occupancy" or row["run"].startswith("skill"):
                    continue
                key = (row["run"], int(row["horizon"]))
                out.setdefault(key, {}).update(
                    {k: float(v) for k, v in row.items() if k.endswith(("_mean", "_std"))}
                )
    return out


def paired_rows(tables: Path) -> dict[tuple[str, int], dict[str, float]]:
    """``{(baseline, horizon): {column: value}}`` of ``metrics_paired.csv`` (occupancy), empty
    when the directory has none."""
    path = tables / "metrics_paired.csv"
    if not path.is_file():
        return {}
    out: dict[tuple[str, int], dict[str, float]] = {}
    with path.open() as fh:
        for row in csv.DictReader(fh):
            if row["channel"] != "occupancy":
                continue
            baseline = row["run"].removeprefix("paired/")
            out[(baseline, int(row["horizon"]))] = {
                k: float(v) for k, v in row.items() if k not in ("run", "horizon", "channel")
            }
    return out


def paired_cell(stats: dict[str, float] | None, key: str, scale: float) -> str:
    """``+0.82 ± 0.31 (94 %) better``: the mean and std of the per-sequence differences
    (positive = model better), the share of sequences the model wins, and the paired verdict
    (``better`` / ``worse`` when ``|mean| > std``, else ``tie``); ``—`` without the column."""
    if stats is None or f"{key}_diff_mean" not in stats or not stats.get(f"{key}_n"):
        return "—"
    mean, std = stats[f"{key}_diff_mean"], stats[f"{key}_diff_std"]
    wins = stats[f"{key}_win_share"]
    word = "tie" if not abs(mean) > std else "better" if mean > 0 else "worse"
    return f"{mean * scale:+.3g} ± {std * scale:.2g} ({100 * wins:.0f} %) {word}"


def verdict(model: tuple[float, float], base: tuple[float, float], higher: bool) -> str:
    """``better`` / ``worse`` beyond the spread (|Δ| > the larger std), else ``tie``."""
    delta = model[0] - base[0]
    if abs(delta) <= max(model[1], base[1]):
        return "tie"
    return "better" if (delta > 0) == higher else "worse"


def table(tables: Path) -> str:
    """The Markdown tables of a run's ``tables/`` directory."""
    rows = _rows(tables)
    paired = paired_rows(tables)
    runs = list(dict.fromkeys(r for r, _ in rows))
    model, baselines = runs[0], runs[1:]
    recall = class_recall(tables / "curves.csv")
    lines = []
    for horizon in sorted({h for _, h in rows}):
        head = ["metric", model, *baselines, *(f"vs {b}" for b in baselines)]
        if paired:
            head += [f"paired vs {b}" for b in baselines]
        lines += [f"T = {horizon}", "", "| " + " | ".join(head) + " |"]
        lines.append("|" + "---|" * len(head))
        for key, label, scale, higher in METRICS:
            cells, stats = [label], {}
            for run in runs:
                r = rows[(run, horizon)]
                stats[run] = (r[f"{key}_mean"] * scale, r[f"{key}_std"] * scale)
                cells.append(f"{stats[run][0]:.3g} ± {stats[run][1]:.2g}")
            cells += [verdict(stats[model], stats[b], higher) for b in baselines]
            if paired:
                cells += [paired_cell(paired.get((b, horizon)), key, scale) for b in baselines]
            lines.append("| " + " | ".join(cells) + " |")
        for cls in CLASSES:
            index = 0 if horizon == 5 else 1
            values = {run: recall.get((run, cls), (float("nan"),) * 2)[index] * 100 for run in runs}
            cells = [f"{cls} recall %", *(f"{values[r]:.1f}" for r in runs)]
            cells += [
                "better" if values[model] > values[b] else "worse" if values[model] < values[b]
                else "equal"
                for b in baselines
            ]  # fmt: skip
            if paired:
                cells += ["—"] * len(baselines)
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", type=Path, help="a run's tables/ directory")
    print(table(ap.parse_args().tables))


if __name__ == "__main__":
    main()
