"""The baselines a model is scored against: a registry of functions that predict the future from
the observed frames alone.

Each baseline is called ``baseline(context, horizon, *, poses=None, **options)``:

* ``context``: ``(B, τ, C, H, W)`` observed frames in [0, 1] (the channels being scored);
* ``horizon``: future frames to predict;
* ``poses``: ``(B, τ + T, 3)`` ego poses ``(x, y, yaw)`` per frame, or ``None`` (a baseline
  that reads them declares ``needs_poses``; one that does not ignores them);
* ``options``: the evaluation's :attr:`~ogm_lightning.evaluation.EvalSpec.baseline_options`
  (e.g. the grid geometry), ignored by a baseline that needs none;

and returns ``(B, horizon, C, H, W)`` predictions in [0, 1]. ``test``, ``score``, validation and
the callbacks score every registered baseline whose inputs they have, one table row each, with a
skill row of the model against each.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from ogm_lightning.channels import persistence_index
from ogm_lightning.errors import ShapeError, unknown_name
from ogm_lightning.models.ego_motion import ego_motion_baseline

__all__ = [
    "BASELINES",
    "Baseline",
    "baseline_names",
    "ego_motion",
    "get_baseline",
    "persistence",
    "register_baseline",
]

BaselineFn = Callable[..., Tensor]
"""``(context (B, τ, C, H, W), horizon, *, poses=None, **options) -> (B, horizon, C, H, W)``."""


@dataclass(frozen=True)
class Baseline:
    """One registered baseline: ``predict`` with the signature of the module doc.

    Attributes:
        name: the registry key and the table's row label.
        predict: the function.
        needs_poses: it cannot predict without ``poses``.
    """

    name: str
    predict: BaselineFn
    needs_poses: bool = False

    def __call__(
        self, context: Tensor, horizon: int, *, poses: Tensor | None = None, **options: Any
    ) -> Tensor:
        """``predict`` after checking the shapes; ``(B, horizon, C, H, W)``.

        Raises:
            ShapeError: ``context`` is not ``(B, τ, C, H, W)`` with ``τ >= 1``, ``horizon < 1``,
                no ``poses`` for a baseline that needs them, or a wrong output shape.
        """
        if context.dim() != 5 or context.shape[1] < 1:
            raise ShapeError(
                f"baseline {self.name!r}: context must be (B, τ, C, H, W) with τ >= 1, "
                f"got {tuple(context.shape)}"
            )
        if horizon < 1:
            raise ShapeError(f"baseline {self.name!r}: horizon must be >= 1, got {horizon}")
        if self.needs_poses and poses is None:
            raise ShapeError(f"baseline {self.name!r} needs the ego poses (B, τ + T, 3)")
        out = self.predict(context, horizon, poses=poses, **options)
        b, _, c, h, w = context.shape
        if tuple(out.shape) != (b, horizon, c, h, w):
            raise ShapeError(
                f"baseline {self.name!r} returned {tuple(out.shape)}, expected "
                f"{(b, horizon, c, h, w)}"
            )
        return out


BASELINES: dict[str, Baseline] = {}
"""Every registered baseline by name, in registration order (the tables' order)."""


def register_baseline(
    name: str, *, needs_poses: bool = False
) -> Callable[[BaselineFn], BaselineFn]:
    """Decorator: register ``fn`` as baseline ``name`` (see the module doc for its signature)."""

    def add(fn: BaselineFn) -> BaselineFn:
        if name in BASELINES:
            raise ValueError(f"baseline {name!r} is registered twice")
        BASELINES[name] = Baseline(name, fn, needs_poses)
        return fn

    return add


def get_baseline(name: str) -> Baseline:
    """The registered baseline ``name``; :class:`~ogm_lightning.errors.ConfigError` listing the
    valid names otherwise."""
    if name not in BASELINES:
        raise unknown_name("baseline", name, list(BASELINES))
    return BASELINES[name]


def baseline_names(*, poses: bool) -> tuple[str, ...]:
    """The registered baselines an evaluation can run, in registry order: every one when the
    batches carry ego poses (``poses``), else those that do not need them."""
    return tuple(n for n, b in BASELINES.items() if poses or not b.needs_poses)


@register_baseline("persistence")
def persistence(
    context: Tensor, horizon: int, *, poses: Tensor | None = None, **options: Any
) -> Tensor:
    """Persistence: the world stays as it was last seen. Every future frame is the last observed
    one (:func:`~ogm_lightning.channels.persistence_index`); ``poses`` and ``options`` are not
    read. ``(B, τ, C, H, W)`` → ``(B, horizon, C, H, W)``."""
    tau = context.shape[1]
    return context[:, persistence_index(range(tau, tau + horizon), tau)]


_EGO_MOTION_OPTIONS = ("channels", "cell_size", "ego_mask", "mode")


@register_baseline("ego_motion")
def ego_motion(
    context: Tensor, horizon: int, *, poses: Tensor | None = None, **options: Any
) -> Tensor:
    """The ego-motion baseline: the last observed frame moved by the ego's motion, resampled
    once per horizon, exposed cells unknown, the ego box in place
    (:func:`~ogm_lightning.models.ego_motion.ego_motion_baseline`). The motion is extrapolated
    from the context poses (constant velocity and yaw rate) when ``poses`` are given, else
    estimated from the context grids. Reads the options ``channels`` (names of the ``C``
    channels), ``cell_size``, ``ego_mask`` and ``mode``; ignores the others.
    ``(B, τ, C, H, W)`` → ``(B, horizon, C, H, W)``."""
    kept = {k: options[k] for k in _EGO_MOTION_OPTIONS if options.get(k) is not None}
    if "ego_mask" in kept:
        kept["ego_mask"] = kept["ego_mask"].to(device=context.device, dtype=torch.bool)
    if "channels" in kept:
        kept["channels"] = list(kept["channels"])
    return ego_motion_baseline(context, horizon, poses=poses, **kept)
