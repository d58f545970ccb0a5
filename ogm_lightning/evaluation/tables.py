"""The tables of ``test`` and ``score`` from their results: one row per run, a skill row of the
model against each baseline, and the scalars a logger receives."""

from __future__ import annotations

from collections.abc import Mapping

from ogm_lightning.report import MetricTable, Result, build_tables, group_headline
from ogm_lightning.report.skill import add_skill_rows

__all__ = ["result_headline", "result_tables"]


def result_tables(results: Mapping[str, Result], model: str) -> MetricTable:
    """The study's table and its extra table (:func:`~ogm_lightning.report.build_tables`) of
    ``results`` (``{run: OGMMetricCollection.compute()}``, the model and the baselines), with a
    skill row of ``model`` against every other run after each horizon and channel."""
    return add_skill_rows(build_tables(results), model, [r for r in results if r != model])


def result_headline(results: Mapping[str, Result], table: MetricTable) -> dict[str, float]:
    """Scalars for a logger: the means of ``table`` (``"{run}/T{h}/{channel}/{metric}"``, skill
    rows included) and the per-group ones of ``results``
    (:func:`~ogm_lightning.report.group_headline`)."""
    return {**table.headline(), **group_headline(results)}
