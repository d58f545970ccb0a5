"""Task-level description of the output heads: which channels each head predicts and how it is
trained. The CLI links the heads' channels to the data module's ``target_channels`` so a config
names the classes once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from torch import nn

from ogm_lightning.channels import CHANNELS, OCCUPANCY, SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError
from ogm_lightning.losses import LOSSES, HeadBalance, build_loss, head_balance
from ogm_lightning.models.heads import HeadSpec
from ogm_lightning.resources import resolve_loss_ref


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


def default_heads() -> list[HeadConfig]:
    """Occupancy only, L1, the reference 1×1 output convolution."""
    return [HeadConfig()]


def check_heads(heads: Sequence[HeadConfig]) -> None:
    """Config-time checks: known and unique channels, non-negative weights, valid β."""
    if not heads:
        raise ConfigError("model.heads: at least one head is needed")
    seen: dict[str, str] = {}
    names = set()
    for i, h in enumerate(heads):
        where = f"model.heads[{i}] ({h.name})"
        if h.name in names:
            raise ConfigError(f"{where}: duplicate head name {h.name!r}")
        names.add(h.name)
        if not h.channels:
            raise ConfigError(f"{where}: channels is empty")
        for c in h.channels:
            if c not in CHANNELS:
                raise ConfigError(
                    f"{where}: unknown channel {c!r}; valid channels: {', '.join(CHANNELS)}"
                )
            if c in seen:
                raise ConfigError(
                    f"{where}: channel {c!r} is already predicted by head {seen[c]!r}"
                )
            seen[c] = h.name
        if h.weight < 0:
            raise ConfigError(f"{where}: weight must be >= 0, got {h.weight}")
        if h.activation == "softmax" and any(c not in SEMANTIC_CLASSES for c in h.channels):
            raise ConfigError(
                f"{where}: softmax is only meaningful over semantic classes, got {h.channels}"
            )
        if h.change_weight is not None and not h.change_weight >= 0:
            raise ConfigError(f"{where}: change_weight must be >= 0, got {h.change_weight}")
        if h.class_balance is not None and not 0.0 <= h.class_balance < 1.0:
            raise ConfigError(f"{where}: class_balance β must lie in [0, 1), got {h.class_balance}")
        h.spec().check(where)


def head_slices(heads: Sequence[HeadConfig]) -> list[slice]:
    """Each head's slice of the ``C_target`` axis (heads' channels concatenated in order)."""
    out, start = [], 0
    for h in heads:
        out.append(slice(start, start + len(h.channels)))
        start += len(h.channels)
    return out


def as_dataclass(cls: type, value: Any) -> Any:
    """``value`` as an instance of the dataclass ``cls`` when it is a mapping (checkpoints written
    by the CLI hold configs as plain mappings), else unchanged; unknown fields are an error."""
    if isinstance(value, dict):
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(value) - fields)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown fields {unknown}; valid: {sorted(fields)}")
        return cls(**value)
    return value


def head_balances(heads: Sequence[HeadConfig], manifest: Any | None) -> list[HeadBalance | None]:
    """Class-balance weights of every balanced head (``None`` for the others) from the train
    split's class counts in the data set's ``manifest``.

    Raises:
        ConfigError: a balanced head without a data set manifest, or counts that do not fit.
    """
    if all(h.class_balance is None for h in heads):
        return [None] * len(heads)
    if manifest is None:
        raise ConfigError("class_balance needs the data set's class counts (use OGMDataModule)")
    counts = (manifest.class_counts or {}).get("train")
    out: list[HeadBalance | None] = []
    for i, h in enumerate(heads):
        where = f"{manifest.path}: model.heads[{i}] ({h.name}): class_balance"
        balanced = h.class_balance is not None
        out.append(head_balance(h.channels, counts, h.class_balance, where=where) if balanced else None)
    return out


def head_channels(heads: Sequence[HeadConfig]) -> list[str]:
    """All predicted channels in head order (the data module's ``target_channels``)."""
    return [c for h in heads for c in h.channels]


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
