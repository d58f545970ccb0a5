"""The visual callbacks: setup errors, logger plumbing, and tiny fits with every callback on and
W&B offline (files in the run directory and in the offline W&B run, config pushed)."""

from __future__ import annotations

import csv
import functools
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch
from helpers import CONFIGS

from ogm_lightning.callbacks import (
    ClassStatistics,
    HorizonCurves,
    OGMSaveConfigCallback,
    PredictionGrid,
    ReliabilityDiagram,
    RolloutVideo,
    SemanticMaps,
    push_config,
)
from ogm_lightning.callbacks import _common as common
from ogm_lightning.channels import SEMANTIC_CLASSES
from ogm_lightning.errors import ConfigError
from ogm_lightning.evaluation import BASELINES
from ogm_lightning.metrics import metric_names


@pytest.fixture(scope="module")
def toy_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ogm_lightning.data.generate import SyntheticConfig, generate_dataset

    out = tmp_path_factory.mktemp("cbdata") / "toy"
    cfg = SyntheticConfig(world="toy", train=4, val=4, test=2, test_long=2, grid_size=64, seed=0)
    generate_dataset(cfg, out, workers=0, progress=False)
    return out


@pytest.fixture()
def wandb_offline(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """W&B offline for one test, its global files kept under tmp_path; finishes the run after."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for var in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "wandb_home" / var.lower()))
    import wandb

    yield wandb
    wandb.finish()


def wandb_run_view(logger: Any) -> tuple[dict[str, Any], Any]:
    """``(config, run)`` of a live W&B run through wandb's public ``Run`` API (``run.config``,
    ``run.name``, ``run.tags``, ``run.group``); read before ``wandb.finish()``."""
    run = logger.experiment
    return dict(run.config), run


def fake_trainer(dm: Any = None, loggers: list | None = None) -> SimpleNamespace:
    return SimpleNamespace(datamodule=dm, loggers=loggers or [], global_step=3, is_global_zero=True)


def ready_datamodule(root: Path, **kwargs: Any):
    from ogm_lightning.data.datamodule import OGMDataModule

    dm = OGMDataModule(root=str(root), batch_size=2, **kwargs)
    dm.setup("fit")
    return dm


# --------------------------------------------------------------------------- setup errors
def test_channel_not_predicted_is_a_setup_error(toy_dataset: Path) -> None:
    dm = ready_datamodule(toy_dataset)
    module = SimpleNamespace(target_channels=["occupancy"])
    with pytest.raises(
        ConfigError, match=r"'vehicle' is not predicted; the heads predict \['occupancy'\]"
    ):
        PredictionGrid(channel="vehicle").setup(fake_trainer(dm), module, "fit")
    with pytest.raises(
        ConfigError, match=r"no semantic channel \(predicted channels: \['occupancy'\]\)"
    ):
        SemanticMaps().setup(fake_trainer(dm), module, "fit")
    with pytest.raises(ConfigError, match="no semantic channel"):
        RolloutVideo(channel="semantic").setup(fake_trainer(dm), module, "fit")
    skipped = SemanticMaps(on_missing="skip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default config's SemanticMaps must stay silent
        skipped.setup(fake_trainer(dm), module, "fit")
        skipped.on_validation_epoch_end(fake_trainer(dm), module)  # inactive: does nothing


def test_too_many_sequences_or_too_short_split(toy_dataset: Path) -> None:
    dm = ready_datamodule(toy_dataset)
    module = SimpleNamespace(target_channels=["occupancy"])
    with pytest.raises(ConfigError, match=r"num_sequences=5 but split 'val' .* has only 4"):
        PredictionGrid(num_sequences=5).setup(fake_trainer(dm), module, "fit")
    with pytest.raises(ConfigError, match="has only 2"):
        RolloutVideo(num_sequences=3).setup(fake_trainer(dm), module, "fit")
    with pytest.raises(ConfigError, match="10-frame sequences but 20 frames"):
        RolloutVideo(split="val").setup(fake_trainer(dm), module, "fit")
    with pytest.raises(ConfigError, match="splits: train, val, test, test_long"):
        PredictionGrid(split="nope").setup(fake_trainer(dm), module, "fit")
    with pytest.raises(ConfigError, match="OGMDataModule"):
        PredictionGrid().setup(fake_trainer(None), module, "fit")
    cb = HorizonCurves(max_sequences=50)  # a cap, not a demand: a smaller split is used whole
    cb.setup(fake_trainer(dm), module, "fit")
    assert cb.indices == [0, 1]


def test_bad_options() -> None:
    with pytest.raises(ConfigError, match="mode"):
        SemanticMaps(mode="max")
    with pytest.raises(ConfigError, match="on_missing"):
        SemanticMaps(on_missing="ignore")
    with pytest.raises(ConfigError, match="num_sequences"):
        PredictionGrid(num_sequences=0)
    with pytest.raises(ConfigError, match="unknown metric"):
        HorizonCurves(metrics=["psnr"])
    with pytest.raises(ConfigError, match="fps"):
        RolloutVideo(fps=0)


def test_sequences_are_fixed_by_the_seed(toy_dataset: Path) -> None:
    assert common.pick_sequences(40, 4, 0) == common.pick_sequences(40, 4, 0)
    assert len(set(common.pick_sequences(40, 4, 0))) == 4
    assert common.pick_sequences(40, 4, 0) != common.pick_sequences(40, 4, 1)
    dm = ready_datamodule(toy_dataset)
    a, b = PredictionGrid(num_sequences=3, seed=7), PredictionGrid(num_sequences=3, seed=7)
    module = SimpleNamespace(target_channels=["occupancy"])
    a.setup(fake_trainer(dm), module, "fit")
    b.setup(fake_trainer(dm), module, "fit")
    assert a.indices == b.indices


# --------------------------------------------------------------------------- logger plumbing
class FakeWriter:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def add_image(self, tag, img, global_step=None, dataformats="CHW") -> None:
        self.calls.append(("image", tag, img.shape, global_step, dataformats))

    def add_text(self, tag, text, global_step=None) -> None:
        self.calls.append(("text", tag, text, global_step))


def test_media_reach_tensorboard_like_loggers_and_never_fail_on_csv(tmp_path: Path) -> None:
    from lightning.pytorch.loggers import CSVLogger

    from ogm_lightning.training.loggers import log_table

    tb = SimpleNamespace(experiment=FakeWriter())
    trainer = fake_trainer(loggers=[CSVLogger(tmp_path), tb])
    img = np.zeros((4, 6, 3), np.uint8)
    common.log_images(trainer, "val/prediction_grid", [img, img])
    common.log_gif(trainer, "test_long/rollout", tmp_path / "x.gif")
    log_table(trainer, "data/t", ["a", "b"], [[1, 2.5]])
    kinds = [c[:2] for c in tb.experiment.calls]
    assert kinds == [
        ("image", "val/prediction_grid/0"),
        ("image", "val/prediction_grid/1"),
        ("text", "data/t"),
    ]
    assert tb.experiment.calls[0][2:] == ((4, 6, 3), 3, "HWC")
    assert "| 1 | 2.5 |" in tb.experiment.calls[2][2]
    common.log_images(fake_trainer(loggers=[]), "k", [img])  # logger=False


def _footprint_cells(shape: tuple[int, int], length: float, width: float, cell: float):
    """Brute force from the definition: the cells whose centre lies within length/2 of the grid
    centre along the columns (driving direction) and width/2 along the rows, as a half-open box."""
    h, w = shape
    rows = [r for r in range(h) if abs((r + 0.5) * cell - h * cell / 2) <= width / 2 + 1e-9]
    cols = [c for c in range(w) if abs((c + 0.5) * cell - w * cell / 2) <= length / 2 + 1e-9]
    return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1


def test_ego_marker_choice(toy_dataset: Path) -> None:
    from ogm_lightning.channels import DEFAULT_EGO_FOOTPRINT_M

    dm = ready_datamodule(toy_dataset)
    m = dm.manifest
    assert common.ego_for(m, "auto") is None  # the toy world has no ego vehicle
    assert common.ego_for(m, False) is None
    # forced on a world that states no footprint: the default one
    expect = _footprint_cells(tuple(m.grid_shape), *DEFAULT_EGO_FOOTPRINT_M, float(m.cell_size))
    assert common.ego_for(m, True) == expect
    ego_world = SimpleNamespace(ego=(3.0, 1.0), grid_shape=(128, 128), cell_size=0.5)
    assert common.ego_for(ego_world, "auto") == _footprint_cells((128, 128), 3.0, 1.0, 0.5)


class CountingModule(torch.nn.Module):
    """Stands in for the task in :func:`callbacks._common.collect`: counts forward passes."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(()))
        self.device = torch.device("cpu")
        self.calls = 0

    def forward(self, x, *, poses=None):
        self.calls += 1
        return (x[:, 1:] * self.w, None)


def test_rollouts_are_shared_while_the_weights_stay(toy_dataset: Path) -> None:
    dm = ready_datamodule(toy_dataset)
    ds = dm.dataset("val", 10)
    module, trainer = CountingModule(), SimpleNamespace(precision_plugin=None)
    x, y, p = common.collect(trainer, module, ds, [0, 2], 8)
    assert x.shape[:2] == (2, 10) and p.shape[:2] == (2, 9) and module.calls == 1
    common.collect(trainer, module, ds, [0, 2], 8)
    assert module.calls == 1  # same split, sequences and weights: no second forward
    with torch.no_grad():
        module.w.mul_(0.5)
    common.collect(trainer, module, ds, [0, 2], 8)
    common.collect(trainer, module, ds, [1, 2], 8)
    assert module.calls == 3 and module.training


def test_run_dir_fallback(tmp_path: Path) -> None:
    trainer = SimpleNamespace(default_root_dir=str(tmp_path / "root"))
    assert common.run_dir(trainer, SimpleNamespace(run_dir=None)) == tmp_path / "root"
    assert common.run_dir(trainer, SimpleNamespace(run_dir=tmp_path / "run")) == tmp_path / "run"
    assert common.media_path(trainer, SimpleNamespace(), "k", "a.png").parent.is_dir()


# --------------------------------------------------------------------------- tiny fits
def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_fit_and_test_with_every_callback_wandb_offline(
    toy_dataset: Path, tmp_path: Path, wandb_offline
) -> None:
    import imageio.v3 as iio
    import lightning as L
    from lightning.pytorch.loggers import WandbLogger

    from ogm_lightning.data.datamodule import OGMDataModule
    from ogm_lightning.models import PredRNNpp
    from ogm_lightning.training.head_config import HeadConfig
    from ogm_lightning.training.task import OGMTask

    heads = [
        HeadConfig(),
        HeadConfig(name="semantic", channels=list(SEMANTIC_CLASSES), activation="softmax"),
    ]
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=8),
        heads=heads,
    )
    run = tmp_path / "run"
    task.run_dir = run
    dm = OGMDataModule(root=str(toy_dataset), batch_size=2, target_channels=task.target_channels)
    logger = WandbLogger(
        offline=True,
        save_dir=str(run),
        project="ogm-tests",
        name="tiny",
        tags=["tiny", "cb"],
        group="tests",
    )
    cbs = [
        PredictionGrid(num_sequences=2, ego=True, objects=True),
        SemanticMaps(num_sequences=2, mode="intensity"),
        RolloutVideo(num_sequences=1),
        HorizonCurves(max_sequences=2, metrics=["mse", "ap"]),  # IS is the costly one
        ReliabilityDiagram(),
        ClassStatistics(),
    ]
    config = {
        "model": {
            "backbone": {"init_args": {"num_hidden": [4], "patch_size": 8}},
            "heads": ["occupancy", "semantic"],
        },
        "data": {"root": str(toy_dataset), "batch_size": 2},
        "trainer": {"max_epochs": 1, "callbacks": ["PredictionGrid", "SemanticMaps"]},
        "run_dir": str(run),
    }
    assert push_config([logger], config) == 1
    trainer = L.Trainer(
        max_epochs=1,
        accelerator="cpu",
        logger=logger,
        callbacks=cbs,
        default_root_dir=str(run),
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        log_every_n_steps=1,
    )
    trainer.fit(task, datamodule=dm)
    trainer.test(task, datamodule=dm)
    wconfig, wrun = wandb_run_view(logger)
    for key, value in config.items():
        assert wconfig[key] == value, key
    assert wrun.name == "tiny" and list(wrun.tags) == ["tiny", "cb"] and wrun.group == "tests"
    wandb_offline.finish()

    media = run / "media"
    grid = iio.imread(media / "prediction_grid" / "val_epoch000.png")
    sem = iio.imread(media / "semantic_maps" / "val_epoch000.png")
    # 2 sequences of (inputs, GT, pred) rows of 128-pixel tiles (64 cells, scale 2), 3 columns wide
    assert grid.shape[0] > 2 * 3 * 128 and grid.shape[1] > 5 * 128
    assert sem.shape == grid.shape
    for name in ("test_long_fit_end.gif", "test_long_test_end.gif"):
        frames = iio.imread(media / "rollout" / name, index=None)
        assert (
            frames.ndim == 4 and frames.shape[0] >= 15
        )  # context + 15 steps (identical frames merge)
    assert (media / "horizon_curves" / "fit_end.png").is_file()
    assert (media / "horizon_curves" / "test.png").is_file()
    rows = _read_csv(run / "tables" / "horizon_curves_test.csv")
    assert {r["run"] for r in rows} == {"predrnnpp", *BASELINES}
    assert {r["channel"] for r in rows} == set(task.target_channels)
    study, extra = metric_names("study"), metric_names("extra")
    # object recall per class (the semantic heads' channels) and size bucket, per step
    groups = [f"object_recall/{g}" for g in ("vehicle", "pedestrian", "cyclist")]
    groups += [f"object_recall/{g}" for g in ("<=4", "5-16", "17-64", ">64")]
    assert {r["metric"] for r in rows} == {*study, *extra, *groups}
    assert {r["channel"] for r in rows if r["metric"] not in study} == {"occupancy"}
    assert max(int(r["step"]) for r in rows) == 15
    assert len(rows) == (1 + len(BASELINES)) * (7 * len(study) + len(extra) + len(groups)) * 15
    assert (media / "reliability_diagram" / "test_T15.png").is_file()
    fit_rows = _read_csv(run / "tables" / "horizon_curves_fit_end.csv")
    assert len(fit_rows) == (1 + len(BASELINES)) * 7 * 2 * 15 and {r["metric"] for r in fit_rows} == {"mse", "ap"}
    stats = _read_csv(run / "tables" / "class_statistics.csv")
    assert {"train", "val"} <= {r["split"] for r in stats} and "vehicle" in {
        r["class"] for r in stats
    }
    assert "| split | class |" in (run / "tables" / "class_statistics.md").read_text()

    (wb,) = sorted(run.glob("wandb/offline-run-*"))
    wmedia = wb / "files" / "media"
    assert list((wmedia / "images" / "val").glob("prediction_grid_*.png"))
    assert list((wmedia / "images" / "val").glob("semantic_maps_*.png"))
    assert list((wmedia / "images" / "fit_end").glob("horizon_curves_*.png"))
    assert list((wmedia / "images" / "test").glob("horizon_curves_*.png"))
    assert list((wmedia / "images" / "test").glob("reliability_diagram_*.png"))
    assert list((wmedia / "table" / "test").glob("table_extra_*.table.json"))
    assert len(list((wmedia / "videos" / "test_long").glob("rollout_*.gif"))) == 2
    assert list((wmedia / "table" / "data").glob("class_statistics_*.table.json"))
    assert list((wmedia / "table" / "test").glob("horizon_curves_table_*.table.json"))


def test_cli_pushes_the_resolved_config_to_wandb(
    toy_dataset: Path, tmp_path: Path, wandb_offline, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real CLI class with configs/trainer/callbacks.yaml: every callback from YAML, and the
    W&B run's config equal to the resolved CLI config (the config.yaml the CLI writes)."""
    import yaml

    from ogm_lightning.cli.lightning_cli import OGMCLI
    from ogm_lightning.data.datamodule import OGMDataModule
    from ogm_lightning.training.task import OGMTask

    monkeypatch.setattr("sys.argv", ["ogm_lightning"])  # LightningCLI reads args= only
    run = tmp_path / "clirun"
    args = [
        f"--config={CONFIGS / 'default.yaml'}",
        f"--config={CONFIGS / 'backbone' / 'predrnnpp_cpu.yaml'}",
        f"--config={CONFIGS / 'trainer' / 'callbacks.yaml'}",
        f"--data.root={toy_dataset}",
        "--data.batch_size=2",
        "--model.backbone.num_hidden=[4]",
        "--model.backbone.patch_size=8",
        "--trainer.accelerator=cpu",
        "--trainer.max_epochs=1",
        "--trainer.limit_train_batches=1",
        "--trainer.limit_val_batches=1",
        "--trainer.enable_model_summary=false",
        "--trainer.logger.init_args.tags=[cli,tiny]",
        "--trainer.logger.init_args.group=loss-study",
        f"--run_dir={run}",
    ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli = OGMCLI(
            OGMTask,
            OGMDataModule,
            subclass_mode_model=False,
            subclass_mode_data=False,
            save_config_callback=OGMSaveConfigCallback,
            save_config_kwargs={"overwrite": True},
            args=args,
            run=False,
            auto_configure_optimizers=False,
        )
        names = [type(cb).__name__ for cb in cli.trainer.callbacks]
        for n in (
            "PredictionGrid",
            "SemanticMaps",
            "RolloutVideo",
            "HorizonCurves",
            "ClassStatistics",
        ):
            assert n in names
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    # the default config's SemanticMaps (on_missing: skip) stays silent without a semantic head
    assert not [w for w in caught if "SemanticMaps" in str(w.message)]
    wconfig, wrun = wandb_run_view(cli.trainer.logger)
    wandb_offline.finish()

    (saver,) = [cb for cb in cli.trainer.callbacks if isinstance(cb, OGMSaveConfigCallback)]
    written = yaml.safe_load((run / "config.yaml").read_text())
    assert saver.pushed_config == written
    for key, value in written.items():
        assert wconfig[key] == value, key
    assert wconfig["trainer"]["max_epochs"] == 1 and wconfig["data"]["root"] == str(toy_dataset)
    assert list(wrun.tags) == ["cli", "tiny"] and wrun.group == "loss-study"
    assert wrun.name == run.name
    for rel in (
        "media/prediction_grid/val_epoch000.png",
        "media/rollout/test_long_fit_end.gif",
        "media/horizon_curves/fit_end.png",
        "tables/class_statistics.csv",
    ):
        assert (run / rel).is_file(), rel
    assert not (run / "media" / "semantic_maps").exists()
