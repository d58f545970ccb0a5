"""Task-level description of the output heads: which channels each head predicts and how it is
trained. :class:`Heads` is the checked list a task holds, built from a preset name,
``{preset: ...}`` or a list of :class:`HeadConfig`; the CLI links its channels to the data
module's ``target_channels`` so a config names the classes once.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from jsonargparse.typing import register_type
from torch import nn

from ogm_lightning.channels import CHANNELS, OCCUPANCY, SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError
from ogm_lightning.losses import LOSSES, HeadBalance, build_loss, head_balance
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.resources import is_config_ref, load_yaml, resolve_config, resolve_loss_ref


@dataclass
class HeadConfig:
    """One output head.

    Args:
        name: label used in logs and tables (e.g. ``occupancy``, ``semantic``).
        channels: target channels this head predicts, from ``occupancy, free, vehicle, pedestrian,
            cyclist, static, unknown``.
        activation: ``identity`` (reference PredRNN++), ``sigmoid`` per channel, or ``softmax`` over
            the head's channels (one-hot classes).
        loss: anything :func:`~ogm_lightning.losses.build_loss` takes: a name (``l1``), a mapping
            ``{name: ssim, window_size: 9}`` (optionally with ``weight``), a weighted sum
            ``{ssim: {weight: 1.0, window_size: 9}, l1: {weight: 0.5}}``; or a YAML file holding
            one of these (a path, or a name in the shipped configs such as ``loss/ssim``).
            A lone loss that reads logits (``reads_logits``, e.g. ``bce``) under a sigmoid head is
            computed on the logits.
        weight: weight of this head's loss in the total (≥ 0).
        layers: 1 = the study's single 1×1 convolution; > 1 = a small convolutional stack.
        hidden: width of the stack's intermediate convolutions.
        class_balance: β of class-balanced weighting (Cui et al. 2019) from the train split's cell
            counts: per semantic channel, or occupied vs free for the occupancy channel; ``None`` off.
        change_weight: per-cell loss weight ``1 + change_weight · |target − last observed|``
            (:func:`~ogm_lightning.losses.weighting.change_weights`): more weight where copying the
            last frame is wrong; ``None`` off. Per-pixel losses only.
    """

    name: str = "occupancy"
    channels: list[str] = field(default_factory=lambda: ["occupancy"])
    activation: str = "identity"
    loss: Any = "l1"
    weight: float = 1.0
    layers: int = 1
    hidden: int = 64
    class_balance: float | None = None
    change_weight: float | None = None

    def build_loss(self, where: str | None = None) -> nn.Module:
        """The loss module of this head, checked against its activation and class balance.

        Raises:
            ConfigError: naming ``where`` (default ``model.heads (name)``): unknown loss or option,
                ``logits: true`` without a sigmoid or inside a weighted sum, or class balance of the
                occupancy channel (a per-cell weight) with a frame-level loss (ssim, sinkhorn).
        """
        where = where or f"model.heads ({self.name})"
        try:
            spec = resolve_loss_ref(self.loss, where)
        except ConfigError as e:
            raise ConfigError(f"{where}: loss: {e}") from None
        if not isinstance(spec, (str, Mapping, list, nn.Module)):
            raise ConfigError(f"{where}: loss must be a name, a mapping or a list, got {spec!r}")
        spec = _with_logits(spec, self.activation, where)
        try:
            loss = build_loss(spec)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        frame_level = getattr(loss, "frame_level", False)
        if self.class_balance is not None and OCCUPANCY in self.channels and frame_level:
            raise ConfigError(
                f"{where}: class_balance on the occupancy channel weights each cell (occupied "
                f"vs free), which only per-pixel losses take; {getattr(loss, 'label', type(loss).__name__)} cannot"
            )
        if self.change_weight is not None and frame_level:
            raise ConfigError(
                f"{where}: change_weight weights each cell, which only per-pixel losses take; "
                f"{getattr(loss, 'label', type(loss).__name__)} cannot"
            )
        return loss

    def spec(self) -> HeadSpec:
        return HeadSpec(
            channels=len(self.channels),
            activation=self.activation,
            layers=self.layers,
            hidden=self.hidden,
        )


def head_preset(name: str) -> list[dict[str, Any]]:
    """The head list of a preset: ``model.heads`` of ``configs/heads/<name>.yaml`` (a path or a
    name relative to the shipped configs also works).

    Raises:
        ConfigError: the file is not found, or its ``model.heads`` is not a list of mappings.
    """
    path = resolve_config(name if is_config_ref(name) else f"heads/{name}")
    heads = ((load_yaml(path) or {}).get("model") or {}).get("heads")
    if not isinstance(heads, list) or not all(isinstance(h, dict) for h in heads):
        raise ConfigError(f"{path}: head preset {name!r} must set model.heads to a list of heads")
    return heads


class Heads(Sequence[HeadConfig]):
    """The checked output heads of a task: a sequence of :class:`HeadConfig` whose channels,
    concatenated in order, are the target's ``C_target`` axis.

    Args:
        spec: a preset name (``separate``: ``configs/heads/separate.yaml``); a mapping
            ``{preset: occupancy, loss: loss/bce, activation: sigmoid}``, the preset's list with
            the other keys set on every one of its heads; a list of :class:`HeadConfig` or
            mappings of their fields (checkpoints hold plain mappings); another ``Heads``; or
            ``None``, one occupancy head (:class:`HeadConfig` defaults). A head's ``loss`` file
            reference (``loss/ssim``) is replaced by the file's content.
        where: the config key named in errors.

    Raises:
        ConfigError: naming ``where`` and the head's index: an unknown preset or field, no heads,
            unknown or repeated channels, repeated names, a negative weight, a softmax over
            non-semantic channels, an invalid ``class_balance`` β or ``change_weight``.
    """

    def __init__(self, spec: HeadsSpec = None, where: str = "model.heads") -> None:
        if spec is None:
            items: Sequence[Any] = [HeadConfig()]
        elif isinstance(spec, Heads):
            items = list(spec)
        elif isinstance(spec, str):
            items = head_preset(spec)
        elif isinstance(spec, Mapping):
            if "preset" not in spec:
                raise ConfigError(
                    f"{where}: a mapping needs a preset key ({{preset: NAME, ...}}), got "
                    f"{sorted(spec)}; a list of heads is written as a list"
                )
            fields = {k: v for k, v in spec.items() if k != "preset"}
            items = [{**h, **copy.deepcopy(fields)} for h in head_preset(str(spec["preset"]))]
        elif isinstance(spec, Sequence):
            items = list(spec)
        else:
            raise ConfigError(
                f"{where}: expected a preset name, {{preset: NAME, ...}} or a list of heads, "
                f"got {type(spec).__name__}"
            )
        self._heads = [_head(h, f"{where}[{i}]") for i, h in enumerate(items)]
        _check_heads(self._heads, where)

    def __getitem__(self, i: Any) -> Any:
        return self._heads[i]

    def __len__(self) -> int:
        return len(self._heads)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Heads) and self._heads == other._heads

    def __repr__(self) -> str:
        return f"Heads({self._heads!r})"

    @property
    def names(self) -> list[str]:
        """The heads' names in order."""
        return [h.name for h in self._heads]

    @property
    def channels(self) -> list[str]:
        """All predicted channels in head order (the data module's ``target_channels``)."""
        return [c for h in self._heads for c in h.channels]

    @property
    def slices(self) -> list[slice]:
        """Each head's slice of the ``C_target`` axis."""
        out, start = [], 0
        for h in self._heads:
            out.append(slice(start, start + len(h.channels)))
            start += len(h.channels)
        return out

    def specs(self) -> list[HeadSpec]:
        """The network-side description of every head."""
        return [h.spec() for h in self._heads]

    def build_losses(self, where: str = "model.heads") -> list[nn.Module]:
        """Every head's loss module (:meth:`HeadConfig.build_loss`), errors naming ``where[i]``."""
        return [h.build_loss(f"{where}[{i}] ({h.name})") for i, h in enumerate(self._heads)]

    def balances(self, manifest: Any | None) -> list[HeadBalance | None]:
        """Class-balance weights of every balanced head (``None`` for the others) from the train
        split's class counts in the data set's ``manifest``.

        Raises:
            ConfigError: a balanced head without a data set manifest, or counts that do not fit.
        """
        if all(h.class_balance is None for h in self._heads):
            return [None] * len(self._heads)
        if manifest is None:
            raise ConfigError("class_balance needs the data set's class counts (use OGMDataModule)")
        counts = (manifest.class_counts or {}).get("train")
        out: list[HeadBalance | None] = []
        for i, h in enumerate(self._heads):
            where = f"{manifest.path}: model.heads[{i}] ({h.name}): class_balance"
            balanced = h.class_balance is not None
            out.append(
                head_balance(h.channels, counts, h.class_balance, where=where) if balanced else None
            )
        return out

    def to_config(self) -> list[dict[str, Any]]:
        """The heads as plain mappings of their fields (what a config file and a checkpoint
        hold); ``Heads(heads.to_config()) == heads``."""
        return [dataclasses.asdict(h) for h in self._heads]


#: what :class:`Heads` accepts: a preset name, ``{preset: NAME, <field>: value, ...}``, a list of
#: heads (:class:`HeadConfig` or mappings of its fields), another :class:`Heads`, or ``None``
#: (occupancy only, L1, the reference 1×1 output convolution)
HeadsSpec = Heads | str | Mapping[str, Any] | Sequence[HeadConfig | Mapping[str, Any]] | None


# Configs (the CLI, and Lightning rebuilding a CLI checkpoint's task) parse ``heads`` through
# Heads (a preset name, {preset: ...} or a list) and print and save the resolved list.
register_type(Heads, serializer=Heads.to_config, deserializer=Heads)


def _head(value: Any, where: str) -> HeadConfig:
    """One head from a :class:`HeadConfig` or a mapping of its fields, its loss file reference
    resolved."""
    if isinstance(value, HeadConfig):
        head = copy.deepcopy(value)
    elif isinstance(value, Mapping):
        known = {f.name for f in dataclasses.fields(HeadConfig)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown head fields {unknown}; valid: {sorted(known)}")
        head = HeadConfig(**copy.deepcopy(dict(value)))
    else:
        raise ConfigError(f"{where}: a head is a mapping of HeadConfig fields, got {value!r}")
    head.loss = resolve_loss_ref(head.loss, where)
    return head


def _check_heads(heads: Sequence[HeadConfig], where: str) -> None:
    """Config-time checks: known and unique channels, non-negative weights, valid β."""
    if not heads:
        raise ConfigError(f"{where}: at least one head is needed")
    seen: dict[str, str] = {}
    names = set()
    for i, h in enumerate(heads):
        at = f"{where}[{i}] ({h.name})"
        if h.name in names:
            raise ConfigError(f"{at}: duplicate head name {h.name!r}")
        names.add(h.name)
        if not h.channels:
            raise ConfigError(f"{at}: channels is empty")
        for c in h.channels:
            if c not in CHANNELS:
                raise ConfigError(
                    f"{at}: unknown channel {c!r}; valid channels: {', '.join(CHANNELS)}"
                )
            if c in seen:
                raise ConfigError(f"{at}: channel {c!r} is already predicted by head {seen[c]!r}")
            seen[c] = h.name
        if h.weight < 0:
            raise ConfigError(f"{at}: weight must be >= 0, got {h.weight}")
        if h.activation == "softmax" and any(c not in SEMANTIC_CLASSES for c in h.channels):
            raise ConfigError(
                f"{at}: softmax is only meaningful over semantic classes, got {h.channels}"
            )
        if h.change_weight is not None and not h.change_weight >= 0:
            raise ConfigError(f"{at}: change_weight must be >= 0, got {h.change_weight}")
        if h.class_balance is not None and not 0.0 <= h.class_balance < 1.0:
            raise ConfigError(f"{at}: class_balance β must lie in [0, 1), got {h.class_balance}")
        h.spec().check(at)


def _with_logits(spec: Any, activation: str, where: str) -> Any:
    """The spec of a lone loss whose class reads logits (``reads_logits``) gets ``logits`` from
    the activation: under a sigmoid it reads the logits (numerically safe); ``logits: true``
    under any other activation is an error. Other specs are returned unchanged."""
    lone = {"name": spec} if isinstance(spec, str) else spec
    if not (isinstance(lone, Mapping) and "weight" not in lone):
        return spec
    name = lone.get("name")
    if not (isinstance(name, str) and getattr(LOSSES.get(name), "reads_logits", False)):
        return spec
    if activation == "sigmoid":
        return {**lone, "logits": True}
    if lone.get("logits"):
        raise ConfigError(
            f"{where}: {name} with logits: true needs activation: sigmoid, got {activation!r}"
        )
    return spec
