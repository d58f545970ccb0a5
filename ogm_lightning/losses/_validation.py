"""Shared checks and reductions for the losses.

Every loss takes ``pred`` and ``target`` of shape ``(B, T, C, H, W)``. A *frame* is one
``(H, W)`` grid of one channel of one time step of one sample; losses reduce to per-frame values
``(B, T, C)`` first, and ``reduction="mean"`` then averages them (equal to the mean over every
cell for the per-pixel losses).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Real

import torch

from ogm_lightning.errors import ConfigError, ShapeError

REDUCTIONS: tuple[str, ...] = ("mean", "none")


def checked_shape(pred: torch.Tensor, target: torch.Tensor, loss: str) -> tuple[int, ...]:
    """The shape ``(B, T, C, H, W)`` of a checked prediction/target pair.

    Raises:
        ShapeError: naming the loss and the tensor: not a floating tensor, not 5-D, shapes that
            differ, or a NaN/inf value.
    """
    for label, t in (("pred", pred), ("target", target)):
        if not isinstance(t, torch.Tensor):
            raise ShapeError(
                f"loss {loss!r}: {label} must be a torch.Tensor, got {type(t).__name__}"
            )
        if t.dim() != 5:
            raise ShapeError(
                f"loss {loss!r}: {label} must have shape (B, T, C, H, W), got {tuple(t.shape)}"
            )
        if not t.is_floating_point():
            raise ShapeError(f"loss {loss!r}: {label} must be a floating tensor, got {t.dtype}")
    if pred.shape != target.shape:
        raise ShapeError(
            f"loss {loss!r}: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ in shape"
        )
    for label, t in (("pred", pred), ("target", target)):
        check_finite(t, label, loss)
    return tuple(pred.shape)


def check_finite(t: torch.Tensor, label: str, loss: str) -> None:
    """Raise :class:`ShapeError` when ``t`` holds a NaN or an infinity.

    Fast path: one sum of ``t`` (a NaN or an infinity makes it non-finite; a single reduction,
    measured at < 2% of the cheapest loss, ``l1``, forward + backward, where
    ``isfinite(t).all()`` cost ~45%). Only when the sum is not finite (also when finite values
    overflow it) are the elements checked, and the counts and the first bad index computed. A NaN
    reaching a loss would otherwise come back as a NaN loss (or, for ``bce``, torch's range
    error), far from its cause.
    """
    d = t.detach()
    if math.isfinite(float(d.sum())) or bool(torch.isfinite(d).all()):
        return
    nan, inf = int(torch.isnan(d).sum()), int(torch.isinf(d).sum())
    first = tuple(int(i) for i in torch.nonzero(~torch.isfinite(d))[0])
    raise ShapeError(
        f"loss {loss!r}: {label} must be finite, got {nan} NaN and {inf} inf values "
        f"(first at index {first} of shape {tuple(d.shape)})"
    )


def check_reduction(reduction: str, loss: str) -> str:
    if reduction not in REDUCTIONS:
        raise ConfigError(
            f"loss {loss!r}: reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}"
        )
    return reduction


def real_option(
    value: object,
    name: str,
    loss: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """A finite real option within ``[low, high]`` (ends open where asked)."""
    # bool is an int subclass; ``blur: true`` in a YAML file is a mistake, not 1.0
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
        raise ConfigError(f"loss {loss!r}: {name} must be a finite number, got {value!r}")
    v = float(value)
    if low is not None and (v < low or (low_open and v == low)):
        raise ConfigError(
            f"loss {loss!r}: {name} must be {'>' if low_open else '>='} {low:g}, got {value!r}"
        )
    if high is not None and (v > high or (high_open and v == high)):
        raise ConfigError(
            f"loss {loss!r}: {name} must be {'<' if high_open else '<='} {high:g}, got {value!r}"
        )
    return v


def bool_option(value: object, name: str, loss: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"loss {loss!r}: {name} must be true or false, got {value!r}")
    return value


def choice_option(value: object, name: str, loss: str, valid: Sequence[str]) -> str:
    if value not in valid:
        raise ConfigError(
            f"loss {loss!r}: {name} must be one of {', '.join(map(repr, valid))}, got {value!r}"
        )
    return str(value)


def cell_weight(
    weight: torch.Tensor | float | None, shape: tuple[int, ...], loss: str
) -> torch.Tensor | None:
    """Per-cell weight broadcastable to ``(B, T, C, H, W)``.

    A 1-D weight is always read as per-channel ``(C,)`` (plain broadcasting would align it with
    ``W``); anything else must broadcast to the full shape by torch's rules.
    """
    if weight is None:
        return None
    w = torch.as_tensor(weight)
    if not w.is_floating_point():
        w = w.float()
    if w.dim() == 1:
        if w.numel() != shape[2]:
            raise ShapeError(
                f"loss {loss!r}: a 1-D weight is per channel and needs {shape[2]} entries, got {w.numel()}"
            )
        w = w.view(1, 1, -1, 1, 1)
    try:
        torch.broadcast_shapes(w.shape, shape)
    except RuntimeError:
        raise ShapeError(
            f"loss {loss!r}: weight of shape {tuple(w.shape)} does not broadcast to {shape}"
        ) from None
    if w.dim() > len(shape) or torch.broadcast_shapes(w.shape, shape) != torch.Size(shape):
        raise ShapeError(
            f"loss {loss!r}: weight of shape {tuple(w.shape)} does not broadcast to {shape}"
        )
    return w


def frame_weight(
    weight: torch.Tensor | float | None, shape: tuple[int, ...], loss: str
) -> torch.Tensor | None:
    """Per-frame weight broadcastable to ``(B, T, C)`` for losses that are not per-cell.

    Accepts ``(C,)``, anything broadcastable to ``(B, T, C)``, or a 5-D weight whose last two
    dims are 1 (the per-channel form of a per-cell weight).
    """
    if weight is None:
        return None
    w = torch.as_tensor(weight)
    if not w.is_floating_point():
        w = w.float()
    frame_shape = shape[:3]
    if w.dim() == 5:
        if w.shape[-2:] != (1, 1):
            raise ShapeError(
                f"loss {loss!r} compares whole frames: weights can be per sample, step or channel, "
                f"not per cell; got {tuple(w.shape)} (last two dims must be 1)"
            )
        w = w[..., 0, 0]
    elif w.dim() == 1:
        if w.numel() != shape[2]:
            raise ShapeError(
                f"loss {loss!r}: a 1-D weight is per channel and needs {shape[2]} entries, got {w.numel()}"
            )
    elif w.dim() > 3:
        raise ShapeError(
            f"loss {loss!r}: weight of shape {tuple(w.shape)} is not per-frame (B, T, C) or per-channel (C,)"
        )
    try:
        out = torch.broadcast_shapes(w.shape, frame_shape)
    except RuntimeError:
        out = None
    if out != torch.Size(frame_shape):
        raise ShapeError(
            f"loss {loss!r}: weight of shape {tuple(w.shape)} does not broadcast to the frames {frame_shape}"
        )
    return w


def reduce_frames(
    per_frame: torch.Tensor, weight: torch.Tensor | None, reduction: str
) -> torch.Tensor:
    """Apply a per-frame weight to ``(B, T, C)`` values and reduce."""
    if weight is not None:
        per_frame = per_frame * weight.to(device=per_frame.device, dtype=per_frame.dtype)
    return per_frame.mean() if reduction == "mean" else per_frame


def reduce_cells(
    cell_loss: torch.Tensor, weight: torch.Tensor | None, reduction: str
) -> torch.Tensor:
    """Apply a per-cell weight to a ``(B, T, C, H, W)`` loss map and reduce.

    Weights multiply the loss (no renormalisation by their sum), so weights that average to 1 --
    as :func:`~ogm_lightning.losses.class_balanced_weights` returns -- keep the loss scale.
    """
    if weight is not None:
        cell_loss = cell_loss * weight.to(device=cell_loss.device, dtype=cell_loss.dtype)
    if reduction == "mean":
        return cell_loss.mean()
    return cell_loss.mean(dim=(-2, -1))
