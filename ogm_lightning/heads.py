"""Task-level description of the output heads: which channels each head predicts and how it is
trained. The CLI links the heads' channels to the data module's ``target_channels`` so a config
names the classes once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ogm_lightning.channels import CHANNELS, SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError
from ogm_lightning.models.heads import HeadSpec


@dataclass
class HeadConfig:
    """One output head.

    Args:
        name: label used in logs and tables (e.g. ``occupancy``, ``semantic``).
        channels: target channels this head predicts, from ``occupancy, free, vehicle, pedestrian,
            cyclist, static, unknown``.
        activation: ``identity`` (reference PredRNN++), ``sigmoid`` per channel, or ``softmax`` over
            the head's channels (one-hot classes).
        loss: loss name (``l1``), or a mapping ``{name: ssim, window_size: 9}``, or a weighted sum
            ``{ssim: {weight: 1.0, window_size: 9}, l1: {weight: 0.5}}`` (see ``ogm_lightning.losses``).
        weight: weight of this head's loss in the total (≥ 0).
        layers: 1 = the study's single 1×1 convolution; > 1 = a small convolutional stack.
        hidden: width of the stack's intermediate convolutions.
        class_balance: β of class-balanced weighting (Cui et al. 2019) from the train split's cell
            counts: per semantic channel, or occupied vs free for the occupancy channel; ``None`` off.
    """

    name: str = "occupancy"
    channels: list[str] = field(default_factory=lambda: ["occupancy"])
    activation: str = "identity"
    loss: Any = "l1"
    weight: float = 1.0
    layers: int = 1
    hidden: int = 64
    class_balance: float | None = None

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
        if h.class_balance is not None and not 0.0 <= h.class_balance < 1.0:
            raise ConfigError(f"{where}: class_balance β must lie in [0, 1), got {h.class_balance}")
        h.spec().check(where)


def head_channels(heads: Sequence[HeadConfig]) -> list[str]:
    """All predicted channels in head order (the data module's ``target_channels``)."""
    return [c for h in heads for c in h.channels]


def load_loss_file(path: str) -> Any:
    """Read a loss spec from YAML (``configs/loss/*.yaml``), relative to the working directory or,
    failing that, to the repository the package was installed from."""
    import yaml

    candidates = [Path(path), Path(__file__).resolve().parent.parent / path]
    for c in candidates:
        if c.is_file():
            try:
                spec = yaml.safe_load(c.read_text())
            except yaml.YAMLError as e:
                raise ConfigError(f"{c}: not valid YAML ({e})") from None
            if not isinstance(spec, (str, dict)):
                raise ConfigError(
                    f"{c}: a loss file must hold a name or a mapping, got {type(spec).__name__}"
                )
            return spec
    raise ConfigError(
        f"loss file {path!r} not found (looked in {', '.join(str(c) for c in candidates)})"
    )
