"""The full resolved CLI config in ``wandb.config`` (not only the model's hyperparameters).

LightningCLI's ``SaveConfigCallback`` writes ``config.yaml`` into the log directory;
:class:`OGMSaveConfigCallback` does that and also pushes the same config, as plain nested dicts,
to every W&B logger, so a W&B dashboard can filter and group runs by any CLI field
(``data.synthetic.world``, ``model.heads``, ``trainer.max_epochs`` …). Use it with
``LightningCLI(..., save_config_callback=OGMSaveConfigCallback)``; :func:`push_config` is the
same push for code that builds its own trainer.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import lightning as L
import yaml
from lightning.pytorch.cli import SaveConfigCallback
from lightning.pytorch.loggers import Logger, WandbLogger


def resolved_config(parser: Any, config: Any) -> dict[str, Any]:
    """The parsed CLI config (a jsonargparse ``Namespace``) as plain nested dicts / lists / scalars,
    exactly as ``config.yaml`` holds it (``parser.dump(config, skip_none=False)``)."""
    return yaml.safe_load(parser.dump(config, skip_none=False)) or {}


def push_config(loggers: Logger | Iterable[Logger] | None, config: Mapping[str, Any]) -> int:
    """Update ``wandb.config`` of every :class:`~lightning.pytorch.loggers.WandbLogger` in
    ``loggers`` with ``config`` (top-level keys ``trainer``, ``model``, ``data``, ``run_dir`` …).

    Other loggers are left alone (they get the model's hyperparameters from Lightning and the
    ``config.yaml`` file from the CLI). Returns the number of W&B runs updated.
    """
    if loggers is None:
        return 0
    items = [loggers] if isinstance(loggers, Logger) else list(loggers)
    n = 0
    for lg in items:
        if isinstance(lg, WandbLogger):
            lg.experiment.config.update(dict(config), allow_val_change=True)
            n += 1
    return n


class OGMSaveConfigCallback(SaveConfigCallback):
    """``SaveConfigCallback`` that also pushes the resolved config to W&B (rank zero, once)."""

    def save_config(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self.pushed_config = resolved_config(self.parser, self.config)
        push_config(trainer.loggers, self.pushed_config)
