"""The skill rows of a test table: each metric's skill against a baseline row.

``skill = 1 − model / baseline`` for the lower-is-better metrics (MSE, IS, blur share, ...)
and ``model / baseline − 1`` for the higher-is-better ones (AP, Accuracy, object recall,
soft-IoU, ...), per horizon and channel, from the table's means
(:func:`~ogm_lightning.metrics.skill.skill_score`): positive = better than the baseline. The row
against baseline ``b`` is labelled :func:`skill_label` ``"skill/b"`` (``"<name>/skill/b"`` in a
joined comparison); it is rendered as a signed fraction without a std or a change, and written
to the CSV with ``std`` and ``n`` empty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from ogm_lightning.metrics.registry import METRICS
from ogm_lightning.metrics.skill import skill_score
from ogm_lightning.report.row import TableRow

if TYPE_CHECKING:
    from ogm_lightning.report.table import MetricTable

__all__ = ["SKILL_RUN", "add_skill_rows", "format_skill", "is_skill_row", "skill_label"]

SKILL_RUN = "skill"
"""First part of a skill row's label (:func:`skill_label`)."""


def skill_label(reference: str) -> str:
    """The label of the skill row against run ``reference``: ``"skill/<reference>"``."""
    return f"{SKILL_RUN}/{reference}"


def is_skill_row(run: str) -> bool:
    """Whether a row label (``skill/<baseline>`` or, joined, ``<name>/skill/<baseline>``) is a
    skill row."""
    parts = run.split("/")
    return len(parts) >= 2 and parts[-2] == SKILL_RUN


def format_skill(value: float) -> str:
    """``"+0.123"`` / ``"−0.045"``; ``"—"`` when undefined."""
    if not math.isfinite(value):
        return "—"
    return f"{value:+.3f}".replace("-", "\u2212")


def _skill_rows(table: MetricTable, model: str, reference: str) -> list[TableRow]:
    refs = {(r.horizon, r.channel): r for r in table.entries if r.run == reference}
    out = []
    for r in table.entries:
        ref = refs.get((r.horizon, r.channel))
        if r.run != model or ref is None:
            continue
        stats = {}
        for m in table.metrics:
            if m in r.stats and m in ref.stats:
                value = skill_score(r.stats[m][0], ref.stats[m][0], METRICS[m].higher_is_better)
                stats[m] = (value, float("nan"), 0)
        out.append(TableRow(r.horizon, r.channel, stats, skill_label(reference)))
    return out


def add_skill_rows(table: MetricTable, model: str, references: Sequence[str]) -> MetricTable:
    """``table`` (and its extra table) with one :func:`skill_label` row per run of
    ``references`` after the rows of each horizon and channel, in the order of ``references``;
    a reference without rows (or without a ``model`` row beside it) adds none."""
    for t in (table, table.extra):
        if t is None:
            continue
        by_key: dict[tuple[int, str], list[TableRow]] = {}
        for ref in references:
            for r in _skill_rows(t, model, ref):
                by_key.setdefault((r.horizon, r.channel), []).append(r)
        entries: list[TableRow] = []
        for i, r in enumerate(t.entries):
            entries.append(r)
            key = (r.horizon, r.channel)
            nxt = t.entries[i + 1] if i + 1 < len(t.entries) else None
            last_of_key = nxt is None or (nxt.horizon, nxt.channel) != key
            if last_of_key and key in by_key:
                entries.extend(by_key.pop(key))
        t.entries = entries
    return table
