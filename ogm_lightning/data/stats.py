"""The class table of a data set (the study's Table 5.1): samples, frames and cells per class."""

from __future__ import annotations

from ogm_lightning.channels import SEMANTIC_CLASSES
from ogm_lightning.data.format import Manifest

OCCUPANCY_CATEGORIES = ("occupied", "free_space", "unknown_space")


def class_table_rows(manifest: Manifest) -> list[dict[str, object]]:
    """One row per split × class with counts and shares of samples, frames and cells.

    Shares are per cent of the split's samples, frames and cells (H·W per frame).
    """
    rows: list[dict[str, object]] = []
    h, w = manifest.grid_shape
    for split, info in manifest.splits.items():
        counts = manifest.class_counts.get(split, {})
        frames = info.num_sequences * info.sequence_length
        totals = {"samples": info.num_sequences, "frames": frames, "cells": frames * h * w}
        for name in (*SEMANTIC_CLASSES, *OCCUPANCY_CATEGORIES):
            if name not in counts:
                continue
            row: dict[str, object] = {"split": split, "class": name}
            for key in ("samples", "frames", "cells"):
                n = int(counts[name].get(key, 0))
                row[key] = n
                row[f"{key}_pct"] = 100.0 * n / totals[key] if totals[key] else 0.0
            rows.append(row)
    return rows


def format_class_table(manifest: Manifest) -> str:
    """Plain-text table of :func:`class_table_rows` for printing."""
    rows = class_table_rows(manifest)
    if not rows:
        return f"{manifest.root}: the manifest holds no class counts"
    head = f"{'split':<10} {'class':<14} {'samples':>16} {'frames':>18} {'cells':>24}"
    lines = [f"class statistics of {manifest.root}", head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['split']:<10} {r['class']:<14} "
            f"{r['samples']:>8} ({r['samples_pct']:5.1f}%) "
            f"{r['frames']:>10} ({r['frames_pct']:5.1f}%) "
            f"{r['cells']:>15} ({r['cells_pct']:5.1f}%)"
        )
    if not manifest.semantic_available:
        lines.append("(semantic channels are absent in this data set)")
    return "\n".join(lines)
