"""OGM metrics as torchmetrics: MSE, Image Similarity, Average Precision and Accuracy.

* Single metrics (:mod:`.grid_metrics`): ``update(preds, target)`` with grids ``(..., H, W)`` in
  [0, 1] (dimension 0 = sequences); ``compute()`` -> ``{"value", "mean", "std", "n"}``: the
  pooled value and mean +- std over sequences.
* :func:`build_metric_collection` (:mod:`.collection`): every channel x horizon x step from
  ``(B, T, C, H, W)`` future frames, one ``Metric`` (DDP-exact sums).
* :mod:`.registry`: the one registry of metric metadata (:data:`METRICS`: name, class, kernel,
  direction, display scale, column label, table), read by the collection, the report, the
  horizon curves and the loggers.
* The blur / object-disappearance / calibration diagnostics (registry table ``"extra"``,
  occupancy only): :class:`ObjectRecall`, :class:`ObjectPrecision`, :class:`BlurShare`,
  :class:`CertainEntropy`, :class:`SoftIoU`, :class:`CalibrationError`.
* The occupancy-flow metrics of the Waymo occupancy and flow challenge (registry table
  ``"occupancy_flow"``, :mod:`.occupancy_flow`): :class:`OccupancyAUC`, :class:`PooledSoftIoU`,
  :class:`FlowEPE`, :class:`FlowGroundedAUC`, :class:`FlowGroundedSoftIoU`, pooled per step over
  every cell; :class:`OccupancyFlowMetrics` computes the table.
* :mod:`.functional`: the per-grid functions (exact vectorised L1 distance transform, IS, AP, ...)
  and the occupancy-flow functional forms (:mod:`.functional_flow`).

Category thresholds ``(low, high)``: free ``p < low``, unknown ``low <= p < high``, occupied
``p >= high``; default the study's ``(1/3, 2/3)``, the public code's ``(0.20, 0.85)`` is
:data:`PUBLIC_CODE_THRESHOLDS`.
"""

from ogm_lightning.metrics._checks import DEFAULT_THRESHOLDS, PUBLIC_CODE_THRESHOLDS
from ogm_lightning.metrics.blur import BlurShare, CertainEntropy
from ogm_lightning.metrics.calibration import CalibrationError
from ogm_lightning.metrics.collection import (
    OGMMetricCollection,
    build_metric_collection,
)
from ogm_lightning.metrics.functional import (
    accuracy,
    average_precision_exact,
    categorize,
    image_similarity,
    l1_distance_transform,
    mse,
)
from ogm_lightning.metrics.functional_flow import (
    flow_epe,
    flow_grounded_auc,
    flow_grounded_soft_iou,
    flow_origins,
    occupancy_auc,
    pooled_soft_iou,
)
from ogm_lightning.metrics.functional_objects import kept_objects
from ogm_lightning.metrics.grid_metrics import (
    MSE,
    Accuracy,
    AveragePrecision,
    ImageSimilarity,
    SequenceStatMetric,
    mean_std,
)
from ogm_lightning.metrics.object_precision import ObjectPrecision
from ogm_lightning.metrics.objects import (
    OCCUPIED_CLASS,
    ObjectRecall,
)
from ogm_lightning.metrics.occupancy_flow import (
    FLOW_INPUTS,
    FlowEPE,
    FlowGroundedAUC,
    FlowGroundedSoftIoU,
    FlowTruth,
    OccupancyAUC,
    OccupancyFlowMetrics,
    PooledSoftIoU,
    check_truth,
)
from ogm_lightning.metrics.registry import (
    METRIC_TABLES,
    METRICS,
    KernelOptions,
    MetricInfo,
    metric_info,
    metric_names,
    register_metric,
)
from ogm_lightning.metrics.soft_iou import SoftIoU

__all__ = [
    "DEFAULT_THRESHOLDS",
    "FLOW_INPUTS",
    "METRICS",
    "METRIC_TABLES",
    "MSE",
    "OCCUPIED_CLASS",
    "PUBLIC_CODE_THRESHOLDS",
    "Accuracy",
    "AveragePrecision",
    "BlurShare",
    "CalibrationError",
    "CertainEntropy",
    "FlowEPE",
    "FlowGroundedAUC",
    "FlowGroundedSoftIoU",
    "FlowTruth",
    "ImageSimilarity",
    "KernelOptions",
    "MetricInfo",
    "OGMMetricCollection",
    "ObjectPrecision",
    "ObjectRecall",
    "OccupancyAUC",
    "OccupancyFlowMetrics",
    "PooledSoftIoU",
    "SequenceStatMetric",
    "SoftIoU",
    "accuracy",
    "average_precision_exact",
    "build_metric_collection",
    "categorize",
    "check_truth",
    "flow_epe",
    "flow_grounded_auc",
    "flow_grounded_soft_iou",
    "flow_origins",
    "image_similarity",
    "kept_objects",
    "l1_distance_transform",
    "mean_std",
    "metric_info",
    "metric_names",
    "mse",
    "occupancy_auc",
    "pooled_soft_iou",
    "register_metric",
]
