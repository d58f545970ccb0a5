"""The metric registry: one entry makes a metric known to the collection, the report and the curves."""

from __future__ import annotations

import pytest
import torch
from torchmetrics import MeanAbsoluteError

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics import (
    METRICS,
    MetricInfo,
    build_metric_collection,
    metric_info,
    metric_names,
    register_metric,
)
from ogm_lightning.metrics._stats import StatKernel
from ogm_lightning.report import MetricTable, format_stat

EXTRA = ("object_recall", "object_precision", "blur", "entropy", "soft_iou", "ece")


class _AbsErrorStats(StatKernel):
    """``[sum |p - t|, cells]`` per grid."""

    name = "mae"
    size = 2

    def grid_stats(self, preds, target):
        err = (preds.double() - target.double()).abs().sum(dim=(-2, -1))
        return torch.stack((err, torch.full_like(err, preds.shape[-1] * preds.shape[-2])), -1)

    def reduce(self, stats):
        return stats[..., 0] / stats[..., 1]


@pytest.fixture()
def mae_registered():
    """A metric added by one registry entry (and removed after the test)."""
    info = MetricInfo(
        "mae",
        MeanAbsoluteError,
        lambda opts, channel: _AbsErrorStats(),
        False,
        "MAE (×10⁻²)",
        scale=100.0,
        digits=1,
        table="extra",
    )
    register_metric(info)
    yield info
    del METRICS["mae"]


def test_the_study_entries() -> None:
    assert metric_names("study") == ("mse", "is", "is_public", "ap", "accuracy")
    assert {m: METRICS[m].higher_is_better for m in metric_names("study")} == {
        "mse": False,
        "is": False,
        "is_public": False,
        "ap": True,
        "accuracy": True,
    }
    assert metric_names("extra") == EXTRA
    assert [METRICS[m].higher_is_better for m in EXTRA] == [True, True, False, False, True, False]
    assert all(metric_info(m).channels == ("occupancy",) for m in EXTRA)
    assert metric_info("mse").label == "MSE (×10⁻²) ↓" and metric_info("mse").scale == 100.0
    assert metric_info("ap").label == "AP ↑"
    with pytest.raises(ConfigError, match="unknown metric 'nope'"):
        metric_info("nope")
    with pytest.raises(ConfigError, match="already registered"):
        register_metric(METRICS["mse"])
    with pytest.raises(ConfigError, match="metric table"):
        metric_names("other")


def test_one_entry_reaches_the_collection_and_the_report(mae_registered) -> None:
    assert metric_names("extra") == (*EXTRA, "mae") and METRICS["mae"].higher_is_better is False
    assert "mae" not in metric_names("study")
    g = torch.Generator().manual_seed(0)
    preds, target = torch.rand(3, 4, 1, 6, 5, generator=g), torch.rand(3, 4, 1, 6, 5, generator=g)
    default = build_metric_collection(["occupancy"], horizons=(2,), per_step=False)
    assert "mae" not in default.metric_names  # the study table by default
    coll = build_metric_collection(
        ["occupancy"], horizons=(2,), per_step=False, metrics=["mse", "mae"]
    )
    coll.update(preds, target)
    out = coll.compute()
    got = out["horizons"][(2, "occupancy", "mae")]
    per_seq = (preds[:, :2] - target[:, :2]).abs().double().mean(dim=(1, 2, 3, 4))
    torch.testing.assert_close(got["value"], per_seq.mean())  # equal cells per sequence
    torch.testing.assert_close(got["std"], per_seq.std())
    table = MetricTable.from_results({"model": out})
    assert table.metrics == ("mse", "mae")
    assert table.header()[-1] == "MAE (×10⁻²) ↓"
    mean, std = float(got["mean"]), float(got["std"])
    assert format_stat("mae", mean, std) == f"{100 * mean:.1f} ± {100 * std:.1f}"
