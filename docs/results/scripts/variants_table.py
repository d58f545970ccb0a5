"""Several trained variants against one baseline, paired per sequence: one Markdown table per
horizon, a row per variant, a column per metric.

Each cell is the mean of the per-sequence differences against the baseline, oriented so that
positive = the variant better, in the display scale of :mod:`baseline_table` (MSE ×10⁻², soft-IoU
and object metrics in points), with the share of sequences the variant wins; **bold** when the
variant is better beyond the spread (|mean| > std of the differences), ``worse`` after the cell
when it is worse beyond it, plain when it is a tie. The
per-class recall columns are pooled (no spread): the variant's value minus the baseline's.

Reads ``metrics_paired.csv`` and ``curves.csv`` of each variant's tables directory.

Usage::

    python docs/results/scripts/variants_table.py [--baseline ego_motion] [--summary] NAME=DIR ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

from baseline_table import CLASSES, METRICS, paired_rows
from class_recall import class_recall


def cell(stats: dict[str, float] | None, key: str, scale: float) -> str:
    """``**+0.29** (99 %)`` better beyond the spread, ``−0.49 (1 %) worse`` worse beyond it,
    ``+0.06 (74 %)`` a tie; ``—`` without data."""
    if stats is None or not stats.get(f"{key}_n"):
        return "—"
    mean, std = stats[f"{key}_diff_mean"], stats[f"{key}_diff_std"]
    text = f"{mean * scale:+.3g}".replace("-", "−")
    if mean > std:
        text = f"**{text}**"
    text = f"{text} ({100 * stats[f'{key}_win_share']:.0f} %)"
    return f"{text} worse" if -mean > std else text


def _spread(values: list[float], scale: float) -> str:
    """``+0.07 ± 0.03``: mean and sample std of the rows' mean differences (``—`` for fewer than
    two)."""
    if len(values) < 2:
        return "—"
    mean = sum(values) / len(values)
    std = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5
    return f"{mean * scale:+.3g} ± {std * scale:.2g}".replace("-", "−")


def table(variants: list[tuple[str, Path]], baseline: str, summary: bool = False) -> str:
    """The tables; with ``summary`` a last row gives, per metric, the mean ± std over the rows
    (e.g. training seeds) of their mean paired differences."""
    lines = []
    recalls = {name: class_recall(d / "curves.csv") for name, d in variants}
    paired = {name: paired_rows(d) for name, d in variants}
    horizons = sorted({h for p in paired.values() for _, h in p})
    for horizon in horizons:
        index = 0 if horizon == 5 else 1
        head = ["variant", *(label for _, label, _, _ in METRICS)]
        head += [f"{c} recall" for c in CLASSES]
        lines += [f"T = {horizon}, paired against {baseline}", ""]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for name, _ in variants:
            stats = paired[name].get((baseline, horizon))
            cells = [name, *(cell(stats, key, scale) for key, _, scale, _ in METRICS)]
            rec = recalls[name]
            for cls in CLASSES:
                mine = rec.get(("predrnnpp", cls)) or next(
                    (v for (run, c), v in rec.items() if c == cls and run not in (
                        "persistence", "ego_motion")), None
                )  # fmt: skip
                base = rec.get((baseline, cls))
                cells.append(
                    "—" if mine is None or base is None
                    else f"{100 * (mine[index] - base[index]):+.1f}".replace("-", "−")
                )  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        if summary:
            cells = ["mean ± std over the rows"]
            for key, _, scale, _ in METRICS:
                vals = [
                    st[f"{key}_diff_mean"]
                    for st in (paired[n].get((baseline, horizon)) for n, _ in variants)
                    if st is not None and st.get(f"{key}_n")
                ]
                cells.append(_spread(vals, scale))
            cells += ["—"] * len(CLASSES)
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="ego_motion")
    ap.add_argument("--summary", action="store_true", help="add the mean ± std over the rows")
    ap.add_argument("variants", nargs="+", help="NAME=DIR, DIR a tables directory")
    args = ap.parse_args()
    variants = []
    for item in args.variants:
        name, _, d = item.partition("=")
        variants.append((name, Path(d)))
    print(table(variants, args.baseline, args.summary))


if __name__ == "__main__":
    main()
