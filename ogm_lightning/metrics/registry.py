"""The one registry of metrics: everything the collection, the report, the horizon curves and the
loggers need to know about a metric lives in its :class:`MetricInfo`.

Adding a metric: write its per-grid kernel (a :class:`~._stats.StatKernel`) and its metric class
(a :class:`~.grid_metrics.SequenceStatMetric`) in a module of its own, as ``blur.py``,
``calibration.py`` and ``soft_iou.py`` do, then add a :class:`MetricInfo` to :data:`METRICS` here
(or call :func:`register_metric`). ``table`` says which default table shows it: ``"study"`` (the study's
MSE / IS / AP / Accuracy table), ``"extra"`` (further diagnostics, a second table) or
``"occupancy_flow"`` (the Waymo occupancy-flow metrics, pooled per step: they have a
``step_kernel`` instead of a per-grid ``kernel``, are computed by
:class:`~ogm_lightning.metrics.occupancy_flow.OccupancyFlowMetrics` and skipped by the grid
collection; ``needs`` names the inputs they need beyond the occupancy pair).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.channels import DYNAMIC_CLASSES, OCCUPANCY
from ogm_lightning.errors import ConfigError, unknown_name
from ogm_lightning.metrics import functional as MF
from ogm_lightning.metrics._checks import PUBLIC_CODE_THRESHOLDS
from ogm_lightning.metrics._stats import (
    AccuracyStats,
    BinnedAPStats,
    ExactAPStats,
    ImageSimilarityStats,
    MSEStats,
    StatKernel,
)
from ogm_lightning.metrics.blur import (
    BlurShare,
    BlurShareStats,
    CertainEntropy,
    CertainEntropyStats,
)
from ogm_lightning.metrics.calibration import (
    DEFAULT_N_BINS,
    CalibrationError,
    CalibrationStats,
    ece_options,
)
from ogm_lightning.metrics.functional_objects import Backend
from ogm_lightning.metrics.grid_metrics import MSE, Accuracy, AveragePrecision, ImageSimilarity
from ogm_lightning.metrics.object_precision import ObjectPrecision, ObjectPrecisionStats
from ogm_lightning.metrics.objects import (
    DEFAULT_MIN_FRACTION,
    DEFAULT_SIZE_EDGES,
    DEFAULT_TOLERANCE,
    ObjectRecall,
    ObjectRecallStats,
    object_options,
)
from ogm_lightning.metrics.occupancy_flow import (
    FLOW_INPUTS,
    AUCKernel,
    EPEKernel,
    FlowEPE,
    FlowGroundedAUC,
    FlowGroundedSoftIoU,
    FlowOptions,
    OccupancyAUC,
    PooledSoftIoU,
    SoftIoUKernel,
    StepKernel,
)
from ogm_lightning.metrics.soft_iou import SoftIoU, SoftIoUStats, TargetMode, soft_iou_options

__all__ = [
    "METRICS",
    "METRIC_TABLES",
    "SEMANTIC_POSITIVE_THRESHOLD",
    "KernelOptions",
    "MetricInfo",
    "metric_info",
    "metric_names",
    "register_metric",
]

METRIC_TABLES: tuple[str, ...] = ("study", "extra", "occupancy_flow")
"""The default tables a metric can belong to."""

SEMANTIC_POSITIVE_THRESHOLD = 0.5
"""A semantic channel is binary: its AP counts target >= 0.5 as positive."""


@dataclass(frozen=True)
class KernelOptions:
    """The collection's options a kernel may read.

    Attributes:
        thresholds: ``(low, high)`` occupancy category thresholds.
        ap_thresholds: AP bins (``None``: exact AP, every score stored).
        empty_source, empty_target: IS conventions for a category missing from the prediction /
            the target (see :func:`~.functional.image_similarity`); ``is_public`` ignores them.
        no_positive: AP of a set without positive cells: ``"skip"`` (NaN) or ``"zero"``.
        object_classes: classes whose ground-truth components are the objects of object recall:
            the dynamic classes (their channels come as ``semantics`` to the collection's
            ``update``), or ``("occupied",)`` for a data set without semantics.
        object_tolerance, object_min_fraction, object_size_edges, object_backend: see
            :class:`~ogm_lightning.metrics.objects.ObjectRecall`.
        ece_bins: bins of the calibration error. soft_iou_target: ``"soft"`` or ``"occupied"``.
        ego_mask: ``(H, W)`` bool ego footprint (the manifest's ``ego``,
            :meth:`~ogm_lightning.data.format.Manifest.ego_mask`) or ``None``: object recall and
            precision leave out the component that holds it; the study's metrics keep it.
    """

    thresholds: tuple[float, float]
    ap_thresholds: int | None
    empty_source: MF.EmptySource
    no_positive: MF.NoPositive
    empty_target: MF.EmptyTarget = "skip"
    object_classes: tuple[str, ...] = DYNAMIC_CLASSES
    object_tolerance: int = DEFAULT_TOLERANCE
    object_min_fraction: float = DEFAULT_MIN_FRACTION
    object_size_edges: tuple[int, ...] = DEFAULT_SIZE_EDGES
    object_backend: Backend = "auto"
    ece_bins: int = DEFAULT_N_BINS
    soft_iou_target: TargetMode = "soft"
    ego_mask: Tensor | None = None


KernelFactory = Callable[[KernelOptions, str], StatKernel]
"""``(options, channel name) -> StatKernel`` (the channel matters for AP's positive threshold)."""

StepKernelFactory = Callable[[FlowOptions], StepKernel]
"""``(options) -> StepKernel`` of an occupancy-flow metric (per-step sums over all cells)."""


@dataclass(frozen=True)
class MetricInfo:
    """One metric.

    Attributes:
        name: result key (``"mse"``), as in ``{(h, channel, name): stats}``.
        metric_class: the single torchmetrics ``Metric`` (``update(preds, target)`` on grids; an
            occupancy-flow metric's ``update`` takes the inputs of its functional form).
        kernel: builds the per-grid statistics the collection sums (:class:`KernelFactory`);
            ``None`` for a metric that is not a sum of per-grid statistics (the occupancy-flow
            table): the grid collection skips it.
        higher_is_better: direction (tables colour changes, plots put an arrow by it).
        header: column label without the arrow, with the display scale (``"MSE (×10⁻²)"``).
        scale: factor applied to the value for display (100 shows MSE in 10⁻² units).
        digits: decimals shown.
        long_name: name for plot axes (``"Image Similarity"``).
        table: the default table it belongs to, one of :data:`METRIC_TABLES`.
        channels: the predicted channels it applies to (``None``: every channel); the
            collection skips it for the others.
        show_n: the tables show how many sequences entered its mean (a metric that is
            undefined for some sequences, e.g. object recall of a sequence without objects).
        check_options: checks the :class:`KernelOptions` fields this metric reads and returns
            them normalised (raising :class:`~ogm_lightning.errors.ConfigError`); ``None`` for a
            metric that reads only the collection's own arguments.
        needs: inputs beyond the occupancy pair, among
            :data:`~ogm_lightning.metrics.occupancy_flow.FLOW_INPUTS` (``"pred_flow"``: the
            model's flow, ``"true_flow"``: the data's, ``"observed"``: the data's observed mask);
            a collection built for a run that lacks one leaves the metric out.
        step_kernel: builds the per-step statistics of an occupancy-flow metric
            (:class:`StepKernelFactory`), ``None`` for the others.
    """

    name: str
    metric_class: type[Metric]
    kernel: KernelFactory | None
    higher_is_better: bool
    header: str
    scale: float = 1.0
    digits: int = 3
    long_name: str = ""
    table: str = "study"
    channels: tuple[str, ...] | None = None
    show_n: bool = False
    check_options: Callable[[KernelOptions], dict[str, Any]] | None = None
    needs: tuple[str, ...] = ()
    step_kernel: StepKernelFactory | None = None

    def applies_to(self, channel: str) -> bool:
        """Whether the grid collection computes this metric for ``channel`` (never for a metric
        without a per-grid kernel)."""
        return self.kernel is not None and (self.channels is None or channel in self.channels)

    @property
    def label(self) -> str:
        """Column label with the direction arrow, e.g. ``"MSE (×10⁻²) ↓"``."""
        return f"{self.header} {'↑' if self.higher_is_better else '↓'}"

    @property
    def axis_label(self) -> str:
        """Plot axis label: the long name with the direction arrow."""
        return f"{self.long_name or self.header} {'↑' if self.higher_is_better else '↓'}"


def _ap_kernel(opts: KernelOptions, channel: str) -> StatKernel:
    positive = opts.thresholds[1] if channel == OCCUPANCY else SEMANTIC_POSITIVE_THRESHOLD
    if opts.ap_thresholds is None:
        return ExactAPStats(positive, opts.no_positive)
    return BinnedAPStats(opts.ap_thresholds, positive, opts.no_positive)


METRICS: dict[str, MetricInfo] = {}
"""Registry: metric name -> :class:`MetricInfo`, in display order."""


def register_metric(info: MetricInfo) -> MetricInfo:
    """Add ``info`` to :data:`METRICS` (after the others in display order); returns it.

    Raises:
        ConfigError: a name already registered, an unknown ``table`` or ``needs``, or an entry
            without the kernel its table is computed from (``step_kernel`` for
            ``"occupancy_flow"``, ``kernel`` for the others).
    """
    if info.name in METRICS:
        raise ConfigError(f"metric {info.name!r} is already registered")
    if info.table not in METRIC_TABLES:
        raise ConfigError(
            f"metric {info.name!r}: table must be one of {METRIC_TABLES}, got {info.table!r}"
        )
    bad = [n for n in info.needs if n not in FLOW_INPUTS]
    if bad:
        raise ConfigError(f"metric {info.name!r}: needs {bad} unknown; valid: {FLOW_INPUTS}")
    pooled = info.table == "occupancy_flow"
    if (info.step_kernel is None) if pooled else (info.kernel is None):
        what = "a step_kernel" if pooled else "a kernel"
        raise ConfigError(f"metric {info.name!r} of table {info.table!r} needs {what}")
    METRICS[info.name] = info
    return info


for _info in (
    MetricInfo(
        name="mse",
        metric_class=MSE,
        kernel=lambda o, c: MSEStats(),
        higher_is_better=False,
        header="MSE (×10⁻²)",
        scale=100.0,
        digits=2,
        long_name="MSE",
    ),
    MetricInfo(
        name="is",
        metric_class=ImageSimilarity,
        kernel=lambda o, c: ImageSimilarityStats(o.thresholds, o.empty_source, o.empty_target),
        higher_is_better=False,
        header="IS",
        long_name="Image Similarity",
    ),
    # The public OGM metric code's convention (thresholds 0.20 / 0.85, 2 (H + W) for a category
    # missing from either map): the column that compares with the papers that used that code.
    MetricInfo(
        name="is_public",
        metric_class=ImageSimilarity,
        kernel=lambda o, c: ImageSimilarityStats(PUBLIC_CODE_THRESHOLDS, "penalty", "penalty"),
        higher_is_better=False,
        header="IS (public code)",
        long_name="Image Similarity (public code)",
    ),
    MetricInfo(
        name="ap",
        metric_class=AveragePrecision,
        kernel=_ap_kernel,
        higher_is_better=True,
        header="AP",
        long_name="Average Precision",
    ),
    MetricInfo(
        name="accuracy",
        metric_class=Accuracy,
        kernel=lambda o, c: AccuracyStats(o.thresholds),
        higher_is_better=True,
        header="Accuracy",
        long_name="Accuracy",
    ),
):
    register_metric(_info)

_OCC = (OCCUPANCY,)

# The blur / object-disappearance diagnostics of the occupancy channel: a second table.
for _info in (
    MetricInfo(
        name="object_recall",
        metric_class=ObjectRecall,
        kernel=lambda o, c: ObjectRecallStats(
            o.object_classes,
            tolerance=o.object_tolerance,
            min_fraction=o.object_min_fraction,
            size_edges=o.object_size_edges,
            thresholds=o.thresholds,
            backend=o.object_backend,
            ego_mask=o.ego_mask,
        ),
        higher_is_better=True,
        header="Obj. recall (%)",
        scale=100.0,
        digits=1,
        long_name="Object recall",
        table="extra",
        channels=_OCC,
        show_n=True,
        check_options=object_options,
    ),
    MetricInfo(
        name="object_precision",
        metric_class=ObjectPrecision,
        kernel=lambda o, c: ObjectPrecisionStats(
            tolerance=o.object_tolerance,
            thresholds=o.thresholds,
            backend=o.object_backend,
            ego_mask=o.ego_mask,
        ),
        higher_is_better=True,
        header="Obj. precision (%)",
        scale=100.0,
        digits=1,
        long_name="Object precision",
        table="extra",
        channels=_OCC,
        show_n=True,
        check_options=object_options,
    ),
    MetricInfo(
        name="blur",
        metric_class=BlurShare,
        kernel=lambda o, c: BlurShareStats(o.thresholds),
        higher_is_better=False,
        header="Blur (%)",
        scale=100.0,
        digits=1,
        long_name="Blur share",
        table="extra",
        channels=_OCC,
    ),
    MetricInfo(
        name="entropy",
        metric_class=CertainEntropy,
        kernel=lambda o, c: CertainEntropyStats(o.thresholds),
        higher_is_better=False,
        header="Entropy (bits)",
        scale=1.0,
        digits=3,
        long_name="Entropy on certain cells",
        table="extra",
        channels=_OCC,
    ),
    MetricInfo(
        name="soft_iou",
        metric_class=SoftIoU,
        kernel=lambda o, c: SoftIoUStats(o.soft_iou_target, o.thresholds),
        higher_is_better=True,
        header="Soft-IoU (%)",
        scale=100.0,
        digits=1,
        long_name="Soft-IoU",
        table="extra",
        channels=_OCC,
        check_options=soft_iou_options,
    ),
    MetricInfo(
        name="ece",
        metric_class=CalibrationError,
        kernel=lambda o, c: CalibrationStats(o.ece_bins, o.thresholds),
        higher_is_better=False,
        header="ECE (%)",
        scale=100.0,
        digits=2,
        long_name="Calibration error",
        table="extra",
        channels=_OCC,
        check_options=ece_options,
    ),
):
    register_metric(_info)


# The occupancy-flow metrics of the Waymo Open Dataset challenge (occupancy channel), pooled
# over every cell per future step: their own table, computed by OccupancyFlowMetrics.
_OBS, _FLOW, _EPE = ("observed",), ("pred_flow",), ("pred_flow", "true_flow")
for _info in (
    MetricInfo(
        name="occupancy_auc",
        metric_class=OccupancyAUC,
        kernel=None,
        higher_is_better=True,
        header="AUC",
        long_name="Occupancy AUC",
        table="occupancy_flow",
        channels=_OCC,
        step_kernel=lambda o: AUCKernel(o, "all"),
    ),
    MetricInfo(
        name="occupancy_auc_observed",
        metric_class=OccupancyAUC,
        kernel=None,
        higher_is_better=True,
        header="AUC obs.",
        long_name="Occupancy AUC, observed objects",
        table="occupancy_flow",
        channels=_OCC,
        needs=_OBS,
        step_kernel=lambda o: AUCKernel(o, "observed"),
    ),
    MetricInfo(
        name="occupancy_auc_occluded",
        metric_class=OccupancyAUC,
        kernel=None,
        higher_is_better=True,
        header="AUC occ.",
        long_name="Occupancy AUC, occluded objects",
        table="occupancy_flow",
        channels=_OCC,
        needs=_OBS,
        step_kernel=lambda o: AUCKernel(o, "occluded"),
    ),
    MetricInfo(
        name="pooled_soft_iou",
        metric_class=PooledSoftIoU,
        kernel=None,
        higher_is_better=True,
        header="Soft-IoU",
        long_name="Soft-IoU (pooled per step)",
        table="occupancy_flow",
        channels=_OCC,
        step_kernel=lambda o: SoftIoUKernel(o, "all"),
    ),
    MetricInfo(
        name="pooled_soft_iou_observed",
        metric_class=PooledSoftIoU,
        kernel=None,
        higher_is_better=True,
        header="Soft-IoU obs.",
        long_name="Soft-IoU, observed objects",
        table="occupancy_flow",
        channels=_OCC,
        needs=_OBS,
        step_kernel=lambda o: SoftIoUKernel(o, "observed"),
    ),
    MetricInfo(
        name="pooled_soft_iou_occluded",
        metric_class=PooledSoftIoU,
        kernel=None,
        higher_is_better=True,
        header="Soft-IoU occ.",
        long_name="Soft-IoU, occluded objects",
        table="occupancy_flow",
        channels=_OCC,
        needs=_OBS,
        step_kernel=lambda o: SoftIoUKernel(o, "occluded"),
    ),
    MetricInfo(
        name="flow_epe",
        metric_class=FlowEPE,
        kernel=None,
        higher_is_better=False,
        header="EPE (cells)",
        digits=2,
        long_name="Flow end-point error",
        table="occupancy_flow",
        channels=_OCC,
        needs=_EPE,
        step_kernel=EPEKernel,
    ),
    MetricInfo(
        name="flow_grounded_auc",
        metric_class=FlowGroundedAUC,
        kernel=None,
        higher_is_better=True,
        header="Flow-grounded AUC",
        long_name="Flow-grounded occupancy AUC",
        table="occupancy_flow",
        channels=_OCC,
        needs=_FLOW,
        step_kernel=lambda o: AUCKernel(o, grounded=True),
    ),
    MetricInfo(
        name="flow_grounded_soft_iou",
        metric_class=FlowGroundedSoftIoU,
        kernel=None,
        higher_is_better=True,
        header="Flow-grounded Soft-IoU",
        long_name="Flow-grounded soft-IoU",
        table="occupancy_flow",
        channels=_OCC,
        needs=_FLOW,
        step_kernel=lambda o: SoftIoUKernel(o, grounded=True),
    ),
):
    register_metric(_info)


def check_kernel_options(
    where: str, options: Mapping[str, Any] | None, base: KernelOptions
) -> dict[str, Any]:
    """``kernel_options`` of a collection (fields of :class:`KernelOptions` other than the
    collection's own arguments, given in ``base``), checked by every registered metric that reads
    them (:attr:`MetricInfo.check_options`), so that the errors are the metrics' own; returns
    them normalised.

    Raises:
        ConfigError: an unknown option (listing the valid ones), or a bad value.
    """
    opts = dict(options or {})
    own = {"thresholds", "ap_thresholds", "empty_source", "no_positive", "empty_target"}
    valid = [f.name for f in fields(KernelOptions) if f.name not in own]
    bad = [k for k in opts if k not in valid]
    if bad:
        raise ConfigError(f"{where}: unknown kernel_options {bad}; valid: {valid}")
    full = replace(base, **opts)
    checked = {f.name: getattr(full, f.name) for f in fields(KernelOptions) if f.name not in own}
    for info in METRICS.values():
        if info.check_options is not None:
            checked.update(info.check_options(full))
    return checked


def metric_names(table: str | None = "study") -> tuple[str, ...]:
    """Registered names in display order: those of ``table``, or all with ``None``."""
    if table is not None and table not in METRIC_TABLES:
        raise unknown_name("metric table", table, METRIC_TABLES)
    return tuple(n for n, i in METRICS.items() if table is None or i.table == table)


def metric_info(name: str) -> MetricInfo:
    """The entry of ``name``; an unknown name raises a ConfigError listing the valid ones."""
    if name not in METRICS:
        raise unknown_name("metric", name, list(METRICS))
    return METRICS[name]


def check_metric_names(names: Sequence[str], where: str) -> list[str]:
    """``names`` if all registered, else a ConfigError naming ``where`` and the valid names."""
    for n in names:
        if n not in METRICS:
            raise ConfigError(f"{where}: {unknown_name('metric', n, list(METRICS))}")
    return list(names)


