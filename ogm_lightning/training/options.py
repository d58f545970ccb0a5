"""The task's scalar options, checked once: :class:`TaskOptions`, with its test options grouped
in :class:`TestOptions`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ogm_lightning.errors import ConfigError
from ogm_lightning.evaluation import DEFAULT_AP_THRESHOLDS, DEFAULT_HORIZONS
from ogm_lightning.metrics import metric_names
from ogm_lightning.metrics.registry import check_metric_names

LOSS_FRAMES = ("all", "future")


@dataclass
class TestOptions:
    """How :class:`~ogm_lightning.training.task.OGMTask` scores a model in ``test``: the
    ``model.test_horizons``, ``model.test_baseline``, ``model.ap_thresholds``, ``model.metrics``
    and ``model.clamp_predictions`` options (see the task's docstring); ``__post_init__`` checks
    them and fills the defaults (horizons sorted, ``None`` metrics: every registered one).

    Raises:
        ConfigError: naming the ``model.*`` option and what it must be.
    """

    __test__ = False  # not a pytest test class

    horizons: list[int] | None = None
    baseline: bool = True
    ap_thresholds: int | None = DEFAULT_AP_THRESHOLDS
    metrics: list[str] | None = None
    clamp_predictions: bool = True

    def __post_init__(self) -> None:
        self.horizons = sorted(self.horizons or DEFAULT_HORIZONS)
        if self.metrics is None:
            self.metrics = list(metric_names(None))
        else:
            self.metrics = check_metric_names(list(self.metrics), "model.metrics")
        if not self.metrics:
            raise ConfigError("model.metrics must name at least one metric (or be null: all)")
        self.clamp_predictions = bool(self.clamp_predictions)


@dataclass
class TaskOptions:
    """Rollout, optimiser and test options of :class:`~ogm_lightning.training.task.OGMTask`
    (see its docstring); ``__post_init__`` checks them.

    Raises:
        ConfigError: naming the ``model.*`` option and what it must be.
    """

    context: int = 5
    horizon: int = 5
    loss_frames: str = "all"
    lr: float = 1e-3
    lr_decay: float = 0.977
    weight_decay: float = 0.0
    test: TestOptions = field(default_factory=TestOptions)

    def __post_init__(self) -> None:
        if self.loss_frames not in LOSS_FRAMES:
            raise ConfigError(
                f"model.loss_frames must be one of {LOSS_FRAMES}, got {self.loss_frames!r}"
            )
        if self.context < 1 or self.horizon < 1:
            raise ConfigError("model.context and model.horizon must be >= 1")
        if self.lr <= 0 or not 0 < self.lr_decay <= 1:
            raise ConfigError("model.lr must be > 0 and model.lr_decay in (0, 1]")


def as_dataclass(cls: type, value: Any) -> Any:
    """``value`` as an instance of the dataclass ``cls`` when it is a mapping (checkpoints written
    by the CLI hold configs as plain mappings), else unchanged.

    Raises:
        ConfigError: the mapping has fields ``cls`` does not take, naming them.
    """
    if isinstance(value, dict):
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(value) - fields)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown fields {unknown}; valid: {sorted(fields)}")
        return cls(**value)
    return value
