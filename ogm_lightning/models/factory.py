"""How a task builds its predictor: the registry :data:`MODELS`, the construction contract
:class:`BackboneFactory` and :func:`build_network`.

A backbone is a :class:`~ogm_lightning.models.rollout.Rollout` subclass whose constructor
signature is its configuration. The task supplies the keywords it owns (:data:`TASK_ARGUMENTS`);
every other constructor parameter is the backbone's own option, set in a config as
``model.backbone: {class_path: SimVP, init_args: {hid_s: 64}}``.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypeVar

from torch import nn

from ogm_lightning.errors import ConfigError, unknown_name
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.models.output_modes import OutputMode, build_output_mode
from ogm_lightning.models.rollout import Rollout

MODELS: dict[str, type[Rollout]] = {}
"""Registry: short name -> backbone class, filled by :func:`register_model` in each model's file."""

TASK_ARGUMENTS = ("in_channels", "out_channels", "heads", "feedback", "output", "context")
"""The constructor keywords the task passes to every backbone (:class:`BackboneFactory`)."""

_R = TypeVar("_R", bound=type[Rollout])


def register_model(name: str) -> Callable[[_R], _R]:
    """Class decorator: register a backbone under the short name ``name`` in :data:`MODELS`.

    Raises:
        ConfigError: ``name`` already names another class.
    """

    def add(cls: _R) -> _R:
        if name in MODELS and MODELS[name] is not cls:
            raise ConfigError(f"model name {name!r} is already registered for {MODELS[name]}")
        MODELS[name] = cls
        return cls

    return add


def model_class(name: str) -> type[Rollout]:
    """Class registered under ``name``; unknown names raise a ConfigError listing the valid ones."""
    if name not in MODELS:
        raise unknown_name("model", name, list(MODELS))
    return MODELS[name]


class BackboneFactory(Protocol):
    """What ``OGMTask(backbone=...)`` takes: a callable that builds the network from the keywords
    the task owns. A backbone class is one, so is ``functools.partial(SimVP, hid_s=16)``; in a
    config, ``{class_path: SimVP, init_args: {...}}`` (jsonargparse binds the class's other
    parameters, so an option the class does not take is an error naming the class).

    Keywords:
        in_channels: channels of an input frame, ``C_in`` of the ``(B, T, C_in, H, W)`` input.
        out_channels: channels of an output frame, ``C_target`` (the heads' channels summed).
        heads: one :class:`HeadSpec` per head, in target-channel order.
        feedback: for each input channel, the index of the output channel fed back in its place
            once the context is over.
        output: the output mode of the heads (:mod:`~ogm_lightning.models.output_modes`).
        context: observed frames; the chunk length of a
            :class:`~ogm_lightning.models.rollout.ChunkRollout` (a recurrent backbone reads the
            context per call and ignores it here).
    """

    def __call__(
        self,
        *,
        in_channels: int,
        out_channels: int,
        heads: Sequence[HeadSpec],
        feedback: Sequence[int],
        output: OutputMode,
        context: int,
    ) -> Rollout: ...


def factory_from_config(value: Any, where: str = "model.backbone") -> Callable[..., Rollout]:
    """A backbone factory from any form ``OGMTask`` accepts.

    * a callable (a class, a ``functools.partial``, what jsonargparse builds from a config);
    * a registered short name, ``"simvp"``;
    * a mapping ``{class_path: NAME_OR_PATH, init_args: {...}}``, the form checkpoints hold:
      ``NAME_OR_PATH`` is a registered short name, a class name of :mod:`ogm_lightning.models`
      or a dotted import path.

    Raises:
        ConfigError: naming ``where``: an unknown name, a path that does not import, a class that
            is not a :class:`Rollout`, or init_args naming options the class does not take.
    """
    if isinstance(value, str):
        return model_class(value)
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"class_path", "init_args"})
        if unknown or "class_path" not in value:
            raise ConfigError(
                f"{where}: expected {{class_path: ..., init_args: {{...}}}}, got keys {sorted(value)}"
            )
        cls = _import_class(str(value["class_path"]), where)
        init_args = dict(value.get("init_args") or {})
        taken = sorted(set(init_args) & set(TASK_ARGUMENTS))
        if taken:
            raise ConfigError(f"{where}: {taken} are set by the task, not in init_args")
        _check_options(cls, init_args, where)
        return functools.partial(cls, **init_args) if init_args else cls
    if callable(value):
        return value
    raise ConfigError(f"{where}: expected a backbone class, factory or class_path, got {value!r}")


def factory_config(factory: Callable[..., Rollout]) -> dict[str, Any] | None:
    """``{class_path, init_args}`` of a class or a ``functools.partial`` of one (the form saved in
    checkpoint hyper-parameters); ``None`` for another callable."""
    func, kwargs = factory, {}
    while isinstance(func, functools.partial):
        if func.args:
            return None
        kwargs = {**func.keywords, **kwargs}
        func = func.func
    if not isinstance(func, type):
        return None
    return {"class_path": f"{func.__module__}.{func.__qualname__}", "init_args": kwargs}


def model_name(net: nn.Module) -> str:
    """The short name of ``net``'s class in :data:`MODELS`, else its class name (a user's own)."""
    for name, cls in MODELS.items():
        if type(net) is cls:
            return name
    return type(net).__name__


def _import_class(path: str, where: str) -> type[Rollout]:
    if path in MODELS:
        return MODELS[path]
    module, _, name = path.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module or "ogm_lightning.models"), name)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"{where}: class_path {path!r} does not import ({e})") from None
    if not (isinstance(obj, type) and issubclass(obj, Rollout)):
        raise ConfigError(f"{where}: class_path {path!r} is not a Rollout subclass")
    return obj


def _check_options(cls: type, init_args: Mapping[str, Any], where: str) -> None:
    import inspect

    params = inspect.signature(cls.__init__).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    options = [n for n in params if n != "self" and n not in TASK_ARGUMENTS]
    unknown = sorted(set(init_args) - set(options))
    if unknown:
        raise ConfigError(
            f"{where}: {cls.__name__} does not take {unknown}; its options: "
            f"{', '.join(options) or 'none'}"
        )


def build_network(
    backbone: Callable[..., Rollout],
    input_channels: Sequence[str],
    target_channels: Sequence[str],
    heads: Sequence[HeadSpec],
    *,
    context: int = 5,
    output: str = "direct",
    output_bound: str = "gated",
    output_resample: str = "bilinear",
    future_poses: bool = False,
    cell_size: float = 1 / 3,
    object_flow: bool = True,
) -> Rollout:
    """Instantiate the predictor: call ``backbone`` with the task's keywords.

    Args:
        backbone: a :class:`BackboneFactory` (a backbone class or a partial of one).
        input_channels: channels the model reads, ``C_in`` of its ``(B, T, C_in, H, W)`` input.
        target_channels: channels it predicts, in head order (``C_target``).
        heads: one :class:`HeadSpec` per head; their channel counts sum to ``len(target_channels)``.
        context: observed frames; the chunk length of the non-recurrent backbones.
        output: output mode, ``direct``, ``residual`` or ``warp``
            (:mod:`~ogm_lightning.models.output_modes`), the same for every backbone.
        output_bound: how an identity head's residual is bounded
            (:data:`~ogm_lightning.models.output_modes.RESIDUAL_BOUNDS`).
        output_resample: how the warp resamples the last observed frame: ``bilinear``,
            ``nearest`` or ``splat`` (:class:`~ogm_lightning.models.output_modes.OutputMode`).
        future_poses: the warp moves by the future ego poses of the batch (a planner's intent)
            instead of the motion extrapolated from the context poses; off by default.
        cell_size: metres per grid cell, to turn poses into cell motion.
        object_flow: the warp learns a per-cell object flow on top of the ego motion; ``False``
            moves by the ego motion alone and learns only the correction.

    Raises:
        ConfigError: an input channel that no head predicts (the rollout feeds predictions back),
            heads that do not cover the targets, an unknown output mode or bound, a factory that
            does not return a :class:`Rollout`.
    """
    targets = list(target_channels)
    missing = [c for c in input_channels if c not in targets]
    if missing:
        raise ConfigError(
            f"input channels {missing} are not predicted by any head; the model feeds its own "
            f"predictions back as inputs after the context, so every input channel needs a head"
        )
    specs = list(heads)
    if sum(h.channels for h in specs) != len(targets):
        raise ConfigError(
            f"the heads emit {sum(h.channels for h in specs)} channels but {len(targets)} target "
            f"channels are given"
        )
    names, start = [], 0
    for h in specs:
        names.append(targets[start : start + h.channels])
        start += h.channels
    mode = build_output_mode(
        output,
        [h.activation for h in specs],
        names,
        list(input_channels),
        bound=output_bound,
        resample=output_resample,
        future_poses=future_poses,
        cell_size=cell_size,
        object_flow=object_flow,
    )
    net = backbone(
        in_channels=len(input_channels),
        out_channels=len(targets),
        heads=specs,
        feedback=[targets.index(c) for c in input_channels],
        output=mode,
        context=context,
    )
    if not isinstance(net, Rollout):
        raise ConfigError(
            f"model.backbone built a {type(net).__name__}, expected a subclass of "
            f"ogm_lightning.models.Rollout"
        )
    return net
