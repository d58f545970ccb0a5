"""The LightningCLI of ogm_lightning: argument links, run directories, checkpoints and the test table."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from callbacks.wandb_config import OGMSaveConfigCallback
from ogm_lightning.data.datamodule import OGMDataModule
from ogm_lightning.task import OGMTask

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.yaml"
SUBCOMMANDS = ("fit", "validate", "test", "predict")


def _heads_to_channels(heads: Any) -> list[str]:
    """Link target: the heads' channels in order (heads arrive as dataclasses or Namespaces)."""
    from ogm_lightning.heads import default_heads

    heads = heads if heads is not None else default_heads()
    out: list[str] = []
    for h in heads:
        # jsonargparse hands dataclass values over as Namespace(class_path=…, init_args=…)
        if isinstance(h, dict):
            h = h.get("init_args") or h
            chans = h.get("channels")
        else:
            h = getattr(h, "init_args", None) or h
            chans = getattr(h, "channels", None)
        out.extend(list(chans or []))
    return out


class OGMCLI(LightningCLI):
    """``fit | validate | test | predict`` with the project's links and conventions.

    * ``data.context``, ``data.horizon`` and ``data.input_channels`` are linked to the task; the
      heads' channels are linked to ``data.target_channels``, so a config names the classes once.
    * ``--run_dir`` (default ``runs/<subcommand>-<time>``) holds checkpoints, the W&B offline run,
      tables and media; the trainer's ``default_root_dir`` and the logger's ``save_dir`` follow it.
    * Two checkpoints: ``checkpoint`` keeps the best by ``val/loss``; ``last_checkpoint`` rewrites
      ``last.ckpt`` after every epoch (a monitored checkpoint only refreshes ``last.ckpt`` on a new
      top-k in Lightning 2.6).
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
                "last_checkpoint.monitor": None,
                "last_checkpoint.save_top_k": 0,
                "last_checkpoint.save_last": True,
            }
        )

    def before_instantiate_classes(self) -> None:
        cfg = self.config[self.subcommand] if self.subcommand else self.config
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

    def _instantiate_trainer(self, config: dict[str, Any], callbacks: list) -> Any:
        # Rich progress bar by default; none at all when the user disables progress bars.
        from lightning.pytorch.callbacks import ProgressBar, RichProgressBar

        configured = list(config.get("callbacks") or [])
        if config.get("enable_progress_bar") is False:
            config["callbacks"] = [c for c in configured if not isinstance(c, ProgressBar)]
        elif not any(isinstance(c, ProgressBar) for c in [*configured, *callbacks]):
            callbacks = [*callbacks, RichProgressBar()]
        return super()._instantiate_trainer(config, callbacks)

    def after_instantiate_classes(self) -> None:
        model = self.model
        if isinstance(model, OGMTask):
            model.run_dir = self.run_dir

    def after_test(self) -> None:
        from ogm_lightning.report import print_table, write_curves, write_table

        model = self.model
        table = getattr(model, "test_report", None)
        if table is None:
            return
        out = self.run_dir / "tables"
        paths = [*write_table(table, out), write_curves(model.test_results, out)]
        print_table(table)
        print(f"tables written to {', '.join(str(p) for p in paths)}")
        for lg in self.trainer.loggers:
            if hasattr(lg, "log_table"):
                cols, rows = table.columns(), table.rows()
                lg.log_table(key="test/table", columns=cols, data=rows)

    # LightningCLI calls ``after_<subcommand>`` hooks when they exist.
    def after_fit(self) -> None:
        best = getattr(self.trainer.checkpoint_callback, "best_model_path", "")
        if best:
            print(f"best checkpoint: {best}")
        print(f"run directory: {self.run_dir}")


def run_cli(args: list[str] | None = None) -> OGMCLI:
    """Run the Lightning subcommands (``fit``, ``validate``, ``test``, ``predict``)."""
    # configs/default.yaml of the working directory, else of the checkout the package runs from
    found = [p for p in (Path.cwd() / "configs" / "default.yaml", DEFAULT_CONFIG) if p.is_file()]
    default_files = [str(found[0])] if found else []
    os.environ.setdefault("WANDB_MODE", "offline")
    return OGMCLI(
        OGMTask,
        OGMDataModule,
        subclass_mode_model=False,
        subclass_mode_data=False,
        parser_kwargs={sub: {"default_config_files": default_files} for sub in SUBCOMMANDS},
        save_config_callback=OGMSaveConfigCallback,
        save_config_kwargs={"overwrite": True},
        args=args,
        auto_configure_optimizers=False,
    )
