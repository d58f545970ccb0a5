"""The four OGM metrics as torchmetrics ``Metric`` s, each with mean +- std over sequences.

Input convention of every ``update(preds, target)``: tensors ``(..., H, W)`` of equal shape with
values in [0, 1]; every leading index is one grid pair, and **dimension 0 indexes sequences**
(``(B, T, H, W)``: B sequences of T grids; ``(N, H, W)``: N sequences of one grid; ``(H, W)``: one
grid). A sequence must arrive within one ``update`` call.

Every metric keeps

* the *pooled* statistics over all grids seen (``value``: e.g. MSE over all cells, AP over all
  cells of the data set), and
* the sum, sum of squares and count of the *per-sequence* values (``mean``, ``std``: the study's
  "mean +- std over test sequences"; a sequence's value is the metric over its grids),

all as sums, so DDP reduction is exact and memory constant (except exact AP, which stores the
scores). ``compute()`` returns ``{"value", "mean", "std", "n"}`` (float64 scalars; ``n`` is the
number of sequences that entered mean and std). The std is the **sample** std (``ddof=1``) by
default; ``ddof=0`` gives the population std (numpy's default). It is NaN when ``n <= ddof``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics import functional as MF
from ogm_lightning.metrics._checks import (
    DEFAULT_THRESHOLDS,
    check_ddof,
    check_pair,
    check_probability,
    check_thresholds,
    sequences_and_grids,
)
from ogm_lightning.metrics._stats import (
    AccuracyStats,
    BinnedAPStats,
    ImageSimilarityStats,
    MSEStats,
    StatKernel,
)

_F64 = torch.float64


def mean_std(total: Tensor, total_sq: Tensor, count: Tensor, ddof: int) -> tuple[Tensor, Tensor]:
    """Mean and std from sums ``(...)``: ``var = (sum_sq - sum * mean) / (n - ddof)``.

    Float64 sums of per-sequence values keep the cancellation error far below the printed
    precision; a tiny negative variance from rounding is clamped to 0. NaN where undefined.
    """
    nan = torch.full_like(total, float("nan"))
    mean = torch.where(count > 0, total / count.clamp_min(1), nan)
    var = (total_sq - total * torch.nan_to_num(mean)) / (count - ddof).clamp_min(1)
    std = torch.where(count > ddof, var.clamp_min(0).sqrt(), nan)
    return mean, std


def finite_moments(values: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Sum, sum of squares and count over dimension 0 of the finite entries of ``values``
    ``(N, ...)``, each of shape ``(...)``: the per-sequence accumulation of :func:`mean_std`.

    NaN or inf entries (a value undefined for that sequence, e.g. AP without positives) are left
    out of all three.
    """
    ok = torch.isfinite(values)
    v = torch.where(ok, values, torch.zeros_like(values))
    return v.sum(dim=0), (v * v).sum(dim=0), ok.sum(dim=0)


class SequenceStatMetric(Metric):
    """Base class: a :class:`~ogm_lightning.metrics._stats.StatKernel` pooled and per sequence.

    Subclasses set ``self.kernel`` before calling :meth:`_add_states`.

    :attr:`last_sequence_values` ``(N,)``: the per-sequence values of the latest ``update`` (NaN
    where undefined; ``None`` before the first), a plain attribute, not a state.
    """

    is_differentiable = False
    full_state_update = False
    higher_is_better: bool = False
    kernel: StatKernel

    total: Tensor
    seq_sum: Tensor
    seq_sumsq: Tensor
    seq_count: Tensor

    def __init__(self, *, ddof: int = 1, validate_args: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.ddof = check_ddof(type(self).__name__, ddof)
        self.validate_args = bool(validate_args)
        self.last_sequence_values: Tensor | None = None

    def _add_states(self) -> None:
        self.add_state("total", torch.zeros(self.kernel.size, dtype=_F64), dist_reduce_fx="sum")
        for name in ("seq_sum", "seq_sumsq", "seq_count"):
            self.add_state(name, torch.zeros((), dtype=_F64), dist_reduce_fx="sum")

    def _add_sequence_values(self, values: Tensor) -> None:
        # Undefined per-sequence values (AP of a sequence without positives) are NaN: leave them
        # out of the mean and std, and count only the others.
        self.last_sequence_values = values.reshape(-1)
        total, total_sq, count = finite_moments(values.reshape(-1))
        self.seq_sum += total
        self.seq_sumsq += total_sq
        self.seq_count += count

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Add grid pairs ``(..., H, W)``; dimension 0 indexes sequences (see module doc)."""
        preds, target = check_pair(
            type(self).__name__, preds, target, validate_values=self.validate_args
        )
        n_seq, per_seq = sequences_and_grids(preds.shape)
        stats = self.kernel.grid_stats(preds, target).reshape(n_seq, per_seq, self.kernel.size)
        self.total += stats.sum(dim=(0, 1))
        self._add_sequence_values(self.kernel.reduce(stats.sum(dim=1)))

    def compute(self) -> dict[str, Tensor]:
        """``{"value": pooled, "mean": mean over sequences, "std": std over sequences, "n": count}``."""
        mean, std = mean_std(self.seq_sum, self.seq_sumsq, self.seq_count, self.ddof)
        return {
            "value": self.kernel.reduce(self.total),
            "mean": mean,
            "std": std,
            "n": self.seq_count,
        }


class MSE(SequenceStatMetric):
    """Mean squared error per cell (study eq. 3.12); lower is better.

    ``value``: mean over all cells seen; ``mean``/``std``: over the per-sequence MSEs.
    """

    higher_is_better = False

    def __init__(self, *, ddof: int = 1, validate_args: bool = True, **kwargs: Any) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        self.kernel = MSEStats()
        self._add_states()


class Accuracy(SequenceStatMetric):
    """Share of cells whose category (free / unknown / occupied) equals the target's (eq. 3.18).

    Args:
        thresholds: ``(low, high)`` category thresholds, ``0 < low < high < 1``.
    """

    higher_is_better = True

    def __init__(
        self,
        thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
        *,
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        self.thresholds = check_thresholds(type(self).__name__, thresholds)
        self.kernel = AccuracyStats(self.thresholds)
        self._add_states()


class ImageSimilarity(SequenceStatMetric):
    """Image Similarity (Birk & Carpin) per grid pair, averaged over grid pairs; lower is better.

    See :func:`ogm_lightning.metrics.functional.image_similarity` for the definition and the
    conventions for absent categories. The defaults are the study's: a category the target lacks
    is skipped in both directions, one the prediction lacks but the target has costs ``H + W``.
    ``ImageSimilarity(PUBLIC_CODE_THRESHOLDS, empty_target="penalty", empty_source="penalty")``
    is the public OGM metric code (registry name ``is_public``).

    Args:
        thresholds: ``(low, high)``; the study's ``(1/3, 2/3)`` by default, the public code's
            ``(0.20, 0.85)`` is :data:`~ogm_lightning.metrics.PUBLIC_CODE_THRESHOLDS`.
        empty_target: ``"skip"`` (default) or ``"penalty"``.
        empty_source: ``"zero"`` (default) or ``"penalty"``.

    ``value``: mean IS over all grid pairs; ``mean``/``std``: over the per-sequence mean IS.
    """

    higher_is_better = False

    def __init__(
        self,
        thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
        *,
        empty_target: MF.EmptyTarget = "skip",
        empty_source: MF.EmptySource = "zero",
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        self.thresholds = check_thresholds(type(self).__name__, thresholds)
        MF.check_is_conventions(type(self).__name__, empty_target, empty_source)
        self.kernel = ImageSimilarityStats(self.thresholds, empty_source, empty_target)
        self._add_states()


class AveragePrecision(SequenceStatMetric):
    """Average precision of the occupied category: the predicted value is the score.

    A cell is positive when ``target >= positive_threshold`` (default 2/3, the study's occupied
    threshold; use 0.5 for a binary semantic channel). AP follows torchmetrics'
    ``BinaryAveragePrecision``: ``AP = sum_n (R_n - R_{n-1}) P_n`` over the points of the
    precision-recall curve (study eq. 3.15).

    Args:
        thresholds: ``int`` -> binned curve over ``linspace(0, 1, thresholds)`` (constant memory,
            identical to torchmetrics' binned AP; differs from the exact AP by the quantisation
            of the scores, under 0.01 for 200 thresholds on our tests); ``None`` -> exact curve
            over all distinct scores (stores every score and label: small data only).
        positive_threshold: target value from which a cell is positive, in (0, 1).
        no_positive: AP of a set without positive cells is undefined: ``"skip"`` (default)
            leaves such sequences out of mean / std (``n`` counts the others) and makes a
            pooled value NaN; ``"zero"`` scores them 0, as torchmetrics and scikit-learn do.
    """

    higher_is_better = True
    scores: list[Tensor]
    labels: list[Tensor]

    def __init__(
        self,
        thresholds: int | None = 200,
        *,
        positive_threshold: float = DEFAULT_THRESHOLDS[1],
        no_positive: MF.NoPositive = "skip",
        ddof: int = 1,
        validate_args: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(ddof=ddof, validate_args=validate_args, **kwargs)
        name = type(self).__name__
        if thresholds is not None and (
            isinstance(thresholds, bool) or not isinstance(thresholds, int) or thresholds < 2
        ):
            raise ConfigError(f"{name}: thresholds must be an int >= 2 or None; got {thresholds!r}")
        if no_positive not in ("skip", "zero"):
            raise ConfigError(f"{name}: no_positive must be 'skip' or 'zero'; got {no_positive!r}")
        self.thresholds = thresholds
        self.positive_threshold = check_probability(name, "positive_threshold", positive_threshold)
        self.no_positive: MF.NoPositive = no_positive
        if thresholds is None:
            # Exact mode: the one state that grows with the data (concatenated across ranks).
            self.add_state("scores", [], dist_reduce_fx="cat")
            self.add_state("labels", [], dist_reduce_fx="cat")
            for state in ("seq_sum", "seq_sumsq", "seq_count"):
                self.add_state(state, torch.zeros((), dtype=_F64), dist_reduce_fx="sum")
        else:
            self.kernel = BinnedAPStats(thresholds, self.positive_threshold, no_positive)
            self._add_states()

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Add grid pairs ``(..., H, W)``; dimension 0 indexes sequences."""
        if self.thresholds is not None:
            super().update(preds, target)
            return
        preds, target = check_pair(
            type(self).__name__, preds, target, validate_values=self.validate_args
        )
        n_seq, _ = sequences_and_grids(preds.shape)
        scores = preds.reshape(n_seq, -1)
        labels = (target >= self.positive_threshold).reshape(n_seq, -1)
        # One exact AP per sequence (a loop over sequences, not cells) keeps mean / std as sums.
        values = torch.stack(
            [
                MF.average_precision_exact(s, y, no_positive=self.no_positive)
                for s, y in zip(scores, labels)
            ]
        )
        self._add_sequence_values(values)
        self.scores.append(scores.reshape(-1))
        self.labels.append(labels.reshape(-1))

    def compute(self) -> dict[str, Tensor]:
        """``{"value", "mean", "std", "n"}`` as for every metric of this module."""
        if self.thresholds is not None:
            return super().compute()
        mean, std = mean_std(self.seq_sum, self.seq_sumsq, self.seq_count, self.ddof)
        scores = _cat(self.scores)
        labels = _cat(self.labels)
        value = MF.average_precision_exact(scores, labels, no_positive=self.no_positive)
        return {"value": value, "mean": mean, "std": std, "n": self.seq_count}


def _cat(x: list[Tensor] | Tensor) -> Tensor:
    # After a DDP sync torchmetrics may hand back one concatenated tensor instead of a list.
    if isinstance(x, Tensor):
        return x
    return torch.cat(x) if x else torch.zeros(0)
