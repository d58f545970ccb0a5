"""Argument and input checks shared by every metric (errors a user can cause)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from ogm_lightning.channels import OCCUPANCY_THRESHOLDS
from ogm_lightning.errors import ConfigError, ShapeError

DEFAULT_THRESHOLDS: tuple[float, float] = OCCUPANCY_THRESHOLDS
"""The study's rounding of grid values to free / unknown / occupied (section 3.4.3); an alias of
:data:`ogm_lightning.channels.OCCUPANCY_THRESHOLDS`."""

PUBLIC_CODE_THRESHOLDS: tuple[float, float] = (0.20, 0.85)
"""Thresholds hand-picked in the public OGM metric code of earlier papers (Lange et al.,
Toyungyernsub et al.: ``toDiscrete`` in *Occupancy-Grid-Metrics*)."""


def check_thresholds(name: str, thresholds: Sequence[float]) -> tuple[float, float]:
    """Validate category thresholds ``(low, high)`` with ``0 < low < high < 1``.

    Raises:
        ConfigError: naming ``name`` (the metric) and the offending value.
    """
    try:
        low, high = (float(v) for v in thresholds)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{name}: thresholds must be two numbers (low, high); got {thresholds!r}"
        ) from None
    if not (math.isfinite(low) and math.isfinite(high)) or not 0.0 < low < high < 1.0:
        raise ConfigError(
            f"{name}: thresholds must satisfy 0 < low < high < 1; got (low={low}, high={high})"
        )
    return low, high


def check_probability(name: str, field: str, value: float) -> float:
    """Validate a single threshold in the open interval (0, 1)."""
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise ConfigError(f"{name}: {field} must lie in (0, 1); got {value!r}")
    return v


def check_ddof(name: str, ddof: int) -> int:
    """Validate the delta degrees of freedom of the std over sequences (0 or 1)."""
    if ddof not in (0, 1):
        raise ConfigError(
            f"{name}: ddof must be 0 (population std) or 1 (sample std); got {ddof!r}"
        )
    return int(ddof)


def check_pair(
    name: str, preds: Tensor, target: Tensor, *, min_ndim: int = 2, validate_values: bool = True
) -> tuple[Tensor, Tensor]:
    """Check a ``(preds, target)`` pair of grids and return them as floating tensors.

    Args:
        name: metric name used in error messages.
        preds, target: tensors of equal shape ``(..., H, W)`` with values in [0, 1].
        min_ndim: least number of dimensions (2 for ``(H, W)``).
        validate_values: check the [0, 1] range and NaN (one device sync per call).

    Returns:
        ``(preds, target)`` as floating tensors (``float32`` unless already ``float64``);
        integer / bool targets are converted.

    Raises:
        ShapeError: shape mismatch, too few dimensions, empty grids, values outside
            [0, 1] or NaN; the message names the metric, the tensor and the shape or count.
    """
    if not isinstance(preds, Tensor) or not isinstance(target, Tensor):
        raise ShapeError(
            f"{name}: preds and target must be torch tensors; got "
            f"{type(preds).__name__} and {type(target).__name__}"
        )
    if preds.shape != target.shape:
        raise ShapeError(
            f"{name}: preds and target must have the same shape; got preds {tuple(preds.shape)} "
            f"and target {tuple(target.shape)}"
        )
    if preds.ndim < min_ndim:
        raise ShapeError(
            f"{name}: expected at least {min_ndim} dimensions (..., H, W); got shape {tuple(preds.shape)}"
        )
    if preds.numel() == 0:
        raise ShapeError(f"{name}: got empty tensors of shape {tuple(preds.shape)}")
    preds = _as_float(preds)
    target = _as_float(target)
    if validate_values:
        for field, x in (("preds", preds), ("target", target)):
            # NaN fails both comparisons, so one mask catches NaN, inf and out-of-range values.
            bad = int((~((x >= 0) & (x <= 1))).sum())
            if bad:
                n_nan = int(torch.isnan(x).sum())
                raise ShapeError(
                    f"{name}: {bad} of {x.numel()} values of {field} (shape {tuple(x.shape)}) "
                    f"are outside [0, 1] or NaN ({n_nan} NaN); grid values must be probabilities"
                )
    return preds, target


def _as_float(x: Tensor) -> Tensor:
    if x.dtype == torch.float64 or x.dtype == torch.float32:
        return x
    # half / bfloat16 / int / bool: float32 keeps categories and bins exact enough.
    return x.to(torch.float32)


def sequences_and_grids(shape: torch.Size) -> tuple[int, int]:
    """Split the leading dimensions of ``(..., H, W)`` into (sequences, grids per sequence).

    Convention: dimension 0 indexes sequences, all further leading dimensions (time, ...) are
    grids of that sequence; a bare ``(H, W)`` grid is one sequence of one grid.
    """
    lead = shape[:-2]
    if len(lead) == 0:
        return 1, 1
    n_seq = int(lead[0])
    per = 1
    for d in lead[1:]:
        per *= int(d)
    return n_seq, per
