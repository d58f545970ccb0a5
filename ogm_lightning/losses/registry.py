"""The loss registry and :func:`build_loss`, which turns a config into a loss module.

Accepted config forms (``options`` are keyword options of the loss class)::

    build_loss("l1")
    build_loss("ssim", window_size=9)
    build_loss({"name": "ssim", "window_size": 9})                # the shape of configs/loss/*.yaml
    build_loss({"ssim": 1.0, "l1": 0.5})                          # weighted sum, weights only
    build_loss({"ssim": {"weight": 1.0, "window_size": 9}, "l1": {"weight": 0.5}})
    build_loss([{"name": "ssim", "weight": 1.0, "window_size": 9}, "l1"])   # list: repeats allowed
    build_loss({"name": "weighted_sum", "terms": {"ssim": 1.0, "l1": 0.5}})

A single mapping with ``name`` may also carry ``weight`` (a one-term weighted sum). A composite
accepts one shared option, ``reduction``. ``grid_size`` (``int`` or ``(H, W)``), when given,
checks size-dependent options (SSIM window, geomloss backend) at build time.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

from torch import nn

from ogm_lightning.errors import ConfigError, unknown_name

from ._base import GridLoss
from ._validation import real_option
from .composite import WeightedSumLoss
from .pixel import BCELoss, L1L2Loss, L1Loss, L2Loss, SmoothL1Loss
from .sinkhorn import SinkhornL1Loss, SinkhornLoss
from .ssim import SSIMLoss

__all__ = ["COMPOSITE", "LOSSES", "build_loss", "loss_options"]

LOSSES: dict[str, type[GridLoss]] = {
    cls.name: cls
    for cls in (
        L1Loss,
        L2Loss,
        L1L2Loss,
        SmoothL1Loss,
        BCELoss,
        SSIMLoss,
        SinkhornLoss,
        SinkhornL1Loss,
    )
}
"""Registry: loss name -> module class (keyword-only options, see each class)."""

COMPOSITE = WeightedSumLoss.name


def loss_options(name: str) -> tuple[str, ...]:
    """Names of the keyword options the loss ``name`` accepts."""
    cls = _loss_class(name)
    return tuple(
        p.name
        for p in inspect.signature(cls.__init__).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    )


def build_loss(
    spec: str | Mapping[str, Any] | Sequence[Any] | nn.Module,
    /,
    *,
    grid_size: int | tuple[int, int] | None = None,
    **options: Any,
) -> nn.Module:
    """Build a loss module from a name and options, or from a config mapping / list.

    ``build_loss(name, **options)(pred, target)`` on ``(B, T, C, H, W)`` returns the mean over
    samples, frames and channels. Unknown names and options, negative weights and out-of-range
    values raise :class:`~ogm_lightning.errors.ConfigError` with the valid choices.
    """
    loss = _build(spec, dict(options))
    if grid_size is not None:
        h, w = _grid(grid_size)
        if isinstance(loss, GridLoss):
            loss.check_grid(h, w)
    return loss


def _grid(grid_size) -> tuple[int, int]:
    hw = (grid_size, grid_size) if isinstance(grid_size, int) else tuple(grid_size)
    if len(hw) != 2 or not all(
        isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in hw
    ):
        raise ConfigError(
            f"build_loss: grid_size must be an int or (H, W) of positive ints, got {grid_size!r}"
        )
    return hw  # type: ignore[return-value]


def _loss_class(name: object) -> type[GridLoss]:
    if not isinstance(name, str) or name not in LOSSES:
        raise unknown_name("loss", name, [*LOSSES, COMPOSITE])
    return LOSSES[name]


def _single(name: object, options: dict[str, Any]) -> GridLoss:
    cls = _loss_class(name)
    valid = loss_options(name)  # type: ignore[arg-type]
    bad = [k for k in options if k not in valid]
    if bad:
        raise ConfigError(
            f"loss {name!r}: unknown option{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))}; "
            f"valid options: {', '.join(valid)}"
        )
    return cls(**options)


def _build(spec, options: dict[str, Any]) -> nn.Module:
    if isinstance(spec, nn.Module):
        if options:
            raise ConfigError(
                "build_loss: options cannot be applied to an already built loss module"
            )
        return spec
    if isinstance(spec, str):
        if spec == COMPOSITE:
            if "terms" not in options:
                raise ConfigError(
                    f"loss {COMPOSITE!r} needs 'terms' (a mapping or a list of losses)"
                )
            terms = options.pop("terms")
            return _composite(terms, options)
        return _single(spec, options)
    if isinstance(spec, Mapping):
        spec = dict(spec)
        if "name" in spec:
            name = spec.pop("name")
            weight = spec.pop("weight", None)
            opts = {**spec, **options}
            if name == COMPOSITE:
                if weight is not None:
                    raise ConfigError(f"loss {COMPOSITE!r}: put the weights in its 'terms'")
                return _build(COMPOSITE, opts)
            loss = _single(name, opts)
            if weight is None:
                return loss
            return WeightedSumLoss({name: loss}, {name: _weight(weight, name)})
        return _composite(spec, options)
    if isinstance(spec, Sequence):
        return _composite(spec, options)
    raise ConfigError(
        f"build_loss: a loss config is a name, a mapping or a list, got {type(spec).__name__}"
    )


def _weight(value: object, name: str) -> float:
    return real_option(value, f"weight of term {name!r}", COMPOSITE, low=0.0)


def _composite(terms, options: dict[str, Any]) -> WeightedSumLoss:
    extra = [k for k in options if k != "reduction"]
    if extra:
        raise ConfigError(
            f"loss {COMPOSITE!r}: options {extra} belong in a term; only 'reduction' is shared"
        )
    shared = dict(options)
    entries: list[tuple[str, dict[str, Any], float]] = []
    if isinstance(terms, Mapping):
        for name, value in terms.items():
            if isinstance(value, Mapping):
                opts = dict(value)
                if "name" in opts:
                    raise ConfigError(
                        f"loss {COMPOSITE!r}: term {name!r} is already named by its key; drop 'name'"
                    )
                w = opts.pop("weight", 1.0)
            elif value is None:
                opts, w = {}, 1.0
            else:
                opts, w = {}, value
            entries.append((name, opts, w))
    elif isinstance(terms, Sequence) and not isinstance(terms, str):
        for item in terms:
            if isinstance(item, str):
                entries.append((item, {}, 1.0))
            elif isinstance(item, Mapping):
                opts = dict(item)
                if "name" not in opts:
                    raise ConfigError(f"loss {COMPOSITE!r}: list entry {item!r} has no 'name'")
                name = opts.pop("name")
                w = opts.pop("weight", 1.0)
                entries.append((name, opts, w))
            else:
                raise ConfigError(
                    f"loss {COMPOSITE!r}: a list entry is a name or a mapping with 'name', got {item!r}"
                )
    else:
        raise ConfigError(f"loss {COMPOSITE!r}: terms must be a mapping or a list, got {terms!r}")
    if not entries:
        raise ConfigError(f"loss {COMPOSITE!r}: at least one term is needed")
    for name, _, _ in entries:
        if name == COMPOSITE:
            raise ConfigError(f"loss {COMPOSITE!r}: terms cannot be weighted sums themselves")
    weights = [_weight(w, str(n)) for n, _, w in entries]
    modules = [_single(n, {**o, **shared}) for n, o, _ in entries]
    return WeightedSumLoss(modules, weights)
