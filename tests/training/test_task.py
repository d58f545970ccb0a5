"""OGMTask: loss over frames, heads and their losses, class balance, persistence through the task."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F
from helpers import assert_float_close

from ogm_lightning.errors import ConfigError, DataError
from ogm_lightning.losses import class_balanced_weights
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.head_config import HeadConfig
from ogm_lightning.training.task import OGMTask

TINY = functools.partial(PredRNNpp, num_hidden=[4], filter_size=3, patch_size=4)


def _task(heads: list[HeadConfig], **kw) -> OGMTask:
    return OGMTask(backbone=TINY, heads=heads, **kw)


def _manifest(counts: dict) -> SimpleNamespace:
    return SimpleNamespace(class_counts={"train": counts}, path="manifest.json")


def test_loss_frames_all_vs_future() -> None:
    preds = torch.rand(2, 9, 1, 8, 8)
    target = torch.rand(2, 9, 1, 8, 8)
    all_frames, _ = _task([HeadConfig()], loss_frames="all").compute_loss(preds, preds, target)
    future, _ = _task([HeadConfig()], loss_frames="future").compute_loss(preds, preds, target)
    torch.testing.assert_close(all_frames, (preds - target).abs().mean())
    torch.testing.assert_close(future, (preds[:, 4:] - target[:, 4:]).abs().mean())


def test_heads_weights_and_bce_on_logits() -> None:
    heads = [
        HeadConfig(name="occ", channels=["occupancy"], loss="l2", weight=2.0),
        HeadConfig(
            name="sem",
            channels=["vehicle", "pedestrian"],
            activation="sigmoid",
            loss="bce",
            weight=0.5,
        ),
    ]
    task = _task(heads)
    logits = torch.randn(2, 9, 3, 8, 8) * 4
    preds = torch.cat([logits[:, :, :1], torch.sigmoid(logits[:, :, 1:])], dim=2)
    target = (torch.rand(2, 9, 3, 8, 8) > 0.5).float()
    total, parts = task.compute_loss(preds, logits, target)
    l2 = F.mse_loss(preds[:, :, :1], target[:, :, :1])
    bce = F.binary_cross_entropy_with_logits(logits[:, :, 1:], target[:, :, 1:])
    torch.testing.assert_close(parts["occ"], l2)
    torch.testing.assert_close(parts["sem"], bce)
    torch.testing.assert_close(total, 2.0 * l2 + 0.5 * bce)


def test_class_balance_weights_semantic_channels_and_occupancy() -> None:
    counts = {
        "vehicle": {"cells": 1000},
        "pedestrian": {"cells": 10},
        "occupied": {"cells": 100},
        "free_space": {"cells": 900},
    }
    heads = [
        HeadConfig(name="occ", channels=["occupancy"], loss="l1", class_balance=0.99),
        HeadConfig(name="sem", channels=["vehicle", "pedestrian"], loss="l1", class_balance=0.99),
    ]
    task = _task(heads)
    task._balance = task.heads.balances(_manifest(counts))
    preds, target = torch.rand(1, 4, 3, 4, 4), torch.rand(1, 4, 3, 4, 4)
    target[:, :, 0] = (target[:, :, 0] > 0.5).float()
    _, parts = task.compute_loss(preds, preds, target)
    w_sem = class_balanced_weights([1000, 10], 0.99)
    expect_sem = ((preds[:, :, 1:] - target[:, :, 1:]).abs() * w_sem.view(1, 1, 2, 1, 1)).mean()
    torch.testing.assert_close(parts["sem"], expect_sem)
    w_occ, w_free = class_balanced_weights([100, 900], 0.99)
    cell_w = torch.where(target[:, :, :1] > 0.5, w_occ, w_free)
    torch.testing.assert_close(
        parts["occ"], ((preds[:, :, :1] - target[:, :, :1]).abs() * cell_w).mean()
    )
    assert w_sem[1] > w_sem[0] and w_occ > w_free  # the rare class weighs more


def test_class_balance_errors() -> None:
    with pytest.raises(ConfigError, match="only per-pixel losses"):
        _task([HeadConfig(loss={"name": "ssim", "window_size": 3}, class_balance=0.9)])
    with pytest.raises(ConfigError, match=r"β must lie in \[0, 1\)"):
        _task([HeadConfig(class_balance=1.0)])
    task = _task([HeadConfig(), HeadConfig(name="sem", channels=["cyclist"], class_balance=0.9)])
    with pytest.raises(DataError, match="needs class_counts.train for \\['cyclist'\\]"):
        task.heads.balances(_manifest({"vehicle": {"cells": 3}}))
    with pytest.raises(DataError, match="lacks"):
        task.heads.balances(SimpleNamespace(class_counts={}, path="m.json"))


def test_head_config_errors() -> None:
    with pytest.raises(ConfigError, match="unknown channel 'car'"):
        _task([HeadConfig(channels=["car"])])
    with pytest.raises(ConfigError, match="already predicted"):
        _task([HeadConfig(name="a"), HeadConfig(name="b")])
    with pytest.raises(ConfigError, match="weight must be >= 0"):
        _task([HeadConfig(weight=-1.0)])
    with pytest.raises(ConfigError, match="every input channel needs a head"):
        _task([HeadConfig(name="sem", channels=["vehicle"])])
    with pytest.raises(ConfigError, match="needs activation: sigmoid"):
        _task([HeadConfig(loss={"name": "bce", "logits": True})])
    with pytest.raises(ConfigError, match="unknown loss"):
        _task([HeadConfig(loss="nope")])


def test_heads_from_a_preset_a_preset_mapping_or_a_list() -> None:
    import yaml
    from helpers import REPO

    from ogm_lightning import Heads

    # the preset file, read here independently of the resolver
    path = REPO / "configs" / "heads" / "vehicle_pedestrian.yaml"
    listed = yaml.safe_load(path.read_text())["model"]["heads"]
    task = OGMTask(backbone=TINY, heads="vehicle_pedestrian", input_channels=["occupancy"])
    assert task.heads == Heads(listed) == Heads([HeadConfig(**h) for h in listed])
    assert task.target_channels == ["occupancy", "vehicle", "pedestrian"]
    assert task.head_slices == [slice(0, 1), slice(1, 3)]
    assert task.losses[1].logits is True  # bce under a sigmoid reads the logits
    # a checkpoint holds the resolved list as plain mappings
    assert task.hparams["heads"] == [{**HeadConfig().__dict__, **h} for h in listed]
    assert Heads(task.hparams["heads"]) == task.heads
    swapped = Heads({"preset": "occupancy", "loss": "bce", "activation": "sigmoid"})
    assert len(swapped) == 1 and (swapped[0].loss, swapped[0].activation) == ("bce", "sigmoid")
    assert Heads(None) == Heads([HeadConfig()]) == Heads(Heads("occupancy"))
    with pytest.raises(
        ConfigError, match=r"model.heads\[1\] \(b\): channel 'occupancy' is already"
    ):
        Heads([{"name": "a"}, {"name": "b"}])
    with pytest.raises(ConfigError, match="model.heads: expected a preset name"):
        Heads(3)  # type: ignore[arg-type]


def test_persistence_row_through_the_task_test_loop() -> None:
    task = OGMTask(backbone=TINY, heads=[HeadConfig()], test_horizons=[2])
    target = torch.rand(3, 8, 1, 16, 16)
    task.on_test_start()
    task.test_step((target, target), 0)
    result = task.evaluator.baselines["persistence"]["long"].compute()
    mse = result["horizons"][(2, "occupancy", "mse")]["value"]
    diff = target[:, 4:5] - target[:, 5:7]
    # the metric sums in float64, the reference mean in float32
    assert_float_close(mse.float(), diff.pow(2).mean(), terms=diff.numel())


def test_head_loss_with_a_weight_is_a_weighted_term() -> None:
    # {name: l1, weight: 2} is a one-term weighted sum: 2 * mean |p - t| (it used to be rejected)
    task = _task([HeadConfig(loss={"name": "l1", "weight": 2.0})])
    preds, target = torch.rand(2, 9, 1, 8, 8), torch.rand(2, 9, 1, 8, 8)
    total, _ = task.compute_loss(preds, preds, target)
    torch.testing.assert_close(total, 2.0 * (preds - target).abs().mean())


def test_bce_reads_logits_only_under_a_sigmoid() -> None:
    assert HeadConfig(activation="sigmoid", loss="bce").build_loss().logits is True
    assert HeadConfig(activation="identity", loss="bce").build_loss().logits is False
    # a weighted sum's terms read probabilities, whatever the activation
    summed = HeadConfig(activation="sigmoid", loss={"bce": 1.0, "l1": 1.0}).build_loss()
    assert not any(getattr(m, "logits", False) for m in summed.losses.values())
    with pytest.raises(ConfigError, match="inside a weighted sum"):
        HeadConfig(activation="sigmoid", loss={"bce": {"logits": True}, "l1": 1.0}).build_loss()


def test_the_loss_class_declares_that_it_reads_logits(monkeypatch) -> None:
    import inspect

    from ogm_lightning.losses import LOSSES
    from ogm_lightning.losses.pixel import L1Loss

    for name, cls in LOSSES.items():  # the attribute names the classes with a logits option
        takes = "logits" in inspect.signature(cls.__init__).parameters
        assert cls.reads_logits is takes, name
    # the rule follows the attribute, not the name: a loss class without it is left alone
    monkeypatch.setattr(LOSSES["bce"], "reads_logits", False)
    assert HeadConfig(activation="sigmoid", loss="bce").build_loss().logits is False
    monkeypatch.setattr(L1Loss, "reads_logits", True)  # L1 has no logits option: build rejects it
    with pytest.raises(ConfigError, match="logits"):
        HeadConfig(activation="sigmoid", loss="l1").build_loss()


def test_head_loss_from_a_shipped_config_name_in_another_directory(tmp_path, monkeypatch) -> None:
    # "loss/ssim.yaml" does not exist under tmp_path: it resolves to the shipped configs/loss/ssim.yaml
    monkeypatch.chdir(tmp_path)
    loss = HeadConfig(loss="loss/ssim.yaml").build_loss()
    assert loss.name == "ssim" and loss.window_size == 9
    # a file in the working directory wins over the shipped one
    (tmp_path / "loss").mkdir()
    (tmp_path / "loss" / "ssim.yaml").write_text("name: ssim\nwindow_size: 5\n")
    assert HeadConfig(loss="loss/ssim.yaml").build_loss().window_size == 5
    with pytest.raises(ConfigError, match="not found"):
        HeadConfig(loss="loss/nope.yaml").build_loss()


def test_lr_decays_by_lr_decay_every_epoch(tiny_dataset, tmp_path) -> None:
    import lightning as L

    from ogm_lightning.data import OGMDataModule

    seen: list[float] = []

    class Record(L.Callback):
        def on_train_epoch_start(self, trainer, pl_module) -> None:
            seen.append(trainer.optimizers[0].param_groups[0]["lr"])

    dm = OGMDataModule(root=tiny_dataset, batch_size=2, num_workers=0)
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], filter_size=3, patch_size=8),
        lr=0.01,
        lr_decay=0.977,
    )
    trainer = L.Trainer(
        max_epochs=3,
        limit_train_batches=1,
        limit_val_batches=0,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[Record()],
        default_root_dir=tmp_path,
    )
    trainer.fit(task, datamodule=dm)
    assert seen == pytest.approx([0.01, 0.01 * 0.977, 0.01 * 0.977**2], rel=1e-9)


def test_exact_ap_through_the_task_test_loop() -> None:
    from torchmetrics.functional.classification import binary_average_precision

    # ap_thresholds: None (exact AP) is accepted end to end, not only at construction
    task = OGMTask(backbone=TINY, test_horizons=[2], ap_thresholds=None)
    target = torch.rand(3, 8, 1, 16, 16)
    task.on_test_start()
    task.test_step((target, target), 0)
    task.on_test_epoch_end()
    ap = task.test_results["persistence"]["horizons"][(2, "occupancy", "ap")]["value"]
    # persistence repeats the last observed frame (index 4) as the prediction of frames 5, 6
    scores = target[:, 4:5, 0].expand(-1, 2, -1, -1)
    labels = (target[:, 5:7, 0] >= 2 / 3).long()
    expect = binary_average_precision(scores.reshape(-1), labels.reshape(-1))
    torch.testing.assert_close(ap.float(), expect, rtol=1e-5, atol=1e-6)


def test_head_config_reads_a_shipped_loss_file_by_name() -> None:
    """``loss/ssim`` (no suffix) resolves through the same resolver as the CLI's configs."""
    from ogm_lightning.losses import SSIMLoss
    from ogm_lightning.resources import resolve_config, resolve_loss_ref

    loss = HeadConfig(loss="loss/ssim").build_loss()
    assert isinstance(loss, SSIMLoss)
    assert resolve_loss_ref("loss/ssim", "x") == resolve_loss_ref(str(resolve_config("loss/ssim")), "x")
    with pytest.raises(ConfigError, match="not found"):
        HeadConfig(loss="loss/nope").build_loss()
