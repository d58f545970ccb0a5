"""The extra metrics end to end: the real CLI prints and writes both tables, the curves and the
reliability diagram include them, `report` joins them; semantic GT arrives via eval channels."""

from __future__ import annotations

import csv
import functools
import io
from pathlib import Path

import lightning as L
import pytest
import torch
from helpers import TINY_MODEL, run_cli

from ogm_lightning import OGMTask
from ogm_lightning.data import OGMDataModule
from ogm_lightning.evaluation import BASELINES
from ogm_lightning.metrics import metric_names
from ogm_lightning.metrics.objects import ObjectRecall
from ogm_lightning.models import PredRNNpp
from ogm_lightning.training.head_config import HeadConfig

EXTRA = metric_names("extra")


def test_cli_test_prints_both_tables_and_report_joins_them(
    tiny_evidential: Path, tmp_path: Path
) -> None:
    runs = {}
    for name, extra_args in (("a", []), ("b", ["--model.backbone.num_hidden=[6]"])):
        rd = tmp_path / name
        p = run_cli(
            "test",
            f"--data.root={tiny_evidential}",
            *TINY_MODEL,
            *extra_args,
            "--trainer.logger=false",
            f"--run_dir={rd}",
            cwd=tmp_path,
        )
        runs[name] = rd
    out = p.stdout
    # the study table first, then the extra table, both with the model and persistence
    first, _, second = out.partition("Blur, object and calibration metrics")
    assert "MSE (×10⁻²) ↓" in first and "Accuracy ↑" in first and "Obj. recall" not in first
    for label in ("Obj. recall (%) ↑", "Obj. precision (%) ↑", "Blur (%) ↓", "ECE (%) ↓"):
        assert label in second, second
    assert "persistence" in second and "predrnnpp" in second and "T = 15" in second
    tables = runs["b"] / "tables"
    rows = list(csv.DictReader(io.StringIO((tables / "metrics_extra.csv").read_text())))
    assert {r["run"] for r in rows} == {"predrnnpp", *BASELINES, *(f"skill/{b}" for b in BASELINES)}
    assert {r["channel"] for r in rows} == {"occupancy"}
    for m in EXTRA:
        assert f"{m}_mean" in rows[0] and f"{m}_n" in rows[0]
    # persistence of a sequence keeps what does not move: its recall is a real number
    persist = next(r for r in rows if r["run"] == "persistence" and r["horizon"] == "5")
    assert 0.0 <= float(persist["object_recall_mean"]) <= 1.0
    assert 1 <= int(persist["object_recall_n"]) <= 4  # test_long holds 4 sequences
    assert "object_recall" not in (tables / "metrics.csv").read_text()
    assert (tables / "metrics_extra.md").read_text().startswith("| Horizon |")
    # the paired table: the model against each baseline, per horizon, every metric
    paired = list(csv.DictReader(io.StringIO((tables / "metrics_paired.csv").read_text())))
    assert [(r["run"], r["horizon"]) for r in paired] == [
        (f"paired/{b}", h) for h in ("5", "15") for b in BASELINES
    ]
    for m in (*metric_names("study"), *EXTRA):
        assert f"{m}_diff_mean" in paired[0] and f"{m}_win_share" in paired[0]
    mse = next(r for r in paired if r["run"] == "paired/persistence" and r["horizon"] == "5")
    assert int(mse["mse_n"]) == 4 and 0.0 <= float(mse["mse_win_share"]) <= 1.0
    assert "positive = model better" in (tables / "metrics_paired.md").read_text()
    assert "Paired per-sequence differences" in p.stdout
    # horizon curves (test end) carry the extra metrics, the reliability diagram is written
    curves = (tables / "horizon_curves_test.csv").read_text()
    assert ",object_recall," in curves and ",ece," in curves
    assert ",object_recall/pedestrian," in curves and ",object_recall/<=4," in curves
    run_curves = (tables / "curves.csv").read_text()
    assert ",object_recall/vehicle," in run_curves
    pngs = list((runs["b"] / "media" / "reliability_diagram").glob("test_T15.png"))
    assert pngs and pngs[0].stat().st_size > 1000
    # `report` joins the extra tables as well
    rep = run_cli(
        "report", str(runs["a"]), str(runs["b"]), "--out_dir", str(tmp_path / "cmp"), cwd=tmp_path
    )
    assert "Obj. recall (%) ↑" in rep.stdout and "(baseline)" in rep.stdout
    assert (tmp_path / "cmp" / "comparison_extra.csv").is_file()


def test_extra_metrics_get_the_semantic_ground_truth_via_eval_channels(
    tiny_evidential: Path, tmp_path: Path
) -> None:
    dm = OGMDataModule(root=str(tiny_evidential), batch_size=4, test_horizon=15)
    dm.setup("test")
    assert dm.eval_channels_in_use == ["vehicle", "pedestrian", "cyclist"]
    batch = next(iter(dm.test_dataloader()))
    assert batch.eval.shape[2] == 3  # (B, T, 3, H, W) eval-only channels
    # training batches carry no evaluation-only channels
    assert next(iter(dm.train_dataloader())).eval is None
    task = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], patch_size=8),
        heads=[HeadConfig()],  # occupancy only: the semantics reach the metrics, not the heads
        test_horizons=[5, 15],
        metrics=["mse", "object_recall"],
    )
    trainer = L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    trainer.test(task, datamodule=dm, verbose=False)
    res = task.test_results["persistence"]
    groups = res["groups"][(15, "occupancy", "object_recall")]
    assert list(groups)[:3] == ["vehicle", "pedestrian", "cyclist"]
    # independent reference: the standalone metric on the stored semantic channels
    ds = dm.dataset(dm.test_split, dm.stage_frames("test"), with_eval=True)
    items = [ds[i] for i in range(len(ds))]
    target = torch.stack([it[1] for it in items])[:, :, 0]
    sem = torch.stack([it[2] for it in items])
    ref = ObjectRecall(ego_mask=dm.manifest.ego_mask())  # the task leaves the ego out too
    ctx = dm.context
    ref.update(target[:, ctx - 1 : ctx].expand(-1, 15, -1, -1), target[:, ctx:], sem[:, ctx:])
    want = ref.compute()
    got = res["horizons"][(15, "occupancy", "object_recall")]
    torch.testing.assert_close(got["value"], want["value"])
    torch.testing.assert_close(got["n"], want["n"])
    torch.testing.assert_close(
        groups["pedestrian"]["value"], want["by_class"]["pedestrian"]["value"], equal_nan=True
    )
    assert task.test_report.extra is not None and task.test_report.extra.metrics == (
        "object_recall",
    )
    # without eval channels (data.eval_channels: []) the objects are the occupied components
    dm_none = OGMDataModule(root=str(tiny_evidential), batch_size=4, eval_channels=[])
    task_none = OGMTask(
        backbone=functools.partial(PredRNNpp, num_hidden=[2], patch_size=8),
        test_horizons=[5],
        metrics=["object_recall"],
    )
    trainer.test(task_none, datamodule=dm_none, verbose=False)
    occ = task_none.test_results["persistence"]["groups"][(5, "occupancy", "object_recall")]
    assert list(occ)[0] == "occupied"


def test_bad_model_metrics_name_is_a_config_error() -> None:
    from ogm_lightning.errors import ConfigError

    with pytest.raises(ConfigError, match="model.metrics"):
        OGMTask(backbone=PredRNNpp, metrics=["mse", "nope"])
