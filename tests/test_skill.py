"""Skill against Persistence: the score, the validation logs and the test table's skill row."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import pytest
import torch
from test_report import result_for

from ogm_lightning.metrics.skill import PersistenceSkill, skill_score
from ogm_lightning.models import PredRNNpp
from ogm_lightning.report import build_tables, join_reports, read_table, write_table
from ogm_lightning.report.skill import SKILL_RUN, add_skill_rows
from ogm_lightning.training.task import OGMTask


def test_skill_score_directions():
    assert skill_score(0.5, 2.0, higher_is_better=False) == 0.75  # MSE a quarter of Persistence's
    assert skill_score(0.6, 0.4, higher_is_better=True) == 0.6 / 0.4 - 1  # AP up by half
    assert skill_score(0.4, 0.4, higher_is_better=True) == 0.0
    assert math.isnan(skill_score(0.1, 0.0, higher_is_better=False))
    t = skill_score(torch.tensor([1.0, 3.0]), torch.tensor([2.0, 0.0]), False)
    assert t[0].item() == 0.5 and math.isnan(t[1].item())


def test_persistence_skill_is_zero_for_persistence_and_matches_the_metrics():
    g = torch.Generator().manual_seed(0)
    target = (torch.randint(0, 3, (4, 5, 32, 32), generator=g) / 2).float()
    last = target[:, :1].roll(1, dims=-1).expand_as(target)
    tracker = PersistenceSkill(ap_thresholds=None)
    tracker.update(last, last, target)
    out = tracker.compute()
    for m in ("mse", "ap", "object_recall"):
        assert out[f"skill_{m}"].item() == 0.0
    mse = (last - target).pow(2).mean().double()
    torch.testing.assert_close(out["persistence_mse"], mse, rtol=1e-6, atol=0)
    tracker.reset()
    tracker.update(target, last, target)  # a perfect model
    out = tracker.compute()
    assert out["skill_mse"].item() == 1.0 and out["model_ap"].item() == 1.0


def test_validation_logs_skill(tiny_dataset, tmp_path):
    import lightning as L

    from ogm_lightning.data import OGMDataModule

    dm = OGMDataModule(root=tiny_dataset, batch_size=2, num_workers=0)
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], filter_size=3, patch_size=8)
    )
    trainer = L.Trainer(
        max_epochs=1, limit_train_batches=1, limit_val_batches=1, accelerator="cpu",
        logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, default_root_dir=tmp_path, num_sanity_val_steps=0,
    )  # fmt: skip
    trainer.fit(task, datamodule=dm)
    logged = trainer.callback_metrics
    for m in ("mse", "ap", "object_recall"):
        for kind in ("skill", "model", "persistence"):
            assert f"val/{kind}_{m}" in logged, sorted(logged)
    # one validation batch: the pooled model MSE is the mean of the per-step MSEs
    torch.testing.assert_close(logged["val/model_mse"], logged["val/mse"], rtol=1e-5, atol=0)
    m, p = logged["val/model_mse"].double(), logged["val/persistence_mse"].double()
    torch.testing.assert_close(logged["val/skill_mse"].double(), 1 - m / p, rtol=1e-5, atol=1e-7)


def test_skill_row_in_the_table_written_read_and_joined(tmp_path: Path):
    table = add_skill_rows(
        build_tables({"l1": result_for("l1"), "persistence": result_for("ssim")}), "l1"
    )
    runs = [(r.horizon, r.run) for r in table.entries]
    assert runs == [
        (5, "l1"),
        (5, "persistence"),
        (5, SKILL_RUN),
        (15, "l1"),
        (15, "persistence"),
        (15, SKILL_RUN),
    ]
    row = table.entries[2]
    # lower is better: L1 worse than the stand-in "persistence" row
    assert row.stats["mse"][0] == pytest.approx(1 - 1.64 / 1.57, rel=1e-12)
    assert row.stats["ap"][0] == pytest.approx(0.948 / 0.951 - 1, rel=1e-12)
    md = table.to_markdown()
    skill_line = [line for line in md.splitlines() if f"| {SKILL_RUN} |" in line][0]
    assert "−0.045" in skill_line and "±" not in skill_line  # no scale, no std
    write_table(table, tmp_path / "a")
    back = read_table(tmp_path / "a")
    assert back.entries[2].run == SKILL_RUN
    assert back.entries[2].stats["mse"][0] == row.stats["mse"][0]
    joined = join_reports([tmp_path / "a"], names=["a"])
    skill_rows = [r for r in joined.entries if r.run == f"a/{SKILL_RUN}"]
    assert len(skill_rows) == 2 and all(v is None for v in skill_rows[0].change.values())
