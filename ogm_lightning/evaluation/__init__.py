"""The evaluation core, free of Lightning: what ``test``, ``score``, validation and the callbacks
all score, with the same functions.

* :mod:`.baselines`: the registry of baselines (Persistence first), each predicting the future
  from the observed frames;
* :class:`EvalSpec`: the metrics of an evaluation (channels, metrics, horizons, AP bins, object
  classes, ego footprint) and the defaults :data:`DEFAULT_HORIZONS`,
  :data:`DEFAULT_AP_THRESHOLDS`;
* :class:`TestEvaluator`: the model and the baselines on the same sequences, one split or two;
* :func:`result_tables`: the test table, a skill row of the model against each baseline;
* :class:`PairedDifferences`, :func:`paired_table`: the paired per-sequence comparison of the
  model against each baseline (``metrics_paired.csv``);
* :class:`LossMean`, :class:`StepMSE`, :class:`BaselineSkill`: validation's loss, per-step MSE
  and skill;
* :func:`score_predictions`: the test metrics of a predictions directory.
"""

from __future__ import annotations

from ogm_lightning.evaluation.baselines import (
    BASELINES,
    Baseline,
    baseline_names,
    ego_motion,
    get_baseline,
    persistence,
    register_baseline,
)
from ogm_lightning.evaluation.evaluator import TestEvaluator, merged
from ogm_lightning.evaluation.flow_table import (
    BASELINE_FLOWS,
    FLOW_TABLE_STEM,
    FLOW_TABLE_TITLE,
    FlowBatch,
    OccupancyFlowTable,
    flow_table,
    object_truth,
    per_step_flow,
    predicted_objects,
)
from ogm_lightning.evaluation.frames import future_frames, prediction_batch
from ogm_lightning.evaluation.paired import (
    PAIRED_TABLE_STEM,
    PAIRED_TABLE_TITLE,
    PairedDifferences,
    PairedTable,
    beyond_the_spread,
    paired_label,
    paired_table,
)
from ogm_lightning.evaluation.score import score_predictions, score_tables
from ogm_lightning.evaluation.semantics import semantic_source, semantic_truth
from ogm_lightning.evaluation.spec import DEFAULT_AP_THRESHOLDS, DEFAULT_HORIZONS, EvalSpec
from ogm_lightning.evaluation.tables import result_headline, result_tables
from ogm_lightning.evaluation.validation import SKILL_METRICS, BaselineSkill, LossMean, StepMSE

__all__ = [
    "BASELINES",
    "BASELINE_FLOWS",
    "DEFAULT_AP_THRESHOLDS",
    "DEFAULT_HORIZONS",
    "SKILL_METRICS",
    "Baseline",
    "BaselineSkill",
    "EvalSpec",
    "FLOW_TABLE_STEM",
    "FLOW_TABLE_TITLE",
    "FlowBatch",
    "LossMean",
    "OccupancyFlowTable",
    "PAIRED_TABLE_STEM",
    "PAIRED_TABLE_TITLE",
    "PairedDifferences",
    "PairedTable",
    "StepMSE",
    "TestEvaluator",
    "baseline_names",
    "beyond_the_spread",
    "ego_motion",
    "flow_table",
    "future_frames",
    "get_baseline",
    "merged",
    "object_truth",
    "paired_label",
    "paired_table",
    "per_step_flow",
    "persistence",
    "prediction_batch",
    "predicted_objects",
    "register_baseline",
    "result_headline",
    "result_tables",
    "score_predictions",
    "score_tables",
    "semantic_source",
    "semantic_truth",
]
