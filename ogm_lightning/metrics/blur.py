"""Blur metrics: how much of the certain ground truth the prediction washes out to "unknown".

* :class:`BlurShare`: share of cells whose ground truth is certain (free ``< 1/3`` or occupied
  ``>= 2/3``) but whose prediction falls in the unknown band ``[1/3, 2/3)``.
* :class:`CertainEntropy`: mean binary entropy (bits) of the prediction on the same certain
  cells: 0 for a confident prediction (0 or 1), 1 for 0.5.

Both are 0 for a perfect prediction and rise to 1 as a prediction washes out to 0.5 everywhere
(lower is better). The entropy also sees the blur that stays inside the free / occupied
categories (0.3 instead of 0), which the share ignores. Only cells with a certain ground truth
count: where the ground truth itself is unknown, an unknown prediction is right. A grid set
without any certain cell has no value (NaN, left out of mean / std).

Built like :mod:`ogm_lightning.metrics.grid_metrics` (same ``update`` / ``compute`` contract);
the kernels have the :class:`~ogm_lightning.metrics._stats.StatKernel` interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from torch import Tensor

from ogm_lightning.channels import OCCUPANCY_THRESHOLDS
from ogm_lightning.metrics._checks import check_thresholds
from ogm_lightning.metrics._stats import StatKernel, _ratio
from ogm_lightning.metrics.functional_objects import blur_counts, entropy_sums
from ogm_lightning.metrics.grid_metrics import SequenceStatMetric


class _CertainCellRatio(StatKernel):
    """``[numerator, certain cells]`` per grid from ``sums(preds, target, thresholds)``; the value
    is their ratio (0 / 0 = NaN: no certain cell)."""

    size = 2
    higher_is_better = False
    sums: Any = None

    def __init__(self, thresholds: tuple[float, float] = OCCUPANCY_THRESHOLDS) -> None:
        self.thresholds = thresholds

    def grid_stats(self, preds: Tensor, target: Tensor) -> Tensor:
        return type(self).sums(preds, target, self.thresholds)

    def reduce(self, stats: Tensor) -> Tensor:
        return _ratio(stats)


class BlurShareStats(_CertainCellRatio):
    """``[certain cells predicted unknown, certain cells]`` per grid."""

    name = "blur"
    sums = staticmethod(blur_counts)


class CertainEntropyStats(_CertainCellRatio):
    """``[sum of the binary entropy (bits) of preds on certain cells, certain cells]`` per grid."""

    name = "entropy"
    sums = staticmethod(entropy_sums)


class BlurShare(SequenceStatMetric):
    """Share of certain ground-truth cells predicted in the unknown band; lower is better.

    Args:
        thresholds: ``(low, high)`` categories, default
            :data:`ogm_lightning.channels.OCCUPANCY_THRESHOLDS` ``(1/3, 2/3)``.

    ``value``: over all certain cells seen; ``mean``/``std``: over per-sequence shares.
    """

    higher_is_better = False

    def __init__(
        self,
        thresholds: Sequence[float] = OCCUPANCY_THRESHOLDS,
        *,
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        self.thresholds = check_thresholds(type(self).__name__, thresholds)
        self.kernel = BlurShareStats(self.thresholds)
        self._add_states()


class CertainEntropy(SequenceStatMetric):
    """Mean binary entropy (bits) of the prediction on certain ground-truth cells; lower is better.

    ``H(p) = -p log2 p - (1 - p) log2 (1 - p)``: 0 at p in {0, 1}, 1 at p = 0.5.

    Args:
        thresholds: ``(low, high)`` categories that decide which ground-truth cells are certain.
    """

    higher_is_better = False

    def __init__(
        self,
        thresholds: Sequence[float] = OCCUPANCY_THRESHOLDS,
        *,
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        self.thresholds = check_thresholds(type(self).__name__, thresholds)
        self.kernel = CertainEntropyStats(self.thresholds)
        self._add_states()
