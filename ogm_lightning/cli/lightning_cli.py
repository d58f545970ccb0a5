"""The LightningCLI of ogm_lightning: argument links, run directories, checkpoints and the test table."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from ogm_lightning.callbacks.wandb_config import OGMSaveConfigCallback
from ogm_lightning.cli import PROG
from ogm_lightning.cli.ckpt_flags import (
    explicit_model_keys,
    explicit_model_values,
    reconcile_model_flags,
)
from ogm_lightning.cli.config_files import SUBCOMMANDS, default_config_files, prepare_args
from ogm_lightning.data.datamodule import OGMDataModule
from ogm_lightning.training.head_config import Heads
from ogm_lightning.training.task import OGMTask


def _heads_to_channels(heads: Heads | None) -> list[str]:
    """Link target: the heads' channels in order (``data.target_channels``)."""
    return Heads(heads).channels


class OGMCLI(LightningCLI):
    """``fit | validate | test | predict`` with the project's links and conventions.

    * ``data.context``, ``data.horizon`` and ``data.input_channels`` are linked to the task; the
      heads' channels are linked to ``data.target_channels``, so a config names the classes once.
    * ``--run_dir`` (default ``runs/<subcommand>-<time>``) holds checkpoints, the W&B offline run,
      tables and media; the trainer's ``default_root_dir`` and the logger's ``save_dir`` follow it.
    * Two checkpoints: ``checkpoint`` keeps the best by ``val/loss``; ``last_checkpoint`` rewrites
      ``last.ckpt`` after every epoch, or every N training steps with
      ``--last_checkpoint.every_n_train_steps N`` (the resume point of ``--ckpt_path last``).
      Files are renamed into place (:class:`~ogm_lightning.training.checkpoints.AtomicCheckpointIO`).
    """

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument(
            "--run_dir", type=str | None, default=None, help="directory of this run's outputs"
        )
        parser.link_arguments("data.context", "model.context")
        parser.link_arguments("data.horizon", "model.horizon")
        parser.link_arguments("data.input_channels", "model.input_channels")
        parser.link_arguments("model.heads", "data.target_channels", compute_fn=_heads_to_channels)
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults(
            {
                "checkpoint.monitor": "val/loss",
                "checkpoint.mode": "min",
                "checkpoint.save_top_k": 1,
                "checkpoint.filename": "best-{epoch:03d}",
                "checkpoint.save_last": False,
            }
        )
        parser.add_lightning_class_args(ModelCheckpoint, "last_checkpoint")
        parser.set_defaults(
            {
                # Lightning 2.6 writes a ``save_last`` copy only when a top-k checkpoint was
                # saved in the same step, so with save_top_k 0 last.ckpt appeared only at the
                # end of training (a killed run had none). An unmonitored top-1 named "last"
                # rewrites last.ckpt at every trigger: each epoch by default, or every N
                # training steps with ``--last_checkpoint.every_n_train_steps N``.
                "last_checkpoint.monitor": None,
                "last_checkpoint.save_top_k": 1,
                "last_checkpoint.filename": "last",
                "last_checkpoint.save_last": False,
            }
        )

    def _parse_ckpt_path(self) -> None:
        """Check ``--ckpt_path`` and apply the checkpoint's hyper-parameters to ``model``.

        Lightning would ``torch.load`` the file here (a traceback on a bad file) and overwrite the
        model's arguments with the checkpoint's without a word. Instead: a file that is missing,
        corrupt, truncated or of another model is one :class:`ConfigError` (exit 2); then every
        ``--model.X`` flag given on the command line is compared with the value the checkpoint
        sets. Evaluation-only arguments (:data:`EVAL_ONLY_MODEL_ARGS`) under ``validate``, ``test``
        and ``predict`` are applied (they do not change the weights); any other flag that differs
        from the checkpoint is rejected with a message saying that the checkpoint's value wins.
        """
        from ogm_lightning.training.checkpoints import check_ckpt_path

        sub = self.config.get("subcommand")
        if not sub:
            return
        ckpt_path = self.config[sub].get("ckpt_path")
        summary = check_ckpt_path(ckpt_path)
        if summary is None:
            return
        keys = explicit_model_keys(sys.argv[1:])
        before = explicit_model_values(self.config[sub].model, keys)
        super()._parse_ckpt_path()
        reconcile_model_flags(sub, self.config[sub].model, before, ckpt_path)

    def before_instantiate_classes(self) -> None:
        cfg = self.config[self.subcommand] if self.subcommand else self.config
        if self.subcommand == "predict" and cfg.get("return_predictions") is None:
            # the PredictionWriter streams every batch to disk; Lightning must not keep them too
            cfg["return_predictions"] = False
        run_dir = cfg.get("run_dir")
        if not run_dir:
            run_dir = str(
                Path("runs") / f"{self.subcommand or 'run'}-{time.strftime('%Y%m%d-%H%M%S')}"
            )
            cfg["run_dir"] = run_dir
        self.run_dir = Path(run_dir)
        if cfg.trainer.get("default_root_dir") in (None, "", os.getcwd()):
            cfg.trainer.default_root_dir = run_dir
        for key in ("checkpoint", "last_checkpoint"):
            if cfg.get(key) is not None and not cfg[key].get("dirpath"):
                cfg[key].dirpath = str(self.run_dir / "checkpoints")
        loggers = cfg.trainer.get("logger")
        for lg in loggers if isinstance(loggers, list) else [loggers]:
            if hasattr(lg, "init_args") and lg.init_args is not None:
                args = lg.init_args
                if "save_dir" in args and args.get("save_dir") in (None, ".", ""):
                    args.save_dir = run_dir
                if "WandbLogger" in str(getattr(lg, "class_path", "")):
                    args.save_dir = args.get("save_dir") or run_dir
                    if not args.get("name"):
                        args.name = self.run_dir.name
                    # W&B looks for a git repository from its directory: it must exist (else
                    # "git root ... does not exist")
                    Path(args.save_dir).mkdir(parents=True, exist_ok=True)

    def _instantiate_trainer(self, config: dict[str, Any], callbacks: list) -> Any:
        # Rich progress bar by default; none at all when the user disables progress bars.
        from lightning.pytorch.callbacks import BasePredictionWriter, ProgressBar, RichProgressBar

        configured = list(config.get("callbacks") or [])
        if not config.get("plugins"):
            # checkpoints are renamed into place: a kill mid-save leaves the previous one intact
            from ogm_lightning.training.checkpoints import AtomicCheckpointIO

            config["plugins"] = [AtomicCheckpointIO()]
        if self.subcommand == "predict" and not any(
            isinstance(c, BasePredictionWriter) for c in [*configured, *callbacks]
        ):
            # predict writes <run_dir>/predictions/ unless the user configured a writer
            from ogm_lightning.callbacks.prediction_writer import PredictionWriter

            callbacks = [*callbacks, PredictionWriter()]
        if config.get("enable_progress_bar") is False:
            config["callbacks"] = [c for c in configured if not isinstance(c, ProgressBar)]
        elif not any(isinstance(c, ProgressBar) for c in [*configured, *callbacks]):
            callbacks = [*callbacks, RichProgressBar()]
        return super()._instantiate_trainer(config, callbacks)

    def after_instantiate_classes(self) -> None:
        model = self.model
        if isinstance(model, OGMTask):
            model.run_dir = self.run_dir
        from lightning.pytorch.loggers import WandbLogger

        for lg in self.trainer.loggers:
            init = getattr(lg, "_wandb_init", None)
            # WandbLogger always passes ``anonymous`` (None when unset), and wandb >= 0.19 warns
            # that the setting has no effect whenever it is passed at all.
            if (
                isinstance(lg, WandbLogger)
                and isinstance(init, dict)
                and init.get("anonymous") is None
            ):
                init.pop("anonymous", None)

    def after_test(self) -> None:
        from ogm_lightning.evaluation import FLOW_TABLE_STEM, FLOW_TABLE_TITLE, PAIRED_TABLE_TITLE
        from ogm_lightning.report import print_table, write_curves, write_table

        model = self.model
        table = getattr(model, "test_report", None)
        if table is None:
            return
        out = self.run_dir / "tables"
        paths = [*write_table(table, out), write_curves(model.test_results, out)]
        print_table(table)
        flow = getattr(model, "test_flow_report", None)
        if flow is not None:
            paths += write_table(flow, out, stem=FLOW_TABLE_STEM)
            print_table(flow, title=FLOW_TABLE_TITLE)
        paired = getattr(model, "test_paired_report", None)
        if paired is not None:
            paths += paired.write(out)
            print(f"\n{PAIRED_TABLE_TITLE}\n{paired}")
        print(f"tables written to {', '.join(str(p) for p in paths)}")

    def after_predict(self) -> None:
        from lightning.pytorch.callbacks import BasePredictionWriter

        for cb in self.trainer.callbacks:
            out = getattr(cb, "result_dir", None) if isinstance(cb, BasePredictionWriter) else None
            if out is not None:
                print(f"predictions written to {out}")

    # LightningCLI calls ``after_<subcommand>`` hooks when they exist.
    def after_fit(self) -> None:
        best = getattr(self.trainer.checkpoint_callback, "best_model_path", "")
        if best:
            print(f"best checkpoint: {best}")
        print(f"run directory: {self.run_dir}")


def run_cli(args: list[str] | None = None) -> OGMCLI:
    """Run the Lightning subcommands (``fit``, ``validate``, ``test``, ``predict``).

    ``args`` default to ``sys.argv[1:]``; see :func:`prepare_args` for what is resolved first.
    """
    os.environ.setdefault("WANDB_MODE", "offline")
    defaults = default_config_files()
    argv = prepare_args(list(sys.argv[1:] if args is None else args))
    parser_kwargs: dict[str, Any] = {"prog": PROG}
    parser_kwargs.update({sub: {"default_config_files": defaults} for sub in SUBCOMMANDS})
    saved_argv = sys.argv
    # LightningCLI reads the prepared arguments from sys.argv (it warns when it is given args
    # while sys.argv holds others, e.g. under pytest)
    sys.argv = [sys.argv[0] if sys.argv else PROG, *argv]
    try:
        return OGMCLI(
            OGMTask,
            OGMDataModule,
            subclass_mode_model=False,
            subclass_mode_data=False,
            parser_kwargs=parser_kwargs,
            save_config_callback=OGMSaveConfigCallback,
            save_config_kwargs={"overwrite": True},
            args=None,
            auto_configure_optimizers=False,
        )
    finally:
        sys.argv = saved_argv
