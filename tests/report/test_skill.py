"""Skill against the baselines: the score, the validation logs and the test table's skill rows."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import pytest
import torch
from test_report import result_for

from ogm_lightning.evaluation import BaselineSkill, persistence
from ogm_lightning.evaluation.baselines import BASELINES, Baseline
from ogm_lightning.metrics.skill import skill_score
from ogm_lightning.models import PredRNNpp
from ogm_lightning.report import build_tables, join_reports, read_table, write_table
from ogm_lightning.report.skill import add_skill_rows, is_skill_row, skill_label
from ogm_lightning.training.task import OGMTask


def test_skill_score_directions():
    assert skill_score(0.5, 2.0, higher_is_better=False) == 0.75  # MSE a quarter of Persistence's
    assert skill_score(0.6, 0.4, higher_is_better=True) == 0.6 / 0.4 - 1  # AP up by half
    assert skill_score(0.4, 0.4, higher_is_better=True) == 0.0
    assert math.isnan(skill_score(0.1, 0.0, higher_is_better=False))
    t = skill_score(torch.tensor([1.0, 3.0]), torch.tensor([2.0, 0.0]), False)
    assert t[0].item() == 0.5 and math.isnan(t[1].item())


def test_baseline_skill_is_zero_for_persistence_and_matches_the_metrics():
    g = torch.Generator().manual_seed(0)
    target = (torch.randint(0, 3, (4, 5, 32, 32), generator=g) / 2).float()
    context = target[:, :3].roll(1, dims=-1)  # the observed frames: the last one is persisted
    last = context[:, -1:].expand_as(target)
    tracker = BaselineSkill(["persistence"], ap_thresholds=None)
    tracker.update(last, context, target)
    out = tracker.compute()
    for m in ("mse", "ap", "object_recall"):
        assert out[f"skill_{m}"].item() == 0.0
    mse = (last - target).pow(2).mean().double()
    torch.testing.assert_close(out["persistence_mse"], mse, rtol=1e-6, atol=0)
    tracker.reset()
    tracker.update(target, context, target)  # a perfect model
    out = tracker.compute()
    assert out["skill_mse"].item() == 1.0 and out["model_ap"].item() == 1.0


def test_baseline_skill_is_against_the_strongest_baseline(monkeypatch: pytest.MonkeyPatch):
    g = torch.Generator().manual_seed(1)
    target = (torch.rand(3, 4, 16, 16, generator=g) > 0.7).float()
    context = target[:, :2]

    def oracle(ctx, horizon, *, poses=None, **options):  # the truth, blurred towards 0.5
        return (0.5 + 0.8 * (target[:, None] - 0.5)).transpose(1, 2)[:, :horizon]

    monkeypatch.setitem(BASELINES, "oracle", Baseline("oracle", oracle))
    tracker = BaselineSkill(["persistence", "oracle"], ap_thresholds=None)
    preds = 0.5 + 0.6 * (target - 0.5)  # better than Persistence, worse than the oracle in MSE
    tracker.update(preds, context, target)
    out = tracker.compute()
    mse = {k: (v - target).pow(2).mean().double() for k, v in (
        ("model", preds), ("oracle", 0.5 + 0.8 * (target - 0.5)),
        ("persistence", context[:, -1:].expand_as(target)),
    )}  # fmt: skip
    for k, v in mse.items():
        torch.testing.assert_close(out[f"{k}_mse"], v, rtol=1e-6, atol=1e-9)
    strongest = min(mse["oracle"], mse["persistence"])
    torch.testing.assert_close(out["skill_mse"], 1 - mse["model"] / strongest, rtol=1e-6, atol=1e-9)
    assert out["skill_mse"] < 0  # the oracle wins: skill is against it, not against Persistence


def test_persistence_baseline_repeats_the_last_observed_frame():
    ctx = torch.arange(2 * 3 * 1 * 2 * 2, dtype=torch.float32).reshape(2, 3, 1, 2, 2)
    out = persistence(ctx, 4)
    assert out.shape == (2, 4, 1, 2, 2)
    for t in range(4):
        torch.testing.assert_close(out[:, t], ctx[:, -1], rtol=0, atol=0)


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
        build_tables({"l1": result_for("l1"), "persistence": result_for("ssim")}),
        "l1",
        ["persistence", "absent"],  # a baseline without rows adds none
    )
    skill = skill_label("persistence")
    assert skill == "skill/persistence" and is_skill_row(skill) and is_skill_row(f"a/{skill}")
    assert not is_skill_row("persistence") and not is_skill_row("l1/persistence")
    runs = [(r.horizon, r.run) for r in table.entries]
    assert runs == [
        (5, "l1"),
        (5, "persistence"),
        (5, skill),
        (15, "l1"),
        (15, "persistence"),
        (15, skill),
    ]
    row = table.entries[2]
    # lower is better: L1 worse than the stand-in "persistence" row
    assert row.stats["mse"][0] == pytest.approx(1 - 1.64 / 1.57, rel=1e-12)
    assert row.stats["ap"][0] == pytest.approx(0.948 / 0.951 - 1, rel=1e-12)
    md = table.to_markdown()
    skill_line = [line for line in md.splitlines() if f"| {skill} |" in line][0]
    assert "−0.045" in skill_line and "±" not in skill_line  # no scale, no std
    write_table(table, tmp_path / "a")
    back = read_table(tmp_path / "a")
    assert back.entries[2].run == skill
    assert back.entries[2].stats["mse"][0] == row.stats["mse"][0]
    joined = join_reports([tmp_path / "a"], names=["a"])
    skill_rows = [r for r in joined.entries if r.run == f"a/{skill}"]
    assert len(skill_rows) == 2 and all(v is None for v in skill_rows[0].change.values())


def test_the_evaluator_scores_every_registered_baseline_with_a_skill_row_each(
    monkeypatch: pytest.MonkeyPatch,
):
    from ogm_lightning.errors import DataError
    from ogm_lightning.evaluation import EvalSpec, TestEvaluator, baseline_names, result_tables

    def zeros(ctx, horizon, *, poses=None, **options):  # predicts empty space everywhere
        return ctx.new_zeros(ctx.shape[0], horizon, *ctx.shape[2:])

    def needs_poses(ctx, horizon, *, poses=None, **options):
        raise AssertionError("a baseline that needs poses is not scored without them")

    monkeypatch.delitem(BASELINES, "ego_motion")  # scored by its own tests; keep this one small
    monkeypatch.setitem(BASELINES, "zeros", Baseline("zeros", zeros))
    monkeypatch.setitem(BASELINES, "posed", Baseline("posed", needs_poses, needs_poses=True))
    assert baseline_names(poses=False) == ("persistence", "zeros")
    g = torch.Generator().manual_seed(2)
    target = (torch.rand(3, 7, 1, 16, 16, generator=g) > 0.6).float()  # τ = 3, 4 future frames
    preds = torch.rand(3, 6, 1, 16, 16, generator=g)
    spec = EvalSpec(["occupancy"], metrics=["mse"], horizons=[2, 4])
    ev = TestEvaluator(spec, context=3, baselines=baseline_names(poses=False))
    with pytest.raises(DataError, match="give 1 future frames"):
        ev.update(preds[:, :3], target[:, :4])
    ev.update(preds, target)
    results = ev.results("model")
    assert list(results) == ["model", "persistence", "zeros"]
    fut = target[:, 3:]
    errors = {"model": preds[:, 2:] - fut, "persistence": target[:, 2:3] - fut, "zeros": -fut}
    for run, diff in errors.items():  # brute force: per-sequence MSE, then the mean
        for h in (2, 4):
            per_seq = diff[:, :h].pow(2).mean(dim=(1, 2, 3, 4))
            got = results[run]["horizons"][(h, "occupancy", "mse")]["mean"]
            torch.testing.assert_close(float(got), per_seq.mean().item(), rtol=1e-5, atol=1e-7)
    table = result_tables(results, "model")
    runs = [r.run for r in table.entries if r.horizon == 4]
    assert runs == ["model", "persistence", "zeros", "skill/persistence", "skill/zeros"]
    mse = {r.run: r.stats["mse"][0] for r in table.entries if r.horizon == 4}
    for b in ("persistence", "zeros"):
        assert mse[f"skill/{b}"] == pytest.approx(1 - mse["model"] / mse[b], rel=1e-12)
