"""Object recall per class at T = 5 and T = 15 from a run's ``tables/curves.csv`` (written by ``test``).

Each step's pooled recall (``value``: kept / objects over all sequences) is averaged over the
steps 1-5 and 1-15, for the model and for Persistence.

Usage::

    python docs/results/scripts/class_recall.py runs/ablation/anchored-search/warp runs/default-warp
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path


def class_recall(curves: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """``{(run, class): (T=5 mean, T=15 mean)}`` of the per-step pooled recall in a run's
    ``curves.csv``."""
    steps: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    with curves.open() as fh:
        for row in csv.DictReader(fh):
            if row["metric"].startswith("object_recall/") and row["metric"].count("/") == 1:
                cls = row["metric"].split("/")[1]
                if cls[0].isdigit() or cls.startswith(("<", ">")):
                    continue  # a size bucket
                steps[(row["run"], cls)][int(row["step"])] = float(row["value"])
    out = {}
    for key, by_step in steps.items():
        s5 = [by_step[s] for s in range(1, 6) if s in by_step]
        s15 = [by_step[s] for s in range(1, 16) if s in by_step]
        out[key] = (sum(s5) / len(s5), sum(s15) / len(s15))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args()
    print("| run | class | recall T=5 (%) | recall T=15 (%) |")
    print("|---|---|---|---|")
    for run_dir in args.runs:
        for (run, cls), (a, b) in sorted(class_recall(run_dir / "tables" / "curves.csv").items()):
            print(f"| {run_dir.name}/{run} | {cls} | {100 * a:.1f} | {100 * b:.1f} |")


if __name__ == "__main__":
    main()
