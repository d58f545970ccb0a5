"""Calibration error: a calibrated predictor scores ~0; agreement with torchmetrics."""

from __future__ import annotations

import math

import pytest
import torch
from torchmetrics.classification import BinaryCalibrationError

from ogm_lightning.errors import ConfigError
from ogm_lightning.metrics.calibration import CalibrationError, CalibrationStats


def test_calibrated_predictor_has_ece_near_zero() -> None:
    g = torch.Generator().manual_seed(0)
    p = torch.rand(8, 4, 128, 128, generator=g)
    target = (torch.rand(p.shape, generator=g) < p).float()  # g ~ Bernoulli(p)
    m = CalibrationError()
    m.update(p, target)
    r = m.compute()
    assert float(r["value"]) < 0.005
    # Sampling noise of 15 bins x ~35k cells per sequence keeps per-sequence ECE small too.
    assert float(r["mean"]) < 0.01
    rel = r["reliability"]
    ok = rel["count"] > 0
    torch.testing.assert_close(rel["confidence"][ok], rel["frequency"][ok], atol=0.01, rtol=0)
    assert int(rel["count"].sum()) == p.numel()


def test_miscalibrated_predictor_matches_torchmetrics() -> None:
    g = torch.Generator().manual_seed(1)
    p = torch.rand(3, 5, 32, 32, generator=g)
    target = (torch.rand(p.shape, generator=g) < p**2).float()  # overconfident in "occupied"
    target[0, 0, :4] = 0.5  # unknown ground truth: left out
    m = CalibrationError()
    m.update(p, target)
    certain = target != 0.5
    ref = BinaryCalibrationError(n_bins=15, norm="l1")(p[certain], target[certain].long())
    assert float(m.compute()["value"]) == pytest.approx(float(ref), abs=1e-6)
    assert float(m.compute()["value"]) > 0.1
    per_seq = [
        float(
            BinaryCalibrationError(n_bins=15, norm="l1")(
                p[i][certain[i]], target[i][certain[i]].long()
            )
        )
        for i in range(3)
    ]
    mean = sum(per_seq) / 3
    assert float(m.compute()["mean"]) == pytest.approx(mean, abs=1e-6)


def test_reliability_bins_by_hand() -> None:
    p = torch.tensor([[0.05, 0.06, 0.95, 1.0, 0.5, 0.5]])
    t = torch.tensor([[0.0, 1.0, 1.0, 1.0, 0.5, 0.0]])
    m = CalibrationError(n_bins=10)
    m.update(p, t)
    rel = m.reliability()
    assert rel["count"].tolist() == [2, 0, 0, 0, 0, 1, 0, 0, 0, 2]  # 0.5 with unknown GT left out
    assert rel["confidence"][0] == pytest.approx(0.055) and rel["frequency"][0] == 0.5
    assert rel["frequency"][9] == 1 and math.isnan(rel["confidence"][1])
    # ECE = (|0.11 - 1| + |0.5 - 0| + |1.95 - 2|) / 5
    assert float(m.compute()["value"]) == pytest.approx((0.89 + 0.5 + 0.05) / 5, abs=1e-6)
    assert rel["edges"].shape == (11,)


def test_no_certain_cell_gives_no_value_and_kernel_stacks() -> None:
    m = CalibrationError()
    m.update(torch.rand(2, 6, 6), torch.full((2, 6, 6), 0.5))
    assert math.isnan(m.compute()["value"]) and m.compute()["n"] == 0
    k = CalibrationStats()
    p = torch.rand(2, 3, 6, 6)
    t = (torch.rand(2, 3, 6, 6) < 0.5).float()
    stats = k.grid_stats(p, t)
    assert stats.shape == (2, 3, 45)
    one = CalibrationError()
    one.update(p[:, 1], t[:, 1])
    torch.testing.assert_close(k.reduce(stats[:, 1].sum(0)), one.compute()["value"])
    with pytest.raises(ConfigError, match="n_bins"):
        CalibrationError(0)
